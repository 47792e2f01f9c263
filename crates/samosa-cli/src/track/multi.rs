//! `samosa track --prompts` (and `--reverse`, `--palette`, `--coco`): several
//! objects, prompts on any frame, propagation forward or backward over a whole
//! clip ([`samosa_tracker::track_clip`]). Every frame's lines and files are
//! written as soon as it is tracked; Ctrl-C finishes the frame and closes the files.
//!
//! `--out` is laid out as `--out-format` says: `xywh` (the default for one
//! object, whatever the prompts and the direction) an `x,y,w,h` line for every
//! frame in frame order, `table` (the default for several) `frame,object,x,y,w,h,score`
//! lines (0-based frame, the object-score logit) in propagation order. `--masks DIR` writes
//! `DIR/<object>/<frame>.png` (`DIR/<frame>.png` for one object), `--palette
//! DIR` one DAVIS-style palette PNG per frame (pixel = object id; where masks
//! overlap, the object with the higher logit), `--coco FILE.json` a COCO dataset:
//! one image per frame, one category per object, one RLE annotation per object
//! and frame where its mask is not empty (`bbox` the mask's, `score` the
//! probability that the object is there).

use super::multi_outputs::{ClipInfo, MultiSinks, OutLayout, OutputPaths};
use super::track_loop::stop_on_ctrl_c;
use super::{config_path, overlay_kind, Args, OutFormat};
use crate::outputs::{Kind, Plan};
use crate::stdout::outln;
use anyhow::{bail, Context, Result};
use image::RgbImage;
use samosa_tracker::{parse_prompts, track_clip, PromptSpec};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

/// Decoded video frames held at most (bytes): a backward or prompted-ahead run
/// over a video needs every frame; a longer video should be extracted to a folder.
const MAX_DECODED_BYTES: usize = 4 << 30;

/// Prompt files larger than this are refused before they are read.
const MAX_PROMPTS_BYTES: u64 = 64 << 20;

/// A clip the run reads frames of: a frame folder (random access), a video
/// streamed forward (frames decoded as the run needs them and dropped once
/// tracked; a later prompted frame is decoded ahead, the frames before it kept
/// until their turn), or a video decoded whole (backward runs, and streams of
/// unknown length such as `--frames -`).
enum Clip {
    Folder {
        paths: Vec<PathBuf>,
        size: (u32, u32),
    },
    Decoded {
        frames: Vec<RgbImage>,
        /// The video's declared frame rate.
        fps: Option<f64>,
    },
    Stream(std::cell::RefCell<Stream>),
}

/// A video read forward once.
struct Stream {
    source: Box<dyn samosa_frames::FrameSource>,
    /// Frames read and not yet done with ([`Clip::done`]), by index.
    cached: std::collections::BTreeMap<usize, RgbImage>,
    /// The index of the next frame the source gives.
    next: usize,
    frames: usize,
}

impl Stream {
    fn frame(&mut self, i: usize) -> Result<RgbImage> {
        if let Some(img) = self.cached.get(&i) {
            return Ok(img.clone());
        }
        if i < self.next {
            bail!(
                "{}: frame {i} was needed again after the run was done with it (a streamed \
                 video is read once)",
                self.source.path().display()
            );
        }
        while self.next <= i {
            let f = self.source.next_frame()?.with_context(|| {
                format!(
                    "{}: the video ends before frame {i}",
                    self.source.path().display()
                )
            })?;
            self.next += 1;
            self.cached.insert(f.index, f.image);
        }
        Ok(self.cached[&i].clone())
    }
}

impl Clip {
    /// `backward`: the run goes from the last prompted frame down, which a
    /// video read forward cannot give.
    fn open(path: &Path, max_frames: Option<usize>, backward: bool) -> Result<Self> {
        if path.is_dir() {
            let mut paths = samosa_frames::list_images(path)?;
            if let Some(m) = max_frames {
                paths.truncate(m);
            }
            let first = paths
                .first()
                .with_context(|| format!("{}: no frames", path.display()))?;
            let size = samosa_frames::read_image(first)?.dimensions();
            return Ok(Clip::Folder { paths, size });
        }
        let mut source = samosa_frames::open_source(path)?;
        let fps = source.frame_rate();
        if let (Some(n), false) = (source.len(), backward) {
            let frames = max_frames.map_or(n, |m| m.min(n));
            if frames == 0 {
                bail!("{}: no frames", path.display());
            }
            return Ok(Clip::Stream(std::cell::RefCell::new(Stream {
                source,
                cached: Default::default(),
                next: 0,
                frames,
            })));
        }
        let (w, h) = source.frame_size();
        let per_frame = (w as usize * h as usize * 3).max(1);
        let mut frames = Vec::new();
        while max_frames.is_none_or(|m| frames.len() < m) {
            let Some(f) = source.next_frame()? else { break };
            if (frames.len() + 1) * per_frame > MAX_DECODED_BYTES {
                bail!(
                    "{}: more than {} frames of {w}x{h} would not fit in {} GiB of memory; extract the frames to a folder and give --frames",
                    path.display(),
                    frames.len(),
                    MAX_DECODED_BYTES >> 30
                );
            }
            frames.push(f.image);
        }
        if frames.is_empty() {
            bail!("{}: no frames", path.display());
        }
        Ok(Clip::Decoded { frames, fps })
    }

