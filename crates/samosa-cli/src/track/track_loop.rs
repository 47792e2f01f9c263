//! The frame loop of `samosa track` and the files it writes: the box file
//! (flushed each frame), the mask PNGs, the overlay (PNGs or one GIF) and the
//! decision lines. A stop request (Ctrl-C, SIGTERM) is honoured between
//! frames: the current frame is finished and written, then every file is
//! closed cleanly — the GIF gets its trailer — so an interrupted run leaves
//! valid files. No output is touched before the first frame is tracked, so a
//! run that fails before it leaves an existing output as it was: the line
//! files (boxes, decisions, the stream) are created with their first frame's
//! line and grow frame by frame (`tail -f` works, a killed run keeps its
//! frames); the files that are only valid once complete (the GIF, the MP4,
//! COCO) are written as `NAME.partial` and renamed when closed.

use anyhow::{Context, Result};
use samosa_frames::FrameSource;
use samosa_geometry::BBox;
use samosa_io::PartialFile;
use samosa_tracker::{FrameResult, Tracker};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::overlay::{draw_overlay, mask_image};

/// One line of `--decisions`.
pub(crate) fn decision_line(r: &FrameResult) -> serde_json::Value {
    let b = |b: Option<BBox>| b.map(|b| [b.x, b.y, b.w, b.h]);
    serde_json::json!({
        "frame": r.frame_idx,
        "box": b(r.bbox),
        "candidate_iou": r.candidate_iou,
        "chosen": r.chosen,
        "object_score_logit": r.object_score_logit,
        "present": r.present,
        "predicted_box": b(r.predicted_box),
        "motion_score": r.choice.motion_score,
        "edrm_error": r.choice.error_flagged,
        "edrm_recovered": r.choice.recovered,
        "mp_box": r.choice.predicted_box.map(|b| b.xywh()),
        "memories": r.memories,
        "output_box": b(r.output_box),
    })
}

/// A text file written line by line, every write error naming the file.
pub(crate) struct Lines {
    path: PathBuf,
    /// Text held until the first line (a header).
    held: String,
    file: Option<LinesFile>,
}

enum LinesFile {
    /// At the path, created with the first line.
    Live(BufWriter<File>),
    /// As `NAME.partial`, renamed when closed.
    Whole(BufWriter<PartialFile>),
}

impl Lines {
    /// Lines that go to `path` as they come; the file is created with the first.
    pub(crate) fn create(path: &Path) -> Result<Self> {
        Ok(Self {
            path: path.to_path_buf(),
            held: String::new(),
            file: None,
        })
    }

    /// Lines of a file valid only when complete (a JSON document): written
    /// as `NAME.partial`, renamed into place by [`Lines::close`].
    pub(crate) fn create_whole(path: &Path) -> Result<Self> {
        let file =
            PartialFile::create(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            held: String::new(),
            file: Some(LinesFile::Whole(BufWriter::new(file))),
        })
    }

    /// A line written before the first [`Lines::line`] (a header): nothing
    /// is created for it alone.
    pub(crate) fn hold(&mut self, text: impl std::fmt::Display) {
        self.held.push_str(&format!("{text}\n"));
    }

    pub(crate) fn line(&mut self, text: impl std::fmt::Display) -> Result<()> {
        let err = || format!("writing {}", self.path.display());
        if self.file.is_none() {
            let f = File::create(&self.path)
                .with_context(|| format!("creating {}", self.path.display()))?;
            self.file = Some(LinesFile::Live(BufWriter::new(f)));
        }
        let held = std::mem::take(&mut self.held);
        let w: &mut dyn Write = match self.file.as_mut().expect("created above") {
            LinesFile::Live(w) => w,
            LinesFile::Whole(w) => w,
        };
        w.write_all(held.as_bytes())
            .and_then(|_| writeln!(w, "{text}"))
            .and_then(|_| w.flush())
            .with_context(err)
    }

    /// Flushes and closes the file; a whole file is renamed into place when
    /// `keep`, else removed.
    pub(crate) fn close(self, keep: bool) -> Result<()> {
        let err = || format!("writing {}", self.path.display());
        match self.file {
            None => Ok(()),
            Some(LinesFile::Live(w)) => w
                .into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_all())
                .with_context(err),
            Some(LinesFile::Whole(w)) => {
                let f = w
                    .into_inner()
                    .map_err(|e| e.into_error())
                    .with_context(err)?;
                if keep {
                    f.commit().with_context(err)?;
                }
                Ok(())
            }
        }
    }
}

