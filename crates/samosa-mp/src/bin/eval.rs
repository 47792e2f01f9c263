//! One-step evaluation of motion predictors on box trajectories; prints a
//! markdown table (mean IoU and mean centre error per noise level).
//!
//! `eval --data DIR --format lasot --holdout-every 10 --predictor cv
//!       --predictor authors=crates/samosa-mp/weights/samosa_mp_authors.pth --noise 0,0.03`

use anyhow::{bail, Context, Result};
use clap::Parser;
use samosa_mp::training::Track;
use samosa_mp::training::{evaluate, observed_boxes, Prediction, Scores};
use samosa_mp::{
    ConstantVelocity, ExtendedKalmanFilter, KalmanFilter, LearnedPredictor, MotionPredictor,
    ZeroMotion,
};
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    about = "One-step evaluation of motion predictors (see the samosa-mp docs for the protocol)"
)]
struct Args {
    /// Data set folder (or file, for otb-json); repeat with --format for several.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Format of each --data (lasot, antiuav410, antiuav-json, otb, otb-json, ...).
    #[arg(long, required = true)]
    format: Vec<String>,
    /// Score only every n-th sequence (indices 0, n, 2n, …): the held-out split of `train --val-every n`.
    #[arg(long)]
    holdout_every: Option<usize>,
    /// zero | cv | kf | ekf | NAME=WEIGHTS (.safetensors of ours, .pth of the authors).
    #[arg(long, required = true)]
    predictor: Vec<String>,
    /// Input jitter levels r, comma-separated (0 = clean).
    #[arg(long, default_value = "0", value_delimiter = ',')]
    noise: Vec<f64>,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write `seq,frame,x,y,w,h` for every scored frame of the first predictor
    /// at the first noise level (frame 0-based).
    #[arg(long)]
    predictions_out: Option<PathBuf>,
}

fn make_predictor(spec: &str) -> Result<Box<dyn MotionPredictor>> {
    Ok(match spec {
        "zero" => Box::new(ZeroMotion::default()),
        "cv" => Box::new(ConstantVelocity::default()),
        "kf" => Box::new(KalmanFilter::default()),
        "ekf" => Box::new(ExtendedKalmanFilter::default()),
        other => {
            let Some((name, path)) = other.split_once('=') else {
                bail!(
                    "unknown predictor '{other}' (expected zero, cv, kf, ekf or NAME=WEIGHTS_FILE)"
                );
            };
            let model = samosa_mp::load_weights(path.as_ref())?;
            Box::new(LearnedPredictor::new(name, &model)?)
        }
    })
}

fn main() -> Result<()> {
    let args = Args::parse();
    if args.data.len() != args.format.len() {
        bail!(
            "give one --format per --data ({} data, {} formats)",
            args.data.len(),
            args.format.len()
        );
    }
    for &r in &args.noise {
        if !(r.is_finite() && r >= 0.0) {
            bail!("--noise {r}: must be a finite level ≥ 0");
        }
    }
    let mut tracks: Vec<Track> = Vec::new();
    for (dir, fmt) in args.data.iter().zip(&args.format) {
        let format = fmt
            .parse()
            .map_err(|e| anyhow::anyhow!("--format {fmt}: {e}"))?;
        let mut t = samosa_mp::training::load_tracks(format, dir)
            .with_context(|| format!("loading {}", dir.display()))?;
        if let Some(n) = args.holdout_every {
            t = samosa_mp::training::split_every_nth(t, n).1;
        }
        tracks.extend(t);
    }
    let mut predictors = args
        .predictor
        .iter()
        .map(|s| make_predictor(s))
        .collect::<Result<Vec<_>>>()?;
    let observed: Vec<Vec<_>> = args
        .noise
        .iter()
        .map(|&r| observed_boxes(&tracks, r, args.seed))
        .collect();

    let mut header = String::from("| predictor | frames |");
    let mut rule = String::from("|---|---|");
    for r in &args.noise {
        header.push_str(&format!(" IoU r={r} | centre err r={r} |"));
        rule.push_str("---|---|");
    }
    println!("{header}\n{rule}");
    let mut preds: Vec<Prediction> = Vec::new();
    for (pi, p) in predictors.iter_mut().enumerate() {
        let mut row = String::new();
        let mut frames = 0;
        for (ni, obs) in observed.iter().enumerate() {
            let sink = (pi == 0 && ni == 0 && args.predictions_out.is_some()).then_some(&mut preds);
            let s: Scores = evaluate(p.as_mut(), &tracks, obs, sink);
            frames = s.frames;
            row.push_str(&format!(
                " {:.4} | {:.2} |",
                s.mean_iou, s.mean_centre_error
            ));
        }
        println!("| {} | {frames} |{row}", p.name());
    }
    if let Some(path) = &args.predictions_out {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(f, "seq,frame,x,y,w,h")?;
        for (i, t, b) in &preds {
            writeln!(
                f,
                "{},{t},{:.3},{:.3},{:.3},{:.3}",
                tracks[*i].name, b.x, b.y, b.w, b.h
            )?;
        }
    }
    Ok(())
}
