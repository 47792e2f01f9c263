//! Per-frame latency of the `sam2.1` track step at 1024² on CPU once the bank is
//! full (7 memories, 16 pointers), and the time of each module on that frame.
//! Seeded weights, real Crossing frames (looped). The reference counterpart is
//! `tools/bench_reference_track.py`; run both in the same session.
//!
//! `cargo bench -p samosa-tracker --bench track_step` (`TRACK_BENCH_FRAMES`, default 20;
//! `TRACK_BENCH_PRECISION`: `f32` (default), `bf16` or `auto`; `TRACK_BENCH_MODEL`:
//! `tiny` (default), another SAM 2.1 size, or `edgetam`). Each frame's line ends
//! with the process's resident memory; a long run (`TRACK_BENCH_FRAMES=100`) shows
//! whether its peak stays flat once the bank is full. With `TRACK_BENCH_LOCKSTEP=1`
//! each tracked frame waits for a line on stdin (and the run ends at end of input):
//! `tools/bench_side_by_side.py` so alternates our frames with the reference's.

use candle_core::Device;
use sam2::preprocess_frame;
use sam2::{FramePrompt, Sam2Config, Sam2VideoModel, Variant};
use sam2_testkit::{seeded_var_builder_with, test_data_dir};
use samosa_geometry::BBox;
use samosa_tracker::{MemoryPolicy, Sam21, Tracker, TrackerConfig};
use std::time::Instant;

#[repr(C)]
struct Timespec {
    sec: i64,
    nsec: i64,
}

extern "C" {
    fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
}

/// Seconds of CPU time this process has used (on a machine other work shares, run
/// with `RAYON_NUM_THREADS=1` and compare CPU times: they do not count waiting).
fn cpu_seconds() -> f64 {
    const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: `ts` is a valid `struct timespec` for the call to fill.
    unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.sec as f64 + ts.nsec as f64 * 1e-9
}

/// The first frame whose bank holds 7 memories and 16 object pointers.
const FULL_BANK_FRAME: usize = 16;

