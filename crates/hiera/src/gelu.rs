//! Exact (erf) GELU of an f32 CPU tensor, in place, vectorized and on all threads.
//!
//! candle's `gelu_erf` calls the scalar `libm::erff` per element on one thread; the
//! Hiera tiny trunk at 1024² evaluates it ~100 million times per frame (the MLP hidden
//! activations), which took a large share of the encoder's time. This uses the
//! rational approximation of Eigen's `generic_fast_erf_float` (also XLA's), a few
//! ulp on `[-4, 4]` (absolute error under 5e-7) and clamped at ±4 outside, branch-free
//! so that it vectorizes.

use candle_core::{CpuStorage, DType, Layout, Result, Tensor};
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

#[inline(always)]
fn gelu_slice(data: &mut [f32]) {
    data.iter_mut().for_each(|v| *v = gelu(*v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gelu_avx512(data: &mut [f32]) {
    gelu_slice(data)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gelu_avx2(data: &mut [f32]) {
    gelu_slice(data)
}

fn gelu_chunk(data: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the enabled features (checked just above).
            return unsafe { gelu_avx512(data) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { gelu_avx2(data) };
        }
    }
    gelu_slice(data)
}

struct GeluInPlace;

impl candle_core::InplaceOp1 for GeluInPlace {
    fn name(&self) -> &'static str {
        "hiera-gelu-erf-inplace"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets())
        else {
            candle_core::bail!("{}: needs a contiguous f32 tensor", self.name())
        };
        data[start..end]
            .par_chunks_mut(1 << 14)
            .for_each(gelu_chunk);
        Ok(())
    }
}

/// Exact GELU. Consumes `x`: on CPU/f32/contiguous it is overwritten in place (the
/// caller must hold the only reference, e.g. a freshly computed activation);
/// otherwise candle's `gelu_erf`.
pub fn gelu_erf_owned(x: Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == DType::F32 && x.is_contiguous() {
        x.inplace_op1(&GeluInPlace)?;
        Ok(x)
    } else {
        x.gelu_erf()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn gelu_matches_candle() {
        let dev = candle_core::Device::Cpu;
        let x = (Tensor::randn(0f32, 3., (7, 1000), &dev).unwrap())
            .contiguous()
            .unwrap();
        let want = x.gelu_erf().unwrap();
        let ours = gelu_erf_owned(x.copy().unwrap()).unwrap();
        let err = (ours - want)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(err < 2e-6, "max abs err {err}");
    }
}
