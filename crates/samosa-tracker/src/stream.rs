//! Candidate streams: per frame, what the policies read of SAM's output (the
//! candidate masks, their predicted IoUs, the object-score logit and the
//! memory-conditioned feature map in a compact form), as JSON lines. A stream
//! replaces the model in [`crate::Replay`]; `samosa track --record-stream`
//! writes one from a real run; `tools/make_stream.py` builds them from
//! ground-truth trajectories.
//!
//! The first line is a [`StreamHeader`], each further line a [`StreamFrame`]
//! (frame 0 is the prompted frame). Masks and feature maps are described by
//! shapes (rectangles, run lengths) so that both this crate and the published
//! code's replay (`tools/published_replay.py`) rebuild the same tensors:
//!
//! - a mask on the `mask_size²` grid is `{"rect": [x0, y0, x1, y1]}` (cells
//!   `x0..x1 × y0..y1`, end exclusive), `{"rle": [n0, n1, ...]}` (row-major run
//!   lengths, starting with a background run) or `null` (empty); its logits are
//!   `logits[0]` inside and `logits[1]` outside;
//! - the feature map (`feature_dim × feature_size²`) is `{"bg": id, "regions":
//!   [[x0, y0, x1, y1, id, scale], ...]}` (the palette vector `bg` everywhere, then
//!   each rectangle painted with `scale ×` its palette vector, in order) or
//!   `{"bg_vec": [...], "cells": [[cell, [...]], ...]}` (explicit cells, as
//!   recorded from a real run);
//! - a recorded frame also carries what cannot be rebuilt from binary masks:
//!   each candidate's exact 1024² box (`boxes`), its frame-size box
//!   (`frame_boxes`), and its 1024² mask (`hires`, when the method reads it),
//!   boxes as `[first x, first y, last x, last y]` pixel indices.

use samosa_geometry::BBox;
use serde::{Deserialize, Serialize};

/// The `format` of the header line.
pub const STREAM_FORMAT: &str = "samosa-stream/1";

/// What can be wrong with a stream.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// A line is not valid JSON of the expected shape.
    #[error("line {line}: {msg}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A frame does not fit the header or itself.
    #[error("frame {frame}: {msg}")]
    Invalid {
        /// The frame's index.
        frame: usize,
        /// What is wrong.
        msg: String,
    },
}

fn default_logits() -> [f32; 2] {
    [10.0, -9.0]
}

/// The first line of a stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamHeader {
    /// [`STREAM_FORMAT`].
    pub format: String,
    /// The frames' width and height in pixels.
    pub image_size: [u32; 2],
    /// The model's square input size (1024 for SAM 2.1).
    pub model_size: usize,
    /// The low-res mask grid (256 for SAM 2.1).
    pub mask_size: usize,
    /// The feature grid (64 for SAM 2.1).
    pub feature_size: usize,
    /// Channels of the feature map.
    pub feature_dim: usize,
    /// Logits inside and outside a mask given by its shape.
    #[serde(default = "default_logits")]
    pub logits: [f32; 2],
    /// Feature vectors that frames refer to by index.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub palette: Vec<Vec<f32>>,
    /// Free-form provenance (the trajectory, seed, recording run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<serde_json::Value>,
}

/// A mask on the low-res grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MaskShape {
    /// Cells `x0..x1 × y0..y1`.
    Rect {
        /// `[x0, y0, x1, y1]`, end exclusive.
        rect: [usize; 4],
    },
    /// Row-major run lengths, starting with a background run.
    Rle {
        /// The runs.
        rle: Vec<usize>,
    },
}

/// The feature map of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FeatureMap {
    /// Painted from the palette.
    Regions {
        /// The background's palette index.
        bg: usize,
        /// `[x0, y0, x1, y1, palette index, scale]` rectangles on the feature grid
        /// (end exclusive), painted in order.
        regions: Vec<[f64; 6]>,
    },
    /// Explicit cells over a background vector.
    Cells {
        /// The vector of every cell not listed.
        bg_vec: Vec<f32>,
        /// `(row-major cell index, vector)`.
        cells: Vec<(usize, Vec<f32>)>,
    },
}

/// `[first x, first y, last x, last y]` pixel indices of a mask.
pub type PixelBox = [u32; 4];

