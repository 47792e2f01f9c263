//! Parity of the SAM 2.1 image path with the reference at the full sam2.1 hiera-tiny
//! configuration, 1024² input (real Crossing frame, seeded weights, box prompt as the
//! video predictor gives it): image features, high-res features, the no-memory
//! feature, all four decoder outputs, IoU scores, object score, the chosen mask and
//! its frame-size box. Fixture: `tools/fixtures_sam2.py`.

mod common;

use candle_core::Device;
use sam2::{Sam2Config, Sam2ImageModel, Variant};
use sam2_testkit::{crossing_frame_u8, fixtures_dir, parity_input, seeded_var_builder, Fixture};

#[test]
fn tiny_first_frame_matches_reference() {
    let dev = Device::Cpu;
    let model = Sam2ImageModel::new(
        &Sam2Config::official(Variant::Tiny),
        seeded_var_builder(2024, &dev),
    )
    .unwrap();
    let fx = Fixture::load(fixtures_dir().join("sam2_tiny_frame0.safetensors"));
    let image = parity_input(&crossing_frame_u8(), 1024).unwrap();
    common::check_first_frame(&model, &image, &fx, 1e-3);
}

/// The same parity on candle's ops, the path CUDA and Metal take
/// (`sam2_nn::kernels::dispatch`): every hand-written CPU kernel of the image
/// path (Hiera's attention, pooling, GELU, layer norms, convolutions, the
/// decoder's attention and products) replaced by its candle-ops branch, run here on
/// CPU, to the same tolerance.
#[test]
fn tiny_first_frame_matches_reference_on_candle_ops() {
    use sam2_nn::kernels::{with_backend, Backend};
    let dev = Device::Cpu;
    with_backend(Backend::CandleOps, || {
        let model = Sam2ImageModel::new(
            &Sam2Config::official(Variant::Tiny),
            seeded_var_builder(2024, &dev),
        )
        .unwrap();
        let fx = Fixture::load(fixtures_dir().join("sam2_tiny_frame0.safetensors"));
        let image = parity_input(&crossing_frame_u8(), 1024).unwrap();
        common::check_first_frame(&model, &image, &fx, 1e-3);
    });
}