/// The frame rate of an overlay drawn from a folder of frames (which has none).
pub const FOLDER_FPS: f64 = 25.0;

/// What `--overlay PATH` writes, by the name: `.gif`, `.mp4`, else a folder.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum OverlayKind {
    Folder,
    Gif,
    Mp4,
}

impl OverlayKind {
    pub(crate) fn of(path: &Path) -> Self {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("gif") => OverlayKind::Gif,
            Some("mp4") => OverlayKind::Mp4,
            _ => OverlayKind::Folder,
        }
    }
}

pub(crate) enum Overlay {
    Folder(PathBuf),
    Gif(Box<GifOverlay>),
    Mp4(Box<samosa_frames::H264Mp4Writer>),
}

/// The file is created up front (as `NAME.partial`); the encoder on the
/// first frame (it needs the size).
pub(crate) struct GifOverlay {
    path: PathBuf,
    file: Option<BufWriter<PartialFile>>,
    encoder: Option<gif::Encoder<BufWriter<PartialFile>>>,
    /// Hundredths of a second per frame.
    delay: u16,
}

impl Overlay {
    /// `path` as [`OverlayKind::of`] names it, shown at `fps` frames a second
    /// (a GIF rounds a frame's time to 10 ms, at least 20 ms: what players honour).
    pub(crate) fn create(path: &Path, fps: f64) -> Result<Self> {
        match OverlayKind::of(path) {
            OverlayKind::Gif => {
                let f = PartialFile::create(path)
                    .with_context(|| format!("creating {}", path.display()))?;
                Ok(Overlay::Gif(Box::new(GifOverlay {
                    path: path.to_path_buf(),
                    file: Some(BufWriter::new(f)),
                    encoder: None,
                    delay: (100.0 / fps).round().clamp(2.0, 65535.0) as u16,
                })))
            }
            OverlayKind::Mp4 => Ok(Overlay::Mp4(Box::new(
                samosa_frames::H264Mp4Writer::create(path, fps)?,
            ))),
            OverlayKind::Folder => {
                std::fs::create_dir_all(path)
                    .with_context(|| format!("creating {}", path.display()))?;
                Ok(Overlay::Folder(path.to_path_buf()))
            }
        }
    }

    pub(crate) fn add(&mut self, idx: usize, picture: image::RgbImage) -> Result<()> {
        match self {
            Overlay::Folder(dir) => {
                let p = dir.join(format!("{idx:05}.png"));
                picture
                    .save(&p)
                    .with_context(|| format!("writing {}", p.display()))?;
            }
            Overlay::Mp4(writer) => writer.add(&picture)?,
            Overlay::Gif(gif) => {
                let GifOverlay {
                    path,
                    file,
                    encoder,
                    delay,
                } = &mut **gif;
                let err = |p: &Path| format!("writing {}", p.display());
                let (w, h) = picture.dimensions();
                let (w16, h16) = match (u16::try_from(w), u16::try_from(h)) {
                    (Ok(a), Ok(b)) => (a, b),
                    _ => anyhow::bail!(
                        "{}: a GIF holds frames of at most 65535 x 65535 pixels, these are {w} x {h}; \
                         write the overlay as a folder of PNGs instead",
                        path.display()
                    ),
                };
                if encoder.is_none() {
                    let f = file
                        .take()
                        .expect("the file is there until the first frame");
                    let mut e = gif::Encoder::new(f, w16, h16, &[]).with_context(|| err(path))?;
                    e.set_repeat(gif::Repeat::Infinite)
                        .with_context(|| err(path))?;
                    *encoder = Some(e);
                }
                let mut frame = gif::Frame::from_rgb_speed(w16, h16, picture.as_raw(), 10);
                frame.delay = *delay;
                encoder
                    .as_mut()
                    .expect("set above")
                    .write_frame(&frame)
                    .with_context(|| err(path))?;
            }
        }
        Ok(())
    }

