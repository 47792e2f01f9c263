//! `softmax(scale · x)` over the last dimension, in place.
//!
//! candle's `softmax_last_dim` calls the scalar `expf` for every element; at a full
//! SAM 2.1 memory bank that is 4096 × 28,736 exponentials per layer. On CPU this
//! computes the exponential with a polynomial (Cephes `expf`, under 4e-7 relative
//! error on the range used, subnormal-free) written so that the compiler vectorizes it, with AVX-512
//! or AVX2 chosen at run time, and folds in the attention scale. The normalization
//! is left to the caller ([`exp_shifted_last_dim`]), which can apply it to the much
//! smaller attention output instead of the score matrix.

use crate::error::Result;
use candle_core::{CpuStorage, DType, Layout, Tensor};
use rayon::prelude::*;
use std::sync::Mutex;

const LANES: usize = 16;

use hiera::softmax::exp_nonpositive;

/// Overwrites `row` with `e^{scale·(x − max)}` and returns the sum.
#[inline(always)]
fn exp_row(row: &mut [f32], scale: f32) -> f32 {
    let mut m = [f32::NEG_INFINITY; LANES];
    let mut chunks = row.chunks_exact(LANES);
    for c in &mut chunks {
        for (m, &v) in m.iter_mut().zip(c) {
            *m = if v > *m { v } else { *m };
        }
    }
    let mut max = f32::NEG_INFINITY;
    for &v in m.iter().chain(chunks.remainder()) {
        max = if v > max { v } else { max };
    }
    let shift = max * scale;
    let mut s = [0f32; LANES];
    let mut chunks = row.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for (s, v) in s.iter_mut().zip(c.iter_mut()) {
            *v = exp_nonpositive(*v * scale - shift);
            *s += *v;
        }
    }
    let mut sum: f32 = s.iter().sum();
    for v in chunks.into_remainder() {
        *v = exp_nonpositive(*v * scale - shift);
        sum += *v;
    }
    sum
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn exp_row_avx512(row: &mut [f32], scale: f32) -> f32 {
    exp_row(row, scale)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_row_avx2(row: &mut [f32], scale: f32) -> f32 {
    exp_row(row, scale)
}

fn exp_rows(data: &mut [f32], dim: usize, scale: f32, sums: &mut [f32]) {
    let rows = data.par_chunks_mut(dim).zip(sums.par_iter_mut());
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has the features the function was compiled for.
            rows.for_each(|(r, s)| *s = unsafe { exp_row_avx512(r, scale) });
            return;
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            rows.for_each(|(r, s)| *s = unsafe { exp_row_avx2(r, scale) });
            return;
        }
    }
    rows.for_each(|(r, s)| *s = exp_row(r, scale));
}

struct ShiftedExp {
    scale: f32,
    sums: Mutex<Vec<f32>>,
}

impl candle_core::InplaceOp1 for ShiftedExp {
    fn name(&self) -> &'static str {
        "shifted-exp-last-dim"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets())
        else {
            candle_core::bail!("shifted exp needs a contiguous f32 tensor");
        };
        let dim = layout.dims().last().copied().unwrap_or(1).max(1);
        let mut sums = self.sums.lock().unwrap_or_else(|e| e.into_inner());
        sums.resize((end - start) / dim, 0.0);
        exp_rows(&mut data[start..end], dim, self.scale, &mut sums);
        Ok(())
    }
}

