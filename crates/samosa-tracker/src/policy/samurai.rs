//! SAMURAI (Yang et al., 2024) as a baseline row: a Kalman filter on the chosen
//! boxes weighs the candidates once tracking has been stable for a while; its
//! memory is the walk of `tamb` with gates only ([`tamb::TambConfig::samurai`],
//! used through [`super::TambMemory`]).

use super::{argmax, CandidateView, MaskChoice, MaskPolicy, PolicyResult};
use crate::bank::MemoryBank;
use crate::config::SamuraiConfig;
use samosa_geometry::BBox;
use samosa_mp::{KalmanFilter, MotionPredictor};

/// SAMURAI's mask choice. Until `stable_frames_threshold` consecutive stable
/// frames (chosen S_IoU > `stable_ious_threshold`) the highest S_IoU is chosen
/// and fed to the filter; from then on `w·IoU(KF box, candidate) + (1 − w)·S_IoU`
/// (in float32, as SAMURAI's code weighs its tensors). An unstable frame (S_IoU
/// at or below the threshold; below it once the filter weighs in, as in
/// SAMURAI's code) resets the count, and the next frame restarts the filter.
/// As in SAMURAI's code, an empty chosen mask is fed to the filter as the
/// `0,0,0,0` box (measured `[0, 0, 0, 1]`) when its S_IoU passes; the filter's
/// box is then taken as SAMURAI takes it, with signed width and height
/// (`samurai_iou` in this module).
pub struct SamuraiMask {
    kf_score_weight: f64,
    stable_frames_threshold: usize,
    stable_ious_threshold: f64,
    kf: KalmanFilter,
    stable_frames: usize,
}

impl SamuraiMask {
    /// `kf_score_weight`: w (SAMURAI: 0.25, 0.15 for the large model).
    pub fn new(cfg: &SamuraiConfig, kf_score_weight: f64) -> Self {
        Self {
            kf_score_weight,
            stable_frames_threshold: cfg.stable_frames_threshold,
            stable_ious_threshold: cfg.stable_ious_threshold,
            kf: KalmanFilter::default(),
            stable_frames: 0,
        }
    }

    /// Consecutive stable frames so far.
    pub fn stable_frames(&self) -> usize {
        self.stable_frames
    }
}

/// SAMURAI's `KalmanFilter._compute_iou` of the filter's box `p` and a
/// candidate's box `b`: the intersection clamped at 0, the union from the
/// signed areas `(x1 − x0)(y1 − y0)`, 0 when the union is 0. Equal to
/// [`BBox::iou`] for boxes of positive size; after an empty mask has been
/// measured the filter's width and height can both be negative, and their
/// product counts as a positive area (the published code's behaviour, kept;
/// replay fixtures `tests/fixtures/published`).
pub fn samurai_iou(p: &BBox, b: &BBox) -> f64 {
    let (px1, py1) = (p.x + p.w, p.y + p.h);
    let (bx1, by1) = (b.x + b.w, b.y + b.h);
    let iw = (px1.min(bx1) - p.x.max(b.x)).max(0.0);
    let ih = (py1.min(by1) - p.y.max(b.y)).max(0.0);
    let inter = iw * ih;
    let union = p.w * p.h + b.w * b.h - inter;
    if union != 0.0 {
        inter / union
    } else {
        0.0
    }
}

impl MaskPolicy for SamuraiMask {
    fn choose(&mut self, cand: &CandidateView, _bank: &MemoryBank) -> PolicyResult<MaskChoice> {
        if !cand.multimask {
            return Ok(MaskChoice::index(0));
        }
        let box_of = |i: usize| cand.boxes[i].unwrap_or(BBox::ZERO);
        let gate = self.stable_ious_threshold as f32;
        if self.stable_frames == 0 {
            let best = argmax(cand.iou);
            self.kf.reset();
            self.kf.observe(&box_of(best));
            self.stable_frames = 1;
            return Ok(MaskChoice::index(best));
        }
        if self.stable_frames < self.stable_frames_threshold {
            let best = argmax(cand.iou);
            if cand.iou[best] > gate {
                self.kf.observe(&box_of(best));
                self.stable_frames += 1;
            } else {
                self.stable_frames = 0;
            }
            return Ok(MaskChoice::index(best));
        }
        let Some(predicted) = self.kf.predict_signed() else {
            // the filter could not be started: start again on this frame
            self.stable_frames = 0;
            return self.choose(cand, _bank);
        };
        let kf_ious: Vec<f32> = cand
            .boxes
            .iter()
            .map(|b| b.map_or(0.0, |b| samurai_iou(&predicted, &b) as f32))
            .collect();
        let w = self.kf_score_weight;
        let (wk, ws) = (w as f32, (1.0 - w) as f32);
        let weighted: Vec<f32> = kf_ious
            .iter()
            .zip(cand.iou)
            .map(|(&k, &s)| wk * k + ws * s)
            .collect();
        let best = argmax(&weighted);
        if cand.iou[best] < gate {
            self.stable_frames = 0;
        } else {
            self.kf.observe(&box_of(best));
        }
        Ok(MaskChoice {
            index: best,
            predicted_box: Some(predicted),
            motion_score: Some(kf_ious[best]),
            ..MaskChoice::default()
        })
    }

    fn reset(&mut self) {
        self.kf.reset();
        self.stable_frames = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// After an empty mask was measured as `0,0,0,0` the filter's width and
    /// height can go negative (replay fixture airplane-10_seed1_60, frames
    /// 51-53); such a box overlaps nothing. For boxes of positive size the IoU
    /// is [`BBox::iou`].
    #[test]
    fn samurai_iou_of_signed_boxes() {
        let neg = BBox::new(10.0, 10.0, -4.0, -4.0);
        let cand = BBox::new(4.0, 4.0, 4.0, 4.0);
        assert_eq!(samurai_iou(&neg, &cand), 0.0);
        let pos = BBox::new(5.0, 5.0, 4.0, 4.0);
        assert!((samurai_iou(&pos, &cand) - pos.iou(&cand)).abs() < 1e-12);
        assert_eq!(
            samurai_iou(&BBox::new(0.0, 0.0, 0.0, 0.0), &BBox::ZERO),
            0.0
        );
    }
}
