//! `samosa eval`: run a tracker over a benchmark, score result folders,
//! report the linear/nonlinear split, pack a TrackingNet submission.

pub mod run_loop;
mod slurm;

use crate::outputs::{Kind, Plan};
use crate::stdout::{out, outln};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args as ClapArgs, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use samosa_datasets::{load_dataset, DatasetFormat, Sequence};
use samosa_eval::frame_indicators;
use samosa_eval::{
    attribute_table, json_report, markdown_table, nonlinear_frame_share, per_sequence_table,
    write_plots, NonlinearThresholds, Protocol, Split,
};
use samosa_eval::{pending, ResultFormat, Shard};
use samosa_eval::{score_tracker, select, ScoreOptions};

use crate::progress;
use crate::tracker_args::TrackerArgs;

#[derive(ClapArgs)]
pub struct Args {
    #[command(subcommand)]
    command: EvalCommand,
}

#[derive(Subcommand)]
enum EvalCommand {
    /// Run a tracker over every sequence of a dataset: one result file per
    /// sequence, complete ones skipped (a killed run resumes), `--shard i/n` for clusters.
    Run(RunArgs),
    /// Write (and with --submit, submit) a Slurm job array for `eval run`: task
    /// k of --tasks N runs shard k/N into the one results folder, and a task run
    /// again resumes. Takes every option of `eval run` but --shard.
    Slurm(slurm::SlurmArgs),
    /// Per shard, which sequences of a results folder are done, partial or
    /// missing; exits non-zero while any is not done.
    Status(slurm::StatusArgs),
    /// Score one or more trackers' result folders and print a table in the paper's layout.
    Score(ScoreArgs),
    /// Report which videos of a dataset are nonlinear (the paper's "Performance in Nonlinear Scenes").
    Split(SplitArgs),
    /// Pack TrackingNet test results into the evaluation server's zip layout.
    TrackingnetZip(ZipArgs),
}

#[derive(ClapArgs)]
struct DatasetArgs {
    /// Dataset layout: lasot, lasot-test, otb, otb-json, trackingnet, got10k,
    /// antiuav410, antiuav-json, antiuav-json-rgb, dut-antiuav.
    #[arg(long)]
    dataset: DatasetFormat,
    /// Dataset root folder (or the JSON file for otb-json).
    #[arg(long)]
    root: PathBuf,
}

#[derive(ClapArgs)]
struct ScoreArgs {
    #[command(flatten)]
    data: DatasetArgs,
    /// Result folders as NAME=DIR (one file per sequence: NAME.txt, NAME.json or NAME/NAME_001.txt).
    #[arg(long, required = true, num_args = 1.., value_parser = parse_named_dir)]
    results: Vec<(String, PathBuf)>,
    /// Score all videos, or only the linear or nonlinear ones.
    #[arg(long, default_value = "all")]
    split: Split,
    /// Override the dataset's protocol: pytracking, trackingnet, antiuav, or
    /// got10k-toolkit (the GOT-10k toolkit's OTB / NfS / UAV123 / LaSOT experiments).
    #[arg(long)]
    protocol: Option<Protocol>,
    /// Also report the Anti-UAV challenge state accuracy (with its penalty term).
    #[arg(long)]
    state_accuracy: bool,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write success/precision plot PNGs into this folder.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Also print the per-attribute table (AUC, or Acc on Anti-UAV, per attribute).
    #[arg(long)]
    attributes: bool,
    /// Also print one table per tracker with a row per sequence (headline
    /// columns, FPS, frames missing).
    #[arg(long)]
    per_sequence: bool,
    /// Score result files shorter than their sequence, the missing frames
    /// counted as failures (each such sequence is named, with how many frames
    /// it lacks); without it a short result is an error.
    #[arg(long)]
    allow_partial: bool,
}

#[derive(ClapArgs)]
struct RunArgs {
    #[command(flatten)]
    data: DatasetArgs,
    #[command(flatten)]
    tracker: TrackerArgs,
    /// Folder receiving one result per sequence in the dataset's usual layout
    /// (NAME.txt; NAME.json for antiuav-json; NAME/NAME_001.txt for got10k),
    /// the seconds each frame took (NAME_time.txt beside it; NAME/NAME_time.txt
    /// for got10k; `eval score` reports frames/s from them) and the method
    /// configuration (config.toml).
    #[arg(long)]
    results: PathBuf,
    /// Only part i of n (0-based): sequence k of the name-sorted list belongs
    /// to part k mod n, e.g. `--shard $SLURM_ARRAY_TASK_ID/8`.
    #[arg(long, default_value = "0/1")]
    shard: Shard,
    /// Track only the first N frames of each sequence (a smoke run; such
    /// results are redone by a later run without it).
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
}

