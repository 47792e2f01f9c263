//! What the tracker keeps between frames: the prompted frame's output and the
//! outputs of the most recent frames, no more than the policy can still use.

use sam2::FrameOutput;
use samosa_geometry::BBox;
use std::collections::VecDeque;

/// One processed frame as later frames may need it.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    pub frame_idx: usize,
    pub output: FrameOutput,
    /// The chosen mask's box in the 1024² model space (`None`: empty mask).
    pub model_box: Option<BBox>,
}

/// The prompted frame plus a window of the latest frames, oldest first.
#[derive(Debug, Default)]
pub struct MemoryBank {
    pub prompted: Option<FrameRecord>,
    recent: VecDeque<FrameRecord>,
    capacity: usize,
}

impl MemoryBank {
    /// A bank keeping at most `capacity` frames besides the prompted one.
    pub fn new(capacity: usize) -> Self {
        Self {
            prompted: None,
            recent: VecDeque::with_capacity(capacity + 1),
            capacity,
        }
    }

    pub fn clear(&mut self) {
        self.prompted = None;
        self.recent.clear();
    }

    pub fn push(&mut self, record: FrameRecord) {
        if self.capacity == 0 {
            return;
        }
        if self.recent.len() == self.capacity {
            self.recent.pop_front();
        }
        self.recent.push_back(record);
    }

    /// Recent (non-prompted) frames, oldest first.
    pub fn recent(&self) -> impl DoubleEndedIterator<Item = &FrameRecord> + ExactSizeIterator {
        self.recent.iter()
    }

    /// The record of `frame_idx`, prompted or recent.
    pub fn get(&self, frame_idx: usize) -> Option<&FrameRecord> {
        if let Some(p) = &self.prompted {
            if p.frame_idx == frame_idx {
                return Some(p);
            }
        }
        self.recent.iter().rev().find(|r| r.frame_idx == frame_idx)
    }

    pub fn len(&self) -> usize {
        self.recent.len() + usize::from(self.prompted.is_some())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes held in tensors (memory features, position encodings, pointers, masks).
    pub fn tensor_bytes(&self) -> usize {
        let one = |r: &FrameRecord| {
            let o = &r.output;
            [
                &o.memory_features,
                &o.memory_pos_enc,
                &o.obj_ptr,
                &o.low_res,
            ]
            .iter()
            .map(|t| t.elem_count() * t.dtype().size_in_bytes())
            .sum::<usize>()
        };
        self.prompted
            .iter()
            .chain(self.recent.iter())
            .map(one)
            .sum()
    }
}
