//! Memory encoder: fuses a frame's image features with its predicted mask into a
//! 64-channel memory (`sam2/modeling/memory_encoder.py`: `MaskDownSampler`,
//! `CXBlock`, `Fuser`, `MemoryEncoder`).
//!
//! The fuser runs channels-last (`[B, H, W, C]`), as the reference's `CXBlock` does
//! after its depthwise convolution, so its 1×1 convolutions are plain matmuls.

use crate::config::{FuserConfig, MaskDownSamplerConfig, MemoryEncoderConfig};
use crate::error::{config_err, shape_err, Result};
use candle_core::{Module, Tensor};
use candle_nn::{LayerNorm, Linear, VarBuilder};
use sam2_nn::{
    layer_norm, linear, Activation, Conv2d, Conv2dConfig, DepthwiseConv2d, LayerNorm2d,
    PositionEmbeddingSine,
};

/// A 1×1 convolution (keys `weight` `[out, in, 1, 1]`, `bias`) as a linear layer on
/// channels-last data.
fn pointwise_conv(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Linear> {
    let w = vb
        .get((out_dim, in_dim, 1, 1), "weight")?
        .reshape((out_dim, in_dim))?;
    Ok(Linear::new(w, Some(vb.get(out_dim, "bias")?)))
}

/// `[B, C, H, W] -> [B, H, W, C]` (contiguous).
fn to_nhwc(x: &Tensor) -> Result<Tensor> {
    Ok(sam2_nn::channels_last(x)?)
}

/// `[B, H, W, C] -> [B, C, H, W]` (contiguous).
fn to_nchw(x: &Tensor) -> Result<Tensor> {
    Ok(sam2_nn::channels_first(x)?)
}

/// `MaskDownSampler`: `log_stride(total_stride)` × (conv `k`/`stride`/`padding`,
/// `LayerNorm2d`, GELU), each multiplying the channels by `stride²` (1 → 4 → 16 →
/// 64 → 256 for SAM 2.1), then a 1×1 conv to `embed_dim`. Keys `encoder.{3i}`
/// (conv), `encoder.{3i+1}` (norm), `encoder.{3n}` (final conv).
#[derive(Debug, Clone)]
pub struct MaskDownSampler {
    stages: Vec<(Conv2d, LayerNorm2d)>,
    proj: Conv2d,
}

impl MaskDownSampler {
    pub fn new(cfg: &MaskDownSamplerConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.stride < 2 {
            return Err(config_err(
                "mask_downsampler.stride",
                format!("{} must be at least 2", cfg.stride),
            ));
        }
        let mut num_layers = 0;
        let mut s = 1;
        while s < cfg.total_stride {
            s *= cfg.stride;
            num_layers += 1;
        }
        if s != cfg.total_stride {
            return Err(config_err(
                "mask_downsampler.total_stride",
                format!(
                    "{} is not a power of the stride {}",
                    cfg.total_stride, cfg.stride
                ),
            ));
        }
        let vb = vb.pp("encoder");
        let mut stages = Vec::with_capacity(num_layers);
        let mut ch = 1;
        for i in 0..num_layers {
            let out = ch * cfg.stride * cfg.stride;
            let conv_cfg = Conv2dConfig {
                in_channels: ch,
                out_channels: out,
                kernel: cfg.kernel_size,
                stride: cfg.stride,
                padding: cfg.padding,
            };
            let conv = Conv2d::new(&conv_cfg, vb.pp(3 * i))?;
            stages.push((conv, LayerNorm2d::new(out, vb.pp(3 * i + 1))?));
            ch = out;
        }
        let proj = Conv2d::new(
            &Conv2dConfig::pointwise(ch, cfg.embed_dim),
            vb.pp(3 * num_layers),
        )?;
        Ok(Self { stages, proj })
    }

    /// `[B, 1, H, W] -> [B, embed_dim, H / total_stride, W / total_stride]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (conv, norm) in &self.stages {
            x = norm.forward_act(&conv.forward(&x)?, Activation::Gelu)?;
        }
        Ok(self.proj.forward(&x)?)
    }
}

