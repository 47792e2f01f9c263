//! The methods' decisions on constructed candidate sets (no SAM weights): the
//! masks, boxes and features a frame would give, scripted.

use candle_core::{Device, Tensor};
use samosa_geometry::BBox;
use samosa_tracker::selection_scores;
use samosa_tracker::{mask_policy, memory_policy, samosa_mask};
use samosa_tracker::{CandidateView, MaskChoice, MaskPolicy, MemoryBank, MethodConfig, Sam21};

/// Model space 1024²; masks on a 64² grid (16 px per cell); features on 16²
/// (4 mask cells per feature cell).
const CELL: f64 = 16.0;

#[derive(Clone, Copy)]
struct Cand {
    /// Rectangle in grid cells: x0, y0, width, height.
    rect: (usize, usize, usize, usize),
    iou: f32,
}

fn cand(x: usize, y: usize, w: usize, h: usize, iou: f32) -> Cand {
    Cand {
        rect: (x, y, w, h),
        iou,
    }
}

/// One frame's candidates with an appearance map: `appearance(fx, fy)` is the
/// 3-channel feature of feature cell (fx, fy).
struct Frame {
    iou: Vec<f32>,
    boxes: Vec<Option<BBox>>,
    masks: Tensor,
    feature: Tensor,
}

fn frame(cands: &[Cand], appearance: &dyn Fn(usize, usize) -> [f32; 3]) -> Frame {
    let dev = Device::Cpu;
    let mut m = vec![-4f32; cands.len() * 64 * 64];
    for (k, c) in cands.iter().enumerate() {
        let (x0, y0, w, h) = c.rect;
        // clipped to the grid, as a mask would be
        for y in y0..(y0 + h).min(64) {
            for x in x0..(x0 + w).min(64) {
                m[k * 4096 + y * 64 + x] = 4.0;
            }
        }
    }
    let mut f = vec![0f32; 3 * 16 * 16];
    for fy in 0..16 {
        for fx in 0..16 {
            let a = appearance(fx, fy);
            for ch in 0..3 {
                f[ch * 256 + fy * 16 + fx] = a[ch];
            }
        }
    }
    Frame {
        iou: cands.iter().map(|c| c.iou).collect(),
        boxes: cands
            .iter()
            .map(|c| {
                let (x, y, w, h) = c.rect;
                Some(BBox::new(
                    x as f64 * CELL,
                    y as f64 * CELL,
                    w as f64 * CELL,
                    h as f64 * CELL,
                ))
            })
            .collect(),
        masks: Tensor::from_vec(m, (1, cands.len(), 64, 64), &dev).unwrap(),
        feature: Tensor::from_vec(f, (1, 3, 16, 16), &dev).unwrap(),
    }
}

impl Frame {
    fn view(&self, frame_idx: usize, multimask: bool) -> CandidateView<'_> {
        CandidateView {
            frame_idx,
            multimask,
            iou: &self.iou,
            boxes: &self.boxes,
            object_score_logit: 5.0,
            masks: Some(&self.masks),
            conditioned_feature: Some(&self.feature),
            hires_masks: None,
        }
    }
}

fn uniform(_: usize, _: usize) -> [f32; 3] {
    [1.0, 0.5, 0.2]
}

/// Target appearance in the upper half of the image, another one below.
fn two_objects(_: usize, fy: usize) -> [f32; 3] {
    if fy < 8 {
        [1.0, 0.2, 0.0]
    } else {
        [-0.1, 0.0, 1.0]
    }
}

fn preset(name: &str) -> MethodConfig {
    MethodConfig::preset(name).unwrap()
}

fn with(name: &str, sets: &[&str]) -> MethodConfig {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    MethodConfig::resolve(None, Some(name), None, &sets).unwrap()
}

/// The target (4×8 cells) moving right by 2 cells a frame along row 10; frame 0
/// is the prompt.
fn target(t: usize, iou: f32) -> Cand {
    cand(4 + 2 * t, 10, 4, 8, iou)
}

/// Prompt, then `n` frames where the target is the best candidate.
fn warm_up(policy: &mut dyn MaskPolicy, n: usize, appearance: &dyn Fn(usize, usize) -> [f32; 3]) {
    let bank = MemoryBank::new(15);
    let f0 = frame(&[target(0, 0.95)], appearance);
    policy.on_prompt(&f0.view(0, false), 0).unwrap();
    for t in 1..=n {
        let f = frame(
            &[
                target(t, 0.9),
                cand(40, 40, 4, 8, 0.5),
                cand(0, 0, 60, 60, 0.2),
            ],
            appearance,
        );
        let c = policy.choose(&f.view(t, true), &bank).unwrap();
        assert_eq!(c.index, 0, "warm-up frame {t}: {c:?}");
    }
}

fn choose(policy: &mut dyn MaskPolicy, t: usize, f: &Frame) -> MaskChoice {
    policy
        .choose(&f.view(t, true), &MemoryBank::new(15))
        .unwrap()
}

