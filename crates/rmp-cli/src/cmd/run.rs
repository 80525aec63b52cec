//! `rmp run`: the control runtime. With no arguments: the in-process simulator in self-balance
//! mode, the Oriolo tracker on the thesis' 1 m circle, 60 s of robot time in virtual time, a
//! log in `runs/<timestamp>.mcap` and a short summary. `--bus can0` drives a real robot (or
//! `rmp sim --bus`) over SocketCAN in real time.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::print_stdout;
use crate::config::{Config, ConfigError, LoadError};
use rmp_log::tf::RobotGeometry;
use rmp_log::{LogCompression, LogError, LogOptions, LogStats, LogWriter, RunMetadata};
use rmp_runtime::bus::Bus;
use rmp_runtime::bus::sim::SimBus;
use rmp_runtime::bus::socketcan::{OpenError, SocketCanBus};
use rmp_runtime::clock::{Clock, MonotonicClock, VirtualClock};
use rmp_runtime::estimator::Estimator;
use rmp_runtime::executor::{ControlPath, Executor, RunEnd, RunReport, RunSignals};
use rmp_runtime::supervisor::{DriveMode, Supervisor};

/// Arguments of `rmp run`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct Args {
    /// Drive a SocketCAN interface (a robot, or `rmp sim --bus IFACE`) in real time, or the
    /// robot's USB serial link with `usb:PATH` (`usb:/dev/ttyUSB0`, or the pty `rmp sim --usb
    /// pty` printed).
    #[arg(long, value_name = "IFACE|usb:PATH", conflicts_with = "sim")]
    pub bus: Option<String>,
    /// Drive the in-process simulator (the default).
    #[arg(long)]
    pub sim: bool,
    /// Operational mode.
    #[arg(long, value_name = "balance|tractor")]
    pub mode: Option<DriveMode>,
    /// Controller by kebab-case name (the names of the controller registry).
    #[arg(long, value_name = "NAME",
          value_parser = clap::builder::PossibleValuesParser::new(rmp_control::registry::NAMES))]
    pub controller: Option<String>,
    /// Reference of a tracking controller: `circle`, `figure-eight`, `line`, with optional
    /// fields (`circle:radius_m=2,angular_rate_rad_s=0.2`), or a TOML file with a trajectory
    /// table (`kind = "spline"` and `waypoints`).
    #[arg(long, value_name = "SPEC")]
    pub trajectory: Option<String>,
    /// Initial pose and pitch: `x,y,theta[,pitch]` (m, m, rad, rad).
    #[arg(long, value_name = "x,y,theta[,pitch]", allow_hyphen_values = true)]
    pub x0: Option<String>,
    /// Robot time to run, s (0 = until SIGINT). Default 60 s in simulation, until SIGINT on a bus.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed of the simulator's random streams.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Sensor noise of the simulator: a multiple of a nominal profile (1 = typical RMP sensors).
    #[arg(long, value_name = "K")]
    pub noise: Option<f64>,
    /// A simulator fault, in rmp-sim's grammar (repeatable): `drop-status@5+0.2`,
    /// `bus-off@7+0.3`, `impulse@3=20`, `estop@10`, `freeze:pitch@2+1.5`, …
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Configuration file (see `rmp config print-default`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Set one setting of the configuration (repeatable), a dotted key and a TOML value:
    /// `--set sim.robot.pendulum.mass_kg=62.5`, `--set sim.sensor_delay_cycles=2`. Applied to
    /// the `--config` file (or the defaults) before it is read; `rmp sweep` prints its cases so.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Log file (default `runs/<timestamp>.mcap`).
    #[arg(long, value_name = "PATH")]
    pub log: Option<PathBuf>,
    /// Do not write a log.
    #[arg(long, conflicts_with = "log")]
    pub no_log: bool,
    /// Replace the `--log` file if it exists (a regular file no other run is writing);
    /// without it an existing file is refused.
    #[arg(long, requires = "log")]
    pub overwrite: bool,
    /// Pace a simulated run at wall-clock speed (a bus run always is).
    #[arg(long)]
    pub realtime: bool,
    /// Busy-wait this many µs before each deadline (real time; lower jitter).
    #[arg(long, value_name = "US")]
    pub spin_us: Option<u64>,
    /// SCHED_FIFO priority of the control thread (1..=99; needs CAP_SYS_NICE).
    #[arg(long, value_name = "PRIO")]
    pub rt_priority: Option<u8>,
    /// Lock all memory (mlockall).
    #[arg(long)]
    pub lock_memory: bool,
    /// Pin the control thread to this CPU.
    #[arg(long, value_name = "CPU")]
    pub cpu: Option<usize>,
    /// No progress bar and no summary on stdout (errors still go to stderr).
    #[arg(long, short)]
    pub quiet: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Serve a live view and teleop for Foxglove (WebSocket, subprotocol foxglove.sdk.v1) on
    /// ADDR (default: `[live] address`, 127.0.0.1:8765). Paces a simulated run in real time.
    /// Clients can publish /cmd_vel and /goal_pose (followed by `--controller external`) and
    /// call /rmp/stop and /rmp/rearm.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    pub live: Option<String>,
    /// Run the ROS 2 bridge (`[ros2]`: a DDS participant on `ROS_DOMAIN_ID`; topics cmd_vel,
    /// goal_pose in, odom, tf, joint_states, imu, battery/*, diagnostics out; services
    /// /rmp/stop, /rmp/rearm). Paces a simulated run in real time.
    #[arg(long)]
    pub ros2: bool,
    /// Wait for the robot instead of refusing to start when it is silent or absent (implied
    /// by --ros2 on a CAN or USB bus): nothing is sent until its status sets arrive, then the
    /// handshake and arming; a lost link (cable pulled, bus-off, the robot switched off) is
    /// safe-stopped and waited for again, the USB device reopened at the same path.
    #[arg(long)]
    pub wait_for_robot: bool,
}

