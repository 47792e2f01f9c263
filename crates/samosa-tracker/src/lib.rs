//! A streaming tracker on SAM 2.1: `init(frame, box)`, then `step(frame)` once
//! per frame, in bounded memory; several objects with `init_objects`/`step_all`,
//! prompts on any frame with `add_prompt`, whole clips forward or backward with
//! [`track_clip`].
//!
//! The tracker runs the model; two small policies make the decisions the methods
//! differ in (see `src/policy/`): which candidate mask a frame keeps (`MaskPolicy`) and
//! which stored memories and object pointers a frame attends to (`MemoryPolicy`).
//! SAM 2.1's own rules are [`Sam21`]; SAMURAI's and SAMOSA's are in
//! `src/policy/` too, configured by one [`MethodConfig`] ([`Tracker::from_config`]).
//! The mask is chosen in `src/selection.rs` ([`choose_guided`], Eq. 5) and by
//! [`edrm`]; memories are picked by [`tamb`] ([`TambMemory`]).
//!
//! ```no_run
//! use samosa_tracker::{Method, MethodConfig, Tracker, TrackerConfig};
//! # fn main() -> anyhow::Result<()> {
//! // the program's choice, first thing in main: glibc keeps freed activations
//! // for the next frame (about 10% of a frame's time; see `keep_freed_memory`)
//! sam2_nn::kernels::keep_freed_memory();
//! let mut model = sam2::Sam2VideoModel::from_checkpoint("weights/sam2.1_hiera_tiny.pt", None, &candle_core::Device::Cpu)?;
//! // bf16 products where the CPU has them (the command line's `--precision auto`);
//! // the default is f32, the reference's numerics
//! model.set_precision(sam2::Precision::auto());
//! let method = MethodConfig::for_method(Method::Samosa);
//! let mut tracker = Tracker::from_config(&model, TrackerConfig::default(), &method)?;
//! let first = image::open("img/0001.jpg")?.into_rgb8();
//! tracker.init(&first, &sam2::FramePrompt::from_box(samosa_geometry::BBox::new(205., 151., 17., 50.)))?;
//! let next = image::open("img/0002.jpg")?.into_rgb8();
//! let r = tracker.step(&next)?;
//! println!("{:?} present={}", r.bbox, r.present);
//! # Ok(()) }
//! ```
//!
//! A tracker is `Send`. Several trackers, each on its own thread, share one model
//! through an `Arc` (`Tracker::from_config(Arc::clone(&model), ..)` is a
//! `Tracker<'static>`); raw frames (a camera's RGB buffer) go in through
//! [`Tracker::init_rgb`] / [`Tracker::step_rgb`].

#![deny(missing_docs)]
#![forbid(unsafe_code)]

mod bank;
mod config;
mod error;
mod features;
mod geometry;
mod methods;
mod offline;
mod policy;
mod prompts;
mod replay;
mod results;
mod selection;
mod stream;
mod tracker;
mod validate;

pub use bank::{FrameRecord, MemoryBank};
pub use config::{
    BoxConvention, CandidatesConfig, ConfigError, Dam4SamConfig, FirstFrameBox, HistoryRule,
    Method, MethodConfig, Modules, MotionBackend, MotionConfig, OutputConfig, PromptConfig,
    SamuraiConfig, SelectionConfig, MAX_CONFIG_BYTES, PRESETS,
};
pub use features::{binary_masks, pooled_features, pooled_features_with};
pub use methods::{mask_policy, memory_policy, samosa_mask};
pub use offline::{propagation_order, track_clip};
pub use policy::{
    argmax, frame_scores, Admission, CandidateView, Dam4SamMemory, FrameOutcome, MaskChoice,
    MaskPolicy, MemoryPolicy, MemorySelection, PolicyResult, Sam21, SamosaMask, SamuraiMask,
    TambMemory,
};
pub use prompts::{parse_prompts, PromptSpec, PromptsError, MAX_OBJECT_ID};
pub use replay::{Decision, Replay, ReplayError};
pub use selection::{
    build_predictor, choose_guided, motion_scores, selection_scores, Guidance, MotionGuide,
};
pub use stream::{
    parse_stream, rle_decode, rle_encode, FeatureMap, MaskShape, PixelBox, StreamError,
    StreamFrame, StreamHeader, STREAM_FORMAT,
};
pub use tracker::{
    candidate_boxes, candidate_geometry, output_box, rgb_frame, with_center_click,
    CandidateGeometry, FrameResult, ModelRef, ObjectId, ObjectPolicies, Result, StepTimes, Tracker,
    TrackerConfig, TrackerError,
};
