//! Parity of `--method dam4sam` with the published DAM4SAM tracker
//! (github:jovanavidenovic/DAM4SAM, `dam4sam_tracker.py` on its `sam2` fork,
//! `sam21pp_hiera_t.yaml`, CPU) at the full sam2.1 hiera-tiny configuration:
//! 24 real frames of OTB Crossing and of OTB Couple (two people side by
//! side), each prompted with its first ground-truth box, seeded weights with
//! the constants `tools/fixtures_dam4sam.py` sets on both sides (object present,
//! IoU gate passable, candidates that differ), hole filling off.
//!
//! Per frame: the chosen low-res mask logits within 1e-3 relative max error, the
//! candidates' IoUs, the chosen candidate, presence, the object pointer, the
//! stored memory within one bf16 step (a frame admitted to the distractor
//! memory against its memory as the reference encodes it again from the
//! binarized mask), the box of the frame mask (IoU ≥ 0.99), whether the frame
//! entered the DRM, and exactly which frames' memories (in attention order,
//! with their temporal encodings) and pointers the frame attended to.

use candle_core::{DType, Device, Tensor};
use sam2::{FramePrompt, Sam2Config, Sam2VideoModel, Variant};
use sam2_testkit::{fixtures_dir, seeded_var_builder_with, test_data_dir, Fixture};
use samosa_geometry::BBox;
use samosa_tracker::{
    Dam4SamConfig, Dam4SamMemory, MemoryPolicy, Method, MethodConfig, Tracker, TrackerConfig,
};

const FRAMES: usize = 24;
const SEED: u64 = 2031;
const TOL: f64 = 1e-3;
const BF16_STEP: f64 = 1.0 / 256.0;
const CONSTANTS: &[(&str, f32)] = &[
    ("sam_mask_decoder.pred_obj_score_head.layers.2.bias", 3.0),
    ("sam_mask_decoder.iou_prediction_head.layers.2.bias", 2.0),
    (
        "sam_mask_decoder.output_hypernetworks_mlps.0.layers.2.bias",
        -0.1,
    ),
    (
        "sam_mask_decoder.output_hypernetworks_mlps.1.layers.2.bias",
        -0.1,
    ),
    (
        "sam_mask_decoder.output_hypernetworks_mlps.2.layers.2.bias",
        -0.1,
    ),
    (
        "sam_mask_decoder.output_hypernetworks_mlps.3.layers.2.bias",
        -0.1,
    ),
];

