//! Differential replay of the `dam4sam` memory rules against the published
//! code: `tools/dam4sam_replay.py` drove DAM4SAM's own `DAM4SAMTracker.track`
//! (admission to the distractor memory) and its fork's
//! `_prepare_memory_conditioned_features` (which memories, with which temporal
//! encodings, and which pointers a frame reads) with 20 constructed streams of
//! 300 frames (a drifting target changing size, absent frames, distractors in
//! the alternative candidates, IoUs around the gate), recorded in
//! `tests/fixtures/dam4sam_replay.zip`. Our [`Dam4SamMemory`], on our bounded
//! bank, must make every decision the same.

use candle_core::{DType, Device, Tensor};
use sam2::{FrameMask, FrameOutput};
use samosa_tracker::{
    argmax, Admission, Dam4SamConfig, Dam4SamMemory, FrameOutcome, FrameRecord, MemoryBank,
    MemoryPolicy,
};
use serde::Deserialize;
use std::io::Read;
use std::path::PathBuf;

#[derive(Deserialize)]
struct Fixture {
    size: usize,
    streams: Vec<Stream>,
}

#[derive(Deserialize)]
struct Stream {
    seed: u64,
    frames: Vec<Frame>,
    decisions: Vec<Decision>,
}

#[derive(Deserialize)]
struct Frame {
    /// Each candidate: rectangles `[x0, y0, x1, y1)` whose union it is.
    cands: Vec<Vec<[usize; 4]>>,
    iou: Vec<f64>,
}

#[derive(Deserialize)]
struct Decision {
    frame: usize,
    admitted: bool,
    memories: Vec<usize>,
    tpos: Vec<usize>,
    pointers: Vec<usize>,
}

fn load() -> Fixture {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/dam4sam_replay.zip");
    let mut zip = zip::ZipArchive::new(std::fs::File::open(&path).unwrap()).unwrap();
    let mut text = String::new();
    zip.by_name("dam4sam_replay.json")
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn raster(rects: &[[usize; 4]], size: usize) -> Vec<bool> {
    let mut m = vec![false; size * size];
    for &[x0, y0, x1, y1] in rects {
        for y in y0..y1 {
            m[y * size + x0..y * size + x1].fill(true);
        }
    }
    m
}

fn record(frame_idx: usize, mask_pixels: usize) -> FrameRecord {
    let z = |shape: &[usize]| Tensor::zeros(shape, DType::F32, &Device::Cpu).unwrap();
    FrameRecord {
        frame_idx,
        output: FrameOutput {
            low_res: z(&[1, 1]),
            obj_ptr: z(&[1, 4]),
            memory_features: z(&[1, 1, 1, 1]).to_dtype(DType::BF16).unwrap(),
            memory_pos_enc: z(&[1, 1, 1, 1]),
            object_score_logit: 1.0,
            iou: 0.9,
        },
        motion_score: None,
        mask_pixels,
    }
}

#[test]
fn dam4sam_memory_makes_the_published_decisions_on_constructed_streams() {
    let fx = load();
    let s = fx.size;
    let (mut frames, mut admissions, mut most_stored) = (0, 0, 0);
    let mut differing = Vec::new();
    for stream in &fx.streams {
        let mut policy = Dam4SamMemory::new(Dam4SamConfig::default(), 7, 16);
        let mut bank = MemoryBank::with_archive(policy.history_len(), policy.archive_len());
        let first = raster(&stream.frames[0].cands[0], s);
        bank.add_conditioning(record(0, first.iter().filter(|&&p| p).count()));
        for d in &stream.decisions {
            let t = d.frame;
            let sel = policy.select(t, &bank);
            let memories: Vec<usize> = sel.memories.iter().map(|&(f, _)| f).collect();
            let tpos: Vec<usize> = sel.memories.iter().map(|&(_, tp)| 6 - tp).collect();
            assert_eq!(sel.num_frames, Some(t + 1));
            let f = &stream.frames[t];
            let iou: Vec<f32> = f.iou.iter().map(|&v| v as f32).collect();
            let masks: Vec<Vec<bool>> = f.cands.iter().map(|c| raster(c, s)).collect();
            let logits: Vec<f32> = masks
                .iter()
                .flatten()
                .map(|&p| if p { 1.0 } else { -1.0 })
                .collect();
            let low_res = Tensor::from_vec(logits, (1, masks.len(), s, s), &Device::Cpu).unwrap();
            let chosen = argmax(&iou);
            let mask = FrameMask {
                width: s,
                height: s,
                pixels: masks[chosen].clone(),
            };
            let admission = policy
                .admit(&FrameOutcome {
                    frame_idx: t,
                    multimask: true,
                    iou: &iou,
                    chosen,
                    low_res: &low_res,
                    mask: &mask,
                })
                .unwrap();
            let admitted = admission == Admission::Conditioning;
            let mut bad = Vec::new();
            if memories != d.memories {
                bad.push(format!("memories {memories:?} vs {:?}", d.memories));
            }
            if tpos != d.tpos {
                bad.push(format!("temporal encodings {tpos:?} vs {:?}", d.tpos));
            }
            if sel.pointers != d.pointers {
                bad.push(format!("pointers {:?} vs {:?}", sel.pointers, d.pointers));
            }
            if admitted != d.admitted {
                bad.push(format!("admitted {admitted} vs {}", d.admitted));
            }
            if !bad.is_empty() {
                differing.push(format!(
                    "stream {} frame {t}: {}",
                    stream.seed,
                    bad.join("; ")
                ));
            }
            let r = record(t, mask.area());
            if admitted {
                bank.add_conditioning(r);
            } else {
                bank.push_keeping(r, |r| policy.keep(r));
            }
            policy.maintain(&mut bank);
            most_stored = most_stored.max(bank.len());
            frames += 1;
            admissions += usize::from(d.admitted);
        }
    }
    println!(
        "{} streams, {frames} frames, {admissions} admissions to the DRM, at most {most_stored} \
         frames stored: {} frames differ",
        fx.streams.len(),
        differing.len()
    );
    assert!(
        differing.is_empty(),
        "{}",
        differing[..differing.len().min(20)].join("\n")
    );
    assert!(admissions > 500, "the streams exercise the DRM");
    // 15 recent frames, the archive pruned to 7, 5 DRM frames and the prompted one
    assert!(most_stored <= 28, "the bank stays bounded: {most_stored}");
}
