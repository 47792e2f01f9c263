//! Prompts in frame pixels, checked against the frame and turned into the model's
//! 1024² point prompts the way the reference video predictor does
//! (`add_new_points_or_box`: the box becomes two corner points with labels 2 and 3,
//! placed before the clicks; coordinates are divided by the frame size and
//! multiplied by 1024).

use crate::error::{Result, Sam2Error};
use candle_core::{Device, Tensor};
use sam2_decoder::{PointLabel, Prompts};
use samosa_geometry::BBox;

/// A click in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PromptPoint {
    /// Column in frame pixels.
    pub x: f64,
    /// Row in frame pixels.
    pub y: f64,
    /// Positive (object) or negative (background).
    pub label: PointLabel,
}

/// What the user gives on a frame: a box, clicks, or both; or a mask.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FramePrompt {
    /// A box in frame pixels.
    pub bbox: Option<BBox>,
    /// Clicks in frame pixels.
    pub points: Vec<PromptPoint>,
    /// A mask at frame size (the reference's `add_new_mask`: the mask itself is the
    /// frame's output); alone, without box or clicks.
    pub mask: Option<crate::postprocess::FrameMask>,
}

impl FramePrompt {
    /// A box prompt alone.
    pub fn from_box(b: BBox) -> Self {
        Self {
            bbox: Some(b),
            ..Self::default()
        }
    }

    /// A mask prompt alone.
    pub fn from_mask(mask: crate::postprocess::FrameMask) -> Self {
        Self {
            mask: Some(mask),
            ..Self::default()
        }
    }

    /// The mask as the model takes it, `[1, 1, image_size, image_size]` of 0/1: resized
    /// as `add_new_mask` does (bilinear with antialiasing, then `>= 0.5`); `None`
    /// without a mask.
    pub fn mask_input(&self, image_size: usize, device: &Device) -> Result<Option<Tensor>> {
        let Some(m) = &self.mask else {
            return Ok(None);
        };
        let src: Vec<f32> = m.pixels.iter().map(|&p| f32::from(u8::from(p))).collect();
        let up = if (m.width, m.height) == (image_size, image_size) {
            src
        } else {
            crate::postprocess::resize_bilinear_antialias(
                &src, m.width, m.height, image_size, image_size,
            )
            .into_iter()
            .map(|v| if v >= 0.5 { 1.0 } else { 0.0 })
            .collect()
        };
        Ok(Some(Tensor::from_vec(
            up,
            (1, 1, image_size, image_size),
            device,
        )?))
    }

    /// Number of prompt points as the reference counts them for the multimask rule
    /// (a box counts as two).
    pub fn num_points(&self) -> usize {
        self.points.len() + if self.bbox.is_some() { 2 } else { 0 }
    }

