//! `rmp replay LOG`: re-runs the logged controller on the logged status stream and checks
//! that every command comes out bit-identical to the one logged.
//!
//! The log holds everything the control path saw: the configuration (`rmp.run` metadata), every
//! received frame with its cycle (`/can/rx`), the arming events (`/events`) and every command
//! with who decided it (`/rmp/command`). Replay rebuilds the control path from the logged
//! configuration and drives it the way the executor does, cycle by cycle:
//!
//! ```text
//! frames of cycle k → StatusAssembler (the last set completed in k is the fresh one)
//!   → ControlPath::observe(k · period, status)          (every fresh set)
//!   → ControlPath::arm()                                 (if the robot was armed in k)
//!   → ControlPath::control(obs)   compare with the log   (if the logged source is `controller`)
//!   → StatusAssembler::rebase_integrators(mask)          (if k sent config command 50)
//! ```
//!
//! Any difference in the velocity/turn command (before and after the safety filter, compared
//! by their IEEE-754 bits) or in the 0x413 counts is a mismatch, and the exit status is 1.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;

use rmp_can::{Command, RawFrame, ResetIntegrators, StatusAssembler};
use serde::Serialize;

use crate::config::{Config, ConfigError};
use rmp_log::{CommandRecord, CommandSource, LogData, LogError, read_run};

/// Configuration command id of "reset integrators" (docs/protocol.md, table 5.2).
const CONFIG_RESET_INTEGRATORS: u16 = 50;

/// Arguments of `rmp replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The MCAP log of a run (a split run's: any part, or the run's name; all parts are
    /// replayed, in order).
    pub log: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Most mismatches listed in the report.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub max_listed: usize,
}

/// Why a replay could not be attempted.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The log lacks what replay needs.
    #[error("{path}: cannot replay: {what}", path = .path.display())]
    Missing {
        /// The log.
        path: PathBuf,
        /// What is missing.
        what: String,
    },
    /// The logged configuration does not load with this build.
    #[error("{path}: logged configuration: {source}", path = .path.display())]
    Config {
        /// The log.
        path: PathBuf,
        /// The configuration error (boxed: it is large and this path is cold).
        source: Box<ConfigError>,
    },
    /// The control path could not be built from the logged configuration.
    #[error("{path}: cannot build the logged control path: {message}", path = .path.display())]
    Build {
        /// The log.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// One command that did not come out the same.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mismatch {
    /// Executor cycle.
    pub cycle: u64,
    /// What differs (`v_cmd_m_s`, `omega_ctrl_rad_s`, `velocity_counts`, `fault`, …).
    pub field: &'static str,
    /// The logged value (NaN when the log had a fault instead).
    pub logged: f64,
    /// The replayed value (NaN when replay faulted).
    pub replayed: f64,
    /// Extra explanation.
    pub note: String,
}

/// What a replay found.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The log.
    pub log: String,
    /// Controller replayed.
    pub controller: String,
    /// Cycles walked.
    pub cycles: u64,
    /// Status sets assembled from the logged frames.
    pub status_sets: u64,
    /// Controller commands compared.
    pub compared: u64,
    /// Mismatches in total.
    pub mismatch_count: u64,
    /// The first mismatches (up to `max_listed`).
    pub mismatches: Vec<Mismatch>,
    /// Warnings that make the comparison less than complete (dropped records, a cut-short log).
    pub warnings: Vec<String>,
    /// Every compared command was bit-identical.
    pub identical: bool,
}

impl fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for w in &self.warnings {
            writeln!(f, "warning: {w}")?;
        }
        writeln!(
            f,
            "replayed {} on {}: {} cycles, {} status sets, {} controller commands compared",
            self.controller, self.log, self.cycles, self.status_sets, self.compared
        )?;
        if self.identical {
            writeln!(f, "every command is bit-identical to the logged one")
        } else {
            writeln!(f, "{} mismatches:", self.mismatch_count)?;
            for m in &self.mismatches {
                writeln!(
                    f,
                    "  cycle {:>7}  {:<16} logged {:<24} replayed {:<24} {}",
                    m.cycle,
                    m.field,
                    format!("{:?}", m.logged),
                    format!("{:?}", m.replayed),
                    m.note
                )?;
            }
            Ok(())
        }
    }
}

