//! Exact (erf) GELU of an f32 CPU tensor, in place, vectorized and on all threads, and
//! linear layers with their bias and activation applied in that same one pass.
//!
//! candle's `gelu_erf` calls the scalar `libm::erff` per element on one thread; the
//! Hiera tiny trunk at 1024² evaluates it ~100 million times per frame (the MLP hidden
//! activations), which took a large share of the encoder's time. This uses the
//! rational approximation of Eigen's `generic_fast_erf_float` (also XLA's), a few
//! ulp on `[-4, 4]` (absolute error under 5e-7) and clamped at ±4 outside, branch-free
//! so that it vectorizes.

use candle_core::{CpuStorage, DType, Layout, Module, Result, Tensor};
use candle_nn::Linear;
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

/// Exact GELU. Consumes `x`: on CPU (f32) a contiguous `x` is overwritten in place
/// (the caller must hold the only reference, e.g. a freshly computed activation) and a
/// strided one is first copied to a dense tensor; elsewhere candle's `gelu_erf`.
pub fn gelu_erf_owned(x: Tensor) -> Result<Tensor> {
    if !(x.device().is_cpu() && x.dtype() == DType::F32) {
        return x.gelu_erf();
    }
    // a strided view (e.g. a permuted normalization output) gets a fresh dense copy
    let x = if x.is_contiguous() {
        x
    } else {
        x.contiguous()?
    };
    x.inplace_op1(&GeluInPlace)?;
    Ok(x)
}

/// The pointwise function after a linear layer's bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pointwise {
    Identity,
    Relu,
    /// Exact (erf) GELU.
    Gelu,
}

impl Pointwise {
    #[inline(always)]
    fn apply(self, v: f32) -> f32 {
        match self {
            Pointwise::Identity => v,
            Pointwise::Relu => v.max(0.0),
            Pointwise::Gelu => gelu(v),
        }
    }
}

#[inline(always)]
fn bias_act_rows(data: &mut [f32], bias: &[f32], act: Pointwise) {
    for row in data.chunks_exact_mut(bias.len()) {
        match act {
            // separate loops so that each one vectorizes
            Pointwise::Identity => row.iter_mut().zip(bias).for_each(|(v, b)| *v += b),
            Pointwise::Relu => row
                .iter_mut()
                .zip(bias)
                .for_each(|(v, b)| *v = Pointwise::Relu.apply(*v + b)),
            Pointwise::Gelu => row
                .iter_mut()
                .zip(bias)
                .for_each(|(v, b)| *v = gelu(*v + b)),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn bias_act_avx512(data: &mut [f32], bias: &[f32], act: Pointwise) {
    bias_act_rows(data, bias, act)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn bias_act_avx2(data: &mut [f32], bias: &[f32], act: Pointwise) {
    bias_act_rows(data, bias, act)
}

fn bias_act_chunk(data: &mut [f32], bias: &[f32], act: Pointwise) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the enabled features (checked just above).
            return unsafe { bias_act_avx512(data, bias, act) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            return unsafe { bias_act_avx2(data, bias, act) };
        }
    }
    bias_act_rows(data, bias, act)
}

struct BiasActInPlace {
    bias: Vec<f32>,
    act: Pointwise,
}

impl candle_core::InplaceOp1 for BiasActInPlace {
    fn name(&self) -> &'static str {
        "hiera-bias-act-inplace"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets())
        else {
            candle_core::bail!("{}: needs a contiguous f32 tensor", self.name())
        };
        let n = self.bias.len();
        if layout.dims().last() != Some(&n) {
            candle_core::bail!("{}: {n} biases for shape {:?}", self.name(), layout.dims())
        }
        // whole rows per task, about 16k elements
        let rows = (1 << 14) / n.max(1) + 1;
        data[start..end]
            .par_chunks_mut(rows * n)
            .for_each(|c| bias_act_chunk(c, &self.bias, self.act));
        Ok(())
    }
}

/// `act(x · Wᵀ + b)` for a candle [`Linear`] on `x [..., in]`. On CPU (f32) the bias
/// and the activation are one parallel in-place pass over the fresh product (candle's
/// bias addition and activations run on one thread, each over the whole output).
pub fn linear_act(linear: &Linear, x: &Tensor, act: Pointwise) -> Result<Tensor> {
    let cpu = x.device().is_cpu() && x.dtype() == DType::F32;
    if !cpu {
        let y = linear.forward(x)?;
        return match act {
            Pointwise::Identity => Ok(y),
            Pointwise::Relu => y.relu(),
            Pointwise::Gelu => y.gelu_erf(),
        };
    }
    let w = linear.weight();
    let dims = x.dims().to_vec();
    let k = *dims.last().unwrap_or(&0);
    let rows = x.elem_count() / k.max(1);
    let mut out_dims = dims.clone();
    if let Some(last) = out_dims.last_mut() {
        *last = w.dim(0)?;
    }
    let y = x.contiguous()?.reshape((rows, k))?.matmul(&w.t()?)?;
    match linear.bias() {
        Some(b) => y.inplace_op1(&BiasActInPlace {
            bias: b.to_dtype(DType::F32)?.to_vec1::<f32>()?,
            act,
        })?,
        None if act != Pointwise::Identity => y.inplace_op1(&BiasActInPlace {
            bias: vec![0.0; w.dim(0)?],
            act,
        })?,
        None => {}
    }
    y.reshape(out_dims)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sam2_testkit::max_abs_diff;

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
        // a transposed view takes the copying path and leaves its source alone
        let xt = x.t().unwrap();
        let strided = gelu_erf_owned(xt.clone()).unwrap();
        let err_t = max_abs_diff(&strided, &want.t().unwrap());
        assert!(err_t < 2e-6, "strided: max abs err {err_t}");
        assert_eq!(
            xt.t().unwrap().to_vec2::<f32>().unwrap(),
            x.to_vec2::<f32>().unwrap()
        );
        let err = max_abs_diff(&ours, &want);
        assert!(err < 2e-6, "max abs err {err}");
    }

    #[test]
    fn fused_linear_matches_candle() {
        let dev = candle_core::Device::Cpu;
        let vb = candle_nn::VarBuilder::from_tensors(
            [
                (
                    "weight".to_string(),
                    Tensor::randn(0f32, 0.5, (37, 19), &dev).unwrap(),
                ),
                (
                    "bias".to_string(),
                    Tensor::randn(0f32, 1.0, 37, &dev).unwrap(),
                ),
            ]
            .into_iter()
            .collect(),
            DType::F32,
            &dev,
        );
        let lin = candle_nn::linear(19, 37, vb).unwrap();
        let x = Tensor::randn(0f32, 2., (2, 1000, 19), &dev).unwrap();
        let plain = lin.forward(&x).unwrap();
        for (act, want) in [
            (Pointwise::Identity, plain.clone()),
            (Pointwise::Relu, plain.relu().unwrap()),
            (Pointwise::Gelu, plain.gelu_erf().unwrap()),
        ] {
            let ours = linear_act(&lin, &x, act).unwrap();
            assert_eq!(ours.dims(), &[2, 1000, 37]);
            let err = max_abs_diff(&ours, &want);
            assert!(err < 2e-5, "{act:?}: max abs err {err}");
        }
    }
}
