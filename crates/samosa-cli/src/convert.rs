//! `samosa convert`: a checkpoint (`.pt` as released) to `.safetensors`.

use crate::stdout::outln;
use anyhow::{Context, Result};
use sam2::{Checkpoint, Sam2Config, Sam2VideoModel};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The checkpoint to read (`.pt` or `.safetensors`).
    input: PathBuf,
    /// Where to write the `.safetensors` file (default: beside the input).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let ckpt = Checkpoint::load(&args.input)?;
    let config = Sam2Config::official(ckpt.detect_variant()?);
    let expected = Sam2VideoModel::expected_tensors(&config)?;
    ckpt.check_keys(&config.label(), &expected, sam2::is_batch_norm_counter)?;
    let out = args
        .out
        .unwrap_or_else(|| args.input.with_extension("safetensors"));
    anyhow::ensure!(
        out != args.input,
        "--out {} would overwrite the input",
        out.display()
    );
    ckpt.save_safetensors(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    outln!(
        "{} ({}, {} tensors) -> {}",
        args.input.display(),
        config.label(),
        ckpt.tensors.len(),
        out.display()
    );
    Ok(())
}
