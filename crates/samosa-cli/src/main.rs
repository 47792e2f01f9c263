//! `samosa`: track, segment, evaluate and benchmark from the command line.
//!
//! Each subcommand lives in its own module with an `Args` struct and a `run`.

use clap::{Parser, Subcommand};

mod eval;

#[derive(Parser)]
#[command(name = "samosa", version, about = "SAM 2.1 / SAMOSA object tracking in pure Rust")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the build's version and enabled devices.
    Info,
    /// Score trackers on benchmarks, split videos into linear/nonlinear.
    Eval(eval::Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info => {
            println!("samosa {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        Command::Eval(args) => eval::run(args),
    }
}
