//! One TOML configuration of every setting: the run, the executor, the supervisor, the
//! command limits, the controllers (rmp-control), the robot (rmp-model), the platform scale
//! table (rmp-can) and the simulator (rmp-sim).
//!
//! Every table is optional and every field has a default (`rmp config print-default` writes
//! them all, commented). Unknown keys are errors. A bad config fails with the file, line and
//! dotted field: `robot.toml:14:1: field `executor.period_s`: invalid type: string "x",
//! expected f64`.
//!
//! Every number has a physical range ([`bounds`]); every `[controller.<name>]` section is read
//! into its controller's config and built, whether that controller is the one to run or not
//! ([`controllers`]); an array must hold exactly the values its field has.

pub mod bounds;
pub mod comments;
pub mod controllers;
pub mod limits;
pub mod locate;
pub mod overrides;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use limits::LimitSettings;
use rmp_can::{Platform, PlatformConfig};
use rmp_control::CommandLimits;
use rmp_model::{Parameters, Pose};
use rmp_sim::SimConfig;
use serde::{Deserialize, Serialize};

use rmp_runtime::executor::ExecutorSettings;
use rmp_runtime::supervisor::{DriveMode, SupervisorConfig};

/// The default controller: the Oriolo tracker on the thesis' 1 m circle.
pub const DEFAULT_CONTROLLER: &str = "oriolo-tracker";

/// What to run (the `[run]` table; the command line overrides it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSettings {
    /// Operational mode: "balance" (the robot balances itself; the controller commands v, ω) or
    /// "tractor".
    pub mode: DriveMode,
    /// Controller, by kebab-case name (`rmp run --help` lists the registered names; `external`:
    /// commands from outside, rmp run --live or --ros2). Its settings: \[controller.\<name>\].
    pub controller: String,
    /// Robot time to run, s; then a controlled stop (ramp to zero, zero for
    /// supervisor.stop_hold_s). 0 = until SIGINT.
    pub duration_s: f64,
    /// Initial pose and pitch `[x_m, y_m, theta_rad, pitch_rad]`: the odometry's start and,
    /// in simulation, the simulated robot's.
    pub x0: [f64; 4],
    /// Seed of every random stream of the simulator (sensor noise, corrupted payloads): same seed,
    /// same run, bit for bit.
    pub seed: u64,
    /// Directory of `runs/<timestamp>.mcap` logs.
    pub log_dir: PathBuf,
    /// Chunk compression of the log: "auto" = zstd when a real clock paces the run (robot, --bus,
    /// --realtime), none in virtual time (there zstd would make the log writer, not the loop, bound
    /// the run; logs are ~2.6x larger, ~8.8 MB a minute: `rmp log compress` shrinks them); or
    /// "zstd", "lz4", "none".
    pub log_compression: rmp_log::LogCompressionSetting,
    /// Start a new log part once the part being written holds this many MB (10^6 bytes), at
    /// the next cycle boundary; 0 = no size limit. Parts are `<run>-0001.mcap`, `-0002`, ...,
    /// each a complete MCAP file; every rmp tool reads a run's parts as one.
    pub log_split_mb: f64,
    /// Start a new log part once the part being written spans this many minutes of run time;
    /// 0 = no time limit (with log_split_mb also 0: one file per run, `<run>.mcap`).
    pub log_split_minutes: f64,
    /// Keep at most this many GB (10^9 bytes) of rmp's run logs in run.log_dir: the oldest
    /// finished runs are deleted first, at the start of a run and at every new part (logged on
    /// /events); 0 = no quota. Only files rmp wrote are deleted: default run names
    /// (`<UTC timestamp>[-N][-NNNN].mcap`) whose MCAP header says rmp wrote them.
    pub log_keep_gb: f64,
    /// Delete rmp's run logs in run.log_dir older than this many days (by their newest file),
    /// with the same rules as log_keep_gb; 0 = no age limit.
    pub log_keep_days: f64,
}

impl Default for RunSettings {
    fn default() -> Self {
        Self {
            mode: DriveMode::Balance,
            controller: DEFAULT_CONTROLLER.to_string(),
            duration_s: 60.0,
            x0: [0.0; 4],
            seed: 1,
            log_dir: PathBuf::from("runs"),
            log_compression: rmp_log::LogCompressionSetting::Auto,
            log_split_mb: 0.0,
            log_split_minutes: 0.0,
            log_keep_gb: 0.0,
            log_keep_days: 0.0,
        }
    }
}

impl RunSettings {
    /// The initial pose (x, y, θ).
    pub fn initial_pose(&self) -> Pose {
        Pose::new(self.x0[0], self.x0[1], self.x0[2])
    }

    /// When the log starts a new part (`log_split_mb`, `log_split_minutes`).
    pub fn log_split(&self) -> rmp_log::LogSplit {
        rmp_log::LogSplit {
            max_bytes: (self.log_split_mb * 1e6) as u64,
            max_duration_ns: (self.log_split_minutes * 60e9) as u64,
        }
    }

