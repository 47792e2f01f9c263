//! The command line on wrong input: each error names the file and what was wrong,
//! and nothing needs a checkpoint to say so.

use std::process::Command;

fn samosa(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

const DEMO: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/demo/bedroom");

fn demo_frame() -> String {
    format!("{DEMO}/00000.jpg")
}

#[test]
fn a_missing_checkpoint_says_what_to_download_and_where() {
    let (ok, err) = samosa(&[
        "segment",
        "--checkpoint",
        "/nowhere/sam2.1_hiera_tiny.pt",
        "--image",
        &demo_frame(),
        "--box",
        "75,67,73,135",
        "--out",
        "/tmp/samosa-cli-test-mask.png",
    ]);
    assert!(!ok);
    assert!(err.contains("/nowhere/sam2.1_hiera_tiny.pt"), "{err}");
    assert!(
        err.contains("samosa weights fetch tiny") && err.contains("sam2.1_hiera_tiny.pt"),
        "{err}"
    );
    assert!(!err.contains("Stack backtrace"), "{err}");
    let (ok, err) = samosa(&[
        "track",
        "--checkpoint",
        "/nowhere/sam2.1_hiera_tiny.pt",
        "--frames",
        DEMO,
        "--init-box",
        "75,67,73,135",
        "--out",
        "/tmp/samosa-cli-test-boxes.txt",
    ]);
    assert!(!ok);
    assert!(err.contains("samosa weights fetch tiny"), "{err}");
}

/// `segment` takes `seeded:` as track, bench and eval do.
#[test]
fn segment_takes_seeded_weights() {
    let out = std::env::temp_dir().join(format!("samosa-seeded-mask-{}.png", std::process::id()));
    let (ok, err) = samosa(&[
        "segment",
        "--checkpoint",
        "seeded:edgetam",
        "--image",
        &demo_frame(),
        "--box",
        "75,67,73,135",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let mask = image::open(&out).unwrap();
    assert_eq!((mask.width(), mask.height()), (480, 270));
    std::fs::remove_file(&out).ok();
    let (ok, err) = samosa(&[
        "segment",
        "--checkpoint",
        "seeded:edgetam",
        "--variant",
        "tiny",
        "--image",
        &demo_frame(),
        "--box",
        "75,67,73,135",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--variant asks for tiny"), "{err}");
}

/// `bench --method M` times M and SAM 2.1 in turn and reports the difference
/// per part, the paper's ΔLatency; `--no-baseline` times M alone.
#[test]
fn bench_reports_latency_over_sam21() {
    let bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "--checkpoint",
            "seeded:edgetam",
            "--frames",
            DEMO,
            "--init-box",
            "75,67,73,135",
            "--warmup",
            "1",
            "--steps",
            "2",
            "--module-repeats",
            "1",
        ];
        args.extend_from_slice(extra);
        let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{err}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let text = bench(&["--method", "dam4sam"]);
    assert!(
        text.contains("| part | dam4sam ms | sam2.1 ms | difference ms |"),
        "{text}"
    );
    let policy = text
        .lines()
        .filter(|l| l.starts_with("| policy (boxes, mask choice) |"))
        .nth(1)
        .unwrap_or_else(|| panic!("no policy row in the comparison: {text}"));
    let cells: Vec<&str> = policy.split('|').map(str::trim).collect();
    for cell in &cells[2..5] {
        cell.parse::<f64>()
            .unwrap_or_else(|e| panic!("{cell:?} in {policy:?}: {e}"));
    }
    assert!(cells[4].starts_with(['+', '-']), "{policy}");
    assert!(text.contains("ΔLatency over sam2.1: "), "{text}");
    let alone = bench(&["--method", "samurai", "--no-baseline"]);
    assert!(alone.contains("whole step"), "{alone}");
    assert!(!alone.contains("ΔLatency"), "{alone}");
    // SAM 2.1 is its own baseline
    let sam21 = bench(&["--method", "sam2.1"]);
    assert!(!sam21.contains("ΔLatency"), "{sam21}");
}

#[test]
fn bad_boxes_points_and_images_are_named() {
    let args = |bx: &str, img: &str| -> (bool, String) {
        samosa(&[
            "segment",
            "--checkpoint",
            "/nowhere.pt",
            "--image",
            img,
            "--box",
            bx,
            "--out",
            "/tmp/x.png",
        ])
    };
    let (_, err) = args("500,67,73,135", &demo_frame());
    assert!(err.contains("outside the 480x270 image"), "{err}");
    let (_, err) = args("75,67,0,135", &demo_frame());
    assert!(err.contains("zero or negative size"), "{err}");
    let (_, err) = args("75,67,73", &demo_frame());
    assert!(err.contains("--box") && err.contains("found 3"), "{err}");
    let (_, err) = args("75,67,73,135", "/nowhere/frame.jpg");
    assert!(err.contains("/nowhere/frame.jpg"), "{err}");
    let (_, err) = samosa(&[
        "segment",
        "--checkpoint",
        "/nowhere.pt",
        "--image",
        &demo_frame(),
        "--point",
        "10,10,7",
        "--out",
        "/tmp/x.png",
    ]);
    assert!(err.contains("label \"7\""), "{err}");
}

#[test]
fn track_names_an_empty_folder_and_a_box_outside_the_first_frame() {
    let empty = std::env::temp_dir().join(format!("samosa-cli-empty-{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let (ok, err) = samosa(&[
        "track",
        "--checkpoint",
        "/nowhere.pt",
        "--frames",
        empty.to_str().unwrap(),
        "--init-box",
        "1,1,5,5",
        "--out",
        "/tmp/x.txt",
    ]);
    assert!(!ok);
    assert!(err.contains(empty.to_str().unwrap()), "{err}");
    let (_, err) = samosa(&[
        "track",
        "--checkpoint",
        "/nowhere.pt",
        "--frames",
        DEMO,
        "--init-box",
        "600,10,5,5",
        "--out",
        "/tmp/x.txt",
    ]);
    assert!(err.contains("outside the 480x270 image"), "{err}");
    let gt = std::env::temp_dir().join(format!("samosa-cli-gt-{}.txt", std::process::id()));
    std::fs::write(&gt, "1,2,x,4\n").unwrap();
    let (_, err) = samosa(&[
        "track",
        "--checkpoint",
        "/nowhere.pt",
        "--frames",
        DEMO,
        "--init-gt",
        gt.to_str().unwrap(),
        "--out",
        "/tmp/x.txt",
    ]);
    assert!(
        err.contains(&format!("{}:1:", gt.display())) && err.contains("\"x\" is not a number"),
        "{err}"
    );
}

#[test]
fn a_wrong_method_configuration_is_reported_before_anything_is_loaded() {
    let track = |extra: &[&str]| {
        let mut args = vec![
            "track",
            "--checkpoint",
            "/nowhere/sam2.1_hiera_tiny.pt",
            "--frames",
            DEMO,
            "--init-box",
            "75,67,73,135",
            "--out",
            "/tmp/samosa-cli-test-config-boxes.txt",
        ];
        args.extend_from_slice(extra);
        samosa(&args)
    };
    let (ok, err) = track(&["--method", "samosa", "--set", "edrm.sigma_z=0.2"]);
    assert!(!ok);
    assert!(
        err.contains("--set edrm.sigma_z=0.2") && err.contains("unknown field `sigma_z`"),
        "{err}"
    );
    let (ok, err) = track(&["--method", "sam2.1", "--preset", "samosa_b"]);
    assert!(
        !ok && err.contains("does not match preset 'samosa_b'"),
        "{err}"
    );
    let (ok, err) = track(&["--preset", "samosa_c"]);
    assert!(!ok && err.contains("unknown preset 'samosa_c'"), "{err}");
    let (ok, err) = track(&["--config", "/nowhere/ablation.toml"]);
    assert!(!ok && err.contains("/nowhere/ablation.toml"), "{err}");
    // a good configuration gets as far as the missing checkpoint
    let (ok, err) = track(&["--method", "samosa", "--set", "modules.tamb=false"]);
    assert!(
        !ok && err.contains("no checkpoint at /nowhere/sam2.1_hiera_tiny.pt"),
        "{err}"
    );
}

#[test]
fn config_prints_the_effective_configuration() {
    let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args([
            "config",
            "--preset",
            "samosa_b",
            "--set",
            "tamb.candidates=20",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("preset = \"samosa_b\""), "{text}");
    assert!(text.contains("detection = \"second_difference\""), "{text}");
    assert!(text.contains("sigma_mask_iou = 0.05"), "{text}");
    assert!(text.contains("candidates = 20"), "{text}");
}

#[test]
fn bench_checks_its_inputs_before_loading() {
    let bench = |extra: &[&str]| {
        let mut args = vec![
            "bench",
            "--checkpoint",
            "/nowhere/sam2.1_hiera_tiny.pt",
            "--frames",
            DEMO,
        ];
        args.extend_from_slice(extra);
        samosa(&args)
    };
    let (ok, err) = bench(&["--init-box", "75,67,73,135", "--steps", "0"]);
    assert!(!ok && err.contains("--steps must be positive"), "{err}");
    let (ok, err) = bench(&["--init-box", "600,67,73,135"]);
    assert!(!ok && err.contains("the first frame of"), "{err}");
    let (ok, err) = bench(&["--init-box", "75,67,73,135", "--method", "samosa"]);
    assert!(
        !ok && err.contains("no checkpoint at /nowhere/sam2.1_hiera_tiny.pt"),
        "{err}"
    );
}

/// `--reverse` with every prompt on frame 0 would track one frame: it says why it
/// will not, before any model is loaded (the checkpoint here does not exist).
#[test]
fn reverse_from_frame_zero_is_an_error_that_says_why() {
    let (ok, err) = samosa(&[
        "track",
        "--checkpoint",
        "/nowhere/x.pt",
        "--frames",
        DEMO,
        "--init-box",
        "75,67,73,135",
        "--reverse",
        "--out",
        "/tmp/samosa-cli-test-reverse.txt",
    ]);
    assert!(!ok);
    assert!(
        err.contains("--reverse") && err.contains("frame 0") && !err.contains("x.pt"),
        "{err}"
    );
}

/// `samosa info` says what this machine runs: the CPU, what `auto` picks, the
/// threads (`--threads` sets them), the devices and models of the build.
#[test]
fn info_reports_the_machine_and_the_build() {
    let out = Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args(["--threads", "3", "info"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for key in [
        "cpu:",
        "kernels:",
        "--precision auto:",
        "threads: 3",
        "devices: cpu",
        "edgetam",
    ] {
        assert!(text.contains(key), "{key}: {text}");
    }
    let (ok, err) = samosa(&["--threads", "0", "info"]);
    assert!(!ok && err.contains("--threads"), "{err}");
}
