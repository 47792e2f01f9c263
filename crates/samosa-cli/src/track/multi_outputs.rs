//! The files of a multi-object `samosa track` run (see `multi.rs` for the
//! formats), each frame written as soon as it is tracked.

use crate::overlay::{draw_overlay_objects, mask_image};
use crate::track_loop::{decision_line, Lines, Overlay};
use anyhow::{Context, Result};
use image::RgbImage;
use samosa_geometry::BBox;
use samosa_tracker::FrameResult;
use std::path::PathBuf;

/// Where a multi-object run writes (checked by [`crate::outputs::Plan`] first).
#[derive(Debug, Clone, Default)]
pub struct OutputPaths {
    /// `--out`.
    pub out: PathBuf,
    /// `--masks`.
    pub masks: Option<PathBuf>,
    /// `--palette`.
    pub palette: Option<PathBuf>,
    /// `--coco`.
    pub coco: Option<PathBuf>,
    /// `--overlay`.
    pub overlay: Option<PathBuf>,
    /// `--decisions`.
    pub decisions: Option<PathBuf>,
}

/// The files of a multi-object run, open.
pub struct MultiSinks {
    one_object: bool,
    size: (u32, u32),
    out: Lines,
    masks: Option<PathBuf>,
    palette: Option<PathBuf>,
    coco: Option<(Lines, usize)>,
    overlay: Option<Overlay>,
    decisions: Option<Lines>,
}

impl MultiSinks {
    /// Creates the folders, then the files. `one_object`: the one-object formats
    /// of `--out` and `--masks`; `size`: the frames' `(width, height)`.
    pub fn create(paths: &OutputPaths, one_object: bool, size: (u32, u32)) -> Result<Self> {
        for p in [
            Some(&paths.out),
            paths.overlay.as_ref(),
            paths.decisions.as_ref(),
            paths.coco.as_ref(),
        ]
        .into_iter()
        .flatten()
        {
            crate::outputs::create_parent(p)?;
        }
        for d in [paths.masks.as_ref(), paths.palette.as_ref()]
            .into_iter()
            .flatten()
        {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let overlay = paths.overlay.as_deref().map(Overlay::create).transpose()?;
        let decisions = paths.decisions.as_deref().map(Lines::create).transpose()?;
        let coco = match &paths.coco {
            Some(p) => {
                let mut l = Lines::create(p)?;
                l.line("[")?;
                Some((l, 0))
            }
            None => None,
        };
        Ok(Self {
            one_object,
            size,
            out: Lines::create(&paths.out)?,
            masks: paths.masks.clone(),
            palette: paths.palette.clone(),
            coco,
            overlay,
            decisions,
        })
    }

    /// Writes frame `f`'s results (and, with an overlay, draws them on `image`).
    pub fn write(
        &mut self,
        f: usize,
        image: Option<&RgbImage>,
        results: &[FrameResult],
    ) -> Result<()> {
        let (w, h) = self.size;
        for r in results {
            if self.one_object {
                self.out.line(r.output_box.unwrap_or(BBox::ZERO))?;
            } else {
                self.out.line(format_args!(
                    "{f},{},{},{:.4}",
                    r.object,
                    r.output_box.unwrap_or(BBox::ZERO),
                    r.object_score_logit
                ))?;
            }
            if let Some(d) = self.decisions.as_mut() {
                let mut line = decision_line(r);
                line["object"] = r.object.into();
                d.line(line)?;
            }
            if let Some(dir) = &self.masks {
                let p = if self.one_object {
                    dir.join(format!("{f:05}.png"))
                } else {
                    let d = dir.join(r.object.to_string());
                    std::fs::create_dir_all(&d)
                        .with_context(|| format!("creating {}", d.display()))?;
                    d.join(format!("{f:05}.png"))
                };
                mask_image(w, h, &r.mask.pixels)
                    .save(&p)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            if let Some((lines, written)) = self.coco.as_mut() {
                if r.mask.area() > 0 {
                    let b = r.mask.bbox().unwrap_or(BBox::ZERO);
                    let entry = serde_json::json!({
                        "image_id": f,
                        "frame": f,
                        "object_id": r.object,
                        "category_id": 1,
                        "segmentation": {
                            "size": [h, w],
                            "counts": samosa_datasets::coco_rle_encode(&r.mask.pixels, w as usize, h as usize),
                        },
                        "area": r.mask.area(),
                        "bbox": b.xywh(),
                        "score": r.object_score_logit,
                    });
                    let sep = if *written == 0 { "" } else { "," };
                    lines.line(format_args!("{sep}{entry}"))?;
                    *written += 1;
                }
            }
        }
        if let Some(dir) = &self.palette {
            let labels = palette_labels(results, w as usize, h as usize)?;
            let p = dir.join(format!("{f:05}.png"));
            samosa_datasets::write_palette_png(&p, w, h, &labels)
                .with_context(|| format!("writing {}", p.display()))?;
        }
        if let (Some(o), Some(image)) = (self.overlay.as_mut(), image) {
            let drawn: Vec<_> = results
                .iter()
                .map(|r| (r.object, r.mask.pixels.as_slice(), r.bbox))
                .collect();
            o.add(f, draw_overlay_objects(image, &drawn))?;
        }
        Ok(())
    }

    /// Closes every file (the COCO list gets its closing bracket, the GIF its trailer).
    pub fn close(self) -> Result<()> {
        let MultiSinks {
            out,
            coco,
            overlay,
            decisions,
            ..
        } = self;
        let coco = coco.map_or(Ok(()), |(mut lines, _)| {
            lines.line("]")?;
            lines.close()
        });
        let results = [
            out.close(),
            decisions.map_or(Ok(()), Lines::close),
            coco,
            overlay.map_or(Ok(()), Overlay::close),
        ];
        results.into_iter().collect()
    }
}

/// Object id per pixel: each object's mask, overlaps to the higher frame-size logit.
pub fn palette_labels(results: &[FrameResult], w: usize, h: usize) -> Result<Vec<u8>> {
    let mut labels = vec![0u8; w * h];
    let mut best = vec![f32::NEG_INFINITY; w * h];
    for r in results {
        if r.mask.area() == 0 {
            continue;
        }
        let (lh, lw) = r.low_res.dims2()?;
        let low = r.low_res.flatten_all()?.to_vec1::<f32>()?;
        let logits = sam2::resize_bilinear(&low, lw, lh, w, h);
        for (i, on) in r.mask.pixels.iter().enumerate() {
            if *on && logits[i] > best[i] {
                best[i] = logits[i];
                labels[i] = u8::try_from(r.object).unwrap_or(u8::MAX);
            }
        }
    }
    Ok(labels)
}