#[test]
fn a_distractor_off_the_trajectory_loses_under_samosa_and_wins_under_sam21() {
    // frame 8: a same-size distractor far below with the higher S_IoU (the
    // authors' MP of the published presets lags this fast target, 32 px a frame,
    // by a third of its width: IoU ≈ 0.5 with the target)
    let hard = frame(
        &[
            cand(20, 44, 4, 8, 0.92),
            target(8, 0.85),
            cand(0, 0, 60, 60, 0.3),
        ],
        &uniform,
    );
    for name in ["samosa", "samosa_a", "samosa_b"] {
        let mut samosa = mask_policy(&preset(name), false).unwrap();
        warm_up(samosa.as_mut(), 7, &uniform);
        let c = choose(samosa.as_mut(), 8, &hard);
        assert_eq!(c.index, 1, "{name}: {c:?}");
        let predicted = c.predicted_box.expect("the history is full");
        assert!(
            predicted.iou(&hard.boxes[1].unwrap()) > 0.45,
            "{name}: {predicted:?}"
        );
        assert!(c.motion_score.unwrap() > 0.45);
    }
    let mut sam21 = mask_policy(&preset("sam2.1"), false).unwrap();
    warm_up(sam21.as_mut(), 7, &uniform);
    assert_eq!(choose(sam21.as_mut(), 8, &hard).index, 0);
    // the motion term alone decides it: without it, the distractor wins
    let mut no_motion =
        mask_policy(&with("samosa", &["selection.use_motion=false"]), false).unwrap();
    warm_up(no_motion.as_mut(), 7, &uniform);
    assert_eq!(choose(no_motion.as_mut(), 8, &hard).index, 0);
}

