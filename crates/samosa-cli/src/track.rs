//! `samosa track`: one object through a folder of frames or a video, from a box on
//! the first frame (several objects, prompts on any frame and backward runs: `multi`). Every output path is checked (and none may be an input)
//! before anything is read or created; the files are created once the model is
//! loaded. Boxes are written and flushed frame by frame, so an interrupted run
//! keeps every line written so far; Ctrl-C finishes the current frame, closes
//! every file (the GIF gets its trailer) and exits with status 130.

mod multi;
pub mod multi_outputs;
pub mod track_loop;

use crate::outputs::Kind;
use crate::stdout::outln;
use crate::tracker_args::TrackerArgs;
use anyhow::{Context, Result};
use sam2::FramePrompt;
use samosa_frames::open_source;
use samosa_geometry::BBox;
use std::path::{Path, PathBuf};

/// Where the frames come from and where the object is on the first one.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["frames", "video"])))]
#[command(group(clap::ArgGroup::new("init").required(true).args(["init_box", "init_gt", "prompts"])))]
pub struct InputArgs {
    /// A folder of JPEG/PNG frames, in natural order; `-` reads JPEG/PNG images
    /// from standard input and tracks each as it arrives, e.g. `ffmpeg -i
    /// rtsp://camera/stream -f image2pipe -c:v mjpeg - | samosa track --frames -
    /// ...` (with --prompts the stream is read whole first).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// A video (H.264 .mp4; other formats with the `ffmpeg` feature).
    #[arg(long)]
    video: Option<PathBuf>,
    /// The object's box on the first frame, `x,y,w,h` in pixels (a negative
    /// x or y is accepted as written: `--init-box -10,20,50,60`).
    #[arg(long, value_name = "X,Y,W,H", allow_hyphen_values = true)]
    init_box: Option<String>,
    /// Take the first frame's box from the first line of this ground-truth
    /// file (only that line is read).
    #[arg(long)]
    init_gt: Option<PathBuf>,
    /// Several objects and prompts on any frame: a JSON list of
    /// `{"frame": 0, "object": 1, "box": [x, y, w, h]}` or
    /// `{"frame": 5, "object": 1, "points": [[x, y, label], ...]}` (label 1
    /// object, 0 background) or `{"frame": 0, "object": 2, "mask": "m.png"}` (a
    /// binary PNG at frame size, relative to this file); frames count from 0. As
    /// given to SAM 2 before propagating, every prompt is a conditioning frame from
    /// that prompt alone, which the frames before it attend to; `"correct": true`
    /// makes a later prompt correct the tracked mask when the run reaches it.
    #[arg(long, value_name = "FILE.json")]
    prompts: Option<PathBuf>,
}

/// An opened input: the frames, the first frame's box and its prompt (checked
/// against the frame size).
pub struct Input {
    pub path: PathBuf,
    pub source: Box<dyn samosa_frames::FrameSource>,
    pub init: BBox,
    pub prompt: FramePrompt,
}

impl InputArgs {
    fn first_box(&self) -> Result<BBox> {
        if let Some(s) = &self.init_box {
            return s
                .parse::<BBox>()
                .map_err(|e| anyhow::anyhow!("--init-box: {e}"));
        }
        let path = self.init_gt.as_ref().expect("clap requires one of them");
        Ok(samosa_datasets::read_first_box(path)?)
    }

    pub fn open(&self) -> Result<Input> {
        let init = self.first_box()?;
        let path = self
            .frames
            .as_ref()
            .or(self.video.as_ref())
            .expect("clap requires one")
            .clone();
        let source = open_source(&path)?;
        let (w, h) = source.frame_size();
        let prompt = FramePrompt::from_box(init);
        prompt
            .validate(w, h)
            .with_context(|| format!("the first frame of {}", path.display()))?;
        Ok(Input {
            path,
            source,
            init,
            prompt,
        })
    }
}

