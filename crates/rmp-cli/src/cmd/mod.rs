//! One module per `rmp` subcommand: each has its clap `Args` and a `run` function.

pub mod bench;
pub mod bench_live;
pub mod bench_sweep;
pub mod bringup;
pub mod config;
pub mod decode;
pub mod decode_usb;
pub mod doctor;
pub mod encode;
pub mod identify;
pub mod log;
pub mod model;
pub mod model_lqr;
pub mod monitor;
pub mod plot;
pub mod replay;
pub mod run;
pub mod sim;
pub mod sim_usb;
pub mod sweep;
pub mod urdf;

use rmp_can::{Platform, PlatformBase, PlatformConfig};
use std::path::PathBuf;

/// Writes `text` to stdout and flushes it. A reader that went away (`rmp run --json | head`:
/// EPIPE) or any other write error ends the printing quietly instead of panicking like
/// `print!`: the run and its log are done by then, and the exit status stays the run's.
pub(crate) fn print_stdout(text: &str) {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|()| out.flush());
}

/// Why a `--platform` argument could not be used.
#[derive(Debug, thiserror::Error)]
pub enum PlatformArgError {
    /// Neither a built-in profile nor an existing file.
    #[error(
        "--platform {0}: unknown platform (built in: rmp100, rmp200 (aliases rmp50, rmp400); or the path of a TOML scale table)"
    )]
    Unknown(String),
    /// The file could not be read.
    #[error("--platform {path}: cannot read: {source}")]
    Read {
        /// The file named.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid platform table.
    #[error("--platform {path}: {source}")]
    Toml {
        /// The file named.
        path: PathBuf,
        /// What the TOML parser said (with line and column).
        source: Box<toml::de::Error>,
    },
    /// The table has an unusable value.
    #[error("--platform {path}: {source}")]
    Invalid {
        /// The file named.
        path: PathBuf,
        /// The field and what is wrong with it.
        source: rmp_can::Error,
    },
}

/// Resolves `--platform rmp100|rmp200|FILE.toml` to a scale table. A file holds a
/// [`PlatformConfig`]: `base = "rmp100"` plus any field overrides.
pub fn load_platform(arg: &str) -> Result<Platform, PlatformArgError> {
    if let Ok(base) = arg.parse::<PlatformBase>() {
        return Ok(base.platform());
    }
    let path = PathBuf::from(arg);
    if !path.exists() {
        return Err(PlatformArgError::Unknown(arg.to_string()));
    }
    let text = rmp_log::files::read_text(&path, rmp_log::files::PLATFORM).map_err(|source| {
        PlatformArgError::Read {
            path: path.clone(),
            source,
        }
    })?;
    let config: PlatformConfig =
        toml::from_str(&text).map_err(|source| PlatformArgError::Toml {
            path: path.clone(),
            source: Box::new(source),
        })?;
    config
        .build()
        .map_err(|source| PlatformArgError::Invalid { path, source })
}