#[derive(ClapArgs)]
struct SplitArgs {
    #[command(flatten)]
    data: DatasetArgs,
    /// Print every video's nonlinear-frame share.
    #[arg(long)]
    list: bool,
}

#[derive(ClapArgs)]
struct ZipArgs {
    /// The TrackingNet TEST folder (anno/ and frames/).
    #[arg(long)]
    root: PathBuf,
    /// Folder of SEQUENCE.txt results.
    #[arg(long)]
    results: PathBuf,
    /// The zip file to write.
    #[arg(long)]
    out: PathBuf,
}

fn parse_named_dir(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, dir)) if !name.is_empty() && !dir.is_empty() => {
            Ok((name.to_string(), PathBuf::from(dir)))
        }
        _ => Err(format!("expected NAME=DIR, found {s:?}")),
    }
}

pub fn run(args: Args) -> Result<()> {
    match args.command {
        EvalCommand::Run(a) => run_tracker(a),
        EvalCommand::Slurm(a) => slurm::run(a),
        EvalCommand::Status(a) => slurm::status(a),
        EvalCommand::Score(a) => score(a),
        EvalCommand::Split(a) => split(a),
        EvalCommand::TrackingnetZip(a) => trackingnet_zip(a),
    }
}

fn load(data: &DatasetArgs) -> Result<Vec<samosa_datasets::Sequence>> {
    load_dataset(data.dataset, &data.root).with_context(|| {
        format!(
            "loading {} dataset from {}",
            data.dataset,
            data.root.display()
        )
    })
}

/// Refuses to mix configurations in one results folder: a resumed (or
/// another shard's) run must use the configuration the folder was started with.
fn check_config(dir: &Path, tracker: &TrackerArgs) -> Result<()> {
    let path = dir.join("config.toml");
    let existing = match samosa_io::read_text(&path, samosa_tracker::MAX_CONFIG_BYTES) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    // written whole (renamed into place), so an empty or cut file is damage
    if existing.trim().is_empty() {
        bail!(
            "{} is empty (a write cut off, e.g. by a full disk): the folder's results cannot be \
             told apart from another configuration's. Delete it only if every result there \
             comes from this run's options.",
            path.display()
        );
    }
    let ours = tracker.config_text()?;
    if ours != existing {
        let first = ours
            .lines()
            .zip(existing.lines().chain(std::iter::repeat("(nothing)")))
            .enumerate()
            .find(|(_, (a, b))| a != b)
            .map(|(i, (a, b))| format!("; line {}: this run's `{a}`, the folder's `{b}`", i + 1))
            .unwrap_or_default();
        bail!(
            "{} holds results of another configuration (checkpoint, hole filling or method: \
             {} differs from this run's{first}). Use another --results folder, or delete that \
             one to start over.",
            dir.display(),
            path.display()
        );
    }
    Ok(())
}

/// What `eval run` (for its shard) and `eval slurm` (for all) check before a
/// model loads: the options, the dataset, the frames of every pending
/// sequence, and that the results folder holds this configuration's results
/// or none.
struct RunPlan {
    seqs: Vec<Sequence>,
    method: samosa_tracker::MethodConfig,
    format: ResultFormat,
    /// Sequences of the shard without a complete result.
    pending_total: usize,
    /// Sequences of the shard.
    in_shard: usize,
}

