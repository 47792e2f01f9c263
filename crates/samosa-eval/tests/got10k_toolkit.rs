//! The `got10k-toolkit` protocol against the GOT-10k toolkit's own code (the
//! `report()` of `ExperimentOTB`, `ExperimentNfS`, `ExperimentUAV123` and
//! `ExperimentLaSOT`, run from a checkout of got-10k/toolkit by
//! `tools/eval_got10k_toolkit_reference.py`; fixture
//! `tests/fixtures/got10k_toolkit.json`), on the crafted sequences of the
//! pytracking fixture (`tests/fixtures/pytracking_toolkit.json`): every curve
//! value and score per sequence and over each dataset within 1e-9.
//!
//! The same sequences scored under both toolkits also show where the toolkits
//! differ (`toolkits_differ_where_the_readme_says`); `cargo test -p samosa-eval
//! --test got10k_toolkit -- --nocapture` prints the agreement table.

use samosa_eval::{average, score_sequence, Protocol, PytrackingRules, SequenceCurves};

mod common;
use common::{boxes, floats, read};

const TOL: f64 = 1e-9;

fn rules(kind: &str) -> PytrackingRules {
    match kind {
        "lasot" => PytrackingRules::Lasot,
        "uav" => PytrackingRules::Uav,
        _ => PytrackingRules::Standard,
    }
}

/// Each crafted sequence of `kind` scored by `protocol`: (name, curves).
fn ours(kind: &str, protocol: Protocol) -> Vec<(String, SequenceCurves)> {
    let fx = read("pytracking_toolkit.json");
    fx["datasets"][kind]["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let gt = boxes(&s["gt"]);
            let visible: Vec<bool> = match s["visible"].as_array() {
                Some(v) => v.iter().map(|b| b.as_bool().unwrap()).collect(),
                None => vec![true; gt.len()],
            };
            let name = s["name"].as_str().unwrap().to_string();
            let c = score_sequence(protocol, &gt, &visible, &boxes(&s["pred"]), rules(kind))
                .unwrap_or_else(|e| panic!("{kind}/{name}: {e}"));
            (name, c)
        })
        .collect()
}

