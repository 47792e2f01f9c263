//! `samosa eval run` on the command line, as far as it goes without SAM 2.1
//! weights (no official checkpoint on CI): wrong input is reported before the
//! model is loaded, complete results are skipped without loading it, a results
//! folder of another configuration is refused. The tracking loop itself runs
//! with a micro model in `eval_run.rs`.

mod common;
use common::samosa;
use std::path::{Path, PathBuf};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data")).join(rel)
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("samosa-eval-run-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_otb(results: &Path, extra: &[&str]) -> (bool, String, String) {
    let otb = data("sequences/otb");
    let mut args = vec![
        "eval",
        "run",
        "--dataset",
        "otb",
        "--root",
        otb.to_str().unwrap(),
        "--checkpoint",
        "/nonexistent/sam2.1_hiera_tiny.pt",
        "--results",
        results.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    samosa(&args)
}

#[test]
fn missing_checkpoint_bad_options_and_annotation_only_data() {
    let t = scratch("errors");
    let res = t.join("res");
    let (ok, _, err) = run_otb(&res, &[]);
    assert!(!ok);
    assert!(
        err.contains("no checkpoint at /nonexistent/sam2.1_hiera_tiny.pt")
            && err.contains("samosa weights fetch"),
        "{err}"
    );
    assert!(!res.exists(), "nothing is written before the model loads");

    let (ok, _, err) = run_otb(&res, &["--shard", "3/3"]);
    assert!(!ok && err.contains("bad shard \"3/3\""), "{err}");
    let (ok, _, err) = run_otb(&res, &["--max-frames", "0"]);
    assert!(!ok && err.contains("--max-frames"), "{err}");
    let (ok, _, err) = run_otb(&res, &["--set", "edrm.nonsense=1"]);
    assert!(!ok && err.contains("nonsense"), "{err}");

    let lasot = data("trajectories/lasot-train");
    let (ok, _, err) = samosa(&[
        "eval",
        "run",
        "--dataset",
        "lasot",
        "--root",
        lasot.to_str().unwrap(),
        "--checkpoint",
        "x.pt",
        "--results",
        res.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("has no images"), "{err}");
}

#[test]
fn complete_results_are_skipped_and_other_configurations_refused() {
    let t = scratch("resume");
    let res = t.join("res");
    std::fs::create_dir_all(&res).unwrap();
    for s in ["Crossing", "Couple"] {
        let gt =
            std::fs::read_to_string(data("sequences/otb").join(s).join("groundtruth_rect.txt"))
                .unwrap();
        std::fs::write(res.join(format!("{s}.txt")), gt.replace('\t', ",")).unwrap();
    }
    // complete: no model needed, so the missing checkpoint does not matter
    let (ok, out, err) = run_otb(&res, &[]);
    assert!(ok, "{err}");
    assert!(out.contains("nothing to do: all 2 sequences"), "{out}");
    // --max-frames 5: the 120/140-line files are not 5-frame results
    std::fs::write(res.join("config.toml"), "method = \"samurai\"\n").unwrap();
    let (ok, _, err) = run_otb(&res, &["--max-frames", "5"]);
    assert!(!ok);
    assert!(
        err.contains("another configuration") && err.contains("config.toml"),
        "{err}"
    );
    // a complete shard of another configuration is refused too, not "nothing to do"
    let (ok, _, err) = run_otb(&res, &["--shard", "0/2"]);
    assert!(!ok && err.contains("another configuration"), "{err}");
    // the shard holding only Couple is complete too
    std::fs::remove_file(res.join("config.toml")).unwrap();
    let (ok, out, _) = run_otb(&res, &["--shard", "0/2"]);
    assert!(ok && out.contains("all 1 sequences of shard 0/2"), "{out}");
}

/// The folder's `config.toml` records what changes results besides the
/// method (the checkpoint's identity, hole filling): another seed of the
/// seeded weights, or --no-fill-holes toggled, is refused; an empty one (a
/// full disk) is damage, not "no configuration".
#[test]
fn checkpoint_and_hole_filling_are_part_of_the_configuration() {
    let t = scratch("identity");
    let res = t.join("res");
    let otb = data("sequences/otb");
    let run = |cmd: &str, extra: &[&str]| {
        let mut args = vec![
            "eval",
            cmd,
            "--dataset",
            "otb",
            "--root",
            otb.to_str().unwrap(),
            "--results",
            res.to_str().unwrap(),
            "--max-frames",
            "3",
        ];
        if cmd == "slurm" {
            args.extend_from_slice(&["--tasks", "1"]);
        }
        args.extend_from_slice(extra);
        samosa(&args)
    };
    // eval slurm writes config.toml without running a model
    let (ok, _, err) = run("slurm", &["--checkpoint", "seeded:tiny"]);
    assert!(ok, "{err}");
    let config = std::fs::read_to_string(res.join("config.toml")).unwrap();
    assert!(
        config.starts_with("# checkpoint: seeded:tiny:2024\n# mask holes filled: up to 8"),
        "{config}"
    );
    for (extra, differs) in [
        (
            &["--checkpoint", "seeded:tiny:7"][..],
            "# checkpoint: seeded:tiny:7",
        ),
        (
            &["--checkpoint", "seeded:tiny", "--no-fill-holes"],
            "# mask holes filled: no",
        ),
    ] {
        let (ok, _, err) = run("run", extra);
        assert!(!ok, "{extra:?}");
        assert!(
            err.contains("another configuration") && err.contains(differs),
            "{extra:?}: {err}"
        );
    }
    std::fs::write(res.join("config.toml"), "").unwrap();
    let (ok, _, err) = run("run", &["--checkpoint", "seeded:tiny"]);
    assert!(!ok && err.contains("config.toml is empty"), "{err}");
}

/// `eval slurm` without `--submit` (no Slurm needed): the script runs this
/// binary's `eval run` on shard k/N with the same options; `--shard` and a
/// missing sbatch are explained; `eval status` says, per shard, what is done,
/// partial or missing, and fails until all is done.
#[test]
fn slurm_script_and_status_without_a_cluster() {
    let t = scratch("slurm");
    let res = t.join("res");
    let otb = data("sequences/otb");
    let base = [
        "eval",
        "slurm",
        "--tasks",
        "2",
        "--dataset",
        "otb",
        "--root",
        otb.to_str().unwrap(),
        "--checkpoint",
        "seeded:edgetam",
        "--results",
        res.to_str().unwrap(),
        "--max-frames",
        "5",
    ];
    let (ok, out, err) = samosa(&base);
    assert!(ok, "{err}");
    assert!(out.contains("2 tasks over 2 sequences of otb"), "{out}");
    let script = std::fs::read_to_string(res.join("slurm/eval.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-1"), "{script}");
    let exec = script.lines().last().unwrap();
    assert!(
        exec.contains(env!("CARGO_BIN_EXE_samosa"))
            && !exec.contains("--tasks")
            && exec.contains("--checkpoint seeded:edgetam")
            && exec.contains("--max-frames 5")
            && exec.ends_with("--shard \"$SLURM_ARRAY_TASK_ID/2\""),
        "{exec}"
    );
    assert!(res.join("config.toml").is_file(), "written before any task");

    let mut with_shard = base.to_vec();
    with_shard.extend(["--shard", "0/2"]);
    let (ok, _, err) = samosa(&with_shard);
    assert!(!ok && err.contains("--shard is set per task"), "{err}");
    let mut submit = base.to_vec();
    submit.push("--submit");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_samosa"))
        .args(&submit)
        .env("PATH", "")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("sbatch is not on PATH"),
        "{err}"
    );

    let status = || {
        samosa(&[
            "eval",
            "status",
            "--dataset",
            "otb",
            "--root",
            otb.to_str().unwrap(),
            "--results",
            res.to_str().unwrap(),
        ])
    };
    // Couple (shard 0) done, Crossing (shard 1) cut to 3 of its 5 boxes
    let gt = |s: &str| {
        std::fs::read_to_string(otb.join(s).join("groundtruth_rect.txt"))
            .unwrap()
            .replace('\t', ",")
    };
    let first = |s: &str, n: usize| gt(s).lines().take(n).collect::<Vec<_>>().join("\n") + "\n";
    std::fs::write(res.join("Couple.txt"), first("Couple", 5)).unwrap();
    std::fs::write(res.join("Crossing.txt"), first("Crossing", 3)).unwrap();
    let (ok, out, err) = status();
    assert!(!ok, "{out}");
    assert!(out.contains("2 sequences in 2 shards"), "{out}");
    assert!(out.contains("shard 0/2: 1 done\n"), "{out}");
    assert!(
        out.contains("shard 1/2: 0 done, 1 partial: Crossing (") && out.contains("3 of 5 boxes"),
        "{out}"
    );
    assert!(
        err.contains("1 of 2 sequences not done")
            && err.contains(&format!(
                "sbatch --array=1 {}",
                res.join("slurm/eval.sbatch").display()
            )),
        "{err}"
    );
    std::fs::write(res.join("Crossing.txt"), first("Crossing", 5)).unwrap();
    let (ok, out, err) = status();
    assert!(ok && out.contains("all 2 sequences done"), "{out}{err}");
}