fn plan_run(a: &RunArgs, shard: Shard) -> Result<RunPlan> {
    // wrong options are reported before the dataset or the model is loaded
    let method = a.tracker.method_config()?;
    if a.max_frames == Some(0) {
        bail!("--max-frames must be at least 1");
    }
    let seqs: Vec<Sequence> = load(&a.data)?
        .iter()
        .map(|s| run_loop::limit_frames(s, a.max_frames))
        .collect();
    let format = ResultFormat::for_dataset(a.data.dataset);
    let todo = pending(&seqs, &a.results, format, shard);
    let in_shard = (0..seqs.len()).filter(|k| shard.contains(*k)).count();
    for s in &todo {
        match (s.frames.first(), &s.video) {
            (None, None) => bail!(
                "sequence {} of {} has no images (an annotation-only layout); `eval run` needs the frames",
                s.name,
                a.data.root.display()
            ),
            (Some(first), _) if !first.is_file() => bail!(
                "sequence {}: its first frame {} does not exist (are the images beside the annotations?)",
                s.name,
                first.display()
            ),
            _ => {}
        }
    }
    check_config(&a.results, &a.tracker)?;
    let pending_total = todo.len();
    Ok(RunPlan {
        seqs,
        method,
        format,
        pending_total,
        in_shard,
    })
}

fn run_tracker(a: RunArgs) -> Result<()> {
    let RunPlan {
        seqs,
        method,
        format,
        pending_total,
        in_shard,
    } = plan_run(&a, a.shard)?;
    if pending_total == 0 {
        outln!(
            "nothing to do: all {in_shard} sequences of shard {} have complete results in {}",
            a.shard,
            a.results.display()
        );
        return Ok(());
    }
    let model = a.tracker.load_model()?;
    if !a.results.join("config.toml").is_file() {
        a.tracker.echo_config(&a.results)?;
    }
    eprintln!(
        "{}: {} of {in_shard} sequences to track (shard {}), method {} (preset {})",
        a.data.dataset,
        pending_total,
        a.shard,
        method.method.name(),
        method.preset
    );
    let summary = run_loop::run_dataset(
        &seqs,
        &a.results,
        format,
        a.shard,
        |s| a.tracker.build(&model, Some(s.num_frames())),
        true,
    )?;
    outln!(
        "{} sequences tracked, {} already complete -> {}",
        summary.written.len(),
        summary.skipped,
        a.results.display()
    );
    Ok(())
}

/// Every `NAME=DIR` of `--results` names an existing folder, and no NAME
/// comes twice (the report is keyed by name: one would hide the other).
fn check_result_names(results: &[(String, PathBuf)]) -> Result<()> {
    for (i, (name, dir)) in results.iter().enumerate() {
        if let Some((_, first)) = results[..i].iter().find(|(n, _)| n == name) {
            bail!(
                "--results: the name {name:?} is given twice ({} and {}); give each tracker its own name",
                first.display(),
                dir.display()
            );
        }
        if !dir.is_dir() {
            bail!("result folder of {name} does not exist: {}", dir.display());
        }
    }
    Ok(())
}

