//! The activations of SAM 2's modules (`sam2_utils.get_activation_fn`, `nn.GELU`,
//! `nn.ReLU`) and linear layers with their activation fused in.
//!
//! On CPU (f32) both run the vectorized, parallel in-place kernels of
//! [`crate::kernels`] (exact GELU within 5e-7 of `erf`'s); elsewhere candle's ops.

use crate::kernels::pointwise::{ActInPlace, AfterBias};
use crate::kernels::{dense_f32, matmul, Epilogue, Strides};
use candle_core::{DType, Result, Tensor};
use candle_nn::Linear;
use serde::{Deserialize, Serialize};

/// An activation function of the reference modules.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `nn.ReLU`.
    Relu,
    /// Exact (erf) GELU, `nn.GELU()`'s default.
    Gelu,
}

impl Activation {
    pub(crate) fn after_bias(act: Option<Activation>) -> AfterBias {
        match act {
            None => AfterBias::Identity,
            Some(Activation::Relu) => AfterBias::Relu,
            Some(Activation::Gelu) => AfterBias::Gelu,
        }
    }

    /// The activation of `x` (a new tensor).
    pub fn apply(self, x: &Tensor) -> Result<Tensor> {
        if fast_path(x) {
            return self.apply_owned(x.copy()?);
        }
        match self {
            Activation::Relu => x.relu(),
            Activation::Gelu => x.gelu_erf(),
        }
    }

    /// The activation of `x`, consuming it: on CPU (f32) a contiguous `x` is
    /// overwritten in place (the caller must hold the only reference, e.g. a freshly
    /// computed result) and a strided one is first copied to a dense tensor.
    pub fn apply_owned(self, x: Tensor) -> Result<Tensor> {
        if !fast_path(&x) {
            return self.apply(&x);
        }
        let x = if x.is_contiguous() {
            x
        } else {
            x.contiguous()?
        };
        x.inplace_op1(&ActInPlace(Self::after_bias(Some(self))))?;
        Ok(x)
    }
}

fn fast_path(x: &Tensor) -> bool {
    crate::kernels::uses_kernels(&[x])
}

/// `x · Wᵀ + b` for a candle [`Linear`] on `x [..., in]`: on CPU (f32) the bias is
/// added in one parallel in-place pass over the fresh product.
pub fn linear(layer: &Linear, x: &Tensor) -> Result<Tensor> {
    linear_then(layer, x, None)
}

/// `act(x · Wᵀ + b)`: [`linear`] with the activation applied in the same pass.
pub fn linear_act(layer: &Linear, x: &Tensor, act: Activation) -> Result<Tensor> {
    linear_then(layer, x, Some(act))
}

/// `fc2(act(fc1(x)))`, an MLP block's two layers on `x [..., in]`. On CPU (f32
/// tensors) one fused kernel keeps each block of hidden activations in cache between
/// the two products (in bf16 on a CPU with native bf16 products; in f32 for layers of
/// up to 512 K weights, beyond which reading the weights once per block costs more);
/// otherwise [`linear_act`] then [`linear`]. The values are the same either way.
pub fn mlp2(fc1: &Linear, act: Activation, fc2: &Linear, x: &Tensor) -> Result<Tensor> {
    if let Some(out) = mlp2_fused(fc1, act, fc2, x)? {
        return Ok(out);
    }
    linear(fc2, &linear_act(fc1, x, act)?)
}

/// Whether [`mlp2`] runs fused on `x` here (then it needs no chunking of the tokens).
pub(crate) fn mlp2_is_fused(fc1: &Linear, fc2: &Linear, x: &Tensor) -> bool {
    let (Ok((h, k)), Ok((n, _))) = (fc1.weight().dims2(), fc2.weight().dims2()) else {
        return false;
    };
    crate::kernels::uses_kernels(&[x, fc1.weight(), fc2.weight()])
        && crate::kernels::mlp2_fuses((k, h, n), crate::current_precision())
}

