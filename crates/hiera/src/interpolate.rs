//! Bicubic resampling as `torch.nn.functional.interpolate(mode="bicubic",
//! align_corners=False)` (no antialias), used for `Hiera.pos_embed`.
//!
//! The resampling is separable and linear, so it is done as two matrix products
//! with the `[out, in]` weight matrices built here, computed in f32 like PyTorch's
//! CPU kernel (`upsample_bicubic2d`, cubic coefficient A = −0.75, source indices
//! clamped to the border).

use candle_core::{Device, Result, Tensor};

const A: f32 = -0.75;

fn cubic1(x: f32) -> f32 {
    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
}

fn cubic2(x: f32) -> f32 {
    ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
}

/// Row-major `[n_out, n_in]` weights of 1-D bicubic resampling from `n_in` to `n_out`
/// samples: `out[i] = Σ_j w[i][j] · in[j]`.
pub fn bicubic_weights(n_in: usize, n_out: usize) -> Vec<f32> {
    let scale = n_in as f32 / n_out as f32;
    let mut w = vec![0f32; n_out * n_in];
    for i in 0..n_out {
        let real = scale * (i as f32 + 0.5) - 0.5;
        let base = real.floor();
        let t = real - base;
        let coeffs = [cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t)];
        for (k, c) in coeffs.iter().enumerate() {
            let j = (base as isize - 1 + k as isize).clamp(0, n_in as isize - 1) as usize;
            w[i * n_in + j] += c;
        }
    }
    w
}

/// Bicubic resize of `x` `[..., h, w]` to `[..., out_h, out_w]`.
pub fn interpolate_bicubic(x: &Tensor, out_h: usize, out_w: usize) -> Result<Tensor> {
    let dims = x.dims();
    let rank = dims.len();
    if rank < 2 {
        candle_core::bail!("interpolate_bicubic needs at least 2 dims, got {dims:?}");
    }
    let (h, w) = (dims[rank - 2], dims[rank - 1]);
    let dev: &Device = x.device();
    let wy = Tensor::from_vec(bicubic_weights(h, out_h), (out_h, h), dev)?.to_dtype(x.dtype())?;
    let wx_t = Tensor::from_vec(bicubic_weights(w, out_w), (out_w, w), dev)?
        .to_dtype(x.dtype())?
        .t()?;
    // [..., h, w] x [w, out_w] -> [..., h, out_w]; then [out_h, h] x [..., h, out_w]
    let rows = x.broadcast_matmul(&wx_t)?;
    wy.broadcast_matmul(&rows)
}
