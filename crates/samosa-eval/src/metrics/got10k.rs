//! GOT-10k's own metrics: average overlap (AO) and success rates at 0.5 and
//! 0.75 (SR₀.₅, SR₀.₇₅), as `ExperimentGOT10k.report` of the GOT-10k toolkit
//! (`got10k` 0.1.3 on PyPI) computes them on the val split.
//!
//! Per sequence and repetition:
//! 1. the first frame (the initialisation) is dropped, from the prediction and
//!    from the ground truth;
//! 2. only frames with `cover > 0` (GOT-10k's `cover.label`, the target at
//!    least partly visible) are kept; absent frames are neither successes nor
//!    failures — they leave the denominator;
//! 3. both boxes are clipped to the frame (`meta_info.ini` resolution `(W, H)`)
//!    the toolkit's way: `x ← clamp(x, 0, W)`, then `w ← clamp(w, 0, W − x)`
//!    with the clamped `x` (so a box reaching left of the image moves right,
//!    it is not cut), the same for `y`, `h`;
//! 4. IoU = `inter / (union + ε)` clipped to [0, 1], `ε` = f64 machine
//!    epsilon (it only matters for sub-pixel boxes); success is IoU strictly
//!    above the threshold, so an exact tie (IoU 0.5) does not count for
//!    SR₀.₅; an empty or zero-size box has IoU 0.
//!
//! The kept IoUs of all repetitions of all sequences are **pooled**: AO is
//! their mean, SR₀.₅ the share above 0.5, SR₀.₇₅ the share above 0.75 (the
//! toolkit's 101-point success curve at 0.75). A long sequence therefore
//! weighs more than a short one, unlike the per-sequence means of
//! [`super::pytracking`]. Per-sequence values are the same statistics over
//! one sequence's frames (undefined for a sequence with no visible frame
//! after the first). All repetitions found (`NAME/NAME_001.txt`,
//! `NAME_002.txt`, …) count, as in the toolkit; each must have one box per
//! ground-truth frame.

use samosa_geometry::BBox;

use super::MetricError;

/// Number of thresholds of the toolkit's success curve (`linspace(0, 1, 101)`).
pub const CURVE_POINTS: usize = 101;

fn clip(b: &BBox, bound: Option<(f64, f64)>) -> [f64; 4] {
    let [x, y, w, h] = b.xywh();
    match bound {
        None => [x, y, w, h],
        Some((bw, bh)) => {
            let x = x.max(0.0).min(bw);
            let y = y.max(0.0).min(bh);
            [x, y, w.max(0.0).min(bw - x), h.max(0.0).min(bh - y)]
        }
    }
}

/// The toolkit's `rect_iou` of one pair of boxes (see the module doc).
pub fn iou(pred: &BBox, gt: &BBox, bound: Option<(f64, f64)>) -> f64 {
    let [px, py, pw, ph] = clip(pred, bound);
    let [gx, gy, gw, gh] = clip(gt, bound);
    let x1 = px.max(gx);
    let y1 = py.max(gy);
    let x2 = (px + pw).min(gx + gw);
    let y2 = (py + ph).min(gy + gh);
    let inter = (x2 - x1).max(0.0) * (y2 - y1).max(0.0);
    let union = pw * ph + gw * gh - inter;
    (inter / (union + f64::EPSILON)).clamp(0.0, 1.0)
}

/// IoUs of the frames one repetition is scored on: frames `1..` with
/// `valid[i]` (GOT-10k: `cover[i] > 0`). `pred` must have one box per
/// ground-truth frame, as the toolkit asserts.
pub fn sequence_ious(
    gt: &[BBox],
    valid: &[bool],
    pred: &[BBox],
    bound: Option<(f64, f64)>,
) -> Result<Vec<f64>, MetricError> {
    if gt.is_empty() {
        return Err(MetricError::EmptyGroundTruth);
    }
    if valid.len() != gt.len() {
        return Err(MetricError::VisibilityLength {
            boxes: gt.len(),
            visible: valid.len(),
        });
    }
    if pred.len() != gt.len() {
        return Err(MetricError::PredictionCount {
            expected: gt.len(),
            found: pred.len(),
        });
    }
    for (frame, b) in pred.iter().enumerate() {
        if b.xywh().iter().any(|v| !v.is_finite()) {
            return Err(MetricError::InvalidPrediction { frame, bbox: *b });
        }
    }
    Ok((1..gt.len())
        .filter(|&i| valid[i])
        .map(|i| iou(&pred[i], &gt[i], bound))
        .collect())
}

