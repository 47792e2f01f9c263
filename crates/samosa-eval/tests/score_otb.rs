//! `score_tracker` on the real OTB sequences in tests/data/sequences/otb
//! (Crossing, 120 frames; Couple, 140 frames): the ground truth itself and a
//! shifted copy, against values computed by hand from the protocol rules.

use std::path::PathBuf;

use samosa_datasets::{load_dataset, DatasetFormat, Sequence};
use samosa_eval::{json_report, markdown_table, write_plots, Protocol, Split};
use samosa_eval::{per_sequence_table, write_result, write_times, ResultFormat, ScoreError};
use samosa_eval::{score_tracker, select, ScoreOptions};
use samosa_geometry::BBox;

fn otb() -> Vec<Sequence> {
    let root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb"
    ));
    load_dataset(DatasetFormat::Otb, &root).unwrap()
}

fn write_all(dir: &std::path::Path, seqs: &[Sequence], f: impl Fn(&BBox) -> BBox) {
    for s in seqs {
        let boxes: Vec<BBox> = s.boxes.iter().map(&f).collect();
        write_result(dir, &s.name, &boxes, ResultFormat::Txt).unwrap();
    }
}

#[test]
fn ground_truth_and_shifted_copy() {
    let seqs = otb();
    assert_eq!(seqs.iter().map(|s| s.len()).collect::<Vec<_>>(), [140, 120]);
    let t = tempfile::tempdir().unwrap();
    let (gt_dir, shifted_dir) = (t.path().join("gt"), t.path().join("shifted"));
    write_all(&gt_dir, &seqs, |b| *b);
    write_all(&shifted_dir, &seqs, |b| b.translate(3.0, 4.0));
    let opts = ScoreOptions::for_dataset(DatasetFormat::Otb);
    assert_eq!(opts.protocol, Protocol::Pytracking);
    let sel = select(&seqs, &opts).unwrap();

    // Ground truth: IoU 1 on every frame passes the 20 thresholds below 1
    // (success needs IoU > threshold, so never at 1.0): AUC = 20/21.
    let gt = score_tracker(&sel, "GT", &gt_dir, &opts).unwrap();
    let s = gt.overall.summary;
    assert!((s.auc - 2000.0 / 21.0).abs() < 1e-9, "{}", s.auc);
    assert_eq!((s.precision, s.norm_precision), (100.0, Some(100.0)));

    // Shifted by (3, 4): centre error exactly 5 px on every frame but the first
    // (replaced by the ground truth). P@20 = 100; the precision curve at 4 px
    // holds only the first frame; IoU = (w-3)(h-4) / (2wh - (w-3)(h-4)).
    let sh = score_tracker(&sel, "shifted", &shifted_dir, &opts).unwrap();
    assert_eq!(sh.overall.summary.precision, 100.0);
    let first_only = (1.0 / 140.0 + 1.0 / 120.0) / 2.0;
    assert!((sh.curves.precision[4] - first_only).abs() < 1e-12);
    assert_eq!(sh.curves.precision[5], 1.0);
    let mut auc = 0.0;
    for s in &seqs {
        let n = s.len() as f64;
        let mut seq_auc = 0.0;
        for i in 0..21 {
            let thr = i as f64 * 0.05;
            let hits = 1.0 // first frame: IoU 1
                + s.boxes[1..]
                    .iter()
                    .filter(|b| {
                        let inter = (b.w - 3.0) * (b.h - 4.0);
                        inter / (2.0 * b.w * b.h - inter) > thr
                    })
                    .count() as f64;
            seq_auc += if i == 20 { 0.0 } else { hits / n };
        }
        auc += seq_auc / 21.0 / 2.0;
    }
    assert!(
        (sh.overall.summary.auc - 100.0 * auc).abs() < 1e-9,
        "{} vs {}",
        sh.overall.summary.auc,
        100.0 * auc
    );
    assert!(sh.overall.summary.auc < 80.0 && sh.overall.summary.auc > 40.0);

    // Per sequence and per attribute: both sequences carry the same five attributes.
    assert_eq!(sh.per_sequence.len(), 2);
    assert_eq!(sh.per_attribute.len(), 5);
    assert_eq!(sh.per_attribute["Scale Variation"].sequences, 2);
    assert_eq!(sh.per_attribute["Deformation"].summary, sh.overall.summary);

    // Anti-UAV protocol on the same files: no absent frame, Acc = 100 for the ground truth.
    let ua = ScoreOptions {
        protocol: Protocol::AntiUav,
        ..opts.clone()
    };
    let g = score_tracker(&sel, "GT", &gt_dir, &ua).unwrap();
    assert!((g.overall.summary.acc.unwrap() - 100.0).abs() < 1e-9);

    // Reports.
    let table = markdown_table(Protocol::Pytracking, &[gt.clone(), sh.clone()], false);
    assert!(
        table.starts_with("| Tracker | AUC (%) | OP50 (%) | OP75 (%) | P (%) | P_norm (%) |"),
        "{table}"
    );
    assert!(
        table.contains("| GT | 95.24 | 100.00 | 100.00 | 100.00 | 100.00 |"),
        "{table}"
    );
    let json = json_report(
        "otb",
        Protocol::Pytracking,
        Split::All,
        &[gt.clone(), sh.clone()],
    );
    assert_eq!(json["trackers"]["GT"]["sequences"], 2);
    assert!(
        (json["trackers"]["shifted"]["per_sequence"]["Crossing"]["precision"]
            .as_f64()
            .unwrap()
            - 100.0)
            .abs()
            < 1e-12
    );
    assert!(json["trackers"]["GT"]["attributes"]["Scale Variation"]["auc"].is_number());

    // Plots: PNG files with both trackers.
    let files = write_plots(
        &t.path().join("plots"),
        Protocol::Pytracking,
        &[gt, sh],
        " on OTB",
    )
    .unwrap();
    assert_eq!(files.len(), 3);
    for f in files {
        let bytes = std::fs::read(&f).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG") && bytes.len() > 10_000,
            "{}",
            f.display()
        );
    }
}

