//! `rmp config print-default` (a complete commented TOML of every setting) and
//! `rmp config check FILE` (parse and validate; errors name the file, line and field).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::{Config, LoadError, comments};

/// Arguments of `rmp config`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do.
    #[command(subcommand)]
    pub action: Action,
}

/// `rmp config` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Print every setting with its default value and a comment.
    PrintDefault,
    /// Parse and validate a config file.
    Check {
        /// The TOML file.
        file: PathBuf,
    },
}

/// Runs `rmp config`.
pub fn run(args: Args) -> Result<ExitCode, LoadError> {
    match args.action {
        Action::PrintDefault => {
            super::print_stdout(&comments::print_default());
            Ok(ExitCode::SUCCESS)
        }
        Action::Check { file } => {
            Config::load(&file)?;
            super::print_stdout(&format!("{}: ok\n", file.display()));
            Ok(ExitCode::SUCCESS)
        }
    }
}
