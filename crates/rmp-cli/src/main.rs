//! `rmp`: the command-line entry point. This file holds only the clap definition and the
//! dispatch; each subcommand lives in `rmp_cli::cmd::<name>`.

use clap::{Parser, Subcommand};
use rmp_cli::cmd;
use std::process::ExitCode;

/// rmp — a control runtime for the Segway RMP-100.
#[derive(Debug, Parser)]
#[command(name = "rmp", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Decode a candump log to JSON Lines, one object per frame, in SI units.
    Decode(cmd::decode::Args),
    /// Print a host → robot frame in cansend syntax.
    Encode(cmd::encode::Args),
    /// The dynamic model: linearisation about upright rest, eigenvalues.
    Model(cmd::model::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<ExitCode, Box<dyn std::error::Error>> = match cli.command {
        Command::Decode(args) => cmd::decode::run(args).map_err(Into::into),
        Command::Encode(args) => cmd::encode::run(args).map_err(Into::into),
        Command::Model(args) => cmd::model::run(args).map_err(Into::into),
    };
    result.unwrap_or_else(|e| {
        eprintln!("rmp: error: {e}");
        ExitCode::FAILURE
    })
}