    /// Writes the GIF trailer or the MP4 index and flushes; a GIF or MP4
    /// without frames is removed (nothing to show, and an empty file is not one),
    /// as is every file when not `keep`.
    pub(crate) fn close(self, keep: bool) -> Result<()> {
        match self {
            Overlay::Gif(gif) => {
                let GifOverlay {
                    path,
                    file,
                    encoder,
                    ..
                } = *gif;
                let err = || format!("writing {}", path.display());
                match encoder {
                    Some(e) if keep => {
                        let f = e.into_inner().with_context(err)?;
                        f.into_inner()
                            .map_err(|e| e.into_error())
                            .and_then(PartialFile::commit)
                            .with_context(err)?;
                    }
                    // dropped: the temporary file is removed
                    _ => drop(file),
                }
            }
            Overlay::Mp4(writer) if keep => writer.finish()?,
            Overlay::Mp4(writer) => writer.discard(),
            Overlay::Folder(_) => {}
        }
        Ok(())
    }
}

/// Every file `samosa track` writes, open. Create it only after the paths
/// were checked ([`crate::outputs::Plan`]).
pub struct Sinks {
    out: Lines,
    masks: Option<PathBuf>,
    overlay: Option<Overlay>,
    decisions: Option<Lines>,
    /// `--record-stream`: the candidate stream's lines (the header written).
    stream: Option<Lines>,
    /// `--logits-out`: the folder of per-frame model outputs.
    logits: Option<PathBuf>,
}

impl Sinks {
    /// Creates the outputs: folders first (mask folder, overlay folder,
    /// parents), then the files, so a folder that cannot be made empties no file.
    pub fn create(
        out: &Path,
        masks: Option<&Path>,
        overlay: Option<(&Path, f64)>,
        decisions: Option<&Path>,
        stream: Option<(&Path, String)>,
        logits: Option<&Path>,
    ) -> Result<Self> {
        let stream_path = stream.as_ref().map(|(p, _)| *p);
        for p in [Some(out), overlay.map(|(p, _)| p), decisions, stream_path]
            .into_iter()
            .flatten()
        {
            crate::outputs::create_parent(p)?;
        }
        for d in [masks, logits].into_iter().flatten() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let overlay = overlay
            .map(|(p, fps)| Overlay::create(p, fps))
            .transpose()?;
        let decisions = decisions.map(Lines::create).transpose()?;
        let stream = match stream {
            Some((path, header)) => {
                let mut lines = Lines::create(path)?;
                lines.hold(header);
                Some(lines)
            }
            None => None,
        };
        Ok(Self {
            out: Lines::create(out)?,
            masks: masks.map(Path::to_path_buf),
            overlay,
            decisions,
            stream,
            logits: logits.map(Path::to_path_buf),
        })
    }

    fn write(
        &mut self,
        n: usize,
        frame: &image::RgbImage,
        line_box: BBox,
        r: &FrameResult,
        record: Option<&samosa_tracker::FrameRecord>,
    ) -> Result<()> {
        self.out.line(line_box)?;
        if let (Some(d), Some(rec)) = (&self.logits, record) {
            write_logits(&d.join(format!("{n:05}.safetensors")), rec)?;
        }
        if let Some(d) = self.decisions.as_mut() {
            d.line(decision_line(r))?;
        }
        if let (Some(s), Some(line)) = (self.stream.as_mut(), &r.stream) {
            s.line(serde_json::to_string(line)?)?;
        }
        if let Some(d) = &self.masks {
            let p = d.join(format!("{n:05}.png"));
            mask_image(frame.width(), frame.height(), &r.mask.pixels)
                .save(&p)
                .with_context(|| format!("writing {}", p.display()))?;
        }
        if let Some(o) = self.overlay.as_mut() {
            o.add(
                n,
                draw_overlay(frame, Some(&r.mask.pixels), r.bbox.as_ref()),
            )?;
        }
        Ok(())
    }

