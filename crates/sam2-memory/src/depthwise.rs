//! Depthwise 2-D convolution on channels-last data.
//!
//! candle's grouped `conv2d` runs one convolution per group, which for the fuser's
//! 256-channel 7×7 depthwise convolution is hundreds of tiny convolutions. On
//! channels-last data each output pixel is instead a sum of `k²` shifted input pixels
//! times per-channel weights, a loop that vectorizes over the contiguous channels.

use crate::error::{shape_err, Result};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

/// `nn.Conv2d(dim, dim, kernel_size=k, padding=k/2, groups=dim)` (odd `k`, stride 1).
/// Keys `weight` `[dim, 1, k, k]`, `bias` `[dim]`.
#[derive(Debug, Clone)]
pub struct DepthwiseConv2d {
    /// `[dim, 1, k, k]`, as stored.
    weight: Tensor,
    bias: Tensor,
    /// `weight` re-laid as `[k, k, dim]` for the channels-last loop.
    taps: Vec<f32>,
    bias_vec: Vec<f32>,
    dim: usize,
    k: usize,
}

impl DepthwiseConv2d {
    pub fn new(dim: usize, k: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get((dim, 1, k, k), "weight")?;
        let bias = vb.get(dim, "bias")?;
        let w = weight
            .to_dtype(DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let mut taps = vec![0f32; k * k * dim];
        for c in 0..dim {
            for t in 0..k * k {
                taps[t * dim + c] = w[c * k * k + t];
            }
        }
        let bias_vec = bias.to_dtype(DType::F32)?.to_vec1::<f32>()?;
        Ok(Self {
            weight,
            bias,
            taps,
            bias_vec,
            dim,
            k,
        })
    }

    /// `x [B, H, W, dim]` (channels last) -> `[B, H, W, dim]`, zero padding `k/2`.
    pub fn forward_nhwc(&self, x: &Tensor) -> Result<Tensor> {
        let (b, h, w, c) = x.dims4()?;
        if c != self.dim {
            return Err(shape_err(
                "depthwise conv input",
                format!("[B, H, W, {}]", self.dim),
                x.dims(),
            ));
        }
        if !matches!(x.device(), Device::Cpu) || x.dtype() != DType::F32 {
            // Other devices: candle's grouped convolution.
            let y = x.permute((0, 3, 1, 2))?.contiguous()?;
            let y = y.conv2d(&self.weight.to_dtype(x.dtype())?, self.k / 2, 1, 1, c)?;
            let y = y.broadcast_add(&self.bias.to_dtype(x.dtype())?.reshape((1, c, 1, 1))?)?;
            return Ok(y.permute((0, 2, 3, 1))?.contiguous()?);
        }
        let input = x.flatten_all()?.to_vec1::<f32>()?;
        let out = depthwise_nhwc(&input, (b, h, w, c), &self.taps, &self.bias_vec, self.k);
        Ok(Tensor::from_vec(out, (b, h, w, c), x.device())?)
    }
}

/// The channels-last loop: `out[b, y, x, c] = bias[c] + Σ taps[ky, kx, c] · in[b, y+ky−p, x+kx−p, c]`.
fn depthwise_nhwc(
    input: &[f32],
    (b, h, w, c): (usize, usize, usize, usize),
    taps: &[f32],
    bias: &[f32],
    k: usize,
) -> Vec<f32> {
    let pad = k / 2;
    let mut out = vec![0f32; b * h * w * c];
    for bi in 0..b {
        for y in 0..h {
            for x in 0..w {
                let o = &mut out[((bi * h + y) * w + x) * c..][..c];
                o.copy_from_slice(bias);
                for ky in 0..k {
                    let Some(iy) = (y + ky).checked_sub(pad).filter(|&v| v < h) else {
                        continue;
                    };
                    for kx in 0..k {
                        let Some(ix) = (x + kx).checked_sub(pad).filter(|&v| v < w) else {
                            continue;
                        };
                        let src = &input[((bi * h + iy) * w + ix) * c..][..c];
                        let tap = &taps[(ky * k + kx) * c..][..c];
                        for ((o, s), t) in o.iter_mut().zip(src).zip(tap) {
                            *o += s * t;
                        }
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use sam2_testkit::max_abs_diff;

    #[test]
    fn matches_candle_grouped_conv() {
        let dev = Device::Cpu;
        let (b, c, h, w, k) = (2, 5, 9, 11, 7);
        let conv = DepthwiseConv2d::new(c, k, sam2_testkit::seeded_var_builder(3, &dev)).unwrap();
        let x = sam2_testkit::seeded_input(4, "x", &[b, c, h, w], &dev).unwrap();
        let want = x
            .conv2d(&conv.weight, k / 2, 1, 1, c)
            .unwrap()
            .broadcast_add(&conv.bias.reshape((1, c, 1, 1)).unwrap())
            .unwrap();
        let nhwc = x.permute((0, 2, 3, 1)).unwrap().contiguous().unwrap();
        let ours = conv
            .forward_nhwc(&nhwc)
            .unwrap()
            .permute((0, 3, 1, 2))
            .unwrap();
        assert_eq!(ours.dims(), &[b, c, h, w]);
        let err = max_abs_diff(&ours, &want);
        let scale = want
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(scale > 0.1, "a degenerate test input");
        assert!(err < 1e-5 * scale, "max abs err {err}");
    }

    #[test]
    fn rejects_wrong_channels() {
        let dev = Device::Cpu;
        let conv = DepthwiseConv2d::new(4, 3, sam2_testkit::seeded_var_builder(3, &dev)).unwrap();
        let x = Tensor::zeros((1, 5, 5, 3), DType::F32, &dev).unwrap();
        assert!(conv
            .forward_nhwc(&x)
            .unwrap_err()
            .to_string()
            .contains("[B, H, W, 4]"));
    }
}
