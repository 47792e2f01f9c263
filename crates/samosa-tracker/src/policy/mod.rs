//! The decisions a tracking method makes, behind two small traits: which
//! candidate mask a frame keeps ([`MaskPolicy`]) and which stored frames the
//! next frame attends to ([`MemoryPolicy`]). One module per method.

mod dam4sam;
mod sam21;
mod samosa;
mod samurai;

pub use dam4sam::Dam4SamMemory;
pub use sam21::Sam21;
pub use samosa::frame_scores;
pub use samosa::{SamosaMask, TambMemory};
pub use samurai::SamuraiMask;

use crate::bank::{FrameRecord, MemoryBank};
use candle_core::Tensor;
use sam2::FrameMask;
use samosa_geometry::BBox;

/// The candidates of one frame, as a policy sees them.
#[derive(Debug, Clone, Copy)]
pub struct CandidateView<'a> {
    /// The frame's index.
    pub frame_idx: usize,
    /// Whether the frame chooses among the multimask candidates (every tracked
    /// frame; prompted frames with at most one click).
    pub multimask: bool,
    /// SAM's predicted IoU of each candidate (S_IoU).
    pub iou: &'a [f32],
    /// Each candidate mask's box in the 1024² model space (`None`: empty mask);
    /// empty for a policy whose [`MaskPolicy::reads_boxes`] is false.
    pub boxes: &'a [Option<BBox>],
    /// Object-score logit of the frame.
    pub object_score_logit: f32,
    /// Low-res logits of the candidates, `[1, M, 256, 256]`, when available.
    pub masks: Option<&'a Tensor>,
    /// The memory-conditioned image feature the decoder read, `[1, 256, 64, 64]`.
    pub conditioned_feature: Option<&'a Tensor>,
    /// The candidates' masks upsampled (bilinear) to the model's 1024² space and
    /// binarized, row-major, for a policy whose [`MaskPolicy::reads_hires_masks`]
    /// is true (the published EDRM's mask IoU).
    pub hires_masks: Option<&'a [Vec<bool>]>,
}

/// A mask policy's decision on one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MaskChoice {
    /// Index into the candidates.
    pub index: usize,
    /// The motion predictor's box for this frame (model space), when it had one.
    pub predicted_box: Option<BBox>,
    /// S_m of the chosen candidate: IoU with `predicted_box` (SAMURAI: with the
    /// Kalman filter's box).
    pub motion_score: Option<f32>,
    /// EDRM flagged an error on this frame.
    pub error_flagged: bool,
    /// EDRM overrode the choice with a candidate matching the target prototype.
    pub recovered: bool,
}

impl MaskChoice {
    /// A plain choice of candidate `index`.
    pub fn index(index: usize) -> Self {
        Self {
            index,
            ..Self::default()
        }
    }
}

/// A policy's failure: a tensor it reads (masks, features) cannot be read.
pub type PolicyResult<T> = Result<T, candle_core::Error>;

/// Chooses the mask a frame keeps.
pub trait MaskPolicy: Send {
    /// Called once per tracked frame.
    fn choose(&mut self, cand: &CandidateView, bank: &MemoryBank) -> PolicyResult<MaskChoice>;
    /// Told the prompted frame's candidates and the one kept.
    fn on_prompt(&mut self, _cand: &CandidateView, _chosen: usize) -> PolicyResult<()> {
        Ok(())
    }
    /// Forgets everything (a new video).
    fn reset(&mut self) {}
    /// Whether `choose` reads the candidates' boxes (they cost a 1024² upsampling
    /// of each candidate mask per frame).
    fn reads_boxes(&self) -> bool {
        true
    }
    /// Whether `choose` reads [`CandidateView::hires_masks`].
    fn reads_hires_masks(&self) -> bool {
        false
    }
}

/// Which stored frames the next frame attends to.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MemorySelection {
    /// `(frame_idx, t_pos)` of the spatial memories, in attention order; `t_pos` 0 for
    /// the prompted frame, 1 (oldest) ..= `num_maskmem − 1` (most recent) otherwise.
    pub memories: Vec<(usize, usize)>,
    /// Frames whose object pointers are used, in attention order.
    pub pointers: Vec<usize>,
    /// The video length the pointers' temporal encoding is normalized by, where
    /// the method fixes it (DAM4SAM's streaming predictor counts the frames
    /// seen so far); `None`: the run's own.
    pub num_frames: Option<usize>,
}

/// A tracked frame's outcome, as a memory policy sees it when deciding where
/// the frame's memory goes ([`MemoryPolicy::admit`]).
#[derive(Debug, Clone, Copy)]
pub struct FrameOutcome<'a> {
    /// The frame's index.
    pub frame_idx: usize,
    /// Whether the frame chose among the multimask candidates.
    pub multimask: bool,
    /// SAM's predicted IoU of each candidate.
    pub iou: &'a [f32],
    /// The candidate kept.
    pub chosen: usize,
    /// Low-res logits of the candidates, `[1, M, 256, 256]`.
    pub low_res: &'a Tensor,
    /// The frame's output mask at frame size.
    pub mask: &'a FrameMask,
}

/// Where a tracked frame's memory goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Among the recent frames (every method's default).
    Recent,
    /// Kept as a conditioning frame: its memory encoded from the binarized
    /// mask, as a prompted frame's is (DAM4SAM's distractor-resolving memory).
    Conditioning,
}

/// Which stored memories and object pointers a frame attends to.
pub trait MemoryPolicy: Send {
    /// The selection for frame `current`, from what `bank` holds.
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection;
    /// How many recent frames the bank must keep for this policy.
    fn history_len(&self) -> usize;
    /// How many older frames the bank keeps when [`Self::keep`] accepts them
    /// (the ones a walk back in time may still pick).
    fn archive_len(&self) -> usize {
        0
    }
    /// Whether a frame leaving the recent window may still be picked later.
    fn keep(&self, _record: &FrameRecord) -> bool {
        false
    }
    /// Where a tracked frame's memory goes, once its mask is chosen.
    fn admit(&mut self, _frame: &FrameOutcome) -> PolicyResult<Admission> {
        Ok(Admission::Recent)
    }
    /// Called after each frame entered the bank: drops what the policy will
    /// never pick again (bounding what [`Self::keep`] and
    /// [`Admission::Conditioning`] hold).
    fn maintain(&mut self, _bank: &mut MemoryBank) {}
    /// Forgets everything (a new video, or the object removed).
    fn reset(&mut self) {}
}

/// Index of the largest value, the first one on ties (as `torch.argmax`).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[best] {
            best = i;
        }
    }
    best
}