fn mlp2_fused(fc1: &Linear, act: Activation, fc2: &Linear, x: &Tensor) -> Result<Option<Tensor>> {
    if !mlp2_is_fused(fc1, fc2, x) {
        return Ok(None);
    }
    let (w1, w2) = (fc1.weight().contiguous()?, fc2.weight().contiguous()?);
    let ((h, k), (n, h2)) = (w1.dims2()?, w2.dims2()?);
    let dims = x.dims().to_vec();
    if dims.last() != Some(&k) || h2 != h {
        candle_core::bail!("mlp: input {dims:?} for layers [{h}, {k}] and [{n}, {h2}]")
    }
    let rows = x.elem_count() / k.max(1);
    if rows == 0 || k == 0 || h == 0 || n == 0 {
        return Ok(None);
    }
    let bias = |l: &Linear| -> Result<Option<Vec<f32>>> {
        l.bias()
            .map(|b| b.to_dtype(DType::F32)?.to_vec1::<f32>())
            .transpose()
    };
    let (b1, b2) = (bias(fc1)?, bias(fc2)?);
    let x = x.contiguous()?;
    let mut out = crate::kernels::output_buffer(rows * n);
    {
        let (xs, xl) = x.storage_and_layout();
        let (s1, l1) = w1.storage_and_layout();
        let (s2, l2) = w2.storage_and_layout();
        let first = Epilogue {
            bias: b1.as_deref(),
            row_bias: None,
            act: Activation::after_bias(Some(act)),
        };
        let second = Epilogue {
            bias: b2.as_deref(),
            row_bias: None,
            act: AfterBias::Identity,
        };
        crate::kernels::mlp2(
            dense_f32(&xs, xl)?,
            (rows, k),
            dense_f32(&s1, l1)?,
            first,
            dense_f32(&s2, l2)?,
            second,
            (h, n),
            &mut out,
            crate::current_precision(),
        );
    }
    let mut out_dims = dims;
    if let Some(last) = out_dims.last_mut() {
        *last = n;
    }
    Ok(Some(Tensor::from_vec(out, out_dims, x.device())?))
}

fn linear_then(layer: &Linear, x: &Tensor, act: Option<Activation>) -> Result<Tensor> {
    if !crate::kernels::uses_kernels(&[x, layer.weight()]) {
        let y = linear_candle(layer, x)?;
        return match act {
            None => Ok(y),
            Some(a) => a.apply(&y),
        };
    }
    let w = layer.weight().contiguous()?;
    let (n, k) = w.dims2()?;
    let dims = x.dims().to_vec();
    if dims.last() != Some(&k) {
        candle_core::bail!("linear: input {dims:?} for a weight of [{n}, {k}]")
    }
    let rows = x.elem_count() / k.max(1);
    let mut out_dims = dims;
    if let Some(last) = out_dims.last_mut() {
        *last = n;
    }
    let bias = match layer.bias() {
        Some(b) => Some(b.to_dtype(DType::F32)?.to_vec1::<f32>()?),
        None => None,
    };
    let x = x.contiguous()?;
    let mut out = crate::kernels::output_buffer(rows * n);
    {
        let (xs, xl) = x.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        matmul(
            dense_f32(&xs, xl)?,
            dense_f32(&ws, wl)?,
            Strides::transposed(k),
            &mut out,
            (rows, k, n),
            Epilogue {
                bias: bias.as_deref(),
                row_bias: None,
                act: Activation::after_bias(act),
            },
            crate::current_precision(),
        );
    }
    Tensor::from_vec(out, out_dims, x.device())
}