    /// Checks the prompt against a `width × height` frame: a box must have a positive,
    /// finite size, overlap the frame and not reach more than the frame's own size
    /// beyond its edges; clicks must lie inside it.
    pub fn validate(&self, width: u32, height: u32) -> Result<()> {
        let (w, h) = (width as f64, height as f64);
        if let Some(m) = &self.mask {
            if self.bbox.is_some() || !self.points.is_empty() {
                return Err(Sam2Error::InvalidPrompt(
                    "a mask prompt comes alone: give the box or clicks in another prompt".into(),
                ));
            }
            if (m.width, m.height) != (width as usize, height as usize) {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "the mask is {}x{}, the frame is {width}x{height}",
                    m.width, m.height
                )));
            }
            return Ok(());
        }
        if self.bbox.is_none() && self.points.is_empty() {
            return Err(Sam2Error::InvalidPrompt(
                "no prompt: give a box or at least one point".into(),
            ));
        }
        if let Some(b) = &self.bbox {
            if !b.xywh().iter().all(|v| v.is_finite()) {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "box {b} has a non-finite coordinate"
                )));
            }
            if b.w <= 0.0 || b.h <= 0.0 {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "box {b} has zero or negative size (width {}, height {})",
                    b.w, b.h
                )));
            }
            if b.x1() <= b.x || b.y1() <= b.y {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "box {b} is too small to have an extent at its position (width {:?}, \
                     height {:?} pixels)",
                    b.w, b.h
                )));
            }
            let inside = b.clip(w, h);
            // width and height apart: the area of a tiny box underflows to 0
            if inside.w <= 0.0 || inside.h <= 0.0 {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "box {b} lies outside the {width}x{height} image"
                )));
            }
            if b.x < -w || b.y < -h || b.x1() > 2.0 * w || b.y1() > 2.0 * h {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "box {b} reaches far outside the {width}x{height} image (more than the image's own size beyond an edge)"
                )));
            }
        }
        for p in &self.points {
            if !(p.x.is_finite() && p.y.is_finite()) || p.x < 0.0 || p.y < 0.0 || p.x > w || p.y > h
            {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "point ({}, {}) lies outside the {width}x{height} image",
                    p.x, p.y
                )));
            }
            if matches!(
                p.label,
                PointLabel::Padding | PointLabel::BoxTopLeft | PointLabel::BoxBottomRight
            ) {
                return Err(Sam2Error::InvalidPrompt(format!(
                    "point ({}, {}) has label {}: clicks are 1 (foreground) or 0 (background)",
                    p.x,
                    p.y,
                    p.label.value()
                )));
            }
        }
        Ok(())
    }

    /// The model prompt for a `width × height` frame: points `[1, N, 2]` in 1024²
    /// space and their labels `[1, N]` (box corners first).
    pub fn to_model_prompts(
        &self,
        width: u32,
        height: u32,
        image_size: usize,
        device: &Device,
    ) -> Result<Prompts> {
        let mut coords = Vec::new();
        let mut labels = Vec::new();
        let (w, h, s) = (width as f32, height as f32, image_size as f32);
        let mut push = |x: f64, y: f64, l: PointLabel| {
            coords.push(x as f32 / w * s);
            coords.push(y as f32 / h * s);
            labels.push(l.value() as f32);
        };
        if let Some(b) = &self.bbox {
            push(b.x, b.y, PointLabel::BoxTopLeft);
            push(b.x1(), b.y1(), PointLabel::BoxBottomRight);
        }
        for p in &self.points {
            push(p.x, p.y, p.label);
        }
        let n = labels.len();
        Ok(Prompts {
            points: Some((
                Tensor::from_vec(coords, (1, n, 2), device)?,
                Tensor::from_vec(labels, (1, n), device)?,
            )),
            boxes: None,
            masks: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_boxes_are_rejected_with_reasons() {
        let zero = FramePrompt::from_box(BBox::new(10.0, 10.0, 0.0, 5.0));
        assert!(zero
            .validate(100, 100)
            .unwrap_err()
            .to_string()
            .contains("zero or negative size"));
        let outside = FramePrompt::from_box(BBox::new(150.0, 10.0, 20.0, 5.0));
        assert!(outside
            .validate(100, 100)
            .unwrap_err()
            .to_string()
            .contains("outside the 100x100 image"));
        let partly = FramePrompt::from_box(BBox::new(90.0, 10.0, 20.0, 5.0));
        assert!(partly.validate(100, 100).is_ok());
        let absurd = FramePrompt::from_box(BBox::new(0.0, 0.0, 1e300, 1e300));
        assert!(absurd
            .validate(100, 100)
            .unwrap_err()
            .to_string()
            .contains("reaches far outside the 100x100 image"));
        assert!(FramePrompt::default().validate(10, 10).is_err());
        let p = FramePrompt {
            bbox: None,
            points: vec![PromptPoint {
                x: 5.0,
                y: 500.0,
                label: PointLabel::Positive,
            }],
            mask: None,
        };
        assert!(p
            .validate(100, 100)
            .unwrap_err()
            .to_string()
            .contains("(5, 500)"));
    }

    #[test]
    fn box_becomes_corner_points_in_model_space() {
        let p = FramePrompt {
            bbox: Some(BBox::new(10.0, 20.0, 30.0, 40.0)),
            points: vec![PromptPoint {
                x: 50.0,
                y: 50.0,
                label: PointLabel::Negative,
            }],
            mask: None,
        };
        let m = p.to_model_prompts(100, 200, 1024, &Device::Cpu).unwrap();
        let (c, l) = m.points.unwrap();
        let c = c.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(c, vec![102.4, 102.4, 409.6, 307.2, 512.0, 256.0]);
        assert_eq!(
            l.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            vec![2.0, 3.0, 0.0]
        );
        assert_eq!(p.num_points(), 3);
    }
}
