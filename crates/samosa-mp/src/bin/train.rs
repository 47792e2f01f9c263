//! Trains a motion predictor on box trajectories.
//!
//! `RAYON_NUM_THREADS=1 train --data tests/data/trajectories/lasot-train --format lasot
//!     --model lstm --loss mse+ciou --epochs 10 --batch 256 --lr 1e-3 --seed 0 --out mp.safetensors`
//!
//! Every `--val-every`-th sequence of each set is held out; validation runs each
//! epoch; the best epoch is written to `--out`, the last to `OUT.last.safetensors`
//! (what `--resume` continues from).

use anyhow::{bail, Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use samosa_mp::training::LossSpec;
use samosa_mp::training::{last_checkpoint_path, DataSet, TrainOptions, Trainer};
use samosa_mp::training::{split_every_nth, NoiseAugment};
use samosa_mp::{ModelConfig, ModelKind, Normalization};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Parser)]
#[command(about = "Train a motion predictor (LSTM or MLP) on box trajectories")]
struct Args {
    /// Data set folder (or file, for otb-json); repeat with --format for several.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Format of each --data: lasot, antiuav410, antiuav-json, otb, otb-json, ...
    #[arg(long, required = true)]
    format: Vec<String>,
    /// Sampling weight of each --data's windows (default 1 each).
    #[arg(long, value_delimiter = ',')]
    set_weight: Vec<f64>,
    #[arg(long, default_value = "lstm")]
    model: ModelKind,
    /// Past states k the model reads.
    #[arg(long, default_value_t = 5)]
    context: usize,
    #[arg(long, default_value_t = 4)]
    layers: usize,
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// scale-invariant or translate-oldest-centre (the authors').
    #[arg(long, default_value = "scale-invariant")]
    normalization: Normalization,
    /// mse+ciou | mse | iou | diou | ciou (any of mse and one box loss joined by +).
    #[arg(long, default_value = "mse+ciou")]
    loss: LossSpec,
    #[arg(long, default_value_t = 1.0)]
    lambda_mse: f64,
    /// Weight of the box loss (IoU, DIoU or CIoU).
    #[arg(long, alias = "lambda-ciou", default_value_t = 1.0)]
    lambda_box: f64,
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    #[arg(long, default_value_t = 256)]
    batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    #[arg(long, default_value_t = 1e-4)]
    weight_decay: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Hold out every n-th sequence of each set for validation.
    #[arg(long, default_value_t = 10)]
    val_every: usize,
    /// Probability that a training window's inputs are jittered.
    #[arg(long, default_value_t = 0.0)]
    noise_prob: f64,
    /// Largest jitter level r (drawn uniformly in [0, r] per jittered window).
    #[arg(long, default_value_t = 0.06)]
    noise_max: f64,
    /// Windows per epoch as a fraction of all training windows (a random subset each epoch).
    #[arg(long, default_value_t = 1.0)]
    epoch_fraction: f64,
    /// Jitter of the noisy validation figure.
    #[arg(long, default_value_t = 0.03)]
    val_noise: f64,
    /// At most this many validation windows per set (evenly spaced).
    #[arg(long, default_value_t = 50_000)]
    val_max_windows: usize,
    #[arg(long)]
    out: PathBuf,
    /// Continue from OUT.last.safetensors (same settings required).
    #[arg(long)]
    resume: bool,
    /// Free-form description of the training data for the weights' metadata.
    #[arg(long)]
    describe_data: Option<String>,
}

/// `antiuav410/train` rather than `train`: the folder, with its parent when the
/// folder is only a split name.
fn set_name(dir: &std::path::Path, fmt: &str) -> String {
    let last = dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| fmt.to_string());
    match (last.as_str(), dir.parent().and_then(|p| p.file_name())) {
        ("train" | "val" | "test", Some(parent)) => format!("{}/{last}", parent.to_string_lossy()),
        _ => last,
    }
}

fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn main() -> Result<()> {
    let a = Args::parse();
    if a.data.len() != a.format.len() {
        bail!(
            "give one --format per --data ({} data, {} formats)",
            a.data.len(),
            a.format.len()
        );
    }
    if !a.set_weight.is_empty() && a.set_weight.len() != a.data.len() {
        bail!("--set-weight needs one value per --data");
    }
    if a.batch == 0 || a.epochs == 0 || a.context == 0 || a.hidden == 0 || a.layers == 0 {
        bail!("--batch, --epochs, --context, --hidden and --layers must be positive");
    }
    if !(0.0..=1.0).contains(&a.noise_prob)
        || a.noise_max < 0.0
        || a.epoch_fraction <= 0.0
        || a.lr <= 0.0
    {
        bail!("--noise-prob must be in [0, 1]; --noise-max ≥ 0; --epoch-fraction and --lr > 0");
    }
    let mut sets = Vec::new();
    let mut described = Vec::new();
    for (i, (dir, fmt)) in a.data.iter().zip(&a.format).enumerate() {
        let format = fmt
            .parse()
            .map_err(|e| anyhow::anyhow!("--format {fmt}: {e}"))?;
        let tracks = samosa_mp::training::load_tracks(format, dir)
            .with_context(|| format!("loading {}", dir.display()))?;
        let n = tracks.len();
        let (train, val) = split_every_nth(tracks, a.val_every);
        let weight = a.set_weight.get(i).copied().unwrap_or(1.0);
        let name = set_name(dir, fmt);
        eprintln!(
            "{name} ({fmt}): {n} sequences, {} train / {} val, weight {weight}",
            train.len(),
            val.len()
        );
        described.push(format!(
            "{name} ({fmt}, {} train seqs, every {}th held out, weight {weight})",
            train.len(),
            a.val_every
        ));
        sets.push(DataSet {
            name,
            train,
            val,
            weight,
        });
    }
    let opts = TrainOptions {
        model: ModelConfig {
            kind: a.model,
            context: a.context,
            layers: a.layers,
            hidden: a.hidden,
            normalization: a.normalization,
        },
        loss: a.loss,
        lambda_mse: a.lambda_mse,
        lambda_box: a.lambda_box,
        epochs: a.epochs,
        batch: a.batch,
        lr: a.lr,
        weight_decay: a.weight_decay,
        seed: a.seed,
        augment: NoiseAugment {
            prob: a.noise_prob,
            max: a.noise_max,
        },
        epoch_fraction: a.epoch_fraction,
        val_noise: a.val_noise,
        val_max_windows: a.val_max_windows,
    };
    let mut trainer = Trainer::new(opts, &sets)?;
    eprintln!(
        "{} parameters; {} training windows; validation windows per set {:?}; {} threads",
        trainer.opts.model.parameter_count(),
        trainer.train_windows(),
        trainer.val_windows(),
        candle_core::utils::get_num_threads()
    );
    let last = last_checkpoint_path(&a.out);
    if a.resume {
        trainer
            .resume(&last)
            .with_context(|| format!("resuming from {}", last.display()))?;
        eprintln!(
            "resumed after epoch {} (best {:.4} at epoch {})",
            trainer.epoch, trainer.best_score, trainer.best_epoch
        );
    }
    let mut meta = BTreeMap::new();
    meta.insert(
        "training_data".into(),
        a.describe_data
            .clone()
            .unwrap_or_else(|| described.join("; ")),
    );
    meta.insert("commit".into(), git_commit());
    // A resumed run adds to the time and commits of the run it continues.
    let mut earlier_seconds = 0.0;
    if a.resume {
        let prev = samosa_mp::load_weights(&last)?.metadata;
        earlier_seconds = prev
            .get("training_seconds")
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(0.0);
        if let Some(c) = prev.get("commit").filter(|c| **c != meta["commit"]) {
            let joined = format!("{c} then {}", meta["commit"]);
            meta.insert("commit".into(), joined);
        }
    }
    let started = std::time::Instant::now();
    while trainer.epoch < a.epochs {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} windows {per_sec} eta {eta} {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("{}/{}", trainer.epoch + 1, a.epochs));
        let mut ema: Option<f64> = None;
        let report = trainer.run_epoch(|done, total, loss| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            let e = ema.map_or(loss, |e| 0.98 * e + 0.02 * loss);
            ema = Some(e);
            bar.set_message(format!("loss {e:.4}"));
        })?;
        bar.finish_and_clear();
        let val: Vec<String> = report
            .val
            .iter()
            .map(|s| format!("{} {:.4}/{:.4}", s.name, s.clean_iou, s.noisy_iou))
            .collect();
        let val_json: Vec<serde_json::Value> = report
            .val
            .iter()
            .map(|s| serde_json::json!({"set": s.name, "clean_iou": s.clean_iou, "noisy_iou": s.noisy_iou}))
            .collect();
        meta.insert(
            "validation".into(),
            serde_json::json!({"epoch": report.epoch, "sets": val_json}).to_string(),
        );
        meta.insert(
            "training_seconds".into(),
            format!("{:.0}", earlier_seconds + started.elapsed().as_secs_f64()),
        );
        eprintln!(
            "epoch {}: loss {:.5}, {:.0} windows/s, val IoU clean/noisy {}{}",
            report.epoch,
            report.train_loss,
            report.windows as f64 / report.seconds,
            val.join(", "),
            if report.is_best { " (best)" } else { "" }
        );
        if report.is_best {
            trainer.save(&a.out, &meta)?;
        }
        trainer.save(&last, &meta)?;
    }
    eprintln!(
        "best epoch {} (score {:.4}) in {}",
        trainer.best_epoch,
        trainer.best_score,
        a.out.display()
    );
    Ok(())
}