/// `--out-format`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutFormat {
    /// `x,y,w,h` per frame.
    Xywh,
    /// `frame,object,x,y,w,h,score` per frame and object.
    Table,
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    tracker: TrackerArgs,
    #[command(flatten)]
    input: InputArgs,
    /// The boxes, laid out as --out-format says (one object: an `x,y,w,h` line per
    /// frame, `0,0,0,0` where it is judged absent; frame 0's line is the prompt box,
    /// as benchmarks want, unless `--set output.first_frame_box=mask`).
    #[arg(long)]
    out: PathBuf,
    /// `xywh`: an `x,y,w,h` line per frame in frame order (one object only; the
    /// default for one object); `table`: `frame,object,x,y,w,h,score` lines (the
    /// default for several objects).
    #[arg(long, value_enum, value_name = "xywh|table")]
    out_format: Option<OutFormat>,
    /// Write each frame's mask as a PNG into this folder.
    #[arg(long)]
    masks: Option<PathBuf>,
    /// Draw mask and box on each frame: an H.264 `.mp4`, a `.gif`, or a folder of
    /// PNGs (any other name).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Frames a second of an `.mp4` or `.gif` overlay [default: the input video's
    /// own rate; 25 for a folder of frames].
    #[arg(long, value_name = "FPS", value_parser = parse_fps)]
    overlay_fps: Option<f64>,
    /// Stop after this many frames (at least 1).
    #[arg(long, value_parser = clap::builder::TypedValueParser::map(clap::value_parser!(u64).range(1..), |n| n as usize))]
    max_frames: Option<usize>,
    /// Write each frame's decision as a JSON line: candidate IoUs, the chosen one,
    /// object score, presence, the motion predictor's box, EDRM's error/recovery.
    #[arg(long, value_name = "FILE.jsonl")]
    decisions: Option<PathBuf>,
    /// Propagate backward, from the latest prompted frame down to frame 0 (so a
    /// `--prompts` file must prompt a frame after 0).
    #[arg(long)]
    reverse: bool,
    /// Write one DAVIS-style palette PNG per frame into this folder (pixel value =
    /// object id; overlaps go to the higher logit).
    #[arg(long)]
    palette: Option<PathBuf>,
    /// Write a COCO dataset: an image per frame, a category per object, an RLE
    /// annotation per object and frame with a mask (`bbox` is the mask's box,
    /// `score` the probability that the object is there); pycocotools reads it.
    #[arg(long, value_name = "FILE.json")]
    coco: Option<PathBuf>,
    /// Record what the policies read on each frame (candidate masks, predicted
    /// IoUs, object score, the feature map where the masks lie) as a candidate
    /// stream that `samosa replay --stream` runs without the model.
    #[arg(long, value_name = "FILE.jsonl")]
    record_stream: Option<PathBuf>,
    /// Write each frame's model outputs for the chosen mask into this folder, one
    /// `NNNNN.safetensors` per frame (f32): `low_res` (the mask logits before hole
    /// filling), `maskmem` (the stored memory features), `obj_ptr` (the object
    /// pointer). For comparing runs or devices; frames whose memory the method
    /// did not keep are skipped.
    #[arg(long, value_name = "DIR")]
    logits_out: Option<PathBuf>,
}

/// The header line of `--record-stream`.
fn stream_header(
    w: u32,
    h: u32,
    model: &sam2::Sam2VideoModel,
    input: &Path,
    init: BBox,
    method: &samosa_tracker::MethodConfig,
) -> samosa_tracker::StreamHeader {
    let size = model.config().image_size;
    samosa_tracker::StreamHeader {
        format: samosa_tracker::STREAM_FORMAT.into(),
        image_size: [w, h],
        model_size: size,
        mask_size: size / 4,
        feature_size: size / 16,
        feature_dim: model.config().memory.attention.d_model,
        logits: [10.0, -9.0],
        palette: Vec::new(),
        source: Some(serde_json::json!({
            "recorded_from": input.display().to_string(),
            "prompt_box": init.xywh(),
            "method": method.method.name(),
            "preset": method.preset,
        })),
    }
}

/// `boxes.txt` → `boxes.config.toml` beside it.
fn config_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "track".into());
    out.with_file_name(format!("{stem}.config.toml"))
}