fn score(a: ScoreArgs) -> Result<()> {
    let mut plan = Plan::new()
        .output_opt("--json", a.json.as_deref(), Kind::File)
        .output_opt("--plots", a.plots.as_deref(), Kind::Folder)
        .input("--root", Some(&a.data.root))
        .input_folder("--root", &a.data.root);
    for (name, dir) in &a.results {
        plan = plan
            .input(&format!("--results {name}="), Some(dir))
            .input_folder(&format!("--results {name}="), dir);
    }
    plan.check()?;
    let seqs = load(&a.data)?;
    let mut opts = ScoreOptions::for_dataset(a.data.dataset);
    opts.split = a.split;
    opts.allow_partial = a.allow_partial;
    if let Some(p) = a.protocol {
        opts.protocol = p;
    }
    let selected = select(&seqs, &opts)?;
    check_result_names(&a.results)?;
    let bar = ProgressBar::new(a.results.len() as u64).with_style(
        ProgressStyle::with_template("scoring {pos}/{len} {msg}").expect("static template"),
    );
    let mut trackers = Vec::new();
    for (name, dir) in &a.results {
        bar.set_message(name.clone());
        trackers.push(score_tracker(&selected, name, dir, &opts)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    for t in &trackers {
        if !t.partial.is_empty() {
            let missing: usize = t.partial.values().sum();
            let list: Vec<String> = t
                .partial
                .iter()
                .map(|(s, n)| format!("{s} ({n})"))
                .collect();
            eprintln!(
                "warning: {}: {} results shorter than their sequence, {missing} missing frames \
                 scored as failures: {}",
                t.name,
                t.partial.len(),
                list.join(", ")
            );
        }
    }
    outln!(
        "{} ({} of {} videos, split {}, {} protocol)\n",
        a.data.dataset,
        selected.len(),
        seqs.len(),
        opts.split,
        opts.protocol
    );
    out!(
        "{}",
        markdown_table(opts.protocol, &trackers, a.state_accuracy)
    );
    let with_attributes = selected.iter().filter(|s| !s.attributes.is_empty()).count();
    let attributes_note = (with_attributes == 0).then(|| {
        format!(
            "no per-sequence attribute labels in this {} data (no per-attribute scores)",
            a.data.dataset
        )
    });
    match &attributes_note {
        Some(note) => outln!("\n{note}"),
        None if a.attributes => {
            outln!();
            out!("{}", attribute_table(opts.protocol, &trackers));
        }
        None => outln!(
            "\n{} attributes over {with_attributes} of {} videos (--attributes prints them; the JSON has them)",
            trackers.first().map_or(0, |t| t.per_attribute.len()),
            selected.len()
        ),
    }
    if a.per_sequence {
        outln!();
        out!("{}", per_sequence_table(opts.protocol, &trackers));
    }
    if let Some(path) = &a.json {
        let mut doc = json_report(a.data.dataset.name(), opts.protocol, opts.split, &trackers);
        if let (Some(note), Some(obj)) = (&attributes_note, doc.as_object_mut()) {
            obj.insert("attributes_note".into(), note.clone().into());
        }
        samosa_io::write_atomic(
            path,
            (serde_json::to_string_pretty(&doc)? + "\n").as_bytes(),
        )
        .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(dir) = &a.plots {
        let subtitle = format!(" on {}, {} videos", a.data.dataset, opts.split);
        for f in write_plots(dir, opts.protocol, &trackers, &subtitle)? {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}

fn split(a: SplitArgs) -> Result<()> {
    let seqs = load(&a.data)?;
    let th = NonlinearThresholds::default();
    let shares: Vec<(String, f64)> = seqs
        .iter()
        .map(|s| {
            (
                s.name.clone(),
                nonlinear_frame_share(&s.boxes, &s.visible, &th),
            )
        })
        .collect();
    let nonlinear = shares.iter().filter(|(_, f)| *f > th.video_share).count();
    if a.list {
        for (name, f) in &shares {
            let tag = if *f > th.video_share {
                "nonlinear"
            } else {
                "linear"
            };
            outln!("{name}\t{:.1}%\t{tag}", 100.0 * f);
        }
    }
    let mean = shares.iter().map(|(_, f)| f).sum::<f64>() / shares.len().max(1) as f64;
    // Which indicator fires, over all frames with a defined acceleration.
    let (mut defined, mut acc, mut angle, mut jerk) = (0usize, 0usize, 0usize, 0usize);
    for s in &seqs {
        for i in frame_indicators(&s.boxes, &s.visible)
            .iter()
            .filter(|i| i.acceleration.is_some())
        {
            defined += 1;
            acc += usize::from(i.acceleration.is_some_and(|a| a > th.acceleration));
            angle += usize::from(i.angle.is_some_and(|a| a > th.angle));
            jerk += usize::from(i.jerk.is_some_and(|j| j > th.jerk));
        }
    }
    let pct = |n: usize| 100.0 * n as f64 / defined.max(1) as f64;
    outln!(
        "{}: {nonlinear} of {} videos nonlinear ({:.1}%); mean nonlinear-frame share {:.1}%",
        a.data.dataset,
        seqs.len(),
        100.0 * nonlinear as f64 / seqs.len().max(1) as f64,
        100.0 * mean
    );
    outln!(
        "frames over a threshold: acceleration {:.1}%, angle deviation {:.1}%, jerk {:.1}% (of {defined} frames)",
        pct(acc),
        pct(angle),
        pct(jerk)
    );
    Ok(())
}

fn trackingnet_zip(a: ZipArgs) -> Result<()> {
    Plan::new()
        .output("--out", &a.out, Kind::File)
        .input("--root", Some(&a.root))
        .input_folder("--root", &a.root)
        .input("--results", Some(&a.results))
        .input_folder("--results", &a.results)
        .check()?;
    let seqs = load_dataset(DatasetFormat::TrackingNet, &a.root)
        .with_context(|| format!("loading TrackingNet from {}", a.root.display()))?;
    let n = samosa_eval::write_trackingnet_submission(&seqs, &a.results, &a.out)?;
    outln!("wrote {} ({n} sequences)", a.out.display());
    Ok(())
}
