//! What the methods' decisions cost per frame on top of SAM 2.1's, at
//! tiny/1024² on CPU: the policy work in isolation (motion predictor, EDRM's
//! pooling and tests, TAMB's walk, DAM4SAM's admission test; real-size masks
//! and features) and, on the same real Crossing frames in the same binary, the
//! whole track step of `sam2.1` and of `samosa` (seeded weights).
//!
//! `cargo bench -p samosa-tracker --bench policy_overhead`
//! (`OVERHEAD_BENCH_FRAMES`, default 10 tracked frames per method; 0 skips the
//! whole-step part).

use candle_core::{Device, Tensor};
use sam2::{FrameOutput, FramePrompt, Sam2Config, Sam2VideoModel, Variant};
use sam2_testkit::{seeded_var_builder, test_data_dir};
use samosa_geometry::BBox;
use samosa_tracker::{mask_policy, memory_policy};
use samosa_tracker::{
    Admission, CandidateView, FrameOutcome, FrameRecord, MemoryBank, MethodConfig, Sam21, Tracker,
    TrackerConfig,
};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Low-res candidate logits `[1, 3, 256, 256]` for a 24×48 target at `x`, a
/// distractor and a blob; their boxes in 1024² space.
fn candidates(x: usize) -> (Tensor, Vec<Option<BBox>>) {
    let rects = [(x, 100, 24, 48), (180, 30, 24, 48), (0, 0, 200, 200)];
    let mut m = vec![-5f32; 3 * 256 * 256];
    for (k, (x0, y0, w, h)) in rects.iter().enumerate() {
        for y in *y0..(y0 + h).min(256) {
            for xx in *x0..(x0 + w).min(256) {
                m[k * 65536 + y * 256 + xx] = 5.0;
            }
        }
    }
    let boxes = rects
        .iter()
        .map(|&(x0, y0, w, h)| {
            Some(BBox::new(
                x0 as f64 * 4.0,
                y0 as f64 * 4.0,
                w as f64 * 4.0,
                h as f64 * 4.0,
            ))
        })
        .collect();
    (
        Tensor::from_vec(m, (1, 3, 256, 256), &Device::Cpu).unwrap(),
        boxes,
    )
}

fn record(frame_idx: usize, mem: &FrameOutput) -> FrameRecord {
    FrameRecord {
        frame_idx,
        output: mem.clone(),
        motion_score: Some(0.5 + (frame_idx % 7) as f32 * 0.05),
        mask_pixels: 1,
    }
}

fn policy_work() {
    let dev = Device::Cpu;
    let feature = Tensor::randn(0f32, 1.0, (1, 256, 64, 64), &dev).unwrap();
    let iou = [0.9f32, 0.8, 0.3];
    for preset in ["sam2.1", "samurai", "samosa", "samosa_b"] {
        let cfg = MethodConfig::preset(preset).unwrap();
        let mut policy = mask_policy(&cfg, false).unwrap();
        let bank = MemoryBank::new(15);
        let mut times = Vec::new();
        for t in 0..200 {
            let (masks, boxes) = candidates(10 + (t % 200));
            let view = CandidateView {
                frame_idx: t,
                multimask: t > 0,
                iou: &iou,
                boxes: &boxes,
                object_score_logit: 3.0,
                masks: Some(&masks),
                conditioned_feature: Some(&feature),
                hires_masks: None,
            };
            let start = Instant::now();
            if t == 0 {
                policy.on_prompt(&view, 0).unwrap();
            } else {
                policy.choose(&view, &bank).unwrap();
            }
            if t >= 20 {
                times.push(start.elapsed().as_secs_f64());
            }
        }
        println!(
            "{preset:>9} mask choice (MP + EDRM, real-size masks and feature): median {:.3} ms",
            1e3 * median(times)
        );
    }
    // every method boxes the candidates (1024² bilinear upsampling of 3 masks)
    let (masks, _) = candidates(10);
    let times: Vec<f64> = (0..20)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(samosa_tracker::candidate_boxes(&masks, 1024).unwrap());
            start.elapsed().as_secs_f64()
        })
        .collect();
    println!(
        "all methods: candidate boxes at 1024²: median {:.3} ms",
        1e3 * median(times)
    );
    // memory choice on a full bank: 15 recent frames + TAMB's archive of 30
    let z = |s: &[usize]| Tensor::zeros(s, candle_core::DType::F32, &dev).unwrap();
    let out = FrameOutput {
        low_res: z(&[256, 256]),
        obj_ptr: z(&[1, 256]),
        memory_features: z(&[1, 64, 64, 64]),
        memory_pos_enc: z(&[1, 64, 64, 64]),
        object_score_logit: 3.0,
        iou: 0.9,
    };
    for preset in ["sam2.1", "samurai", "samosa"] {
        let cfg = MethodConfig::preset(preset).unwrap();
        let policy = memory_policy(&cfg, Sam21::new(7, 16, None));
        let mut bank = MemoryBank::with_archive(policy.history_len(), policy.archive_len());
        bank.add_conditioning(record(0, &out));
        for f in 1..300 {
            bank.push_keeping(record(f, &out), |r| policy.keep(r));
        }
        let times: Vec<f64> = (0..200)
            .map(|_| {
                let start = Instant::now();
                std::hint::black_box(policy.select(300, &bank));
                start.elapsed().as_secs_f64()
            })
            .collect();
        println!(
            "{preset:>9} memory choice ({} stored frames): median {:.4} ms",
            bank.len(),
            1e3 * median(times)
        );
    }
}

