//! Image encoder (trunk + neck) wall time on CPU, seeded weights, one 1024² frame.
//!
//! `RAYON_NUM_THREADS=2 cargo bench -p sam2 --bench image_encoder`
//! Environment: `IMAGE_BENCH_MODEL` (tiny | small | base_plus | large | edgetam,
//! default tiny), `IMAGE_BENCH_SIZE` (default 1024), `IMAGE_BENCH_ITERS` (default 5),
//! `IMAGE_BENCH_PRECISION` (f32 | bf16 | auto, default f32).
//! Compare with `tools/bench_reference_encoder.py` on the same machine.

use candle_core::Device;
use sam2::{parse_variant, Sam2Config};
use std::time::Instant;

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    sam2_nn::kernels::keep_freed_memory();
    let preset_name = std::env::var("IMAGE_BENCH_MODEL").unwrap_or_else(|_| "tiny".into());
    let preset =
        parse_variant(&preset_name).ok_or_else(|| format!("unknown model {preset_name}"))?;
    let size: usize = env_or("IMAGE_BENCH_SIZE", 1024);
    let iters: usize = env_or("IMAGE_BENCH_ITERS", 5);
    let precision: sam2_nn::Precision = std::env::var("IMAGE_BENCH_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()?;
    let dev = Device::Cpu;
    let vb = sam2_testkit::seeded_var_builder(1, &dev);
    let encoder = Sam2Config::official(preset)
        .image_encoder
        .build(vb.pp("image_encoder"))?;
    let x = sam2_testkit::parity_input(&sam2_testkit::crossing_frame_u8(), size)?;
    let threads = candle_core::utils::get_num_threads();
    let forward =
        |x: &candle_core::Tensor| sam2_nn::with_precision(precision, || encoder.forward(x));
    let t0 = Instant::now();
    forward(&x)?;
    println!(
        "{preset_name} image encoder {size}x{size}, {}, {threads} threads: warm-up {:.3} s",
        precision.name(),
        t0.elapsed().as_secs_f64()
    );
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        let out = forward(&x)?;
        // the outputs are computed eagerly; touching them keeps the work honest
        let _ = out.vision_features.dims();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    println!(
        "trunk+neck: median {:.3} s, min {:.3} s, max {:.3} s over {iters} runs",
        times[iters / 2],
        times[0],
        times[iters - 1]
    );
    Ok(())
}
