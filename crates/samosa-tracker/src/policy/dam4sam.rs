//! SAM2.1++ (DAM4SAM, Videnovic et al., CVPR 2025): the `dam4sam` method's
//! memory. The mask is SAM 2.1's (highest predicted IoU, [`super::Sam21`]);
//! what changes is which frames the memory holds and which of them a frame
//! attends to:
//!
//! - **DRM**, the distractor-resolving memory: the first prompted frame and
//!   the tracked frames admitted by [`Dam4SamMemory::admit`]'s rules (a
//!   confident mask of a stable size whose alternative candidates point at
//!   something else, a distractor), stored as conditioning frames. A frame
//!   attends to at most `max_drm_in_attn` of them: the latest before the
//!   previous frame, the first prompted one, then the closest others.
//! - **RAM**, the recent-appearance memory: the latest frame where the object
//!   was seen, then every `ram_stride`-th frame before it where it was seen,
//!   filling the `num_maskmem` slots the DRM leaves.
//!
//! Object pointers come from the selected DRM frames and the previous
//! `max_obj_ptrs − 1` frames where the object was seen, their temporal
//! encoding normalized by the frames seen so far. Every rule and the order
//! of the memories (and so their temporal encodings) follow the published
//! `dam4sam_tracker.py` and its `sam2_base.py`, `sam2_utils.py`; where ours is
//! more general (an object first prompted on a later frame stands where their
//! code hard-codes frame 0) it says so.

use super::{Admission, FrameOutcome, MemoryPolicy, MemorySelection, PolicyResult};
use crate::bank::{FrameRecord, MemoryBank};
use crate::config::Dam4SamConfig;
use samosa_geometry::{largest_component, vot_mask_rectangle, vot_rectangle_overlap};
use std::collections::VecDeque;

/// DAM4SAM's memory of one object.
#[derive(Debug, Clone)]
pub struct Dam4SamMemory {
    cfg: Dam4SamConfig,
    num_maskmem: usize,
    max_obj_ptrs: usize,
    /// Chosen-mask sizes (frame pixels) of the latest `size_window` tracked frames.
    sizes: VecDeque<usize>,
    /// Tracked frames seen (the published `len(object_sizes)`).
    tracked: usize,
    /// The frame last admitted to the DRM.
    last_added: Option<usize>,
    /// Admitted frames still held as conditioning frames, oldest first.
    drm: VecDeque<usize>,
}

impl Dam4SamMemory {
    /// The rules of `cfg` on a model with `num_maskmem` memories and
    /// `max_obj_ptrs_in_encoder` pointers (SAM 2.1: 7, 16).
    pub fn new(cfg: Dam4SamConfig, num_maskmem: usize, max_obj_ptrs_in_encoder: usize) -> Self {
        Self {
            cfg,
            num_maskmem,
            max_obj_ptrs: max_obj_ptrs_in_encoder,
            sizes: VecDeque::new(),
            tracked: 0,
            last_added: None,
            drm: VecDeque::new(),
        }
    }

    /// The DRM frames attended to (`select_closest_cond_frames` of SAM2.1++), in
    /// the published order: the latest before `current − 1`, the first prompted
    /// frame, then the closest others (the previous frame excluded: it is the
    /// RAM's), up to `max_drm_in_attn`.
    pub fn select_drm(&self, current: usize, bank: &MemoryBank) -> Vec<usize> {
        let cond: Vec<usize> = bank.conditioning().map(|r| r.frame_idx).collect();
        let mut selected = Vec::with_capacity(self.cfg.max_drm_in_attn);
        if let Some(&before) = cond.iter().rev().find(|&&t| t + 1 < current) {
            selected.push(before);
        }
        if let Some(first) = bank.prompted().map(|r| r.frame_idx) {
            if !selected.contains(&first) {
                selected.push(first);
            }
        }
        let remain = self.cfg.max_drm_in_attn.saturating_sub(selected.len());
        let mut others: Vec<usize> = cond
            .iter()
            .copied()
            .filter(|t| !selected.contains(t) && t + 1 != current)
            .collect();
        // stable: equally close frames in frame order
        others.sort_by_key(|&t| t.abs_diff(current));
        selected.extend(others.into_iter().take(remain));
        selected
    }