/// The largest side of a stream's frames.
pub const MAX_IMAGE_SIDE: u32 = 16_384;
/// The most pixels of a stream's frames.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;
/// The largest model input size (SAM 2.1 and EdgeTAM use 1024); mask and
/// feature grids are at most the model size and the mask grid.
pub const MAX_MODEL_SIZE: usize = 4096;
/// The most channels of a feature map (SAM 2.1: 256).
pub const MAX_FEATURE_DIM: usize = 1024;

/// One frame of a stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamFrame {
    /// The frame's index (0: the prompted frame).
    pub frame: usize,
    /// Whether the frame chooses among its candidates (every tracked frame; a
    /// prompted frame with at most one click). Default true.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub multimask: bool,
    /// SAM's predicted IoU of each candidate.
    pub iou: Vec<f32>,
    /// The object-score logit.
    pub obj: f32,
    /// The candidates' masks (`None`: empty), as the decoder gives them (the
    /// method's presence gate empties them on replay).
    pub masks: Vec<Option<MaskShape>>,
    /// The memory-conditioned feature map.
    pub feat: FeatureMap,
    /// Recorded: each candidate's box on the model grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boxes: Option<Vec<Option<PixelBox>>>,
    /// Recorded: each candidate's box at frame size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_boxes: Option<Vec<Option<PixelBox>>>,
    /// Recorded: each candidate's mask on the model grid (row-major run lengths).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hires: Option<Vec<Vec<usize>>>,
}

fn yes() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// Row-major run lengths of a binary mask, starting with a background run.
pub fn rle_encode(bits: &[bool]) -> Vec<usize> {
    let mut runs = Vec::new();
    let mut current = false;
    let mut n = 0;
    for &b in bits {
        if b == current {
            n += 1;
        } else {
            runs.push(n);
            current = b;
            n = 1;
        }
    }
    runs.push(n);
    runs
}

/// The binary mask of `len` pixels from run lengths; `None` when the runs do not
/// add up to `len`.
pub fn rle_decode(runs: &[usize], len: usize) -> Option<Vec<bool>> {
    let mut bits = Vec::with_capacity(len);
    let mut value = false;
    for &n in runs {
        if n > len - bits.len() {
            return None;
        }
        bits.extend(std::iter::repeat_n(value, n));
        value = !value;
    }
    (bits.len() == len).then_some(bits)
}

/// The pixel-edge box of a [`PixelBox`].
pub fn pixel_box_to_bbox(b: &PixelBox) -> BBox {
    BBox::new(
        b[0] as f64,
        b[1] as f64,
        (b[2] - b[0] + 1) as f64,
        (b[3] - b[1] + 1) as f64,
    )
}

/// The [`PixelBox`] of a pixel-edge box with integer edges.
pub fn bbox_to_pixel_box(b: &BBox) -> PixelBox {
    [
        b.x as u32,
        b.y as u32,
        (b.x1() - 1.0) as u32,
        (b.y1() - 1.0) as u32,
    ]
}

impl StreamHeader {
    /// Checks the header's format and sizes.
    pub fn validate(&self) -> Result<(), StreamError> {
        let bad = |msg: String| StreamError::Parse { line: 1, msg };
        if self.format != STREAM_FORMAT {
            return Err(bad(format!(
                "format '{}', expected '{STREAM_FORMAT}'",
                self.format
            )));
        }
        if self.image_size.contains(&0) || self.model_size == 0 {
            return Err(bad("image and model sizes must be positive".into()));
        }
        if self.mask_size == 0 || self.feature_size == 0 || self.feature_dim == 0 {
            return Err(bad(
                "mask, feature sizes and dimension must be positive".into()
            ));
        }
        // Replay allocates frame-size, model-size and feature-size buffers:
        // sizes beyond any model are refused before anything is allocated.
        let [w, h] = self.image_size;
        if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE || w as u64 * h as u64 > MAX_IMAGE_PIXELS {
            return Err(bad(format!(
                "image_size {w}x{h} is beyond {MAX_IMAGE_SIDE} pixels a side or \
                 {MAX_IMAGE_PIXELS} pixels"
            )));
        }
        for (name, v, max) in [
            ("model_size", self.model_size, MAX_MODEL_SIZE),
            ("mask_size", self.mask_size, self.model_size),
            ("feature_size", self.feature_size, self.mask_size),
            ("feature_dim", self.feature_dim, MAX_FEATURE_DIM),
        ] {
            if v > max {
                return Err(bad(format!("{name} {v} is beyond {max}")));
            }
        }
        if let Some((i, v)) = self
            .palette
            .iter()
            .enumerate()
            .find(|(_, v)| v.len() != self.feature_dim)
        {
            return Err(bad(format!(
                "palette vector {i} has {} values, feature_dim is {}",
                v.len(),
                self.feature_dim
            )));
        }
        Ok(())
    }

