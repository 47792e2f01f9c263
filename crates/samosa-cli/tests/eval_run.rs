//! The `samosa eval run` loop (`samosa_cli::eval::run_loop`) with a
//! real tracker: a micro SAM 2.1 (seeded weights, 256²) on the first frames of
//! the two real OTB sequences. Result files, one box per frame with the given
//! box first; every sequence tracked as if alone; resume after a failure; shards.
//! The command line itself is checked up to its model loading in `eval_run_cli`.

use samosa_cli::eval::run_loop;

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use candle_core::Device;
use sam2::testing::micro_config;
use sam2::Sam2VideoModel;
use sam2_testkit::seeded_var_builder;
use samosa_datasets::{load_dataset, read_boxes, DatasetFormat, Sequence};
use samosa_eval::{read_result, ResultFormat, Shard};
use samosa_geometry::BBox;
use samosa_tracker::{Method, MethodConfig, Tracker, TrackerConfig};

const FRAMES: usize = 4;

fn otb() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb"
    ))
}

fn sequences() -> Vec<Sequence> {
    load_dataset(DatasetFormat::Otb, &otb())
        .unwrap()
        .iter()
        .map(|s| run_loop::limit_frames(s, Some(FRAMES)))
        .collect()
}

/// A fresh scratch folder (CI has no tempfile crate for this binary's tests).
fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("samosa-eval-run-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn model() -> Sam2VideoModel {
    Sam2VideoModel::new(&micro_config(), seeded_var_builder(11, &Device::Cpu)).unwrap()
}

fn tracker<'m>(model: &'m Sam2VideoModel, s: &Sequence) -> anyhow::Result<Tracker<'m>> {
    let config = TrackerConfig {
        num_frames: Some(s.num_frames()),
        ..TrackerConfig::default()
    };
    let method = MethodConfig::resolve(Some(Method::Sam21), None, None, &[])?;
    Ok(Tracker::from_config(model, config, &method)?)
}

fn run(
    seqs: &[Sequence],
    dir: &Path,
    shard: Shard,
    model: &Sam2VideoModel,
    built: &RefCell<Vec<String>>,
    fail_on: Option<&str>,
) -> anyhow::Result<samosa_eval::RunSummary> {
    run_loop::run_dataset(
        seqs,
        dir,
        ResultFormat::Txt,
        shard,
        |s| {
            built.borrow_mut().push(s.name.clone());
            if fail_on == Some(s.name.as_str()) {
                anyhow::bail!("injected failure");
            }
            tracker(model, s)
        },
        false,
    )
}

#[test]
fn results_resume_and_shards() {
    let seqs = sequences();
    let names: Vec<&str> = seqs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["Couple", "Crossing"]);
    let model = model();
    let t = scratch("loop");
    let built = RefCell::new(Vec::new());

    // Crossing alone, by hand: the reference for what the loop must write.
    let crossing = &seqs[1];
    let mut alone = tracker(&model, crossing).unwrap();
    let expected = run_loop::track_sequence(&mut alone, crossing, |_| {}).unwrap();
    assert_eq!(expected.len(), FRAMES);
    assert_eq!(expected[0], crossing.boxes[0]);

    // A failure on the second sequence keeps the first one's result.
    let dir = t.join("all");
    let e = run(&seqs, &dir, Shard::ALL, &model, &built, Some("Crossing")).unwrap_err();
    let msg = format!("{e:#}");
    assert!(
        msg.contains("Crossing") && msg.contains("injected failure"),
        "{msg}"
    );
    assert_eq!(read_result(&dir, "Couple").unwrap().len(), FRAMES);
    assert!(!dir.join("Crossing.txt").exists());
    // every format records the seconds per frame beside the result (pytracking's layout)
    let (_, times) = samosa_eval::read_times(&dir, "Couple").unwrap().unwrap();
    assert_eq!(times.len(), FRAMES);
    assert!(dir.join("Couple_time.txt").is_file());

    // Resuming tracks only what is missing, after Couple in the same process.
    built.borrow_mut().clear();
    let summary = run(&seqs, &dir, Shard::ALL, &model, &built, None).unwrap();
    assert_eq!(summary.written, ["Crossing"]);
    assert_eq!(summary.skipped, 1);
    assert_eq!(*built.borrow(), ["Crossing"]);
    let written = read_result(&dir, "Crossing").unwrap();
    assert_eq!(written.len(), FRAMES);
    for (i, (w, e)) in written.iter().zip(&expected).enumerate() {
        let close = w
            .xywh()
            .iter()
            .zip(e.xywh())
            .all(|(a, b)| (a - b).abs() < 1e-6);
        assert!(close, "frame {i}: file {w}, alone {e}");
    }
    let couple = read_result(&dir, "Couple").unwrap();
    let gt = read_boxes(&otb().join("Couple/groundtruth_rect.txt")).unwrap();
    assert_eq!(couple[0], gt[0], "the first line is the given box");

    // Nothing left: no tracker is built.
    built.borrow_mut().clear();
    let summary = run(&seqs, &dir, Shard::ALL, &model, &built, None).unwrap();
    assert!(summary.written.is_empty() && summary.skipped == 2 && built.borrow().is_empty());

    // Two shards split the set by position in name order.
    let dir = t.join("sharded");
    let s1 = run(&seqs, &dir, "1/2".parse().unwrap(), &model, &built, None).unwrap();
    assert_eq!(s1.written, ["Crossing"]);
    assert!(!dir.join("Couple.txt").exists());
    let s0 = run(&seqs, &dir, "0/2".parse().unwrap(), &model, &built, None).unwrap();
    assert_eq!(
        (s0.written.as_slice(), s0.skipped),
        (&["Couple".to_string()][..], 0)
    );
    assert_eq!(read_result(&dir, "Couple").unwrap(), couple);
}

