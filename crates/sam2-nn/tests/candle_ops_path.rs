//! The candle-ops path of every block (the code CUDA and Metal run) against the
//! hand-written CPU kernels, on CPU: each block is called twice on the same f32
//! inputs, once as dispatched (kernels) and once under
//! `with_backend(Backend::CandleOps, ..)`, which takes the GPU's branch of the one
//! dispatch point (`sam2_nn::kernels::dispatch`).
//!
//! Tolerances: f32, max abs difference ≤ 1e-4 relative to the largest output
//! magnitude (the paths differ only in the order of f32 sums; measured ≤ 2e-6);
//! bf16 products ≤ 2⁻⁷ of it (both round the operands to bf16 and sum in f32, the
//! candle path also rounds the product's result to bf16: one bf16 step).

use candle_core::{DType, Device, Module, Tensor};
use sam2_nn::kernels::{uses_kernels, with_backend, Backend};
use sam2_nn::{
    Activation, AxialRope, Conv2d, Conv2dConfig, ConvTranspose2x2, DepthwiseConv2d, LayerNorm2d,
    Precision,
};
use sam2_testkit::{max_abs_diff, seeded_input, seeded_var_builder};

const F32_TOL: f32 = 1e-4;
const BF16_TOL: f32 = 1.0 / 128.0;