/// Why `rmp run` could not run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration file could not be used.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A setting is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A command-line value is invalid.
    #[error("{option}: {message}")]
    Arg {
        /// The option.
        option: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The CAN interface could not be opened.
    #[error(transparent)]
    Bus(#[from] OpenError),
    /// The USB serial device could not be opened.
    #[error(transparent)]
    UsbBus(#[from] rmp_runtime::bus::usb::UsbOpenError),
    /// The log could not be created or finished.
    #[error(transparent)]
    Log(#[from] LogError),
    /// Real-time setup was refused.
    #[error(transparent)]
    Rt(#[from] rmp_runtime::rt::RtError),
    /// The simulator could not be built.
    #[error("simulator: {0}")]
    Sim(String),
    /// Signal handlers could not be installed.
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
    /// The live server could not start.
    #[error(transparent)]
    Live(#[from] rmp_live::LiveError),
    /// The ROS 2 bridge could not start.
    #[error(transparent)]
    Ros2(#[from] rmp_ros2::Ros2Error),
    /// The controller is not meant for the operational mode.
    #[error(
        "controller {controller} needs --mode {needed} ({why}); refusing to run it in {mode} mode"
    )]
    ModeMismatch {
        /// The controller.
        controller: String,
        /// The mode asked for.
        mode: &'static str,
        /// The mode the controller needs.
        needed: &'static str,
        /// Why.
        why: &'static str,
    },
}

/// Refuses a controller in a mode it is not designed for (before anything is sent):
/// body-balancing laws need tractor mode, unicycle laws balance mode
/// ([`rmp_control::factory::mode_needed`]).
pub fn check_controller_mode(controller: &str, mode: DriveMode) -> Result<(), RunError> {
    use rmp_control::factory::{ModeNeeded, mode_needed};
    let (needed, why) = match (mode_needed(controller), mode) {
        (Some(ModeNeeded::Tractor), DriveMode::Balance) => (
            ModeNeeded::Tractor,
            "it balances the body itself; in balance mode it would fight the firmware's balancing",
        ),
        (Some(ModeNeeded::Balance), DriveMode::Tractor) => (
            ModeNeeded::Balance,
            "it commands a unicycle and relies on the firmware to balance; in tractor mode nothing balances the body",
        ),
        _ => return Ok(()),
    };
    Err(RunError::ModeMismatch {
        controller: controller.to_string(),
        mode: mode.as_str(),
        needed: needed.as_str(),
        why,
    })
}

/// Where the frames go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BusChoice {
    /// The in-process simulator.
    Sim,
    /// A SocketCAN interface.
    Can(String),
    /// A USB serial device (the tty path).
    Usb(PathBuf),
}

impl BusChoice {
    /// The bus a `--bus` value names: `usb:PATH` or a CAN interface.
    pub fn from_arg(bus: &str) -> Self {
        match rmp_runtime::bus::usb::usb_path(bus) {
            Some(p) => BusChoice::Usb(p.to_path_buf()),
            None => BusChoice::Can(bus.to_string()),
        }
    }

    /// `true` for a real bus (CAN or USB), which always runs in real time.
    pub fn is_real(&self) -> bool {
        !matches!(self, BusChoice::Sim)
    }
}

/// How to run a prepared configuration.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The bus.
    pub bus: BusChoice,
    /// Pace a simulated run at wall-clock speed.
    pub realtime: bool,
    /// Log file (None = no log).
    pub log_path: Option<PathBuf>,
    /// Replace an existing log file at `log_path`.
    pub overwrite_log: bool,
    /// Show a progress bar on runs longer than a second.
    pub progress: bool,
    /// Install SIGINT/SIGTERM/SIGUSR1 handlers.
    pub signals: bool,
    /// Robot time to run (None = until a signal).
    pub duration_s: Option<f64>,
    /// Serve the live view with these settings (implies real-time pacing).
    pub live: Option<rmp_live::LiveSettings>,
    /// Wait for the robot (silent, absent, its link lost) instead of failing at the start-up
    /// timeout; reopen a USB device that went away ([`rmp_runtime::supervisor`]'s module doc).
    pub wait_for_robot: bool,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The executor's report.
    pub report: RunReport,
    /// Wall time of the run, the log's completion included, s.
    pub wall_s: f64,
    /// Wall time of the loop alone (the log writer may still be draining), s.
    pub loop_wall_s: f64,
    /// The log written, and its counters.
    pub log: Option<(PathBuf, LogStats)>,
    /// Why the log could not be written to its end (e.g. a full disk): the file holds what was
    /// flushed before. The run itself went on and the summary is complete.
    pub log_error: Option<String>,
    /// Bus description.
    pub bus: String,
    /// Controller name.
    pub controller: String,
    /// Mode.
    pub mode: DriveMode,
    /// Clock used.
    pub clock: &'static str,
    /// Peak resident memory of the process, bytes (VmHWM).
    pub peak_rss_bytes: Option<u64>,
    /// The ROS 2 bridge's measurements (with `--ros2`).
    pub ros2: Option<rmp_ros2::BridgeStats>,
    /// The live server's health at the end (with `--live`).
    pub live: Option<rmp_live::HealthReport>,
}

/// A nominal sensor-noise profile of the RMP (one standard deviation), scaled by `--noise`:
/// pitch 0.1°, pitch and roll rate 0.5°/s, roll 0.1°, yaw rate 0.5°/s, wheel speed 5 mm/s.
pub fn nominal_noise(k: f64) -> rmp_sim::sensors::SensorNoiseConfig {
    let mut n = rmp_sim::sensors::SensorNoiseConfig::default();
    let d = std::f64::consts::PI / 180.0;
    n.pitch.std_dev = k * 0.1 * d;
    n.pitch_rate.std_dev = k * 0.5 * d;
    n.roll.std_dev = k * 0.1 * d;
    n.roll_rate.std_dev = k * 0.5 * d;
    n.yaw_rate.std_dev = k * 0.5 * d;
    n.wheel_velocity.std_dev = k * 0.005;
    n
}

fn arg_err(option: &'static str, message: impl Into<String>) -> RunError {
    RunError::Arg {
        option,
        message: message.into(),
    }
}

/// Parses `x,y,theta[,pitch]`.
pub fn parse_x0(s: &str) -> Result<[f64; 4], RunError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if !(3..=4).contains(&parts.len()) {
        return Err(arg_err(
            "--x0",
            format!("expected x,y,theta[,pitch], got '{s}'"),
        ));
    }
    let mut out = [0.0; 4];
    for (i, p) in parts.iter().enumerate() {
        out[i] = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| arg_err("--x0", format!("'{p}' is not a finite number (in '{s}')")))?;
    }
    Ok(out)
}

