//! The TrackingNet devkit's `metrics.py` (the evaluation server's code).
//!
//! Per sequence:
//! 1. every coordinate of ground truth and prediction is rounded to an
//!    integer (numpy's round half to even);
//! 2. the first frame's prediction is replaced by the ground truth;
//! 3. pixel-index boxes: `x2 = x + w − 1`, centre `x + (w + 1)/2`, intersection
//!    `x2 − x1 + 1` clamped at 0;
//! 4. missing predictions (a short result file) and frames where the IoU or a
//!    distance is undefined (0/0) are failures; extra predictions are dropped;
//! 5. success: IoU > 0, 0.05, …, 1; precision: centre distance ≤ 0, 2.5, …,
//!    50 px; normalized precision: distance with x and y divided by the
//!    ground-truth width and height ≤ 0, 0.025, …, 0.5; rates over all frames;
//! 6. the headline numbers are the trapezoidal areas under the mean curves
//!    with the x axis scaled to [0, 1] — for P and P_norm too, which is what
//!    the devkit computes.

use samosa_geometry::BBox;

use super::{linspace, rate_curve, MetricError, SequenceCurves};

/// `numpy.trapz(y, x)`.
pub fn trapz(y: &[f64], x: &[f64]) -> f64 {
    (1..y.len())
        .map(|i| (x[i] - x[i - 1]) * (y[i] + y[i - 1]) / 2.0)
        .sum()
}

fn round(b: &BBox) -> BBox {
    BBox::new(
        b.x.round_ties_even(),
        b.y.round_ties_even(),
        b.w.round_ties_even(),
        b.h.round_ties_even(),
    )
}

pub(crate) fn sequence(gt: &[BBox], pred: &[BBox]) -> Result<SequenceCurves, MetricError> {
    let n = gt.len();
    let mut iou = Vec::with_capacity(n);
    let mut dist = Vec::with_capacity(n);
    let mut ndist = Vec::with_capacity(n);
    for (i, g) in gt.iter().enumerate() {
        let g = round(g);
        let p = if i == 0 {
            Some(g)
        } else {
            pred.get(i).map(round)
        };
        let Some(p) = p else {
            iou.push(f64::NAN);
            dist.push(f64::NAN);
            ndist.push(f64::NAN);
            continue;
        };
        let (ax2, ay2) = (g.x + g.w - 1.0, g.y + g.h - 1.0);
        let (sx2, sy2) = (p.x + p.w - 1.0, p.y + p.h - 1.0);
        let (acx, acy) = (g.x + (g.w + 1.0) / 2.0, g.y + (g.h + 1.0) / 2.0);
        let (scx, scy) = (p.x + (p.w + 1.0) / 2.0, p.y + (p.h + 1.0) / 2.0);
        let iw = (ax2.min(sx2) - g.x.max(p.x) + 1.0)
            .round_ties_even()
            .max(0.0);
        let ih = (ay2.min(sy2) - g.y.max(p.y) + 1.0)
            .round_ties_even()
            .max(0.0);
        let inter = iw * ih;
        iou.push(inter / (g.h * g.w + p.h * p.w - inter));
        let (dx, dy) = (acx - scx, acy - scy);
        dist.push((dx * dx + dy * dy).sqrt());
        ndist.push((dx / g.w * dx / g.w + dy / g.h * dy / g.h).sqrt());
    }
    Ok(SequenceCurves {
        success: rate_curve(&iou, &linspace(1.0, 21), n, |v, t| v > t),
        precision: rate_curve(&dist, &linspace(50.0, 21), n, |v, t| v <= t),
        norm_precision: Some(rate_curve(&ndist, &linspace(0.5, 21), n, |v, t| v <= t)),
        acc: None,
        state_accuracy: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapz_of_a_line() {
        let x = linspace(1.0, 21);
        assert!((trapz(&x, &x) - 0.5).abs() < 1e-15);
        assert!((trapz(&[1.0; 21], &x) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn rounding_is_half_to_even_and_missing_frames_fail() {
        let gt = vec![BBox::new(10.0, 10.0, 20.0, 20.0); 2];
        // 10.5 rounds to 10: a perfect match after rounding.
        let c = sequence(&gt, &[gt[0], BBox::new(10.5, 9.5, 20.0, 20.0)]).unwrap();
        assert_eq!(c.success[20], 0.0);
        assert_eq!(c.success[19], 1.0);
        let c = sequence(&gt, &gt[..1]).unwrap();
        assert_eq!(c.success[0], 0.5);
    }
}