#[test]
fn missing_results_and_splits() {
    let seqs = otb();
    let t = tempfile::tempdir().unwrap();
    write_all(t.path(), &seqs[..1], |b| *b);
    let opts = ScoreOptions::for_dataset(DatasetFormat::Otb);
    let sel = select(&seqs, &opts).unwrap();
    let e = score_tracker(&sel, "x", t.path(), &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"Crossing\"") && e.contains("Crossing.txt"),
        "{e}"
    );
    // Couple (hand-held camera) is nonlinear, Crossing linear.
    let names = |split| -> Vec<String> {
        select(
            &seqs,
            &ScoreOptions {
                split,
                ..opts.clone()
            },
        )
        .unwrap()
        .iter()
        .map(|s| s.name.clone())
        .collect()
    };
    assert_eq!(names(Split::Nonlinear), ["Couple"]);
    assert_eq!(names(Split::Linear), ["Crossing"]);
    let e = select(
        &seqs[1..],
        &ScoreOptions {
            split: Split::Nonlinear,
            ..opts.clone()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("no sequence left") && e.contains("nonlinear"),
        "{e}"
    );
}

/// pytracking refuses an empty result file and a result shorter than its
/// sequence; so do we, naming the file, the sequence and how many frames are
/// missing. `allow_partial` scores the missing frames as failures and records them.
#[test]
fn empty_and_short_results_are_errors_unless_partial_is_allowed() {
    let seqs = otb();
    let opts = ScoreOptions::for_dataset(DatasetFormat::Otb);
    let sel = select(&seqs, &opts).unwrap();
    let t = tempfile::tempdir().unwrap();
    write_all(t.path(), &seqs, |b| *b);

    // an empty file
    let couple = t.path().join("Couple.txt");
    std::fs::write(&couple, "").unwrap();
    let e = score_tracker(&sel, "x", t.path(), &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Couple.txt") && e.contains("empty"), "{e}");
    std::fs::write(&couple, "\n\n").unwrap();
    let e = score_tracker(&sel, "x", t.path(), &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Couple.txt") && e.contains("empty"), "{e}");

    // a short file: the first 100 of Couple's 140 boxes
    let boxes: Vec<BBox> = seqs[0].boxes[..100].to_vec();
    assert_eq!(seqs[0].name, "Couple");
    write_result(t.path(), "Couple", &boxes, ResultFormat::Txt).unwrap();
    let err = score_tracker(&sel, "x", t.path(), &opts).unwrap_err();
    assert!(matches!(
        err,
        ScoreError::ShortResult {
            found: 100,
            expected: 140,
            ..
        }
    ));
    let e = err.to_string();
    assert!(
        e.contains("sequence Couple")
            && e.contains("Couple.txt")
            && e.contains("100 boxes for 140 frames")
            && e.contains("40 frames missing")
            && e.contains("--allow-partial"),
        "{e}"
    );

    let partial = ScoreOptions {
        allow_partial: true,
        ..opts.clone()
    };
    let r = score_tracker(&sel, "x", t.path(), &partial).unwrap();
    assert_eq!(r.partial.len(), 1);
    assert_eq!(r.partial["Couple"], 40);
    // 100 of 140 frames perfect, 40 failures: OP50 = 100/140 on Couple
    let op50 = r.per_sequence["Couple"].op50;
    assert!((op50 - 100.0 * 100.0 / 140.0).abs() < 1e-9, "{op50}");
    assert!((r.per_sequence["Crossing"].op50 - 100.0).abs() < 1e-9);
    let table = per_sequence_table(Protocol::Pytracking, &[r]);
    assert!(
        table.contains("| Couple |") && table.contains("| 40 |"),
        "{table}"
    );
}

/// OP50/OP75 are the success curve at 0.5 and 0.75; frames/s comes from the
/// `_time.txt` files beside the results, shown in the table when present.
#[test]
fn overlap_precision_columns_and_speed_from_time_files() {
    let seqs = otb();
    let opts = ScoreOptions::for_dataset(DatasetFormat::Otb);
    let sel = select(&seqs, &opts).unwrap();
    let t = tempfile::tempdir().unwrap();
    // shift every box by a quarter of its width: IoU = 0.75 / 1.25 = 0.6 on
    // every frame but the first (given, IoU 1): OP50 = 100, OP75 = the first
    // frame's share, averaged over the two sequences
    write_all(t.path(), &seqs, |b| b.translate(b.w / 4.0, 0.0));
    let r = score_tracker(&sel, "quarter", t.path(), &opts).unwrap();
    assert!(r.speed.is_none());
    let s = r.overall.summary;
    let first_frames = 100.0 * (1.0 / 140.0 + 1.0 / 120.0) / 2.0;
    assert!(
        (s.op50 - 100.0).abs() < 1e-9 && (s.op75 - first_frames).abs() < 1e-9,
        "{s:?}"
    );
    let table = markdown_table(Protocol::Pytracking, std::slice::from_ref(&r), false);
    assert!(!table.contains("FPS"), "{table}");
    assert!(table.contains(" | 100.00 | 0.77 | "), "{table}");

    // the ground truth with times: 0.05 s per frame on Couple, 0.1 s on Crossing
    let gt = t.path().join("gt");
    write_all(&gt, &seqs, |b| *b);
    write_times(&gt, "Couple", ResultFormat::Txt, &vec![0.05; 140]).unwrap();
    write_times(&gt, "Crossing", ResultFormat::Txt, &vec![0.1; 120]).unwrap();
    assert!(gt.join("Couple_time.txt").is_file());
    let r = score_tracker(&sel, "GT", &gt, &opts).unwrap();
    let speed = r.speed.unwrap();
    assert_eq!((speed.sequences, speed.frames), (2, 260));
    assert!((speed.fps().unwrap() - 260.0 / 19.0).abs() < 1e-6);
    assert!((r.per_sequence_fps["Couple"] - 20.0).abs() < 1e-6);
    assert!((r.overall.summary.op50 - 100.0).abs() < 1e-9);
    let table = markdown_table(Protocol::Pytracking, std::slice::from_ref(&r), false);
    assert!(
        table.contains("| FPS |") && table.contains(" 13.7 |"),
        "{table}"
    );
    // the got10k toolkit's convention: the mean of each frame's 1 / t
    let mean_speed = (140.0 * 20.0 + 120.0 * 10.0) / 260.0;
    assert!((speed.mean_frame_fps().unwrap() - mean_speed).abs() < 1e-9);
    assert!(
        table.contains("FPS (mean 1/t)") && table.contains(" 15.4 |"),
        "{table}"
    );
    // its OTB-style experiments keep the times in `times/<seq>_time.txt`
    let moved = t.path().join("moved");
    write_all(&moved, &seqs, |b| *b);
    std::fs::create_dir_all(moved.join("times")).unwrap();
    for s in ["Couple", "Crossing"] {
        std::fs::rename(
            gt.join(format!("{s}_time.txt")),
            moved.join("times").join(format!("{s}_time.txt")),
        )
        .unwrap();
    }
    let m = score_tracker(&sel, "GT", &moved, &opts).unwrap();
    assert_eq!(m.speed, r.speed);
    let json = json_report("otb", Protocol::Pytracking, Split::All, &[r]);
    assert!(
        (json["trackers"]["GT"]["fps_mean_frame_speed"]
            .as_f64()
            .unwrap()
            - mean_speed)
            .abs()
            < 1e-9
    );
    assert!((json["trackers"]["GT"]["fps"].as_f64().unwrap() - 260.0 / 19.0).abs() < 1e-6);
    assert_eq!(json["trackers"]["GT"]["op50"], 100.0);
    assert!(
        (json["trackers"]["GT"]["per_sequence"]["Crossing"]["fps"]
            .as_f64()
            .unwrap()
            - 10.0)
            .abs()
            < 1e-6
    );

    // a damaged time file names its line
    std::fs::write(gt.join("Couple_time.txt"), "0.1\nabc\n").unwrap();
    let e = score_tracker(&sel, "GT", &gt, &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("Couple_time.txt:2") && e.contains("\"abc\""),
        "{e}"
    );
    std::fs::write(gt.join("Couple_time.txt"), "-1\n").unwrap();
    let e = score_tracker(&sel, "GT", &gt, &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("Couple_time.txt:1"), "{e}");
}
