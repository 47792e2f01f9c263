//! Softmax over the last dimension of an f32 CPU tensor, in place, with a vectorized
//! exponential. Attention scores are large and used once, so overwriting them saves an
//! allocation and a pass; candle's `softmax_last_dim` calls the scalar `expf` per element,
//! which dominated the global-attention blocks. Other devices and dtypes use candle's op.

use candle_core::{CpuStorage, Layout, Result, Tensor};
use rayon::prelude::*;

const LANES: usize = 16;

/// The exponentials' shared parts (Cephes `expf`): `ln 2` in two pieces for the range
/// reduction, the polynomial's coefficients (highest degree first), the constant whose
/// addition rounds to an integer (1.5 · 2^23) and the flush-to-zero threshold.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const EXP_POLY: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    0.166_666_65,
    0.5,
];
const ROUND: f32 = 12_582_912.0;
const FLUSH: f32 = -60.0;

/// `e^x` for `x ≤ 0` (Cephes `expf` polynomial, under 4e-7 relative error), flushed to
/// exactly 0 below −60 (`e^−60` ≈ 9e-27 is invisible next to a softmax row's maximum
/// `e^0 = 1`): weights that tiny would make a following matmul produce subnormal
/// products, which x86 computes many times slower. Branch-free so that it vectorizes;
/// the one exponential of the attention softmaxes here and in `sam2-memory`.
#[inline(always)]
pub fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    let tiny = x < FLUSH;
    let x = if tiny { FLUSH } else { x };
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    // the integer n sits in the low mantissa bits of t
    let ni = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = EXP_POLY[0];
    for c in &EXP_POLY[1..] {
        p = p * r + c;
    }
    let y = p * r * r + r + 1.0;
    let e = y * f32::from_bits((ni.wrapping_add(127) as u32) << 23);
    if tiny {
        0.0
    } else {
        e
    }
}

/// `e^x` for `x ≤ 0` on 16 lanes with fused multiply-adds and `vscalefps`: the
/// polynomial of [`exp_nonpositive`] (the same accuracy, not the same last bits),
/// flushed to 0 below −60 the same way, in about half the instructions. For the
/// softmax weights of the bf16 attention, whose products round them to bf16 anyway.
///
/// # Safety
/// The CPU must have AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(crate) unsafe fn exp_nonpositive_fma_x16(
    x: std::arch::x86_64::__m512,
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let c = _mm512_set1_ps;
    let keep = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(x, c(FLUSH));
    let x = _mm512_max_ps(x, c(FLUSH));
    let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
        _mm512_mul_ps(x, c(std::f32::consts::LOG2_E)),
    );
    let r = _mm512_fnmadd_ps(n, c(LN2_HI), x);
    let r = _mm512_fnmadd_ps(n, c(LN2_LO), r);
    let mut p = c(EXP_POLY[0]);
    for &k in &EXP_POLY[1..] {
        p = _mm512_fmadd_ps(p, r, c(k));
    }
    let y = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, c(1.0)));
    _mm512_maskz_mov_ps(keep, _mm512_scalef_ps(y, n))
}

/// `e^x` for `x ≤ 0` on 8 lanes with fused multiply-adds: the polynomial and the
/// rounding trick of [`exp_nonpositive`] (the same accuracy, not the same last bits),
/// flushed to 0 below −60 the same way; a NaN stays NaN. For the online softmax of
/// the f32 attention on AVX2 and AVX-512 CPUs, where it takes about two thirds of the
/// instructions of the unfused version.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn exp_nonpositive_fma_x8(
    x: std::arch::x86_64::__m256,
) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let c = _mm256_set1_ps;
    // all ones unless x < −60 (a NaN is kept)
    let keep = _mm256_cmp_ps::<_CMP_NLT_UQ>(x, c(FLUSH));
    let x = _mm256_max_ps(c(FLUSH), x);
    let t = _mm256_fmadd_ps(x, c(std::f32::consts::LOG2_E), c(ROUND));
    let n = _mm256_sub_ps(t, c(ROUND));
    let ni = _mm256_sub_epi32(_mm256_castps_si256(t), _mm256_castps_si256(c(ROUND)));
    let r = _mm256_fnmadd_ps(n, c(LN2_HI), x);
    let r = _mm256_fnmadd_ps(n, c(LN2_LO), r);
    let mut p = c(EXP_POLY[0]);
    for &k in &EXP_POLY[1..] {
        p = _mm256_fmadd_ps(p, r, c(k));
    }
    let y = _mm256_fmadd_ps(p, _mm256_mul_ps(r, r), _mm256_add_ps(r, c(1.0)));
    let two_n = _mm256_slli_epi32::<23>(_mm256_add_epi32(ni, _mm256_set1_epi32(127)));
    _mm256_and_ps(_mm256_mul_ps(y, _mm256_castsi256_ps(two_n)), keep)
}

#[inline(always)]
fn softmax_row(row: &mut [f32]) {
    let mut acc = [f32::NEG_INFINITY; LANES];
    let mut chunks = row.chunks_exact(LANES);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = a.max(v);
        }
    }
    let max = chunks.remainder().iter().fold(
        acc.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)),
        |m, &v| m.max(v),
    );
    let mut sums = [0f32; LANES];
    let mut chunks = row.chunks_exact_mut(LANES);
    for c in &mut chunks {
        for (s, v) in sums.iter_mut().zip(c.iter_mut()) {
            *v = exp_nonpositive(*v - max);
            *s += *v;
        }
    }
    let mut sum: f32 = sums.iter().sum();
    for v in chunks.into_remainder() {
        *v = exp_nonpositive(*v - max);
        sum += *v;
    }
    let inv = 1.0 / sum;
    for v in row.iter_mut() {
        *v *= inv;
    }
}