    /// The RAM's frames, one per slot (`None`: no frame for it), with the frame
    /// index each slot ended its search at (the published code sorts on it).
    fn select_ram(
        &self,
        current: usize,
        bank: &MemoryBank,
        selected: &[usize],
    ) -> Vec<(i64, Option<usize>)> {
        let slots = self.num_maskmem.saturating_sub(selected.len());
        let stride = self.cfg.ram_stride as i64;
        let seen = |r: Option<&FrameRecord>| r.is_some_and(|r| r.mask_pixels >= 1);
        let usable = |f: i64| {
            f >= 0 && seen(bank.get_tracked(f as usize)) && !selected.contains(&(f as usize))
        };
        // the search for a frame where the object was seen, `step` frames at a time
        let search = |mut f: i64, step: i64| -> (i64, Option<usize>) {
            loop {
                f -= step;
                if f <= 0 {
                    return (f, None);
                }
                if usable(f) {
                    return (f, Some(f as usize));
                }
            }
        };
        let mut out = Vec::with_capacity(slots);
        let mut prev = current as i64 - 1;
        for i in 0..slots {
            let (f, frame) = if i == 0 {
                let record = if prev >= 0 && bank.is_conditioning(prev as usize) {
                    bank.get_conditioning(prev as usize)
                } else if prev >= 0 {
                    bank.get_tracked(prev as usize)
                } else {
                    None
                };
                if prev >= 0 && seen(record) && !selected.contains(&(prev as usize)) {
                    (prev, Some(prev as usize))
                } else {
                    search(prev, 1)
                }
            } else if prev >= 0 {
                let f = (prev - 1).div_euclid(stride) * stride;
                if usable(f) {
                    (f, Some(f as usize))
                } else {
                    search(f, stride)
                }
            } else {
                (prev, None)
            };
            prev = f;
            out.push((f, frame));
        }
        out
    }

    /// The pointers' frames: the selected DRM frames up to `current`, then the
    /// previous `min(current + 1, max_obj_ptrs) − 1` frames where the object
    /// was seen (a DRM frame counts there only if it was not selected).
    fn pointers(&self, current: usize, bank: &MemoryBank, selected: &[usize]) -> Vec<usize> {
        let mut pointers: Vec<usize> = selected.iter().copied().filter(|&t| t <= current).collect();
        let max_ptrs = (current + 1).min(self.max_obj_ptrs);
        for distance in 1..max_ptrs {
            let Some(t) = current.checked_sub(distance) else {
                break;
            };
            let record = bank
                .get_tracked(t)
                .or_else(|| bank.get_conditioning(t).filter(|_| !selected.contains(&t)));
            if record.is_some_and(|r| r.mask_pixels >= 1) {
                pointers.push(t);
            }
        }
        pointers
    }

    /// Whether the frame passes the first test: a confident mask, a size within
    /// the ratio of the recent median, enough frames since the last admission.
    fn confident_and_stable(&mut self, frame: &FrameOutcome) -> bool {
        let n = frame.mask.area();
        self.sizes.push_back(n);
        if self.sizes.len() > self.cfg.size_window {
            self.sizes.pop_front();
        }
        self.tracked += 1;
        let ratio = if self.tracked > 1 && n >= 1 {
            let recent: Vec<usize> = self.sizes.iter().copied().filter(|&s| s >= 1).collect();
            let tail = &recent[recent.len().saturating_sub(self.cfg.size_median_of)..];
            n as f64 / median(tail)
        } else {
            -1.0
        };
        // the published code compares numpy float32 scores with Python floats
        // under numpy 1.26 (its pin): in float64
        let iou = f64::from(frame.iou[super::argmax(frame.iou)]);
        let spaced = self.last_added.is_none_or(|last| {
            frame.frame_idx as i64 - last as i64 > self.cfg.min_frames_between as i64
        });
        iou > self.cfg.min_iou
            && ratio >= self.cfg.size_ratio_min
            && ratio <= self.cfg.size_ratio_max
            && n >= 1
            && spaced
    }

