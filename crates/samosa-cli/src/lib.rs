//! `samosa`: track, segment, evaluate and benchmark from the command line.
//! The binary (`src/main.rs`) calls [`main`]; the tests call the binary, or the
//! pieces public here: the frame loop and its files ([`track::track_loop`],
//! [`track::multi_outputs`]), a benchmark's loop ([`eval::run_loop`]), the
//! output check ([`outputs`]), progress lines ([`progress`]).
//!
//! Each subcommand lives in its own module with an `Args` struct and a `run`.

use clap::{Parser, Subcommand};

mod bench;
mod convert;
mod device;
pub mod eval;
mod info;
pub mod outputs;
pub mod overlay;
pub mod progress;
mod replay;
mod segment;
mod stdout;
pub mod track;
// the frame loop's files, also used by the multi-object outputs (and their tests)
use track::track_loop;
mod tracker_args;
mod weights;

#[derive(Parser)]
#[command(
    name = "samosa",
    version,
    about = "SAM 2.1 / SAMOSA object tracking in pure Rust"
)]
struct Cli {
    /// Threads the model uses (default: every core; the same as RAYON_NUM_THREADS).
    #[arg(long, global = true, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..))]
    threads: Option<u16>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the version, the CPU and the kernels it runs, what `--precision auto`
    /// picks here, the threads, and the devices and models this build has.
    Info,
    /// Score trackers on benchmarks, split videos into linear/nonlinear.
    Eval(eval::Args),
    /// Track objects through a folder of frames or a video: one from a box on the
    /// first frame, or several from prompts (boxes, clicks, masks) on any frame,
    /// forward or backward.
    Track(Box<track::Args>),
    /// Run a method's policies on a recorded or scripted candidate stream (no model).
    Replay(replay::Args),
    /// Time a method per frame (per part of the track step) and report peak memory.
    Bench(bench::Args),
    /// Segment one image from a box and/or clicks.
    Segment(segment::Args),
    /// Print the effective tracker configuration (a preset with a file and overrides) as TOML.
    Config(tracker_args::MethodArgs),
    /// Convert a checkpoint (.pt as released) to .safetensors.
    Convert(convert::Args),
    /// Download or list the official checkpoints (SAM 2.1, EdgeTAM).
    Weights(weights::Args),
}

/// A run stopped by Ctrl-C after closing its files: printed as it is, exit status 130.
#[derive(Debug)]
pub(crate) struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// The chain of causes of `e` joined by `": "`, each said once: a cause whose
/// text its parent already ends with (`Is a directory: Is a directory`) is
/// dropped. No backtrace, whatever `RUST_BACKTRACE` says.
fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = without_backtrace(&cause.to_string());
        if text.is_empty() || out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// `text` up to a rendered backtrace (candle appends one to its errors when
/// `RUST_BACKTRACE` is set): from the first line shaped like a frame (`  0: name`).
fn without_backtrace(text: &str) -> String {
    let is_frame = |l: &str| {
        let t = l.trim_start();
        let digits = t.bytes().take_while(u8::is_ascii_digit).count();
        digits > 0 && t[digits..].starts_with(": ") && l.starts_with(' ')
    };
    let kept: Vec<&str> = text
        .lines()
        .take_while(|l| !is_frame(l) && l.trim() != "Stack backtrace:")
        .collect();
    kept.join("\n").trim_end().to_string()
}

/// Runs the command line; errors are printed as their chain of causes,
/// without a backtrace.
pub fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<Interrupted>() {
            Some(i) => {
                eprintln!("{i}");
                std::process::ExitCode::from(130)
            }
            None => {
                eprintln!("error: {}", error_text(&e));
                std::process::ExitCode::FAILURE
            }
        },
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if let Some(n) = cli.threads {
        // read by rayon's global pool and by candle, neither started yet
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    }
    match cli.command {
        Command::Track(args) => track::run(*args),
        Command::Bench(args) => bench::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Segment(args) => segment::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Config(args) => tracker_args::print_config(args),
        Command::Weights(args) => weights::run(args),
        Command::Info => info::run(),
        Command::Eval(args) => eval::run(args),
    }
}

/// Loads the image model, with a message that says what to download when the
/// checkpoint is not there.
pub(crate) fn load_image_model(
    checkpoint: &std::path::Path,
    variant: Option<sam2::Variant>,
    device: &candle_core::Device,
) -> anyhow::Result<sam2::Sam2ImageModel> {
    if !checkpoint.exists() {
        let c = sam2::checkpoint_info(variant.unwrap_or(sam2::Variant::Tiny));
        anyhow::bail!(
            "no checkpoint at {}.\nDownload {} ({}) with `samosa weights fetch {}` \
             (into the user cache; or pass `--checkpoint {}`, which downloads it on first use), \
             or see weights/README.md for the other variants, their second source and where \
             to put them.",
            checkpoint.display(),
            c.file_name,
            c.url,
            c.variant.name(),
            c.variant.name()
        );
    }
    let spinner = progress::Spinner::start(format!("loading {}", checkpoint.display()));
    let model = sam2::Sam2ImageModel::from_checkpoint(checkpoint, variant, device);
    spinner.done();
    Ok(model?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_are_said_once_without_backtraces() {
        let io = std::io::Error::other("Is a directory");
        let e = anyhow::Error::new(io).context("reading x.jpg: Is a directory");
        assert_eq!(error_text(&e), "reading x.jpg: Is a directory");
        let e = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_text(&e), "outer: inner");
        let e = anyhow::anyhow!(
            "damaged pickle\n   0: candle_core::error::Error::bt\n             at src/x.rs:1"
        )
        .context("x.pt");
        assert_eq!(error_text(&e), "x.pt: damaged pickle");
        // messages of several lines keep them
        let e = anyhow::anyhow!("x.pt: 2 missing keys\n  3 wrong shapes: a, b");
        assert_eq!(
            error_text(&e),
            "x.pt: 2 missing keys\n  3 wrong shapes: a, b"
        );
    }
}