/// Parses `--trajectory`: `kind[:field=value,...]` or a TOML file holding a trajectory table.
pub fn parse_trajectory(spec: &str) -> Result<toml::Table, RunError> {
    let path = Path::new(spec);
    if path.extension().is_some_and(|e| e == "toml") || path.is_file() {
        let text = rmp_log::files::read_text(path, rmp_log::files::TRAJECTORY)
            .map_err(|e| arg_err("--trajectory", format!("cannot read {spec}: {e}")))?;
        let t: toml::Table =
            toml::from_str(&text).map_err(|e| arg_err("--trajectory", format!("{spec}: {e}")))?;
        return Ok(match t.get("trajectory").and_then(|v| v.as_table()) {
            Some(inner) => inner.clone(),
            None => t,
        });
    }
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    let mut t = toml::Table::new();
    t.insert("kind".into(), toml::Value::String(kind.trim().to_string()));
    for kv in rest.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| arg_err("--trajectory", format!("expected field=value, got '{kv}'")))?;
        let v: f64 = v
            .trim()
            .parse()
            .map_err(|_| arg_err("--trajectory", format!("'{v}' is not a number (in '{kv}')")))?;
        t.insert(k.trim().to_string(), toml::Value::Float(v));
    }
    Ok(t)
}

/// The configuration of a run: the file (or defaults) with the command line applied, validated.
pub fn prepare_config(args: &Args) -> Result<Config, RunError> {
    let (mut cfg, text, file) = match &args.config {
        Some(path) => {
            // Read once (bounded), parsed from the same text: a FIFO or `<(…)` has no second read.
            let text =
                rmp_log::files::read_text(path, rmp_log::files::CONFIG).map_err(|source| {
                    LoadError::Read {
                        path: path.clone(),
                        source,
                    }
                })?;
            let text = apply_settings(text, &args.set)?;
            let cfg = Config::from_toml_str(&text, Some(path)).map_err(LoadError::from)?;
            (cfg, Some(text), Some(path.clone()))
        }
        None if !args.set.is_empty() => {
            let text = apply_settings(String::new(), &args.set)?;
            let cfg = Config::from_toml_str(&text, None).map_err(LoadError::from)?;
            (cfg, Some(text), None)
        }
        None => (Config::default(), None, None),
    };
    if let Some(m) = args.mode {
        cfg.run.mode = m;
    }
    if let Some(c) = &args.controller {
        cfg.run.controller = c.clone();
    }
    if let Some(x0) = &args.x0 {
        cfg.run.x0 = parse_x0(x0)?;
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d >= 0.0) {
            return Err(arg_err("--duration", format!("must be >= 0, got {d}")));
        }
        cfg.run.duration_s = d;
    }
    if let Some(s) = args.seed {
        cfg.run.seed = s;
    }
    if args.ros2 {
        cfg.ros2.enabled = true;
    }
    if cfg.ros2.enabled && cfg.ros2.motor_timeout_s > 0.0 {
        apply_ros2_motor_timeout(&mut cfg)?;
    }
    if let Some(k) = args.noise {
        if !(k.is_finite() && k >= 0.0) {
            return Err(arg_err("--noise", format!("must be >= 0, got {k}")));
        }
        cfg.sim.noise = nominal_noise(k);
    }
    for f in &args.faults {
        if let Err(e) = f.parse::<rmp_sim::FaultPlan>() {
            return Err(arg_err("--fault", format!("'{f}': {e}")));
        }
        cfg.sim.faults.push(f.clone());
    }
    if let Some(spec) = &args.trajectory {
        let traj = parse_trajectory(spec)?;
        let entry = cfg
            .controller
            .entry(cfg.run.controller.clone())
            .or_default();
        entry.insert("trajectory".into(), toml::Value::Table(traj));
    }
    if let Some(us) = args.spin_us {
        cfg.executor.spin_us = us;
    }
    if let Some(p) = args.rt_priority {
        cfg.executor.rt.fifo_priority = Some(p);
    }
    if args.lock_memory {
        cfg.executor.rt.lock_memory = true;
    }
    if let Some(c) = args.cpu {
        cfg.executor.rt.cpu = Some(c);
    }
    cfg.validate(file.as_deref(), text.as_deref())?;
    Ok(cfg)
}

/// `text` with the `--set KEY=VALUE` settings applied (unchanged without any).
fn apply_settings(text: String, set: &[String]) -> Result<String, RunError> {
    if set.is_empty() {
        return Ok(text);
    }
    let settings = set
        .iter()
        .map(|s| crate::config::overrides::parse_setting(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|m| arg_err("--set", m))?;
    crate::config::overrides::apply(&text, &settings).map_err(|m| arg_err("--set", m))
}

/// `runs/<UTC timestamp>.mcap`, e.g. `runs/20261213T081532Z.mcap`.
pub fn default_log_path(dir: &Path) -> PathBuf {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let secs = now.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil-from-days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let name = format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    );
    let mut p = dir.join(format!("{name}.mcap"));
    let mut n = 1;
    // A split run's first part is `<name>-0001.mcap`: that name is taken too.
    let taken =
        |p: &Path| p.exists() || rmp_log::parts::part_path(&p.with_extension(""), 1).exists();
    while taken(&p) {
        p = dir.join(format!("{name}-{n}.mcap"));
        n += 1;
    }
    p
}

/// Peak resident set size of this process (VmHWM), bytes.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn metadata(cfg: &Config, opts: &RunOptions, clock: &str) -> RunMetadata {
    let mut m = RunMetadata::for_this_build();
    m.config_toml = toml::to_string(cfg).unwrap_or_default();
    m.config_json = serde_json::to_string(cfg).unwrap_or_default();
    m.platform = format!("{:?}", cfg.platform.base).to_lowercase();
    m.platform_profile = cfg
        .platform()
        .ok()
        .and_then(|p| serde_json::to_string(&p).ok())
        .unwrap_or_default();
    m.controller = cfg.run.controller.clone();
    m.mode = cfg.run.mode.as_str().to_string();
    m.bus = match &opts.bus {
        BusChoice::Sim => "sim".into(),
        BusChoice::Can(i) => i.clone(),
        BusChoice::Usb(p) => format!("usb:{}", p.display()),
    };
    m.clock = clock.to_string();
    m.seed = matches!(opts.bus, BusChoice::Sim).then_some(cfg.run.seed);
    m.started_unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .ok()
        .map(|d| d.as_nanos() as u64);
    m.extra
        .insert("period_s".into(), cfg.executor.period_s.to_string());
    if let Some(d) = opts.duration_s {
        // Where the summaries' "second half" starts (half of it).
        m.extra.insert("duration_s".into(), d.to_string());
    }
    m.extra.insert(
        "log_compression".into(),
        cfg.run
            .log_compression
            .resolve(clock == "virtual")
            .as_str()
            .into(),
    );
    m
}