/// DAM4SAM's admission test at 1280×720: the IoU, size and spacing gates on
/// every frame, and on the frames that pass them the distractor search (each
/// alternative candidate at frame size, outside the chosen mask, its largest
/// 8-connected part, VOT boxes and overlap).
fn dam4sam_admission() {
    let cfg = MethodConfig::preset("dam4sam").unwrap();
    let mut policy = memory_policy(&cfg, Sam21::new(7, 16, None));
    let iou = [0.9f32, 0.8, 0.3];
    let (masks, _) = candidates(10);
    let chosen = masks
        .narrow(1, 0, 1)
        .unwrap()
        .squeeze(1)
        .unwrap()
        .squeeze(0)
        .unwrap();
    let mask = sam2::logits_to_frame_mask(&chosen, 1280, 720, 0).unwrap();
    let (mut searched, mut gated) = (Vec::new(), Vec::new());
    for t in 1..300 {
        let frame = FrameOutcome {
            frame_idx: t,
            multimask: true,
            iou: &iou,
            chosen: 0,
            low_res: &masks,
            mask: &mask,
        };
        let start = Instant::now();
        let admission = policy.admit(&frame).unwrap();
        let took = start.elapsed().as_secs_f64();
        // the distractor lies apart from the target: every frame that passes
        // the gates is admitted
        match admission {
            Admission::Conditioning => searched.push(took),
            Admission::Recent => gated.push(took),
        }
    }
    println!(
        "  dam4sam admission at 1280×720: {} frames searched for a distractor, median {:.3} ms; \
         {} stopped at the gates, median {:.4} ms",
        searched.len(),
        1e3 * median(searched.clone()),
        gated.len(),
        1e3 * median(gated.clone())
    );
}

fn whole_steps(frames: usize) {
    let dev = Device::Cpu;
    let model = Sam2VideoModel::new(
        &Sam2Config::official(Variant::Tiny),
        seeded_var_builder(2024, &dev),
    )
    .unwrap();
    let dir = test_data_dir().join("sequences/otb/Crossing/img");
    let images: Vec<_> = (0..=frames)
        .map(|i| samosa_frames::read_image(&dir.join(format!("{:04}.jpg", i + 1))).unwrap())
        .collect();
    // the two trackers step in turn on each frame, so that a change of load on
    // a shared machine hits both alike
    let presets = ["sam2.1", "samosa"];
    let mut trackers: Vec<Tracker> = presets
        .iter()
        .map(|p| {
            let cfg = MethodConfig::preset(p).unwrap();
            let mut t = Tracker::from_config(&model, TrackerConfig::default(), &cfg).unwrap();
            t.init(
                &images[0],
                &FramePrompt::from_box(BBox::new(205.0, 151.0, 17.0, 50.0)),
            )
            .unwrap();
            t
        })
        .collect();
    let mut times = vec![Vec::new(); presets.len()];
    for img in &images[1..] {
        for (k, tracker) in trackers.iter_mut().enumerate() {
            let start = Instant::now();
            tracker.step(img).unwrap();
            times[k].push(start.elapsed().as_secs_f64());
        }
    }
    let mut means = Vec::new();
    for (p, t) in presets.iter().zip(&times) {
        let mean = t.iter().sum::<f64>() / t.len() as f64;
        println!(
            "{p:>9} whole track step: mean {mean:.3} s, median {:.3} s over {frames} frames",
            median(t.clone())
        );
        means.push(mean);
    }
    println!(
        "samosa / sam2.1 whole-step time: {:.4} (same frames, same binary, interleaved; the memories differ)",
        means[1] / means[0]
    );
}

fn main() {
    policy_work();
    dam4sam_admission();
    let frames: usize = std::env::var("OVERHEAD_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    if frames > 0 {
        whole_steps(frames);
    }
}
