//! `rmp identify LOG... [--json] [-o robot.toml] [--plot FILE.png]`: fits the robot's inertial
//! and friction parameters to its logged status sets (rmp-model's sans-IO
//! [`rmp_model::identify`]; this module only reads logs and writes files).
//!
//! Samples: every complete status set (`/rmp/status`) of a cycle whose command came from the
//! controller (armed, not stopping), in tractor or balance mode; a log splits into segments
//! wherever the servo frame counter (0x402, 10 ms a count) skips. Motor torques (0x405) times
//! the gear ratio are the wheel-axle torques of (4.4). The prior — what is not identified, and
//! what an unidentifiable parameter stays at — is the `[robot]` of `--config`, else the one the
//! first log ran with, else the thesis' tables.

use std::collections::{BTreeMap, HashSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use plotters::prelude::*;
use rmp_model::Parameters;
use rmp_model::identify::{self, Identification, Options, Prediction, Sample, TorqueTiming};
use serde_json::{Value, json};

use crate::config::{Config, LoadError};
use rmp_log::{CommandSource, LogData, LogError, read_run};

/// Arguments of `rmp identify`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Run logs (MCAP) of the robot, e.g. of an `excitation` manoeuvre. A split run's log is
    /// read whole from any one part (see `rmp log --help`).
    #[arg(required = true, value_name = "LOG")]
    pub logs: Vec<PathBuf>,
    /// Print the result as JSON (`{"parameters": {...}, "fit": {...}}`).
    #[arg(long)]
    pub json: bool,
    /// Write the identified `[robot]` table to this TOML file (for `rmp run --config`, `rmp sim
    /// --config`).
    #[arg(short, long, value_name = "FILE.toml")]
    pub output: Option<PathBuf>,
    /// Replace the `-o` file if it exists.
    #[arg(long, requires = "output")]
    pub force: bool,
    /// When nothing in the logs is identifiable, still succeed and write `-o` with the priors
    /// (labelled as priors in the file). Without it such a run exits 1 and writes nothing.
    #[arg(long)]
    pub allow_priors: bool,
    /// Plot the logged pitch and velocity against re-simulations with the fitted parameters
    /// and with the prior (PNG or SVG).
    #[arg(long, value_name = "FILE.png|FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Take the prior `[robot]` from this config instead of the log's.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// What the logged motor torque (0x405) is: `instant` (smooth, its value at the set's
    /// time), `period-mean` (the mean over the 10 ms before the set) or `snapshot` (the last
    /// millisecond of a torque with transients: every parameter is reported not identifiable,
    /// model error). Default: the simulator's setting for a simulated log (its `instant` is a
    /// snapshot), `instant` for a robot's.
    #[arg(long, value_name = "instant|period-mean|snapshot")]
    pub torque: Option<TorqueArg>,
    /// Standard deviation of the Gaussian that smooths and differentiates every signal, s.
    #[arg(long, value_name = "S", default_value_t = Options::default().smoothing_s)]
    pub smoothing_s: f64,
    /// How well the torque's time is known against the motion signals, s: the fit's change
    /// with the torque moved by ± this is part of every standard error (0 leaves it out).
    #[arg(long, value_name = "S", default_value_t = Options::default().torque_timing_uncertainty_s)]
    pub torque_timing_uncertainty_s: f64,
}

/// `--torque`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TorqueArg {
    /// The torque at the set's time.
    Instant,
    /// The mean over the set's period.
    PeriodMean,
    /// A snapshot of a torque that varies within the period.
    Snapshot,
}

