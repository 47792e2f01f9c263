//! The tracker's stored state stops growing once its window is full: after 200 frames
//! it holds no more than after 20 (micro SAM 2.1 with seeded weights, so it is fast).

use candle_core::Device;
use image::{Rgb, RgbImage};
use sam2::testing::micro_config;
use sam2::{FramePrompt, Sam2VideoModel};
use sam2_testkit::seeded_var_builder;
use samosa_geometry::BBox;
use samosa_tracker::{Tracker, TrackerConfig};

fn frame(i: u32) -> RgbImage {
    // a bright square moving right over a dark background
    RgbImage::from_fn(64, 48, |x, y| {
        let cx = 10 + (i % 40);
        if x >= cx && x < cx + 12 && (16..30).contains(&y) {
            Rgb([230, 200, 40])
        } else {
            Rgb([20, 30, 50])
        }
    })
}

#[test]
fn stored_state_is_bounded() {
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(7, &Device::Cpu)).unwrap();
    let mut tracker = Tracker::sam21(&model, TrackerConfig::default());
    tracker
        .init(
            &frame(0),
            &FramePrompt::from_box(BBox::new(10.0, 16.0, 12.0, 14.0)),
        )
        .unwrap();
    let mut at_20 = 0;
    for i in 1..200 {
        let r = tracker.step(&frame(i)).unwrap();
        assert_eq!(r.frame_idx, i as usize);
        assert_eq!(
            r.candidate_iou.len(),
            3,
            "tracked frames choose among 3 candidates"
        );
        if i == 20 {
            at_20 = tracker.bank().tensor_bytes();
        }
    }
    let at_200 = tracker.bank().tensor_bytes();
    println!("stored tensors: {at_20} bytes after 20 frames, {at_200} after 200");
    assert!(at_200 <= at_20, "{at_200} > {at_20}");
    assert_eq!(tracker.bank().len(), 16);
}

#[test]
fn each_objects_state_is_bounded() {
    // two objects, a third added on frame 30 and corrected on frame 60: every bank
    // stops growing at its window plus its conditioning frames
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(7, &Device::Cpu)).unwrap();
    let mut tracker = Tracker::sam21(&model, TrackerConfig::default());
    let b = |x: f64| FramePrompt::from_box(BBox::new(x, 16.0, 12.0, 14.0));
    tracker
        .init_objects(&frame(0), &[(1, b(10.0)), (2, b(40.0))])
        .unwrap();
    tracker.add_prompt(30, 3, b(20.0)).unwrap();
    tracker.add_prompt(60, 3, b(25.0)).unwrap();
    let mut at_100 = Vec::new();
    for i in 1..200 {
        let rs = tracker.step_all(&frame(i)).unwrap();
        assert_eq!(rs.len(), if i < 30 { 2 } else { 3 });
        if i == 100 {
            at_100 = (1..=3)
                .map(|o| tracker.bank_of(o).unwrap().tensor_bytes())
                .collect();
        }
    }
    for (k, o) in (1..=3u32).enumerate() {
        let bank = tracker.bank_of(o).unwrap();
        assert!(bank.tensor_bytes() <= at_100[k], "object {o}");
        let conditioning = if o == 3 { 2 } else { 1 };
        assert_eq!(bank.len(), 15 + conditioning, "object {o}");
    }
}

#[test]
fn frames_of_another_size_and_steps_before_init_are_errors() {
    let model = Sam2VideoModel::new(&micro_config(), seeded_var_builder(7, &Device::Cpu)).unwrap();
    let mut tracker = Tracker::sam21(&model, TrackerConfig::default());
    assert!(tracker
        .step(&frame(0))
        .unwrap_err()
        .to_string()
        .contains("before init"));
    let bad_box = FramePrompt::from_box(BBox::new(100.0, 100.0, 5.0, 5.0));
    assert!(tracker
        .init(&frame(0), &bad_box)
        .unwrap_err()
        .to_string()
        .contains("outside the 64x48 image"));
    tracker
        .init(
            &frame(0),
            &FramePrompt::from_box(BBox::new(10.0, 16.0, 12.0, 14.0)),
        )
        .unwrap();
    let err = tracker
        .step(&RgbImage::new(32, 32))
        .unwrap_err()
        .to_string();
    assert!(err.contains("32x32") && err.contains("64x48"), "{err}");
}
