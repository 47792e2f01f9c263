//! Ctrl-C (SIGINT) or SIGTERM (a scheduler's stop) during `samosa track`: the
//! current frame is finished, every file is closed (the GIF overlay has its
//! trailer, decodes and is renamed into place), the box file has one line per
//! frame tracked, and the exit status is 130. The checkpoint has every tensor
//! of the tiny variant (zeros).

#![cfg(unix)]

mod common;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/demo/bedroom");

#[test]
fn ctrl_c_leaves_a_valid_gif_and_exits_130() {
    stopped_by("INT");
}

#[test]
fn sigterm_is_handled_as_ctrl_c() {
    stopped_by("TERM");
}

fn stopped_by(signal: &str) {
    let d = std::env::temp_dir().join(format!("samosa-ctrl-c-{signal}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let ckpt = d.join("tiny.safetensors");
    std::fs::write(&ckpt, common::tiny_zeros(&d)).unwrap();
    let (out, gif): (PathBuf, PathBuf) = (d.join("boxes.txt"), d.join("overlay.gif"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args([
            "track",
            "--checkpoint",
            ckpt.to_str().unwrap(),
            "--frames",
            DEMO,
        ])
        .args(["--init-box", "75,67,73,135", "--out", out.to_str().unwrap()])
        .args(["--overlay", gif.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // wait for the first frame's line, then press Ctrl-C
    let start = Instant::now();
    while std::fs::read_to_string(&out).map_or(true, |t| t.lines().count() == 0) {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "no frame tracked"
        );
        assert!(child.try_wait().unwrap().is_none(), "samosa ended early");
        std::thread::sleep(Duration::from_millis(50));
    }
    let kill = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let lines = std::fs::read_to_string(&out).unwrap().lines().count();
    assert!(!d.join("overlay.gif.partial").exists());
    assert!(d.join("boxes.config.toml").is_file());
    assert!((1..24).contains(&lines), "{lines} lines");
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(bytes.last(), Some(&0x3B), "the GIF has no trailer");
    let mut dec = gif::DecodeOptions::new()
        .read_info(std::io::Cursor::new(bytes))
        .unwrap();
    let mut frames = 0;
    while dec.read_next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert_eq!(frames, lines, "one GIF frame per box line");
    std::fs::remove_dir_all(d).ok();
}
