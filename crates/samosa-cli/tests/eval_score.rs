//! `samosa eval score` / `samosa eval split` end to end on the real OTB
//! sequences in tests/data/sequences/otb.

mod common;
use common::samosa;
use std::path::PathBuf;

fn otb() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb"
    ))
}

/// A fresh scratch folder holding the ground truth as a tracker's results.
fn gt_results(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("samosa-eval-cli-{tag}-{}", std::process::id()));
    let res = dir.join("gt");
    std::fs::create_dir_all(&res).unwrap();
    for s in ["Crossing", "Couple"] {
        let gt = std::fs::read_to_string(otb().join(s).join("groundtruth_rect.txt")).unwrap();
        std::fs::write(res.join(format!("{s}.txt")), gt.replace('\t', ",")).unwrap();
    }
    dir
}

#[test]
fn score_ground_truth_table_json_and_plots() {
    let dir = gt_results("score");
    let (json, plots) = (dir.join("r.json"), dir.join("plots"));
    let res = format!("GT={}", dir.join("gt").display());
    let (ok, out, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        &res,
        "--json",
        json.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("| Tracker | AUC (%) | OP50 (%) | OP75 (%) | P (%) | P_norm (%) |"),
        "{out}"
    );
    assert!(
        out.contains("| GT | 95.24 | 100.00 | 100.00 | 100.00 | 100.00 |"),
        "{out}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(doc["dataset"], "otb");
    assert_eq!(doc["trackers"]["GT"]["sequences"], 2);
    assert!(plots.join("success.png").is_file() && plots.join("precision.png").is_file());

    let (ok, out, _) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        &res,
        "--protocol",
        "antiuav",
        "--split",
        "nonlinear",
    ]);
    assert!(ok);
    assert!(
        out.contains("1 of 2 videos, split nonlinear")
            && out.contains("| GT | 100.00 | 100.00 | 95.24 | 100.00 | 100.00 |"),
        "{out}"
    );
    // the GOT-10k toolkit's OTB experiment: no P_norm there
    let (ok, out, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        &res,
        "--protocol",
        "got10k-toolkit",
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("got10k-toolkit protocol")
            && out.contains("| GT | 95.24 | 100.00 | 100.00 | 100.00 | – |"),
        "{out}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn split_and_errors() {
    let (ok, out, _) = samosa(&[
        "eval",
        "split",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--list",
    ]);
    assert!(ok);
    assert!(
        out.contains("Couple\t45.7%\tnonlinear") && out.contains("1 of 2 videos nonlinear"),
        "{out}"
    );

    let (ok, _, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        "nodir",
    ]);
    assert!(!ok && err.contains("expected NAME=DIR"), "{err}");
    let (ok, _, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "vot",
        "--root",
        ".",
        "--results",
        "a=b",
    ]);
    assert!(
        !ok && err.contains("unknown dataset format") && err.contains("lasot"),
        "{err}"
    );
    let (ok, _, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        "a=/nonexistent/x",
    ]);
    assert!(
        !ok && err.contains("result folder of a does not exist"),
        "{err}"
    );
    let dir = gt_results("missing");
    std::fs::remove_file(dir.join("gt/Couple.txt")).unwrap();
    let res = format!("GT={}", dir.join("gt").display());
    let (ok, _, err) = samosa(&[
        "eval",
        "score",
        "--dataset",
        "otb",
        "--root",
        otb().to_str().unwrap(),
        "--results",
        &res,
    ]);
    assert!(
        !ok && err.contains("no result for sequence \"Couple\""),
        "{err}"
    );
    std::fs::remove_dir_all(dir).ok();
}

fn score_args<'a>(root: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["eval", "score", "--dataset", "otb", "--root", root];
    v.extend_from_slice(extra);
    v
}

#[test]
fn short_results_duplicate_names_and_per_sequence_table() {
    let root = otb();
    let root = root.to_str().unwrap();
    let dir = gt_results("short");
    let gt = dir.join("gt");
    let res = format!("GT={}", gt.display());
    // Couple cut to its first 100 of 140 lines
    let couple = gt.join("Couple.txt");
    let text = std::fs::read_to_string(&couple).unwrap();
    let short: Vec<&str> = text.lines().take(100).collect();
    std::fs::write(&couple, short.join("\n") + "\n").unwrap();
    let (ok, _, err) = samosa(&score_args(root, &["--results", &res]));
    assert!(
        !ok && err.contains("sequence Couple")
            && err.contains("Couple.txt")
            && err.contains("40 frames missing"),
        "{err}"
    );
    let (ok, out, err) = samosa(&score_args(
        root,
        &["--results", &res, "--allow-partial", "--per-sequence"],
    ));
    assert!(ok, "{err}");
    assert!(
        err.contains("warning: GT: 1 results shorter than their sequence")
            && err.contains("Couple (40)"),
        "{err}"
    );
    assert!(
        out.contains("GT (2 sequences)") && out.contains("| Couple |") && out.contains("| 40 |"),
        "{out}"
    );

    // an empty result file
    std::fs::write(&couple, "").unwrap();
    let (ok, _, err) = samosa(&score_args(root, &["--results", &res, "--allow-partial"]));
    assert!(
        !ok && err.contains("Couple.txt") && err.contains("empty"),
        "{err}"
    );

    // one name for two folders
    let other = format!("GT={}", dir.display());
    let (ok, _, err) = samosa(&score_args(root, &["--results", &res, &other]));
    assert!(!ok && err.contains("\"GT\" is given twice"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}