    /// Flushes and closes every file (the GIF gets its trailer); `keep`
    /// (at least one frame written) renames them into place, else they are
    /// removed and any older file of that name is left as it was.
    pub fn close(self, keep: bool) -> Result<()> {
        let Sinks {
            out,
            overlay,
            decisions,
            stream,
            ..
        } = self;
        // all closed even if one fails; the first failure is reported
        let results = [
            out.close(keep),
            decisions.map_or(Ok(()), |d| d.close(keep)),
            stream.map_or(Ok(()), |s| s.close(keep)),
            overlay.map_or(Ok(()), |o| o.close(keep)),
        ];
        results.into_iter().collect()
    }
}

/// One frame of `--logits-out`: the model's outputs for the chosen candidate, in
/// f32, as the memory bank stores them: `low_res` (mask logits `[1, 1, 256, 256]`
/// at 1024² input), `maskmem` (memory features `[1, 64, 64, 64]`) and `obj_ptr`
/// (`[1, 256]`). The transfer from the device happens here, once per frame.
fn write_logits(path: &Path, rec: &samosa_tracker::FrameRecord) -> Result<()> {
    let host = |t: &candle_core::Tensor| -> Result<candle_core::Tensor> {
        Ok(t.to_device(&candle_core::Device::Cpu)?
            .to_dtype(candle_core::DType::F32)?)
    };
    let out = &rec.output;
    let tensors: std::collections::HashMap<String, candle_core::Tensor> = [
        ("low_res", host(&out.low_res.unsqueeze(0)?.unsqueeze(0)?)?),
        ("maskmem", host(&out.memory_features)?),
        ("obj_ptr", host(&out.obj_ptr)?),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    candle_core::safetensors::save(&tensors, path)
        .with_context(|| format!("writing {}", path.display()))
}

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// Frames tracked and written.
    pub frames: usize,
    /// Whether `stop` ended it before the last frame.
    pub interrupted: bool,
}

/// Tracks `source` from `prompt` (each line the frame's output box: on the first
/// frame the given box, the OTB/LaSOT convention, or the mask's, in the method's
/// box convention, `output.*`), at most `max_frames` frames, writing each to `sinks`; `stop` is looked at after each frame. The files are closed
/// whatever happens, so that a failure on frame k leaves valid files of k frames.
#[allow(clippy::too_many_arguments)]
pub fn track_frames(
    tracker: &mut Tracker<'_>,
    source: &mut dyn FrameSource,
    prompt: &sam2::FramePrompt,
    max_frames: Option<usize>,
    mut sinks: Sinks,
    stop: &AtomicBool,
    mut on_frame: impl FnMut(&FrameResult),
) -> Result<Outcome> {
    let mut n = 0usize;
    let mut interrupted = false;
    let run = (|| -> Result<()> {
        while max_frames.is_none_or(|m| n < m) {
            if stop.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            let Some(frame) = source.next_frame()? else {
                break;
            };
            let r = if n == 0 {
                tracker.init(&frame.image, prompt)?
            } else {
                tracker.step(&frame.image)?
            };
            let line_box = r.output_box.unwrap_or(BBox::ZERO);
            let record = tracker.bank().get(r.frame_idx);
            sinks.write(n, &frame.image, line_box, &r, record)?;
            n += 1;
            on_frame(&r);
        }
        Ok(())
    })();
    let closed = sinks.close(n > 0);
    run?;
    closed?;
    Ok(Outcome {
        frames: n,
        interrupted,
    })
}

/// Installs the Ctrl-C handler (SIGINT, and SIGTERM and SIGHUP, which a
/// scheduler or a closed terminal sends): the first signal sets the returned
/// flag (the loop finishes the current frame and closes the files), a second
/// one stops at once with exit status 130. A handler that cannot be installed
/// leaves the signals as they are.
pub fn stop_on_ctrl_c() -> &'static AtomicBool {
    static STOP: AtomicBool = AtomicBool::new(false);
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        let _ = ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!(
                "\ninterrupted: finishing the current frame and closing the files (Ctrl-C again to stop at once)"
            );
        });
    });
    &STOP
}
