//! SAM 2.1's prompt encoder, two-way transformer and mask decoder
//! (Ravi et al., "SAM 2: Segment Anything in Images and Videos", 2024), in candle.
//!
//! Mirrors `sam2/modeling/sam/*.py` of the official `sam2` 1.1.0 package; the
//! VarBuilder paths are the official state-dict keys below `sam_prompt_encoder.`
//! and `sam_mask_decoder.`.

pub mod mask_decoder;
pub mod nn;
pub mod position_encoding;
pub mod prompt_encoder;
pub mod transformer;

pub use mask_decoder::{MaskDecoder, MaskDecoderConfig, MaskDecoderOutput};
pub use prompt_encoder::{PointLabel, PromptEncoder, Prompts};
pub use transformer::{Attention, TwoWayTransformer};