    /// Which old runs are deleted (`log_keep_gb`, `log_keep_days`), keeping room under the
    /// quota for one more part of `log_split_mb`.
    pub fn log_retention(&self) -> rmp_log::retention::Retention {
        rmp_log::retention::Retention {
            keep_bytes: (self.log_keep_gb * rmp_log::retention::GB) as u64,
            // NaN, negative or infinite (refused by the bounds anyway): no age limit.
            keep_age: std::time::Duration::try_from_secs_f64(self.log_keep_days * 86_400.0)
                .unwrap_or_default(),
            reserve_bytes: (self.log_split_mb * 1e6) as u64,
        }
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// What to run. Command-line options override these.
    pub run: RunSettings,
    /// The 100 Hz loop: read frames -> status set -> estimate -> controller -> safety filter ->
    /// supervisor -> one 0x413.
    pub executor: ExecutorSettings,
    /// Safety rules: start-up handshake, monitors, latched safe stop, controlled stop.
    pub supervisor: SupervisorConfig,
    /// Safety filter every command passes through (built-in controllers, external, goals):
    /// saturation, rate limit, NaN -> 0 (a fault: safe stop). Every field is optional: an absent
    /// one is derived from \[robot\] for run.mode. Balance mode: what a balancing robot can follow.
    /// It accelerates only by leaning; the steady lean of an acceleration a is a = m_p g l_p
    /// sin(lean) / (m_p l_p cos(lean) + m11 r) (model (4.4)), about 3.9 m/s² per rad for the
    /// RMP-100, so the 0.13 rad lean margin (half the 0.26 rad of the supports) allows 0.51 m/s²;
    /// the speed keeps the balance loop's headroom and a quarter of the wheel speed budget for
    /// turning (1.93 m/s); the turn rate fits that share and half the tipping lateral acceleration
    /// at full speed (1.69 rad/s); yaw acceleration a quarter of the continuous torque (7.9
    /// rad/s²). Tractor mode: what rmp's balance loop may command to the wheel servos: table 4.1's
    /// 2.8 m/s, 2.5 rad/s, and the rates a third of the peak torque gives through (7.1) (5.18 m/s²,
    /// 37.3 rad/s²). The supervisor's stop ramps never exceed the acceleration limits. See
    /// rmp-model's envelope module.
    pub limits: LimitSettings,
    /// Per-controller settings (rmp-control); defaults are the thesis' gains. Only
    /// \[controller.\<run.controller>\] is used.
    pub controller: BTreeMap<String, toml::Table>,
    /// The robot (rmp-model): thesis tables 4.1 and 4.2 for the RMP-100.
    pub robot: Parameters,
    /// CAN scale table (rmp-can): base = "rmp100" | "rmp200", plus any override, e.g.
    /// displacement_counts_per_m = 80362.0 (firmware reporting odometry 2x off), wire_yaw =
    /// "counter_clockwise". Overridable fields: angle_counts_per_deg,
    /// angular_rate_counts_per_deg_s, wheel_velocity_counts_per_m_s, displacement_counts_per_m,
    /// yaw_displacement_counts_per_rev, motor_torque_counts_per_nm, servo_frame_s,
    /// powerbase_battery_counts_per_v, ui_battery_offset_v, ui_battery_v_per_count,
    /// velocity_command_counts_per_m_s, turn_command_counts_per_rad_s,
    /// velocity_command_limit_counts, turn_command_limit_counts, wire_yaw, signs. Signs
    /// (\[platform.signs\], each "same" or "negated"; `rmp bringup` measures them on the robot and
    /// writes this table): pitch, pitch_rate, roll, roll_rate, left_wheel_velocity,
    /// right_wheel_velocity, left_wheel_displacement, right_wheel_displacement (default "same"),
    /// yaw_rate, yaw_displacement, turn_command, turn_echo (default "negated": clockwise positive
    /// on the wire; wire_yaw sets all four).
    pub platform: PlatformConfig,
    /// The simulated robot (rmp-sim), used by `rmp run --sim` (the default) and `rmp sim --bus`.
    /// \[sim.robot\] and \[sim.platform\] default to \[robot\] and \[platform\]; give them to
    /// simulate a robot that differs from the one the controllers assume. The initial pose and
    /// pitch come from run.x0.
    pub sim: SimConfig,
    /// The live view and teleop server of `rmp run --live [ADDR]` (Foxglove WebSocket, subprotocol
    /// foxglove.sdk.v1). Loopback by default: any other address lets anyone on that network drive
    /// the robot. A guard takes each connection first (web origins, Host names, connection cap,
    /// handshake timeout, frame size, stalled clients); Foxglove's web app needs
    /// `allowed_origins = ["https://app.foxglove.dev"]`.
    pub live: rmp_live::LiveSettings,
    /// The ROS 2 bridge of `rmp run --ros2` (a DDS participant through ros2-client/RustDDS; no ROS
    /// installation needed). Topics under the namespace: cmd_vel, goal_pose in; odom, tf,
    /// joint_states, imu, battery/powerbase, battery/ui, diagnostics out; services ~/stop, ~/rearm
    /// (std_srvs/Trigger). Anyone on the DDS domain's network can drive the robot: restrict it with
    /// only_networks.
    pub ros2: rmp_ros2::Ros2Settings,
    /// Which optional tables the file gave explicitly.
    #[serde(skip)]
    pub explicit: Explicit,
}

/// Tables given explicitly in the file (they then win over the shared defaults).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Explicit {
    /// `[sim.robot]` was given: the simulated robot differs from `[robot]`.
    pub sim_robot: bool,
    /// `[sim.platform]` was given.
    pub sim_platform: bool,
}