/// Why `rmp identify` failed.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyCmdError {
    /// A log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The `--config` file could not be used.
    #[error(transparent)]
    Config(#[from] LoadError),
    /// A log's embedded configuration does not parse.
    #[error("{path}: its embedded run configuration is unusable: {message}", path = .path.display())]
    EmbeddedConfig {
        /// The log.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The fit could not run.
    #[error("identification: {0}")]
    Fit(#[from] identify::IdentifyError),
    /// No parameter is identifiable from these logs and `--allow-priors` was not given.
    #[error(
        "nothing in these logs is identifiable (every parameter would stay at its prior; the \
         report above says which excitation is missing); {written}",
        written = match output {
            Some(p) => format!(
                "{} not written (give --allow-priors to write the priors, labelled as such)",
                p.display()
            ),
            None => "give --allow-priors to accept the priors".to_string(),
        }
    )]
    NothingIdentifiable {
        /// The `-o` file that was not written.
        output: Option<PathBuf>,
    },
    /// The output file exists and `--force` was not given.
    #[error("{path}: exists; not overwriting it without --force", path = .path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// Writing a file failed.
    #[error("{path}: {source}", path = .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Plotting failed.
    #[error("{path}: plot: {message}", path = .path.display())]
    Plot {
        /// The image.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// One log's usable samples, split into uniform segments.
struct LogSamples {
    path: PathBuf,
    segments: Vec<Vec<Sample>>,
}

/// The configuration a log ran with, if it carries one.
fn embedded_config(data: &LogData) -> Result<Option<Config>, IdentifyCmdError> {
    let Some(run) = &data.run else {
        return Ok(None);
    };
    if run.config_toml.trim().is_empty() {
        return Ok(None);
    }
    Config::from_toml_str(&run.config_toml, None)
        .map(Some)
        .map_err(|e| IdentifyCmdError::EmbeddedConfig {
            path: data.path.clone(),
            message: e.to_string(),
        })
}

/// The status sets of armed, controlled cycles in tractor or balance mode, split where the
/// servo frame counter skips.
fn samples_of(data: &LogData, gear_ratio: f64) -> Vec<Vec<Sample>> {
    let controlled: HashSet<u64> = data
        .command
        .iter()
        .filter(|c| c.source == CommandSource::Controller)
        .map(|c| c.cycle)
        .collect();
    let mut segments: Vec<Vec<Sample>> = Vec::new();
    let mut last: Option<(u16, u64)> = None;
    let mut frames_base = 0u64;
    for s in &data.status {
        let usable = controlled.contains(&s.cycle) && matches!(s.operational_mode, 1 | 2);
        if !usable {
            last = None;
            continue;
        }
        // Time from the robot's own 10 ms counter, unwrapped.
        let contiguous = matches!(last, Some((f, _)) if s.servo_frames == f.wrapping_add(1));
        if let Some((f, _)) = last
            && s.servo_frames < f
        {
            frames_base += 1 << 16;
        }
        if !contiguous {
            segments.push(Vec::new());
            if last.is_none() {
                frames_base = 0;
            }
        }
        last = Some((s.servo_frames, s.cycle));
        let t_s = (frames_base + u64::from(s.servo_frames)) as f64 * 0.01;
        if let Some(seg) = segments.last_mut() {
            seg.push(Sample {
                t_s,
                pitch_rad: s.pitch_rad,
                pitch_rate_rad_s: s.pitch_rate_rad_s,
                left_wheel_m: s.left_wheel_m,
                right_wheel_m: s.right_wheel_m,
                left_torque_nm: s.left_torque_nm * gear_ratio,
                right_torque_nm: s.right_torque_nm * gear_ratio,
            });
        }
    }
    segments.retain(|s| s.len() >= 2);
    segments
}

/// The prior, for simulated logs whose robot differs from it the simulated robot, and how the
/// simulator reported torques.
fn priors(
    args: &Args,
    first: &LogData,
) -> Result<(Parameters, Option<Parameters>, TorqueTiming), IdentifyCmdError> {
    let embedded = embedded_config(first)?;
    let sim = first.run.as_ref().is_some_and(|r| r.bus == "sim");
    let truth = embedded
        .as_ref()
        .and_then(|c| (sim && c.explicit.sim_robot).then_some(c.sim.robot));
    let timing = match (args.torque, &embedded) {
        (Some(TorqueArg::Instant), _) => TorqueTiming::Instant,
        (Some(TorqueArg::PeriodMean), _) => TorqueTiming::PeriodMean,
        (Some(TorqueArg::Snapshot), _) => TorqueTiming::Snapshot,
        (None, Some(c)) if sim => match c.sim.torque_report {
            rmp_sim::TorqueReport::PeriodMean => TorqueTiming::PeriodMean,
            // The last physics step's torque, servo transients and all.
            rmp_sim::TorqueReport::Instant => TorqueTiming::Snapshot,
        },
        _ => TorqueTiming::Instant,
    };
    let prior = match &args.config {
        Some(path) => Config::load(path)?.robot,
        None => embedded.map_or_else(Parameters::rmp100, |c| c.robot),
    };
    Ok((prior, truth, timing))
}

/// Runs `rmp identify`.
pub fn run(args: Args) -> Result<ExitCode, IdentifyCmdError> {
    if let Some(out) = &args.output
        && out.exists()
        && !args.force
    {
        return Err(IdentifyCmdError::Exists { path: out.clone() });
    }
    let mut logs = Vec::new();
    let mut prior_truth = None;
    // A split run given by two of its parts is read once (each path reads the whole run).
    let mut seen: Vec<Vec<PathBuf>> = Vec::new();
    for path in &args.logs {
        let data = read_run(path)?;
        if seen.contains(&data.parts) {
            continue;
        }
        seen.push(data.parts.clone());
        if let Some(reason) = &data.stop_reason {
            eprintln!(
                "rmp: warning: {}: log cut short ({reason}); using what was written",
                path.display()
            );
        }
        if prior_truth.is_none() {
            prior_truth = Some(priors(&args, &data)?);
        }
        let gear = prior_truth.as_ref().map_or(24.0, |p| p.0.limits.gear_ratio);
        logs.push(LogSamples {
            path: path.clone(),
            segments: samples_of(&data, gear),
        });
    }
    let (prior, truth, torque_timing) =
        prior_truth.unwrap_or((Parameters::rmp100(), None, TorqueTiming::Instant));
    let segments: Vec<Vec<Sample>> = logs.iter().flat_map(|l| l.segments.clone()).collect();
    let options = Options {
        torque_timing,
        smoothing_s: args.smoothing_s,
        torque_timing_uncertainty_s: args.torque_timing_uncertainty_s,
        ..Options::default()
    };
    let id = identify::identify(&segments, &prior, &options)?;
    let fitted = identify::predict(&segments, &prior, &id.parameters, &options)?;
    let tables = identify::predict(&segments, &prior, &prior, &options)?;
    let truth_prediction = match &truth {
        Some(t) => Some(identify::predict(&segments, &prior, t, &options)?),
        None => None,
    };
    let not_identified: Vec<&'static str> = id
        .estimates
        .iter()
        .filter(|e| !matches!(e.verdict, identify::Verdict::Identified))
        .map(|e| e.path)
        .collect();
    let nothing = not_identified.len() == id.estimates.len();
    let report = Report {
        logs: &logs,
        id: &id,
        prior: &prior,
        truth: truth.as_ref(),
        fitted: &fitted,
        tables: &tables,
        truth_prediction: truth_prediction.as_ref(),
    };
    if nothing && !args.allow_priors {
        // The report says why; the error says that nothing was written.
        print_report(&report, args.json);
        return Err(IdentifyCmdError::NothingIdentifiable {
            output: args.output.clone(),
        });
    }
    if let Some(out) = &args.output {
        write_robot_toml(out, &id.parameters, &args.logs, &not_identified, args.force)?;
    }
    if let Some(png) = &args.plot {
        plot(png, &fitted, &tables).map_err(|message| IdentifyCmdError::Plot {
            path: png.clone(),
            message,
        })?;
    }
    print_report(&report, args.json);
    if let Some(out) = &args.output {
        if nothing {
            eprintln!(
                "wrote {} with the priors only (--allow-priors: nothing was identifiable)",
                out.display()
            );
        } else {
            eprintln!("wrote {}", out.display());
        }
    }
    if let Some(png) = &args.plot {
        eprintln!("wrote {}", png.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The report on stdout, as JSON or text.
fn print_report(report: &Report<'_>, json: bool) {
    if json {
        let text = serde_json::to_string_pretty(&report.json()).unwrap_or_default();
        super::print_stdout(&format!("{text}\n"));
    } else {
        super::print_stdout(&report.text());
    }
}

struct Report<'a> {
    logs: &'a [LogSamples],
    id: &'a Identification,
    prior: &'a Parameters,
    truth: Option<&'a Parameters>,
    fitted: &'a Prediction,
    tables: &'a Prediction,
    truth_prediction: Option<&'a Prediction>,
}

fn config_value(p: &Parameters, path: &str) -> f64 {
    match path {
        "pendulum.mass_kg" => p.pendulum.mass_kg,
        "pendulum.com_distance_m" => p.pendulum.com_distance_m,
        "pendulum.inertia_y_kg_m2" => p.pendulum.inertia_y_kg_m2,
        "pendulum.inertia_z_kg_m2" => p.pendulum.inertia_z_kg_m2,
        "friction.viscous_nm_s_rad" => p.friction.viscous_nm_s_rad,
        "friction.coulomb_nm" => p.friction.coulomb_nm,
        _ => f64::NAN,
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

fn prediction_json(p: &Prediction) -> Value {
    json!({
        "pitch_rms_rad": finite_or_null(p.pitch_rms_rad),
        "velocity_rms_m_s": finite_or_null(p.velocity_rms_m_s),
        "yaw_rate_rms_rad_s": finite_or_null(p.yaw_rate_rms_rad_s),
        "windows": p.windows,
    })
}

impl Report<'_> {
    fn json(&self) -> Value {
        let mut params = serde_json::Map::new();
        for e in &self.id.estimates {
            let mut entry = json!({
                "value": e.value,
                "std": e.std,
                "prior": e.prior,
                "verdict": e.verdict.text(),
            });
            if let Some(t) = self.truth {
                entry["simulated"] = json!(config_value(t, e.path));
            }
            if let Some(note) = e.note {
                entry["note"] = json!(note);
            }
            params.insert(format!("robot.{}", e.path), entry);
        }
        let f = &self.id.fit;
        let x = &f.excitation;
        let mut validation = json!({
            "horizon_s": self.fitted.horizon_s,
            "fitted": prediction_json(self.fitted),
            "prior": prediction_json(self.tables),
        });
        if let Some(t) = self.truth_prediction {
            validation["simulated_robot"] = prediction_json(t);
        }
        json!({
            "parameters": params,
            "fit": {
                "logs": self.logs.iter().map(|l| json!({
                    "path": l.path.display().to_string(),
                    "segments": l.segments.len(),
                    "samples": l.segments.iter().map(Vec::len).sum::<usize>(),
                })).collect::<Vec<_>>(),
                "segments": f.segments,
                "samples": f.samples,
                "rows": f.rows,
                "residual_rms_nm": {
                    "forward": finite_or_null(f.residual_rms_nm[0]),
                    "yaw": finite_or_null(f.residual_rms_nm[1]),
                    "pitch": finite_or_null(f.residual_rms_nm[2]),
                },
                "autocorrelation_inflation": f.autocorrelation_inflation,
                "downweighted_fraction": f.downweighted_fraction,
                "excitation": {
                    "forward_accel_rms_m_s2": x.forward_accel_m_s2,
                    "pitch_accel_rms_rad_s2": x.pitch_accel_rad_s2,
                    "yaw_accel_rms_rad_s2": x.yaw_accel_rad_s2,
                    "motor_rate_rms_rad_s": x.motor_rate_rad_s,
                    "reversal_fraction": x.reversal_fraction,
                },
                "base": {
                    "m11_kg": f.base[0], "m13_kg_m": f.base[1], "m33_kg_m2": f.base[2],
                    "m22_kg_m2": f.base[3], "viscous_nm_s_rad": f.base[4], "coulomb_nm": f.base[5],
                },
                "validation": validation,
            },
        })
    }

    fn text(&self) -> String {
        let mut s = String::new();
        let f = &self.id.fit;
        s.push_str(&format!(
            "rmp identify: {} log(s), {} segment(s), {} samples ({:.1} s)\n",
            self.logs.len(),
            f.segments,
            f.samples,
            f.samples as f64 * 0.01
        ));
        let truth_head = if self.truth.is_some() {
            "  simulated"
        } else {
            ""
        };
        s.push_str(&format!(
            "  {:<34} {:>22} {:>10} {:>8}{truth_head}\n",
            "parameter", "value ± std", "prior", "change"
        ));
        for e in &self.id.estimates {
            let path = format!("robot.{}", e.path);
            let truth = self
                .truth
                .map(|t| format!("  {:.4}", config_value(t, e.path)))
                .unwrap_or_default();
            match (e.value, e.std) {
                (Some(v), Some(sd)) => {
                    let change = if e.prior != 0.0 {
                        format!("{:+.1} %", 100.0 * (v - e.prior) / e.prior)
                    } else {
                        "—".to_string()
                    };
                    s.push_str(&format!(
                        "  {path:<34} {:>22} {:>10.4} {change:>8}{truth}\n",
                        format!("{v:.4} ± {sd:.4}"),
                        e.prior
                    ));
                }
                _ => s.push_str(&format!(
                    "  {path:<34} {:>22} {:>10.4} {:>8}{truth}\n      {}\n",
                    "—",
                    e.prior,
                    "",
                    e.verdict.text()
                )),
            }
        }
        let x = &f.excitation;
        s.push_str(&format!(
            "  excitation (RMS): ẍ {:.3} m/s², α̈ {:.3} rad/s², θ̈ {:.3} rad/s², wheel vs body {:.3} rad/s, reversals {:.1} %\n",
            x.forward_accel_m_s2,
            x.pitch_accel_rad_s2,
            x.yaw_accel_rad_s2,
            x.motor_rate_rad_s,
            100.0 * x.reversal_fraction
        ));
        s.push_str(&format!(
            "  residuals (RMS): forward {:.3}, yaw {:.3}, pitch {:.3} N·m; {:.1} % rows down-weighted\n",
            f.residual_rms_nm[0],
            f.residual_rms_nm[1],
            f.residual_rms_nm[2],
            100.0 * f.downweighted_fraction
        ));
        let line = |name: &str, p: &Prediction| {
            format!(
                "    {name:<16} pitch {:.3}°, velocity {:.4} m/s, yaw rate {:.4} rad/s\n",
                p.pitch_rms_rad.to_degrees(),
                p.velocity_rms_m_s,
                p.yaw_rate_rms_rad_s
            )
        };
        s.push_str(&format!(
            "  re-simulation of the log ({} windows of {} s, logged torques), RMS error:\n",
            self.fitted.windows, self.fitted.horizon_s
        ));
        s.push_str(&line("fitted", self.fitted));
        s.push_str(&line("prior (tables)", self.tables));
        if let Some(t) = self.truth_prediction {
            s.push_str(&line("simulated robot", t));
        }
        let _ = self.prior;
        s
    }
}

/// The identified robot as a config: `[robot]`, what the runtime's controllers are designed
/// on, with the Coulomb term left out (a linear design would count its slope at rest,
/// `coulomb_nm / coulomb_smoothing_rad_s`, as a damping the real friction never gives: tens of
/// N·m·s/rad, enough to destabilise the tractor LQR), and `[sim.robot]`, everything identified,
/// for the simulator. The header names what was not identified (kept at the prior), and says
/// PRIORS ONLY when that is everything (`--allow-priors`). Written to a temporary file beside
/// `out` and renamed over it only when complete.
fn write_robot_toml(
    out: &Path,
    params: &Parameters,
    logs: &[PathBuf],
    not_identified: &[&str],
    force: bool,
) -> Result<(), IdentifyCmdError> {
    let werr = |source| IdentifyCmdError::Write {
        path: out.to_path_buf(),
        source,
    };
    let mut design = *params;
    design.friction.coulomb_nm = 0.0;
    let mut robot = BTreeMap::new();
    robot.insert("robot", &design);
    let mut sim = BTreeMap::new();
    let mut sim_robot = BTreeMap::new();
    sim_robot.insert("robot", params);
    sim.insert("sim", sim_robot);
    let ser = |t: &dyn erased::Ser| t.to_toml().map_err(|e| werr(std::io::Error::other(e)));
    let body = format!(
        "{}
{}",
        ser(&robot)?,
        ser(&sim)?
    );
    let sources: Vec<String> = logs.iter().map(|p| p.display().to_string()).collect();
    let label = if !not_identified.is_empty()
        && not_identified.len() == identify::PARAMETER_PATHS.len()
    {
        "# PRIORS ONLY, NOTHING IDENTIFIED: these logs identified no parameter; every value below\n\
         # is the prior (written because of --allow-priors).\n"
            .to_string()
    } else if not_identified.is_empty() {
        String::new()
    } else {
        format!(
            "# Not identified by these logs (kept at the prior): {}.\n",
            not_identified.join(", ")
        )
    };
    let text = format!(
        "{label}# Written by `rmp identify {}` (rmp {}).\n# Use it with `rmp run --config {}` or `rmp sim --config {}`.\n# [robot]: the identified robot the controllers are designed on, without the Coulomb\n# friction (identified: {:.4} N·m; a linear design would take its slope at rest,\n# coulomb_nm / coulomb_smoothing_rad_s, for a damping). [sim.robot]: all of it.\n{body}",
        sources.join(" "),
        rmp_log::RMP_VERSION,
        out.display(),
        out.display(),
        params.friction.coulomb_nm,
    );
    let dir = out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "robot.toml".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        if !force && out.exists() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "appeared while writing; not overwriting it without --force",
            ));
        }
        std::fs::rename(&tmp, out)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(werr)
}

mod erased {
    /// Serialises any of the tables `write_robot_toml` writes.
    pub trait Ser {
        fn to_toml(&self) -> Result<String, toml::ser::Error>;
    }

    impl<T: serde::Serialize> Ser for T {
        fn to_toml(&self) -> Result<String, toml::ser::Error> {
            toml::to_string(self)
        }
    }
}

fn plot(path: &Path, fitted: &Prediction, prior: &Prediction) -> Result<(), String> {
    super::plot::register_plot_font().map_err(|e| e.to_string())?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("png") => {
            let root = BitMapBackend::new(path, (1600, 900)).into_drawing_area();
            draw(&root, fitted, prior)?;
            root.present().map_err(|e| e.to_string())
        }
        Some("svg") => {
            let root = SVGBackend::new(path, (1600, 900)).into_drawing_area();
            draw(&root, fitted, prior)?;
            root.present().map_err(|e| e.to_string())
        }
        _ => Err("unknown image format (use .png or .svg)".into()),
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    fitted: &Prediction,
    prior: &Prediction,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let panels = root.split_evenly((2, 1));
    let font = super::plot::PLOT_FONT;
    type Get = fn(&identify::TracePoint) -> (f64, f64);
    let specs: [(&str, Get, f64); 2] = [
        (
            "pitch (°)",
            |p| (p.pitch_logged_rad, p.pitch_simulated_rad),
            180.0 / std::f64::consts::PI,
        ),
        (
            "forward velocity (m/s)",
            |p| (p.velocity_logged_m_s, p.velocity_simulated_m_s),
            1.0,
        ),
    ];
    for (area, (label, get, k)) in panels.iter().zip(specs) {
        let all = fitted.trace.iter().chain(&prior.trace);
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let (a, b) = get(p);
            (lo.min(a * k).min(b * k), hi.max(a * k).max(b * k))
        });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (-1.0, 1.0)
        };
        let t0 = fitted.trace.first().map_or(0.0, |p| p.t_s);
        let t1 = fitted.trace.last().map_or(1.0, |p| p.t_s).max(t0 + 1.0);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{label}: log vs {:.1} s re-simulations (RMS: fitted {}, prior {})",
                    fitted.horizon_s,
                    rms_text(label, fitted),
                    rms_text(label, prior)
                ),
                (font, 18),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .label_style((font, 13))
            .draw()
            .map_err(e)?;
        let series: [(&Prediction, bool, RGBColor, &str); 3] = [
            (fitted, true, BLACK, "log"),
            (prior, false, RGBColor(200, 40, 40), "prior (tables)"),
            (fitted, false, RGBColor(30, 90, 200), "fitted"),
        ];
        for (pred, logged, color, name) in series {
            let pts: Vec<(f64, f64)> = pred
                .trace
                .iter()
                .map(|p| {
                    let (a, b) = get(p);
                    (p.t_s, k * if logged { a } else { b })
                })
                .collect();
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(1)))
                .map_err(e)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((font, 13))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

fn rms_text(label: &str, p: &Prediction) -> String {
    if label.starts_with("pitch") {
        format!("{:.3}°", p.pitch_rms_rad.to_degrees())
    } else {
        format!("{:.4} m/s", p.velocity_rms_m_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rmp_model::identify::PARAMETER_PATHS;

    #[test]
    fn parameter_paths_are_config_paths() {
        // Every identified path names a number of `rmp config print-default`'s [robot].
        let cfg = toml::to_string(&Config::default()).unwrap();
        let table: toml::Table = toml::from_str(&cfg).unwrap();
        for path in PARAMETER_PATHS {
            let full = format!("robot.{path}");
            let mut node = toml::Value::Table(table.clone());
            for key in full.split('.') {
                node = node
                    .get(key)
                    .unwrap_or_else(|| panic!("{full}: no `{key}`"))
                    .clone();
            }
            assert!(node.is_float(), "{full}: {node:?}");
            assert_eq!(
                node.as_float().unwrap(),
                config_value(&Parameters::rmp100(), path)
            );
        }
    }
}