    /// The binary mask of a shape on the `mask_size²` grid.
    pub fn mask_bits(&self, frame: usize, m: &MaskShape) -> Result<Vec<bool>, StreamError> {
        let n = self.mask_size;
        let bad = |msg: String| StreamError::Invalid { frame, msg };
        match m {
            MaskShape::Rect {
                rect: [x0, y0, x1, y1],
            } => {
                if x0 >= x1 || y0 >= y1 || *x1 > n || *y1 > n {
                    return Err(bad(format!(
                        "mask rect {:?} is empty or outside the {n}² grid",
                        [x0, y0, x1, y1]
                    )));
                }
                let mut bits = vec![false; n * n];
                for y in *y0..*y1 {
                    bits[y * n + x0..y * n + x1]
                        .iter_mut()
                        .for_each(|b| *b = true);
                }
                Ok(bits)
            }
            MaskShape::Rle { rle } => rle_decode(rle, n * n)
                .ok_or_else(|| bad(format!("mask run lengths do not add up to {}", n * n))),
        }
    }

    /// The dense feature map, channel-major (`feature_dim × feature_size²`).
    pub fn feature_values(&self, frame: usize, f: &FeatureMap) -> Result<Vec<f32>, StreamError> {
        let (c, n) = (self.feature_dim, self.feature_size);
        let bad = |msg: String| StreamError::Invalid { frame, msg };
        let mut out = vec![0f32; c * n * n];
        let paint = |out: &mut Vec<f32>, cell: usize, v: &[f32], scale: f32| {
            for (ch, x) in v.iter().enumerate() {
                out[ch * n * n + cell] = x * scale;
            }
        };
        match f {
            FeatureMap::Regions { bg, regions } => {
                let vec_of = |id: usize| {
                    self.palette
                        .get(id)
                        .ok_or_else(|| bad(format!("palette index {id} out of range")))
                };
                let b = vec_of(*bg)?;
                for cell in 0..n * n {
                    paint(&mut out, cell, b, 1.0);
                }
                for r in regions {
                    let [x0, y0, x1, y1] = [r[0], r[1], r[2], r[3]].map(|v| v as usize);
                    if x0 >= x1 || y0 >= y1 || x1 > n || y1 > n {
                        return Err(bad(format!("feature region {r:?} outside the {n}² grid")));
                    }
                    let v = vec_of(r[4] as usize)?;
                    for y in y0..y1 {
                        for x in x0..x1 {
                            paint(&mut out, y * n + x, v, r[5] as f32);
                        }
                    }
                }
            }
            FeatureMap::Cells { bg_vec, cells } => {
                if bg_vec.len() != c {
                    return Err(bad(format!(
                        "bg_vec has {} values, expected {c}",
                        bg_vec.len()
                    )));
                }
                for cell in 0..n * n {
                    paint(&mut out, cell, bg_vec, 1.0);
                }
                for (cell, v) in cells {
                    if *cell >= n * n || v.len() != c {
                        return Err(bad(format!("feature cell {cell} malformed")));
                    }
                    paint(&mut out, *cell, v, 1.0);
                }
            }
        }
        Ok(out)
    }
}

impl StreamFrame {
    /// Checks the frame's candidate lists against each other.
    pub fn validate(&self) -> Result<(), StreamError> {
        let bad = |msg: String| StreamError::Invalid {
            frame: self.frame,
            msg,
        };
        let n = self.iou.len();
        if n == 0 {
            return Err(bad("no candidates".into()));
        }
        if self.masks.len() != n {
            return Err(bad(format!("{} masks for {n} IoUs", self.masks.len())));
        }
        for (name, len) in [
            ("boxes", self.boxes.as_ref().map(Vec::len)),
            ("frame_boxes", self.frame_boxes.as_ref().map(Vec::len)),
            ("hires", self.hires.as_ref().map(Vec::len)),
        ] {
            if let Some(l) = len.filter(|&l| l != n) {
                return Err(bad(format!("{l} {name} for {n} candidates")));
            }
        }
        if !self.iou.iter().all(|v| v.is_finite()) || !self.obj.is_finite() {
            return Err(bad("non-finite score".into()));
        }
        Ok(())
    }

