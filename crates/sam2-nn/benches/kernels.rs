//! Throughput of the matmul and attention kernels on the shapes of a SAM 2.1 tiny
//! frame at 1024² (f32, CPU): `cargo bench -p sam2-nn --bench kernels`.
//! `KERNEL_BENCH_ITERS` (default 5) runs per shape; the fastest is printed.
//! `KERNEL_BENCH_CLOCK=cpu` times with the process CPU clock instead of the wall
//! clock: with `RAYON_NUM_THREADS=1` that compares kernels on a machine other work
//! shares (the GFLOP/s are then per core). `KERNEL_BENCH_PRECISION=bf16` runs the
//! linear layers and attention in bf16 (the `into a buffer` column stays f32);
//! `KERNEL_BENCH_ONLY=s1` runs only the shapes whose name contains `s1`.

use candle_core::{DType, Device, Tensor};
use std::time::Instant;

/// The fastest run: on a shared machine, the one least disturbed.
fn fastest(v: Vec<f64>) -> f64 {
    v.into_iter().fold(f64::INFINITY, f64::min)
}

#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

extern "C" {
    fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
}

/// Seconds of CPU time this process has used.
fn cpu_seconds() -> f64 {
    const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: `ts` is a valid `struct timespec` for the call to fill.
    unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.sec as f64 + ts.nsec as f64 * 1e-9
}

fn time<F: FnMut()>(iters: usize, mut f: F) -> f64 {
    let cpu = std::env::var("KERNEL_BENCH_CLOCK").as_deref() == Ok("cpu");
    f();
    fastest(
        (0..iters)
            .map(|_| {
                let (t, c) = (Instant::now(), cpu_seconds());
                f();
                if cpu {
                    cpu_seconds() - c
                } else {
                    t.elapsed().as_secs_f64()
                }
            })
            .collect(),
    )
}