/// A configuration that cannot be used: where and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.render())]
pub struct ConfigError {
    /// The file (None for the built-in defaults and command-line values).
    pub file: Option<PathBuf>,
    /// Line, 1-based, when known.
    pub line: Option<usize>,
    /// Column, 1-based, when known.
    pub column: Option<usize>,
    /// Dotted field, when known.
    pub field: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl ConfigError {
    fn render(&self) -> String {
        let mut s = String::new();
        match &self.file {
            Some(f) => s.push_str(&f.display().to_string()),
            None => s.push_str("config"),
        }
        if let Some(l) = self.line {
            s.push_str(&format!(":{l}"));
            if let Some(c) = self.column {
                s.push_str(&format!(":{c}"));
            }
        }
        s.push_str(": ");
        if let Some(f) = &self.field {
            s.push_str(&format!("field `{f}`: "));
        }
        s.push_str(&self.message);
        s
    }

    /// An error about `field`, located in `text` if it appears there.
    pub fn at_field(file: Option<&Path>, text: Option<&str>, field: &str, message: String) -> Self {
        let loc = text.and_then(|t| locate::find_field(t, field));
        Self {
            file: file.map(Path::to_path_buf),
            line: loc.as_ref().map(|l| l.line),
            column: loc.as_ref().map(|l| l.column),
            field: Some(field.to_string()),
            message,
        }
    }
}

/// Why reading a config file failed.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid configuration.
    #[error(transparent)]
    Invalid(#[from] ConfigError),
}

struct MergeError {
    path: Option<String>,
    message: String,
}

/// The 1-based column of `word` on 1-based `line` of `text`, searched from column `from`.
fn column_of_word(text: &str, line: usize, from: usize, word: &str) -> Option<usize> {
    let l = text.split('\n').nth(line.checked_sub(1)?)?;
    let start = l
        .char_indices()
        .nth(from.saturating_sub(1))
        .map_or(l.len(), |(i, _)| i);
    let pos = l[start..].find(word)?;
    Some(l[..start + pos].chars().count() + 1)
}

/// First backtick-quoted word of a message (serde names unknown/missing fields that way).
fn quoted_word(msg: &str) -> Option<&str> {
    let start = msg.find('`')? + 1;
    let len = msg[start..].find('`')?;
    Some(&msg[start..start + len])
}

impl Config {
    /// Parses and validates a TOML text (`file` names it in errors).
    pub fn from_toml_str(text: &str, file: Option<&Path>) -> Result<Self, ConfigError> {
        let direct: Result<Config, toml::de::Error> = toml::from_str(text);
        let mut cfg = match direct {
            Ok(c) => c,
            // Tables of other crates without serde defaults (e.g. a partial [robot]): fill the
            // missing fields from the defaults, then read again.
            Err(e) if e.message().starts_with("missing field") => Self::merged_with_defaults(text)
                .map_err(|m| {
                    let field = m.path.clone();
                    let loc = field.as_deref().and_then(|f| locate::find_field(text, f));
                    ConfigError {
                        file: file.map(Path::to_path_buf),
                        line: loc.as_ref().map(|l| l.line),
                        column: loc.as_ref().map(|l| l.column),
                        field,
                        message: m.message,
                    }
                })?,
            Err(e) => return Err(Self::located(text, file, &e)),
        };
        let sections = controllers::ControllerSections::from_config_text(text)
            .map_err(|e| Self::located(text, file, &e))?;
        if let Ok(table) = text.parse::<toml::Table>() {
            if let Some(sim) = table.get("sim").and_then(|v| v.as_table()) {
                cfg.explicit.sim_robot = sim.contains_key("robot");
                cfg.explicit.sim_platform = sim.contains_key("platform");
            }
            cfg.check_array_lengths(&table, &sections, file, text)?;
        }
        cfg.validate(file, Some(text))?;
        Ok(cfg)
    }

