//! Architectures used by the tests: the micro SAM 2.1 of `tools/fixtures_sam2.py`
//! (same structure as the official models, tiny widths, 256² input).

use crate::model::Sam2Config;
use hiera::{HieraConfig, ImageEncoderConfig, PositionEmbeddingSineConfig};
use sam2_decoder::MaskDecoderConfig;

/// `MICRO` in `tools/fixtures_sam2.py`.
pub fn micro_config() -> Sam2Config {
    let trunk = HieraConfig::new(8, 1, vec![1, 1, 2, 1], vec![4, 4, 4, 2], vec![3], [4, 4]);
    let mut image_encoder = ImageEncoderConfig::with_trunk(trunk);
    image_encoder.neck.d_model = 32;
    image_encoder.neck.position_encoding = PositionEmbeddingSineConfig::new(32);
    Sam2Config {
        variant: None,
        image_encoder,
        mask_decoder: MaskDecoderConfig {
            transformer_dim: 32,
            ..Default::default()
        },
        image_size: 256,
    }
}