    fn len(&self) -> usize {
        match self {
            Clip::Folder { paths, .. } => paths.len(),
            Clip::Decoded { frames, .. } => frames.len(),
            Clip::Stream(s) => s.borrow().frames,
        }
    }

    fn frame_rate(&self) -> Option<f64> {
        match self {
            Clip::Folder { .. } => None,
            Clip::Decoded { fps, .. } => *fps,
            Clip::Stream(s) => s.borrow().source.frame_rate(),
        }
    }

    /// Each frame's file name: a folder's own, `NNNNN.png` for a video.
    fn names(&self) -> Vec<String> {
        match self {
            Clip::Folder { paths, .. } => paths
                .iter()
                .map(|p| {
                    p.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                })
                .collect(),
            _ => (0..self.len()).map(|f| format!("{f:05}.png")).collect(),
        }
    }

    fn size(&self) -> (u32, u32) {
        match self {
            Clip::Folder { size, .. } => *size,
            Clip::Decoded { frames, .. } => frames[0].dimensions(),
            Clip::Stream(s) => s.borrow().source.frame_size(),
        }
    }

    /// The run is done with frame `f` and every frame before it: a streamed
    /// video lets them go.
    fn done(&self, f: usize) {
        if let Clip::Stream(s) = self {
            let mut s = s.borrow_mut();
            let keep = s.cached.split_off(&(f + 1));
            s.cached = keep;
        }
    }

    fn frame(&self, i: usize) -> Result<RgbImage> {
        match self {
            Clip::Folder { paths, size } => {
                let img = samosa_frames::read_image(&paths[i])?;
                if img.dimensions() != *size {
                    bail!(
                        "{}: the frame is {}x{}, the first frame is {}x{}",
                        paths[i].display(),
                        img.width(),
                        img.height(),
                        size.0,
                        size.1
                    );
                }
                Ok(img)
            }
            Clip::Decoded { frames, .. } => Ok(frames[i].clone()),
            Clip::Stream(s) => s.borrow_mut().frame(i),
        }
    }
}

fn read_prompts(path: &Path) -> Result<Vec<PromptSpec>> {
    let text = samosa_io::read_text(path, MAX_PROMPTS_BYTES)
        .with_context(|| format!("--prompts {}", path.display()))?;
    let mut prompts =
        parse_prompts(&text).with_context(|| format!("--prompts {}", path.display()))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    for p in &mut prompts {
        if let Some(f) = &p.mask_file {
            let file = dir.join(f);
            let img = image::open(&file)
                .with_context(|| {
                    format!(
                        "--prompts {}: the mask of object {} on frame {}: {}",
                        path.display(),
                        p.object,
                        p.frame,
                        file.display()
                    )
                })?
                .into_luma8();
            p.prompt.mask = Some(sam2::FrameMask {
                width: img.width() as usize,
                height: img.height() as usize,
                pixels: img.pixels().map(|v| v.0[0] > 0).collect(),
            });
        }
    }
    Ok(prompts)
}

