//! Differential replay against the published code (issue 13): the decisions of
//! DurYi/SAMOSA (`samosa_a`, `samosa_b`) and yangchris11/samurai (`samurai`) on
//! scripted candidate streams, recorded once by `tools/published_replay.py`
//! into `tests/fixtures/published/STREAM.PRESET.jsonl` (streams in
//! `tests/fixtures/streams/`). Our presets must make every decision the same:
//! chosen candidate, motion predictor's box (relative error <= 1e-4), EDRM
//! error and recovery, memory frames, presence, output box. No Python here.
//!
//! The 300-frame streams of the scaled replay (20 LaSOT and 10 Anti-UAV410
//! sequences, one seed each, `tools/replay_agreement.py`) are packed, deflated,
//! in `tests/fixtures/published_300.zip` (`streams/NAME.jsonl`,
//! `published/NAME.PRESET.jsonl`).

use samosa_tracker::{parse_stream, Decision, MethodConfig, Replay};
use std::io::Read;
use std::path::PathBuf;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

/// The relative error of a box, `max |a - b| / max(max |b|, 1)` over its four
/// coordinates: a width near 1 px is the difference of coordinates in the
/// hundreds, so one float32 rounding of those (1e-4 px) is not a per-coordinate
/// 1e-4 of it (found on five frames of the 300-frame streams).
fn close(a: &[f64; 4], b: &[f64; 4]) -> bool {
    let scale = b.iter().fold(1f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-4 * scale)
}

fn disagreements(ours: &Decision, theirs: &Decision) -> Vec<&'static str> {
    let mut bad = Vec::new();
    if ours.frame != theirs.frame {
        bad.push("frame");
    }
    if ours.chosen != theirs.chosen {
        bad.push("chosen");
    }
    let mp = match (ours.mp_box, theirs.mp_box) {
        (None, None) => true,
        (Some(a), Some(b)) => close(&a, &b),
        _ => false,
    };
    if !mp {
        bad.push("mp_box");
    }
    if ours.edrm_error != theirs.edrm_error {
        bad.push("edrm_error");
    }
    if ours.edrm_recovered != theirs.edrm_recovered {
        bad.push("edrm_recovered");
    }
    if ours.memories != theirs.memories {
        bad.push("memories");
    }
    if ours.present != theirs.present {
        bad.push("present");
    }
    if ours.output_box != theirs.output_box {
        bad.push("box");
    }
    bad
}

/// One published run: a stream's text and the published decisions' text.
struct Case {
    name: String,
    stream: String,
    published: String,
}

const PRESETS: [&str; 3] = ["samosa_a", "samosa_b", "samurai"];

fn preset_of(name: &str) -> (&str, &str) {
    let (stream, preset) = name.rsplit_once('.').unwrap();
    assert!(PRESETS.contains(&preset), "{name}");
    (stream, preset)
}

/// Replays a case with our preset and compares every frame; returns the frames.
fn check(case: &Case) -> usize {
    let (_, preset) = preset_of(&case.name);
    let (header, frames) = parse_stream(&case.stream).unwrap();
    let method = MethodConfig::preset(preset).unwrap();
    let mut replay = Replay::new(&method, &header, Some(frames.len())).unwrap();
    let theirs: Vec<Decision> = case
        .published
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(theirs.len(), frames.len(), "{}", case.name);
    for (f, t) in frames.iter().zip(&theirs) {
        let ours = replay.frame(f).unwrap();
        let bad = disagreements(&ours, t);
        assert!(
            bad.is_empty(),
            "{} frame {}: {bad:?}\n ours {ours:?}\n published {t:?}",
            case.name,
            f.frame
        );
    }
    frames.len()
}

#[test]
fn our_published_presets_make_the_published_codes_decisions() {
    let dir = fixtures().join("published");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 9,
        "{} fixtures in {}",
        files.len(),
        dir.display()
    );
    let mut frames_checked = 0;
    for file in &files {
        let name = file.file_stem().unwrap().to_str().unwrap().to_string();
        let (stream, _) = preset_of(&name);
        let stream = std::fs::read_to_string(fixtures().join(format!("streams/{stream}.jsonl")))
            .unwrap_or_else(|e| panic!("{stream}: {e}"));
        let published = std::fs::read_to_string(file).unwrap();
        frames_checked += check(&Case {
            name,
            stream,
            published,
        });
    }
    assert!(frames_checked >= 700, "{frames_checked}");
}

fn zip_text(zip: &mut zip::ZipArchive<std::fs::File>, entry: &str) -> String {
    let mut text = String::new();
    zip.by_name(entry)
        .unwrap_or_else(|e| panic!("{entry}: {e}"))
        .read_to_string(&mut text)
        .unwrap();
    text
}

/// Every 300-frame stream of `published_300.zip` with one preset; the streams
/// must cover the 20 LaSOT and 10 Anti-UAV410 sequences.
fn check_300_frame_streams(preset: &str) {
    let path = fixtures().join("published_300.zip");
    let mut zip = zip::ZipArchive::new(std::fs::File::open(&path).unwrap()).unwrap();
    let mut streams: Vec<String> = zip
        .file_names()
        .map(|n| n.unwrap().into_owned())
        .filter_map(|n| {
            Some(
                n.strip_prefix("streams/")?
                    .strip_suffix(".jsonl")?
                    .to_string(),
            )
        })
        .collect();
    streams.sort();
    let anti_uav = streams.iter().filter(|s| s.starts_with("uav_")).count();
    let lasot = streams.len() - anti_uav;
    assert!(
        lasot >= 20 && anti_uav >= 10,
        "{lasot} LaSOT, {anti_uav} Anti-UAV410 streams"
    );
    for stream in &streams {
        let name = format!("{stream}.{preset}");
        let frames = check(&Case {
            stream: zip_text(&mut zip, &format!("streams/{stream}.jsonl")),
            published: zip_text(&mut zip, &format!("published/{name}.jsonl")),
            name,
        });
        assert_eq!(frames, 300, "{stream}");
    }
}

#[test]
fn samosa_a_makes_the_published_decisions_on_300_frame_streams() {
    check_300_frame_streams("samosa_a");
}

#[test]
fn samosa_b_makes_the_published_decisions_on_300_frame_streams() {
    check_300_frame_streams("samosa_b");
}

#[test]
fn samurai_makes_the_published_decisions_on_300_frame_streams() {
    check_300_frame_streams("samurai");
}