/// The unnormalized softmax of `scale · x` over the last dimension:
/// `(e^{scale·(x − rowmax)}, row sums [..., 1])`, so that
/// `softmax(scale · x) = first / second`. On CPU (contiguous f32) the exponentials
/// overwrite `x`, which must not be shared (pass a freshly computed tensor); elsewhere
/// candle's ops compute new tensors.
pub fn exp_shifted_last_dim(x: Tensor, scale: f64) -> Result<(Tensor, Tensor)> {
    if x.device().is_cpu() && x.dtype() == DType::F32 && x.is_contiguous() {
        let op = ShiftedExp {
            scale: scale as f32,
            sums: Mutex::new(Vec::new()),
        };
        x.inplace_op1(&op)?;
        let mut shape = x.dims().to_vec();
        if let Some(last) = shape.last_mut() {
            *last = 1;
        }
        let sums = op.sums.into_inner().unwrap_or_else(|e| e.into_inner());
        let sums = Tensor::from_vec(sums, shape, x.device())?;
        Ok((x, sums))
    } else {
        let x = (x * scale)?;
        let max = x.max_keepdim(candle_core::D::Minus1)?;
        let e = x.broadcast_sub(&max)?.exp()?;
        let sums = e.sum_keepdim(candle_core::D::Minus1)?;
        Ok((e, sums))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn matches_candle_softmax() {
        let dev = Device::Cpu;
        // 37 columns: full 16-lane chunks and a remainder
        let x = sam2_testkit::seeded_input(5, "s", &[3, 5, 37], &dev).unwrap();
        let x = (x * 40.0).unwrap();
        let want = candle_nn::ops::softmax_last_dim(&(&x * 0.125).unwrap()).unwrap();
        let (e, sums) = exp_shifted_last_dim(x.copy().unwrap(), 0.125).unwrap();
        assert_eq!(sums.dims(), &[3, 5, 1]);
        let ours = e.broadcast_div(&sums).unwrap();
        let err = (ours - want)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(err < 1e-6, "max abs err {err}");
    }

    /// Three key blocks through the online update give the softmax-weighted sum.
    #[test]
    fn online_blocks_match_softmax() {
        let dev = Device::Cpu;
        let x = (sam2_testkit::seeded_input(6, "s", &[4, 50], &dev).unwrap() * 30.0).unwrap();
        let v = sam2_testkit::seeded_input(6, "v", &[50, 3], &dev).unwrap();
        let want = candle_nn::ops::softmax_last_dim(&(&x * 0.5).unwrap())
            .unwrap()
            .matmul(&v)
            .unwrap();
        let mut max = vec![f32::NEG_INFINITY; 4];
        let (mut acc, mut total): (Option<Tensor>, Option<Tensor>) = (None, None);
        for (j, n) in [(0, 20), (20, 17), (37, 13)] {
            let block = x.narrow(1, j, n).unwrap().contiguous().unwrap();
            let (sums, corr) = online_exp_block(&block, 0.5, &mut max).unwrap();
            let pv = block.matmul(&v.narrow(0, j, n).unwrap()).unwrap();
            (acc, total) = match (acc, total) {
                (Some(a), Some(t)) => (
                    Some((a.broadcast_mul(&corr).unwrap() + pv).unwrap()),
                    Some((t * corr).unwrap().add(&sums).unwrap()),
                ),
                _ => (Some(pv), Some(sums)),
            };
        }
        let ours = acc.unwrap().broadcast_div(&total.unwrap()).unwrap();
        let err = (ours - want)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(err < 1e-5, "max abs err {err}");
    }
}

/// `(x, m) ↦ (e^{scale·x − m_new}, m_new, row sums, e^{m − m_new})` with
/// `m_new = max(m, scale · rowmax(x))`: one block of an online softmax over key blocks.
struct OnlineExp {
    scale: f32,
    /// In: running maxima (scaled). Out: updated.
    max: Mutex<Vec<f32>>,
    sums: Mutex<Vec<f32>>,
    corr: Mutex<Vec<f32>>,
}

#[inline(always)]
fn online_row(row: &mut [f32], scale: f32, m: &mut f32, sum: &mut f32, corr: &mut f32) {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let mut chunks = row.chunks_exact(LANES);
    for c in &mut chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l = if v > *l { v } else { *l };
        }
    }
    let mut max = f32::NEG_INFINITY;
    for &v in lanes.iter().chain(chunks.remainder()) {
        max = if v > max { v } else { max };
    }
    let m_new = m.max(max * scale);
    *corr = if *m == f32::NEG_INFINITY {
        0.0
    } else {
        (*m - m_new).exp()
    };
    *m = m_new;
    let mut s = [0f32; LANES];
    let mut chunks = row.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for (s, v) in s.iter_mut().zip(c.iter_mut()) {
            *v = exp_nonpositive(*v * scale - m_new);
            *s += *v;
        }
    }
    let mut total: f32 = s.iter().sum();
    for v in chunks.into_remainder() {
        *v = exp_nonpositive(*v * scale - m_new);
        total += *v;
    }
    *sum = total;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn online_row_avx512(
    row: &mut [f32],
    scale: f32,
    m: &mut f32,
    sum: &mut f32,
    corr: &mut f32,
) {
    online_row(row, scale, m, sum, corr)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn online_row_avx2(row: &mut [f32], scale: f32, m: &mut f32, sum: &mut f32, corr: &mut f32) {
    online_row(row, scale, m, sum, corr)
}

impl candle_core::InplaceOp1 for OnlineExp {
    fn name(&self) -> &'static str {
        "online-exp-last-dim"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> candle_core::Result<()> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets())
        else {
            candle_core::bail!("online exp needs a contiguous f32 tensor");
        };
        let dim = layout.dims().last().copied().unwrap_or(1).max(1);
        let rows = (end - start) / dim;
        let lock = |m: &Mutex<Vec<f32>>| m.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let (mut max, mut sums, mut corr) = (lock(&self.max), vec![0f32; rows], vec![0f32; rows]);
        if max.len() != rows {
            candle_core::bail!("online exp: {} running maxima for {rows} rows", max.len());
        }
        let scale = self.scale;
        let it = data[start..end]
            .par_chunks_mut(dim)
            .zip(max.par_iter_mut())
            .zip(sums.par_iter_mut())
            .zip(corr.par_iter_mut());
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features the function was compiled for.
                it.for_each(|(((r, m), s), c)| unsafe { online_row_avx512(r, scale, m, s, c) });
            } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                // SAFETY: as above.
                it.for_each(|(((r, m), s), c)| unsafe { online_row_avx2(r, scale, m, s, c) });
            } else {
                it.for_each(|(((r, m), s), c)| online_row(r, scale, m, s, c));
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        it.for_each(|(((r, m), s), c)| online_row(r, scale, m, s, c));
        *self.max.lock().unwrap_or_else(|e| e.into_inner()) = max;
        *self.sums.lock().unwrap_or_else(|e| e.into_inner()) = sums;
        *self.corr.lock().unwrap_or_else(|e| e.into_inner()) = corr;
        Ok(())
    }
}

