//! Element-wise kernels of f32 CPU data, vectorized: exact (erf) GELU and ReLU of a
//! tensor in place on all threads, and a linear layer's bias followed by its
//! activation (the epilogue of [`super::gemm`]).
//!
//! candle's `gelu_erf` calls the scalar `libm::erff` per element on one thread; the
//! Hiera tiny trunk at 1024² evaluates it ~100 million times per frame (the MLP hidden
//! activations). This uses the rational approximation of Eigen's
//! `generic_fast_erf_float` (also XLA's), a few ulp on `[-4, 4]` (absolute error under
//! 5e-7) and clamped at ±4 outside, branch-free so that it vectorizes.

use candle_core::{CpuStorage, Layout, Result};
use rayon::prelude::*;

/// `erf(x)` in f32, within a few ulp.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = x2 * -2.726_142_3e-10 + 2.770_681_4e-8;
    p = x2 * p + -2.101_024e-6;
    p = x2 * p + -5.692_506_4e-5;
    p = x2 * p + -7.349_906_3e-4;
    p = x2 * p + -2.954_600_1e-3;
    p = x2 * p + -1.609_603_3e-2;
    let mut q = x2 * -1.456_607_2e-5 + -2.133_740_6e-4;
    q = x2 * q + -1.682_827e-3;
    q = x2 * q + -7.373_329_2e-3;
    q = x2 * q + -1.426_474e-2;
    x * p / q
}

/// `x · (1 + erf(x / √2)) / 2`, PyTorch's `nn.GELU()` (no tanh approximation).
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// The function applied after a bias (`None`: the bias alone).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AfterBias {
    Identity,
    Relu,
    Gelu,
}

crate::multiversion! {
    fn gelu_chunk(data: &mut [f32]) {
        data.iter_mut().for_each(|v| *v = gelu(*v));
    }
}

crate::multiversion! {
    /// `act(x + bias)` over `data`: rows of `bias.len()` with a bias, else every element.
    pub(crate) fn bias_act_rows(data: &mut [f32], bias: Option<&[f32]>, act: AfterBias) {
        match bias {
            Some(bias) => {
                for row in data.chunks_exact_mut(bias.len()) {
                    match act {
                        AfterBias::Identity => row.iter_mut().zip(bias).for_each(|(v, b)| *v += b),
                        AfterBias::Relu => row
                            .iter_mut()
                            .zip(bias)
                            .for_each(|(v, b)| *v = (*v + b).max(0.0)),
                        AfterBias::Gelu => row
                            .iter_mut()
                            .zip(bias)
                            .for_each(|(v, b)| *v = gelu(*v + b)),
                    }
                }
            }
            None => match act {
                AfterBias::Identity => {}
                AfterBias::Relu => data.iter_mut().for_each(|v| *v = v.max(0.0)),
                AfterBias::Gelu => data.iter_mut().for_each(|v| *v = gelu(*v)),
            },
        }
    }
}

crate::multiversion! {
    fn relu_chunk(data: &mut [f32]) {
        data.iter_mut().for_each(|v| *v = v.max(0.0));
    }
}

fn dense<'a>(name: &str, storage: &'a mut CpuStorage, layout: &Layout) -> Result<&'a mut [f32]> {
    match (storage, layout.contiguous_offsets()) {
        (CpuStorage::F32(data), Some((start, end))) => Ok(&mut data[start..end]),
        _ => candle_core::bail!("{name}: needs a contiguous f32 tensor"),
    }
}

/// Exact GELU (or ReLU) of every element.
pub(crate) struct ActInPlace(pub(crate) AfterBias);

impl candle_core::InplaceOp1 for ActInPlace {
    fn name(&self) -> &'static str {
        "sam2-activation-inplace"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let data = dense(self.name(), storage, layout)?;
        match self.0 {
            AfterBias::Identity => {}
            AfterBias::Relu => data.par_chunks_mut(1 << 14).for_each(relu_chunk),
            AfterBias::Gelu => data.par_chunks_mut(1 << 14).for_each(gelu_chunk),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Tensor};

    #[test]
    fn erf_matches_f64_erf() {
        let dev = candle_core::Device::Cpu;
        let xs: Vec<f32> = (-200_000..=200_000)
            .map(|i| i as f32 * 6.0 / 200_000.0)
            .collect();
        let want = Tensor::new(xs.as_slice(), &dev)
            .and_then(|t| t.to_dtype(DType::F64)?.erf()?.to_vec1::<f64>())
            .unwrap();
        let worst = xs
            .iter()
            .zip(&want)
            .map(|(&x, &w)| (erf(x) as f64 - w).abs())
            .fold(0f64, f64::max);
        assert!(worst < 5e-7, "worst absolute error {worst:e}");
        // saturated (clamped at ±4) beyond, one ulp from ±1
        assert!((erf(10.0) - 1.0).abs() <= f32::EPSILON);
        assert_eq!(erf(-10.0), -erf(10.0));
    }
}

crate::multiversion! {
    fn add_slices(a: &[f32], b: &[f32], out: &mut [f32]) {
        for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
            *o = x + y;
        }
    }
}

/// `out = a + b` element-wise on all threads (`out` is overwritten whole).
///
/// # Panics
/// If the lengths differ.
pub(crate) fn add_into(a: &[f32], b: &[f32], out: &mut [f32]) {
    assert!(a.len() == b.len() && a.len() == out.len(), "add: lengths");
    const CHUNK: usize = 1 << 14;
    out.par_chunks_mut(CHUNK)
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .for_each(|(o, (x, y))| add_slices(x, y, o));
}

crate::multiversion! {
    fn add_scaled_rows(x: &[f32], y: &[f32], gamma: &[f32], out: &mut [f32]) {
        let c = gamma.len();
        for ((o, x), y) in out.chunks_exact_mut(c).zip(x.chunks_exact(c)).zip(y.chunks_exact(c)) {
            for (((o, &x), &y), &g) in o.iter_mut().zip(x).zip(y).zip(gamma) {
                *o = x + y * g;
            }
        }
    }
}

/// `out = x + y · gamma` with `gamma` per channel (the last dimension), on all
/// threads (`out` is overwritten whole).
///
/// # Panics
/// If the lengths differ or are not whole rows of `gamma`.
pub(crate) fn add_scaled_into(x: &[f32], y: &[f32], gamma: &[f32], out: &mut [f32]) {
    let c = gamma.len().max(1);
    assert!(
        x.len() == y.len() && x.len() == out.len() && x.len().is_multiple_of(c),
        "add scaled: lengths"
    );
    let rows = (1usize << 14).div_ceil(c).max(1) * c;
    out.par_chunks_mut(rows)
        .zip(x.par_chunks(rows).zip(y.par_chunks(rows)))
        .for_each(|(o, (x, y))| add_scaled_rows(x, y, gamma, o));
}