pub(super) fn run(args: Args) -> Result<()> {
    let method = args.tracker.method_config()?;
    if args.record_stream.is_some() {
        bail!("--record-stream records one object tracked forward from frame 0 with --init-box or --init-gt; it cannot be combined with --prompts, --reverse, --palette or --coco");
    }
    let config_echo = config_path(&args.out);
    // read (not yet decoded) first: the masks they name are inputs too
    let prompts = match &args.input.prompts {
        Some(p) => Some(read_prompts(p)?),
        None => None,
    };
    let prompts_dir = args
        .input
        .prompts
        .as_deref()
        .and_then(Path::parent)
        .unwrap_or(Path::new("."));
    let mask_files: Vec<PathBuf> = prompts
        .iter()
        .flatten()
        .filter_map(|p| p.mask_file.as_ref().map(|f| prompts_dir.join(f)))
        .collect();
    let mut plan = Plan::new();
    for m in &mask_files {
        plan = plan.input("a mask of --prompts", Some(m));
    }
    plan.output("--out", &args.out, Kind::File)
        .output("(the configuration echo)", &config_echo, Kind::File)
        .output_opt("--masks", args.masks.as_deref(), Kind::Folder)
        .output_opt("--palette", args.palette.as_deref(), Kind::Folder)
        .output_opt("--coco", args.coco.as_deref(), Kind::File)
        .output_opt(
            "--overlay",
            args.overlay.as_deref(),
            overlay_kind(args.overlay.as_deref()),
        )
        .output_opt("--decisions", args.decisions.as_deref(), Kind::File)
        .input("--init-gt", args.input.init_gt.as_deref())
        .input("--prompts", args.input.prompts.as_deref())
        .input("--frames", args.input.frames.as_deref())
        .input("--video", args.input.video.as_deref())
        .input("--checkpoint", Some(&args.tracker.checkpoint))
        .input("--config", args.tracker.method.config.as_deref())
        .input("mp.weights", method.mp.weights.as_deref())
        .check()?;
    let prompts = match prompts {
        Some(p) => p,
        None => vec![PromptSpec {
            frame: 0,
            object: 1,
            prompt: sam2::FramePrompt::from_box(args.input.first_box()?),
            mask_file: None,
            correct: false,
        }],
    };
    let input = args
        .input
        .frames
        .as_ref()
        .or(args.input.video.as_ref())
        .expect("clap requires one")
        .clone();
    let clip = Clip::open(&input, args.max_frames, args.reverse)?;
    let n = clip.len();
    let (w, h) = clip.size();
    let what = |p: &PromptSpec| match &args.input.prompts {
        Some(f) => format!(
            "--prompts {}: object {} on frame {}",
            f.display(),
            p.object,
            p.frame
        ),
        None => "--init-box".to_string(),
    };
    for p in &prompts {
        if p.frame >= n {
            bail!(
                "{}: {} has {n} frames (frames count from 0)",
                what(p),
                input.display()
            );
        }
        p.prompt
            .validate(w, h)
            .with_context(|| format!("{} ({w}x{h} frames)", what(p)))?;
    }
    if args.reverse && prompts.iter().all(|p| p.frame == 0) {
        bail!(
            "--reverse tracks from the latest prompted frame down to frame 0, and every prompt \
             here is on frame 0, so there is nothing to track: prompt a later frame \
             (--prompts with \"frame\": N), or drop --reverse to track forward"
        );
    }
    let objects = {
        let mut ids: Vec<u32> = prompts.iter().map(|p| p.object).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    };
    let layout = match (args.out_format, objects.len()) {
        (Some(OutFormat::Xywh), n) if n > 1 => bail!(
            "--out-format xywh holds one object a line per frame, and this run has {n} objects \
             ({}); use --out-format table",
            objects
                .iter()
                .map(|o| o.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
        (Some(OutFormat::Table), _) => OutLayout::Table,
        (None, n) if n > 1 => OutLayout::Table,
        _ => OutLayout::Xywh {
            backward: args.reverse,
        },
    };
    let model = args.tracker.load_model()?;
    let mut tracker = args.tracker.build(&model, Some(n))?;
    let stop = stop_on_ctrl_c();
    let paths = OutputPaths {
        out: args.out.clone(),
        masks: args.masks.clone(),
        palette: args.palette.clone(),
        coco: args.coco.clone(),
        overlay: args.overlay.clone(),
        overlay_fps: args
            .overlay_fps
            .or_else(|| clip.frame_rate().filter(|r| (0.1..=1000.0).contains(r)))
            .unwrap_or(super::track_loop::FOLDER_FPS),
        decisions: args.decisions.clone(),
    };
    let info = ClipInfo {
        size: (w, h),
        frames: n,
        names: clip.names(),
        objects: objects.clone(),
        layout,
        source: input.display().to_string(),
    };
    let mut sinks = MultiSinks::create(&paths, info)?;
    let order = samosa_tracker::propagation_order(n, &prompts, args.reverse);
    let bar = crate::progress::Progress::new(
        &input.display().to_string(),
        "frames",
        Some(order.len() as u64),
    );
    let mut interrupted = false;
    let mut echoed = false;
    let overlay_on = args.overlay.is_some();
    let outcome = track_clip(
        &mut tracker,
        n,
        &prompts,
        args.reverse,
        |i| clip.frame(i),
        |f, results| -> Result<ControlFlow<()>> {
            let image = if overlay_on {
                Some(clip.frame(f)?)
            } else {
                None
            };
            if !echoed {
                // the echo describes the files written, so it comes with the first frame
                args.tracker.write_config(&config_echo)?;
                echoed = true;
            }
            sinks.write(f, image.as_ref(), &results)?;
            if !args.reverse {
                clip.done(f);
            }
            bar.set_message(format!("frame {f}, {} objects", results.len()));
            bar.inc();
            if stop.load(Ordering::SeqCst) {
                interrupted = true;
                return Ok(ControlFlow::Break(()));
            }
            Ok(ControlFlow::Continue(()))
        },
    );
    let seconds = bar.finish();
    let closed = sinks.close(outcome.is_ok() && !interrupted);
    let frames = outcome?;
    closed?;
    let objects = objects.len();
    let written = format!(
        "{frames} frames x {objects} objects tracked{} ({}, preset {}) in {seconds:.1} s, \
         {:.2} frames/s -> {} (configuration: {})",
        if args.reverse { " backward" } else { "" },
        method.method.name(),
        method.preset,
        frames as f64 / seconds.max(1e-9),
        args.out.display(),
        config_echo.display()
    );
    if interrupted {
        return Err(crate::Interrupted(format!(
            "interrupted: {written}; every file is complete up to that frame"
        ))
        .into());
    }
    outln!("{written}");
    Ok(())
}