crate::multiversion! {
    fn rows(data: &mut [f32], dim: usize) {
        data.chunks_mut(dim).for_each(softmax_row)
    }
}

struct SoftmaxLastDimInPlace;

impl candle_core::InplaceOp1 for SoftmaxLastDimInPlace {
    fn name(&self) -> &'static str {
        "sam2-softmax-last-dim-inplace"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("{}: f32 only", self.name())
        };
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("{}: input has to be contiguous", self.name())
        };
        let dim = layout.dims().last().copied().unwrap_or(1).max(1);
        // rows in blocks, so each task has enough work to amortize the dispatch
        let block = dim * (4096 / dim).max(1);
        data[start..end]
            .par_chunks_mut(block)
            .for_each(|b| rows(b, dim));
        Ok(())
    }
}

/// Softmax over the last dimension. Consumes `scores`: on CPU/f32/contiguous it is
/// overwritten in place (the caller must hold the only reference).
pub fn softmax_last_dim_owned(scores: Tensor) -> Result<Tensor> {
    if super::dispatch::uses_kernels(&[&scores]) && scores.is_contiguous() {
        scores.inplace_op1(&SoftmaxLastDimInPlace)?;
        Ok(scores)
    } else {
        candle_nn::ops::softmax_last_dim(&scores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate_on_the_softmax_range() {
        let mut worst = 0f64;
        for i in 0..200_000 {
            let x = -(i as f32) * 60.0 / 200_000.0;
            let want = (x as f64).exp();
            let rel = ((exp_nonpositive(x) as f64) - want).abs() / want;
            worst = worst.max(rel);
        }
        assert!(worst < 4e-7, "worst relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-60.5), 0.0);
        assert_eq!(exp_nonpositive(f32::NEG_INFINITY), 0.0);
    }

    /// 16 lanes of [`exp_nonpositive_fma_x16`] (apart, so that the test loops stay
    /// simple: LLVM 22's loop vectorizer crashed on one that inlined it at opt-level 2).
    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn fma_exp(x: [f32; 16]) -> [f32; 16] {
        use std::arch::x86_64::*;
        let mut got = [0f32; 16];
        // SAFETY: the callers checked AVX-512 F; 16 lanes in and out.
        unsafe {
            _mm512_storeu_ps(
                got.as_mut_ptr(),
                exp_nonpositive_fma_x16(_mm512_loadu_ps(x.as_ptr())),
            )
        };
        got
    }

    /// A vector exponential of `N` lanes against f64 on the softmax's range (the bound
    /// of [`exp_nonpositive`]) and on the edges every version shares: `e^0 = 1` (also
    /// for −0 and −1e-20), `e^−60` kept, 0 below −60 and at −∞.
    #[cfg(target_arch = "x86_64")]
    fn check_vector_exp<const N: usize>(exp: impl Fn([f32; N]) -> [f32; N]) {
        let mut worst = 0f64;
        for i in 0..200_000 / N {
            let x: [f32; N] = std::array::from_fn(|j| -((N * i + j) as f32) * 60.0 / 200_000.0);
            let got = exp(x);
            for j in 0..N {
                let want = (x[j] as f64).exp();
                worst = worst.max((got[j] as f64 - want).abs() / want);
            }
        }
        assert!(worst < 4e-7, "worst relative error {worst:e}");
        let mut edge = [0f32; N];
        edge[..7].copy_from_slice(&[0.0, -60.0, -60.5, -1e30, f32::NEG_INFINITY, -0.0, -1e-20]);
        let got = exp(edge);
        assert_eq!(got[0], 1.0);
        assert!(got[1] > 0.0 && (got[1] as f64 / (-60f64).exp() - 1.0).abs() < 1e-6);
        assert_eq!(&got[2..5], &[0.0, 0.0, 0.0]);
        assert_eq!((got[5], got[6]), (1.0, 1.0));
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fused_vector_exp_is_as_accurate() {
        if std::is_x86_feature_detected!("avx512f") {
            check_vector_exp(fma_exp);
        }
    }

    /// 8 lanes of [`exp_nonpositive_fma_x8`] (apart, as [`fma_exp`]).
    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn fma_exp_x8(x: [f32; 8]) -> [f32; 8] {
        use std::arch::x86_64::*;
        let mut got = [0f32; 8];
        // SAFETY: the callers checked AVX2 and FMA; 8 lanes in and out.
        unsafe {
            _mm256_storeu_ps(
                got.as_mut_ptr(),
                exp_nonpositive_fma_x8(_mm256_loadu_ps(x.as_ptr())),
            )
        };
        got
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fused_avx2_exp_is_as_accurate() {
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return;
        }
        check_vector_exp(fma_exp_x8);
        assert!(fma_exp_x8([f32::NAN; 8])[0].is_nan());
        // a score a rounding step above the running maximum (a fused `s·scale − m`)
        assert!((fma_exp_x8([1e-7; 8])[0] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn matches_candle_softmax() {
        let dev = candle_core::Device::Cpu;
        for dims in [(3, 7, 33), (2, 5, 4096), (1, 1, 1)] {
            let x = (Tensor::randn(0f32, 4., dims, &dev).unwrap())
                .contiguous()
                .unwrap();
            let want = candle_nn::ops::softmax_last_dim(&x).unwrap();
            let ours = softmax_last_dim_owned(x.copy().unwrap()).unwrap();
            let err = (ours - want)
                .unwrap()
                .abs()
                .unwrap()
                .flatten_all()
                .unwrap()
                .max(0)
                .unwrap();
            assert!(err.to_scalar::<f32>().unwrap() < 1e-6);
        }
    }
}