fn floats(t: &Tensor) -> Vec<f32> {
    t.to_dtype(DType::F32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

fn ints(fx: &Fixture, key: &str) -> Vec<i64> {
    fx.whole(key)
        .flatten_all()
        .unwrap()
        .to_vec1::<i64>()
        .unwrap()
}

#[test]
fn dam4sam_on_crossing_matches_the_published_tracker() {
    track_and_compare("crossing", "Crossing", BBox::new(205.0, 151.0, 17.0, 50.0));
}

#[test]
fn dam4sam_on_couple_matches_the_published_tracker() {
    track_and_compare("couple", "Couple", BBox::new(51.0, 47.0, 25.0, 62.0));
}

fn track_and_compare(name: &str, sequence: &str, prompt: BBox) {
    let fx = Fixture::load(fixtures_dir().join("dam4sam_otb24.safetensors"));
    let dev = Device::Cpu;
    let model = Sam2VideoModel::new(
        &Sam2Config::official(Variant::Tiny),
        seeded_var_builder_with(SEED, CONSTANTS, &dev),
    )
    .unwrap();
    let config = TrackerConfig {
        fill_hole_area: 0,
        ..TrackerConfig::default()
    };
    let method = MethodConfig::for_method(Method::Dam4Sam);
    let mut tracker = Tracker::from_config(&model, config, &method).unwrap();
    // the same rules, asked before each frame which memories it will read
    let probe = Dam4SamMemory::new(Dam4SamConfig::default(), 7, 16);
    let dir = test_data_dir().join(format!("sequences/otb/{sequence}/img"));
    let (mut admitted, mut worst) = (Vec::new(), 0f64);
    for t in 0..FRAMES {
        let p = format!("{name}.f{t}");
        let frame = samosa_frames::read_image(&dir.join(format!("{:04}.jpg", t + 1))).unwrap();
        let r = if t == 0 {
            tracker
                .init(&frame, &FramePrompt::from_box(prompt))
                .unwrap()
        } else {
            let sel = probe.select(t, tracker.bank());
            let frames: Vec<i64> = sel.memories.iter().map(|&(f, _)| f as i64).collect();
            assert_eq!(
                frames,
                ints(&fx, &format!("{p}.memories")),
                "frame {t}: memories"
            );
            let tpos: Vec<i64> = sel.memories.iter().map(|&(_, tp)| 6 - tp as i64).collect();
            assert_eq!(
                tpos,
                ints(&fx, &format!("{p}.tpos")),
                "frame {t}: temporal encodings"
            );
            let pointers: Vec<i64> = sel.pointers.iter().map(|&f| f as i64).collect();
            assert_eq!(
                pointers,
                ints(&fx, &format!("{p}.pointers")),
                "frame {t}: pointers"
            );
            let r = tracker.step(&frame).unwrap();
            assert_eq!(
                r.memories,
                frames.iter().map(|&f| f as usize).collect::<Vec<_>>(),
                "frame {t}: the tracker attended to what its policy selected"
            );
            r
        };
        let bank = tracker.bank();
        let in_drm = t > 0 && bank.is_conditioning(t);
        assert_eq!(
            in_drm,
            ints(&fx, &format!("{p}.admitted"))[0] == 1,
            "frame {t}: admission to the DRM"
        );
        if in_drm {
            admitted.push(t);
        }
        let rec = if t == 0 {
            bank.prompted().unwrap()
        } else {
            bank.get(t).unwrap()
        };
        let low = rec
            .output
            .low_res
            .unsqueeze(0)
            .unwrap()
            .unsqueeze(0)
            .unwrap();
        worst = worst.max(fx.assert_close(&format!("{p}.low_res"), &low, TOL).worst());
        // an admitted frame's memory is the one the reference encodes again when
        // it moves the frame into the DRM (not recorded for the last frame)
        let mem = rec.output.memory_features.to_dtype(DType::F32).unwrap();
        let mem_key = if in_drm {
            format!("{p}.drm_maskmem")
        } else {
            format!("{p}.maskmem")
        };
        if !(in_drm && t + 1 == FRAMES) {
            fx.assert_close(&mem_key, &mem, BF16_STEP);
        }
        let ref_iou = floats(&fx.whole(&format!("{p}.iou")));
        assert_eq!(
            r.candidate_iou.len(),
            ref_iou.len(),
            "frame {t}: candidates"
        );
        for (a, b) in r.candidate_iou.iter().zip(&ref_iou) {
            assert!(
                (a - b).abs() <= 1e-3 * b.abs().max(1e-2),
                "frame {t}: iou {a} vs {b}"
            );
        }
        let ref_obj = floats(&fx.whole(&format!("{p}.obj")))[0];
        assert_eq!(r.present, ref_obj > 0.0, "frame {t}: presence");
        assert!(
            (r.object_score_logit - ref_obj).abs() <= 1e-3 * ref_obj.abs().max(1.0),
            "frame {t}: object score {} vs {ref_obj}",
            r.object_score_logit
        );
        sam2_testkit::assert_whole_close(
            &format!("{p}.obj_ptr"),
            &rec.output.obj_ptr,
            &fx.whole(&format!("{p}.obj_ptr")),
            TOL,
        );
        let rb = floats(&fx.whole(&format!("{p}.box")));
        let ref_box = BBox::new(rb[0] as f64, rb[1] as f64, rb[2] as f64, rb[3] as f64);
        let ours = r.mask.bbox().unwrap_or_default();
        let iou = if ref_box.area() == 0.0 && ours.area() == 0.0 {
            1.0
        } else {
            ours.iou(&ref_box)
        };
        assert!(iou >= 0.99, "frame {t}: box {ours} vs {ref_box} IoU {iou}");
        println!(
            "{name} frame {t}: chosen {} iou {:?} box {ours}{}",
            r.chosen,
            r.candidate_iou,
            if in_drm { " -> DRM" } else { "" }
        );
    }
    let ref_drm: Vec<usize> = ints(&fx, &format!("{name}.drm"))
        .into_iter()
        .filter(|&f| f >= 0)
        .map(|f| f as usize)
        .collect();
    assert_eq!(admitted, ref_drm, "frames admitted to the DRM");
    println!("{name}: DRM {admitted:?}, worst mask-logit error {worst:.2e}");
}
