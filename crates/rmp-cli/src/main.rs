//! `rmp`: the command-line entry point. This file holds only the clap definition and the
//! dispatch; each subcommand lives in `rmp_cli::cmd::<name>`.

use clap::{CommandFactory, Parser, Subcommand};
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
    /// Grid and Monte-Carlo sweeps of closed-loop simulations: how often each controller holds
    /// over the robots and pushes of a spec, and where it fails (`merge`: combine shards).
    Sweep(cmd::sweep::Args),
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
    /// Check this host before a run: CAN interface, USB device, real-time limits, CPU governor,
    /// kernel, disk, clock, config file, ROS 2 domain. Each line PASS/WARN/FAIL with its fix.
    Doctor(cmd::doctor::Args),
    /// Write the man pages or a shell's completion script (the Debian package's build step).
    #[command(hide = true)]
    Generate {
        #[command(subcommand)]
        what: Generate,
    },
}

/// What `rmp generate` writes.
#[derive(Debug, Subcommand)]
enum Generate {
    /// The man pages (`rmp.1` and one per subcommand) into DIR.
    Man {
        /// The output directory.
        dir: std::path::PathBuf,
    },
    /// The completion script of SHELL on stdout.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
}

/// Runs `rmp generate`.
fn generate(what: Generate) -> Result<ExitCode, Box<dyn std::error::Error>> {
    match what {
        Generate::Man { dir } => {
            std::fs::create_dir_all(&dir)
                .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
            clap_mangen::generate_to(Cli::command(), &dir)
                .map_err(|e| format!("cannot write the man pages into {}: {e}", dir.display()))?;
        }
        Generate::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "rmp", &mut std::io::stdout());
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<ExitCode, Box<dyn std::error::Error>> = match cli.command {
        Command::Config(args) => cmd::config::run(args).map_err(Into::into),
        Command::Decode(args) => cmd::decode::run(args).map_err(Into::into),
        Command::Encode(args) => cmd::encode::run(args).map_err(Into::into),
        Command::Run(args) => cmd::run::run(*args).map_err(Into::into),
        Command::Bench(args) => cmd::bench::run(args).map_err(Into::into),
        Command::Sweep(args) => cmd::sweep::run(args).map_err(Into::into),
        Command::Sim(args) => cmd::sim::run(args).map_err(Into::into),
        Command::Model(args) => cmd::model::run(args).map_err(Into::into),
        Command::Log(args) => cmd::log::run(args).map_err(Into::into),
        Command::Identify(args) => cmd::identify::run(args).map_err(Into::into),
        Command::Plot(args) => cmd::plot::run(args).map_err(Into::into),
        Command::Replay(args) => cmd::replay::run(args).map_err(Into::into),
        Command::Monitor(args) => cmd::monitor::run(args).map_err(Into::into),
        Command::Bringup(args) => cmd::bringup::run(args).map_err(Into::into),
        Command::Urdf(args) => cmd::urdf::run(args).map_err(Into::into),
        Command::Doctor(args) => cmd::doctor::run(args).map_err(Into::into),
        Command::Generate { what } => generate(what),
    };
    result.unwrap_or_else(|e| {
        eprintln!("rmp: error: {e}");
        ExitCode::FAILURE
    })
}
