//! The pytracking protocol against pytracking's own code (`calc_seq_err_robust`,
//! `extract_results` and `plot_results`' score functions, run from a checkout of
//! visionml/pytracking by `tools/eval_pytracking_reference.py`; fixture
//! `tests/fixtures/pytracking_toolkit.json`), per dataset kind as pytracking's
//! classes lay them out: OTB, NFS and GOT-10k val (validity: all four of x, y, w, h
//! positive), LaSOT (and the absence flags), UAV (NaN ground-truth rows; invalid
//! frames counted as precise). Crafted sequences: boxes touching the image border,
//! zero-size and NaN ground truth, empty and zero-size predictions, long and short
//! result files. Every curve value and summary within 1e-6.

use samosa_eval::{average, score_sequence, Protocol, PytrackingRules, SequenceCurves};
use serde_json::Value;

mod common;
use common::{boxes, floats, read};

const TOL: f64 = 1e-6;

fn close_curve(ours: &[f64], reference: &Value, what: &str) {
    let reference = floats(reference);
    assert_eq!(ours.len(), reference.len(), "{what}: length");
    for (i, (a, b)) in ours.iter().zip(&reference).enumerate() {
        assert!(
            (a - b).abs() <= TOL,
            "{what}[{i}]: ours {a}, pytracking {b}"
        );
    }
}

fn check(kind: &str, rules: PytrackingRules) {
    let fx = read("pytracking_toolkit.json");
    let data = &fx["datasets"][kind];
    let mut curves: Vec<SequenceCurves> = Vec::new();
    for (i, s) in data["sequences"].as_array().unwrap().iter().enumerate() {
        let name = s["name"].as_str().unwrap();
        let gt = boxes(&s["gt"]);
        let visible: Vec<bool> = match s["visible"].as_array() {
            Some(v) => v.iter().map(|b| b.as_bool().unwrap()).collect(),
            None => vec![true; gt.len()],
        };
        let c = score_sequence(
            Protocol::Pytracking,
            &gt,
            &visible,
            &boxes(&s["pred"]),
            rules,
        )
        .unwrap_or_else(|e| panic!("{kind}/{name}: {e}"));
        let e = &data["expected"]["per_sequence"][i];
        close_curve(&c.success, &e["success"], &format!("{kind}/{name} success"));
        close_curve(
            &c.precision,
            &e["precision"],
            &format!("{kind}/{name} precision"),
        );
        close_curve(
            c.norm_precision.as_ref().unwrap(),
            &e["norm_precision"],
            &format!("{kind}/{name} norm_precision"),
        );
        curves.push(c);
    }
    let ours = average(&curves).unwrap().summary(Protocol::Pytracking);
    let e = &data["expected"]["summary"];
    for (what, a) in [
        ("auc", ours.auc),
        ("op50", ours.op50),
        ("op75", ours.op75),
        ("precision", ours.precision),
        ("norm_precision", ours.norm_precision.unwrap()),
    ] {
        let b = e[what].as_f64().unwrap();
        // pytracking's curves are float32; the summary is in percent
        assert!(
            (a - b).abs() <= 1e-4,
            "{kind} {what}: ours {a}, pytracking {b}"
        );
    }
    println!("{kind}: {ours:?}");
}

#[test]
fn otb_matches_pytracking() {
    check("otb", PytrackingRules::Standard);
}

#[test]
fn nfs_matches_pytracking() {
    check("nfs", PytrackingRules::Standard);
}

#[test]
fn got10k_val_matches_pytracking() {
    check("got10k", PytrackingRules::Standard);
}

#[test]
fn lasot_matches_pytracking() {
    check("lasot", PytrackingRules::Lasot);
}

#[test]
fn uav_matches_pytracking() {
    check("uav", PytrackingRules::Uav);
}

/// Outside the UAV rules a NaN ground-truth row is an error (pytracking raises
/// "NaNs in annotation"), which names the frame and the way out.
#[test]
fn nan_ground_truth_is_refused_outside_uav() {
    let fx = read("pytracking_toolkit.json");
    let s = &fx["datasets"]["uav"]["sequences"][3];
    assert_eq!(s["name"], "nan_rows");
    let gt = boxes(&s["gt"]);
    let e = score_sequence(
        Protocol::Pytracking,
        &gt,
        &vec![true; gt.len()],
        &boxes(&s["pred"]),
        PytrackingRules::Standard,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("frame 3") && e.contains("--dataset uav"), "{e}");
}