/// AO, SR₀.₅, SR₀.₇₅ in percent over pooled frame IoUs, and the success curve.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Got10kScore {
    pub ao: f64,
    pub sr50: f64,
    pub sr75: f64,
    /// Frames pooled (over all repetitions).
    pub frames: usize,
    /// Share of frames with IoU > `i / 100`, `i = 0..=100`, in percent.
    pub success_curve: Vec<f64>,
}

impl Got10kScore {
    /// `None` for no frames (the toolkit's mean of nothing is NaN).
    pub fn from_ious(ious: &[f64]) -> Option<Self> {
        if ious.is_empty() {
            return None;
        }
        let n = ious.len() as f64;
        let share = |t: f64| 100.0 * ious.iter().filter(|&&v| v > t).count() as f64 / n;
        let thresholds = super::linspace(1.0, CURVE_POINTS);
        let success_curve: Vec<f64> = thresholds.iter().map(|&t| share(t)).collect();
        Some(Self {
            ao: 100.0 * ious.iter().sum::<f64>() / n,
            sr50: share(0.5),
            sr75: success_curve[75],
            frames: ious.len(),
            success_curve,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eps_tiny_boxes_and_clipping_shifts() {
        let g = BBox::new(100.0, 100.0, 20.0, 20.0);
        // eps vanishes next to a union of 400 px²: an exact tie, not above 0.5
        assert_eq!(iou(&BBox::new(100.0, 100.0, 10.0, 20.0), &g, None), 0.5);
        // ... but not next to a sub-pixel union
        let t = BBox::new(0.0, 0.0, 1e-8, 1e-8);
        assert!(iou(&t, &t, None) < 0.99);
        // x = -10 moves to 0 keeping w = 40: overlap with [0, 40) is full.
        let a = iou(
            &BBox::new(-10.0, 0.0, 40.0, 10.0),
            &BBox::new(0.0, 0.0, 40.0, 10.0),
            Some((100.0, 100.0)),
        );
        assert!((a - 1.0).abs() < 1e-12);
        // a box beyond the right border is cut to the frame
        let b = iou(
            &BBox::new(90.0, 0.0, 20.0, 10.0),
            &BBox::new(90.0, 0.0, 10.0, 10.0),
            Some((100.0, 100.0)),
        );
        assert!((b - 1.0).abs() < 1e-12);
        assert_eq!(iou(&BBox::ZERO, &g, None), 0.0);
    }

    #[test]
    fn first_frame_and_invisible_frames_are_dropped() {
        let g = vec![BBox::new(0.0, 0.0, 10.0, 10.0); 4];
        let p = [
            BBox::ZERO,
            BBox::new(0.0, 0.0, 10.0, 10.0),
            BBox::ZERO,
            BBox::new(5.0, 0.0, 10.0, 10.0),
        ];
        let ious = sequence_ious(&g, &[true, true, false, true], &p, None).unwrap();
        assert_eq!(ious.len(), 2);
        let s = Got10kScore::from_ious(&ious).unwrap();
        assert!((s.ao - 100.0 * (1.0 + 1.0 / 3.0) / 2.0).abs() < 1e-9);
        assert_eq!((s.sr50, s.sr75), (50.0, 50.0));
        assert!(Got10kScore::from_ious(&[]).is_none());
        assert_eq!(
            sequence_ious(&g, &[true; 4], &p[..3], None).unwrap_err(),
            MetricError::PredictionCount {
                expected: 4,
                found: 3
            }
        );
    }
}
