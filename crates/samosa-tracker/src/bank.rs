//! What the tracker keeps of one object between frames: its conditioning frames
//! (every frame that received a prompt, as the reference keeps them), the
//! outputs of the most recent frames, and an archive of older frames that the
//! memory policy may still pick; no more than the policy can use.

use sam2::FrameOutput;
use std::collections::{BTreeMap, VecDeque};

/// One processed frame as later frames may need it.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// The frame's index.
    pub frame_idx: usize,
    /// What the model left: chosen mask, pointer, memory.
    pub output: FrameOutput,
    /// S_m of the chosen mask (IoU with the motion predictor's box), when known.
    pub motion_score: Option<f32>,
    /// Pixels set in the frame's low-res output mask (holes filled as in the
    /// output): 0 where the object was not seen.
    pub mask_pixels: usize,
}

/// The conditioning frames, a window of the latest frames and an archive of older
/// ones, each oldest first (frame indices count frames in processing order).
#[derive(Debug, Default)]
pub struct MemoryBank {
    conditioning: BTreeMap<usize, FrameRecord>,
    recent: VecDeque<FrameRecord>,
    archive: VecDeque<FrameRecord>,
    capacity: usize,
    archive_capacity: usize,
}

impl MemoryBank {
    /// A bank keeping at most `capacity` recent frames besides the prompted one,
    /// and no archive.
    pub fn new(capacity: usize) -> Self {
        Self::with_archive(capacity, 0)
    }

    /// Also keeps up to `archive_capacity` frames that left the recent window and
    /// were accepted by the `keep` test of [`Self::push`].
    pub fn with_archive(capacity: usize, archive_capacity: usize) -> Self {
        Self {
            conditioning: BTreeMap::new(),
            recent: VecDeque::with_capacity(capacity + 1),
            archive: VecDeque::with_capacity(archive_capacity + 1),
            capacity,
            archive_capacity,
        }
    }

    /// Drops every frame (a new video).
    pub fn clear(&mut self) {
        self.conditioning.clear();
        self.recent.clear();
        self.archive.clear();
    }

    /// Adds a conditioning frame (a frame that received a prompt); a tracked
    /// output of the same frame is dropped (as the reference drops it from its
    /// non-conditioning outputs).
    pub fn add_conditioning(&mut self, record: FrameRecord) {
        let f = record.frame_idx;
        self.recent.retain(|r| r.frame_idx != f);
        self.archive.retain(|r| r.frame_idx != f);
        self.conditioning.insert(f, record);
    }

    /// Drops conditioning frame `frame_idx` (one a memory policy will no longer
    /// pick); `false` if it was not one.
    pub fn remove_conditioning(&mut self, frame_idx: usize) -> bool {
        self.conditioning.remove(&frame_idx).is_some()
    }

    /// Keeps only the archived frames `keep` accepts.
    pub fn retain_archive(&mut self, keep: impl FnMut(&FrameRecord) -> bool) {
        self.archive.retain(keep);
    }

    /// The archived frames (older than the recent window), oldest first.
    pub fn archive(&self) -> impl DoubleEndedIterator<Item = &FrameRecord> {
        self.archive.iter()
    }

    /// The conditioning frames, in frame order.
    pub fn conditioning(&self) -> impl DoubleEndedIterator<Item = &FrameRecord> {
        self.conditioning.values()
    }

    /// Whether `frame_idx` is a conditioning frame.
    pub fn is_conditioning(&self, frame_idx: usize) -> bool {
        self.conditioning.contains_key(&frame_idx)
    }

    /// The first conditioning frame (the prompted one of a single-prompt run).
    pub fn prompted(&self) -> Option<&FrameRecord> {
        self.conditioning.values().next()
    }

    /// Adds the latest frame; a frame leaving the window goes to the archive when
    /// `keep` accepts it.
    pub fn push_keeping(&mut self, record: FrameRecord, keep: impl Fn(&FrameRecord) -> bool) {
        if self.capacity == 0 {
            return;
        }
        if self.recent.len() == self.capacity {
            let old = self.recent.pop_front().expect("full");
            if self.archive_capacity > 0 && keep(&old) {
                if self.archive.len() == self.archive_capacity {
                    self.archive.pop_front();
                }
                self.archive.push_back(old);
            }
        }
        self.recent.push_back(record);
    }

    /// Adds the latest frame, archiving nothing.
    pub fn push(&mut self, record: FrameRecord) {
        self.push_keeping(record, |_| false);
    }

    /// Recent (non-conditioning) frames, oldest first.
    pub fn recent(&self) -> impl DoubleEndedIterator<Item = &FrameRecord> + ExactSizeIterator {
        self.recent.iter()
    }

    /// Every stored frame but the conditioning ones (archive, then recent), oldest first.
    pub fn unprompted(&self) -> impl DoubleEndedIterator<Item = &FrameRecord> {
        self.archive.iter().chain(self.recent.iter())
    }

    /// The record of `frame_idx`, wherever it is stored.
    pub fn get(&self, frame_idx: usize) -> Option<&FrameRecord> {
        if let Some(p) = self.conditioning.get(&frame_idx) {
            return Some(p);
        }
        self.unprompted().rev().find(|r| r.frame_idx == frame_idx)
    }

    /// The record of tracked (not conditioning) frame `frame_idx`.
    pub fn get_tracked(&self, frame_idx: usize) -> Option<&FrameRecord> {
        self.unprompted().rev().find(|r| r.frame_idx == frame_idx)
    }

    /// The record of conditioning frame `frame_idx`.
    pub fn get_conditioning(&self, frame_idx: usize) -> Option<&FrameRecord> {
        self.conditioning.get(&frame_idx)
    }

    /// Frames stored, the conditioning ones included.
    pub fn len(&self) -> usize {
        self.recent.len() + self.archive.len() + self.conditioning.len()
    }

    /// Whether no frame is stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes held in tensors (memory features, position encodings, pointers,
    /// masks); a tensor shared by several frames (the memory position encoding) is
    /// counted once.
    pub fn tensor_bytes(&self) -> usize {
        let mut seen = std::collections::HashSet::new();
        let mut bytes = 0;
        for r in self.conditioning().chain(self.unprompted()) {
            let o = &r.output;
            for t in [
                &o.memory_features,
                &o.memory_pos_enc,
                &o.obj_ptr,
                &o.low_res,
            ] {
                if seen.insert(t.id()) {
                    bytes += t.elem_count() * t.dtype().size_in_bytes();
                }
            }
        }
        bytes
    }
}
