//! Decodes a frame source (folder or video) and writes its frames as PNG files,
//! `OUT/00000.png`, `OUT/00001.png`, …, at most N of them.
//!
//! ```text
//! cargo run -p samosa-frames --example extract_frames -- video.mp4 frames/ [N]
//! ```
//! `tools/fixtures_video.py` uses it so that the reference sees exactly the pixels our
//! JPEG decoder produces.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: extract_frames SOURCE OUT_DIR [MAX_FRAMES]".into());
    }
    let max: usize = args
        .get(3)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(usize::MAX);
    let out = std::path::Path::new(&args[2]);
    std::fs::create_dir_all(out)?;
    let mut source = samosa_frames::open_source(args[1].as_ref())?;
    let mut n = 0;
    while n < max {
        let Some(frame) = source.next_frame()? else {
            break;
        };
        frame
            .image
            .save(out.join(format!("{:05}.png", frame.index)))?;
        n += 1;
    }
    println!("{n} frames -> {}", out.display());
    Ok(())
}