/// `a + b` for tensors of one shape: on the kernels' path (CPU f32, both dense) on all
/// threads into a fresh buffer (candle's add of two large tensors runs largely on the
/// calling thread); candle's op otherwise. The residual connections of the blocks.
pub fn add(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    if a.dims() != b.dims()
        || !crate::kernels::uses_kernels(&[a, b])
        || !a.is_contiguous()
        || !b.is_contiguous()
    {
        return a + b;
    }
    let mut out = crate::kernels::output_buffer(a.elem_count());
    {
        let (sa, la) = a.storage_and_layout();
        let (sb, lb) = b.storage_and_layout();
        crate::kernels::pointwise::add_into(dense_f32(&sa, la)?, dense_f32(&sb, lb)?, &mut out);
    }
    Tensor::from_vec(out, a.dims(), a.device())
}

/// `x + y · gamma` for `x`, `y` of one shape and `gamma [C]` over their last
/// dimension (a layer-scaled residual connection): on the kernels' path in one pass on
/// all threads, with the values of candle's `broadcast_mul` then add; candle's ops
/// otherwise.
pub fn add_scaled(x: &Tensor, y: &Tensor, gamma: &Tensor) -> Result<Tensor> {
    let c = x.dims().last().copied().unwrap_or(1);
    if x.dims() != y.dims()
        || gamma.dims() != [c]
        || !crate::kernels::uses_kernels(&[x, y, gamma])
        || !x.is_contiguous()
        || !y.is_contiguous()
    {
        return x + y.broadcast_mul(gamma)?;
    }
    let g = gamma.to_vec1::<f32>()?;
    let mut out = crate::kernels::output_buffer(x.elem_count());
    {
        let (sx, lx) = x.storage_and_layout();
        let (sy, ly) = y.storage_and_layout();
        crate::kernels::pointwise::add_scaled_into(
            dense_f32(&sx, lx)?,
            dense_f32(&sy, ly)?,
            &g,
            &mut out,
        );
    }
    Tensor::from_vec(out, x.dims(), x.device())
}

/// `[B, C, H, W] → [B, H, W, C]`, contiguous: on the kernels' path a parallel tiled
/// transpose (candle's strided copy runs on one thread); a view when `x` already is
/// channels-last data seen channels-first.
pub fn channels_last(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    transposed(x, (0, 2, 3, 1), (b, c, h * w), (b, h, w, c))
}

/// `[B, H, W, C] → [B, C, H, W]`, contiguous (the inverse of [`channels_last`]).
pub fn channels_first(x: &Tensor) -> Result<Tensor> {
    let (b, h, w, c) = x.dims4()?;
    transposed(x, (0, 3, 1, 2), (b, h * w, c), (b, c, h, w))
}

/// `x.permute(perm)` made contiguous, where that permutation is the transpose of
/// `x` seen as `[B, rows, cols]` (giving `dims`).
fn transposed(
    x: &Tensor,
    perm: (usize, usize, usize, usize),
    matrices: (usize, usize, usize),
    dims: (usize, usize, usize, usize),
) -> Result<Tensor> {
    let view = x.permute(perm)?;
    if view.is_contiguous() || !crate::kernels::uses_kernels(&[x]) {
        return view.contiguous();
    }
    let x = x.contiguous()?;
    let (storage, layout) = x.storage_and_layout();
    let out = crate::kernels::transpose_batched(dense_f32(&storage, layout)?, matrices);
    Tensor::from_vec(out, dims, x.device())
}

/// `sigmoid(x) · scale + bias` element-wise (SAM 2's mask for the memory encoder,
/// `sigmoid_scale_for_mem_enc`, `sigmoid_bias_for_mem_enc`): on the kernels' path in
/// one pass on all threads, with the operations and rounding of candle's `sigmoid`
/// then `affine` (the same values); candle's ops otherwise.
pub fn sigmoid_affine(x: &Tensor, scale: f64, bias: f64) -> Result<Tensor> {
    if !crate::kernels::uses_kernels(&[x]) {
        let s = candle_nn::ops::sigmoid(x)?;
        return s.affine(scale, bias);
    }
    let x = x.contiguous()?;
    let (mul, add) = (scale as f32, bias as f32);
    let mut out = crate::kernels::output_buffer(x.elem_count());
    {
        use rayon::prelude::*;
        let (storage, layout) = x.storage_and_layout();
        let src = dense_f32(&storage, layout)?;
        out.par_chunks_mut(1 << 14)
            .zip(src.par_chunks(1 << 14))
            .for_each(|(o, s)| {
                for (o, &v) in o.iter_mut().zip(s) {
                    *o = (1.0 / ((-v).exp() + 1.0)) * mul + add;
                }
            });
    }
    Tensor::from_vec(out, x.dims(), x.device())
}