    /// Every array of the file must have as many values as was read from it: a fixed-size
    /// field such as `run.x0` would otherwise drop a fifth value silently.
    fn check_array_lengths(
        &self,
        given: &toml::Table,
        sections: &controllers::ControllerSections,
        file: Option<&Path>,
        text: &str,
    ) -> Result<(), ConfigError> {
        let mut read = toml::Table::try_from(self).map_err(|e| ConfigError {
            file: file.map(Path::to_path_buf),
            line: None,
            column: None,
            field: None,
            message: format!("cannot be represented as TOML: {e}"),
        })?;
        read.insert(
            "controller".into(),
            toml::Value::Table(sections.to_tables()),
        );
        bounds::check_lengths(
            &toml::Value::Table(given.clone()),
            &toml::Value::Table(read),
        )
        .map_err(|v| Self::violation(file, Some(text), &v))
    }

    /// A [`bounds::Violation`] as an error located in `text`: the field is shown with its
    /// array index (`run.x0[3]`) and located by the array's key.
    fn violation(file: Option<&Path>, text: Option<&str>, v: &bounds::Violation) -> ConfigError {
        let mut key = Vec::new();
        let mut shown = String::new();
        for seg in v.path.split('.') {
            if seg.parse::<usize>().is_ok() {
                shown.push_str(&format!("[{seg}]"));
            } else {
                if !shown.is_empty() {
                    shown.push('.');
                }
                shown.push_str(seg);
                if !shown.contains('[') {
                    key.push(seg);
                }
            }
        }
        let mut e = ConfigError::at_field(file, text, &key.join("."), v.message.clone());
        e.field = Some(shown);
        e
    }

    /// Every number within its physical range ([`bounds::BOUNDS`]).
    fn check_bounds(&self, file: Option<&Path>, text: Option<&str>) -> Result<(), ConfigError> {
        let value = toml::Value::try_from(self).map_err(|e| ConfigError {
            file: file.map(Path::to_path_buf),
            line: None,
            column: None,
            field: None,
            message: format!("cannot be represented as TOML: {e}"),
        })?;
        bounds::check(&value, &Self::default_tree()).map_err(|v| Self::violation(file, text, &v))
    }

    /// The default configuration as TOML, every controller's section with its defaults.
    fn default_tree() -> toml::Value {
        let mut t = toml::Table::try_from(Config::default()).unwrap_or_default();
        t.insert(
            "controller".into(),
            toml::Value::Table(controllers::ControllerSections::all_defaults().to_tables()),
        );
        toml::Value::Table(t)
    }

