//! The frame loop of `samosa track` (`samosa_cli::track::track_loop`)
//! with a real tracker: a micro SAM 2.1 (seeded weights) on the real OTB
//! Crossing frames. A stop request (what Ctrl-C sets) ends the loop after the
//! current frame with every file complete: the GIF has its trailer and decodes,
//! the box and decision files have one line per frame tracked.

use samosa_cli::track::track_loop;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use candle_core::Device;
use sam2::testing::micro_config;
use sam2::{FramePrompt, Sam2VideoModel};
use sam2_testkit::seeded_var_builder;
use samosa_datasets::read_first_box;
use samosa_tracker::{Method, MethodConfig, Tracker, TrackerConfig};

fn crossing() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb/Crossing"
    ))
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("samosa-track-loop-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Frames of a GIF, decoded to the end (an unterminated GIF fails here).
fn gif_frames(path: &std::path::Path) -> usize {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(bytes.last(), Some(&0x3B), "no GIF trailer");
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::io::Cursor::new(bytes)).unwrap();
    let mut n = 0;
    while d.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    n
}

#[test]
fn a_stop_request_finishes_the_frame_and_closes_every_file() {
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(11, &Device::Cpu)).unwrap();
    let method = MethodConfig::resolve(Some(Method::Sam21), None, None, &[]).unwrap();
    let mut tracker = Tracker::from_config(&model, TrackerConfig::default(), &method).unwrap();
    let init = read_first_box(&crossing().join("groundtruth_rect.txt")).unwrap();
    let mut source = samosa_frames::open_source(&crossing().join("img")).unwrap();
    let dir = scratch("stop");
    let (out, gif, decisions, masks) = (
        dir.join("boxes.txt"),
        dir.join("overlay.gif"),
        dir.join("d.jsonl"),
        dir.join("masks"),
    );
    let stream = dir.join("stream.jsonl");
    let logits = dir.join("logits");
    tracker.set_record_stream(true);
    let sinks = track_loop::Sinks::create(
        &out,
        Some(&masks),
        Some((&gif, 12.5)),
        Some(&decisions),
        Some((&stream, "{\"header\": true}".into())),
        Some(&logits),
    )
    .unwrap();
    let stop = AtomicBool::new(false);
    let mut seen = 0;
    let outcome = track_loop::track_frames(
        &mut tracker,
        source.as_mut(),
        &FramePrompt::from_box(init),
        None,
        sinks,
        &stop,
        |_| {
            seen += 1;
            if seen == 3 {
                // Ctrl-C arrives while frame 3 is being tracked
                stop.store(true, Ordering::SeqCst);
            }
        },
    )
    .unwrap();
    assert_eq!(
        outcome,
        track_loop::Outcome {
            frames: 3,
            interrupted: true
        }
    );
    let lines = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lines.lines().count(), 3);
    assert_eq!(lines.lines().next().unwrap(), init.to_string());
    assert_eq!(
        std::fs::read_to_string(&decisions).unwrap().lines().count(),
        3
    );
    assert_eq!(std::fs::read_dir(&masks).unwrap().count(), 3);
    assert_eq!(gif_frames(&gif), 3);
    // the recorded candidate stream: its header, then one line per frame
    let recorded = std::fs::read_to_string(&stream).unwrap();
    assert_eq!(recorded.lines().count(), 4);
    assert_eq!(recorded.lines().next().unwrap(), "{\"header\": true}");
    // --logits-out: one file per frame with the chosen mask's outputs
    assert_eq!(std::fs::read_dir(&logits).unwrap().count(), 3);
    let frame2 =
        candle_core::safetensors::load(logits.join("00002.safetensors"), &candle_core::Device::Cpu)
            .unwrap();
    let size = model.config().image_size;
    assert_eq!(frame2["low_res"].dims(), &[1, 1, size / 4, size / 4]);
    assert_eq!(frame2["obj_ptr"].dims()[0], 1);
    assert_eq!(frame2["maskmem"].dtype(), candle_core::DType::F32);

    // --max-frames ends it the same way, not interrupted
    let mut tracker = Tracker::from_config(&model, TrackerConfig::default(), &method).unwrap();
    let mut source = samosa_frames::open_source(&crossing().join("img")).unwrap();
    let sinks =
        track_loop::Sinks::create(&out, None, Some((&gif, 12.5)), None, None, None).unwrap();
    let outcome = track_loop::track_frames(
        &mut tracker,
        source.as_mut(),
        &FramePrompt::from_box(init),
        Some(2),
        sinks,
        &AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    assert!(!outcome.interrupted && outcome.frames == 2);
    assert_eq!(gif_frames(&gif), 2);
    std::fs::remove_dir_all(dir).ok();
}

/// The handler `samosa track` installs: SIGINT sets the flag instead of
/// killing the process.
#[cfg(unix)]
#[test]
fn ctrl_c_sets_the_stop_flag() {
    let stop = track_loop::stop_on_ctrl_c();
    assert!(!stop.load(Ordering::SeqCst));
    let status = std::process::Command::new("kill")
        .args(["-INT", &std::process::id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    for _ in 0..200 {
        if stop.load(Ordering::SeqCst) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("SIGINT did not set the stop flag");
}

/// A full disk names the file it could not write ("No space left on device"
/// alone does not say which of the outputs).
#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_names_the_file() {
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(11, &Device::Cpu)).unwrap();
    let method = MethodConfig::resolve(Some(Method::Sam21), None, None, &[]).unwrap();
    let mut tracker = Tracker::from_config(&model, TrackerConfig::default(), &method).unwrap();
    let init = read_first_box(&crossing().join("groundtruth_rect.txt")).unwrap();
    let mut source = samosa_frames::open_source(&crossing().join("img")).unwrap();
    let full = std::path::Path::new("/dev/full");
    let sinks = track_loop::Sinks::create(full, None, None, None, None, None).unwrap();
    let err = track_loop::track_frames(
        &mut tracker,
        source.as_mut(),
        &FramePrompt::from_box(init),
        Some(3),
        sinks,
        &AtomicBool::new(false),
        |_| {},
    )
    .unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("writing /dev/full") && msg.contains("No space left on device"),
        "{msg}"
    );
}
