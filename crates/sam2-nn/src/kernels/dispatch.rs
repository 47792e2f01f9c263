//! Which code runs a block: the hand-written CPU kernels of this module, or
//! candle's tensor ops. This is the one place that decides it (next to [`super::cpu`],
//! which decides the instruction set the kernels use), for every block of this crate
//! and of the model crates:
//!
//! | block | kernels (CPU, f32) | candle ops (CUDA, Metal, other dtypes) |
//! |---|---|---|
//! | [`crate::attention`] | fused online-softmax attention (`flash.rs`, `bf16.rs`) | `matmul` + `softmax_last_dim` + `matmul` over query chunks |
//! | [`crate::matmul`], [`crate::linear`], [`crate::linear_act`] | blocked products with bias/activation epilogue (`gemm.rs`) | `matmul` / [`candle_nn::Linear`], then `relu` / `gelu_erf` |
//! | [`crate::Activation`] | in-place GELU (erf) / ReLU (`pointwise.rs`) | `gelu_erf` / `relu` |
//! | softmax of attention scores | in-place last-dim softmax (`softmax.rs`) | `candle_nn::ops::softmax_last_dim` |
//! | [`crate::Conv2d`] | im2col + blocked product | `conv2d` |
//! | [`crate::DepthwiseConv2d`] | channels-last depthwise kernel (`depthwise.rs`) | grouped `conv2d` |
//! | [`crate::LayerNorm2d`] | channels-first layer norm (`norm.rs`) | `candle_nn::ops::layer_norm` on a channels-last copy |
//! | [`crate::AxialRope`] | one-pass rotation on the host | `narrow` / `cat` / `broadcast_mul` |
//! | Hiera's max pooling | channels-last pooling (`pool.rs`) | `max_pool2d` |
//!
//! The candle-ops path is the one CUDA and Metal run. CI has no GPU, so the tests
//! run it on CPU with [`with_backend`]`(Backend::CandleOps, ..)` and compare it
//! with the kernels; `SAMOSA_KERNELS=candle` forces it for a whole process (e.g.
//! `samosa track` on CPU through the path a GPU takes).
//!
//! Precision on the candle-ops path: under [`crate::Precision::Bf16`] the matrix
//! products (matmul, linear, attention's two products) run in bf16 and give f32
//! results ([`candle_product`]); candle's CUDA matmul accumulates bf16 products in
//! f32 (cuBLAS `CUBLAS_COMPUTE_32F`), as `torch.autocast` does. Convolutions take
//! bf16-rounded operands and run in f32 ([`candle_rounded_product`]).
//! Normalization, softmax, activations and position encodings stay f32, as on the
//! kernels' path.

use candle_core::{DType, Tensor};
use std::cell::Cell;
use std::sync::OnceLock;

/// The code a block runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// The hand-written CPU kernels (dense f32 host memory).
    Kernels,
    /// candle's tensor ops: any device, any dtype.
    CandleOps,
}

thread_local! {
    static FORCED: Cell<Option<Backend>> = const { Cell::new(None) };
}

fn forced_by_env() -> bool {
    static CANDLE: OnceLock<bool> = OnceLock::new();
    *CANDLE.get_or_init(|| {
        std::env::var("SAMOSA_KERNELS")
            .map(|v| v.trim().eq_ignore_ascii_case("candle"))
            .unwrap_or(false)
    })
}

/// The backend for a block whose operands are `tensors`: [`Backend::Kernels`] when
/// all are f32 on the CPU and neither [`with_backend`] nor `SAMOSA_KERNELS=candle`
/// asks for candle's ops; [`Backend::CandleOps`] otherwise.
pub fn backend(tensors: &[&Tensor]) -> Backend {
    let host_f32 = tensors
        .iter()
        .all(|t| t.device().is_cpu() && t.dtype() == DType::F32);
    if !host_f32 || forced_by_env() || FORCED.with(|f| f.get()) == Some(Backend::CandleOps) {
        Backend::CandleOps
    } else {
        Backend::Kernels
    }
}