    /// Whether an alternative candidate points at something besides the chosen
    /// mask: each alternative (at frame size) outside the chosen mask, its
    /// largest 8-connected part joined to the chosen mask, boxed; the frame
    /// is admitted when one such box overlaps the chosen mask's box by at most
    /// `max_alternative_overlap`.
    fn has_distractor(&self, frame: &FrameOutcome) -> PolicyResult<bool> {
        let m = frame.mask;
        let (w, h) = (m.width, m.height);
        let chosen_rect = vot_mask_rectangle(&m.pixels, w, h);
        let best = super::argmax(frame.iou);
        let mut least: Option<f64> = None;
        for k in (0..frame.iou.len()).filter(|&k| k != best) {
            let low = frame.low_res.narrow(1, k, 1)?.squeeze(1)?.squeeze(0)?;
            let alt = sam2::logits_to_frame_mask(&low, w, h, 0)?;
            let outside: Vec<bool> = alt
                .pixels
                .iter()
                .zip(&m.pixels)
                .map(|(&a, &c)| a && !c)
                .collect();
            if !outside.iter().any(|&p| p) {
                continue;
            }
            let joined: Vec<bool> = largest_component(&outside, w, h)
                .into_iter()
                .zip(&m.pixels)
                .map(|(a, &c)| a || c)
                .collect();
            let overlap = vot_rectangle_overlap(chosen_rect, vot_mask_rectangle(&joined, w, h));
            least = Some(least.map_or(overlap, |l: f64| l.min(overlap)));
        }
        Ok(least.is_some_and(|l| l <= self.cfg.max_alternative_overlap))
    }
}

/// The median as numpy's: the mean of the two middle values of an even count.
fn median(values: &[usize]) -> f64 {
    let mut v = values.to_vec();
    v.sort_unstable();
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2] as f64
    } else {
        (v[n / 2 - 1] as f64 + v[n / 2] as f64) / 2.0
    }
}

impl MemoryPolicy for Dam4SamMemory {
    fn select(&self, current: usize, bank: &MemoryBank) -> MemorySelection {
        let selected = self.select_drm(current, bank);
        // DRM frames sort first (key 0), then the RAM slots by the frame each
        // ended at; a memory's temporal position is its place in that order
        let mut order: Vec<(i64, Option<usize>)> = selected.iter().map(|&f| (0, Some(f))).collect();
        order.extend(self.select_ram(current, bank, &selected));
        order.sort_by_key(|&(key, _)| key);
        let memories = order
            .iter()
            .enumerate()
            .filter_map(|(place, &(key, frame))| {
                frame.map(|f| (f, if key == 0 { 0 } else { place }))
            })
            .collect();
        MemorySelection {
            memories,
            pointers: self.pointers(current, bank, &selected),
            num_frames: Some(current + 1),
        }
    }

    fn history_len(&self) -> usize {
        self.max_obj_ptrs.saturating_sub(1).max(1)
    }

    fn archive_len(&self) -> usize {
        // `maintain` prunes it to num_maskmem frames after every frame
        self.num_maskmem + 1
    }

    fn keep(&self, record: &FrameRecord) -> bool {
        record.mask_pixels >= 1
    }

    fn admit(&mut self, frame: &FrameOutcome) -> PolicyResult<Admission> {
        if !frame.multimask {
            return Ok(Admission::Recent);
        }
        if self.confident_and_stable(frame) && self.has_distractor(frame)? {
            self.last_added = Some(frame.frame_idx);
            self.drm.push_back(frame.frame_idx);
            return Ok(Admission::Conditioning);
        }
        Ok(Admission::Recent)
    }

    fn maintain(&mut self, bank: &mut MemoryBank) {
        // a frame attends to the previous frame, the latest DRM frame before it
        // and the closest others: older admitted frames are never picked again
        while self.drm.len() > self.cfg.max_drm_in_attn + 1 {
            let old = self.drm.pop_front().expect("non-empty");
            bank.remove_conditioning(old);
        }
        // the RAM searches back for the latest frame where the object was
        // seen, then every stride-th such frame: keep the latest archived one
        // and the latest num_maskmem − 1 archived stride-th ones
        let stride = self.cfg.ram_stride;
        let newest = bank.archive().next_back().map(|r| r.frame_idx);
        let strided: Vec<usize> = bank
            .archive()
            .rev()
            .filter(|r| r.frame_idx % stride == 0)
            .take(self.num_maskmem - 1)
            .map(|r| r.frame_idx)
            .collect();
        bank.retain_archive(|r| Some(r.frame_idx) == newest || strided.contains(&r.frame_idx));
    }

    fn reset(&mut self) {
        self.sizes.clear();
        self.tracked = 0;
        self.last_added = None;
        self.drm.clear();
    }
}
