//! SAM 2.1's memory rule on scripted banks, and the bank's bound.

use candle_core::{DType, Device, Tensor};
use sam2::FrameOutput;
use samosa_tracker::{FrameRecord, MemoryBank, MemoryPolicy, Sam21, TambMemory};
use tamb::TambConfig;

fn record(frame_idx: usize) -> FrameRecord {
    let z = |shape: &[usize]| Tensor::zeros(shape, DType::F32, &Device::Cpu).unwrap();
    FrameRecord {
        frame_idx,
        output: FrameOutput {
            low_res: z(&[4, 4]),
            obj_ptr: z(&[1, 8]),
            memory_features: z(&[1, 2, 2, 2]).to_dtype(DType::BF16).unwrap(),
            memory_pos_enc: z(&[1, 2, 2, 2]),
            object_score_logit: 1.0,
            iou: 0.9,
        },
        motion_score: None,
        mask_pixels: 1,
    }
}

fn bank_up_to(policy: &Sam21, last: usize) -> MemoryBank {
    let mut bank = MemoryBank::new(policy.history_len());
    bank.add_conditioning(record(0));
    for f in 1..=last {
        bank.push(record(f));
    }
    bank
}

#[test]
fn prompted_frame_plus_previous_six_memories_and_fifteen_pointers() {
    let p = Sam21::new(7, 16, None);
    assert_eq!(p.history_len(), 15);
    let bank = bank_up_to(&p, 29);
    let sel = p.select(30, &bank);
    // t_pos 1 is the oldest (6 frames back), 6 the previous frame
    assert_eq!(
        sel.memories,
        vec![(0, 0), (24, 1), (25, 2), (26, 3), (27, 4), (28, 5), (29, 6)]
    );
    let mut expected_ptrs = vec![0];
    expected_ptrs.extend((15..=29).rev());
    assert_eq!(
        sel.pointers, expected_ptrs,
        "prompted first, then nearest first"
    );
}

#[test]
fn early_frames_use_what_exists_and_never_the_prompt_twice() {
    let p = Sam21::new(7, 16, None);
    let bank = bank_up_to(&p, 0);
    let sel = p.select(1, &bank);
    assert_eq!(sel.memories, vec![(0, 0)]);
    assert_eq!(sel.pointers, vec![0]);
    let bank = bank_up_to(&p, 2);
    let sel = p.select(3, &bank);
    assert_eq!(sel.memories, vec![(0, 0), (1, 5), (2, 6)]);
    assert_eq!(sel.pointers, vec![0, 2, 1]);
}

#[test]
fn a_short_video_limits_the_pointers_as_the_reference_does() {
    // 12 frames: at most min(12, 16) = 12 pointers, i.e. 11 frames back
    let p = Sam21::new(7, 16, Some(12));
    let bank = bank_up_to(&p, 10);
    let sel = p.select(11, &bank);
    assert_eq!(sel.pointers.len(), 11, "{:?}", sel.pointers);
    assert_eq!(sel.pointers[0], 0);
}

#[test]
fn the_bank_keeps_only_the_window() {
    let p = Sam21::new(7, 16, None);
    let mut bank = MemoryBank::new(p.history_len());
    bank.add_conditioning(record(0));
    for f in 1..=20 {
        bank.push(record(f));
    }
    let after_20 = bank.tensor_bytes();
    for f in 21..=200 {
        bank.push(record(f));
    }
    assert_eq!(bank.tensor_bytes(), after_20);
    assert_eq!(bank.len(), 16);
    assert!(bank.get(0).is_some() && bank.get(186).is_some() && bank.get(185).is_none());
}

/// A record with scripted decoder scores and motion score.
fn scored(frame_idx: usize, iou: f32, motion: Option<f32>) -> FrameRecord {
    let mut r = record(frame_idx);
    r.output.iou = iou;
    r.output.object_score_logit = 5.0;
    r.motion_score = motion;
    r
}

#[test]
fn tamb_picks_the_best_gated_frames_from_window_and_archive() {
    let p = TambMemory::new(TambConfig::default(), Sam21::new(7, 16, None));
    let mut bank = MemoryBank::with_archive(p.history_len(), p.archive_len());
    bank.add_conditioning(record(0));
    for f in 1..=40 {
        let motion = match f {
            3 | 11 | 17 | 25 | 33 => Some(0.99),
            20 => Some(0.0), // fails the motion gate
            _ => Some(0.1),
        };
        let r = scored(f, 0.9, motion);
        bank.push_keeping(r, |r| p.keep(r));
    }
    // the walk from frame 39 collects 30 gated frames: 39..=21 and 19..=9; of those
    // (40 aside) the best are 11, 17, 25, 33, then 39 (ties go to the most recent)
    let sel = p.select(41, &bank);
    assert_eq!(
        sel.memories,
        vec![(0, 0), (11, 1), (17, 2), (25, 3), (33, 4), (39, 5), (40, 6)]
    );
    let mut expected_ptrs = vec![0];
    expected_ptrs.extend((26..=40).rev());
    assert_eq!(sel.pointers, expected_ptrs, "pointers as SAM 2.1");
    // frames older than the window stay only if they passed the gates, at most 30
    assert!(bank.get(11).is_some() && bank.get(20).is_none());
    assert_eq!(bank.len(), 1 + 15 + 24);
    for f in 41..=400 {
        bank.push_keeping(scored(f, 0.9, Some(0.5)), |r| p.keep(r));
    }
    assert_eq!(bank.len(), 1 + 15 + 30, "bounded");
}