/// `CXBlock` (ConvNeXt block): depthwise conv, LayerNorm2d (eps 1e-6), `pwconv1`,
/// GELU, `pwconv2`, layer scale `gamma`, residual. Keys `dwconv`, `norm`,
/// `pwconv1`, `pwconv2`, `gamma`.
#[derive(Debug, Clone)]
pub struct CxBlock {
    dwconv: DepthwiseConv2d,
    norm: LayerNorm,
    pwconv1: Linear,
    pwconv2: Linear,
    gamma: Option<Tensor>,
}

impl CxBlock {
    pub fn new(cfg: &FuserConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.kernel_size.is_multiple_of(2) {
            return Err(config_err(
                "fuser.kernel_size",
                format!("{} must be odd", cfg.kernel_size),
            ));
        }
        let d = cfg.dim;
        Ok(Self {
            dwconv: DepthwiseConv2d::new(d, cfg.kernel_size, vb.pp("dwconv"))?,
            norm: layer_norm(d, 1e-6, vb.pp("norm"))?,
            pwconv1: candle_nn::linear(d, 4 * d, vb.pp("pwconv1"))?,
            pwconv2: candle_nn::linear(4 * d, d, vb.pp("pwconv2"))?,
            gamma: if cfg.layer_scale {
                Some(vb.get(d, "gamma")?)
            } else {
                None
            },
        })
    }

    /// `[B, H, W, C] -> [B, H, W, C]` (channels last).
    pub fn forward_nhwc(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.norm.forward(&self.dwconv.forward_nhwc(x)?)?;
        let y = sam2_nn::mlp2(&self.pwconv1, Activation::Gelu, &self.pwconv2, &y)?;
        Ok(match &self.gamma {
            Some(g) => sam2_nn::add_scaled(x, &y, g)?,
            None => sam2_nn::add(x, &y)?,
        })
    }
}

/// What [`MemoryEncoder::forward`] returns.
#[derive(Debug, Clone)]
pub struct MemoryEncoderOutput {
    /// `[B, out_dim, H, W]` (64 × 64 × 64 for SAM 2.1 at 1024²).
    pub vision_features: Tensor,
    /// `[B, out_dim, H, W]`: the sine position encoding of the memory. It depends only
    /// on the size, so for `B = 1` every call returns a handle to the same cached tensor
    /// (storing it per frame costs no memory).
    pub vision_pos_enc: Tensor,
}

/// `MemoryEncoder`. Keys below `memory_encoder.`: `mask_downsampler`,
/// `pix_feat_proj`, `fuser.layers.{i}`, `out_proj`.
#[derive(Debug)]
pub struct MemoryEncoder {
    mask_downsampler: MaskDownSampler,
    pix_feat_proj: Linear,
    fuser: Vec<CxBlock>,
    out_proj: Option<Linear>,
    position_encoding: PositionEmbeddingSine,
    in_dim: usize,
    total_stride: usize,
}

