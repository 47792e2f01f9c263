//! Reports of `samosa eval score`: a markdown table in the layout of the
//! paper's tables and the JSON document
//! `{"dataset", "protocol", "split", "trackers": {NAME: {"sequences", "auc",
//! "precision", "norm_precision", "acc", "state_accuracy", "success_curve",
//! "precision_curve", "norm_precision_curve", "per_sequence": {seq: {...}},
//! "per_attribute": {attr: {"sequences", ...}}}}}`, all scores in percent.

use serde_json::{json, Map, Value};

use crate::metrics::Summary;
use crate::nonlinear::Split;
use crate::score::TrackerScore;
use crate::Protocol;

fn columns(protocol: Protocol, s: &Summary) -> [Option<f64>; 3] {
    match protocol {
        Protocol::Pytracking | Protocol::TrackingNet => {
            [Some(s.auc), Some(s.precision), s.norm_precision]
        }
        Protocol::AntiUav => [s.acc, Some(s.precision), Some(s.auc)],
    }
}

/// `| Tracker | AUC | P | P_norm |` (or `Acc | P | AUC`, `Succ | P | P_norm`), two decimals.
pub fn markdown_table(
    protocol: Protocol,
    trackers: &[TrackerScore],
    with_state_accuracy: bool,
) -> String {
    let [a, b, c] = protocol.columns();
    let mut out = format!("| Tracker | {a} (%) | {b} (%) | {c} (%) |");
    let mut rule = "|---|---:|---:|---:|".to_string();
    if with_state_accuracy {
        out.push_str(" SA (%) |");
        rule.push_str("---:|");
    }
    out.push('\n');
    out.push_str(&rule);
    out.push('\n');
    let fmt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
    for t in trackers {
        let [x, y, z] = columns(protocol, &t.overall.summary);
        out.push_str(&format!(
            "| {} | {} | {} | {} |",
            t.name,
            fmt(x),
            fmt(y),
            fmt(z)
        ));
        if with_state_accuracy {
            out.push_str(&format!(" {} |", fmt(t.overall.summary.state_accuracy)));
        }
        out.push('\n');
    }
    out
}

fn summary_json(s: &Summary) -> Map<String, Value> {
    match serde_json::to_value(s) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    }
}

/// The JSON report.
pub fn json_report(
    dataset: &str,
    protocol: Protocol,
    split: Split,
    trackers: &[TrackerScore],
) -> Value {
    let mut all = Map::new();
    for t in trackers {
        let mut m = summary_json(&t.overall.summary);
        m.insert("sequences".into(), json!(t.overall.sequences));
        m.insert(
            "success_curve".into(),
            json!(t
                .curves
                .success
                .iter()
                .map(|v| v * 100.0)
                .collect::<Vec<_>>()),
        );
        m.insert(
            "precision_curve".into(),
            json!(t
                .curves
                .precision
                .iter()
                .map(|v| v * 100.0)
                .collect::<Vec<_>>()),
        );
        if let Some(n) = &t.curves.norm_precision {
            m.insert(
                "norm_precision_curve".into(),
                json!(n.iter().map(|v| v * 100.0).collect::<Vec<_>>()),
            );
        }
        let per_seq: Map<String, Value> = t
            .per_sequence
            .iter()
            .map(|(k, s)| (k.clone(), Value::Object(summary_json(s))))
            .collect();
        m.insert("per_sequence".into(), Value::Object(per_seq));
        let per_attr: Map<String, Value> = t
            .per_attribute
            .iter()
            .map(|(k, g)| {
                let mut a = summary_json(&g.summary);
                a.insert("sequences".into(), json!(g.sequences));
                (k.clone(), Value::Object(a))
            })
            .collect();
        m.insert("per_attribute".into(), Value::Object(per_attr));
        all.insert(t.name.clone(), Value::Object(m));
    }
    json!({"dataset": dataset, "protocol": protocol.name(), "split": split.to_string(), "trackers": all})
}
