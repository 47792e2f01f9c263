//! `replay --stream` on hostile streams: header sizes of 2³² elements, run
//! lengths that overflow, boxes whose last pixel comes before the first,
//! huge feature dimensions. Each is an error naming the line or frame,
//! never a panic, an allocation abort or a hang; and a fuzz target over
//! mutated streams, replayed with every method (`tests/corpus/streams/`).

use std::time::Duration;

use samosa_fuzz::{mutate_text, sync_corpus, Fuzzer};
use samosa_tracker::{parse_stream, MethodConfig, Replay};

const HEADER: &str = r#"{"format":"samosa-stream/1","image_size":[40,30],"model_size":32,"mask_size":16,"feature_size":4,"feature_dim":2,"palette":[[0.5,-0.25],[0.125,1.0]]}"#;

fn frames() -> Vec<&'static str> {
    vec![
        r#"{"frame":0,"multimask":false,"iou":[0.95],"obj":9.0,"masks":[{"rect":[4,4,9,8]}],"feat":{"bg":1,"regions":[[1,1,3,2,0,1.0]]}}"#,
        r#"{"frame":1,"iou":[0.6,0.8,0.7],"obj":8.5,"masks":[{"rect":[5,4,10,8]},{"rle":[70,5,11,5,165]},null],"feat":{"bg":1,"regions":[[1,1,3,3,0,0.9],[0,0,1,1,1,1.1]]}}"#,
        r#"{"frame":2,"iou":[0.7,0.5],"obj":-2.0,"masks":[{"rect":[6,5,11,9]},{"rect":[0,0,3,3]}],"feat":{"bg_vec":[0.1,0.2],"cells":[[5,[1.0,0.5]],[6,[0.9,0.4]]]},"boxes":[[12,10,21,17],null],"frame_boxes":[[15,9,26,16],null],"hires":[[330,10,22,10,652],[1024]]}"#,
        r#"{"frame":3,"iou":[0.9,0.4,0.3],"obj":7.0,"masks":[{"rect":[6,5,12,9]},{"rect":[1,1,4,4]},{"rect":[10,10,16,16]}],"feat":{"bg":0,"regions":[[2,1,4,3,1,1.0]]}}"#,
    ]
}

fn stream(header: &str, frames: &[&str]) -> Vec<u8> {
    let mut s = header.to_string();
    for f in frames {
        s.push('\n');
        s.push_str(f);
    }
    s.push('\n');
    s.into_bytes()
}

fn crafted() -> Vec<(&'static str, Vec<u8>)> {
    let f = frames();
    let header = |from: &str, to: &str| HEADER.replace(from, to);
    let frame = |i: usize, from: &str, to: &str| {
        let mut v: Vec<String> = f.iter().map(|s| s.to_string()).collect();
        v[i] = v[i].replace(from, to);
        let refs: Vec<&str> = v.iter().map(String::as_str).collect();
        stream(HEADER, &refs)
    };
    vec![
        ("valid.jsonl", stream(HEADER, &f)),
        (
            "mask_2p32.jsonl",
            stream(&header("\"mask_size\":16", "\"mask_size\":65536"), &f),
        ),
        (
            "image_2p32.jsonl",
            stream(&header("[40,30]", "[4294967295,4294967295]"), &f),
        ),
        (
            "feature_dim_huge.jsonl",
            stream(
                &header("\"feature_dim\":2", "\"feature_dim\":4611686018427387904"),
                &f,
            ),
        ),
        (
            "model_size_huge.jsonl",
            stream(
                &header("\"model_size\":32", "\"model_size\":18446744073709551615"),
                &f,
            ),
        ),
        (
            "rle_overflow.jsonl",
            frame(1, "[70,5,11,5,165]", "[70,18446744073709551615,2]"),
        ),
        (
            "box_last_before_first.jsonl",
            frame(2, "[12,10,21,17]", "[21,10,12,17]"),
        ),
        (
            "frame_box_outside.jsonl",
            frame(2, "[15,9,26,16]", "[15,9,26,4000000000]"),
        ),
        (
            "hires_overflow.jsonl",
            frame(2, "[1024]", "[18446744073709551615,1025]"),
        ),
    ]
}

fn replay_all(bytes: &[u8]) -> Result<usize, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| e.to_string())?;
    let (header, frames) = parse_stream(text).map_err(|e| e.to_string())?;
    for preset in ["samosa", "samosa_a", "samosa_b", "samurai", "sam2.1"] {
        let method = MethodConfig::preset(preset).unwrap();
        let mut r = Replay::new(&method, &header, Some(frames.len())).map_err(|e| e.to_string())?;
        for f in &frames {
            r.frame(f).map_err(|e| e.to_string())?;
        }
    }
    Ok(frames.len())
}

#[test]
fn hostile_streams_are_errors_that_name_the_line_or_frame() {
    for (name, bytes) in crafted() {
        let outcome = replay_all(&bytes);
        let expect = match name {
            "valid.jsonl" => {
                assert_eq!(outcome, Ok(4), "{name}");
                continue;
            }
            "mask_2p32.jsonl" => "line 1: mask_size 65536 is beyond 32",
            "image_2p32.jsonl" => "line 1: image_size 4294967295x4294967295 is beyond",
            "feature_dim_huge.jsonl" => "line 1: feature_dim 4611686018427387904 is beyond 1024",
            "model_size_huge.jsonl" => "line 1: model_size 18446744073709551615 is beyond 4096",
            "rle_overflow.jsonl" => "frame 1: mask run lengths do not add up to 256",
            "box_last_before_first.jsonl" => "frame 2: boxes[0] = [21, 10, 12, 17] is not",
            "frame_box_outside.jsonl" => "frame 2: frame_boxes[0] = [15, 9, 26, 4000000000]",
            "hires_overflow.jsonl" => "frame 2: hires run lengths do not add up to 1024",
            other => panic!("{other}"),
        };
        let err = outcome.expect_err(name);
        assert!(err.contains(expect), "{name}: {err}");
    }
}

#[test]
fn fuzz_streams() {
    let crafted = crafted();
    let seeds: Vec<Vec<u8>> = sync_corpus("streams", &crafted)
        .into_iter()
        .map(|(_, b)| b)
        .collect();
    let tokens = [
        "4294967296",
        "18446744073709551615",
        "65536",
        "-1",
        "1e300",
        "null",
        "[]",
        "{}",
        "\"rle\"",
        "\"rect\"",
    ];
    let report = Fuzzer::new("streams", 20_000)
        .with_time_budget(Duration::from_secs(10))
        .run_with(
            &seeds,
            |rng, input| mutate_text(rng, &String::from_utf8_lossy(input), &tokens),
            |input, _| replay_all(input).is_ok(),
        );
    assert_eq!(report.crashes, 0);
    assert!(report.accepted > 0, "{report:?}");
}