#[test]
fn the_predictor_guides_only_once_its_history_is_full() {
    // the shipped LSTM reads 5 states: another context needs other weights
    let e = mask_policy(&with("samosa", &["mp.context_len=4"]), false)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("samosa_mp_lstm.safetensors") && e.contains("mp.context_len=5"),
        "{e}"
    );
    // the prompt plus 3 tracked frames fill a history of 4 at frame 3
    let cfg = with("samosa", &["mp.context_len=4", "mp.backend=kf"]);
    let mut p = mask_policy(&cfg, false).unwrap();
    warm_up(p.as_mut(), 2, &uniform);
    let f = frame(&[target(3, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    assert!(
        choose(p.as_mut(), 3, &f).predicted_box.is_none(),
        "3 boxes < 4"
    );
    let f = frame(&[target(4, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    assert!(choose(p.as_mut(), 4, &f).predicted_box.is_some());
    // a chosen S_IoU below 0.3 clears the history
    let low = frame(&[target(5, 0.2), cand(40, 40, 4, 8, 0.1)], &uniform);
    assert_eq!(choose(p.as_mut(), 5, &low).index, 0);
    let f = frame(&[target(6, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    assert!(choose(p.as_mut(), 6, &f).predicted_box.is_none(), "cleared");
}

/// A target turning downwards: 2 cells right a frame, falling faster and faster.
fn curved(t: usize, iou: f32) -> Cand {
    cand(4 + 2 * t, 4 + t * t / 4, 4, 8, iou)
}

#[test]
fn the_backend_switch_changes_the_prediction() {
    let predict = |backend: &str| {
        let mut p =
            mask_policy(&with("samosa", &[&format!("mp.backend={backend}")]), false).unwrap();
        let bank = MemoryBank::new(15);
        let f0 = frame(&[curved(0, 0.95)], &uniform);
        p.on_prompt(&f0.view(0, false), 0).unwrap();
        for t in 1..=7 {
            let f = frame(&[curved(t, 0.9), cand(40, 50, 4, 8, 0.5)], &uniform);
            assert_eq!(p.choose(&f.view(t, true), &bank).unwrap().index, 0);
        }
        let f = frame(&[curved(8, 0.9), cand(40, 50, 4, 8, 0.5)], &uniform);
        choose(p.as_mut(), 8, &f).predicted_box.unwrap()
    };
    let truth = frame(&[curved(8, 0.9)], &uniform).boxes[0].unwrap();
    let backends = ["lstm", "mlp", "kf", "ekf", "cv"];
    let predictions: Vec<BBox> = backends.iter().map(|b| predict(b)).collect();
    for (i, (name, b)) in backends.iter().zip(&predictions).enumerate() {
        assert!(b.iou(&truth) > 0.3, "{name} {b:?} vs {truth:?}");
        for (other, c) in backends.iter().zip(&predictions).skip(i + 1) {
            assert_ne!(b, c, "{name} and {other} are different predictors");
        }
    }
    // constant velocity continues the last step exactly: frames 6 → 7 moved (2, 3) cells
    assert_eq!(
        predictions[4],
        BBox::new(20.0 * CELL, (16.0 + 3.0) * CELL, 4.0 * CELL, 8.0 * CELL)
    );
}

#[test]
fn edrm_flags_a_feature_collapse_and_recovers_when_the_target_is_back() {
    let mut p = samosa_mask(&preset("samosa")).unwrap();
    warm_up(&mut p, 7, &two_objects);
    // frame 8: the target vanishes from its track (occluded); a lookalike in the
    // lower half, where the appearance differs, sits on the predicted track...
    // MP picks it by motion, EDRM sees the cosine collapse
    let on_track_other = cand(20, 10, 4, 8, 0.75);
    let lower = |t: usize| cand(4 + 2 * t, 34, 4, 8, 0.8);
    let f8 = frame(
        &[lower(8), on_track_other, cand(50, 2, 4, 4, 0.2)],
        &|fx, fy| {
            if fy < 8 && fx < 4 {
                [1.0, 0.2, 0.0]
            } else {
                [-0.1, 0.0, 1.0]
            }
        },
    );
    let c = p.choose(&f8.view(8, true), &MemoryBank::new(15)).unwrap();
    assert_eq!(c.index, 1, "MP's motion-guided choice: {c:?}");
    assert!(c.error_flagged && !c.recovered);
    assert_eq!(p.edrm().unwrap().mode(), edrm::Mode::Recovery);
    // frame 9: still no match; MP's choice stands
    let f9 = frame(
        &[cand(22, 34, 4, 8, 0.9), cand(50, 40, 4, 8, 0.5)],
        &two_objects,
    );
    let c = p.choose(&f9.view(9, true), &MemoryBank::new(15)).unwrap();
    assert!(!c.recovered && !c.error_flagged);
    // frame 10: the target is back in the upper half as candidate 2: EDRM overrides
    let f10 = frame(
        &[
            cand(24, 36, 4, 8, 0.9),
            cand(50, 40, 4, 8, 0.5),
            cand(30, 10, 4, 8, 0.4),
        ],
        &two_objects,
    );
    let c = p.choose(&f10.view(10, true), &MemoryBank::new(15)).unwrap();
    assert_eq!((c.index, c.recovered), (2, true), "{c:?}");
    assert_eq!(p.edrm().unwrap().mode(), edrm::Mode::Detection);

    // without EDRM the same frames never flag and MP's choice stands
    let mut off = samosa_mask(&with("samosa", &["modules.edrm=false"])).unwrap();
    warm_up(&mut off, 7, &two_objects);
    let c = off.choose(&f8.view(8, true), &MemoryBank::new(15)).unwrap();
    assert_eq!((c.index, c.error_flagged), (1, false));
    let c = off
        .choose(&f10.view(10, true), &MemoryBank::new(15))
        .unwrap();
    assert!(!c.recovered && c.index != 2);
}

#[test]
fn edrm_flags_an_area_jump() {
    // MP off so that the highest S_IoU, a blob 16× the target's area, is chosen
    let mut p = samosa_mask(&with("samosa", &["modules.mp=false"])).unwrap();
    warm_up(&mut p, 3, &uniform);
    let f = frame(&[cand(8, 8, 16, 32, 0.97), target(4, 0.9)], &uniform);
    let c = p.choose(&f.view(4, true), &MemoryBank::new(15)).unwrap();
    assert_eq!(c.index, 0);
    assert!(c.error_flagged, "S_a = 1/16 < 0.15");
    // with the geometric cue off, the semantic cue alone accepts it (same appearance)
    let mut semantic = samosa_mask(&with(
        "samosa",
        &["modules.mp=false", "edrm.use_geometry=false"],
    ))
    .unwrap();
    warm_up(&mut semantic, 3, &uniform);
    assert!(
        !semantic
            .choose(&f.view(4, true), &MemoryBank::new(15))
            .unwrap()
            .error_flagged
    );
}

#[test]
fn mp_module_off_chooses_by_iou_but_still_scores_motion_for_tamb() {
    let hard = frame(&[cand(20, 44, 4, 8, 0.95), target(8, 0.85)], &uniform);
    let mut p = mask_policy(
        &with("samosa", &["modules.mp=false", "modules.edrm=false"]),
        false,
    )
    .unwrap();
    warm_up(p.as_mut(), 7, &uniform);
    let c = choose(p.as_mut(), 8, &hard);
    assert_eq!(c.index, 0);
    assert_eq!(
        c.motion_score,
        Some(0.0),
        "TAMB's motion cue: the distractor is off the track"
    );
    // and without TAMB's motion cue there is no predictor at all
    let mut none = mask_policy(
        &with(
            "samosa",
            &[
                "modules.mp=false",
                "modules.edrm=false",
                "tamb.use_motion=false",
            ],
        ),
        false,
    )
    .unwrap();
    warm_up(none.as_mut(), 7, &uniform);
    assert_eq!(choose(none.as_mut(), 8, &hard).motion_score, None);
}

#[test]
fn selection_cue_switches_remove_exactly_their_term() {
    let predicted = BBox::new(100.0, 100.0, 40.0, 80.0);
    let iou = [0.9f32, 0.6, 0.3];
    let boxes = [
        Some(BBox::new(300.0, 100.0, 40.0, 80.0)),
        Some(BBox::new(110.0, 100.0, 50.0, 70.0)),
        None,
    ];
    let all = selection_scores(&preset("samosa").selection, &predicted, &iou, &boxes);
    for (i, b) in boxes.iter().enumerate() {
        let (ar, area, m) = b.map_or((0.0, 0.0, 0.0), |b| {
            let ar = (b.w / b.h).min(predicted.w / predicted.h)
                / (b.w / b.h).max(predicted.w / predicted.h);
            let area = (b.w * b.h).min(predicted.w * predicted.h)
                / (b.w * b.h).max(predicted.w * predicted.h);
            (ar, area, predicted.iou(&b))
        });
        let expect = 0.85 * iou[i] as f64 + 0.15 * ar + 0.10 * area + 0.15 * m;
        // computed in float32, as the published code weighs its tensors
        assert!((all[i] - expect).abs() < 1e-6, "candidate {i}");
        for (set, term) in [
            ("selection.use_iou=false", 0.85 * iou[i] as f64),
            ("selection.use_geometry=false", 0.15 * ar + 0.10 * area),
            ("selection.use_motion=false", 0.15 * m),
        ] {
            let s = selection_scores(&with("samosa", &[set]).selection, &predicted, &iou, &boxes);
            assert!((all[i] - s[i] - term).abs() < 1e-6, "{set}, candidate {i}");
        }
    }
}

#[test]
fn samurai_weighs_the_kalman_box_after_15_stable_frames_and_resets_on_an_unstable_one() {
    let mut p = mask_policy(&preset("samurai"), false).unwrap();
    let bank = MemoryBank::new(15);
    let f0 = frame(&[target(0, 0.95)], &uniform);
    p.on_prompt(&f0.view(0, false), 0).unwrap();
    let step = |p: &mut dyn MaskPolicy, t: usize, cands: &[Cand]| {
        p.choose(&frame(cands, &uniform).view(t, true), &bank)
            .unwrap()
    };
    // frames 1..=15: the filter is fed (15 stable frames), not used
    for t in 1..=15 {
        let c = step(p.as_mut(), t, &[target(t, 0.9), cand(40, 40, 4, 8, 0.5)]);
        assert!(c.predicted_box.is_none(), "frame {t}");
    }
    // frame 16: weighted; a distractor with the higher S_IoU loses to the target
    // (0.25·KF IoU + 0.75·S_IoU)
    let c = step(p.as_mut(), 16, &[cand(20, 44, 4, 8, 0.9), target(16, 0.8)]);
    assert_eq!(c.index, 1, "{c:?}");
    assert!(c.predicted_box.is_some() && c.motion_score.unwrap() > 0.5);
    // frame 17: the chosen S_IoU is below 0.3: the count resets
    let c = step(p.as_mut(), 17, &[target(17, 0.25), cand(40, 40, 4, 8, 0.1)]);
    assert!(c.predicted_box.is_some());
    // the next 15 frames restart the filter and do not use it; exactly 0.3 is not stable
    let c = step(p.as_mut(), 18, &[target(18, 0.9), cand(40, 40, 4, 8, 0.5)]);
    assert!(c.predicted_box.is_none());
    let c = step(p.as_mut(), 19, &[target(19, 0.3), cand(40, 40, 4, 8, 0.1)]);
    assert!(c.predicted_box.is_none());
    // ... which reset the count again: 15 more stable frames are needed
    for t in 20..=34 {
        let c = step(p.as_mut(), t, &[target(t, 0.9), cand(40, 40, 4, 8, 0.5)]);
        assert!(c.predicted_box.is_none(), "frame {t}");
    }
    let c = step(p.as_mut(), 35, &[target(35, 0.9), cand(40, 40, 4, 8, 0.5)]);
    assert!(c.predicted_box.is_some());
    // SAMURAI's weight: 0.25, 0.15 for the large model
    let toml = preset("samurai").to_toml();
    assert!(!toml.contains("kf_score_weight"), "resolved per model");
}

#[test]
fn a_new_video_starts_from_nothing() {
    let mut p = samosa_mask(&preset("samosa")).unwrap();
    warm_up(&mut p, 7, &uniform);
    let f = frame(&[target(8, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    assert!(p
        .choose(&f.view(8, true), &MemoryBank::new(15))
        .unwrap()
        .predicted_box
        .is_some());
    // the next video's prompt: no motion history, an empty prototype
    let f0 = frame(&[cand(30, 30, 6, 6, 0.9)], &uniform);
    p.on_prompt(&f0.view(0, false), 0).unwrap();
    assert!(p.edrm().unwrap().prototype().is_none());
    let f1 = frame(&[cand(31, 30, 6, 6, 0.9), cand(0, 0, 8, 8, 0.5)], &uniform);
    let c = p.choose(&f1.view(1, true), &MemoryBank::new(15)).unwrap();
    assert!(c.predicted_box.is_none() && !c.error_flagged);
}

#[test]
fn prompted_frames_and_single_mask_frames_keep_the_only_mask() {
    for name in ["sam2.1", "samurai", "samosa"] {
        let mut p = mask_policy(&preset(name), false).unwrap();
        let f = frame(&[target(1, 0.2)], &uniform);
        assert_eq!(
            p.choose(&f.view(1, false), &MemoryBank::new(15))
                .unwrap()
                .index,
            0,
            "{name}"
        );
    }
}

#[test]
fn tamb_module_switch_changes_the_memories() {
    let sam21 = Sam21::new(7, 16, None);
    let on = memory_policy(&preset("samosa"), sam21.clone());
    let off = memory_policy(&with("samosa", &["modules.tamb=false"]), sam21.clone());
    assert_eq!(on.archive_len(), 30);
    assert_eq!(off.archive_len(), 0);
    assert_eq!(memory_policy(&preset("samurai"), sam21).archive_len(), 15);
}

#[test]
fn config_files_overrides_and_errors() {
    let dir = std::env::temp_dir().join(format!("samosa-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("ablation.toml");
    std::fs::write(
        &file,
        "preset = \"samosa_b\"\n[modules]\ntamb = false\n[edrm]\ntau_s = 0.8\n",
    )
    .unwrap();
    let c = MethodConfig::resolve(
        None,
        None,
        Some(&file),
        &["edrm.tau_s=0.7".into(), "mp.backend=kf".into()],
    )
    .unwrap();
    assert_eq!(c.preset, "samosa_b");
    assert!(!c.modules.tamb && c.modules.mp);
    assert_eq!(c.edrm.tau_s, 0.7, "--set wins over the file");
    assert_eq!(c.edrm.sigma_mask_iou, 0.05, "the preset's value stays");
    // the echoed configuration reads back to the same
    let echo = dir.join("echo.toml");
    c.write_toml(&echo).unwrap();
    assert_eq!(
        MethodConfig::resolve(None, None, Some(&echo), &[]).unwrap(),
        c
    );
    // errors name the source and the key
    std::fs::write(&file, "[edrm]\nsigma_z = 1\n").unwrap();
    let e = MethodConfig::resolve(None, Some("samosa"), Some(&file), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("ablation.toml") && e.contains("sigma_z"), "{e}");
    let e = MethodConfig::resolve(None, Some("samosa"), None, &["tamb.mu_iou".into()])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--set tamb.mu_iou") && e.contains("key=value"),
        "{e}"
    );
    let e = MethodConfig::resolve(None, Some("samosa"), None, &["modules.edrm=maybe".into()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("modules.edrm") && e.contains("boolean"), "{e}");
    let e = MethodConfig::resolve(None, Some("samosa_c"), None, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("samosa_c") && e.contains("samosa_b"), "{e}");
    let e = MethodConfig::resolve(
        Some(samosa_tracker::Method::Sam21),
        Some("samurai"),
        None,
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("does not match"), "{e}");
    let e = MethodConfig::resolve(None, None, Some(&dir.join("missing.toml")), &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.toml"), "{e}");
    // motion-predictor weights that are missing or not weights
    let e = mask_policy(
        &with("samosa", &["mp.weights=/nowhere/mp.safetensors"]),
        false,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("/nowhere/mp.safetensors"), "{e}");
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not weights").unwrap();
    let e = mask_policy(
        &with("samosa", &[&format!("mp.weights={}", junk.display())]),
        false,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("junk.safetensors") && e.contains("not a valid weights file"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn presets_differ_where_the_published_code_differs_from_the_paper() {
    let paper = preset("samosa");
    let a = preset("samosa_a");
    let b = preset("samosa_b");
    assert_eq!(paper.edrm.detection, edrm::Detection::Prototype);
    assert_eq!(
        (paper.edrm.tau_ar, paper.edrm.tau_a, paper.edrm.tau_s),
        (0.4, 0.4, 0.6)
    );
    assert_eq!((a.edrm.tau_ar, a.edrm.tau_a, a.edrm.tau_s), (0.1, 0.1, 0.4));
    assert_eq!(a.edrm.recovery_pick, edrm::RecoveryPick::First);
    assert_eq!(a.edrm.sigma_mask_iou, 0.0);
    assert_eq!(b.edrm.sigma_mask_iou, 0.05);
    assert_eq!(b.edrm.recovery_pick, edrm::RecoveryPick::BestScore);
    assert_eq!(paper.edrm.recovery_pick, edrm::RecoveryPick::Best);
    assert!(a.edrm.clear_on_recovery && b.edrm.clear_on_recovery && !paper.edrm.clear_on_recovery);
    assert_eq!(
        (a.tamb.first_lag, a.tamb.min_frame, a.tamb.candidates),
        (1, 2, 29)
    );
    assert_eq!(
        (
            paper.tamb.first_lag,
            paper.tamb.min_frame,
            paper.tamb.candidates
        ),
        (2, 1, 30)
    );
    for c in [&paper, &a, &b, &preset("samurai")] {
        assert_eq!(c.min_obj_score_logits, -1.0);
    }
    assert_eq!(preset("sam2.1").min_obj_score_logits, 0.0);
}

// ---- the published presets against the paper's rules (issue 13) ----

/// A frame whose candidates are all empty masks (an occlusion).
fn empty_frame(iou: &[f32]) -> Frame {
    let dev = Device::Cpu;
    let n = iou.len();
    Frame {
        iou: iou.to_vec(),
        boxes: vec![None; n],
        masks: Tensor::from_vec(vec![-4f32; n * 64 * 64], (1, n, 64, 64), &dev).unwrap(),
        feature: Tensor::from_vec(vec![0.5f32; 3 * 16 * 16], (1, 3, 16, 16), &dev).unwrap(),
    }
}

/// `cands` with their boxes replaced by `boxes` (masks and features kept).
fn with_boxes(mut f: Frame, boxes: &[BBox]) -> Frame {
    f.boxes = boxes.iter().copied().map(Some).collect();
    f
}

#[test]
fn published_presets_take_the_published_keys_and_the_paper_keeps_its_own() {
    use samosa_tracker::{BoxConvention, FirstFrameBox, HistoryRule, MotionBackend};
    let paper = preset("samosa");
    for name in ["samosa_a", "samosa_b"] {
        let c = preset(name);
        assert!(c.prompt.center_click, "{name}: difference 1");
        assert_eq!(c.mp.backend, MotionBackend::AuthorsLstm, "{name}: 2");
        assert_eq!(
            c.edrm.detection,
            edrm::Detection::SecondDifference,
            "{name}: 3"
        );
        assert!(!c.tamb.keep_previous, "{name}: 4");
        assert!(!c.edrm.recover_without_prediction, "{name}: 5");
        assert_eq!(c.edrm.pooling, edrm::Pooling::Bilinear, "{name}: 6");
        assert_eq!(c.mp.history, HistoryRule::Published, "{name}: 7");
        assert_eq!(
            c.output.box_convention,
            BoxConvention::LastPixel,
            "{name}: 9"
        );
        assert_eq!(c.output.first_frame_box, FirstFrameBox::Mask, "{name}: 9");
        assert_eq!(c.candidates.box_convention, BoxConvention::LastPixel);
        assert!(c.edrm.include_prompted_frame && c.edrm.recovery_at_threshold);
    }
    assert!(!paper.prompt.center_click);
    assert_eq!(paper.mp.backend, MotionBackend::Lstm);
    assert!(paper.tamb.keep_previous);
    assert!(paper.edrm.recover_without_prediction);
    assert_eq!(paper.edrm.pooling, edrm::Pooling::Nearest);
    assert_eq!(paper.mp.history, HistoryRule::Paper);
    assert_eq!(paper.output.box_convention, BoxConvention::PixelEdges);
    assert_eq!(paper.output.first_frame_box, FirstFrameBox::Prompt);
    assert!(!paper.edrm.include_prompted_frame && !paper.edrm.recovery_at_threshold);
    let samurai = preset("samurai");
    assert!(
        !samurai.prompt.center_click,
        "SAMURAI's script prompts the box only"
    );
    assert_eq!(samurai.output.box_convention, BoxConvention::LastPixel);
    assert_eq!(samurai.output.first_frame_box, FirstFrameBox::Mask);
    // every key round-trips through the written configuration
    let dir = std::env::temp_dir().join(format!("samosa-presets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["samosa", "samosa_a", "samosa_b", "samurai"] {
        let c = preset(name);
        let file = dir.join(format!("{name}.toml"));
        c.write_toml(&file).unwrap();
        let back = MethodConfig::resolve(None, None, Some(&file), &[]).unwrap();
        assert_eq!(back, c, "{name}");
    }
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(
        with("samosa", &["output.box_convention=last_pixel"])
            .output
            .box_convention,
        BoxConvention::LastPixel
    );
}

#[test]
fn difference_1_the_published_prompt_adds_a_centre_click() {
    use sam2::{FramePrompt, PointLabel};
    use samosa_tracker::with_center_click;
    let p = with_center_click(&FramePrompt::from_box(BBox::new(10.0, 20.0, 31.0, 41.0)));
    assert_eq!(p.bbox, Some(BBox::new(10.0, 20.0, 31.0, 41.0)));
    assert_eq!(p.points.len(), 1);
    // ⌊10 + 15.5⌋, ⌊20 + 20.5⌋
    assert_eq!((p.points[0].x, p.points[0].y), (25.0, 40.0));
    assert_eq!(p.points[0].label, PointLabel::Positive);
    // a prompt that has clicks already is left alone
    assert_eq!(with_center_click(&p), p);
}

#[test]
fn difference_2_and_7_the_published_presets_run_the_authors_mp_from_the_first_tracked_frame() {
    // a static 50×50 box at (500, 500): the authors' LSTM predicts
    // [500.34, 500.78, 49.89, 49.73] from five copies (PyTorch on their mp.pth,
    // crates/samosa-mp/weights/samosa_mp_authors.pth)
    let still = BBox::new(500.0, 500.0, 50.0, 50.0);
    let other = BBox::new(100.0, 100.0, 40.0, 40.0);
    let f = |iou: f32| {
        with_boxes(
            frame(&[target(0, iou), cand(40, 40, 4, 8, 0.5)], &uniform),
            &[still, other],
        )
    };
    let run = |name: &str| {
        let mut p = mask_policy(&preset(name), false).unwrap();
        let bank = MemoryBank::new(15);
        p.on_prompt(&f(0.95).view(0, false), 0).unwrap();
        (1..=6)
            .map(|t| {
                p.choose(&f(0.9).view(t, true), &bank)
                    .unwrap()
                    .predicted_box
            })
            .collect::<Vec<_>>()
    };
    let published = run("samosa_a");
    // the prompted frame is not pushed: five tracked frames fill the history
    assert!(published[..5].iter().all(Option::is_none), "{published:?}");
    let b = published[5].unwrap();
    let expect = [500.34, 500.78, 49.89, 49.73];
    for (v, e) in b.xywh().iter().zip(expect) {
        assert!((v - e).abs() < 0.006, "{b:?} vs {expect:?}");
    }
    // the paper's preset: the prompted frame starts the history, our own LSTM
    let paper = run("samosa");
    assert!(paper[..4].iter().all(Option::is_none));
    let ours = paper[4].expect("prompt + 4 tracked frames");
    assert!(ours.iou(&still) > 0.8);
    assert_ne!(paper[5], published[5]);
}

#[test]
fn difference_7_the_published_history_pushes_into_an_empty_bank_whatever_the_iou() {
    use samosa_tracker::{build_predictor, HistoryRule, MotionBackend, MotionConfig, MotionGuide};
    let b = Some(BBox::new(10.0, 10.0, 20.0, 20.0));
    let guide = |rule| {
        let cfg = MotionConfig {
            backend: MotionBackend::Cv,
            history: rule,
            ..MotionConfig::default()
        };
        MotionGuide::new(build_predictor(&cfg).unwrap(), &cfg)
    };
    let mut p = guide(HistoryRule::Published);
    // an empty history takes the box at S_IoU 0.1, and an empty mask as 0,0,0,0
    p.observe(0.1, b);
    p.observe(0.9, None);
    p.observe(0.9, b);
    // filling: exactly 0.3 does not pass (> gate) and clears ...
    p.observe(0.3, b);
    assert!(!p.is_full());
    p.observe(0.2, b); // ... and the next box goes in whatever its S_IoU
    for _ in 0..4 {
        p.observe(0.9, b);
    }
    assert!(p.is_full());
    // full: exactly 0.3 passes (≥ gate), below it clears
    p.observe(0.3, b);
    assert!(p.is_full());
    p.observe(0.29, b);
    assert!(!p.is_full());
    // the paper's rule gates every push, the first included
    let mut q = guide(HistoryRule::Paper);
    q.observe(0.1, b);
    for _ in 0..4 {
        q.observe(0.9, b);
    }
    assert!(!q.is_full(), "the 0.1 box was not pushed");
    q.observe(0.9, None);
    q.observe(0.9, b);
    assert!(!q.is_full(), "an empty mask cleared the history");
}

#[test]
fn difference_3_an_empty_chosen_mask_is_no_error_under_the_published_presets() {
    for (name, flagged) in [("samosa_a", false), ("samosa_b", false), ("samosa", true)] {
        let mut p = samosa_mask(&preset(name)).unwrap();
        warm_up(&mut p, 7, &uniform);
        let c = p
            .choose(
                &empty_frame(&[0.6, 0.5, 0.4]).view(8, true),
                &MemoryBank::new(15),
            )
            .unwrap();
        assert_eq!(c.error_flagged, flagged, "{name}: {c:?}");
        let mode = p.edrm().unwrap().mode();
        assert_eq!(mode == edrm::Mode::Recovery, flagged, "{name}");
    }
}

#[test]
fn difference_5_the_published_presets_recover_only_with_a_full_motion_history() {
    // the target's appearance lives in the upper half of the image; frames 8
    // and 9 show only lower-half lookalikes (frame 8 flags the cosine collapse,
    // frame 9's low S_IoU clears the motion history), frame 10 the target again
    let lower = |t: usize| {
        frame(
            &[
                cand(4 + 2 * t, 34, 4, 8, 0.2),
                cand(50, 40, 4, 8, 0.15),
                cand(0, 40, 4, 4, 0.1),
            ],
            &two_objects,
        )
    };
    let back = |t: usize| {
        frame(
            &[
                target(t, 0.9),
                cand(40, 40, 4, 8, 0.5),
                cand(0, 40, 4, 4, 0.2),
            ],
            &two_objects,
        )
    };
    let run = |cfg: &MethodConfig| {
        let mut p = samosa_mask(cfg).unwrap();
        warm_up(&mut p, 7, &two_objects);
        let bank = MemoryBank::new(15);
        let mut lower8 = lower(8);
        lower8.iou = vec![0.9, 0.5, 0.2];
        let c8 = p.choose(&lower8.view(8, true), &bank).unwrap();
        assert!(c8.error_flagged, "{c8:?}");
        let c9 = p.choose(&lower(9).view(9, true), &bank).unwrap();
        assert!(!c9.recovered);
        let c10 = p.choose(&back(10).view(10, true), &bank).unwrap();
        (c10, p)
    };
    let (c, p) = run(&preset("samosa_a"));
    assert!(c.predicted_box.is_none() && !c.recovered, "{c:?}");
    assert_eq!(p.edrm().unwrap().mode(), edrm::Mode::Recovery);
    let (c, p) = run(&with("samosa_a", &["edrm.recover_without_prediction=true"]));
    assert!(c.predicted_box.is_none() && c.recovered, "{c:?}");
    assert_eq!(p.edrm().unwrap().mode(), edrm::Mode::Detection);
}

#[test]
fn difference_8_samurai_feeds_an_empty_chosen_mask_to_its_filter() {
    let mut p = mask_policy(&preset("samurai"), false).unwrap();
    let bank = MemoryBank::new(15);
    p.on_prompt(&frame(&[target(0, 0.95)], &uniform).view(0, false), 0)
        .unwrap();
    for t in 1..=15 {
        let f = if t == 8 {
            // an occluded frame whose (empty) best mask still has S_IoU 0.9
            empty_frame(&[0.9, 0.5])
        } else {
            frame(&[target(t, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform)
        };
        let c = p.choose(&f.view(t, true), &bank).unwrap();
        assert!(c.predicted_box.is_none(), "frame {t}");
    }
    // the empty frame counted as stable: the filter weighs in at frame 16
    let f = frame(&[target(16, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    assert!(p
        .choose(&f.view(16, true), &bank)
        .unwrap()
        .predicted_box
        .is_some());
}

#[test]
fn difference_9_output_boxes_in_the_configured_convention() {
    use samosa_tracker::{output_box, BoxConvention, FirstFrameBox, OutputConfig};
    let mask = Some(BBox::new(10.0, 20.0, 5.0, 7.0)); // pixels 10..=14 × 20..=26
    let given = Some(BBox::new(9.5, 19.5, 6.0, 8.0));
    let paper = OutputConfig::default();
    assert_eq!(output_box(&paper, true, mask, given), given);
    assert_eq!(output_box(&paper, false, mask, given), mask);
    let published = preset("samosa_a").output;
    assert_eq!(
        output_box(&published, true, mask, given),
        Some(BBox::new(10.0, 20.0, 4.0, 6.0))
    );
    assert_eq!(
        output_box(&published, false, mask, given),
        Some(BBox::new(10.0, 20.0, 4.0, 6.0))
    );
    // a one-pixel mask at the origin is the published "no target" box
    let dot = Some(BBox::new(0.0, 0.0, 1.0, 1.0));
    assert_eq!(output_box(&published, false, dot, given), None);
    assert_eq!(output_box(&published, false, None, given), None);
    assert_eq!(
        BoxConvention::LastPixel.convert(BBox::new(3.0, 0.0, 1.0, 1.0)),
        Some(BBox::new(3.0, 0.0, 0.0, 0.0))
    );
    let mixed = OutputConfig {
        box_convention: BoxConvention::PixelEdges,
        first_frame_box: FirstFrameBox::Mask,
    };
    assert_eq!(output_box(&mixed, true, mask, given), mask);
}

#[test]
fn a_feature_pooling_failure_is_an_error_not_a_missing_feature() {
    let mut p = samosa_mask(&preset("samosa")).unwrap();
    warm_up(&mut p, 3, &uniform);
    let mut f = frame(&[target(4, 0.9), cand(40, 40, 4, 8, 0.5)], &uniform);
    // a feature map of the wrong rank cannot be pooled
    f.feature = Tensor::zeros((3, 16, 16), candle_core::DType::F32, &Device::Cpu).unwrap();
    assert!(p.choose(&f.view(4, true), &MemoryBank::new(15)).is_err());
    // without EDRM nothing pools and the choice stands
    let mut off = samosa_mask(&with("samosa", &["modules.edrm=false"])).unwrap();
    warm_up(&mut off, 3, &uniform);
    assert_eq!(
        off.choose(&f.view(4, true), &MemoryBank::new(15))
            .unwrap()
            .index,
        0
    );
}

#[test]
fn samosa_is_the_default_and_the_echo_marks_what_the_method_does_not_read() {
    let c = MethodConfig::resolve(None, None, None, &[]).unwrap();
    assert_eq!(c.method, samosa_tracker::Method::Samosa);
    assert_eq!(c.preset, "samosa");
    // a section is marked exactly when the method skips it
    let marked = |c: &MethodConfig| -> Vec<String> {
        let toml = c.to_toml();
        let lines: Vec<&str> = toml.lines().collect();
        lines
            .windows(2)
            .filter(|w| w[0].starts_with("# not read by method"))
            .map(|w| w[1].trim_matches(['[', ']']).to_string())
            .collect()
    };
    assert_eq!(marked(&c), ["samurai", "dam4sam"]);
    assert_eq!(
        marked(&preset("sam2.1")),
        [
            "modules",
            "mp",
            "selection",
            "edrm",
            "tamb",
            "samurai",
            "dam4sam",
            "candidates"
        ]
    );
    assert_eq!(
        marked(&preset("samurai")),
        ["modules", "mp", "selection", "edrm", "tamb", "dam4sam"]
    );
    assert_eq!(
        marked(&preset("dam4sam")),
        [
            "modules",
            "mp",
            "selection",
            "edrm",
            "tamb",
            "samurai",
            "candidates"
        ]
    );
    assert_eq!(
        marked(&with("samosa", &["modules.edrm=false", "modules.mp=false"])),
        ["selection", "edrm", "samurai", "dam4sam"],
        "TAMB's motion cue still runs the predictor"
    );
    let c = with(
        "samosa",
        &[
            "modules.mp=false",
            "tamb.use_motion=false",
            "modules.tamb=false",
        ],
    );
    assert_eq!(
        marked(&c),
        ["mp", "selection", "tamb", "samurai", "dam4sam"]
    );
    // the marks are comments: the echo reads back to the same configuration
    let again = MethodConfig::resolve_text(None, None, Some(("echo", &c.to_toml())), &[]).unwrap();
    assert_eq!(again, c);
}
