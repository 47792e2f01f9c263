//! The SAM 2.1 image encoder in candle: the Hiera trunk (`hieradet`) and the FPN neck,
//! mirroring the reference `sam2` 1.1.0 package
//! (`sam2/modeling/backbones/{hieradet,image_encoder,utils}.py`). Its attention, MLPs
//! and sine position encoding are the shared blocks of `sam2-nn`.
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

#![deny(missing_docs)]

mod config;
mod error;
mod image_encoder;
mod interpolate;
mod neck;
mod trunk;
mod window;

pub use config::{FpnInterp, FpnNeckConfig, FuseType, HieraConfig, ImageEncoderConfig, Variant};
pub use error::{HieraError, Result};
pub use image_encoder::{ImageEncoder, ImageEncoderOutput};
pub use interpolate::interpolate_bicubic;
pub use neck::FpnNeck;
pub use trunk::Hiera;
pub use window::{window_partition, window_unpartition, window_unpartition_pieces};
