//! The SAM 2.1 image encoder in candle: the Hiera trunk (`hieradet`), the FPN neck and
//! the sine position encoding, mirroring the reference `sam2` 1.1.0 package
//! (`sam2/modeling/backbones/{hieradet,image_encoder,utils}.py`,
//! `sam2/modeling/position_encoding.py`).
//!
//! Weights are read with the official state-dict names: build the encoder from
//! `vb.pp("image_encoder")` of a SAM 2.1 checkpoint.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use hiera::{ImageEncoder, ImageEncoderConfig};
//! # let vb: candle_nn::VarBuilder = unimplemented!();
//! let encoder = ImageEncoder::new(&ImageEncoderConfig::tiny(), vb.pp("image_encoder"))?;
//! let image = candle_core::Tensor::zeros((1, 3, 1024, 1024), candle_core::DType::F32, &candle_core::Device::Cpu)?;
//! let out = encoder.forward(&image)?;
//! assert_eq!(out.vision_features.dims(), &[1, 256, 64, 64]);
//! # Ok(()) }
//! ```

pub mod activation;
pub mod config;
pub mod error;
pub mod flash;
pub mod image_encoder;
pub mod interpolate;
pub mod neck;
pub mod position_encoding;
pub mod softmax;
pub mod trunk;
pub mod window;

pub use config::{
    FpnInterp, FpnNeckConfig, FuseType, HieraConfig, ImageEncoderConfig,
    PositionEmbeddingSineConfig, Preset,
};
pub use error::{HieraError, Result};
pub use image_encoder::{ImageEncoder, ImageEncoderOutput};
pub use neck::FpnNeck;
pub use position_encoding::PositionEmbeddingSine;
pub use trunk::Hiera;