    /// Checks the recorded boxes against the header's sizes: each box's last
    /// pixel at or after its first, inside the model grid (`boxes`) or the
    /// frame (`frame_boxes`).
    pub fn validate_boxes(&self, header: &StreamHeader) -> Result<(), StreamError> {
        let model = header.model_size.min(u32::MAX as usize) as u32;
        let [w, h] = header.image_size;
        for (name, boxes, (w, h)) in [
            ("boxes", &self.boxes, (model, model)),
            ("frame_boxes", &self.frame_boxes, (w, h)),
        ] {
            for (i, b) in boxes.iter().flatten().enumerate() {
                let Some([x0, y0, x1, y1]) = b else { continue };
                if x1 < x0 || y1 < y0 || *x1 >= w || *y1 >= h {
                    return Err(StreamError::Invalid {
                        frame: self.frame,
                        msg: format!(
                            "{name}[{i}] = {:?} is not [first x, first y, last x, last y] \
                             inside {w}x{h}",
                            [x0, y0, x1, y1]
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}

/// Parses a whole stream (JSON lines; blank lines are skipped).
pub fn parse_stream(text: &str) -> Result<(StreamHeader, Vec<StreamFrame>), StreamError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, first) = lines.next().ok_or(StreamError::Parse {
        line: 1,
        msg: "empty stream".into(),
    })?;
    let header: StreamHeader = serde_json::from_str(first).map_err(|e| StreamError::Parse {
        line: 1,
        msg: format!("header: {e}"),
    })?;
    header.validate()?;
    let mut frames = Vec::new();
    for (i, line) in lines {
        let f: StreamFrame = serde_json::from_str(line).map_err(|e| StreamError::Parse {
            line: i + 1,
            msg: e.to_string(),
        })?;
        if f.frame != frames.len() {
            return Err(StreamError::Parse {
                line: i + 1,
                msg: format!(
                    "frame {} where frame {} was expected",
                    f.frame,
                    frames.len()
                ),
            });
        }
        f.validate()?;
        f.validate_boxes(&header)?;
        frames.push(f);
    }
    Ok((header, frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_lengths_round_trip() {
        let bits = [false, false, true, true, true, false, true];
        let r = rle_encode(&bits);
        assert_eq!(r, vec![2, 3, 1, 1]);
        assert_eq!(rle_decode(&r, 7).unwrap(), bits);
        assert_eq!(rle_encode(&[true, false]), vec![0, 1, 1]);
        assert!(rle_decode(&r, 8).is_none());
        assert!(rle_decode(&[9], 8).is_none());
    }

    #[test]
    fn shapes_and_feature_maps_are_rebuilt() {
        let h = StreamHeader {
            format: STREAM_FORMAT.into(),
            image_size: [64, 48],
            model_size: 16,
            mask_size: 4,
            feature_size: 2,
            feature_dim: 2,
            logits: default_logits(),
            palette: vec![vec![0.0, 1.0], vec![2.0, 3.0]],
            source: None,
        };
        h.validate().unwrap();
        let m = h
            .mask_bits(0, &MaskShape::Rect { rect: [1, 2, 3, 4] })
            .unwrap();
        assert_eq!(m.iter().filter(|b| **b).count(), 4);
        assert!(m[2 * 4 + 1] && m[3 * 4 + 2] && !m[1]);
        assert!(h
            .mask_bits(0, &MaskShape::Rect { rect: [1, 2, 1, 4] })
            .is_err());
        let f = FeatureMap::Regions {
            bg: 0,
            regions: vec![[1.0, 0.0, 2.0, 1.0, 1.0, 0.5]],
        };
        // channel-major: channel 0 then channel 1, cells row-major
        assert_eq!(
            h.feature_values(0, &f).unwrap(),
            vec![0.0, 1.0, 0.0, 0.0, 1.0, 1.5, 1.0, 1.0]
        );
        let text = format!(
            "{}\n{}\n",
            serde_json::to_string(&h).unwrap(),
            r#"{"frame":0,"multimask":false,"iou":[0.9],"obj":5.0,"masks":[{"rect":[0,0,2,2]}],"feat":{"bg":0,"regions":[]}}"#
        );
        let (h2, frames) = parse_stream(&text).unwrap();
        assert_eq!(h2, h);
        assert!(!frames[0].multimask);
        let bad = text.replace("\"frame\":0", "\"frame\":1");
        assert!(parse_stream(&bad)
            .unwrap_err()
            .to_string()
            .contains("frame 0 was expected"));
    }
}
