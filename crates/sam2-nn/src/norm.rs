//! Layer norms: `sam2_utils.LayerNorm2d` and the channels-last `nn.LayerNorm`.

use crate::error::Result;
use crate::kernels::pointwise::AfterBias;
use crate::Activation;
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

    /// `act(norm(x))` for `[B, C, H, W]`: on the kernels' path the activation runs in
    /// the norm's pass, on each block of its output while in cache (the mask
    /// downsampler's norm + GELU); the same values as the two apart.
    pub fn forward_act(&self, x: &Tensor, act: Activation) -> candle_core::Result<Tensor> {
        match self.channels_first_kernel(x, Activation::after_bias(Some(act)))? {
            Some(y) => Ok(y),
            None => act.apply_owned(self.forward(x)?),
        }
    }

    /// The channels-first kernel with `act` after the norm, where it runs on `x`.
    fn channels_first_kernel(
        &self,
        x: &Tensor,
        act: AfterBias,
    ) -> candle_core::Result<Option<Tensor>> {
        let Some((w, b)) = &self.host else {
            return Ok(None);
        };
        if !crate::kernels::uses_kernels(&[x]) || !x.is_contiguous() {
            return Ok(None);
        }
        let (bn, c, h, wd) = x.dims4()?;
        let (storage, layout) = x.storage_and_layout();
        let data = crate::kernels::dense_f32(&storage, layout)?;
        let mut out = crate::kernels::output_buffer(data.len());
        crate::kernels::layer_norm_channels_first_act(
            data,
            (bn, c, h * wd),
            (w, b),
            self.eps,
            act,
            &mut out,
        );
        Tensor::from_vec(out, (bn, c, h, wd), x.device()).map(Some)
    }
}

impl Module for LayerNorm2d {
    /// `[B, C, H, W] -> [B, C, H, W]`. On CPU (f32) a contiguous input runs the
    /// channels-first kernel of [`crate::kernels::layer_norm_channels_first`];
    /// otherwise the fused last-dim layer norm on a channels-last copy.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if let Some(y) = self.channels_first_kernel(x, AfterBias::Identity)? {
            return Ok(y);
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