/// Builds the control path and supervisor of `cfg`.
pub fn build_control(cfg: &Config) -> Result<(ControlPath, Supervisor), RunError> {
    let controller = cfg.build_controller()?;
    let estimator = Estimator::new(&cfg.robot, cfg.run.initial_pose())
        .map_err(|e| ConfigError::at_field(None, None, "robot", e.to_string()))?;
    let filter = rmp_control::SafetyFilter::new(cfg.command_limits())
        .map_err(|e| ConfigError::at_field(None, None, "limits", e.to_string()))?;
    let control = ControlPath::new(estimator, controller, filter, cfg.run.initial_pose());
    let supervisor = Supervisor::new(
        cfg.supervisor_settings(),
        cfg.run.mode,
        cfg.executor.period_s,
    );
    Ok((control, supervisor))
}

/// Builds the in-process simulator of `cfg`.
pub fn build_sim(cfg: &Config) -> Result<rmp_sim::Simulator, RunError> {
    rmp_sim::Simulator::new(cfg.sim_config(), cfg.run.seed)
        .map_err(|e| RunError::Sim(e.to_string()))
}

struct Progress {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Progress {
    fn start(signals: &Arc<RunSignals>, total_cycles: Option<u64>, enabled: bool) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = enabled.then(|| {
            let stop = Arc::clone(&stop);
            let signals = Arc::clone(signals);
            std::thread::spawn(move || {
                let t0 = Instant::now();
                // only runs that take longer than a second get a bar
                while t0.elapsed() < Duration::from_secs(1) {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                let bar = match total_cycles {
                    Some(n) => indicatif::ProgressBar::new(n),
                    None => indicatif::ProgressBar::new_spinner(),
                };
                bar.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} cycles ({per_sec}) {msg}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                while !stop.load(Ordering::Relaxed) {
                    bar.set_position(signals.cycles.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(100));
                }
                bar.finish_and_clear();
            })
        });
        Self { stop, thread }
    }

