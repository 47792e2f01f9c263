//! The SAM 2.1 model (Ravi et al., 2024) in candle: official variants, checkpoint
//! loading (`.pt` as released, or `.safetensors`), frame preprocessing, mask
//! post-processing and the image path used on prompted frames.
//!
//! The crates below it mirror the reference modules: `hiera` (image encoder),
//! `sam2-decoder` (prompt encoder, mask decoder), `sam2-memory` (video memory).

pub mod checkpoint;
pub mod error;
pub mod model;
pub mod postprocess;
pub mod preprocess;
pub mod prompt;
pub mod segment;
pub mod testing;
pub mod variant;
pub mod video;

pub use checkpoint::{Checkpoint, CheckpointFormat};
pub use error::{Result, Sam2Error};
pub use model::{ImageFeatures, Sam2Config, Sam2ImageModel, IMAGE_SIZE};
pub use prompt::{FramePrompt, PromptPoint};
pub use segment::{SegmentOptions, SegmentResult};
pub use variant::{checkpoint_info, parse_variant, CheckpointInfo, Variant, CHECKPOINTS};
pub use video::{FrameCandidates, FrameOutput, Sam2VideoModel};
