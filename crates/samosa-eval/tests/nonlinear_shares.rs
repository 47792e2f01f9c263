//! The share of nonlinear videos on every shared trajectory set (the numbers
//! reported in crates/samosa-eval/README.md).

use std::path::PathBuf;

use samosa_datasets::{load_dataset, DatasetFormat};
use samosa_eval::{is_nonlinear_video, NonlinearThresholds};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/trajectories"
    ))
    .join(rel)
}

fn count(format: DatasetFormat, rel: &str) -> (usize, usize) {
    let seqs = load_dataset(format, &data(rel)).unwrap();
    let th = NonlinearThresholds::default();
    (
        seqs.iter()
            .filter(|s| is_nonlinear_video(&s.boxes, &s.visible, &th))
            .count(),
        seqs.len(),
    )
}

#[test]
fn nonlinear_video_shares_of_the_shared_sets() {
    let got = [
        count(DatasetFormat::Lasot, "lasot-train"),
        count(DatasetFormat::AntiUav410, "antiuav410/train"),
        count(DatasetFormat::AntiUav410, "antiuav410/val"),
        count(DatasetFormat::OtbJson, "otb100.json"),
    ];
    for (n, total) in got {
        println!("{n}/{total} = {:.1}%", 100.0 * n as f64 / total as f64);
    }
    assert_eq!(got, [(47, 1120), (0, 200), (0, 90), (8, 100)]);
}
