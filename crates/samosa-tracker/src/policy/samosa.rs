//! SAMOSA (the paper's Method section): the motion predictor guides the mask
//! choice (Eq. 5, [`crate::selection`]), EDRM may override it ([`edrm`]), and
//! TAMB picks the memories ([`tamb`]).

use super::{
    argmax, CandidateView, MaskChoice, MaskPolicy, MemoryPolicy, MemorySelection, PolicyResult,
    Sam21,
};
use crate::bank::{FrameRecord, MemoryBank};
use crate::config::{HistoryRule, SelectionConfig};
use crate::features::pooled_features_with;
use crate::selection::{selection_scores, Guidance, MotionGuide};
use edrm::{Edrm, Mode, Observation};
use tamb::{FrameScores, TambConfig};

/// SAMOSA's mask choice: MP-guided selection (when `select_with_motion`), then
/// EDRM (when given). The motion guide also runs without MP-guided selection
/// when TAMB needs the motion score.
pub struct SamosaMask {
    selection: SelectionConfig,
    select_with_motion: bool,
    guide: Option<MotionGuide>,
    edrm: Option<Edrm>,
}

impl SamosaMask {
    /// The policy from its parts: Eq. 5's weights, whether the motion term chooses, the motion guide, EDRM.
    pub fn new(
        selection: SelectionConfig,
        select_with_motion: bool,
        guide: Option<MotionGuide>,
        edrm: Option<Edrm>,
    ) -> Self {
        Self {
            selection,
            select_with_motion,
            guide,
            edrm,
        }
    }

    /// The error detector, when on.
    pub fn edrm(&self) -> Option<&Edrm> {
        self.edrm.as_ref()
    }

    /// What EDRM sees of each candidate: its box, its pooled feature (a pooling
    /// failure is an error, not a missing feature), the 1024² mask for the
    /// published mask IoU, and the mask-choice score.
    fn observations(
        &self,
        cand: &CandidateView,
        scores: Option<&[f64]>,
    ) -> PolicyResult<Vec<Observation>> {
        let Some(edrm) = &self.edrm else {
            return Ok(Vec::new());
        };
        let pooled = match (cand.conditioned_feature, cand.masks) {
            (Some(f), Some(m)) => Some(pooled_features_with(f, m, edrm.config().pooling)?),
            _ => None,
        };
        let hires = cand
            .hires_masks
            .filter(|_| edrm.config().sigma_mask_iou > 0.0);
        Ok((0..cand.iou.len())
            .map(|i| Observation {
                bbox: cand.boxes[i],
                feature: pooled.as_ref().and_then(|p| p[i].clone()),
                mask: hires.and_then(|h| h.get(i).cloned()),
                score: scores.map(|s| s[i]),
            })
            .collect())
    }
}

impl MaskPolicy for SamosaMask {
    fn choose(&mut self, cand: &CandidateView, _bank: &MemoryBank) -> PolicyResult<MaskChoice> {
        if !cand.multimask {
            return Ok(MaskChoice::index(0));
        }
        let guidance = self.guide.as_mut().map(|g| g.guide(cand.boxes));
        let scores = match (&guidance, self.select_with_motion) {
            (
                Some(Guidance {
                    predicted: Some(p), ..
                }),
                true,
            ) => Some(selection_scores(&self.selection, p, cand.iou, cand.boxes)),
            _ => None,
        };
        let mp_choice = match &scores {
            Some(s) => first_max(s),
            None => argmax(cand.iou),
        };
        let mut choice = MaskChoice::index(mp_choice);
        if let Some(edrm) = &self.edrm {
            let predicted = guidance.as_ref().is_some_and(|g| g.predicted.is_some());
            // the published code tries to recover only once the history is full
            let hold = edrm.mode() == Mode::Recovery
                && !edrm.config().recover_without_prediction
                && !predicted;
            if !hold {
                let obs = self.observations(cand, scores.as_deref())?;
                let d = self.edrm.as_mut().expect("checked").step(mp_choice, &obs);
                choice.index = d.chosen;
                choice.error_flagged = d.flagged;
                choice.recovered = d.recovered;
            }
        }
        if let Some(g) = &guidance {
            choice.predicted_box = g.predicted;
            choice.motion_score = g.motion.as_ref().map(|m| m[choice.index]);
        }
        if let Some(guide) = self.guide.as_mut() {
            guide.observe(cand.iou[choice.index], cand.boxes[choice.index]);
        }
        Ok(choice)
    }

