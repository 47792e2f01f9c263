//! The files of a multi-object `samosa track` run (`samosa_cli::track::multi_outputs`)
//! from a real tracker: a micro SAM 2.1 (seeded weights), three
//! objects on real OTB Crossing frames, the third prompted on frame 2. The MOT
//! lines are well formed and carry each result; the per-object mask PNGs, the
//! palette PNGs and the COCO RLE annotations decode back to the very masks.

use samosa_cli::track::multi_outputs;

use candle_core::Device;
use multi_outputs::{palette_labels, ClipInfo, MultiSinks, OutLayout, OutputPaths};
use sam2::testing::micro_config;
use sam2::{FramePrompt, Sam2VideoModel};
use sam2_testkit::seeded_var_builder;
use samosa_geometry::BBox;
use samosa_tracker::{track_clip, FrameResult, MethodConfig, PromptSpec, Tracker, TrackerConfig};
use std::ops::ControlFlow;
use std::path::PathBuf;

const FRAMES: usize = 5;

fn frame(t: usize) -> image::RgbImage {
    let dir = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/sequences/otb/Crossing/img"
    ));
    samosa_frames::read_image(&dir.join(format!("{:04}.jpg", t + 1))).unwrap()
}

fn spec(frame: usize, object: u32, b: [f64; 4]) -> PromptSpec {
    PromptSpec {
        frame,
        object,
        prompt: FramePrompt::from_box(BBox::new(b[0], b[1], b[2], b[3])),
        mask_file: None,
        correct: false,
    }
}