/// Whether the kernels run a block on `tensors` ([`backend`]).
pub fn uses_kernels(tensors: &[&Tensor]) -> bool {
    backend(tensors) == Backend::Kernels
}

/// Runs `f` with the blocks called on this thread restricted to `backend`
/// (`Backend::Kernels` only lifts an outer restriction: tensors that are not f32 on
/// the CPU still take candle's ops), then restores the previous choice.
pub fn with_backend<R>(backend: Backend, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<Backend>);
    impl Drop for Restore {
        fn drop(&mut self) {
            FORCED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FORCED.with(|c| c.replace(Some(backend))));
    f()
}

/// `op` on the operands of a product on the candle-ops path, in the current
/// [`crate::Precision`]: f32 operands as they are, or rounded to bf16 under
/// [`crate::Precision::Bf16`] (the result is cast back to f32). Operands of other
/// dtypes are passed through.
pub fn candle_product<const N: usize>(
    operands: [&Tensor; N],
    op: impl FnOnce([&Tensor; N]) -> candle_core::Result<Tensor>,
) -> candle_core::Result<Tensor> {
    let bf16 = crate::current_precision() == crate::Precision::Bf16
        && operands.iter().all(|t| t.dtype() == DType::F32);
    if !bf16 {
        return op(operands);
    }
    let cast = operands
        .iter()
        .map(|t| t.to_dtype(DType::BF16))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let refs: [&Tensor; N] = std::array::from_fn(|i| &cast[i]);
    op(refs)?.to_dtype(DType::F32)
}

/// `op` on the operands of a convolution on the candle-ops path: under
/// [`crate::Precision::Bf16`] the f32 operands are rounded to bf16 and the
/// convolution runs in f32 on them (the same numbers as bf16 operands with f32
/// sums; candle's CPU convolution has no bf16, and the model's convolutions are a
/// small share of its products); in f32 as they are.
pub fn candle_rounded_product<const N: usize>(
    operands: [&Tensor; N],
    op: impl FnOnce([&Tensor; N]) -> candle_core::Result<Tensor>,
) -> candle_core::Result<Tensor> {
    let bf16 = crate::current_precision() == crate::Precision::Bf16
        && operands.iter().all(|t| t.dtype() == DType::F32);
    if !bf16 {
        return op(operands);
    }
    let rounded = operands
        .iter()
        .map(|t| t.to_dtype(DType::BF16)?.to_dtype(DType::F32))
        .collect::<candle_core::Result<Vec<_>>>()?;
    op(std::array::from_fn(|i| &rounded[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn host_f32_takes_the_kernels_unless_forced() {
        let x = Tensor::zeros(4, DType::F32, &Device::Cpu).unwrap();
        let x64 = Tensor::zeros(4, DType::F64, &Device::Cpu).unwrap();
        if forced_by_env() {
            return;
        }
        assert_eq!(backend(&[&x]), Backend::Kernels);
        assert_eq!(backend(&[&x, &x64]), Backend::CandleOps);
        with_backend(Backend::CandleOps, || {
            assert_eq!(backend(&[&x]), Backend::CandleOps);
            with_backend(Backend::Kernels, || assert!(uses_kernels(&[&x])));
            assert!(!uses_kernels(&[&x]));
        });
        assert!(uses_kernels(&[&x]));
    }

    #[test]
    fn bf16_products_round_their_operands() {
        let dev = Device::Cpu;
        let a = Tensor::new(&[[1.0f32 + 1.0 / 512.0]], &dev).unwrap();
        let b = Tensor::new(&[[3.0f32]], &dev).unwrap();
        let f32 = candle_product([&a, &b], |[a, b]| a.matmul(b)).unwrap();
        assert_eq!(f32.to_vec2::<f32>().unwrap()[0][0], 3.0 + 3.0 / 512.0);
        let bf16 = crate::with_precision(crate::Precision::Bf16, || {
            candle_product([&a, &b], |[a, b]| a.matmul(b)).unwrap()
        });
        assert_eq!(bf16.dtype(), DType::F32);
        assert_eq!(bf16.to_vec2::<f32>().unwrap()[0][0], 3.0);
    }
}