fn main() -> candle_core::Result<()> {
    sam2_nn::kernels::keep_freed_memory();
    let iters: usize = std::env::var("KERNEL_BENCH_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let precision: sam2_nn::Precision = std::env::var("KERNEL_BENCH_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()
        .map_err(candle_core::Error::msg)?;
    let dev = Device::Cpu;
    println!(
        "{} threads, CPU level {:?}, {}",
        candle_core::utils::get_num_threads(),
        sam2_nn::kernels::cpu_level(),
        precision.name()
    );
    // (what, M, K, N): x [M, K] · Wᵀ [K, N]
    let shapes = [
        ("trunk s1 qkv", 65536, 96, 288),
        ("trunk s1 mlp fc1", 65536, 96, 384),
        ("trunk s1 mlp fc2", 65536, 384, 96),
        ("trunk s3 qkv", 4096, 384, 1152),
        ("trunk s3 mlp fc1", 4096, 384, 1536),
        ("trunk s3 mlp fc2", 4096, 1536, 384),
        ("memory attn mlp fc1", 4096, 256, 2048),
        ("memory attn k_proj", 28672, 64, 256),
        ("large s1 qkv", 65536, 144, 432),
        ("large s2 qkv", 16384, 288, 864),
        ("large s3 qkv", 4096, 576, 1728),
        ("large s3 mlp fc2", 4096, 2304, 576),
        ("square 2048", 2048, 2048, 2048),
        ("memory enc fuser fc1", 4096, 256, 1024),
        ("memory enc fuser fc2", 4096, 1024, 256),
    ];
    let only = std::env::var("KERNEL_BENCH_ONLY").unwrap_or_default();
    for (what, m, k, n) in shapes {
        if !what.contains(&only) {
            continue;
        }
        let x = Tensor::randn(0f32, 1.0, (m, k), &dev)?;
        let w = Tensor::randn(0f32, 1.0, (n, k), &dev)?;
        let b = Tensor::randn(0f32, 1.0, n, &dev)?;
        let layer = candle_nn::Linear::new(w.clone(), Some(b));
        let wt = w.t()?;
        let candle = time(iters, || {
            x.matmul(&wt).unwrap();
        });
        let ours = time(iters, || {
            sam2_nn::with_precision(precision, || sam2_nn::linear(&layer, &x)).unwrap();
        });
        let (xs, ws) = (
            x.flatten_all()?.to_vec1::<f32>()?,
            w.flatten_all()?.to_vec1::<f32>()?,
        );
        let mut out = vec![0f32; m * n];
        let kernel = time(iters, || {
            sam2_nn::kernels::matmul_f32(
                &xs,
                &ws,
                sam2_nn::kernels::Strides::transposed(k),
                &mut out,
                (m, k, n),
            )
        });
        let gflop = 2.0 * (m * k * n) as f64 / 1e9;
        println!(
            "{what:>22}: [{m}x{k}]·[{k}x{n}] linear {:8.2} ms {:6.1} GFLOP/s (into a buffer {:6.1}, candle matmul {:6.1})",
            ours * 1e3,
            gflop / ours,
            gflop / kernel,
            gflop / candle
        );
    }
    // two-layer MLPs with GELU: (what, rows, in, hidden, out)
    let mlps = [
        ("trunk s1 mlp", 65536, 96, 384, 96),
        ("trunk s2 mlp", 16384, 192, 768, 192),
        ("trunk s3 mlp", 4096, 384, 1536, 384),
        ("trunk s4 mlp", 1024, 768, 3072, 768),
        ("memory attn mlp", 4096, 256, 2048, 256),
        ("memory enc fuser mlp", 4096, 256, 1024, 256),
    ];
    for (what, m, k, h, n) in mlps {
        if !what.contains(&only) {
            continue;
        }
        let layer = |i: usize, o: usize| -> candle_core::Result<candle_nn::Linear> {
            Ok(candle_nn::Linear::new(
                Tensor::randn(0f32, 0.1, (o, i), &dev)?,
                Some(Tensor::randn(0f32, 0.1, o, &dev)?),
            ))
        };
        let (fc1, fc2) = (layer(k, h)?, layer(h, n)?);
        let x = Tensor::randn(0f32, 1.0, (m, k), &dev)?;
        let gelu = sam2_nn::Activation::Gelu;
        let fused = time(iters, || {
            sam2_nn::with_precision(precision, || sam2_nn::mlp2(&fc1, gelu, &fc2, &x)).unwrap();
        });
        let apart = time(iters, || {
            sam2_nn::with_precision(precision, || {
                sam2_nn::linear(&fc2, &sam2_nn::linear_act(&fc1, &x, gelu)?)
            })
            .unwrap();
        });
        let gflop = 2.0 * (m * h * (k + n)) as f64 / 1e9;
        println!(
            "{what:>22}: [{m}x{k}] -> {h} -> {n} fused {:8.2} ms {:6.1} GFLOP/s (layers apart {:8.2} ms {:6.1})",
            fused * 1e3,
            gflop / fused,
            apart * 1e3,
            gflop / apart
        );
    }
    // attention: (what, groups, Nq, Nk, d, dv)
    let attn = [
        ("trunk s1 window", 1024, 64, 64, 96, 96),
        ("trunk s2 window", 2048, 16, 16, 96, 96),
        ("trunk s3 window", 100, 196, 196, 96, 96),
        ("trunk s4 window", 200, 49, 49, 96, 96),
        ("trunk s3 global", 4, 4096, 4096, 96, 96),
        ("memory self", 1, 4096, 4096, 256, 256),
        ("memory cross (full bank)", 1, 4096, 28736, 256, 64),
    ];
    for (what, g, nq, nk, d, dv) in attn {
        if !what.contains(&only) {
            continue;
        }
        let q = Tensor::randn(0f32, 1.0, (g, nq, d), &dev)?;
        let k = Tensor::randn(0f32, 1.0, (g, nk, d), &dev)?;
        let v = Tensor::randn(0f32, 1.0, (g, nk, dv), &dev)?;
        let scale = 1.0 / (d as f64).sqrt();
        let s = time(iters, || {
            sam2_nn::with_precision(precision, || sam2_nn::attention(&q, &k, &v, scale)).unwrap();
        });
        let flops = 2.0 * (g * nq * nk * (d + dv)) as f64;
        println!(
            "{what:>22}: {g}x[{nq}x{nk}] d {d} dv {dv} {:8.2} ms {:7.1} GFLOP/s",
            s * 1e3,
            flops / s / 1e9
        );
    }
    // convolutions: (what, in, out, kernel, stride, padding, input side)
    let convs = [
        ("trunk patch embed", 3, 96, 7, 4, 3, 1024),
        ("memory enc downsampler 1", 1, 4, 3, 2, 1, 1024),
        ("memory enc downsampler 2", 4, 16, 3, 2, 1, 512),
        ("memory enc downsampler 3", 16, 64, 3, 2, 1, 256),
        ("memory enc downsampler 4", 64, 256, 3, 2, 1, 128),
    ];
    for (what, cin, cout, k, stride, padding, side) in convs {
        if !what.contains(&only) {
            continue;
        }
        let cfg = sam2_nn::Conv2dConfig {
            in_channels: cin,
            out_channels: cout,
            kernel: k,
            stride,
            padding,
        };
        let weights = std::collections::HashMap::from([
            (
                "weight".to_string(),
                Tensor::randn(0f32, 1.0, (cout, cin, k, k), &dev)?,
            ),
            ("bias".to_string(), Tensor::randn(0f32, 1.0, cout, &dev)?),
        ]);
        let vb = candle_nn::VarBuilder::from_tensors(weights, DType::F32, &dev);
        let conv = sam2_nn::Conv2d::new(&cfg, vb).map_err(candle_core::Error::wrap)?;
        let x = Tensor::randn(0f32, 1.0, (1, cin, side, side), &dev)?;
        let s = time(iters, || {
            sam2_nn::with_precision(precision, || conv.forward(&x)).unwrap();
        });
        let out = (side + 2 * padding - k) / stride + 1;
        let gflop = 2.0 * (cout * cin * k * k * out * out) as f64 / 1e9;
        println!(
            "{what:>24}: {cin}->{cout} {k}x{k}/{stride} on {side}² {:8.2} ms {:6.1} GFLOP/s",
            s * 1e3,
            gflop / s
        );
    }
    // the memory encoder's fuser, and RepViT's token mixers (stride 1) and
    // downsampling (stride 2) at EdgeTAM's stage 0 and stage 2
    for (what, c, side, k, stride) in [
        ("memory enc fuser dwconv", 256, 64, 7, 1),
        ("repvit s0 dwconv", 48, 256, 3, 1),
        ("repvit s2 dwconv", 192, 64, 3, 1),
        ("repvit s1 dwconv stride 2", 48, 256, 3, 2),
    ] {
        if !what.contains(&only) {
            continue;
        }
        let weight = Tensor::randn(0f32, 1.0, (c, 1, k, k), &dev)?;
        let bias = Tensor::randn(0f32, 1.0, c, &dev)?;
        let conv = sam2_nn::DepthwiseConv2d::from_weights(weight, bias, stride)
            .map_err(candle_core::Error::wrap)?;
        let x = Tensor::randn(0f32, 1.0, (1, side, side, c), &dev)?;
        let s = time(iters, || {
            conv.forward_nhwc(&x).unwrap();
        });
        let out_side = (side - 1) / stride + 1;
        let gflop = 2.0 * (c * k * k * out_side * out_side) as f64 / 1e9;
        println!(
            "{what:>24}: {c} channels {k}x{k} on {side}² {:8.2} ms {:6.1} GFLOP/s",
            s * 1e3,
            gflop / s
        );
    }
    // the layout changes between channels-first maps (convolutions, the reference's
    // outputs) and the blocks that run channels-last: (what, channels, side)
    for (what, c, side) in [
        ("layout 256x64² (mem enc, decoder)", 256, 64),
        ("layout 64x64² (mem enc output)", 64, 64),
    ] {
        if !what.contains(&only) {
            continue;
        }
        let x = Tensor::randn(0f32, 1.0, (1, c, side, side), &dev)?;
        let nhwc = sam2_nn::channels_last(&x)?;
        let to_last = time(iters, || {
            sam2_nn::channels_last(&x).unwrap();
        });
        let to_first = time(iters, || {
            sam2_nn::channels_first(&nhwc).unwrap();
        });
        let gb = (2 * 4 * c * side * side) as f64 / 1e9;
        println!(
            "{what:>34}: to channels-last {:6.2} ms {:5.1} GB/s, to channels-first {:6.2} ms {:5.1} GB/s",
            to_last * 1e3,
            gb / to_last,
            to_first * 1e3,
            gb / to_first
        );
    }
    Ok(())
}
