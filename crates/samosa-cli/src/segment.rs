//! `samosa segment`: one image, one prompt, one mask.

use crate::device::DeviceArg;
use crate::outputs::{Kind, Plan};
use crate::overlay::{draw_overlay, mask_image};
use crate::stdout::outln;
use anyhow::{Context, Result};
use sam2::{parse_variant, FramePrompt, PromptPoint, SegmentOptions};
use sam2_decoder::PointLabel;
use samosa_geometry::BBox;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Model checkpoint (SAM 2.1's `sam2.1_hiera_*.pt` or EdgeTAM's `edgetam.pt` as
    /// released, or `.safetensors`), or a model name (tiny, small, base_plus, large,
    /// edgetam) for `sam2.1_hiera_<name>.pt` / `edgetam.pt` in `./weights` or the user
    /// cache (`~/.cache/samosa`; `SAMOSA_WEIGHTS_DIR` overrides both), downloaded there
    /// and verified on first use (`samosa weights list` shows where each is).
    /// `seeded:<variant>[:<seed>]` builds the variant with the tests' seeded random
    /// weights (no download, meaningless masks).
    #[arg(long)]
    checkpoint: PathBuf,
    /// The model the checkpoint must be (tiny, small, base_plus, large, edgetam): it is
    /// detected from the tensor names and shapes, and a checkpoint of another is refused.
    #[arg(long)]
    variant: Option<String>,
    /// The image (JPEG or PNG).
    #[arg(long)]
    image: PathBuf,
    /// Box prompt in image pixels, `x,y,w,h` (top-left corner and size).
    #[arg(long = "box", value_name = "X,Y,W,H", allow_hyphen_values = true)]
    bbox: Option<String>,
    /// A click `x,y,label` (label 1 = object, 0 = background); repeatable.
    #[arg(long = "point", value_name = "X,Y,LABEL", allow_hyphen_values = true)]
    points: Vec<String>,
    /// Choose among the 3 candidate masks by predicted IoU even for a box prompt.
    #[arg(long)]
    multimask: bool,
    /// Keep small holes in the mask (the reference fills holes of up to 8 low-res pixels).
    #[arg(long)]
    no_fill_holes: bool,
    /// The mask, as a PNG of 0/255 at the image's size.
    #[arg(long)]
    out: PathBuf,
    /// The image with the mask and its box drawn over it.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Scores as JSON: candidate IoUs, object score logit, chosen index.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Where the model runs: `cpu`, `cuda` (`cuda:N` for the N-th GPU; a build
    /// with `--features cuda`) or `metal` (`metal:N`; `--features metal`).
    #[arg(long, default_value = "cpu", value_name = "cpu|cuda[:N]|metal[:N]")]
    device: DeviceArg,
    /// Numerics of the model's products: `f32`, `bf16` or `auto` (bf16 where the CPU
    /// runs it natively, else f32).
    #[arg(long, default_value = "auto", value_parser = crate::tracker_args::parse_precision_arg)]
    precision: crate::tracker_args::PrecisionArg,
}

pub fn parse_point(s: &str) -> Result<PromptPoint> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    anyhow::ensure!(parts.len() == 3, "--point {s:?}: expected x,y,label");
    let x: f64 = parts[0]
        .parse()
        .with_context(|| format!("--point {s:?}: x is not a number"))?;
    let y: f64 = parts[1]
        .parse()
        .with_context(|| format!("--point {s:?}: y is not a number"))?;
    let label = match parts[2] {
        "1" => PointLabel::Positive,
        "0" => PointLabel::Negative,
        other => {
            anyhow::bail!("--point {s:?}: label {other:?} must be 1 (object) or 0 (background)")
        }
    };
    Ok(PromptPoint { x, y, label })
}

pub fn run(args: Args) -> Result<()> {
    // the outputs are checked before the model runs (and none may be an input)
    Plan::new()
        .output("--out", &args.out, Kind::File)
        .output_opt("--overlay", args.overlay.as_deref(), Kind::File)
        .output_opt("--json", args.json.as_deref(), Kind::File)
        .input("--image", Some(&args.image))
        .input("--checkpoint", Some(&args.checkpoint))
        .check()?;
    let device = args.device.device()?;
    let bbox = args
        .bbox
        .as_deref()
        .map(|s| s.parse::<BBox>().map_err(|e| anyhow::anyhow!("--box: {e}")))
        .transpose()?;
    let points = args
        .points
        .iter()
        .map(|p| parse_point(p))
        .collect::<Result<Vec<_>>>()?;
    let prompt = FramePrompt {
        bbox,
        points,
        mask: None,
    };
    let image = samosa_frames::read_image(&args.image)?;
    prompt
        .validate(image.width(), image.height())
        .with_context(|| format!("prompt for {}", args.image.display()))?;
    let variant = match &args.variant {
        Some(v) => Some(parse_variant(v).with_context(|| {
            format!("--variant {v:?}: expected tiny, small, base_plus, large or edgetam")
        })?),
        None => None,
    };
    let mut model = match crate::tracker_args::seeded_checkpoint(&args.checkpoint)? {
        Some((seeded, seed)) => {
            if let Some(v) = variant.filter(|v| *v != seeded) {
                anyhow::bail!(
                    "--checkpoint {} names the {} variant but --variant asks for {}",
                    args.checkpoint.display(),
                    seeded.name(),
                    v.name()
                );
            }
            sam2::Sam2ImageModel::seeded(&sam2::Sam2Config::official(seeded), seed, &device)?
        }
        None => {
            let (checkpoint, variant) =
                crate::weights::resolve_checkpoint(&args.checkpoint, variant)?;
            crate::load_image_model(&checkpoint, variant, &device)?
        }
    };
    let precision = args.precision.resolve();
    crate::tracker_args::note_emulated_bf16(precision, &device);
    model.set_precision(precision);
    let opts = SegmentOptions {
        force_multimask: args.multimask,
        fill_hole_area: if args.no_fill_holes { 0 } else { 8 },
    };
    let res = model.segment(&image, &prompt, &opts, &device)?;
    for p in [Some(&args.out), args.overlay.as_ref(), args.json.as_ref()]
        .into_iter()
        .flatten()
    {
        crate::outputs::create_parent(p)?;
    }
    let (w, h) = (image.width(), image.height());
    mask_image(w, h, &res.mask.pixels)
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let mask_box = res.mask.bbox();
    if let Some(p) = &args.overlay {
        draw_overlay(&image, Some(&res.mask.pixels), mask_box.as_ref())
            .save(p)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let report = serde_json::json!({
        "image": args.image,
        "width": w,
        "height": h,
        "variant": model.config.variant.map(|v| v.name()),
        "precision": model.config.precision.name(),
        "multimask": res.multimask,
        "candidate_iou": res.candidate_iou,
        "single_mask_iou": res.single_mask_iou,
        "single_mask_stability": res.single_mask_stability,
        "chosen_index": res.chosen_index,
        "chosen_iou": res.chosen_iou,
        "object_score_logit": res.object_score_logit,
        "object_present": res.object_present(),
        "mask_area": res.mask.area(),
        "mask_box": mask_box.map(|b| b.xywh()),
    });
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    outln!(
        "mask {} ({} px, box {}), chosen {} with predicted IoU {:.3}, object score {:.3}",
        args.out.display(),
        res.mask.area(),
        mask_box
            .map(|b| b.to_string())
            .unwrap_or_else(|| "none".into()),
        res.chosen_index
            .map(|i| format!("candidate {i}"))
            .unwrap_or_else(|| "the single-mask output".into()),
        res.chosen_iou,
        res.object_score_logit
    );
    Ok(())
}
