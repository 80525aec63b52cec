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
    /// Print the default configuration, or check a config file.
    Config(cmd::config::Args),
    /// Decode a candump log to JSON Lines, one object per frame, in SI units.
    Decode(cmd::decode::Args),
    /// Print a host → robot frame in cansend syntax.
    Encode(cmd::encode::Args),
    /// Run the control runtime (default: simulator, Oriolo tracker, 1 m circle, 60 s).
    Run(Box<cmd::run::Args>),
    /// Benchmarks of the executor as reports: virtual-time speed, real-time jitter and latency.
    Bench(cmd::bench::Args),
    /// Run the virtual RMP (rmp-sim) on a CAN interface, paced in real time.
    Sim(cmd::sim::Args),
    /// The dynamic model: linearisation about upright rest, eigenvalues.
    Model(cmd::model::Args),
    /// Read a run log back: `summary`, `export --csv`.
    Log(cmd::log::Args),
    /// Fit the robot's inertial and friction parameters to its logs (e.g. of an
    /// `--trajectory excitation` run); `-o` writes a `[robot]` config.
    Identify(cmd::identify::Args),
    /// Plot a run log: path, control actions, pose, pitch (PNG or SVG).
    Plot(cmd::plot::Args),
    /// Re-run the logged controller on the logged status stream; exit 1 unless every command
    /// is bit-identical.
    Replay(cmd::replay::Args),
    /// A live decoded view of a CAN bus for bring-up (listens only).
    Monitor(cmd::monitor::Args),
    /// First time on a robot: listen and check, then measure every sign from the operator's
    /// hand steps and write the matching platform table (`-o FILE`).
    Bringup(cmd::bringup::Args),
    /// Print the robot's URDF (from `[robot]`), as `rmp run --ros2` publishes it on
    /// /robot_description.
    Urdf(cmd::urdf::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<ExitCode, Box<dyn std::error::Error>> = match cli.command {
        Command::Config(args) => cmd::config::run(args).map_err(Into::into),
        Command::Decode(args) => cmd::decode::run(args).map_err(Into::into),
        Command::Encode(args) => cmd::encode::run(args).map_err(Into::into),
        Command::Run(args) => cmd::run::run(*args).map_err(Into::into),
        Command::Bench(args) => cmd::bench::run(args).map_err(Into::into),
        Command::Sim(args) => cmd::sim::run(args).map_err(Into::into),
        Command::Model(args) => cmd::model::run(args).map_err(Into::into),
        Command::Log(args) => cmd::log::run(args).map_err(Into::into),
        Command::Identify(args) => cmd::identify::run(args).map_err(Into::into),
        Command::Plot(args) => cmd::plot::run(args).map_err(Into::into),
        Command::Replay(args) => cmd::replay::run(args).map_err(Into::into),
        Command::Monitor(args) => cmd::monitor::run(args).map_err(Into::into),
        Command::Bringup(args) => cmd::bringup::run(args).map_err(Into::into),
        Command::Urdf(args) => cmd::urdf::run(args).map_err(Into::into),
    };
    result.unwrap_or_else(|e| {
        eprintln!("rmp: error: {e}");
        ExitCode::FAILURE
    })
}
