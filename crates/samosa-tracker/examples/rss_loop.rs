//! Peak and current resident memory of a long streaming run: the `sam2.1` tracker on
//! the real OTB Crossing clip (120 frames, looped), prompted with the first frame's
//! ground-truth box, reporting `VmHWM` / `VmRSS` from `/proc/self/status` as it goes.
//! Frames are decoded from disk one at a time, so nothing but the tracker grows.
//! Seeded weights: the figures are about memory, not about tracking quality.
//!
//! ```text
//! # micro model (256² input), 1,000 frames, a report every 100
//! cargo run --release -p samosa-tracker --example rss_loop -- micro 1000 100
//! # full-size hiera-tiny (1024²), 40 frames
//! cargo run --release -p samosa-tracker --example rss_loop -- tiny 40 10
//! ```

use anyhow::Context;
use candle_core::Device;
use sam2::{FramePrompt, Sam2Config, Sam2VideoModel, Variant};
use sam2_testkit::{seeded_var_builder, test_data_dir};
use samosa_geometry::BBox;
use samosa_tracker::{Tracker, TrackerConfig};
use std::time::Instant;

/// `(VmHWM, VmRSS)` in MB, from `/proc/self/status` (Linux).
fn rss_mb() -> anyhow::Result<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").context("/proc/self/status")?;
    let field = |name: &str| -> anyhow::Result<f64> {
        let line = status
            .lines()
            .find(|l| l.starts_with(name))
            .with_context(|| format!("no {name} in /proc/self/status"))?;
        let kb: f64 = line[name.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .with_context(|| format!("/proc/self/status: {line}"))?;
        Ok(kb / 1024.0)
    };
    Ok((field("VmHWM:")?, field("VmRSS:")?))
}

fn main() -> anyhow::Result<()> {
    sam2_nn::kernels::keep_freed_memory();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: rss_loop [micro|tiny] [FRAMES] [REPORT_EVERY]";
    let size = args.first().map(String::as_str).unwrap_or("micro");
    let frames: usize = match args.get(1) {
        Some(s) => s
            .parse()
            .with_context(|| format!("FRAMES {s:?}; {usage}"))?,
        None => 1000,
    };
    let every: usize = match args.get(2) {
        Some(s) => s
            .parse()
            .with_context(|| format!("REPORT_EVERY {s:?}; {usage}"))?,
        None => 100,
    }
    .max(1);
    let config = match size {
        "micro" => sam2::testing::micro_config(),
        "tiny" => Sam2Config::official(Variant::Tiny),
        other => anyhow::bail!("unknown size {other:?}; {usage}"),
    };
    let dev = Device::Cpu;
    let (hwm0, rss0) = rss_mb()?;
    println!("start: VmHWM {hwm0:.1} MB, VmRSS {rss0:.1} MB");
    let model = Sam2VideoModel::new(&config, seeded_var_builder(2024, &dev))?;
    let (hwm, rss) = rss_mb()?;
    println!("model ({size}) built: VmHWM {hwm:.1} MB, VmRSS {rss:.1} MB");

    let dir = test_data_dir().join("sequences/otb/Crossing/img");
    let load = |i: usize| -> anyhow::Result<image::RgbImage> {
        let path = dir.join(format!("{:04}.jpg", i % 120 + 1));
        samosa_frames::read_image(&path).with_context(|| path.display().to_string())
    };
    let mut tracker = Tracker::sam21(&model, TrackerConfig::default());
    let t0 = Instant::now();
    tracker.init(
        &load(0)?,
        &FramePrompt::from_box(BBox::new(205.0, 151.0, 17.0, 50.0)),
    )?;
    let mut since = Instant::now();
    for i in 1..frames {
        tracker.step(&load(i)?)?;
        if (i + 1) % every == 0 || i + 1 == frames {
            let (hwm, rss) = rss_mb()?;
            let per = since.elapsed().as_secs_f64() / every.min(i) as f64;
            println!(
                "frame {:5}: VmHWM {hwm:7.1} MB, VmRSS {rss:7.1} MB, bank {} frames / {:.1} MB of tensors, {per:.3} s/frame",
                i + 1,
                tracker.bank().len(),
                tracker.bank().tensor_bytes() as f64 / 1e6,
            );
            since = Instant::now();
        }
    }
    println!("{frames} frames in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}
