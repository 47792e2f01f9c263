//! SAMURAI (Yang et al., 2024) as a baseline row: a Kalman filter on the chosen
//! boxes weighs the candidates once tracking has been stable for a while; its
//! memory is the walk of `tamb` with gates only ([`tamb::TambConfig::samurai`],
//! used through [`super::TambMemory`]).

use super::{argmax, CandidateView, MaskChoice, MaskPolicy};
use crate::bank::MemoryBank;
use crate::config::SamuraiConfig;
use crate::selection::motion_scores;
use samosa_mp::{KalmanFilter, MotionPredictor};

/// SAMURAI's mask choice. Until `stable_frames_threshold` consecutive stable
/// frames (chosen S_IoU > `stable_ious_threshold`) the highest S_IoU is chosen
/// and fed to the filter; from then on `w·IoU(KF box, candidate) + (1 − w)·S_IoU`.
/// An unstable frame (S_IoU at or below the threshold; below it once the filter
/// weighs in, as in SAMURAI's code) resets the count, and the next frame
/// restarts the filter.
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

impl MaskPolicy for SamuraiMask {
    fn choose(&mut self, cand: &CandidateView, _bank: &MemoryBank) -> MaskChoice {
        if !cand.multimask {
            return MaskChoice::index(0);
        }
        if self.stable_frames == 0 {
            let best = argmax(cand.iou);
            self.kf.reset();
            match cand.boxes[best] {
                Some(b) => {
                    self.kf.observe(&b);
                    self.stable_frames = 1;
                }
                None => self.stable_frames = 0,
            }
            return MaskChoice::index(best);
        }
        if self.stable_frames < self.stable_frames_threshold {
            let best = argmax(cand.iou);
            match cand.boxes[best] {
                Some(b) if cand.iou[best] > self.stable_ious_threshold as f32 => {
                    self.kf.observe(&b);
                    self.stable_frames += 1;
                }
                _ => self.stable_frames = 0,
            }
            return MaskChoice::index(best);
        }
        let predicted = self.kf.predict().expect("the filter was started");
        let kf_ious = motion_scores(&predicted, cand.boxes);
        let w = self.kf_score_weight;
        let weighted: Vec<f32> = kf_ious
            .iter()
            .zip(cand.iou)
            .map(|(&k, &s)| (w * k as f64 + (1.0 - w) * s as f64) as f32)
            .collect();
        let best = argmax(&weighted);
        match cand.boxes[best] {
            Some(b) if cand.iou[best] >= self.stable_ious_threshold as f32 => self.kf.observe(&b),
            _ => self.stable_frames = 0,
        }
        MaskChoice {
            index: best,
            predicted_box: Some(predicted),
            motion_score: Some(kf_ious[best]),
            ..MaskChoice::default()
        }
    }

    fn reset(&mut self) {
        self.kf.reset();
        self.stable_frames = 0;
    }
}
