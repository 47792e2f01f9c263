//! What a tracked frame gives: per object, the result; per frame, the time
//! each part of the step took.

use crate::policy::MaskChoice;
use crate::stream::StreamFrame;
use crate::tracker::ObjectId;
use candle_core::Tensor;
use sam2::FrameMask;
use samosa_geometry::BBox;

/// What one frame gave for one object.
#[derive(Debug, Clone)]
pub struct FrameResult {
    /// The object (1 in a one-object run).
    pub object: ObjectId,
    /// 0-based index of the frame since `init`.
    pub frame_idx: usize,
    /// The object's box in frame pixels; `None` when judged absent or the mask is empty.
    pub bbox: Option<BBox>,
    /// The mask at frame size.
    pub mask: FrameMask,
    /// The low-res mask logits it was made from, `[256, 256]` (absent objects:
    /// [`sam2::NO_OBJ_SCORE`]; for overlap decisions and parity checks).
    pub low_res: Tensor,
    /// Predicted IoU of each candidate and which one was kept.
    pub candidate_iou: Vec<f32>,
    /// Index of the kept candidate.
    pub chosen: usize,
    /// Object-score logit of the frame.
    pub object_score_logit: f32,
    /// The object is judged present (object score logit > `min_obj_score_logits`).
    pub present: bool,
    /// What the mask policy decided and why (boxes in the 1024² model space).
    pub choice: MaskChoice,
    /// The motion predictor's box for this frame in frame pixels, when it had one.
    pub predicted_box: Option<BBox>,
    /// The frames whose memories this frame attended to (the prompted one
    /// included), in attention order; empty for the prompted frame.
    pub memories: Vec<usize>,
    /// The box a result file gets for this frame, in the configured convention
    /// ([`TrackerConfig::output`](crate::TrackerConfig::output)): the given box or the mask's on the prompted
    /// frame; `None` (written `0,0,0,0`) when absent or empty.
    pub output_box: Option<BBox>,
    /// What the policies read on this frame, as a stream line (with
    /// [`TrackerConfig::record_stream`](crate::TrackerConfig::record_stream)).
    pub stream: Option<StreamFrame>,
    /// Where the frame's time went (tracked frames; zeros for the prompted one).
    pub times: StepTimes,
}

/// Seconds spent in each part of a track step (wall clock; on CUDA/Metal the
/// device is synchronized at the end of each part, so that each part's time is
/// its own work's).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTimes {
    /// Resizing and normalizing the frame.
    pub preprocess: f64,
    /// Hiera and the FPN neck.
    pub image_encoder: f64,
    /// Memory selection, memory attention, prompt encoder and mask decoder.
    pub memory_attention_and_decoder: f64,
    /// Candidate boxes and the mask policy (SAMURAI's filter, SAMOSA's MP and EDRM).
    pub policy: f64,
    /// Object pointer and the new memory (memory encoder).
    pub memory_encoder: f64,
    /// Hole filling and the frame-size mask.
    pub postprocess: f64,
}

impl StepTimes {
    /// The whole step.
    pub fn total(&self) -> f64 {
        self.preprocess
            + self.image_encoder
            + self.memory_attention_and_decoder
            + self.policy
            + self.memory_encoder
            + self.postprocess
    }
}