pub fn run(args: Args) -> Result<()> {
    if args.input.prompts.is_some()
        || args.reverse
        || args.palette.is_some()
        || args.coco.is_some()
        || args.out_format == Some(OutFormat::Table)
    {
        return multi::run(args);
    }
    // a wrong configuration is reported before anything is loaded
    let method = args.tracker.method_config()?;
    let config_echo = config_path(&args.out);
    // every output checked, none on an input, before anything is read or created
    crate::outputs::Plan::new()
        .output("--out", &args.out, Kind::File)
        .output("(the configuration echo)", &config_echo, Kind::File)
        .output_opt("--masks", args.masks.as_deref(), Kind::Folder)
        .output_opt(
            "--overlay",
            args.overlay.as_deref(),
            overlay_kind(args.overlay.as_deref()),
        )
        .output_opt("--decisions", args.decisions.as_deref(), Kind::File)
        .output_opt("--record-stream", args.record_stream.as_deref(), Kind::File)
        .output_opt("--logits-out", args.logits_out.as_deref(), Kind::Folder)
        .input("--init-gt", args.input.init_gt.as_deref())
        .input("--frames", args.input.frames.as_deref())
        .input("--video", args.input.video.as_deref())
        .input("--checkpoint", Some(&args.tracker.checkpoint))
        .input("--config", args.tracker.method.config.as_deref())
        .input("mp.weights", method.mp.weights.as_deref())
        .check()?;
    let Input {
        path: input,
        mut source,
        init,
        prompt,
    } = args.input.open()?;
    let input = &input;
    let model = args.tracker.load_model()?;
    let total = source
        .len()
        .map(|n| args.max_frames.map_or(n, |m| m.min(n)));
    let mut tracker = args.tracker.build(&model, total)?;
    let stop = track_loop::stop_on_ctrl_c();
    let stream = match &args.record_stream {
        Some(p) => {
            tracker.set_record_stream(true);
            let (w, h) = source.frame_size();
            let header = stream_header(w, h, &model, input, init, &method);
            Some((p.as_path(), serde_json::to_string(&header)?))
        }
        None => None,
    };
    // the outputs are created only now that the model is loaded: a run that
    // fails before its first frame leaves no files behind
    let sinks = track_loop::Sinks::create(
        &args.out,
        args.masks.as_deref(),
        args.overlay
            .as_deref()
            .map(|p| (p, overlay_fps(args.overlay_fps, source.as_ref()))),
        args.decisions.as_deref(),
        stream,
        args.logits_out.as_deref(),
    )?;
    let bar = crate::progress::Progress::new(
        &input.display().to_string(),
        "frames",
        total.map(|t| t as u64),
    );
    let started = std::time::Instant::now();
    let mut echo = None;
    let outcome = track_loop::track_frames(
        &mut tracker,
        source.as_mut(),
        &prompt,
        args.max_frames,
        sinks,
        stop,
        |r| {
            // the echo describes the files written, so it comes with the first frame
            if echo.is_none() {
                echo = Some(args.tracker.write_config(&config_echo));
            }
            bar.set_message(format!("object score {:+.2}", r.object_score_logit));
            bar.inc();
        },
    );
    let seconds = started.elapsed().as_secs_f64();
    bar.finish();
    let outcome = outcome?;
    if let Some(written) = echo {
        written?;
    }
    // nothing was written: an older --out is as it was
    if outcome.frames == 0 {
        if outcome.interrupted {
            return Err(crate::Interrupted("interrupted before the first frame".into()).into());
        }
        anyhow::bail!("{}: no frames", input.display());
    }
    // decoding, the model and the outputs, from the first frame read to the last
    // file written (the model's loading excluded)
    let written = format!(
        "{} frames tracked ({}, preset {}) in {seconds:.1} s, {:.2} frames/s -> {} (configuration: {})",
        outcome.frames,
        method.method.name(),
        method.preset,
        outcome.frames as f64 / seconds.max(1e-9),
        args.out.display(),
        config_echo.display()
    );
    if outcome.interrupted {
        return Err(crate::Interrupted(format!(
            "interrupted: {written}; every file is complete up to that frame"
        ))
        .into());
    }
    outln!("{written}");
    Ok(())
}

/// `--overlay x.gif` or `x.mp4` is a file, anything else a folder of PNGs.
fn overlay_kind(path: Option<&Path>) -> Kind {
    match path.map(track_loop::OverlayKind::of) {
        Some(track_loop::OverlayKind::Gif | track_loop::OverlayKind::Mp4) => Kind::File,
        _ => Kind::Folder,
    }
}

/// `--overlay-fps`: a positive frame rate.
fn parse_fps(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(f) if f.is_finite() && (0.1..=1000.0).contains(&f) => Ok(f),
        _ => Err(format!(
            "{s:?} is not a frame rate (0.1 to 1000 frames a second)"
        )),
    }
}

/// The overlay's frame rate: `--overlay-fps`, else the video's, else [`track_loop::FOLDER_FPS`].
fn overlay_fps(arg: Option<f64>, source: &dyn samosa_frames::FrameSource) -> f64 {
    arg.or_else(|| source.frame_rate().filter(|r| (0.1..=1000.0).contains(r)))
        .unwrap_or(track_loop::FOLDER_FPS)
}
