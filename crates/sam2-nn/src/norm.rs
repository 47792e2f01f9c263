//! Layer norms: `sam2_utils.LayerNorm2d` and the channels-last `nn.LayerNorm`.

use crate::error::Result;
use candle_core::{DType, Module, Tensor};
use candle_nn::VarBuilder;

/// `sam2_utils.LayerNorm2d`: layer norm over the channel dimension of `[B, C, H, W]`
/// (eps 1e-6). Keys `weight`, `bias`.
#[derive(Debug, Clone)]
pub struct LayerNorm2d {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
    /// The weight and bias on the host, for the CPU kernel.
    host: Option<(Vec<f32>, Vec<f32>)>,
}

impl LayerNorm2d {
    /// `channels` wide.
    pub fn new(channels: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get(channels, "weight")?;
        let bias = vb.get(channels, "bias")?;
        let host = if weight.device().is_cpu() {
            Some((
                weight.to_dtype(DType::F32)?.to_vec1::<f32>()?,
                bias.to_dtype(DType::F32)?.to_vec1::<f32>()?,
            ))
        } else {
            None
        };
        Ok(Self {
            weight,
            bias,
            eps: 1e-6,
            host,
        })
    }

    /// Channels-last `[B, H, W, C] -> [B, H, W, C]` (the fused last-dim norm).
    pub fn forward_nhwc(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, self.eps)
    }
}

impl Module for LayerNorm2d {
    /// `[B, C, H, W] -> [B, C, H, W]`. On CPU (f32) a contiguous input runs the
    /// channels-first kernel of [`crate::kernels::layer_norm_channels_first`];
    /// otherwise the fused last-dim layer norm on a channels-last copy.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if crate::kernels::uses_kernels(&[x]) && x.is_contiguous() {
            if let Some((w, b)) = &self.host {
                let (bn, c, h, wd) = x.dims4()?;
                let (storage, layout) = x.storage_and_layout();
                let data = crate::kernels::dense_f32(&storage, layout)?;
                let mut out = crate::kernels::output_buffer(data.len());
                crate::kernels::layer_norm_channels_first(
                    data,
                    (bn, c, h * wd),
                    w,
                    b,
                    self.eps,
                    &mut out,
                );
                return Tensor::from_vec(out, (bn, c, h, wd), x.device());
            }
        }
        let x = x.permute((0, 2, 3, 1))?.contiguous()?;
        let x = candle_nn::ops::layer_norm(&x, &self.weight, &self.bias, self.eps)?;
        x.permute((0, 3, 1, 2))
    }
}

/// Channels-last layer norm on `[..., C]` (torch `nn.LayerNorm`; eps 1e-5 is its
/// default, 1e-6 in Hiera). Keys `weight`, `bias`.
pub fn layer_norm(dim: usize, eps: f64, vb: VarBuilder) -> Result<candle_nn::LayerNorm> {
    Ok(candle_nn::layer_norm(
        dim,
        candle_nn::LayerNormConfig {
            eps,
            ..Default::default()
        },
        vb,
    )?)
}