/// One block of an online softmax (CPU, contiguous f32 `x [..., n]` only): with the
/// running row maxima `max` (in units of `scale · x`, `−∞` before the first block),
/// overwrites `x` with `e^{scale·x − m_new}` and returns `(row sums, e^{m_old − m_new})`
/// as `[..., 1]` tensors, updating `max` to `m_new`.
pub(crate) fn online_exp_block(
    x: &Tensor,
    scale: f64,
    max: &mut Vec<f32>,
) -> Result<(Tensor, Tensor)> {
    let op = OnlineExp {
        scale: scale as f32,
        max: Mutex::new(std::mem::take(max)),
        sums: Mutex::new(Vec::new()),
        corr: Mutex::new(Vec::new()),
    };
    x.inplace_op1(&op)?;
    *max = op.max.into_inner().unwrap_or_else(|e| e.into_inner());
    let mut shape = x.dims().to_vec();
    if let Some(last) = shape.last_mut() {
        *last = 1;
    }
    let sums = op.sums.into_inner().unwrap_or_else(|e| e.into_inner());
    let corr = op.corr.into_inner().unwrap_or_else(|e| e.into_inner());
    Ok((
        Tensor::from_vec(sums, shape.clone(), x.device())?,
        Tensor::from_vec(corr, shape, x.device())?,
    ))
}