#[test]
fn frames_from_a_video_and_missing_images() {
    let model = model();
    let videos = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/videos"
    ));
    let gt = read_boxes(&videos.join("Crossing_groundtruth_rect.txt")).unwrap();
    let seq = Sequence {
        name: "Crossing-video".into(),
        boxes: gt[..3].to_vec(),
        visible: vec![true; 3],
        video: Some(videos.join("Crossing_h264_baseline.mp4")),
        ..Default::default()
    };
    let mut t = tracker(&model, &seq).unwrap();
    let mut seen = Vec::new();
    let boxes = run_loop::track_sequence(&mut t, &seq, |i| seen.push(i)).unwrap();
    assert_eq!(boxes.len(), 3);
    assert_eq!(boxes[0], gt[0]);
    assert_eq!(seen, [0, 1, 2]);

    let bare = Sequence {
        name: "no-images".into(),
        boxes: vec![BBox::new(1.0, 2.0, 3.0, 4.0)],
        visible: vec![true],
        ..Default::default()
    };
    let e = run_loop::track_sequence(&mut t, &bare, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("no-images") && e.contains("no images"), "{e}");
}

#[test]
fn got10k_layout_with_times() {
    let model = model();
    let crossing = sequences().remove(1);
    let seq = Sequence {
        name: "GOT-10k_Test_000001".into(),
        // the test split: only the first box is known
        boxes: crossing.boxes[..1].to_vec(),
        visible: vec![true],
        frames: crossing.frames[..3].to_vec(),
        ..Default::default()
    };
    let dir = scratch("got10k");
    let built = RefCell::new(Vec::new());
    let summary = run_loop::run_dataset(
        std::slice::from_ref(&seq),
        &dir,
        ResultFormat::for_dataset(DatasetFormat::Got10k),
        Shard::ALL,
        |s| {
            built.borrow_mut().push(s.name.clone());
            tracker(&model, s)
        },
        false,
    )
    .unwrap();
    assert_eq!(summary.written.len(), 1);
    let sub = dir.join("GOT-10k_Test_000001");
    let boxes = read_boxes(&sub.join("GOT-10k_Test_000001_001.txt")).unwrap();
    assert_eq!(boxes.len(), 3);
    assert_eq!(boxes[0], seq.boxes[0]);
    let times = std::fs::read_to_string(sub.join("GOT-10k_Test_000001_time.txt")).unwrap();
    let times: Vec<f64> = times.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(times.len(), 3);
    assert!(times.iter().all(|t| *t > 0.0), "{times:?}");
    assert_eq!(read_result(&dir, "GOT-10k_Test_000001").unwrap(), boxes);
}