/// Runs `rmp replay`.
pub fn run(args: Args) -> Result<ExitCode, ReplayError> {
    let data = read_run(&args.log)?;
    let report = replay(&data, args.max_listed)?;
    if args.json {
        match serde_json::to_string_pretty(&report) {
            Ok(s) => super::print_stdout(&format!("{s}\n")),
            Err(e) => eprintln!("rmp: error: report: {e}"),
        }
    } else {
        super::print_stdout(&report.to_string());
    }
    Ok(if report.identical {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

struct Recorder {
    max_listed: usize,
    count: u64,
    listed: Vec<Mismatch>,
}

impl Recorder {
    fn push(&mut self, cycle: u64, field: &'static str, logged: f64, replayed: f64, note: &str) {
        self.count += 1;
        if self.listed.len() < self.max_listed {
            self.listed.push(Mismatch {
                cycle,
                field,
                logged,
                replayed,
                note: note.to_string(),
            });
        }
    }

    fn compare(&mut self, cycle: u64, field: &'static str, logged: f64, replayed: f64) {
        if logged.to_bits() != replayed.to_bits() {
            self.push(cycle, field, logged, replayed, "");
        }
    }
}

/// Replays a log read with [`read_run`]; lists at most `max_listed` mismatches.
pub fn replay(data: &LogData, max_listed: usize) -> Result<ReplayReport, ReplayError> {
    let path = data.path.clone();
    let missing = |what: &str| ReplayError::Missing {
        path: path.clone(),
        what: what.to_string(),
    };
    let run = data
        .run
        .as_ref()
        .ok_or_else(|| missing("no run metadata (rmp.run) in the log"))?;
    if run.config_toml.trim().is_empty() {
        return Err(missing("the run metadata holds no configuration"));
    }
    if data.command.is_empty() {
        return Err(missing("no commands (/rmp/command) in the log"));
    }
    let config_err = |source| ReplayError::Config {
        path: path.clone(),
        source: Box::new(source),
    };
    let cfg = Config::from_toml_str(&run.config_toml, None).map_err(config_err)?;
    let platform = cfg.platform().map_err(config_err)?;
    let (mut control, _) =
        crate::cmd::run::build_control(&cfg).map_err(|e| ReplayError::Build {
            path: path.clone(),
            message: e.to_string(),
        })?;
    // Offline, as in virtual time: no wall-clock solver limit (a logged solve that completed
    // gives the same answer; one that timed out in a real-time run is reported as a mismatch).
    control.controller_mut().set_time_budget(f64::INFINITY);
    let mut assembler = StatusAssembler::new(platform);
    let period_s = cfg.executor.period_s;

    let mut warnings = Vec::new();
    if let Some(w) = data.writer.filter(|w| w.dropped > 0) {
        warnings.push(format!(
            "the log dropped {} records: cycles with missing records cannot be compared",
            w.dropped
        ));
    }
    if !run.git_commit.is_empty() && run.git_commit != rmp_log::GIT_COMMIT {
        warnings.push(format!(
            "the log was written by commit {}, this is {}: a mismatch may come from code changes",
            run.git_commit,
            rmp_log::GIT_COMMIT
        ));
    }
    if let Some(r) = &data.stop_reason {
        warnings.push(format!(
            "the log was cut short ({r}): replaying what was written"
        ));
    }
    for d in &data.damage {
        warnings.push(format!(
            "{d}: skipped; cycles after a gap may differ from the run"
        ));
    }

    // Index the log by cycle.
    let mut frames: BTreeMap<u64, Vec<RawFrame>> = BTreeMap::new();
    let mut bad_frames = 0u64;
    for f in &data.can_rx {
        match RawFrame::with_dlc(f.id, f.dlc, f.data) {
            Ok(raw) => frames.entry(f.cycle).or_default().push(raw),
            Err(_) => bad_frames += 1,
        }
    }
    if bad_frames > 0 {
        warnings.push(format!(
            "{bad_frames} logged frames are not valid classic frames"
        ));
    }
    let commands: BTreeMap<u64, &CommandRecord> =
        data.command.iter().map(|c| (c.cycle, c)).collect();
    let armed: BTreeSet<u64> = data
        .events
        .iter()
        .filter(|e| e.kind == "armed")
        .map(|e| e.cycle)
        .collect();
    let control_faults: BTreeSet<u64> = data
        .events
        .iter()
        .filter(|e| e.kind == "fault" && e.message.starts_with("control fault"))
        .map(|e| e.cycle)
        .collect();
    let cycles: BTreeSet<u64> = frames.keys().chain(commands.keys()).copied().collect();

    let mut rec = Recorder {
        max_listed,
        count: 0,
        listed: Vec::new(),
    };
    let mut status_sets = 0u64;
    let mut compared = 0u64;
    for &k in &cycles {
        let t_s = k as f64 * period_s;
        let mut fresh = None;
        for f in frames.get(&k).map(Vec::as_slice).unwrap_or_default() {
            if let Some(s) = assembler.push(f).status {
                status_sets += 1;
                fresh = Some(s);
            }
        }
        let obs = fresh.map(|s| control.observe(t_s, &s));
        if armed.contains(&k) {
            control.arm();
        }
        let cmd = commands.get(&k).copied();
        let controlled = cmd.is_some_and(|c| c.source == CommandSource::Controller);
        if controlled || control_faults.contains(&k) {
            let Some(c) = cmd else { continue };
            let out = match obs {
                Some(Ok(o)) => control.control(&o).map_err(|e| e.to_string()),
                Some(Err(e)) => Err(format!("estimator: {e}")),
                None => Err("no complete status set in this cycle".to_string()),
            };
            compared += 1;
            match (controlled, out) {
                (true, Ok(out)) => {
                    let sent = out.filtered.command;
                    rec.compare(k, "v_cmd_m_s", c.v_cmd_m_s, sent.v_m_s);
                    rec.compare(k, "omega_cmd_rad_s", c.omega_cmd_rad_s, sent.omega_rad_s);
                    rec.compare(k, "v_ctrl_m_s", c.v_ctrl_m_s, out.requested.v_m_s);
                    rec.compare(
                        k,
                        "omega_ctrl_rad_s",
                        c.omega_ctrl_rad_s,
                        out.requested.omega_rad_s,
                    );
                    let enc = Command::new(sent.v_m_s, sent.omega_rad_s).encode(&platform);
                    rec.compare(
                        k,
                        "velocity_counts",
                        f64::from(c.velocity_counts),
                        f64::from(enc.frame.velocity_counts),
                    );
                    rec.compare(
                        k,
                        "turn_counts",
                        f64::from(c.turn_counts),
                        f64::from(enc.frame.turn_counts),
                    );
                }
                (true, Err(e)) => rec.push(
                    k,
                    "fault",
                    c.v_cmd_m_s,
                    f64::NAN,
                    &format!("logged a command, replay faulted: {e}"),
                ),
                (false, Ok(out)) => rec.push(
                    k,
                    "fault",
                    f64::NAN,
                    out.filtered.command.v_m_s,
                    "logged a control fault, replay produced a command",
                ),
                (false, Err(_)) => {}
            }
        }
        if let Some(c) = cmd.filter(|c| c.config_id == CONFIG_RESET_INTEGRATORS) {
            assembler.rebase_integrators(ResetIntegrators::from_bits_truncate(c.config_value));
        }
    }
    if compared == 0 {
        warnings.push("no controller command in the log: nothing was compared".to_string());
    }
    Ok(ReplayReport {
        log: data.path.display().to_string(),
        controller: run.controller.clone(),
        cycles: cycles.len() as u64,
        status_sets,
        compared,
        mismatch_count: rec.count,
        identical: rec.count == 0 && compared > 0,
        mismatches: rec.listed,
        warnings,
    })
}
