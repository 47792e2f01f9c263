//! Memory attention and memory encoder wall time on CPU, seeded weights, SAM 2.1
//! (or EdgeTAM) at 1024² (64² features).
//!
//! `RAYON_NUM_THREADS=2 cargo bench -p sam2-memory --bench memory`
//! Environment: `MEMORY_BENCH_ITERS` (default 3), `MEMORY_BENCH_PRECISION` (f32 |
//! bf16 | auto, default f32), `MEMORY_BENCH_ONLY` (`attention` or `encoder`),
//! `MEMORY_BENCH_MODEL` (`sam2.1`, the default, or `edgetam`: two layers over memories
//! compressed to 512 tokens, and the Perceiver in the encoder). Compare with
//! `tools/bench_reference_memory.py` on the same machine in the same session.

use candle_core::{Device, Tensor};
use sam2_memory::{MemoryPath, MemoryPathConfig, MemoryQuery, ObjectPointer, SpatialMemory};
use sam2_nn::{PositionEmbeddingSine, PositionEmbeddingSineConfig};
use sam2_testkit::{seeded_input, seeded_var_builder};
use std::time::Instant;

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn time<T>(label: &str, iters: usize, mut f: impl FnMut() -> T) {
    let t = Instant::now();
    f();
    let warm = t.elapsed().as_secs_f64();
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    println!(
        "{label}: median {:.3} s, min {:.3} s, max {:.3} s over {iters} runs (warm-up {warm:.3} s)",
        times[iters / 2],
        times[0],
        times[iters - 1]
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    sam2_nn::kernels::keep_freed_memory();
    let iters: usize = env_or("MEMORY_BENCH_ITERS", 3);
    let precision: sam2_nn::Precision = std::env::var("MEMORY_BENCH_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()?;
    let only = std::env::var("MEMORY_BENCH_ONLY").unwrap_or_default();
    let model = std::env::var("MEMORY_BENCH_MODEL").unwrap_or_else(|_| "sam2.1".into());
    let cfg = match model.as_str() {
        "sam2.1" => MemoryPathConfig::sam21(),
        "edgetam" => MemoryPathConfig::edgetam(),
        other => return Err(format!("MEMORY_BENCH_MODEL={other}: sam2.1 or edgetam").into()),
    };
    let dev = Device::Cpu;
    let path = MemoryPath::new(&cfg, seeded_var_builder(1, &dev))?;
    let feat = seeded_input(1, "feat", &[1, 256, 64, 64], &dev)?;
    let pos = PositionEmbeddingSine::new(&PositionEmbeddingSineConfig::new(256))?.forward(&feat)?;
    let mem_pos = PositionEmbeddingSine::new(&PositionEmbeddingSineConfig::new(64))?
        .encoding(64, 64, &dev)?;
    let mems: Vec<SpatialMemory> = (0..7)
        .map(|t| {
            let features = seeded_input(1, &format!("mem.{t}"), &[1, 64, 64, 64], &dev)?;
            let (features, pos_enc) = match path.perceiver() {
                Some(p) => p.forward(&features, &mem_pos)?,
                None => (features, mem_pos.clone()),
            };
            Ok(SpatialMemory {
                features,
                pos_enc,
                t_pos: t,
            })
        })
        .collect::<Result<_, Box<dyn std::error::Error>>>()?;
    let ptrs: Vec<ObjectPointer> = (0..16)
        .map(|d| {
            Ok(ObjectPointer {
                pointer: seeded_input(1, &format!("ptr.{d}"), &[1, 256], &dev)?,
                frame_distance: if d == 0 { 20 } else { d },
            })
        })
        .collect::<candle_core::Result<_>>()?;
    println!(
        "{model} memory path, {} threads, {}",
        candle_core::utils::get_num_threads(),
        precision.name()
    );
    let run = |m: &[SpatialMemory], p: &[ObjectPointer]| -> Tensor {
        let query = MemoryQuery {
            is_init: false,
            memories: m,
            pointers: p,
            num_frames: None,
        };
        sam2_nn::with_precision(precision, || path.condition(&feat, &pos, &query).unwrap())
    };
    let tokens = |m: usize, p: usize| mems[0].features.elem_count() / 64 * m + 4 * p;
    if only != "encoder" {
        time(
            &format!(
                "memory attention, 1 memory + 1 pointer ({} tokens)",
                tokens(1, 1)
            ),
            iters,
            || run(&mems[..1], &ptrs[..1]),
        );
        time(
            &format!(
                "memory attention, full bank 7 memories + 16 pointers ({} tokens)",
                tokens(7, 16)
            ),
            iters,
            || run(&mems, &ptrs),
        );
    }
    if only == "attention" {
        return Ok(());
    }
    let logits = seeded_input(1, "mask", &[1, 1, 1024, 1024], &dev)?;
    let score = Tensor::new(&[[1f32]], &dev)?;
    time("memory encoder (incl. mask preprocessing)", iters, || {
        sam2_nn::with_precision(precision, || {
            path.encode(&feat, &logits, &score, false).unwrap()
        })
    });
    Ok(())
}
