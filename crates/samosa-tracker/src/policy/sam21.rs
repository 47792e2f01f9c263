//! SAM 2.1's own rules: the `sam2.1` method.

use super::{
    argmax, CandidateView, MaskChoice, MaskPolicy, MemoryPolicy, MemorySelection, PolicyResult,
};
use crate::bank::MemoryBank;

/// SAM 2.1's rules: the candidate with the highest predicted IoU; every
/// conditioning frame (`max_cond_frames_in_attn = −1`) plus the previous
/// `num_maskmem − 1` tracked frames as memories (`t_pos` = 7 − distance); the
/// pointers of the conditioning frames up to the current one plus those of the
/// previous `max_obj_ptrs − 1` tracked frames.
#[derive(Debug, Clone)]
pub struct Sam21 {
    /// Memories attended to: the prompted frame plus `num_maskmem − 1` recent ones (7).
    pub num_maskmem: usize,
    /// Object pointers attended to (16).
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
    fn choose(&mut self, cand: &CandidateView, _bank: &MemoryBank) -> PolicyResult<MaskChoice> {
        Ok(MaskChoice::index(if cand.multimask {
            argmax(cand.iou)
        } else {
            0
        }))
    }

    fn reads_boxes(&self) -> bool {
        false
    }
}

impl MemoryPolicy for Sam21 {
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection {
        let mut sel = MemorySelection {
            memories: conditioning_memories(bank),
            ..MemorySelection::default()
        };
        for t_pos in 1..self.num_maskmem {
            let distance = self.num_maskmem - t_pos;
            if let Some(f) = current.checked_sub(distance) {
                if !bank.is_conditioning(f) && bank.get(f).is_some() {
                    sel.memories.push((f, t_pos));
                }
            }
        }
        sel.pointers = self.pointers(current, bank);
        sel
    }

    fn history_len(&self) -> usize {
        (self.num_maskmem - 1).max(self.max_obj_ptrs.saturating_sub(1))
    }
}

/// Every conditioning frame as a memory with `t_pos` 0, in frame order (SAM 2.1
/// attends to all of them; so do SAMURAI and SAMOSA).
pub(crate) fn conditioning_memories(bank: &MemoryBank) -> Vec<(usize, usize)> {
    bank.conditioning().map(|r| (r.frame_idx, 0)).collect()
}

impl Sam21 {
    /// SAM 2.1's pointers: the conditioning frames' up to the current one
    /// (`only_obj_ptrs_in_the_past_for_eval`), then the previous `max_obj_ptrs − 1`
    /// tracked frames' (also used by SAMURAI and SAMOSA).
    pub fn pointers(&self, current: usize, bank: &MemoryBank) -> Vec<usize> {
        let mut pointers: Vec<usize> = bank
            .conditioning()
            .map(|r| r.frame_idx)
            .filter(|&f| f <= current)
            .collect();
        for distance in 1..self.max_obj_ptrs {
            if let Some(f) = current.checked_sub(distance) {
                if !bank.is_conditioning(f) && bank.get(f).is_some() {
                    pointers.push(f);
                }
            }
        }
        pointers
    }
}