    /// Under the paper's history rule the prompted frame's box starts the motion
    /// history (the published code's starts at the first tracked frame). EDRM's
    /// prototype starts empty unless `edrm.include_prompted_frame` (the
    /// published code stores the prompted frame; the paper's preset does not:
    /// that feature is not memory-conditioned, so it is not comparable with those
    /// of tracked frames).
    fn on_prompt(&mut self, cand: &CandidateView, chosen: usize) -> PolicyResult<()> {
        self.reset();
        if let Some(g) = self.guide.as_mut() {
            if g.rule() == HistoryRule::Paper {
                g.observe(cand.iou[chosen], cand.boxes[chosen]);
            }
        }
        if self
            .edrm
            .as_ref()
            .is_some_and(|e| e.config().include_prompted_frame)
        {
            let obs = self.observations(cand, None)?;
            if let Some(o) = obs.get(chosen) {
                self.edrm.as_mut().expect("checked").init(o);
            }
        }
        Ok(())
    }

    fn reset(&mut self) {
        if let Some(g) = self.guide.as_mut() {
            g.reset();
        }
        if let Some(e) = self.edrm.as_mut() {
            e.reset();
        }
    }

    fn reads_hires_masks(&self) -> bool {
        self.edrm
            .as_ref()
            .is_some_and(|e| e.config().sigma_mask_iou > 0.0)
    }
}

/// Index of the largest score, the first on ties (as `torch.argmax`).
fn first_max(s: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in s.iter().enumerate() {
        if *v > s[best] {
            best = i;
        }
    }
    best
}

/// Memories by a `tamb` walk (TAMB, or SAMURAI's gates), object pointers as
/// SAM 2.1. The `k`-th most recent selected frame gets `t_pos` =
/// `num_maskmem − k`.
#[derive(Debug, Clone)]
pub struct TambMemory {
    /// The walk and its gates.
    pub tamb: TambConfig,
    /// Memory counts and SAM 2.1's pointers.
    pub sam21: Sam21,
}

impl TambMemory {
    /// Memories by `tamb`, pointers by `sam21`.
    pub fn new(tamb: TambConfig, sam21: Sam21) -> Self {
        Self { tamb, sam21 }
    }
}

/// What TAMB reads of a stored frame.
pub fn frame_scores(r: &FrameRecord) -> FrameScores {
    FrameScores {
        frame_idx: r.frame_idx,
        iou: r.output.iou,
        object_score_logit: r.output.object_score_logit,
        motion: r.motion_score,
    }
}

impl MemoryPolicy for TambMemory {
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection {
        let mut sel = MemorySelection {
            memories: super::sam21::conditioning_memories(bank),
            ..MemorySelection::default()
        };
        let stored: Vec<FrameScores> = bank
            .unprompted()
            .filter(|r| r.frame_idx < current)
            .map(frame_scores)
            .collect();
        let mut cfg = self.tamb.clone();
        cfg.num_memories = cfg.num_memories.min(self.sam21.num_maskmem - 1);
        let chosen = cfg.select(current, &stored);
        let n = chosen.len();
        for (k, f) in chosen.into_iter().enumerate() {
            // oldest first: the most recent (k = n − 1) gets num_maskmem − 1
            sel.memories.push((f, self.sam21.num_maskmem - (n - k)));
        }
        sel.pointers = self.sam21.pointers(current, bank);
        sel
    }

    fn history_len(&self) -> usize {
        self.sam21.history_len()
    }

    fn archive_len(&self) -> usize {
        self.tamb.candidates
    }

    fn keep(&self, record: &FrameRecord) -> bool {
        record.frame_idx >= self.tamb.min_frame && self.tamb.passes(&frame_scores(record))
    }
}