    /// No fault may start after the run has ended: the duration, then at most the controlled
    /// stop (the ramp from the largest allowed speed at the stop deceleration, and the hold).
    /// Faults during the stop are meant (an e-stop during the ramp); later ones never happen.
    fn check_fault_times(
        &self,
        file: Option<&Path>,
        text: Option<&str>,
    ) -> Result<(), ConfigError> {
        let duration = self.run.duration_s;
        if duration <= 0.0 {
            return Ok(()); // until SIGINT: every start time may come
        }
        let s = &self.supervisor;
        let limits = self.command_limits();
        let ramp = (limits.max_v_m_s / s.stop_decel_m_s2)
            .max(limits.max_omega_rad_s / s.stop_turn_decel_rad_s2);
        let end = duration + ramp + s.stop_hold_s;
        for entry in &self.sim.faults {
            let Ok(plan) = entry.parse::<rmp_sim::FaultPlan>() else {
                continue; // reported by the simulator's own check, with its position
            };
            for f in &plan.faults {
                let start = f.start_ns as f64 * 1e-9;
                if start > end {
                    return Err(ConfigError::at_field(
                        file,
                        text,
                        "sim.faults",
                        format!(
                            "fault `{f}` starts at {start} s, after the run has ended \
                             (run.duration_s = {duration} s, then at most {:.2} s of controlled stop)",
                            end - duration
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn located(text: &str, file: Option<&Path>, e: &toml::de::Error) -> ConfigError {
        let message = e.message().trim_end().to_string();
        let (line, mut column, mut field) = match e.span() {
            Some(span) => {
                let l = locate::at_offset(text, span.start);
                (Some(l.line), Some(l.column), l.field)
            }
            None => (None, None, None),
        };
        // "unknown field `x`" points at the key; make the field the full dotted path
        if let (Some(f), Some(word)) = (field.as_ref(), quoted_word(&message))
            && message.starts_with("unknown field")
            && !f.ends_with(word)
        {
            field = Some(format!("{f}.{word}"));
        }
        // ... and the column the key itself (an unknown table name is reported at its parent,
        // `[controller.bogus]` at `controller`).
        if let (Some(l), Some(c), Some(word)) = (line, column, quoted_word(&message))
            && message.starts_with("unknown field")
        {
            column = Some(column_of_word(text, l, c, word).unwrap_or(c));
        }
        ConfigError {
            file: file.map(Path::to_path_buf),
            line,
            column,
            field,
            message,
        }
    }

    fn merged_with_defaults(text: &str) -> Result<Config, MergeError> {
        let user: toml::Table = toml::from_str(text).map_err(|e| MergeError {
            path: None,
            message: e.message().to_string(),
        })?;
        let mut base = toml::Table::try_from(Config::default()).map_err(|e| MergeError {
            path: None,
            message: e.to_string(),
        })?;
        fn merge(base: &mut toml::Table, user: toml::Table) {
            for (k, v) in user {
                match (base.get_mut(&k), v) {
                    (Some(toml::Value::Table(b)), toml::Value::Table(u)) => merge(b, u),
                    (_, v) => {
                        base.insert(k, v);
                    }
                }
            }
        }
        merge(&mut base, user);
        Config::deserialize(toml::Value::Table(base)).map_err(|e| {
            let msg = e.to_string();
            // the error names its key path as "in `a.b`"
            let path = msg
                .lines()
                .find_map(|l| l.strip_prefix("in `").and_then(|r| r.strip_suffix('`')))
                .map(str::to_string);
            MergeError {
                path,
                message: e.message().trim_end().to_string(),
            }
        })
    }

    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        let text = rmp_log::files::read_text(path, rmp_log::files::CONFIG).map_err(|source| {
            LoadError::Read {
                path: path.to_path_buf(),
                source,
            }
        })?;
        Ok(Self::from_toml_str(&text, Some(path))?)
    }

    /// The limits of the safety filter in force for this run: `[limits]`'s fields, the others
    /// derived from `[robot]` for `run.mode` (see [`limits`]).
    pub fn command_limits(&self) -> CommandLimits {
        self.limits.resolve(&self.robot, self.run.mode)
    }

    /// The supervisor's settings for this run: its controlled-stop ramps never faster than the
    /// command limits in force (in balance mode a faster stop would need more lean than the
    /// robot has: the stop ramp bypasses the safety filter).
    pub fn supervisor_settings(&self) -> SupervisorConfig {
        self.supervisor.within_limits(&self.command_limits())
    }

    /// The platform scale table.
    pub fn platform(&self) -> Result<Platform, ConfigError> {
        self.platform
            .build()
            .map_err(|e| ConfigError::at_field(None, None, "platform", e.to_string()))
    }

    /// The TOML text of `[controller.<name>]` for the rmp-control factory (None: defaults).
    pub fn controller_toml(&self, name: &str) -> Option<String> {
        self.controller
            .get(name)
            .map(|t| toml::to_string(t).unwrap_or_default())
    }

    /// Builds the configured controller (`run.controller`).
    pub fn build_controller(&self) -> Result<Box<dyn rmp_control::Controller>, ConfigError> {
        self.build_controller_located(None, None)
    }

    fn build_controller_located(
        &self,
        file: Option<&Path>,
        text: Option<&str>,
    ) -> Result<Box<dyn rmp_control::Controller>, ConfigError> {
        let name = self.run.controller.as_str();
        let body = self.controller_toml(name);
        let built = if name == "external" {
            // Who balances decides what the external reference drives (rmp-control docs).
            let mode = match self.run.mode {
                DriveMode::Balance => rmp_control::external::ExternalMode::Balance,
                DriveMode::Tractor => rmp_control::external::ExternalMode::Tractor,
            };
            rmp_control::factory::build_external(body.as_deref(), &self.robot, mode)
        } else {
            rmp_control::factory::build(name, body.as_deref(), &self.robot)
        };
        built.map_err(|e| {
            use rmp_control::ConfigError as CE;
            match &e {
                CE::UnknownController(_) => {
                    ConfigError::at_field(file, text, "run.controller", e.to_string())
                }
                CE::Invalid { field, .. } => {
                    ConfigError::at_field(file, text, &format!("controller.{field}"), e.to_string())
                }
                CE::Parse { message, .. } => {
                    // The factory read a re-serialised copy of the section: its position and
                    // excerpt point into that copy, so only the parser's last line is kept.
                    let reason = message.trim_end().lines().last().unwrap_or_default();
                    let f = match quoted_word(reason) {
                        Some(w) if reason.starts_with("unknown field") => {
                            format!("controller.{name}.{w}")
                        }
                        _ => format!("controller.{name}"),
                    };
                    ConfigError::at_field(file, text, &f, reason.to_string())
                }
                _ => {
                    ConfigError::at_field(file, text, &format!("controller.{name}"), e.to_string())
                }
            }
        })
    }

    /// The simulator configuration: `[sim]` with the robot, platform and initial state taken
    /// from `[robot]`, `[platform]` and `run.x0` unless `[sim.robot]` / `[sim.platform]` were
    /// given explicitly (`explicit_sim_robot` / `explicit_sim_platform`).
    pub fn sim_config(&self) -> SimConfig {
        let mut s = self.sim.clone();
        if !self.explicit.sim_robot {
            s.robot = self.robot;
        }
        if !self.explicit.sim_platform {
            s.platform = self.platform;
        }
        s.initial.x_m = self.run.x0[0];
        s.initial.y_m = self.run.x0[1];
        s.initial.heading_rad = self.run.x0[2];
        s.initial.pitch_rad = self.run.x0[3];
        s
    }

    /// Checks every part (the controller is built once to validate its config).
    pub fn validate(&self, file: Option<&Path>, text: Option<&str>) -> Result<(), ConfigError> {
        self.check_bounds(file, text)?;
        let e = ConfigError::at_field;
        let ex = &self.executor;
        if !(ex.period_s.is_finite() && ex.period_s >= 0.001 && ex.period_s <= 1.0) {
            return Err(e(
                file,
                text,
                "executor.period_s",
                format!("must be within 0.001..=1.0 s, got {}", ex.period_s),
            ));
        }
        if ex.spin_us as f64 * 1e-6 >= ex.period_s {
            return Err(e(
                file,
                text,
                "executor.spin_us",
                format!("must be shorter than the period, got {} µs", ex.spin_us),
            ));
        }
        if ex.max_frames_per_cycle == 0 {
            return Err(e(
                file,
                text,
                "executor.max_frames_per_cycle",
                "must be >= 1".into(),
            ));
        }
        if ex.log_queue_capacity < 64 {
            return Err(e(
                file,
                text,
                "executor.log_queue_capacity",
                "must be >= 64".into(),
            ));
        }
        if let Some(p) = ex.rt.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(e(
                file,
                text,
                "executor.rt.fifo_priority",
                format!("must be within 1..=99, got {p}"),
            ));
        }
        let s = &self.supervisor;
        if let Err((field, message)) = s.check_policies() {
            return Err(e(file, text, field, message));
        }
        let pos = [
            ("supervisor.startup_timeout_s", s.startup_timeout_s),
            ("supervisor.step_timeout_s", s.step_timeout_s),
            (
                "supervisor.integrator_tolerance_m",
                s.integrator_tolerance_m,
            ),
            (
                "supervisor.integrator_tolerance_rad",
                s.integrator_tolerance_rad,
            ),
            (
                "supervisor.tractor_pitch_limit_rad",
                s.tractor_pitch_limit_rad,
            ),
            ("supervisor.stop_decel_m_s2", s.stop_decel_m_s2),
            (
                "supervisor.stop_turn_decel_rad_s2",
                s.stop_turn_decel_rad_s2,
            ),
        ];
        for (f, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(e(file, text, f, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(s.stop_hold_s.is_finite() && s.stop_hold_s >= 0.0) {
            return Err(e(
                file,
                text,
                "supervisor.stop_hold_s",
                format!("must be finite and >= 0, got {}", s.stop_hold_s),
            ));
        }
        if s.safe_stop_after_cycles < 1 || s.degraded_after_cycles < 1 {
            return Err(e(
                file,
                text,
                "supervisor.safe_stop_after_cycles",
                "degraded_after_cycles and safe_stop_after_cycles must be >= 1".into(),
            ));
        }
        for (f, v, max) in [
            ("supervisor.scales.max_velocity", s.scales.max_velocity, 16),
            (
                "supervisor.scales.max_acceleration",
                s.scales.max_acceleration,
                16,
            ),
            (
                "supervisor.scales.max_turn_rate",
                s.scales.max_turn_rate,
                16,
            ),
            ("supervisor.scales.gain_schedule", s.scales.gain_schedule, 2),
            (
                "supervisor.scales.current_limit",
                s.scales.current_limit,
                256,
            ),
        ] {
            if v > max {
                return Err(e(
                    file,
                    text,
                    f,
                    format!("must be within 0..={max}, got {v}"),
                ));
            }
        }
        if let Err(err) = self.command_limits().validate() {
            let msg = err.to_string();
            let f = match &err {
                rmp_control::ConfigError::Invalid { field, .. } => format!("limits.{field}"),
                _ => "limits".to_string(),
            };
            return Err(e(file, text, &f, msg));
        }
        if !(self.run.duration_s.is_finite() && self.run.duration_s >= 0.0) {
            return Err(e(
                file,
                text,
                "run.duration_s",
                format!("must be finite and >= 0, got {}", self.run.duration_s),
            ));
        }
        if let Some(i) = self.run.x0.iter().position(|v| !v.is_finite()) {
            return Err(e(
                file,
                text,
                "run.x0",
                format!("element {i} is not finite"),
            ));
        }
        if let Err(err) = self.robot.validate() {
            let f = match &err {
                rmp_model::ParameterError::Invalid { field, .. } => format!("robot.{field}"),
                _ => "robot".to_string(),
            };
            return Err(e(file, text, &f, err.to_string()));
        }
        if let Err(err) = self.platform.build() {
            return Err(e(file, text, "platform", err.to_string()));
        }
        if let Err(rmp_sim::SimError::Config(err)) =
            rmp_sim::Simulator::new(self.sim_config(), self.run.seed)
        {
            let f = match &err {
                rmp_sim::ConfigError::Invalid { field, .. } => format!("sim.{field}"),
                rmp_sim::ConfigError::Fault { .. } => "sim.faults".to_string(),
                rmp_sim::ConfigError::Balance { .. } => "sim.balance".to_string(),
                _ => "sim".to_string(),
            };
            return Err(e(file, text, &f, err.to_string()));
        }
        self.check_fault_times(file, text)?;
        if let Err((f, msg)) = self.live.check() {
            return Err(e(file, text, f, msg));
        }
        if let Err((f, msg)) = self.ros2.check() {
            return Err(e(file, text, f, msg));
        }
        self.build_every_controller(file, text)?;
        Ok(())
    }

    /// Builds the controller to run and every other one that has a section, so that an
    /// inactive section's mistakes are found now, not on the day it is used.
    fn build_every_controller(
        &self,
        file: Option<&Path>,
        text: Option<&str>,
    ) -> Result<(), ConfigError> {
        self.build_controller_located(file, text)?;
        for name in self.controller.keys() {
            if *name != self.run.controller {
                let mut other = self.clone();
                other.run.controller = name.clone();
                other.build_controller_located(file, text)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> ConfigError {
        Config::from_toml_str(text, Some(Path::new("robot.toml"))).unwrap_err()
    }

    #[test]
    fn column_of_word_counts_characters_from_one_and_searches_from_a_column() {
        let text = "[run]\nduration_s = 1\n  bogus = 2 # bogus\nmañana = \"bogus\"";
        assert_eq!(column_of_word(text, 3, 1, "bogus"), Some(3));
        // From column 4 on, the first is passed: the comment's is found.
        assert_eq!(column_of_word(text, 3, 4, "bogus"), Some(15));
        // Characters, not bytes: "ñ" is one column.
        assert_eq!(column_of_word(text, 4, 1, "bogus"), Some(11));
        // A line or word that is not there, line 0, a start past the line's end.
        assert_eq!(column_of_word(text, 9, 1, "bogus"), None);
        assert_eq!(column_of_word(text, 2, 1, "bogus"), None);
        assert_eq!(column_of_word(text, 0, 1, "run"), None);
        assert_eq!(column_of_word(text, 1, 99, "run"), None);
        // Column 0 searches from the line's start, as column 1 does.
        assert_eq!(column_of_word(text, 1, 0, "run"), Some(2));
    }

    #[test]
    fn type_errors_name_file_line_column_and_field() {
        let e = err("[run]\nseed = 1\n\n[executor]\nperiod_s = \"x\"\n");
        assert_eq!((e.line, e.column), (Some(5), Some(12)));
        assert_eq!(e.field.as_deref(), Some("executor.period_s"));
        assert!(
            e.to_string()
                .starts_with("robot.toml:5:12: field `executor.period_s`: invalid type"),
            "{e}"
        );
    }

    #[test]
    fn unknown_fields_are_errors_with_their_dotted_path() {
        let e = err("[supervisor.scales]\nmax_velocty = 3\n");
        assert_eq!(e.line, Some(2));
        assert_eq!(e.field.as_deref(), Some("supervisor.scales.max_velocty"));
    }

    #[test]
    fn invalid_values_are_located_after_parsing() {
        let e = err("[robot]\nwheel_radius_m = -0.2\n");
        assert_eq!(e.line, Some(2));
        assert_eq!(e.field.as_deref(), Some("robot.wheel_radius_m"));
        let e = err("[run]\ncontroller = \"no-such\"\n");
        assert_eq!(e.field.as_deref(), Some("run.controller"));
        assert_eq!(e.line, Some(2));
        let e = err("[controller.oriolo-tracker]\nkp1 = -1.0\n");
        assert_eq!(e.field.as_deref(), Some("controller.oriolo-tracker.kp1"));
        assert_eq!(e.line, Some(2));
        let e = err("[sim]\nfaults = [\"nonsense@x\"]\n");
        assert_eq!(e.field.as_deref(), Some("sim.faults"));
    }

    #[test]
    fn numbers_outside_their_physical_range_are_refused_where_they_stand() {
        for (text, field, line) in [
            (
                "[executor]\nlog_queue_capacity = 1000000000000\n",
                "executor.log_queue_capacity",
                2,
            ),
            (
                "[sim.firmware]\nwatchdog_timeout_s = 0\n",
                "sim.firmware.watchdog_timeout_s",
                2,
            ),
            (
                "[supervisor]\nsettle_sets = 0\n",
                "supervisor.settle_sets",
                2,
            ),
            ("[limits]\nmax_v_m_s = 1e308\n", "limits.max_v_m_s", 2),
            (
                "[run]\nseed = 3\nx0 = [0.0, 0.0, 0.0, 2.0]\n",
                "run.x0[3]",
                3,
            ),
            (
                "[controller.lqr-regulator]\nq_diag = [1.0, 1.0, 1.0, 1.0, 1.0, 1e308]\n",
                "controller.lqr-regulator.q_diag[5]",
                2,
            ),
            (
                "[controller.oriolo-tracker.limits]\nmax_accel_m_s2 = 1e308\n",
                "controller.oriolo-tracker.limits.max_accel_m_s2",
                2,
            ),
            (
                "[sim.robot.pendulum]\nmass_kg = 1e308\n",
                "sim.robot.pendulum.mass_kg",
                2,
            ),
            ("[sim.battery]\nlow_v = 1e308\n", "sim.battery.low_v", 2),
        ] {
            let e = err(text);
            assert_eq!(e.field.as_deref(), Some(field), "{text}: {e}");
            assert_eq!(e.line, Some(line), "{text}: {e}");
            assert!(e.message.contains("physical range"), "{e}");
        }
    }

    #[test]
    fn an_array_with_a_value_too_many_is_refused() {
        let e = err("[run]\nx0 = [0.0, 0.0, 0.0, 0.0, 5.0]\n");
        assert_eq!(e.field.as_deref(), Some("run.x0"));
        assert_eq!((e.line, e.column), (Some(2), Some(1)));
        assert!(e.message.contains("has 5 values, expected 4"), "{e}");
        let e = err("[controller.mpc-tracker]\nr_diag = [1.0, 1.0, 1.0]\n");
        assert_eq!(e.field.as_deref(), Some("controller.mpc-tracker.r_diag"));
        assert_eq!(e.line, Some(2));
    }

    #[test]
    fn every_controller_section_is_checked_whether_active_or_not() {
        // run.controller is the default oriolo-tracker in each of these
        let e = err("[controller.bogus]\nkp = 1\n");
        assert_eq!(e.field.as_deref(), Some("controller.bogus"), "{e}");
        assert_eq!(e.line, Some(1));
        assert!(e.message.contains("unknown field `bogus`"), "{e}");
        let e = err("[run]\nseed = 1\n\n[controller.mpc-balance]\nhorizon = 20\nhorizn = 5\n");
        assert_eq!(
            e.field.as_deref(),
            Some("controller.mpc-balance.horizn"),
            "{e}"
        );
        assert_eq!((e.line, e.column), (Some(6), Some(1)));
        // a wrong type names the key in the file, not a re-serialised copy at 1:1
        let e = err("[controller.mpc-balance]\n\nhorizon = -5\n");
        assert_eq!(
            e.field.as_deref(),
            Some("controller.mpc-balance.horizon"),
            "{e}"
        );
        assert_eq!(e.line, Some(3));
        assert!(!e.to_string().contains(".-5"), "{e}");
        // an inactive controller's invalid value (the controller's own check)
        let e = err("[controller.oriolo-regulator]\nkp1 = -1.0\n");
        assert_eq!(
            e.field.as_deref(),
            Some("controller.oriolo-regulator.kp1"),
            "{e}"
        );
        assert_eq!(e.line, Some(2));
    }

    #[test]
    fn faults_after_the_run_has_ended_are_refused() {
        let e = err("[run]\nduration_s = 10\n\n[sim]\nfaults = [\"impulse@30=20\"]\n");
        assert_eq!(e.field.as_deref(), Some("sim.faults"));
        assert_eq!(e.line, Some(5));
        assert!(e.message.contains("after the run has ended"), "{e}");
        // during the controlled stop that follows the duration: meant, accepted
        Config::from_toml_str(
            "[run]\nduration_s = 3\n[sim]\nfaults = [\"estop@3.1\"]\n",
            None,
        )
        .expect("e-stop during the stop ramp");
        // until SIGINT: any time may come
        Config::from_toml_str(
            "[run]\nduration_s = 0\n[sim]\nfaults = [\"estop@3000\"]\n",
            None,
        )
        .expect("open-ended run");
        let e = err("[sim]\nfaults = [\"\"]\n");
        assert_eq!(e.field.as_deref(), Some("sim.faults"));
        assert!(e.message.contains("empty"), "{e}");
    }

    #[test]
    fn every_default_number_has_a_range_and_lies_in_it() {
        let mut cfg = Config::default();
        for (name, t) in controllers::ControllerSections::all_defaults().to_tables() {
            if let toml::Value::Table(t) = t {
                cfg.controller.insert(name, t);
            }
        }
        // the optional fields, set to their documented example values
        cfg.executor.rt.fifo_priority = Some(80);
        cfg.executor.rt.cpu = Some(1);
        let value = toml::Value::try_from(&cfg).unwrap();
        // against no defaults: every number needs its own range
        let no_defaults = toml::Value::Table(toml::Table::new());
        bounds::check(&value, &no_defaults).unwrap_or_else(|v| panic!("{}: {}", v.path, v.message));
        cfg.validate(None, None).expect("defaults are valid");
    }

    #[test]
    fn an_empty_file_is_the_default_configuration() {
        assert_eq!(Config::from_toml_str("", None).unwrap(), Config::default());
    }
}
