//! `samosa replay`: a method's policies (mask choice, motion predictor, EDRM,
//! TAMB or SAMURAI's memory rule) on a scripted candidate stream instead of the
//! SAM model, one decision line per frame. Streams come from
//! `samosa track --record-stream` or `tools/make_stream.py`; the decisions have
//! the keys of `tools/published_replay.py`, which runs the published code on the
//! same stream.

use crate::outputs::{Kind, Plan};
use crate::stdout::outln;
use crate::tracker_args::MethodArgs;
use anyhow::{Context, Result};
use samosa_tracker::{parse_stream, Replay};
use std::io::Write;
use std::path::PathBuf;

/// The most bytes of a candidate stream (a recorded frame is about 2 KB).
const MAX_STREAM_BYTES: u64 = 2 << 30;

#[derive(clap::Args)]
pub struct Args {
    /// The candidate stream (JSON lines: a header, then one line per frame).
    #[arg(long, value_name = "STREAM.jsonl")]
    stream: PathBuf,
    #[command(flatten)]
    method: MethodArgs,
    /// One JSON line per frame: chosen candidate, motion predictor's box (model
    /// space), EDRM error and recovery, memory frames, presence, output box.
    #[arg(long, value_name = "OUT.jsonl")]
    decisions: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let method = args.method.resolve()?;
    Plan::new()
        .output("--decisions", &args.decisions, Kind::File)
        .input("--stream", Some(&args.stream))
        .input("--config", args.method.config.as_deref())
        .input("mp.weights", method.mp.weights.as_deref())
        .check()?;
    let text = samosa_io::read_text(&args.stream, MAX_STREAM_BYTES)
        .with_context(|| format!("--stream {}", args.stream.display()))?;
    let (header, frames) =
        parse_stream(&text).with_context(|| format!("{}", args.stream.display()))?;
    anyhow::ensure!(
        !frames.is_empty(),
        "{}: the stream has no frames",
        args.stream.display()
    );
    let mut replay = Replay::new(&method, &header, Some(frames.len()))
        .with_context(|| format!("{}", args.stream.display()))?;
    if let Some(dir) = args
        .decisions
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // renamed into place when complete: a failed replay leaves an older file as it was
    let mut out = std::io::BufWriter::new(
        samosa_io::PartialFile::create(&args.decisions)
            .with_context(|| format!("creating {}", args.decisions.display()))?,
    );
    for f in &frames {
        let d = replay
            .frame(f)
            .with_context(|| format!("{}", args.stream.display()))?;
        writeln!(out, "{}", serde_json::to_string(&d)?)?;
    }
    out.into_inner()
        .map_err(|e| e.into_error())
        .and_then(samosa_io::PartialFile::commit)
        .with_context(|| format!("writing {}", args.decisions.display()))?;
    outln!(
        "{} frames replayed ({}, preset {}) -> {}",
        frames.len(),
        method.method.name(),
        method.preset,
        args.decisions.display()
    );
    Ok(())
}