fn max_diff(ours: &[f64], reference: &[f64]) -> f64 {
    assert_eq!(ours.len(), reference.len());
    ours.iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// Our curves and scores against the toolkit's; the largest difference.
fn check(kind: &str) -> f64 {
    let toolkit = &read("got10k_toolkit.json")["datasets"][kind];
    let ours = ours(kind, Protocol::Got10kToolkit);
    let mut worst = 0.0f64;
    for (t, (name, c)) in toolkit["per_sequence"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&ours)
    {
        assert_eq!(t["name"].as_str().unwrap(), name);
        assert!(!t["refused"].as_bool().unwrap(), "{kind}/{name}");
        let s = c.summary(Protocol::Got10kToolkit);
        let mut pairs = vec![
            (
                "success_curve",
                max_diff(&c.success, &floats(&t["success_curve"])),
            ),
            (
                "precision_curve",
                max_diff(&c.precision, &floats(&t["precision_curve"])),
            ),
            (
                "success_score",
                (s.auc / 100.0 - t["success_score"].as_f64().unwrap()).abs(),
            ),
            (
                "precision_score",
                (s.precision / 100.0 - t["precision_score"].as_f64().unwrap()).abs(),
            ),
            (
                "success_rate",
                (s.op50 / 100.0 - t["success_rate"].as_f64().unwrap()).abs(),
            ),
        ];
        match (&c.norm_precision, t.get("normalized_precision_curve")) {
            (Some(ours), Some(theirs)) => {
                pairs.push(("norm_curve", max_diff(ours, &floats(theirs))));
                pairs.push((
                    "normalized_precision_score",
                    (s.norm_precision.unwrap() / 100.0
                        - t["normalized_precision_score"].as_f64().unwrap())
                    .abs(),
                ));
            }
            (None, None) => {}
            (a, b) => panic!("{kind}/{name}: normalized precision ours {a:?}, toolkit {b:?}"),
        }
        for (what, d) in pairs {
            assert!(d <= TOL, "{kind}/{name} {what}: off by {d}");
            worst = worst.max(d);
        }
    }
    let curves: Vec<SequenceCurves> = ours.into_iter().map(|(_, c)| c).collect();
    let s = average(&curves).unwrap().summary(Protocol::Got10kToolkit);
    let o = &toolkit["overall"];
    let mut overall = vec![
        ("success_score", s.auc, o["success_score"].as_f64().unwrap()),
        (
            "precision_score",
            s.precision,
            o["precision_score"].as_f64().unwrap(),
        ),
        ("success_rate", s.op50, o["success_rate"].as_f64().unwrap()),
    ];
    if let Some(n) = o.get("normalized_precision_score") {
        overall.push((
            "normalized_precision_score",
            s.norm_precision.unwrap(),
            n.as_f64().unwrap(),
        ));
    }
    for (what, a, b) in overall {
        let d = (a / 100.0 - b).abs();
        assert!(d <= TOL, "{kind} overall {what}: ours {a}%, toolkit {b}");
        worst = worst.max(d);
    }
    worst
}

#[test]
fn otb_matches_the_toolkit() {
    check("otb");
}

#[test]
fn nfs_matches_the_toolkit() {
    check("nfs");
}

#[test]
fn uav123_matches_the_toolkit() {
    check("uav");
}

#[test]
fn lasot_matches_the_toolkit() {
    check("lasot");
}

/// The two toolkits on the same sequences: they agree where their rules agree
/// and differ where the README's table of conventions says (pytracking's
/// validity rule, LaSOT's absent frames, P_norm at 0.2 against an area, a
/// short result cut or padded). Prints the agreement table.
#[test]
fn toolkits_differ_where_the_readme_says() {
    let py = read("pytracking_toolkit.json");
    println!("| dataset | metric | ours (pytracking) − pytracking | ours (got10k-toolkit) − toolkit | pytracking − toolkit |");
    println!("|---|---|---:|---:|---:|");
    for kind in ["otb", "nfs", "uav", "lasot"] {
        let worst_toolkit = check(kind);
        let ours_py: Vec<SequenceCurves> = ours(kind, Protocol::Pytracking)
            .into_iter()
            .map(|(_, c)| c)
            .collect();
        let ours_py = average(&ours_py).unwrap().summary(Protocol::Pytracking);
        let ours_tk: Vec<SequenceCurves> = ours(kind, Protocol::Got10kToolkit)
            .into_iter()
            .map(|(_, c)| c)
            .collect();
        let ours_tk = average(&ours_tk).unwrap().summary(Protocol::Got10kToolkit);
        let e = &py["datasets"][kind]["expected"]["summary"];
        let t = &read("got10k_toolkit.json")["datasets"][kind]["overall"];
        let rows = [
            (
                "AUC",
                ours_py.auc,
                e["auc"].as_f64(),
                ours_tk.auc,
                t["success_score"].as_f64(),
            ),
            (
                "OP50",
                ours_py.op50,
                e["op50"].as_f64(),
                ours_tk.op50,
                t["success_rate"].as_f64(),
            ),
            (
                "P",
                ours_py.precision,
                e["precision"].as_f64(),
                ours_tk.precision,
                t["precision_score"].as_f64(),
            ),
            (
                "P_norm",
                ours_py.norm_precision.unwrap_or(f64::NAN),
                e["norm_precision"].as_f64(),
                ours_tk.norm_precision.unwrap_or(f64::NAN),
                t.get("normalized_precision_score").and_then(|v| v.as_f64()),
            ),
        ];
        for (metric, a_py, py_ref, a_tk, tk_ref) in rows {
            let py_ref = py_ref.unwrap();
            let tk_ref = tk_ref.map(|v| v * 100.0);
            let fmt = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:+.2e}"));
            let fmt_pts = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:+.2} pts"));
            println!(
                "| {kind} | {metric} | {} | {} | {} |",
                fmt(Some(a_py - py_ref)),
                fmt(tk_ref.map(|r| a_tk - r)),
                fmt_pts(tk_ref.map(|r| py_ref - r)),
            );
            assert!((a_py - py_ref).abs() <= 1e-4, "{kind} {metric}");
        }
        assert!(worst_toolkit <= TOL);
    }
    // where the rules differ, so do the numbers: pytracking's validity rule
    // (the `border` sequences touch x = 0) and LaSOT's absent frames
    let border = |p: Protocol, kind: &str| {
        ours(kind, p)
            .into_iter()
            .find(|(n, _)| n == "border")
            .unwrap()
            .1
            .summary(p)
            .auc
    };
    assert!(
        (border(Protocol::Pytracking, "otb") - border(Protocol::Got10kToolkit, "otb")).abs() > 1.0
    );
}
