//! The reliability round's command-line cases (issue 30): a full stdout, an
//! endless device given as an input file, values too long to repeat. Each
//! ends with a one-line error naming the input, never a panic or a hang.

use std::process::{Command, Stdio};

fn samosa(args: &[&str], stdout: Stdio) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args(args)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/demo/bedroom");

#[cfg(target_os = "linux")]
#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    for args in [
        &["config"][..],
        &["config", "--method", "samurai"],
        &["info"],
        &["weights", "list"],
    ] {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let (code, err) = samosa(args, Stdio::from(full));
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(
            err.contains("No space left on device") && !err.contains("panicked"),
            "{args:?}: {err}"
        );
        assert!(err.lines().count() <= 2, "{args:?}: {err}");
    }
}

#[cfg(unix)]
#[test]
fn an_endless_device_as_an_input_file_is_refused_at_its_cap() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("boxes.txt");
    let out = out.to_str().unwrap();
    let decisions = dir.path().join("d.jsonl");
    for (args, expect) in [
        (
            vec!["config", "--config", "/dev/zero"],
            "/dev/zero: cannot read: is a character device that gives more bytes, larger than \
             the 1 MiB",
        ),
        (
            vec![
                "replay",
                "--stream",
                "/dev/zero",
                "--decisions",
                decisions.to_str().unwrap(),
            ],
            "--stream /dev/zero: is a character device",
        ),
        (
            vec![
                "track",
                "--checkpoint",
                "seeded:tiny",
                "--frames",
                DEMO,
                "--prompts",
                "/dev/zero",
                "--out",
                out,
            ],
            "--prompts /dev/zero: is a character device that gives more bytes, larger than the \
             64 MiB",
        ),
    ] {
        let (code, err) = samosa(&args, Stdio::null());
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
    assert!(!decisions.exists());
}

#[test]
fn long_values_are_cut_in_messages() {
    // --init-gt /dev/zero: a first line of 64 KiB of zero bytes
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.txt");
    std::fs::write(&gt, vec![b'7'; 100_000]).unwrap();
    let out = dir.path().join("boxes.txt");
    let (code, err) = samosa(
        &[
            "track",
            "--checkpoint",
            "seeded:tiny",
            "--frames",
            DEMO,
            "--init-gt",
            gt.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.len() < 600 && err.contains("characters)"), "{err}");
    let long = format!("tamb.candidates={}", "9".repeat(300));
    let (code, err) = samosa(&["config", "--set", &long], Stdio::null());
    assert_eq!(code, Some(1), "{err}");
    assert!(err.len() < 600 && err.contains("(300 characters)"), "{err}");
}

#[test]
fn a_tiny_box_is_reported_with_its_real_size() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("boxes.txt");
    let (code, err) = samosa(
        &[
            "track",
            "--checkpoint",
            "seeded:tiny",
            "--frames",
            DEMO,
            "--init-box",
            "1,1,1e-300,1e-300",
            "--max-frames",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    // no more "box 1,1,0,0 lies outside": the box is inside, and tiny
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("box 1,1,1e-300,1e-300 is too small to have an extent"),
        "{err}"
    );
}
