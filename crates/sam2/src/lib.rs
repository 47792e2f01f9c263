//! The SAM 2 model family in candle: SAM 2.1 (Ravi et al., 2024) in its four sizes
//! and EdgeTAM (Zhou et al., 2025), each built from one description
//! ([`Sam2Config`]: trunk, neck, memory path, flags); checkpoint loading (`.pt` as
//! released, or `.safetensors`), frame preprocessing, mask post-processing, the
//! image path used on prompted frames and the video track step.
//!
//! The crates below it mirror the reference modules: `hiera` and `repvit` (image
//! encoder trunks), `sam2-nn` (shared blocks, the image encoder around a trunk),
//! `sam2-decoder` (prompt encoder, mask decoder), `sam2-memory` (video memory).

#![deny(missing_docs)]
#![forbid(unsafe_code)]

mod checkpoint;
mod config;
mod error;
mod model;
mod pickle;
mod postprocess;
mod preprocess;
mod prompt;
mod segment;
mod tensor_read;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
mod variant;
mod video;

pub use checkpoint::{record_tensors, Checkpoint, CheckpointFormat};
pub use config::{ImageEncoderConfig, Sam2Config, TrunkConfig, BACKBONE_STRIDE, IMAGE_SIZE};
pub use error::{CheckpointError, Result, Sam2Error};
pub use model::{is_batch_norm_counter, is_video_only_key, ImageFeatures, Sam2ImageModel};
pub use pickle::PickleError;
pub use postprocess::{fill_holes, logits_to_frame_mask, resize_bilinear, FrameMask};
pub use preprocess::{
    normalize, preprocess_frame, preprocess_frame_with, resize_bicubic_pil, FrameResize, IMG_MEAN,
    IMG_STD,
};
pub use prompt::{FramePrompt, PromptPoint};
pub use sam2_decoder::{AllMasks, PointLabel, Prompts};
pub use sam2_memory::{MemoryQuery, ObjectPointer, SpatialMemory};
/// The seeded weights ([`Sam2VideoModel::seeded`]; the generator is `sam2_nn::seeded`).
#[cfg(feature = "seeded")]
pub use sam2_nn::seeded::{seeded_var_builder, seeded_var_builder_with};
pub use sam2_nn::Precision;
pub use segment::{SegmentOptions, SegmentResult};
pub use variant::{checkpoint_info, parse_variant, CheckpointInfo, Variant, CHECKPOINTS};
pub use video::{FrameCandidates, FrameOutput, FrameQuery, Sam2VideoModel, NO_OBJ_SCORE};
