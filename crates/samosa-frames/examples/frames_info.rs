//! Opens a frame folder or video and decodes every frame, printing what it
//! is and how long decoding took:
//! `cargo run -p samosa-frames --example frames_info -- PATH`.

use std::time::Instant;

fn main() {
    let Some(path) = std::env::args_os().nth(1) else {
        eprintln!("usage: frames_info PATH (a folder of frames or a video)");
        std::process::exit(2);
    };
    let started = Instant::now();
    let result = samosa_frames::open_source(path.as_ref()).and_then(|mut source| {
        let (w, h) = source.frame_size();
        println!(
            "{}: {w}x{h}, {:?} frames",
            source.path().display(),
            source.len()
        );
        let mut count = 0;
        while source.next_frame()?.is_some() {
            count += 1;
        }
        Ok(count)
    });
    match result {
        Ok(count) => {
            let s = started.elapsed().as_secs_f64();
            println!(
                "decoded {count} frames in {s:.2} s ({:.0} frames/s)",
                count as f64 / s
            );
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
