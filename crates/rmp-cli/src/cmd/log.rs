//! `rmp log summary|export|compress`: read a run log back, or shrink it.

use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use rmp_log::compress::{compress_log, compress_log_in_place};
use rmp_log::export::{cycle_table, write_csv};
use rmp_log::output::AtomicOutput;
use rmp_log::summary::LogSummary;
use rmp_log::{LogCompression, LogData, LogError, read_run};

/// How every `rmp log` tool (and `rmp plot`, `rmp replay`, `rmp identify`) finds a run's files.
pub const PARTS_HELP: &str = "\
A split run (run.log_split_mb / run.log_split_minutes) is written as parts RUN-0001.mcap,
RUN-0002.mcap, ... (each a complete MCAP file that also reads alone). Give any one part, or
the run's name (runs/RUN or runs/RUN.mcap), and every part of the run is read, in order, as
one log. A file is a part when its name ends in -NNNN.mcap and its rmp.part metadata says so;
any other file is read alone. `rmp log compress` compresses each part in place.";

/// Arguments of `rmp log`.
#[derive(Debug, Clone, clap::Args)]
#[command(after_help = PARTS_HELP)]
pub struct Args {
    /// What to do with the log.
    #[command(subcommand)]
    pub command: LogCommand,
}

/// `rmp log` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum LogCommand {
    /// Cycles, duration, period/jitter/compute time (median, p99, max), overruns, dropped log
    /// records, faults and channel counts. Reads logs cut short (kill -9) up to their last flush.
    Summary {
        /// The MCAP log (of a split run: any part, or the run's name).
        log: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// One row per cycle: pose, pitch, velocities, the command sent, the reference and (in
    /// simulation) the ground truth, joined by cycle index.
    Export {
        /// The MCAP log (of a split run: any part, or the run's name).
        log: PathBuf,
        /// Write CSV (the only format so far; required so others can be added).
        #[arg(long, required = true)]
        csv: bool,
        /// Output file (default: standard output).
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
    /// A copy with zstd chunks (virtual-time runs write uncompressed chunks; ~2.5x smaller, a JSON log of rmp 0.1 ~6x).
    /// Replaces LOG, atomically, unless `-o` names another file; a log that was cut short is
    /// only copied to another file.
    Compress {
        /// The MCAP log (of a split run: any part, or the run's name).
        log: PathBuf,
        /// Write the copy here instead of replacing LOG.
        #[arg(short, long, value_name = "FILE")]
        output: Option<PathBuf>,
    },
}

/// Tells on stderr where `data` was damaged or cut short (what was lost), `doing` what.
pub fn warn_damage(data: &LogData, doing: &str) {
    for d in &data.damage {
        eprintln!("rmp: warning: {}: {d}; skipped", data.path.display());
    }
    if !data.missing_parts.is_empty() {
        let list: Vec<String> = data.missing_parts.iter().map(u32::to_string).collect();
        eprintln!(
            "rmp: warning: {}: part(s) {} of the run missing; {doing}",
            data.path.display(),
            list.join(", ")
        );
    }
    if let Some(reason) = &data.stop_reason {
        eprintln!(
            "rmp: warning: {}: log cut short ({reason}); {doing}",
            data.path.display()
        );
    } else if !data.damage.is_empty() {
        eprintln!(
            "rmp: warning: {}: {} damaged stretch(es) skipped; {doing}",
            data.path.display(),
            data.damage.len()
        );
    }
}

/// Runs `rmp log`. A closed standard output (`rmp log export … | head`) ends quietly.
pub fn run(args: Args) -> Result<ExitCode, LogError> {
    match run_inner(args) {
        Err(LogError::Io { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => {
            Ok(ExitCode::SUCCESS)
        }
        other => other,
    }
}

fn run_inner(args: Args) -> Result<ExitCode, LogError> {
    match args.command {
        LogCommand::Summary { log, json } => {
            let data = read_run(&log)?;
            warn_damage(&data, "summarising what was readable");
            let summary = LogSummary::of(&data);
            let mut out = std::io::stdout().lock();
            let io = |source| LogError::Io {
                path: PathBuf::from("<stdout>"),
                source,
            };
            if json {
                let text = serde_json::to_string_pretty(&summary).map_err(|e| LogError::Io {
                    path: PathBuf::from("<stdout>"),
                    source: std::io::Error::other(e),
                })?;
                writeln!(out, "{text}").map_err(io)?;
            } else {
                write!(out, "{summary}").map_err(io)?;
            }
            Ok(ExitCode::SUCCESS)
        }
        LogCommand::Export {
            log,
            csv: _,
            output,
        } => {
            let data = read_run(&log)?;
            warn_damage(&data, "exporting what was readable");
            let table = cycle_table(&data);
            match output {
                Some(path) => {
                    // A temporary file renamed over PATH when complete: a full disk never
                    // leaves half a CSV in place of the old file.
                    let mut out = AtomicOutput::create(&path, "export")?;
                    let tmp = out.temp_path().to_path_buf();
                    let file = out.take_file().ok_or_else(|| LogError::Io {
                        path: tmp.clone(),
                        source: std::io::Error::other("no temporary file"),
                    })?;
                    write_csv(&table, BufWriter::new(file)).map_err(|source| LogError::Io {
                        path: tmp.clone(),
                        source,
                    })?;
                    out.commit()?;
                }
                None => {
                    let stdout = std::io::stdout().lock();
                    write_csv(&table, BufWriter::new(stdout)).map_err(|source| LogError::Io {
                        path: PathBuf::from("<stdout>"),
                        source,
                    })?;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        LogCommand::Compress { log, output } => {
            let parts = rmp_log::parts::run_parts(&log)?;
            if parts.len() > 1 && output.is_some() {
                return Err(LogError::Refused {
                    path: log,
                    why: format!(
                        "a split run ({} parts) is compressed in place, part by part: give no -o",
                        parts.len()
                    ),
                });
            }
            for part in parts {
                compress_one(part, output.clone())?;
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `rmp log compress` of one file.
fn compress_one(log: PathBuf, output: Option<PathBuf>) -> Result<(), LogError> {
    let report = match &output {
        Some(out) => compress_log(&log, out, LogCompression::Zstd)?,
        None => compress_log_in_place(&log, LogCompression::Zstd)?,
    };
    let written = output.as_ref().unwrap_or(&log);
    for d in &report.damage {
        eprintln!("rmp: warning: {}: {d}; skipped", log.display());
    }
    if let Some(reason) = &report.stop_reason {
        eprintln!(
            "rmp: warning: {}: log cut short ({reason}); copied what was readable",
            log.display()
        );
    }
    if report.skipped_records > 0 {
        eprintln!(
            "rmp: warning: {}: {} private or unknown records not copied",
            log.display(),
            report.skipped_records
        );
    }
    writeln!(
        std::io::stdout().lock(),
        "{}: {} messages, {} metadata records, {} attachments; {:.1} MB -> {:.1} MB (zstd chunks)",
        written.display(),
        report.messages,
        report.metadata,
        report.attachments,
        report.bytes_in as f64 / 1e6,
        report.bytes_out as f64 / 1e6
    )
    .map_err(|source| LogError::Io {
        path: PathBuf::from("<stdout>"),
        source,
    })?;
    Ok(())
}