#[test]
fn mot_lines_mask_pngs_palette_and_coco_rle_round_trip() {
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(11, &Device::Cpu)).unwrap();
    let config = TrackerConfig {
        num_frames: Some(FRAMES),
        ..TrackerConfig::default()
    };
    let method = MethodConfig::preset("sam2.1").unwrap();
    let mut tracker = Tracker::from_config(&model, config, &method).unwrap();
    let d = std::env::temp_dir().join(format!("samosa-multi-outputs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let paths = OutputPaths {
        out: d.join("tracks.txt"),
        masks: Some(d.join("masks")),
        palette: Some(d.join("palette")),
        coco: Some(d.join("coco.json")),
        overlay: Some(d.join("overlay")),
        overlay_fps: 25.0,
        decisions: Some(d.join("decisions.jsonl")),
    };
    let (w, h) = (360usize, 240usize);
    let info = ClipInfo {
        size: (w as u32, h as u32),
        frames: FRAMES,
        names: (1..=FRAMES).map(|i| format!("{i:04}.jpg")).collect(),
        objects: vec![1, 2, 3],
        layout: OutLayout::Table,
        source: "Crossing/img".into(),
    };
    let mut sinks = MultiSinks::create(&paths, info).unwrap();
    let prompts = [
        spec(0, 1, [205.0, 151.0, 17.0, 50.0]),
        spec(0, 2, [40.0, 120.0, 60.0, 90.0]),
        spec(2, 3, [280.0, 60.0, 50.0, 70.0]),
    ];
    let mut all: Vec<(usize, Vec<FrameResult>)> = Vec::new();
    track_clip(
        &mut tracker,
        FRAMES,
        &prompts,
        false,
        |i| -> anyhow::Result<_> { Ok(frame(i)) },
        |f, rs| {
            sinks.write(f, Some(&frame(f)), &rs)?;
            all.push((f, rs));
            Ok(ControlFlow::Continue(()))
        },
    )
    .unwrap();
    sinks.close(true).unwrap();
    assert_eq!(all.len(), FRAMES);

    // MOT lines: frame,object,x,y,w,h,score for every object on every frame
    let text = std::fs::read_to_string(&paths.out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3 * FRAMES);
    let mut k = 0;
    for (f, rs) in &all {
        assert_eq!(rs.len(), 3, "object 3 is tracked before its prompt too");
        for r in rs {
            let v: Vec<&str> = lines[k].split(',').collect();
            assert_eq!(v.len(), 7, "{}", lines[k]);
            assert_eq!(v[0].parse::<usize>().unwrap(), *f);
            assert_eq!(v[1].parse::<u32>().unwrap(), r.object);
            let b: Vec<f64> = v[2..6].iter().map(|x| x.parse().unwrap()).collect();
            let want = r.output_box.unwrap_or(BBox::ZERO);
            for (a, e) in b.iter().zip(want.xywh()) {
                assert!((a - e).abs() < 1e-4, "{}: {a} vs {e}", lines[k]);
            }
            let score: f32 = v[6].parse().unwrap();
            assert!((score - r.object_score_logit).abs() < 1e-4);
            k += 1;
        }
    }
    assert_eq!(
        std::fs::read_to_string(paths.decisions.as_ref().unwrap())
            .unwrap()
            .lines()
            .filter(|l| l.contains("\"object\""))
            .count(),
        3 * FRAMES
    );

    // per-object mask PNGs, palette PNGs
    let mut overlaps = 0;
    for (f, rs) in &all {
        for r in rs {
            let p = paths
                .masks
                .as_ref()
                .unwrap()
                .join(format!("{}/{f:05}.png", r.object));
            let png = image::open(&p).unwrap().into_luma8();
            let back: Vec<bool> = png.pixels().map(|p| p.0[0] > 127).collect();
            assert_eq!(back, r.mask.pixels, "{}", p.display());
        }
        let p = paths.palette.as_ref().unwrap().join(format!("{f:05}.png"));
        let (pw, ph, labels) = samosa_datasets::read_palette_png(&p).unwrap();
        assert_eq!((pw as usize, ph as usize), (w, h));
        assert_eq!(labels, palette_labels(rs, w, h).unwrap());
        for (i, &l) in labels.iter().enumerate() {
            let on: Vec<&FrameResult> = rs.iter().filter(|r| r.mask.pixels[i]).collect();
            if l == 0 {
                assert!(
                    on.is_empty(),
                    "frame {f} pixel {i}: background under a mask"
                );
            } else {
                assert!(
                    on.iter().any(|r| r.object == l as u32),
                    "frame {f} pixel {i}"
                );
                overlaps += usize::from(on.len() > 1);
            }
        }
    }
    assert!(
        overlaps > 0,
        "the masks of this clip overlap (the higher logit wins)"
    );
    assert_eq!(
        std::fs::read_dir(paths.overlay.as_ref().unwrap())
            .unwrap()
            .count(),
        FRAMES
    );

    // a COCO dataset: an image per frame (ids from 1), a category per object,
    // one RLE annotation per non-empty mask, decoding to it
    let coco: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(paths.coco.as_ref().unwrap()).unwrap())
            .unwrap();
    let images = coco["images"].as_array().unwrap();
    assert_eq!(images.len(), FRAMES);
    assert_eq!(images[0]["id"], 1);
    assert_eq!(images[4]["file_name"], "0005.jpg");
    assert_eq!(images[4]["width"], 360);
    let categories: Vec<u64> = coco["categories"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["id"].as_u64().unwrap())
        .collect();
    assert_eq!(categories, [1, 2, 3]);
    let entries = coco["annotations"].as_array().unwrap();
    let nonempty: Vec<&FrameResult> = all
        .iter()
        .flat_map(|(_, rs)| rs.iter())
        .filter(|r| r.mask.area() > 0)
        .collect();
    assert!(!nonempty.is_empty());
    assert_eq!(entries.len(), nonempty.len());
    for (e, r) in entries.iter().zip(&nonempty) {
        assert_eq!(e["object_id"].as_u64().unwrap() as u32, r.object);
        assert_eq!(e["segmentation"]["size"], serde_json::json!([h, w]));
        let counts = e["segmentation"]["counts"].as_str().unwrap();
        let mask = samosa_datasets::coco_rle_decode(counts, w, h, "coco.json").unwrap();
        assert_eq!(mask, r.mask.pixels);
        assert_eq!(e["area"].as_u64().unwrap() as usize, r.mask.area());
        assert_eq!(e["category_id"], e["object_id"]);
        assert_eq!(e["iscrowd"], 0);
        let p = e["score"].as_f64().unwrap();
        let want = 1.0 / (1.0 + (-(r.object_score_logit as f64)).exp());
        assert!((p - want).abs() < 1e-9 && (0.0..=1.0).contains(&p));
        let image_id = e["image_id"].as_u64().unwrap() as usize;
        assert_eq!(images[image_id - 1]["frame"], e["frame"]);
    }
    let ids: Vec<u64> = entries.iter().map(|e| e["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, (1..=entries.len() as u64).collect::<Vec<_>>());
    std::fs::remove_dir_all(&d).ok();
}
