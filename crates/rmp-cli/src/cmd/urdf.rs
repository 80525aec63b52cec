//! `rmp urdf [--config FILE]`: the robot's URDF on stdout, built from the config's `[robot]`
//! (rmp-model's [`rmp_model::urdf`]), with the base link named `[ros2] base_frame` and the
//! supports where `[sim.support]` puts them. The same text `rmp run --ros2` publishes on
//! `/robot_description`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::{Config, LoadError};

/// Arguments of `rmp urdf`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (see `rmp config print-default`); default: the built-in one (the
    /// RMP-100 of table 4.2).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The URDF of the configured robot.
pub fn robot_description(cfg: &Config) -> String {
    let support = &cfg.sim.support;
    let options = rmp_model::urdf::UrdfOptions {
        base_link: &cfg.ros2.base_frame,
        front_support_pitch_rad: support.front_pitch_rad,
        rear_support_pitch_rad: support.rear_pitch_rad,
        ..Default::default()
    };
    rmp_model::urdf::urdf(&cfg.robot, &options)
}

/// Runs `rmp urdf`.
pub fn run(args: Args) -> Result<ExitCode, LoadError> {
    let cfg = match &args.config {
        Some(file) => Config::load(file)?,
        None => Config::default(),
    };
    super::print_stdout(&robot_description(&cfg));
    Ok(ExitCode::SUCCESS)
}
