//! The decisions a tracking method makes, behind two small traits, and SAM 2.1's
//! own rules as the `sam2.1` method.

use crate::bank::MemoryBank;
use samosa_geometry::BBox;

/// The candidates of one tracked frame, as a policy sees them.
#[derive(Debug, Clone)]
pub struct CandidateView {
    pub frame_idx: usize,
    /// SAM's predicted IoU of each candidate.
    pub iou: Vec<f32>,
    /// Each candidate mask's box in the 1024² model space (`None`: empty mask).
    pub boxes: Vec<Option<BBox>>,
    pub object_score_logit: f32,
}

/// Chooses the mask a tracked frame keeps.
pub trait MaskPolicy: Send {
    /// Called once per tracked frame; returns an index into `cand.iou`.
    fn choose(&mut self, cand: &CandidateView, bank: &MemoryBank) -> usize;
    /// Told what the prompted frame's mask box was (model space).
    fn on_prompt(&mut self, _model_box: Option<BBox>) {}
    /// Forgets everything (a new video).
    fn reset(&mut self) {}
}

/// Which stored frames the next frame attends to.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MemorySelection {
    /// `(frame_idx, t_pos)` of the spatial memories, in attention order; `t_pos` 0 for
    /// the prompted frame, 1 (oldest) ..= `num_maskmem − 1` (previous frame) otherwise.
    pub memories: Vec<(usize, usize)>,
    /// Frames whose object pointers are used, in attention order.
    pub pointers: Vec<usize>,
}

pub trait MemoryPolicy: Send {
    /// The selection for frame `current`, from what `bank` holds.
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection;
    /// How many recent frames the bank must keep for this policy.
    fn history_len(&self) -> usize;
}

/// SAM 2.1's rules: the candidate with the highest predicted IoU; the prompted
/// frame plus the previous `num_maskmem − 1` frames as memories (`t_pos` = 7 −
/// distance); the prompted frame's pointer plus those of the previous
/// `max_obj_ptrs − 1` frames.
#[derive(Debug, Clone)]
pub struct Sam21 {
    pub num_maskmem: usize,
    pub max_obj_ptrs: usize,
}

impl Sam21 {
    /// `num_frames`: the video length when known; the reference never uses more
    /// pointers than frames.
    pub fn new(
        num_maskmem: usize,
        max_obj_ptrs_in_encoder: usize,
        num_frames: Option<usize>,
    ) -> Self {
        let max_obj_ptrs =
            num_frames.map_or(max_obj_ptrs_in_encoder, |n| n.min(max_obj_ptrs_in_encoder));
        Self {
            num_maskmem,
            max_obj_ptrs,
        }
    }
}

impl MaskPolicy for Sam21 {
    fn choose(&mut self, cand: &CandidateView, _bank: &MemoryBank) -> usize {
        argmax(&cand.iou)
    }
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

impl MemoryPolicy for Sam21 {
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection {
        let mut sel = MemorySelection::default();
        let prompted = bank.prompted.as_ref().map(|p| p.frame_idx);
        if let Some(p) = prompted {
            sel.memories.push((p, 0));
        }
        for t_pos in 1..self.num_maskmem {
            let distance = self.num_maskmem - t_pos;
            if let Some(f) = current.checked_sub(distance) {
                if Some(f) != prompted && bank.get(f).is_some() {
                    sel.memories.push((f, t_pos));
                }
            }
        }
        if let Some(p) = prompted {
            if p <= current {
                sel.pointers.push(p);
            }
        }
        for distance in 1..self.max_obj_ptrs {
            if let Some(f) = current.checked_sub(distance) {
                if Some(f) != prompted && bank.get(f).is_some() {
                    sel.pointers.push(f);
                }
            }
        }
        sel
    }

    fn history_len(&self) -> usize {
        (self.num_maskmem - 1).max(self.max_obj_ptrs.saturating_sub(1))
    }
}
