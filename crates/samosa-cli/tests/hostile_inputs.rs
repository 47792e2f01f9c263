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

/// An output on any input of the run is refused before anything is written:
/// a frame of --frames, a mask PNG named in --prompts, the mp.weights file,
/// the stream of replay, a result or a ground truth of eval score.
#[test]
fn no_output_may_land_on_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..2 {
        std::fs::copy(
            format!("{DEMO}/0000{i}.jpg"),
            frames.join(format!("0000{i}.jpg")),
        )
        .unwrap();
    }
    let mask = dir.path().join("mask.png");
    image::GrayImage::from_pixel(480, 270, image::Luma([255]))
        .save(&mask)
        .unwrap();
    let prompts = dir.path().join("prompts.json");
    std::fs::write(
        &prompts,
        r#"[{"frame": 0, "object": 1, "mask": "mask.png"}]"#,
    )
    .unwrap();
    let weights = dir.path().join("mp.safetensors");
    std::fs::write(&weights, b"x").unwrap();
    let f = frames.to_str().unwrap();
    let frame = frames.join("00001.jpg");
    let set_weights = format!("mp.weights={}", weights.display());
    let stream = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/streams/airplane-10_seed1_60.jsonl"
    );
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "track",
                "--checkpoint",
                "seeded:tiny",
                "--frames",
                f,
                "--init-box",
                "1,1,9,9",
            ],
            "is a frame of the input --frames",
        ),
        (
            vec![
                "track",
                "--checkpoint",
                "seeded:tiny",
                "--frames",
                f,
                "--prompts",
            ],
            "is the input a mask of --prompts",
        ),
        (
            vec![
                "track",
                "--checkpoint",
                "seeded:tiny",
                "--frames",
                f,
                "--init-box",
                "1,1,9,9",
                "--set",
                &set_weights,
            ],
            "is the input mp.weights",
        ),
    ];
    let before = std::fs::read(&frame).unwrap();
    for (i, (mut args, expect)) in cases.into_iter().enumerate() {
        let target = match i {
            0 => frame.to_str().unwrap().to_string(),
            1 => {
                args.push(prompts.to_str().unwrap());
                mask.to_str().unwrap().to_string()
            }
            _ => weights.to_str().unwrap().to_string(),
        };
        args.extend_from_slice(&["--out", &target]);
        let (code, err) = samosa(&args, Stdio::null());
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
    assert_eq!(std::fs::read(&frame).unwrap(), before);
    assert_eq!(std::fs::read(&weights).unwrap(), b"x");
    // replay --decisions on its stream
    let (code, err) = samosa(
        &["replay", "--stream", stream, "--decisions", stream],
        Stdio::null(),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("is the input --stream"), "{err}");
    // eval score --json on a result file
    let results = dir.path().join("results");
    std::fs::create_dir_all(&results).unwrap();
    let otb = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb"
    );
    let result = results.join("Crossing.txt");
    std::fs::write(&result, "1,2,3,4\n").unwrap();
    let named = format!("ours={}", results.display());
    let (code, err) = samosa(
        &[
            "eval",
            "score",
            "--dataset",
            "otb",
            "--root",
            otb,
            "--results",
            &named,
            "--json",
            result.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("is a file of the input --results ours="),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&result).unwrap(), "1,2,3,4\n");
}

/// A run that fails on its first frame leaves an older --out and its
/// configuration echo as they were (files are written as NAME.partial and
/// renamed only with a frame in them).
#[test]
fn a_failed_first_frame_empties_no_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let jpeg = std::fs::read(format!("{DEMO}/00000.jpg")).unwrap();
    std::fs::write(frames.join("00000.jpg"), &jpeg[..jpeg.len() / 3]).unwrap();
    std::fs::write(frames.join("00001.jpg"), &jpeg).unwrap();
    let out = dir.path().join("boxes.txt");
    let echo = dir.path().join("boxes.config.toml");
    std::fs::write(&out, "old boxes\n").unwrap();
    std::fs::write(&echo, "# old echo\n").unwrap();
    let gif = dir.path().join("o.gif");
    std::fs::write(&gif, "old gif").unwrap();
    let (code, err) = samosa(
        &[
            "track",
            "--checkpoint",
            "seeded:tiny",
            "--frames",
            frames.to_str().unwrap(),
            "--init-box",
            "75,67,73,135",
            "--out",
            out.to_str().unwrap(),
            "--overlay",
            gif.to_str().unwrap(),
        ],
        Stdio::null(),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("00000.jpg"), "{err}");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old boxes\n");
    assert_eq!(std::fs::read_to_string(&echo).unwrap(), "# old echo\n");
    assert_eq!(std::fs::read_to_string(&gif).unwrap(), "old gif");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        4,
        "no .partial left"
    );
}
