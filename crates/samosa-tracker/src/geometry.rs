//! The geometry of a frame's candidates: their boxes and 1024² masks from
//! the low-res logits, the published scripts' centre click, and the box a
//! result file gets.

use crate::config::BoxConvention;
use crate::config::{FirstFrameBox, OutputConfig};
use crate::error::Result;
use crate::policy::CandidateView;
use candle_core::Tensor;
use sam2::{resize_bilinear, FramePrompt, PointLabel, PromptPoint};
use samosa_geometry::{mask_to_box, BBox};

/// Boxes of each candidate's low-res mask `[1, M, 256, 256]` upsampled (bilinear) to
/// the `image_size`² model space, as SAMURAI and SAMOSA box their high-res masks
/// (pixel edges).
pub fn candidate_boxes(low_res: &Tensor, image_size: usize) -> Result<Vec<Option<BBox>>> {
    let (_, m, h, w) = low_res.dims4()?;
    let v = low_res.flatten_all()?.to_vec1::<f32>()?;
    Ok((0..m)
        .map(|i| hires_mask(&v[i * h * w..(i + 1) * h * w], w, h, image_size))
        .map(|(b, _)| b)
        .collect())
}

/// The pixel-edge box and the binarized `size²` mask of one low-res logit map.
fn hires_mask(low: &[f32], w: usize, h: usize, size: usize) -> (Option<BBox>, Vec<bool>) {
    if low.iter().all(|&x| x <= 0.0) {
        return (None, Vec::new());
    }
    let high = resize_bilinear(low, w, h, size, size);
    let mask: Vec<bool> = high.iter().map(|&x| x > 0.0).collect();
    (mask_to_box(&mask, size, size), mask)
}

/// What the policies read of the candidates' masks besides the masks: their
/// boxes in the model space and, when asked, their binarized model-space masks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CandidateGeometry {
    /// Each candidate's box in the configured convention (`None`: empty).
    pub boxes: Vec<Option<BBox>>,
    /// Each candidate's pixel-edge box (`None`: empty), for recordings.
    pub edge_boxes: Vec<Option<BBox>>,
    /// Each candidate's binarized `image_size²` mask (empty vector: empty mask).
    pub hires: Option<Vec<Vec<bool>>>,
}

/// [`CandidateGeometry`] of low-res logits `[1, M, h, w]`, upsampled to
/// `image_size²` as the published code does.
pub fn candidate_geometry(
    low_res: &Tensor,
    image_size: usize,
    convention: BoxConvention,
    want_hires: bool,
) -> candle_core::Result<CandidateGeometry> {
    let (_, m, h, w) = low_res.dims4()?;
    let v = low_res.flatten_all()?.to_vec1::<f32>()?;
    let mut g = CandidateGeometry::default();
    let mut hires = Vec::new();
    for i in 0..m {
        let (b, mask) = hires_mask(&v[i * h * w..(i + 1) * h * w], w, h, image_size);
        g.edge_boxes.push(b);
        g.boxes.push(b.and_then(|b| convention.convert(b)));
        if want_hires {
            hires.push(if mask.is_empty() {
                vec![false; image_size * image_size]
            } else {
                mask
            });
        }
    }
    g.hires = want_hires.then_some(hires);
    Ok(g)
}

pub(crate) fn view<'a>(
    frame_idx: usize,
    cand: &'a sam2::FrameCandidates,
    geometry: &'a CandidateGeometry,
) -> CandidateView<'a> {
    CandidateView {
        frame_idx,
        multimask: cand.multimask,
        iou: &cand.iou,
        boxes: &geometry.boxes,
        object_score_logit: cand.object_score_logit,
        masks: Some(&cand.low_res),
        conditioned_feature: Some(&cand.conditioned_feature),
        hires_masks: geometry.hires.as_deref(),
    }
}

/// A box prompt with the published scripts' centre click, `(⌊x + w/2⌋, ⌊y + h/2⌋)`,
/// added (a prompt with clicks, or without a box, is left alone).
pub fn with_center_click(prompt: &FramePrompt) -> FramePrompt {
    match prompt.bbox {
        Some(b) if prompt.points.is_empty() => FramePrompt {
            bbox: Some(b),
            points: vec![PromptPoint {
                x: (b.x + b.w / 2.0).floor(),
                y: (b.y + b.h / 2.0).floor(),
                label: PointLabel::Positive,
            }],
            mask: None,
        },
        _ => prompt.clone(),
    }
}

/// The box a result file gets: on an object's first prompted frame the given box
/// or the mask's, as configured; in the configured convention.
pub fn output_box(
    output: &OutputConfig,
    on_first_prompt: bool,
    mask_box: Option<BBox>,
    prompt_box: Option<BBox>,
) -> Option<BBox> {
    if on_first_prompt && output.first_frame_box == FirstFrameBox::Prompt {
        if let Some(p) = prompt_box {
            return Some(p);
        }
    }
    mask_box.and_then(|b| output.box_convention.convert(b))
}
