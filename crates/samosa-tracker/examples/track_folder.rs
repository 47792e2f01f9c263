//! Tracks objects through a folder of frames and prints a box per frame and object.
//!
//! ```text
//! cargo run --release -p samosa-tracker --example track_folder -- \
//!     weights/sam2.1_hiera_tiny.pt assets/demo/bedroom 75,67,73,135 [PRESET]
//! ```
//!
//! Several objects: boxes separated by `;` (`'75,67,73,135;300,40,60,120'`), objects 1, 2, ….
//! `PRESET`: samosa (default), samosa_a, samosa_b, samurai, sam2.1 (per object).
//! Prompts on later frames: `Tracker::add_prompt`; whole clips forward or backward:
//! `samosa_tracker::track_clip`.

use anyhow::Context;
use samosa_frames::{FolderSource, FrameSource};
use samosa_geometry::BBox;
use samosa_tracker::{MethodConfig, Tracker, TrackerConfig};

fn main() -> anyhow::Result<()> {
    sam2_nn::kernels::keep_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        args.len() == 4 || args.len() == 5,
        "usage: track_folder CHECKPOINT FRAMES_DIR X,Y,W,H[;X,Y,W,H...] [PRESET]"
    );
    let method = MethodConfig::preset(args.get(4).map_or("samosa", String::as_str))?;
    let device = candle_core::Device::Cpu;
    let mut model = sam2::Sam2VideoModel::from_checkpoint(&args[1], None, &device)?;
    // bf16 products where the CPU runs them natively, f32 (the reference's) elsewhere
    model.set_precision(sam2::Precision::auto());
    let objects = args[3]
        .split(';')
        .enumerate()
        .map(|(k, s)| {
            let b: BBox = s.parse().map_err(|e| anyhow::anyhow!("box {s}: {e}"))?;
            Ok((k as u32 + 1, sam2::FramePrompt::from_box(b)))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let mut frames = FolderSource::open(args[2].as_ref())?;
    let config = TrackerConfig {
        num_frames: frames.len(),
        ..Default::default()
    };
    let mut tracker = Tracker::from_config(&model, config, &method)?;

    while let Some(frame) = frames.next_frame()? {
        let results = if frame.index == 0 {
            tracker.init_objects(&frame.image, &objects)
        } else {
            tracker.step_all(&frame.image)
        }
        .with_context(|| frame.name.clone())?;
        for r in results {
            match r.bbox {
                Some(b) => println!(
                    "{} object {}: {b} (object score {:.2})",
                    frame.index, r.object, r.object_score_logit
                ),
                None => println!("{} object {}: absent", frame.index, r.object),
            }
        }
    }
    Ok(())
}