fn absmax(t: &Tensor) -> f32 {
    t.abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// Runs `f` on both paths in `precision` and checks they agree within `tol` of the
/// largest output magnitude.
fn both_paths(name: &str, precision: Precision, tol: f32, f: impl Fn() -> Tensor) {
    let x = Tensor::zeros(1, DType::F32, &Device::Cpu).unwrap();
    if !uses_kernels(&[&x]) {
        // SAMOSA_KERNELS=candle: both calls would take the same path
        return;
    }
    let kernels = sam2_nn::with_precision(precision, &f);
    let ops = with_backend(Backend::CandleOps, || {
        assert!(!uses_kernels(&[&x]));
        sam2_nn::with_precision(precision, &f)
    });
    assert_eq!(kernels.dims(), ops.dims(), "{name}: shapes");
    assert_eq!(ops.dtype(), DType::F32, "{name}: the candle path gives f32");
    let scale = absmax(&kernels).max(1e-6);
    let err = max_abs_diff(&kernels, &ops) / scale;
    println!(
        "{name} ({}): relative max difference {err:.2e}",
        precision.name()
    );
    assert!(
        err <= tol,
        "{name} ({}): kernels and candle ops differ by {err:e} of the max |value| {scale}",
        precision.name()
    );
}

fn input(name: &str, shape: &[usize]) -> Tensor {
    seeded_input(7, name, shape, &Device::Cpu).unwrap()
}

#[test]
fn attention_matmul_and_linear_agree_on_both_paths() {
    for precision in [Precision::F32, Precision::Bf16] {
        let tol = if precision == Precision::F32 {
            F32_TOL
        } else {
            BF16_TOL
        };
        // self-attention and a memory-attention-like long key set (several chunks)
        for (nq, nk) in [(64, 64), (300, 2100)] {
            let q = input("q", &[1, 2, nq, 32]);
            let k = input("k", &[1, 2, nk, 32]);
            let v = input("v", &[1, 2, nk, 32]);
            both_paths(&format!("attention {nq}x{nk}"), precision, tol, || {
                sam2_nn::attention(&q, &k, &v, 1.0 / 32f64.sqrt()).unwrap()
            });
        }
        let a = input("a", &[3, 37, 19]);
        let b2 = input("b2", &[19, 45]);
        let b3 = input("b3", &[3, 19, 45]);
        let bt = input("bt", &[45, 19]).t().unwrap();
        for (name, b) in [("shared", &b2), ("batched", &b3), ("transposed", &bt)] {
            both_paths(&format!("matmul {name}"), precision, tol, || {
                sam2_nn::matmul(&a, b).unwrap()
            });
        }
        let lin = candle_nn::linear(19, 37, seeded_var_builder(3, &Device::Cpu)).unwrap();
        for act in [None, Some(Activation::Relu), Some(Activation::Gelu)] {
            both_paths(&format!("linear {act:?}"), precision, tol, || match act {
                None => sam2_nn::linear(&lin, &a).unwrap(),
                Some(act) => sam2_nn::linear_act(&lin, &a, act).unwrap(),
            });
        }
    }
}

#[test]
fn convolutions_agree_on_both_paths() {
    let dev = Device::Cpu;
    for precision in [Precision::F32, Precision::Bf16] {
        let tol = if precision == Precision::F32 {
            F32_TOL
        } else {
            BF16_TOL
        };
        // Hiera's patch embedding (7x7, stride 4, padding 3), the mask downsampler's
        // 3x3 stride 2 and a 1x1 projection
        for (cfg, side) in [
            ((3, 16, 7, 4, 3), 64),
            ((4, 8, 3, 2, 1), 32),
            ((16, 8, 1, 1, 0), 16),
        ] {
            let (in_channels, out_channels, kernel, stride, padding) = cfg;
            let conv = Conv2d::new(
                &Conv2dConfig {
                    in_channels,
                    out_channels,
                    kernel,
                    stride,
                    padding,
                },
                seeded_var_builder(4, &dev),
            )
            .unwrap();
            let x = input("conv", &[2, in_channels, side, side]);
            both_paths(&format!("conv2d {cfg:?}"), precision, tol, || {
                conv.forward(&x).unwrap()
            });
        }
        let up = ConvTranspose2x2::new(16, 8, seeded_var_builder(5, &dev)).unwrap();
        let x = input("up", &[2, 16, 9, 7]);
        both_paths("conv transpose 2x2", precision, tol, || {
            up.forward(&x).unwrap()
        });
    }
    // depthwise convolution (the memory encoder's CXBlock), layer norm, activations:
    // f32 on both paths in either precision
    let dw = DepthwiseConv2d::new(24, 7, seeded_var_builder(6, &dev)).unwrap();
    let x = input("dw", &[2, 11, 13, 24]);
    both_paths("depthwise 7x7", Precision::F32, F32_TOL, || {
        dw.forward_nhwc(&x).unwrap()
    });
    let ln = LayerNorm2d::new(24, seeded_var_builder(8, &dev)).unwrap();
    let x = input("ln", &[2, 24, 9, 10]);
    both_paths("layer norm 2d", Precision::F32, F32_TOL, || {
        ln.forward(&x).unwrap()
    });
    both_paths("layer norm 2d + gelu", Precision::F32, F32_TOL, || {
        ln.forward_act(&x, Activation::Gelu).unwrap()
    });
    // in one pass the values of the two apart
    let fused = ln.forward_act(&x, Activation::Gelu).unwrap();
    let apart = Activation::Gelu.apply(&ln.forward(&x).unwrap()).unwrap();
    assert_eq!(max_abs_diff(&fused, &apart), 0.0, "norm + gelu fused");
    for act in [Activation::Gelu, Activation::Relu] {
        let x = input("act", &[3, 1000]);
        both_paths(&format!("{act:?}"), Precision::F32, F32_TOL, || {
            act.apply(&x).unwrap()
        });
    }
}

#[test]
fn rope_and_softmax_agree_on_both_paths() {
    let rope = AxialRope::new(16, 8, 8, 10000.0, &Device::Cpu).unwrap();
    // 2 rotated copies of the 8x8 grid plus 5 unrotated pointer tokens
    let x = input("rope", &[1, 2, 2 * 64 + 5, 16]);
    both_paths("axial rope", Precision::F32, F32_TOL, || {
        rope.apply_prefix(&x, 128).unwrap()
    });
    let s = input("softmax", &[4, 33, 500]);
    both_paths("softmax", Precision::F32, F32_TOL, || {
        sam2_nn::kernels::softmax_last_dim_owned(s.copy().unwrap()).unwrap()
    });
}