/// [`linear`] on candle's ops: the product in the current precision
/// ([`crate::kernels::candle_product`]), the bias added in f32.
fn linear_candle(layer: &Linear, x: &Tensor) -> Result<Tensor> {
    let w = layer.weight();
    let (n, k) = w.dims2()?;
    let dims = x.dims().to_vec();
    if dims.last() != Some(&k) {
        candle_core::bail!("linear: input {dims:?} for a weight of [{n}, {k}]")
    }
    let rows = x.elem_count() / k.max(1);
    let x2 = x.reshape((rows, k))?;
    let y = crate::kernels::candle_product([&x2, w], |[x, w]| x.matmul(&w.t()?))?;
    let y = match layer.bias() {
        Some(b) => y.broadcast_add(&b.to_dtype(y.dtype())?)?,
        None => y,
    };
    let mut out_dims = dims;
    if let Some(last) = out_dims.last_mut() {
        *last = n;
    }
    y.reshape(out_dims)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Module;
    use sam2_testkit::max_abs_diff;

    /// The parallel add equals candle's, exactly; other layouts and broadcasts take
    /// candle's op.
    #[test]
    fn add_matches_candle() {
        let dev = candle_core::Device::Cpu;
        let a = Tensor::randn(0f32, 1.0, (3, 70_001), &dev).unwrap();
        let b = Tensor::randn(0f32, 1.0, (3, 70_001), &dev).unwrap();
        assert_eq!(
            max_abs_diff(&add(&a, &b).unwrap(), &(&a + &b).unwrap()),
            0.0
        );
        let t = b.t().unwrap().t().unwrap();
        assert_eq!(
            max_abs_diff(&add(&a, &t).unwrap(), &(&a + &b).unwrap()),
            0.0
        );
        let bt = Tensor::randn(0f32, 1.0, (70_001, 3), &dev)
            .unwrap()
            .t()
            .unwrap();
        assert_eq!(
            max_abs_diff(&add(&a, &bt).unwrap(), &(&a + &bt).unwrap()),
            0.0
        );
        assert!(add(&a, &Tensor::zeros(3, DType::F32, &dev).unwrap()).is_err());
    }

    #[test]
    fn channel_layouts_match_permutes() {
        let dev = candle_core::Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (2, 5, 7, 9), &dev).unwrap();
        let cl = channels_last(&x).unwrap();
        assert_eq!(cl.dims(), &[2, 7, 9, 5]);
        let want = x.permute((0, 2, 3, 1)).unwrap().contiguous().unwrap();
        assert_eq!(max_abs_diff(&cl, &want), 0.0);
        assert_eq!(max_abs_diff(&channels_first(&cl).unwrap(), &x), 0.0);
        // a channels-first view of channels-last data is already laid out
        let view = cl.permute((0, 3, 1, 2)).unwrap();
        assert_eq!(max_abs_diff(&channels_last(&view).unwrap(), &cl), 0.0);
    }

    #[test]
    fn sigmoid_affine_equals_candle_ops() {
        let dev = candle_core::Device::Cpu;
        let x = (Tensor::randn(0f32, 8.0, (1, 1, 300, 301), &dev).unwrap())
            .contiguous()
            .unwrap();
        for (scale, bias) in [(20.0, -10.0), (1.0, 0.0)] {
            let want = candle_nn::ops::sigmoid(&x)
                .unwrap()
                .affine(scale, bias)
                .unwrap();
            assert_eq!(
                max_abs_diff(&sigmoid_affine(&x, scale, bias).unwrap(), &want),
                0.0
            );
        }
    }

    /// The fused two-layer kernel gives exactly the two layers run apart, in f32 and in
    /// bf16 (native where the CPU has bf16 products, emulated elsewhere): odd widths, a
    /// tail of rows and a single row included, on all threads and on one.
    #[test]
    fn fused_mlp_equals_its_layers() {
        let dev = candle_core::Device::Cpu;
        for (m, k, h, n, act) in [
            (300, 96, 384, 96, Activation::Gelu),
            (77, 40, 70, 33, Activation::Relu),
            (1, 256, 2048, 256, Activation::Relu),
        ] {
            let layer = |i: usize, o: usize, tag: &str| {
                let w = sam2_testkit::seeded_input(3, &format!("{tag}.w"), &[o, i], &dev).unwrap();
                let b = sam2_testkit::seeded_input(3, &format!("{tag}.b"), &[o], &dev).unwrap();
                Linear::new(w, Some(b))
            };
            let (fc1, fc2) = (layer(k, h, "fc1"), layer(h, n, "fc2"));
            let x = sam2_testkit::seeded_input(3, "x", &[1, m, k], &dev).unwrap();
            for precision in [crate::Precision::Bf16, crate::Precision::F32] {
                crate::with_precision(precision, || {
                    let want = linear(&fc2, &linear_act(&fc1, &x, act).unwrap()).unwrap();
                    let got = mlp2(&fc1, act, &fc2, &x).unwrap();
                    assert_eq!(got.dims(), &[1, m, n]);
                    assert_eq!(
                        max_abs_diff(&got, &want),
                        0.0,
                        "{precision:?} {m}x{k}x{h}x{n}"
                    );
                });
            }
        }
    }

    #[test]
    fn add_scaled_matches_candle() {
        let dev = candle_core::Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (1, 40, 33, 64), &dev).unwrap();
        let y = Tensor::randn(0f32, 1.0, (1, 40, 33, 64), &dev).unwrap();
        let g = Tensor::randn(0f32, 1e-3, 64, &dev).unwrap();
        let want = (&x + y.broadcast_mul(&g).unwrap()).unwrap();
        assert_eq!(max_abs_diff(&add_scaled(&x, &y, &g).unwrap(), &want), 0.0);
    }

    #[test]
    fn gelu_matches_candle() {
        let dev = candle_core::Device::Cpu;
        let x = (Tensor::randn(0f32, 3., (7, 1000), &dev).unwrap())
            .contiguous()
            .unwrap();
        let want = x.gelu_erf().unwrap();
        let ours = Activation::Gelu.apply_owned(x.copy().unwrap()).unwrap();
        // a transposed view takes the copying path and leaves its source alone
        let xt = x.t().unwrap();
        let strided = Activation::Gelu.apply_owned(xt.clone()).unwrap();
        let err_t = max_abs_diff(&strided, &want.t().unwrap());
        assert!(err_t < 2e-6, "strided: max abs err {err_t}");
        assert_eq!(
            xt.t().unwrap().to_vec2::<f32>().unwrap(),
            x.to_vec2::<f32>().unwrap()
        );
        let err = max_abs_diff(&ours, &want);
        assert!(err < 2e-6, "max abs err {err}");
        let relu = Activation::Relu.apply(&x).unwrap();
        assert_eq!(max_abs_diff(&relu, &x.relu().unwrap()), 0.0);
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
        let ours = linear(&lin, &x).unwrap();
        assert_eq!(ours.dims(), &[2, 1000, 37]);
        assert!(max_abs_diff(&ours, &plain) < 2e-5);
        for (act, want) in [
            (Activation::Relu, plain.relu().unwrap()),
            (Activation::Gelu, plain.gelu_erf().unwrap()),
        ] {
            let ours = linear_act(&lin, &x, act).unwrap();
            let err = max_abs_diff(&ours, &want);
            assert!(err < 2e-5, "{act:?}: max abs err {err}");
        }
    }
}
