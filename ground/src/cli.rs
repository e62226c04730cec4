//! The `ptwl-ground` command line, parsed by clap. Kept apart from `main`
//! so tests and later subcommands share one definition.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// The PTWL ground console.
#[derive(Debug, Parser)]
#[command(name = "ptwl-ground", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Parse and validate a command script without sending anything; print
    /// each command as one canonical line, prefixed by its line number.
    Check(CheckArgs),
}

/// Arguments of `ptwl-ground check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The script to check (`.ptwl`, one command per line).
    pub file: PathBuf,
    /// Dither presets giving `dither NAME` its defaults
    /// [default: config/dither.toml, relative to the current directory].
    #[arg(long, value_name = "CONFIG")]
    pub dither: Option<PathBuf>,
    /// Gain profiles; when given, profile names are checked against it.
    #[arg(long, value_name = "CONFIG")]
    pub profiles: Option<PathBuf>,
    /// Print one JSON object per command (`{"line": N, "command": {...}}`)
    /// instead of text.
    #[arg(long)]
    pub json: bool,
}