impl MemoryEncoder {
    /// Weights under `vb` (`memory_encoder.` of a SAM 2.1 state dict).
    pub fn new(cfg: &MemoryEncoderConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.mask_downsampler.embed_dim != cfg.in_dim || cfg.fuser.dim != cfg.in_dim {
            return Err(config_err(
                "memory_encoder.in_dim",
                format!(
                    "mask_downsampler.embed_dim {} and fuser.dim {} must equal in_dim {}",
                    cfg.mask_downsampler.embed_dim, cfg.fuser.dim, cfg.in_dim
                ),
            ));
        }
        if cfg.position_encoding.num_pos_feats != cfg.out_dim {
            return Err(config_err(
                "memory_encoder.position_encoding.num_pos_feats",
                format!(
                    "{} must equal out_dim {}",
                    cfg.position_encoding.num_pos_feats, cfg.out_dim
                ),
            ));
        }
        let fuser = (0..cfg.fuser.num_layers)
            .map(|i| CxBlock::new(&cfg.fuser, vb.pp(format!("fuser.layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        let out_proj = if cfg.out_dim != cfg.in_dim {
            Some(pointwise_conv(cfg.in_dim, cfg.out_dim, vb.pp("out_proj"))?)
        } else {
            None
        };
        Ok(Self {
            mask_downsampler: MaskDownSampler::new(
                &cfg.mask_downsampler,
                vb.pp("mask_downsampler"),
            )?,
            pix_feat_proj: pointwise_conv(cfg.in_dim, cfg.in_dim, vb.pp("pix_feat_proj"))?,
            fuser,
            out_proj,
            position_encoding: PositionEmbeddingSine::new(&cfg.position_encoding)?,
            in_dim: cfg.in_dim,
            total_stride: cfg.mask_downsampler.total_stride,
        })
    }

    /// Encodes `pix_feat [B, in_dim, H, W]` (the frame's image features, *not*
    /// memory-conditioned) with `masks [B, 1, 16H, 16W]`. The reference passes masks
    /// that are already `sigmoid(logits)·20 − 10` with `skip_mask_sigmoid = true`
    /// (see [`crate::MemoryParams::mask_for_memory`]); otherwise a sigmoid is applied here.
    pub fn forward(
        &self,
        pix_feat: &Tensor,
        masks: &Tensor,
        skip_mask_sigmoid: bool,
    ) -> Result<MemoryEncoderOutput> {
        let (b, c, h, w) = pix_feat.dims4()?;
        if c != self.in_dim {
            return Err(shape_err(
                "memory encoder pix_feat",
                format!("[B, {}, H, W]", self.in_dim),
                pix_feat.dims(),
            ));
        }
        let s = self.total_stride;
        if masks.dims() != [b, 1, h * s, w * s] {
            return Err(shape_err(
                "memory encoder masks",
                format!("[{b}, 1, {}, {}] ({s}× the features)", h * s, w * s),
                masks.dims(),
            ));
        }
        let masks = if skip_mask_sigmoid {
            masks.clone()
        } else {
            candle_nn::ops::sigmoid(masks)?
        };
        let masks = to_nhwc(&self.mask_downsampler.forward(&masks)?)?;
        let mut x = sam2_nn::add(&linear(&self.pix_feat_proj, &to_nhwc(pix_feat)?)?, &masks)?;
        for block in &self.fuser {
            x = block.forward_nhwc(&x)?;
        }
        if let Some(p) = &self.out_proj {
            x = linear(p, &x)?;
        }
        let x = to_nchw(&x)?;
        let pos = self.position_encoding.forward(&x)?;
        Ok(MemoryEncoderOutput {
            vision_features: x,
            vision_pos_enc: pos,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Storage};

    fn storage_addr(t: &Tensor) -> *const Storage {
        let (storage, _) = t.storage_and_layout();
        &*storage as *const Storage
    }

    /// The position encoding depends only on the feature size: every frame's memory
    /// holds a handle to one shared tensor, not a copy of its own.
    #[test]
    fn frames_share_one_position_encoding() {
        let dev = Device::Cpu;
        let vb = sam2_testkit::seeded_var_builder(7, &dev);
        let enc = MemoryEncoder::new(&MemoryEncoderConfig::default(), vb).unwrap();
        let feat = sam2_testkit::seeded_input(7, "feat", &[1, 256, 4, 4], &dev).unwrap();
        let outs: Vec<MemoryEncoderOutput> = (0..2)
            .map(|i| {
                let mask = sam2_testkit::seeded_input(i, "mask", &[1, 1, 64, 64], &dev).unwrap();
                enc.forward(&feat, &mask, false).unwrap()
            })
            .collect();
        assert_eq!(outs[0].vision_pos_enc.dims(), &[1, 64, 4, 4]);
        assert_eq!(
            storage_addr(&outs[0].vision_pos_enc),
            storage_addr(&outs[1].vision_pos_enc)
        );
        assert_ne!(
            storage_addr(&outs[0].vision_features),
            storage_addr(&outs[1].vision_features)
        );
    }
}