    fn finish(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Runs `cfg` on `bus` paced by `clock` (what [`execute`] picks; `rmp bench realtime
/// --live-clients` wraps the simulator's bus and the monotonic clock to watch the loop).
pub(crate) fn drive<B: Bus, C: Clock>(
    bus: B,
    clock: C,
    cfg: &Config,
    opts: &RunOptions,
    clock_name: &'static str,
) -> Result<RunOutcome, RunError> {
    let platform = cfg.platform()?;
    let (control, mut supervisor) = build_control(cfg)?;
    if opts.wait_for_robot {
        // A controller with a plan of its own is held at zero after a rejoin; one driven from
        // outside follows only commands sent after it.
        let hold_plan = control.controller().command_timeout_s().is_none();
        supervisor = supervisor.with_wait_for_robot(hold_plan);
    }
    let bus_name = bus.describe().to_string();
    let (sender, handle) = match &opts.log_path {
        Some(p) => {
            let mut o = LogOptions::new()
                .with_queue_capacity(cfg.executor.log_queue_capacity)
                .with_compression(cfg.run.log_compression.resolve(clock_name == "virtual"))
                .with_overwrite(opts.overwrite_log)
                .with_metadata(metadata(cfg, opts, clock_name));
            if clock_name == "virtual" {
                // The loop waits for the writer in virtual time (a queue eighth full wakes it).
                o.queue_capacity = o.queue_capacity.max(1 << 15);
                // A virtual-time run re-runs bit for bit from its config and seed, so it skips
                // the fdatasync of each flush and the final fsync (~10 ms of a 60 s run's
                // ~80 ms). The periodic flush still hands every chunk to the kernel, so a
                // kill -9 loses at most the last flush interval; a power loss may lose more.
                o = o.with_sync_on_flush(false);
            }
            let o = o
                .with_geometry(Some(RobotGeometry::from_parameters(&cfg.robot)))
                .with_split(cfg.run.log_split())
                .with_retention(cfg.run.log_retention());
            let (s, h) = LogWriter::create(p, o)?;
            (Some(s), Some(h))
        }
        None => (None, None),
    };
    let (sender, live, inbox) = start_live(cfg, opts, sender)?;
    let (sender, ros2, inbox) = start_ros2(cfg, opts, sender, inbox, clock.is_virtual())?;
    let signals = RunSignals::new();
    if opts.signals {
        rmp_runtime::executor::signals::install(&signals).map_err(RunError::Signals)?;
    }
    let mut exec = Executor::new(
        bus,
        clock,
        platform,
        control,
        supervisor,
        sender,
        cfg.executor.clone(),
        Arc::clone(&signals),
    );
    if let Some(inbox) = inbox {
        exec.attach_inbox(inbox);
    }
    let total = opts
        .duration_s
        .map(|d| (d / cfg.executor.period_s).round() as u64);
    let progress = Progress::start(&signals, total, opts.progress);
    // Under systemd (Type=notify): READY=1, STATUS= and the watchdog, from a thread of its own
    // that reads the loop's heartbeat (README: "On the robot, unattended").
    let notifier = rmp_runtime::notify::ServiceNotifier::from_env(&signals).unwrap_or_else(|e| {
        eprintln!(
            "rmp run: warning: NOTIFY_SOCKET set but unusable ({e}); systemd gets no notifications"
        );
        None
    });
    // Real-time setup last: only the control thread (this one) gets SCHED_FIFO.
    let rt = rmp_runtime::rt::apply(&cfg.executor.rt);
    if let Err(e) = rt {
        if let Some(n) = notifier {
            n.stop();
        }
        progress.finish();
        return Err(e.into());
    }
    let t0 = Instant::now();
    if let Some(b) = &ros2 {
        b.mark_run_start();
    }
    let report = exec.run(opts.duration_s);
    let loop_wall_s = t0.elapsed().as_secs_f64();
    if let Some(n) = notifier {
        n.stop();
    }
    progress.finish();
    // Dropping the sender ends the publisher: every sink gets what the loop queued.
    drop(exec.take_log());
    // A log that fails (a full disk) does not hide the run: the summary still prints.
    let (log, log_error) = match handle {
        Some(h) => {
            let path = h.path().to_path_buf();
            match h.finish() {
                Ok(stats) => (Some((path, stats)), None),
                Err(e) => (None, Some(e.to_string())),
            }
        }
        None => (None, None),
    };
    let live = live.map(rmp_live::LiveServer::stop);
    if let Some(h) = &live {
        eprintln!("rmp run: live: {h}");
    }
    let ros2 = ros2.map(rmp_ros2::Ros2Bridge::stop);
    if let Some(st) = &ros2 {
        eprintln!("rmp run: ros2: {}", st.summary());
    }
    let wall_s = t0.elapsed().as_secs_f64();
    Ok(RunOutcome {
        report,
        wall_s,
        loop_wall_s,
        log,
        log_error,
        bus: bus_name,
        controller: cfg.run.controller.clone(),
        mode: cfg.run.mode,
        clock: clock_name,
        peak_rss_bytes: peak_rss_bytes(),
        ros2,
        live,
    })
}

/// The log sender (with the live sink attached), the live server and the inbox of a run.
type LiveParts = (
    Option<rmp_log::LogSender>,
    Option<rmp_live::LiveServer>,
    Option<rmp_runtime::inbox::Inbox>,
);

/// Starts the ROS 2 bridge when `[ros2] enabled` (`--ros2`): the loop's records reach it
/// through its sink on the log sender's publisher (a detached sender when there is no log), its commands go
/// into the inbox (the live server's, when both run). A virtual clock is refused: DDS peers
/// live in real time.
fn start_ros2(
    cfg: &Config,
    opts: &RunOptions,
    sender: Option<rmp_log::LogSender>,
    inbox: Option<rmp_runtime::inbox::Inbox>,
    virtual_clock: bool,
) -> Result<LiveParts2, RunError> {
    let s = &cfg.ros2;
    if !s.enabled {
        return Ok((sender, None, inbox));
    }
    let err = |m: String| RunError::Ros2(rmp_ros2::Ros2Error::Settings(m));
    if virtual_clock {
        return Err(err(
            "the ROS 2 bridge needs real-time pacing (rmp run --ros2 paces a simulation itself; \
             add --realtime where the options are built by hand)"
                .into(),
        ));
    }
    let env = std::env::var("ROS_DOMAIN_ID").ok();
    let domain = s.resolve_domain(env.as_deref()).map_err(err)?;
    if s.distro == rmp_ros2::Distro::Humble {
        eprintln!(
            "rmp run: ros2: distro humble: the messages are the same as Jazzy's; this build's \
             ros_discovery_info uses Jazzy's 16-byte GIDs, so Humble's `ros2 node list` may not \
             show the node (topics and services work)"
        );
    }
    let inbox = inbox.unwrap_or_else(|| {
        rmp_runtime::inbox::Inbox::new(rmp_runtime::inbox::DEFAULT_INBOX_CAPACITY).0
    });
    let commands = inbox.sender(rmp_runtime::inbox::Origin::Ros2);
    let platform = cfg.platform()?;
    // The loop's own hold time of a velocity command (the one timeout there is): a stamped
    // /cmd_vel older than it is refused; the external controller's default when another
    // controller runs (it ignores /cmd_vel then anyway).
    let command_timeout_s = cfg
        .build_controller()?
        .command_timeout_s()
        .unwrap_or(rmp_control::external::ExternalConfig::default().motor_timeout_s);
    let info = rmp_ros2::BridgeInfo {
        resolution: rmp_ros2::convert::Resolution::of(&platform),
        wheel_radius_m: cfg.robot.wheel_radius_m,
        half_track_m: cfg.robot.half_track_m,
        robot_description: super::urdf::robot_description(cfg),
        hardware_id: format!(
            "segway-{}{}",
            format!("{:?}", cfg.platform.base).to_lowercase(),
            if matches!(opts.bus, BusChoice::Sim) {
                " (simulated)"
            } else {
                ""
            }
        ),
        command_timeout_s,
        parameters: ros2_parameters(cfg, command_timeout_s),
    };
    let (bridge, tap) = rmp_ros2::Ros2Bridge::start(s, domain, info, commands)?;
    let sender = match sender {
        Some(mut snd) => {
            snd.attach_sink(tap);
            snd
        }
        None => rmp_log::LogSender::detached(tap),
    };
    eprintln!("rmp run: ros2: node {}", bridge.describe());
    if cfg.run.controller != "external" {
        eprintln!(
            "rmp run: ros2: the {} controller ignores /cmd_vel and /goal_pose (use --controller external to drive)",
            cfg.run.controller
        );
    }
    Ok((Some(sender), Some(bridge), Some(inbox)))
}

/// The log sender (with the sinks attached), the ROS 2 bridge and the inbox of a run.
type LiveParts2 = (
    Option<rmp_log::LogSender>,
    Option<rmp_ros2::Ros2Bridge>,
    Option<rmp_runtime::inbox::Inbox>,
);

/// Starts the live server of `opts.live` (if any): the loop's records go to it through its
/// sink on the log sender's publisher (a detached sender when there is no log), its clients' commands into
/// the inbox the executor drains.
fn start_live(
    cfg: &Config,
    opts: &RunOptions,
    sender: Option<rmp_log::LogSender>,
) -> Result<LiveParts, RunError> {
    let Some(settings) = &opts.live else {
        return Ok((sender, None, None));
    };
    let (inbox, commands) =
        rmp_runtime::inbox::Inbox::new(rmp_runtime::inbox::DEFAULT_INBOX_CAPACITY);
    let info = rmp_live::RunInfo {
        controller: cfg.run.controller.clone(),
        mode: cfg.run.mode.as_str().to_string(),
        platform: format!("{:?}", cfg.platform.base).to_lowercase(),
        limits: cfg.command_limits(),
        simulated: matches!(opts.bus, BusChoice::Sim),
    };
    let geometry = RobotGeometry::from_parameters(&cfg.robot);
    let (server, tap) = rmp_live::LiveServer::start(settings, info, geometry, commands)?;
    let sender = match sender {
        Some(mut s) => {
            s.attach_sink(tap);
            s
        }
        None => rmp_log::LogSender::detached(tap),
    };
    eprintln!(
        "rmp run: live view on {url} — in Foxglove: Open connection → Foxglove WebSocket → {url}; layout: examples/foxglove-layout.json",
        url = server.url()
    );
    if cfg.run.controller != "external" {
        eprintln!(
            "rmp run: the {} controller ignores /cmd_vel and /goal_pose (use --controller external to drive)",
            cfg.run.controller
        );
    }
    Ok((Some(sender), Some(server), Some(inbox)))
}

/// Runs a prepared configuration.
pub fn execute(cfg: &Config, opts: &RunOptions) -> Result<RunOutcome, RunError> {
    check_controller_mode(&cfg.run.controller, cfg.run.mode)?;
    let spin = cfg.executor.spin_us * 1000;
    match &opts.bus {
        BusChoice::Sim => {
            if opts.realtime {
                let bus = SimBus::realtime(build_sim(cfg)?);
                drive(bus, MonotonicClock::with_spin(spin), cfg, opts, "realtime")
            } else {
                let bus = SimBus::new(build_sim(cfg)?);
                drive(bus, VirtualClock::new(), cfg, opts, "virtual")
            }
        }
        BusChoice::Can(iface) => {
            let mut bus = SocketCanBus::open(iface)?;
            bus.drain();
            drive(bus, MonotonicClock::with_spin(spin), cfg, opts, "realtime")
        }
        BusChoice::Usb(path) => {
            let mut bus = if opts.wait_for_robot {
                let bus = rmp_runtime::bus::usb::UsbBus::open_reconnecting(path)?;
                if !bus.is_open() {
                    eprintln!(
                        "rmp run: {}: no device yet: waiting for it (and for the robot)",
                        path.display()
                    );
                }
                bus
            } else {
                rmp_runtime::bus::usb::UsbBus::open(path)?
            };
            if let Some(m) = bus.latency_timer().message(&path.display().to_string()) {
                eprintln!("{m}");
            }
            bus.drain();
            drive(bus, MonotonicClock::with_spin(spin), cfg, opts, "realtime")
        }
    }
}

/// A stop a re-arm cleared (`earlier_stops` of the summary).
#[derive(Debug, Clone, serde::Serialize)]
pub struct EarlierStop {
    /// Why: as `stop_reason`.
    pub reason: String,
    /// When, s.
    pub t_s: f64,
}

/// The JSON form of a run summary.
#[derive(Debug, Serialize)]
pub struct SummaryJson<'a> {
    /// How the run ended.
    pub end: String,
    /// Bus.
    pub bus: &'a str,
    /// Clock.
    pub clock: &'a str,
    /// Controller.
    pub controller: &'a str,
    /// Mode.
    pub mode: &'a str,
    /// Robot time, s.
    pub duration_s: f64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Robot time / wall time.
    pub speed_x_realtime: f64,
    /// Time armed, s.
    pub armed_at_s: Option<f64>,
    /// First safe stop.
    pub first_safe_stop: Option<String>,
    /// Time of the first safe stop, s.
    pub first_safe_stop_s: Option<f64>,
    /// Why the robot was stopped: `signal SIGHUP`, `duration end`, `operator request`,
    /// `fault: ...`, `start-up failed: ...` (null only for a run aborted before any stop).
    pub stop_reason: Option<String>,
    /// When, s.
    pub stop_reason_s: Option<f64>,
    /// The stops before `stop_reason` that a re-arm cleared, oldest first.
    pub earlier_stops: Vec<EarlierStop>,
    /// Tracking and attitude.
    pub motion: rmp_runtime::executor::MotionSummary,
    /// Timing.
    pub timing: rmp_runtime::executor::TimingSummary,
    /// Counters.
    pub counters: rmp_runtime::executor::RunCounters,
    /// Log path.
    pub log: Option<String>,
    /// Why the log could not be written to its end (e.g. no space left on device), if so.
    pub log_error: Option<String>,
    /// Log counters.
    pub log_stats: Option<LogStats>,
    /// Peak RSS, bytes.
    pub peak_rss_bytes: Option<u64>,
    /// The ROS 2 bridge's measurements (with `--ros2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Json>,
    /// The live server's health at the end (with `--live`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<&'a rmp_live::HealthReport>,
}

/// The ROS 2 bridge's part of the JSON summary.
#[derive(Debug, Serialize)]
pub struct Ros2Json {
    /// `/cmd_vel` taken off DDS → the next 0x413 written: median, ms.
    pub cmd_vel_to_command_median_ms: Option<f64>,
    /// p99, ms.
    pub cmd_vel_to_command_p99_ms: Option<f64>,
    /// Max, ms.
    pub cmd_vel_to_command_max_ms: Option<f64>,
    /// Latency samples.
    pub cmd_vel_samples: usize,
    /// From the participant's creation to the first discovered `/odom` reader, ms.
    pub first_odom_reader_ms: Option<f64>,
    /// Messages published.
    pub published: u64,
    /// Commands queued.
    pub commands: u64,
    /// Input refused.
    pub rejected: u64,
    /// DDS write or read failures.
    pub dds_errors: u64,
    /// Loop records lost on the way to the bridge.
    pub records_dropped: u64,
}

impl RunOutcome {
    /// The JSON summary.
    pub fn json(&self) -> SummaryJson<'_> {
        let r = &self.report;
        SummaryJson {
            end: match r.end {
                RunEnd::Completed => "completed".into(),
                RunEnd::Aborted => "aborted".into(),
                RunEnd::StartupFailed(e) => format!("startup-failed: {e}"),
            },
            bus: &self.bus,
            clock: self.clock,
            controller: &self.controller,
            mode: self.mode.as_str(),
            duration_s: r.duration_s,
            wall_s: self.wall_s,
            speed_x_realtime: if self.wall_s > 0.0 {
                r.duration_s / self.wall_s
            } else {
                0.0
            },
            armed_at_s: r.armed_at_s,
            first_safe_stop: r.first_safe_stop.map(|(_, s)| format!("{s:?}")),
            first_safe_stop_s: r.first_safe_stop.map(|(t, _)| t),
            stop_reason: r.stop_cause.map(|(_, c)| c.to_string()),
            stop_reason_s: r.stop_cause.map(|(t, _)| t),
            earlier_stops: r
                .earlier_stops
                .iter()
                .map(|(t_s, c)| EarlierStop {
                    reason: c.to_string(),
                    t_s,
                })
                .collect(),
            motion: r.motion,
            timing: r.timing,
            counters: r.counters,
            log: self.log.as_ref().map(|(p, _)| p.display().to_string()),
            log_error: self.log_error.clone(),
            log_stats: self.log.as_ref().map(|(_, s)| *s),
            peak_rss_bytes: self.peak_rss_bytes,
            ros2: self.ros2.as_ref().map(|b| Ros2Json {
                cmd_vel_to_command_median_ms: b.latency_ms(0.5),
                cmd_vel_to_command_p99_ms: b.latency_ms(0.99),
                cmd_vel_to_command_max_ms: b.latency_ms(1.0),
                cmd_vel_samples: b.cmd_latency_us.len(),
                first_odom_reader_ms: b.first_odom_reader_ms,
                published: b.published,
                commands: b.commands,
                rejected: b.rejected,
                dds_errors: b.dds_errors,
                records_dropped: b.records_dropped,
            }),
            live: self.live.as_ref(),
        }
    }

    /// The human summary.
    pub fn text(&self) -> String {
        let r = &self.report;
        let us = |s: f64| s * 1e6;
        let mut o = String::new();
        let speed = if self.wall_s > 0.0 {
            r.duration_s / self.wall_s
        } else {
            0.0
        };
        o.push_str(&format!(
            "rmp run: {:.2} s of robot time in {:.2} s wall ({:.0}x real time) — {} on {}, {} mode, {} clock\n",
            r.duration_s,
            self.wall_s,
            speed,
            self.controller,
            self.bus,
            self.mode.as_str(),
            self.clock
        ));
        match r.end {
            RunEnd::StartupFailed(e) => o.push_str(&format!("  start-up FAILED: {e}\n")),
            RunEnd::Aborted => o.push_str("  aborted by a second signal\n"),
            RunEnd::Completed => {}
        }
        if let Some(t) = r.armed_at_s {
            o.push_str(&format!("  armed at {t:.2} s\n"));
        }
        let m = &r.motion;
        if m.tracked_cycles > 0 {
            // The second half is t >= half the requested duration, as in `rmp log summary`;
            // NaN when no cycle of it was tracked (tracking ended early).
            let late = if m.tracking_max_second_half_m.is_finite() {
                format!(
                    "max over the second half {:.3} m",
                    m.tracking_max_second_half_m
                )
            } else {
                "no tracked cycle in the second half".to_string()
            };
            o.push_str(&format!(
                "  tracking error: rms {:.3} m, max {:.3} m, {late}, final {:.3} m\n",
                m.tracking_rms_m, m.tracking_max_m, m.tracking_final_m
            ));
        }
        o.push_str(&format!(
            "  max |pitch|: {:.2}°",
            m.max_abs_pitch_rad.to_degrees()
        ));
        if m.estimate_error_rms_m > 0.0 {
            o.push_str(&format!(
                "; odometry vs truth: rms {:.4} m",
                m.estimate_error_rms_m
            ));
        }
        o.push('\n');
        let t = &r.timing;
        o.push_str(&format!(
            "  timing: {} cycles, {} overruns, {} skipped; compute median {:.1} µs, p99 {:.1} µs",
            t.cycles,
            t.overruns,
            t.skipped_cycles,
            us(t.compute.median_s),
            us(t.compute.p99_s)
        ));
        if self.clock == "realtime" {
            o.push_str(&format!(
                "; wake-up jitter median {:.0} µs, p99 {:.0} µs, max {:.0} µs; status→command p99 {:.1} µs; status age median {:.0} µs, p99 {:.0} µs, max {:.0} µs",
                us(t.wake_jitter.median_s),
                us(t.wake_jitter.p99_s),
                us(t.wake_jitter.max_s),
                us(t.status_to_command.p99_s),
                us(t.status_age.median_s),
                us(t.status_age.p99_s),
                us(t.status_age.max_s)
            ));
        }
        o.push('\n');
        let c = &r.counters;
        match r.first_safe_stop {
            Some((t, reason)) => o.push_str(&format!(
                "  faults: {} safe stop(s), first at {t:.2} s: {reason}\n",
                c.safe_stops
            )),
            None => o.push_str("  faults: no safe stop\n"),
        }
        if let Some((t, cause)) = r.stop_cause {
            o.push_str(&format!("  stopped at {t:.2} s: {cause}\n"));
        }
        for (t, cause) in r.earlier_stops.iter() {
            o.push_str(&format!("  earlier stop at {t:.2} s (re-armed): {cause}\n"));
        }
        if r.earlier_stops.more > 0 {
            o.push_str(&format!(
                "  … and {} more earlier stops\n",
                r.earlier_stops.more
            ));
        }
        if c.hazard_warnings + c.timing_degradations > 0 {
            o.push_str(&format!(
                "  warnings: {} robot hazard bit(s) raised, {} timing degradation(s), {} cycles at degraded limits\n",
                c.hazard_warnings, c.timing_degradations, c.degraded_limit_cycles
            ));
        }
        if c.commands_refused > 0 {
            o.push_str(&format!(
                "  commands: {} outside command(s) refused (command authority: see command-refused on /events)\n",
                c.commands_refused
            ));
        }
        if c.assembly_events
            + c.error_frames
            + c.foreign_frames
            + c.tx_queue_full
            + c.bus_failures
            + c.control_faults
            + c.link_resyncs
            > 0
        {
            o.push_str(&format!(
                "  bus: {} frames in, {} out; {} rejected/incomplete, {} error frames, {} foreign, {} tx-queue-full, {} bus failures, {} control faults, {} degraded cycles\n",
                c.rx_frames,
                c.tx_frames,
                c.assembly_events,
                c.error_frames,
                c.foreign_frames,
                c.tx_queue_full,
                c.bus_failures,
                c.control_faults,
                c.degraded_cycles
            ));
        }
        if c.second_writer_frames > 0 {
            o.push_str(&format!(
                "  SECOND WRITER: {} command frame(s) (0x413) on the bus that this run did not send: another program commands the robot (safe stop)\n",
                c.second_writer_frames
            ));
        }
        if c.link_resyncs > 0 {
            o.push_str(&format!(
                "  usb: {} resyncs ({} checksum errors), {} bytes discarded\n",
                c.link_resyncs, c.link_checksum_errors, c.link_discarded_bytes
            ));
        }
        if let Some(e) = &self.log_error {
            o.push_str(&format!(
                "  log: FAILED: {e}; the file holds what was flushed before\n"
            ));
        }
        if let Some((p, s)) = &self.log {
            o.push_str(&format!(
                "  log: {} ({} records, {} dropped, {:.1} MB, {} chunks{})\n",
                p.display(),
                s.written,
                s.dropped,
                s.bytes as f64 / 1e6,
                match s.compression {
                    LogCompression::None => "uncompressed",
                    c => c.as_str(),
                },
                match s.parts {
                    0 | 1 => String::new(),
                    n => format!(", {n} parts: the tools read them all from the first"),
                }
            ));
            if s.deleted_files > 0 {
                o.push_str(&format!(
                    "  log retention: {} old file(s) deleted ({:.1} MB; see /events)\n",
                    s.deleted_files,
                    s.deleted_bytes as f64 / 1e6
                ));
            }
            if s.compression == LogCompression::None {
                o.push_str(&format!(
                    "  shrink it (~6x): rmp log compress {}\n",
                    p.display()
                ));
            }
            o.push_str(&format!(
                "  plot it: rmp plot {} -o run.png    (or: rmp log summary {})\n",
                p.display(),
                p.display()
            ));
        }
        o
    }
}

/// `[ros2] motor_timeout_s` (> 0) becomes the `external` controller's `motor_timeout_s`, the
/// one timeout the command path has; the same field given differently in
/// `[controller.external]` is refused (two sources would disagree).
fn apply_ros2_motor_timeout(cfg: &mut Config) -> Result<(), RunError> {
    let t = cfg.ros2.motor_timeout_s;
    let table = cfg.controller.entry("external".to_string()).or_default();
    if let Some(v) = table.get("motor_timeout_s") {
        let given = v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
        if given != Some(t) {
            return Err(arg_err(
                "ros2.motor_timeout_s",
                format!(
                    "{t} s differs from [controller.external] motor_timeout_s = {v}: give it in one place"
                ),
            ));
        }
    }
    table.insert("motor_timeout_s".into(), toml::Value::Float(t));
    Ok(())
}

/// The live server's settings for `--live [ADDR]` (None without `--live`): `[live]` with the
/// address from the command line, if one was given; a warning for a non-loopback address.
fn live_settings(args: &Args, cfg: &Config) -> Result<Option<rmp_live::LiveSettings>, RunError> {
    let Some(addr) = &args.live else {
        return Ok(None);
    };
    let mut s = cfg.live.clone();
    if !addr.trim().is_empty() {
        s.address = addr.trim().to_string();
    }
    let parsed = rmp_live::parse_address(&s.address)?;
    if let Some(w) = rmp_live::exposure_warning(&parsed) {
        eprintln!("{w}");
    }
    Ok(Some(s))
}

/// Reports on stderr, before the run starts, a disk too full for what the log may grow to
/// under the retention settings (the numbers `rmp doctor`'s `disk.free` uses).
fn report_disk(log: &Path, cfg: &Config) {
    use rmp_log::retention::{DiskVerdict, disk_verdict, free_bytes, own_bytes};
    let dir = match log.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let free = match free_bytes(dir) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("rmp run: warning: free disk in {}: {e}", dir.display());
            return;
        }
    };
    match disk_verdict(free, own_bytes(dir), &cfg.run.log_retention()) {
        DiskVerdict::Enough => {}
        DiskVerdict::Low(what) => eprintln!(
            "rmp run: warning: disk low in {}: {what}; set run.log_keep_gb below the free space (rmp doctor checks it)",
            dir.display()
        ),
        DiskVerdict::Full(what) => eprintln!(
            "rmp run: warning: disk nearly full in {}: {what}; the log may stop when it is full (the run goes on)",
            dir.display()
        ),
    }
}

