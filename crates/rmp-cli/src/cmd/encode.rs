//! `rmp encode`: print a host → CU frame in `cansend` syntax (`413#00C9005300000000`), so a
//! robot can be driven from a shell with can-utils.

use super::{PlatformArgError, load_platform};
use rmp_can::{Command, ConfigCommand, Conversion, RmpMessage, Shutdown};
use std::io::Write;
use std::process::ExitCode;

/// Arguments of `rmp encode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which frame to encode.
    #[command(subcommand)]
    pub frame: Frame,
}

/// The frames `rmp encode` produces.
#[derive(Debug, clap::Subcommand)]
pub enum Frame {
    /// A 0x413 motion/configuration command.
    Command(CommandArgs),
    /// A 0x412 shutdown: the CU cuts motor power at once (a balancing robot falls).
    Shutdown,
}

/// Arguments of `rmp encode command`.
#[derive(Debug, clap::Args)]
pub struct CommandArgs {
    /// Forward velocity, m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub velocity: f64,
    /// Turn rate, rad/s, counter-clockwise (left) positive.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub turn: f64,
    /// Configuration command, e.g. `reset-integrators=all`, `operational-mode=balance`,
    /// `gain-schedule=tall`, `max-velocity-scale=8`, `current-limit-scale=256`.
    #[arg(long, default_value = "none")]
    pub config: ConfigCommand,
    /// Scale table: rmp100, rmp200, or a TOML file.
    #[arg(long, default_value = "rmp100")]
    pub platform: String,
}

/// Errors of `rmp encode`.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// `--platform` could not be used.
    #[error(transparent)]
    Platform(#[from] PlatformArgError),
    /// Writing to stdout failed.
    #[error("writing to stdout: {0}")]
    Write(#[from] std::io::Error),
}

/// Runs `rmp encode`: the frame goes to stdout; a saturated or non-finite input is reported on
/// stderr (the frame still carries the saturated value, or 0 for NaN/inf).
pub fn run(args: Args) -> Result<ExitCode, EncodeError> {
    let line = match args.frame {
        Frame::Shutdown => Shutdown.to_raw().to_string(),
        Frame::Command(c) => {
            let platform = load_platform(&c.platform)?;
            let encoded = Command::new(c.velocity, c.turn)
                .with_config(c.config)
                .encode(&platform);
            let report =
                |axis: &str, value: f64, unit: &str, conv: Conversion, counts: i16| match conv {
                    Conversion::InRange => {}
                    Conversion::Saturated => eprintln!(
                        "rmp encode: warning: {axis} {value} {unit} is beyond the CU limit; \
                         saturated to {counts} counts"
                    ),
                    Conversion::NonFinite => eprintln!(
                        "rmp encode: warning: {axis} {value} is not a finite number; sent as 0"
                    ),
                };
            report(
                "--velocity",
                c.velocity,
                "m/s",
                encoded.velocity,
                encoded.frame.velocity_counts,
            );
            report(
                "--turn",
                c.turn,
                "rad/s",
                encoded.turn,
                encoded.frame.turn_counts,
            );
            encoded.to_raw().to_string()
        }
    };
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
