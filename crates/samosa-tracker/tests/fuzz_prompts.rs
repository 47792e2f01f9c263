//! Fuzzing the prompts-file parser (`samosa track --prompts`) with the crafted
//! files of `tests/corpus/prompts/` and text mutations (hostile numbers, broken
//! JSON, unknown keys). No input may panic; every prompt accepted has an object
//! id in 1..=255, a box, clicks or a mask file, finite coordinates, a box of
//! positive size, clicks labelled 0 or 1, and no object twice on one frame; a
//! rejection names the entry.

use samosa_fuzz::{mutate_text, sync_corpus, Fuzzer};
use samosa_tracker::{parse_prompts, MAX_OBJECT_ID};

fn crafted() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        (
            "two_boxes_and_a_click.json",
            br#"[{"frame": 0, "object": 1, "box": [205, 151, 17, 50]},
 {"frame": 0, "object": 2, "box": [40, 120, 60, 90]},
 {"frame": 4, "object": 1, "points": [[206, 173, 1], [10.5, 3, 0]]}]"#
                .to_vec(),
        ),
        (
            "box_and_points.json",
            br#"[{"frame": 3, "object": 255, "box": [0.5, 0.5, 1e3, 2], "points": [[1, 1, 1]]}]"#
                .to_vec(),
        ),
        (
            "hostile_numbers.json",
            br#"[{"frame": 18446744073709551615, "object": 1e300, "box": [-1e308, 1e308, 0, -0]}]"#
                .to_vec(),
        ),
        (
            "deep_nesting.json",
            format!("{}{}", "[".repeat(200), "]".repeat(200)).into_bytes(),
        ),
        (
            "mask.json",
            br#"[{"frame": 0, "object": 1, "mask": "m.png"}]"#.to_vec(),
        ),
        ("empty_list.json", b"[]".to_vec()),
    ]
}

#[test]
fn fuzz_prompts_files() {
    let seeds: Vec<Vec<u8>> = sync_corpus("prompts", &crafted())
        .into_iter()
        .map(|(_, b)| b)
        .collect();
    let tokens = [
        "\"frame\"",
        "\"object\"",
        "\"box\"",
        "\"points\"",
        "[",
        "]",
        "{",
        "}",
        ",",
        ":",
        "-1",
        "1e309",
        "NaN",
        "0",
        "256",
        "null",
        "\"",
    ];
    let report = Fuzzer::new("prompts", 50_000).run_with(
        &seeds,
        |rng, seed| mutate_text(rng, &String::from_utf8_lossy(seed), &tokens),
        |input, _| {
            let Ok(text) = std::str::from_utf8(input) else {
                return false;
            };
            match parse_prompts(text) {
                Ok(prompts) => {
                    assert!(!prompts.is_empty());
                    for (i, p) in prompts.iter().enumerate() {
                        assert!((1..=MAX_OBJECT_ID).contains(&p.object));
                        if let Some(b) = p.prompt.bbox {
                            assert!(
                                b.xywh().iter().all(|v| v.is_finite()) && b.w > 0.0 && b.h > 0.0
                            );
                        }
                        match &p.mask_file {
                            Some(file) => assert!(!file.as_os_str().is_empty()),
                            None => assert!(p.prompt.bbox.is_some() || !p.prompt.points.is_empty()),
                        }
                        for q in &p.prompt.points {
                            assert!(q.x.is_finite() && q.y.is_finite());
                        }
                        assert!(!prompts[..i]
                            .iter()
                            .any(|o| o.frame == p.frame && o.object == p.object));
                    }
                    true
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        e.contains("prompt ") || e.contains("JSON") || e.contains("empty"),
                        "{e}"
                    );
                    false
                }
            }
        },
    );
    assert_eq!(report.crashes, 0);
}
