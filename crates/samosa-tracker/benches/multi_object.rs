//! Per-frame time of the `sam2.1` tracker with 1, 2 and 4 objects at tiny/1024² on
//! CPU (seeded weights, real Crossing frames): the image encoder runs once per
//! frame, each object adds its memory attention, decoder and memory encoder. The
//! reference counterpart is `tools/bench_reference_track.py FRAMES --objects N`
//! (`SAM2VideoPredictor.propagate_in_video` with N objects); run both in one session.
//!
//! `cargo bench -p samosa-tracker --bench multi_object` (`MULTI_BENCH_FRAMES`,
//! default 12, frames from 8 on timed; `MULTI_BENCH_OBJECTS`, default `1,2,4`;
//! `TRACK_BENCH_PRECISION`: `f32` (default), `bf16` or `auto`).

use candle_core::Device;
use sam2::{FramePrompt, Sam2Config, Sam2VideoModel, Variant};
use sam2_testkit::{seeded_var_builder, test_data_dir};
use samosa_geometry::BBox;
use samosa_tracker::{Tracker, TrackerConfig};
use std::time::Instant;

/// The boxes of the first `n` objects (the first is Crossing's ground truth).
fn boxes(n: usize) -> Vec<BBox> {
    [
        BBox::new(205.0, 151.0, 17.0, 50.0),
        BBox::new(40.0, 120.0, 60.0, 90.0),
        BBox::new(280.0, 60.0, 50.0, 70.0),
        BBox::new(120.0, 20.0, 40.0, 40.0),
    ][..n]
        .to_vec()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    sam2_nn::kernels::keep_freed_memory();
    let frames: usize = std::env::var("MULTI_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12);
    let counts: Vec<usize> = std::env::var("MULTI_BENCH_OBJECTS")
        .unwrap_or_else(|_| "1,2,4".into())
        .split(',')
        .map(|s| {
            s.trim()
                .parse()
                .expect("MULTI_BENCH_OBJECTS: a list like 1,2,4")
        })
        .collect();
    let precision: sam2::Precision = std::env::var("TRACK_BENCH_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()
        .unwrap();
    let dev = Device::Cpu;
    let mut model = Sam2VideoModel::new(
        &Sam2Config::official(Variant::Tiny),
        seeded_var_builder(2024, &dev),
    )
    .unwrap();
    model.set_precision(precision);
    let dir = test_data_dir().join("sequences/otb/Crossing/img");
    let load =
        |i: usize| samosa_frames::read_image(&dir.join(format!("{:04}.jpg", i % 120 + 1))).unwrap();
    println!(
        "precision {}, {frames} frames, timed from frame 8",
        precision.name()
    );
    let mut one = None;
    for &n in &counts {
        let config = TrackerConfig {
            fill_hole_area: 0,
            num_frames: Some(frames),
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::sam21(&model, config);
        let objects: Vec<_> = boxes(n)
            .into_iter()
            .enumerate()
            .map(|(k, b)| (k as u32 + 1, FramePrompt::from_box(b)))
            .collect();
        tracker.init_objects(&load(0), &objects).unwrap();
        let (mut step, mut encoder, mut per_object) = (Vec::new(), Vec::new(), Vec::new());
        for i in 1..frames {
            let frame = load(i);
            let t = Instant::now();
            let rs = tracker.step_all(&frame).unwrap();
            let s = t.elapsed().as_secs_f64();
            if i >= 8 {
                step.push(s);
                encoder.push(rs[0].times.preprocess + rs[0].times.image_encoder);
                let rest: f64 = rs
                    .iter()
                    .map(|r| r.times.total() - r.times.preprocess - r.times.image_encoder)
                    .sum();
                per_object.push(rest / n as f64);
            }
        }
        let s = median(&mut step);
        let base = *one.get_or_insert(s);
        println!(
            "{n} object(s): step {s:.3} s ({:.2}x one object), image encoder {:.3} s, per object {:.3} s",
            s / base,
            median(&mut encoder),
            median(&mut per_object)
        );
    }
}
