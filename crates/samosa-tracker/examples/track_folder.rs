//! Tracks one object through a folder of frames and prints a box per frame.
//!
//! ```text
//! cargo run --release -p samosa-tracker --example track_folder -- \
//!     weights/sam2.1_hiera_tiny.pt assets/demo/bedroom 75,67,73,135 [PRESET]
//! ```
//!
//! `PRESET`: sam2.1 (default), samurai, samosa, samosa_a, samosa_b.

use anyhow::Context;
use samosa_frames::{FolderSource, FrameSource};
use samosa_geometry::BBox;
use samosa_tracker::{MethodConfig, Tracker, TrackerConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        args.len() == 4 || args.len() == 5,
        "usage: track_folder CHECKPOINT FRAMES_DIR X,Y,W,H [PRESET]"
    );
    let method = MethodConfig::preset(args.get(4).map_or("sam2.1", String::as_str))?;
    let device = candle_core::Device::Cpu;
    let model = sam2::Sam2VideoModel::from_checkpoint(&args[1], None, &device)?;
    let first_box: BBox = args[3].parse().map_err(|e| anyhow::anyhow!("box: {e}"))?;

    let mut frames = FolderSource::open(args[2].as_ref())?;
    let config = TrackerConfig {
        num_frames: frames.len(),
        ..Default::default()
    };
    let mut tracker = Tracker::from_config(&model, config, &method)?;

    while let Some(frame) = frames.next_frame()? {
        let result = if frame.index == 0 {
            tracker.init(&frame.image, &sam2::FramePrompt::from_box(first_box))
        } else {
            tracker.step(&frame.image)
        }
        .with_context(|| frame.name.clone())?;
        match result.bbox {
            Some(b) => println!(
                "{} {b} (object score {:.2})",
                frame.index, result.object_score_logit
            ),
            None => println!("{} absent", frame.index),
        }
    }
    Ok(())
}