/// Runs `rmp run`.
pub fn run(args: Args) -> Result<ExitCode, RunError> {
    let cfg = prepare_config(&args)?;
    let bus = match &args.bus {
        Some(b) => BusChoice::from_arg(b),
        None => BusChoice::Sim,
    };
    let duration_s = match (&bus, args.duration, cfg.run.duration_s) {
        // a bus run without --duration runs until SIGINT
        (BusChoice::Can(_) | BusChoice::Usb(_), None, _) if args.config.is_none() => None,
        (_, _, d) if d > 0.0 => Some(d),
        _ => None,
    };
    let log_path = match (&args.log, args.no_log) {
        (_, true) => None,
        (Some(p), false) => Some(p.clone()),
        // Only the default log directory is created; a --log path's directory must exist.
        (None, false) => {
            std::fs::create_dir_all(&cfg.run.log_dir).map_err(|source| LogError::Io {
                path: cfg.run.log_dir.clone(),
                source,
            })?;
            Some(default_log_path(&cfg.run.log_dir))
        }
    };
    if let Some(p) = &log_path {
        report_disk(p, &cfg);
    }
    let live = live_settings(&args, &cfg)?;
    if live.is_some() && !args.realtime && matches!(bus, BusChoice::Sim) {
        eprintln!("rmp run: --live paces the simulation in real time (as --realtime)");
    }
    if cfg.ros2.enabled && !args.realtime && matches!(bus, BusChoice::Sim) {
        eprintln!("rmp run: --ros2 paces the simulation in real time (as --realtime)");
    }
    let wait_for_robot = args.wait_for_robot || (cfg.ros2.enabled && bus.is_real());
    let opts = RunOptions {
        realtime: args.realtime || bus.is_real() || live.is_some() || cfg.ros2.enabled,
        bus,
        log_path,
        overwrite_log: args.overwrite,
        progress: !args.quiet && !args.json && std::io::stderr().is_terminal(),
        signals: true,
        duration_s,
        live,
        wait_for_robot,
    };
    let outcome = execute(&cfg, &opts)?;
    if args.json {
        let mut text = serde_json::to_string_pretty(&outcome.json()).unwrap_or_default();
        text.push('\n');
        print_stdout(&text);
    } else if !args.quiet {
        print_stdout(&outcome.text());
    }
    if let Some(e) = &outcome.log_error {
        eprintln!("rmp run: log: {e}");
    }
    Ok(match outcome.report.end {
        RunEnd::Completed if outcome.log_error.is_some() => ExitCode::FAILURE,
        RunEnd::Completed => ExitCode::SUCCESS,
        RunEnd::Aborted => ExitCode::from(130),
        RunEnd::StartupFailed(e) => {
            eprintln!("rmp run: {e}");
            ExitCode::from(2)
        }
    })
}

/// What the ROS 2 parameters show besides `[ros2]`: the safety filter's limits in force and,
/// with `--controller external`, `[controller.external]`'s numbers (dotted, as in the file).
fn ros2_parameters(cfg: &Config, command_timeout_s: f64) -> rmp_ros2::ParamInfo {
    let l = cfg.command_limits();
    let external = (cfg.run.controller == "external").then(|| {
        let body = cfg.controller_toml("external").unwrap_or_default();
        let ext: rmp_control::external::ExternalConfig = toml::from_str(&body).unwrap_or_default();
        let mut out = Vec::new();
        if let Ok(v) = serde_json::to_value(ext) {
            flatten_numbers("", &v, &mut out);
        }
        out
    });
    rmp_ros2::ParamInfo {
        limits: [
            l.max_v_m_s,
            l.max_omega_rad_s,
            l.max_accel_m_s2,
            l.max_yaw_accel_rad_s2,
        ],
        external,
        command_timeout_s,
    }
}

/// The numbers of a JSON tree by dotted path (arrays and strings left out).
fn flatten_numbers(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((prefix.to_string(), x));
            }
        }
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten_numbers(&p, x, out);
            }
        }
        _ => {}
    }
}