fn main() {
    sam2_nn::kernels::keep_freed_memory();
    let frames: usize = std::env::var("TRACK_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let precision: sam2::Precision = std::env::var("TRACK_BENCH_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()
        .unwrap();
    println!(
        "precision {} (CPU level {})",
        precision.name(),
        sam2_nn::kernels::cpu_level().name()
    );
    let variant = std::env::var("TRACK_BENCH_MODEL")
        .map(|m| sam2::parse_variant(&m).unwrap_or_else(|| panic!("TRACK_BENCH_MODEL={m}")))
        .unwrap_or(Variant::Tiny);
    // with seeded weights EdgeTAM's object would be absent on every frame (its object
    // score is about -0.2); the parity test's bias keeps it present, as tiny's is
    let constants: &[(&str, f32)] = match variant {
        Variant::EdgeTam => &[("sam_mask_decoder.pred_obj_score_head.layers.2.bias", 3.0)],
        _ => &[],
    };
    println!("model {variant}");
    let dev = Device::Cpu;
    let mut model = Sam2VideoModel::new(
        &Sam2Config::official(variant),
        seeded_var_builder_with(2024, constants, &dev),
    )
    .unwrap();
    model.set_precision(precision);
    let dir = test_data_dir().join("sequences/otb/Crossing/img");
    let load =
        |i: usize| samosa_frames::read_image(&dir.join(format!("{:04}.jpg", i % 120 + 1))).unwrap();
    let mut tracker = Tracker::sam21(
        &model,
        TrackerConfig {
            fill_hole_area: 8,
            ..TrackerConfig::default()
        },
    );
    let t = Instant::now();
    tracker
        .init(
            &load(0),
            &FramePrompt::from_box(BBox::new(205.0, 151.0, 17.0, 50.0)),
        )
        .unwrap();
    println!("frame 0 (prompted): {:.3} s", t.elapsed().as_secs_f64());
    let mut full_bank = Vec::new();
    let mut peak_at_full_bank = f64::NAN;
    let lockstep = std::env::var("TRACK_BENCH_LOCKSTEP").as_deref() == Ok("1");
    for i in 1..frames {
        if lockstep && std::io::stdin().read_line(&mut String::new()).unwrap_or(0) == 0 {
            return;
        }
        let frame = load(i);
        let t = Instant::now();
        let r = tracker.step(&frame).unwrap();
        let s = t.elapsed().as_secs_f64();
        if i >= FULL_BANK_FRAME {
            full_bank.push(s);
        }
        let p = r.times;
        let (peak, now) = sam2_nn::kernels::process_memory_mb().unwrap_or((f64::NAN, f64::NAN));
        if i == FULL_BANK_FRAME {
            peak_at_full_bank = peak;
        }
        println!(
            "frame {i}: {s:.3} s (bank: {} frames, {:.1} MB of tensors; preprocess {:.3}, \
             image encoder {:.3}, memory attention + decoder {:.3}, policy {:.3}, memory \
             encoder {:.3}, postprocess {:.3}; process memory {now:.0} MB, peak {peak:.0} MB)",
            tracker.bank().len(),
            tracker.bank().tensor_bytes() as f64 / 1e6,
            p.preprocess,
            p.image_encoder,
            p.memory_attention_and_decoder,
            p.policy,
            p.memory_encoder,
            p.postprocess
        );
    }
    full_bank.sort_by(f64::total_cmp);
    if !full_bank.is_empty() {
        println!(
            "track step at a full bank: median {:.3} s over {} frames",
            full_bank[full_bank.len() / 2],
            full_bank.len()
        );
        if let Some((peak, _)) = sam2_nn::kernels::process_memory_mb() {
            println!(
                "process memory peak (VmHWM): {peak_at_full_bank:.0} MB once the bank was full \
                 (frame {FULL_BANK_FRAME}), {peak:.0} MB after frame {}",
                frames - 1
            );
        }
    }

    // the modules on one more frame, with the bank as it is now
    let idx = frames;
    let frame = load(idx);
    let policy = Sam21::new(7, 16, None);
    let sel = policy.select(idx, tracker.bank());
    let memories: Vec<_> = sel
        .memories
        .iter()
        .map(|&(f, t)| {
            tracker
                .bank()
                .get(f)
                .unwrap()
                .output
                .spatial_memory(t)
                .unwrap()
        })
        .collect();
    let pointers: Vec<_> = sel
        .pointers
        .iter()
        .map(|&f| {
            tracker
                .bank()
                .get(f)
                .unwrap()
                .output
                .pointer(idx as i64 - f as i64)
        })
        .collect();
    let time = |label: &str, f: &mut dyn FnMut()| {
        let mut run = || sam2_nn::with_precision(precision, &mut *f);
        let flops = sam2_nn::kernels::flop_count();
        run();
        let gflop = (sam2_nn::kernels::flop_count() - flops) as f64 / 1e9;
        let (mut wall, mut cpu): (Vec<f64>, Vec<f64>) = (0..3)
            .map(|_| {
                let (t, c) = (Instant::now(), cpu_seconds());
                run();
                (t.elapsed().as_secs_f64(), cpu_seconds() - c)
            })
            .unzip();
        wall.sort_by(f64::total_cmp);
        cpu.sort_by(f64::total_cmp);
        println!(
            "{label}: median {:.3} s (CPU time: min {:.3} s), {gflop:.1} GFLOP, {:.0} GFLOP/s",
            wall[1],
            cpu[0],
            gflop / wall[1]
        );
    };
    let input = preprocess_frame(&frame, 1024, &dev).unwrap();
    let feats = model.image.encode_image(&input).unwrap();
    // a memory's tokens: [1, 64, 64, 64] in SAM 2.1, [1, 512, 64] compressed in EdgeTAM
    let per_memory = match memories.first().map(|m| m.features.dims().to_vec()) {
        Some(d) if d.len() == 4 => d[2] * d[3],
        Some(d) => d[1],
        None => 0,
    };
    let tokens: usize = memories.len() * per_memory + pointers.len() * 4;
    println!(
        "bank: {} memories, {} pointers = {tokens} memory tokens",
        memories.len(),
        pointers.len()
    );
    time("preprocess (bicubic 1024² + normalize)", &mut || {
        preprocess_frame(&frame, 1024, &dev).unwrap();
    });
    time("image encoder", &mut || {
        model.image.encode_image(&input).unwrap();
    });
    let mut pix = None;
    time("memory attention", &mut || {
        pix = Some(
            model
                .memory
                .condition(
                    &feats.vision_features,
                    &feats.vision_pos_enc,
                    &sam2::MemoryQuery {
                        is_init: false,
                        memories: &memories,
                        pointers: &pointers,
                        num_frames: None,
                    },
                )
                .unwrap(),
        );
    });
    let pix = pix.unwrap();
    let no_prompt = sam2_decoder::Prompts {
        points: Some((
            candle_core::Tensor::zeros((1, 1, 2), candle_core::DType::F32, &dev).unwrap(),
            candle_core::Tensor::full(-1f32, (1, 1), &dev).unwrap(),
        )),
        ..Default::default()
    };
    time("mask decoder", &mut || {
        model.image.decode(&pix, &feats, &no_prompt).unwrap();
    });
    let cand = model
        .candidates(&feats, None, &memories, &pointers, None)
        .unwrap();
    time("memory encoder (commit)", &mut || {
        model.commit(&feats, &cand, 0, false, None).unwrap();
    });
}
