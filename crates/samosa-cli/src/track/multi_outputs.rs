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
    /// Frames a second of the overlay (GIF, MP4).
    pub overlay_fps: f64,
    /// `--decisions`.
    pub decisions: Option<PathBuf>,
}

/// `--out`'s layout (`--out-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutLayout {
    /// One object: an `x,y,w,h` line for every frame of the clip, in frame
    /// order (`0,0,0,0` where it is absent or not tracked), as benchmarks read
    /// result files. Forward runs write each line as its frame is tracked;
    /// `backward` runs when they end.
    Xywh {
        /// Propagation runs from the last frame down.
        backward: bool,
    },
    /// `frame,object,x,y,w,h,score` per tracked frame and object (the
    /// object-score logit), in propagation order.
    Table,
}

/// What the files of a run are about.
#[derive(Debug, Clone)]
pub struct ClipInfo {
    /// `(width, height)` of every frame.
    pub size: (u32, u32),
    /// Frames of the clip.
    pub frames: usize,
    /// Each frame's file name (a folder's own names; `NNNNN.png` for a video).
    pub names: Vec<String>,
    /// The objects prompted, in id order.
    pub objects: Vec<u32>,
    /// `--out`'s layout.
    pub layout: OutLayout,
    /// The folder or video tracked (named in the COCO `info`).
    pub source: String,
}

/// `--out` being written in its layout.
enum BoxLines {
    /// The next frame to write, lines of skipped frames filled with zeros.
    Forward(Lines, usize),
    /// Every frame's box, written at the end.
    Backward(Lines, Vec<BBox>),
    Table(Lines),
}

/// The files of a multi-object run, open.
pub struct MultiSinks {
    /// Frames written so far (none: the files are not kept).
    frames_written: usize,
    info: ClipInfo,
    out: BoxLines,
    masks: Option<PathBuf>,
    palette: Option<PathBuf>,
    /// `--coco`: the file and the annotations written.
    coco: Option<(Lines, usize)>,
    overlay: Option<Overlay>,
    decisions: Option<Lines>,
}

/// `x` as a probability: the logistic function of a logit.
fn sigmoid(x: f32) -> f64 {
    1.0 / (1.0 + (-(x as f64)).exp())
}

impl MultiSinks {
    /// Creates the folders, then the files (the COCO file gets its header:
    /// info, categories, images).
    pub fn create(paths: &OutputPaths, info: ClipInfo) -> Result<Self> {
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
        let fps = if paths.overlay_fps > 0.0 {
            paths.overlay_fps
        } else {
            crate::track_loop::FOLDER_FPS
        };
        let overlay = paths
            .overlay
            .as_deref()
            .map(|p| Overlay::create(p, fps))
            .transpose()?;
        let decisions = paths.decisions.as_deref().map(Lines::create).transpose()?;
        let coco = match &paths.coco {
            Some(p) => {
                let mut l = Lines::create_whole(p)?;
                let (w, h) = info.size;
                let header = serde_json::json!({
                    "info": {
                        "description": format!("samosa track of {}", info.source),
                        "version": env!("CARGO_PKG_VERSION"),
                    },
                    "licenses": [],
                    "categories": info.objects.iter().map(|o| serde_json::json!({
                        "id": o, "name": format!("object {o}"), "supercategory": "object",
                    })).collect::<Vec<_>>(),
                    "images": info.names.iter().enumerate().map(|(f, name)| serde_json::json!({
                        "id": f + 1, "file_name": name, "width": w, "height": h, "frame": f,
                    })).collect::<Vec<_>>(),
                });
                // the header object, left open for the annotations
                let text = header.to_string();
                l.line(format_args!(
                    "{},\"annotations\": [",
                    text.strip_suffix('}').expect("a JSON object")
                ))?;
                Some((l, 0))
            }
            None => None,
        };
        let lines = Lines::create(&paths.out)?;
        let out = match info.layout {
            OutLayout::Xywh { backward: false } => BoxLines::Forward(lines, 0),
            OutLayout::Xywh { backward: true } => {
                BoxLines::Backward(lines, vec![BBox::ZERO; info.frames])
            }
            OutLayout::Table => BoxLines::Table(lines),
        };
        Ok(Self {
            frames_written: 0,
            info,
            out,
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
        self.frames_written += 1;
        let (w, h) = self.info.size;
        let flat_masks = self.info.objects.len() == 1;
        for r in results {
            let b = r.output_box.unwrap_or(BBox::ZERO);
            match &mut self.out {
                BoxLines::Forward(lines, next) => {
                    while *next < f {
                        lines.line(BBox::ZERO)?;
                        *next += 1;
                    }
                    lines.line(b)?;
                    *next = f + 1;
                }
                BoxLines::Backward(_, boxes) => boxes[f] = b,
                BoxLines::Table(lines) => lines.line(format_args!(
                    "{f},{},{b},{:.4}",
                    r.object, r.object_score_logit
                ))?,
            }
            if let Some(d) = self.decisions.as_mut() {
                let mut line = decision_line(r);
                line["object"] = r.object.into();
                d.line(line)?;
            }
            if let Some(dir) = &self.masks {
                let p = if flat_masks {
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
                        "id": *written + 1,
                        "image_id": f + 1,
                        "category_id": r.object,
                        "object_id": r.object,
                        "frame": f,
                        "segmentation": {
                            "size": [h, w],
                            "counts": samosa_datasets::coco_rle_encode(&r.mask.pixels, w as usize, h as usize),
                        },
                        "area": r.mask.area(),
                        "bbox": b.xywh(),
                        "iscrowd": 0,
                        "score": sigmoid(r.object_score_logit),
                        "object_score_logit": r.object_score_logit,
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

    /// Closes every file: the COCO dataset's lists and object get closed, the
    /// GIF its trailer, the MP4 its index. `completed`: the run reached its
    /// last frame, so a forward `x,y,w,h` file gets zero lines for the frames
    /// after the last tracked one (none when the run was interrupted); a
    /// backward one is written now, frames not reached as zeros.
    pub fn close(self, completed: bool) -> Result<()> {
        let MultiSinks {
            frames_written,
            info,
            out,
            coco,
            overlay,
            decisions,
            ..
        } = self;
        // nothing tracked: the files are removed, older ones left as they were
        let keep = frames_written > 0;
        let out = match out {
            BoxLines::Forward(mut lines, next) => (|| {
                if completed {
                    for _ in next..info.frames {
                        lines.line(BBox::ZERO)?;
                    }
                }
                lines.close(keep)
            })(),
            BoxLines::Backward(mut lines, boxes) => (|| {
                if keep {
                    for b in boxes {
                        lines.line(b)?;
                    }
                }
                lines.close(keep)
            })(),
            BoxLines::Table(lines) => lines.close(keep),
        };
        let coco = coco.map_or(Ok(()), |(mut lines, _)| {
            lines.line("]}")?;
            lines.close(keep)
        });
        let results = [
            out,
            decisions.map_or(Ok(()), |d| d.close(keep)),
            coco,
            overlay.map_or(Ok(()), |o| o.close(keep)),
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
