//! Anti-UAV scoring as in SAMOSA's `utils/metrics.py` and
//! `utils/calc_uav_metrics.py` (the code behind the paper's Table 2 and the
//! linear/nonlinear table), and the Anti-UAV challenge's state accuracy.
//!
//! Boxes `[]` and `[-100, -100, -100, -100]` mean "no box" and are read as
//! `0,0,0,0`, for ground truth and predictions alike. Extra predictions are
//! dropped; fewer predictions than frames is an error. The first frame is
//! *not* replaced by the ground truth.
//!
//! Success and precision curves (AUC, P): over all frames, with IoU
//! `inter / (union + ε)` clipped to [0, 1] and centres `x + (w − 1)/2`. A frame
//! whose ground truth is not a positive box (any of x, y, w, h ≤ 0 — absent
//! targets, and, as in the reference code, boxes touching the left or top
//! image border) gets IoU −1 (never a success) and centre error −1, which
//! *counts as precise* at every threshold.
//!
//! Acc (average overlap accuracy, Anti-UAV600's definition): per frame, where
//! the target exists the IoU of a non-empty prediction (0 for an empty one),
//! where it does not, 1 for an empty prediction and 0 otherwise; averaged over
//! the frames of a video, then over videos. "Exists" is the dataset's flag
//! combined with a positive ground-truth size (see `Sequence::visible`).
//!
//! State accuracy (Anti-UAV challenge, 2nd/3rd editions):
//! `SA = Σ_t [IoU_t·δ(v_t) + p_t·(1 − δ(v_t))] / T − 0.2·(Σ_t p_t·δ(v_t) / T*)^0.3`
//! with `v_t` the target's visibility, `p_t = 1` for an empty prediction, `T`
//! the number of frames and `T*` the number of frames where the target is
//! visible (no penalty when `T* = 0`).

use samosa_geometry::BBox;

use super::{linspace, rate_curve, MetricError, SequenceCurves};

const NO_BOX: BBox = BBox {
    x: -100.0,
    y: -100.0,
    w: -100.0,
    h: -100.0,
};

fn normalize(b: &BBox) -> BBox {
    if *b == NO_BOX {
        BBox::ZERO
    } else {
        *b
    }
}

fn is_empty(b: &BBox) -> bool {
    b.is_empty_marker()
}

/// `rect_iou`: `inter / (union + eps)` clipped to [0, 1].
fn rect_iou(p: &BBox, g: &BBox) -> f64 {
    let iw = ((p.x + p.w).min(g.x + g.w) - p.x.max(g.x)).max(0.0);
    let ih = ((p.y + p.h).min(g.y + g.h) - p.y.max(g.y)).max(0.0);
    let inter = iw * ih;
    let union = p.w * p.h + g.w * g.h - inter;
    (inter / (union + f64::EPSILON)).clamp(0.0, 1.0)
}

/// The per-frame `iou` of `eval_acc`: 0 without overlap, no ε, no clipping.
fn frame_iou(p: &BBox, g: &BBox) -> f64 {
    let (x0, y0) = (p.x.max(g.x), p.y.max(g.y));
    let (x1, y1) = ((p.x + p.w).min(g.x + g.w), (p.y + p.h).min(g.y + g.h));
    if x1 - x0 <= 0.0 || y1 - y0 <= 0.0 {
        return 0.0;
    }
    let inter = (x1 - x0) * (y1 - y0);
    inter / (p.w * p.h + g.w * g.h - inter)
}

fn positive(b: &BBox) -> bool {
    b.x > 0.0 && b.y > 0.0 && b.w > 0.0 && b.h > 0.0
}

pub(crate) fn sequence(
    gt: &[BBox],
    exist: &[bool],
    pred: &[BBox],
) -> Result<SequenceCurves, MetricError> {
    let n = gt.len();
    if pred.len() < n {
        return Err(MetricError::TooFewPredictions {
            expected: n,
            found: pred.len(),
        });
    }
    let gt: Vec<BBox> = gt.iter().map(normalize).collect();
    let pred: Vec<BBox> = pred[..n].iter().map(normalize).collect();

    let mut ious = Vec::with_capacity(n);
    let mut errs = Vec::with_capacity(n);
    let (mut acc_sum, mut sa_sum, mut empty_while_visible, mut visible_frames) =
        (0.0, 0.0, 0usize, 0usize);
    for ((p, g), &e) in pred.iter().zip(&gt).zip(exist) {
        if positive(g) {
            ious.push(rect_iou(p, g));
            let (pcx, pcy) = (p.x + (p.w - 1.0) / 2.0, p.y + (p.h - 1.0) / 2.0);
            let (gcx, gcy) = (g.x + (g.w - 1.0) / 2.0, g.y + (g.h - 1.0) / 2.0);
            errs.push(((pcx - gcx).powi(2) + (pcy - gcy).powi(2)).sqrt());
        } else {
            ious.push(-1.0);
            errs.push(-1.0);
        }
        let empty = is_empty(p);
        let frame_acc = match (e, empty) {
            (false, true) => 1.0,
            (false, false) | (true, true) => 0.0,
            (true, false) => frame_iou(p, g),
        };
        acc_sum += frame_acc;
        sa_sum += frame_acc;
        if e {
            visible_frames += 1;
            empty_while_visible += usize::from(empty);
        }
    }
    let penalty = if visible_frames > 0 {
        0.2 * (empty_while_visible as f64 / visible_frames as f64).powf(0.3)
    } else {
        0.0
    };
    Ok(SequenceCurves {
        success: rate_curve(&ious, &linspace(1.0, 21), n, |v, t| v > t),
        precision: rate_curve(
            &errs,
            &(0..51).map(f64::from).collect::<Vec<_>>(),
            n,
            |v, t| v <= t,
        ),
        norm_precision: None,
        acc: Some(acc_sum / n as f64),
        state_accuracy: Some(sa_sum / n as f64 - penalty),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acc_by_hand() {
        let g = BBox::new(10.0, 10.0, 10.0, 10.0);
        let gt = [g, g, BBox::ZERO, BBox::ZERO];
        let exist = [true, true, false, false];
        // exact, half-overlap (IoU 50/150), empty while absent (1), box while absent (0)
        let pred = [g, BBox::new(15.0, 10.0, 10.0, 10.0), BBox::ZERO, g];
        let c = sequence(&gt, &exist, &pred).unwrap();
        let acc = (1.0 + 50.0 / 150.0 + 1.0 + 0.0) / 4.0;
        assert!((c.acc.unwrap() - acc).abs() < 1e-12);
        // no empty prediction while visible: no penalty
        assert!((c.state_accuracy.unwrap() - acc).abs() < 1e-12);
        // absent frames: IoU −1 (never success), centre error −1 (always precise)
        assert_eq!(c.success[0], 0.5);
        assert_eq!(c.precision[0], 0.75); // frame 0 exact, frames 2 and 3 "precise"
        let pred = [g, BBox::ZERO, NO_BOX, g];
        let c = sequence(&gt, &exist, &pred).unwrap();
        let acc = (1.0 + 0.0 + 1.0 + 0.0) / 4.0;
        assert!((c.acc.unwrap() - acc).abs() < 1e-12);
        assert!((c.state_accuracy.unwrap() - (acc - 0.2 * 0.5f64.powf(0.3))).abs() < 1e-12);
        assert!(matches!(
            sequence(&gt, &exist, &pred[..3]),
            Err(MetricError::TooFewPredictions { .. })
        ));
    }
}
