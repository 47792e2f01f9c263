//! What the toolkit-agreement tests share: reading the JSON fixtures the
//! `tools/eval_*_reference.py` scripts write.

use samosa_geometry::BBox;
use serde_json::Value;

/// `tests/fixtures/<name>` at the workspace root, parsed.
pub fn read(name: &str) -> Value {
    let path = format!("{}/../../tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Boxes, `null` (the fixture's NaN) as NaN.
pub fn boxes(v: &Value) -> Vec<BBox> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|b| {
            let n: Vec<f64> = b
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap_or(f64::NAN))
                .collect();
            BBox::new(n[0], n[1], n[2], n[3])
        })
        .collect()
}

pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}
