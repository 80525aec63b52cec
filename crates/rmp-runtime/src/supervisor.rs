//! The supervisor: one state machine that decides, every cycle, what the runtime may send.
//!
//! ```text
//!  Starting ──handshake ok──▶ Running ◀──fresh status──▶ Degraded
//!     │  (zero, wait sets,       │  any fault                 │ 5 cycles stale
//!     │   reset integrators,     ▼                            ▼
//!     │   scales, mode, bits) SafeStop (latched, zero) ◀──────┘
//!     │                          │ explicit re-arm → Starting
//!     ▼                          │
//!   Failed (clear error)     Stopping (signal: ramp to zero, hold 0.5 s) → Finished
//! ```
//!
//! **Waiting for the robot** ([`Supervisor::with_wait_for_robot`], `rmp run --wait-for-robot`,
//! implied by `--ros2`): the run starts in [`State::Waiting`] and sends nothing (no 0x413 at
//! all: on CAN an unacknowledged frame only raises the error counters towards bus-off) until a
//! complete status set arrives; then the normal handshake (zero commands while the sets
//! settle, integrators, scales, mode) and arming. No start-up timeout: a silent or absent
//! robot is waited for. During the handshake a bus fault or a status silence longer than
//! `safe_stop_after_cycles` goes back to waiting instead of failing. An armed robot whose link
//! is lost (bus down, a CAN error frame, status lost) is safe-stopped as always (the zero goes
//! out, the stop is reported), and the next cycle is waiting again: a reconnection is that
//! path, the handshake done again when the sets come back. After such a rejoin, a controller
//! with a plan of its own (`hold_plan`) is held at zero (balance mode: the firmware balances in
//! place; tractor mode: the wheels held still, the fall monitor off as in the controlled stop)
//! until the operator re-arms (handshake again, the plan restarts); a controller driven from
//! outside (`external`) is not held: it only follows commands received after the rejoin's arm
//! (the command arbiter's rule). Other safe stops stay latched until an explicit re-arm.
//!
//! Monitors feed it one [`Inputs`] per cycle (status freshness, bus errors, transmit queue,
//! pitch and pitch rate, controller faults, the robot's 0x680 status words, missed deadlines,
//! stop and re-arm requests); it answers with one [`Decision`]: what to send, the transition
//! (if any) to log, and what changed in the robot's hazard bits and in the loop's timing.
//! While a hazard of reaction "degrade" is set or the timing is degraded,
//! [`Supervisor::degraded_limits`] gives the reduced command limits the executor applies to
//! every command it sends. Time is an argument; the machine owns no clock and allocates
//! nothing.
//!
//! This is the whole interface: whatever produces commands (a controller, a live client) goes
//! through [`Action::Control`] and the limits; whatever can stop the robot arrives as an
//! [`Inputs`] field (a stop request carries its [`StopRequest`] cause).
//!
//! Policies (README "Safety"): every bit of 0x680 has a reaction ([`hazard::HAZARDS`]); in
//! tractor mode a body that stays tilted past `fall_pitch_rad` without rotating back towards
//! upright for `fall_confirm_s` has fallen onto its support (safe stop); more than
//! `overrun_degrade_cycles` missed deadlines within the last `overrun_window_cycles` periods
//! degrade the limits, `overrun_stop_cycles` safe-stop; faults during the controlled stop are
//! judged like any other and turn the ramp into zero at once.

pub mod hazard;

use std::fmt;

use serde::{Deserialize, Serialize};

use hazard::{BALANCE_MODE, HazardWords, MOTORS_ENABLED, Reaction};

/// The RMP operational mode the runtime runs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DriveMode {
    /// Self-balance mode: the robot's firmware balances, the host commands (v, ω).
    #[default]
    Balance,
    /// Tractor mode: the firmware does not balance (the casters touch, or the host balances).
    Tractor,
}

impl DriveMode {
    /// Lower-case name (`balance`, `tractor`).
    pub fn as_str(self) -> &'static str {
        match self {
            DriveMode::Balance => "balance",
            DriveMode::Tractor => "tractor",
        }
    }
}

impl std::str::FromStr for DriveMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "balance" => Ok(DriveMode::Balance),
            "tractor" => Ok(DriveMode::Tractor),
            other => Err(format!(
                "unknown mode '{other}' (expected balance or tractor)"
            )),
        }
    }
}

/// Configuration scales sent during the handshake (thesis table 5.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScaleSettings {
    /// Max velocity scale, 0..=16 (16 = 1.0), command 10.
    pub max_velocity: u16,
    /// Max acceleration scale, 0..=16, command 11.
    pub max_acceleration: u16,
    /// Max turn-rate scale, 0..=16, command 12.
    pub max_turn_rate: u16,
    /// Gain schedule: 0 light/normal, 1 tall, 2 heavy, command 13.
    pub gain_schedule: u16,
    /// Current limit scale, 0..=256 (256 = 1.0), command 14.
    pub current_limit: u16,
}

impl Default for ScaleSettings {
    fn default() -> Self {
        Self {
            max_velocity: 16,
            max_acceleration: 16,
            max_turn_rate: 16,
            gain_schedule: 0,
            current_limit: 256,
        }
    }
}

/// Supervisor thresholds. Cycle counts are in executor periods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Start-up fails (clear error, never armed) if no complete status set arrives within this, s.
    pub startup_timeout_s: f64,
    /// Consecutive complete status sets required before any value is trusted (the CU emits
    /// noise for a while after power-up).
    pub settle_sets: u32,
    /// Time allowed for the integrator reset and the mode change to be confirmed, s.
    pub step_timeout_s: f64,
    /// An unconfirmed configuration command is sent again every this many cycles.
    pub resend_cycles: u32,
    /// After the integrator reset, wheel and fore/aft displacements must read within this, m.
    pub integrator_tolerance_m: f64,
    /// After the integrator reset, the yaw displacement must read within this, rad.
    pub integrator_tolerance_rad: f64,
    /// Missing status sets (cycles) before degrading: the last command is repeated, no new control
    /// action.
    pub degraded_after_cycles: u32,
    /// Status age (in cycles) after which the runtime safe-stops: the zero command goes out no
    /// later than this many periods after the last complete set was received.
    pub safe_stop_after_cycles: u32,
    /// Consecutive cycles with a full transmit queue (ENOBUFS/EAGAIN) tolerated; one more is a safe
    /// stop.
    pub tx_full_max_cycles: u32,
    /// Tractor mode: safe stop if |pitch| exceeds this, rad (0.35 rad = 20°).
    pub tractor_pitch_limit_rad: f64,
    /// SIGINT/SIGTERM: the velocity command ramps to zero at this deceleration, m/s².
    pub stop_decel_m_s2: f64,
    /// SIGINT/SIGTERM: the turn command ramps to zero at this rate, rad/s².
    pub stop_turn_decel_rad_s2: f64,
    /// After the ramp, zero commands are sent for this long before exiting, s.
    pub stop_hold_s: f64,
    /// Tractor mode: a body tilted at least this far (either side) is on or near its support
    /// (the simulated supports are at ±0.26 rad), rad.
    pub fall_pitch_rad: f64,
    /// Tractor mode: tilted past `fall_pitch_rad` for this long without rotating back towards
    /// upright (faster than 0.3 rad/s) is a fall: safe stop. A body that has not been upright
    /// since arming (a start on the support) gets 1 s more to stand up.
    pub fall_confirm_s: f64,
    /// Limit on |v| while a 0x680 'degrade' bit (low battery, 4 mph, ...) is set or the timing is
    /// degraded, m/s.
    pub hazard_speed_limit_m_s: f64,
    /// Limit on |omega| while degraded, rad/s.
    pub hazard_turn_limit_rad_s: f64,
    /// The window of the overrun policy, in periods.
    pub overrun_window_cycles: u32,
    /// More than this many missed deadlines (skipped cycles) within the window: timing
    /// degraded (reduced limits, a warning).
    pub overrun_degrade_cycles: u32,
    /// This many missed deadlines within the window: safe stop (at most 64).
    pub overrun_stop_cycles: u32,
    /// Configuration commands sent during the handshake (thesis table 5.2).
    pub scales: ScaleSettings,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            startup_timeout_s: 3.0,
            settle_sets: 3,
            step_timeout_s: 1.0,
            resend_cycles: 10,
            integrator_tolerance_m: 0.005,
            integrator_tolerance_rad: 0.005,
            degraded_after_cycles: 2,
            safe_stop_after_cycles: 5,
            tx_full_max_cycles: 3,
            tractor_pitch_limit_rad: 0.35,
            stop_decel_m_s2: 1.0,
            stop_turn_decel_rad_s2: 2.0,
            stop_hold_s: 0.5,
            fall_pitch_rad: 0.20,
            fall_confirm_s: 0.25,
            hazard_speed_limit_m_s: 1.0,
            hazard_turn_limit_rad_s: 1.0,
            overrun_window_cycles: 100,
            overrun_degrade_cycles: 5,
            overrun_stop_cycles: 30,
            scales: ScaleSettings::default(),
        }
    }
}

impl SupervisorConfig {
    /// These settings with the controlled-stop ramps never faster than `limits`: the stop ramp
    /// bypasses the safety filter, and in balance mode a faster stop needs more lean than the
    /// robot has.
    pub fn within_limits(mut self, limits: &rmp_control::CommandLimits) -> Self {
        self.stop_decel_m_s2 = self.stop_decel_m_s2.min(limits.max_accel_m_s2);
        self.stop_turn_decel_rad_s2 = self.stop_turn_decel_rad_s2.min(limits.max_yaw_accel_rad_s2);
        self
    }

    /// Checks the fields of the safety policies: the dotted field and what is wrong.
    pub fn check_policies(&self) -> Result<(), (&'static str, String)> {
        let positive = [
            ("supervisor.fall_pitch_rad", self.fall_pitch_rad),
            ("supervisor.fall_confirm_s", self.fall_confirm_s),
            (
                "supervisor.hazard_speed_limit_m_s",
                self.hazard_speed_limit_m_s,
            ),
            (
                "supervisor.hazard_turn_limit_rad_s",
                self.hazard_turn_limit_rad_s,
            ),
        ];
        for (f, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err((f, format!("must be finite and > 0, got {v}")));
            }
        }
        if self.fall_pitch_rad >= std::f64::consts::FRAC_PI_2 {
            return Err((
                "supervisor.fall_pitch_rad",
                format!("must be < pi/2, got {}", self.fall_pitch_rad),
            ));
        }
        if self.overrun_window_cycles < 1 {
            return Err(("supervisor.overrun_window_cycles", "must be >= 1".into()));
        }
        if !(1..=OVERRUN_EVENTS as u32).contains(&self.overrun_stop_cycles) {
            return Err((
                "supervisor.overrun_stop_cycles",
                format!(
                    "must be within 1..={OVERRUN_EVENTS}, got {}",
                    self.overrun_stop_cycles
                ),
            ));
        }
        if self.overrun_degrade_cycles >= self.overrun_stop_cycles {
            return Err((
                "supervisor.overrun_degrade_cycles",
                format!(
                    "must be < overrun_stop_cycles ({}), got {}",
                    self.overrun_stop_cycles, self.overrun_degrade_cycles
                ),
            ));
        }
        Ok(())
    }
}

/// The parts of a complete status set the supervisor judges (built by the executor from
/// `rmp_can::RmpStatus`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusView {
    /// Operational mode reported in 0x406, if it is a known one.
    pub mode_406: Option<DriveMode>,
    /// Controller mode reported in 0x680, if it is a known one.
    pub mode_680: Option<DriveMode>,
    /// 0x680 status word 1, raw (0 before the first 0x680).
    pub status_word1: u16,
    /// 0x680 status word 2, raw.
    pub status_word2: u16,
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Left wheel integrated displacement, m.
    pub left_wheel_m: f64,
    /// Right wheel integrated displacement, m.
    pub right_wheel_m: f64,
    /// Fore/aft integrated displacement, m.
    pub fore_aft_m: f64,
    /// Yaw integrated displacement, rad.
    pub yaw_rad: f64,
}

/// A fault on the bus itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusFault {
    /// A CAN error frame arrived (error-class bits).
    ErrorFrame(u32),
    /// Reading or writing the socket failed (interface down, …).
    Down,
    /// A 0x413 command this process did not send arrived: another program commands the robot
    /// on the same bus (a shared CAN bus cannot be claimed exclusively, so it is detected).
    SecondWriter,
}

/// What the monitors saw this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    /// Cycle time, s.
    pub t_s: f64,
    /// A complete status set assembled this cycle, if any.
    pub status: Option<StatusView>,
    /// Time the last complete status set was received, s (None before the first).
    pub last_status_rx_s: Option<f64>,
    /// A bus fault seen this cycle.
    pub bus_fault: Option<BusFault>,
    /// The previous cycle's write hit a full transmit queue.
    pub tx_full: bool,
    /// The controller reported a fault this cycle (set by the executor after running it; a
    /// fault is acted on in the same cycle through [`Supervisor::controller_fault`]).
    pub controller_fault: bool,
    /// Deadlines missed (cycles skipped) since the previous cycle: an overrun.
    pub missed_cycles: u32,
    /// A controlled stop is asked for, and why (persists: set every cycle once asked).
    pub stop_requested: Option<StopRequest>,
    /// The operator asked to re-arm after a safe stop.
    pub rearm_requested: bool,
}

/// A configuration command of the handshake (the executor encodes it into 0x413 slots 2–3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandshakeCommand {
    /// Reset integrators with this bit mask (0x0F = all four).
    ResetIntegrators(u16),
    /// Max velocity scale.
    MaxVelocityScale(u16),
    /// Max acceleration scale.
    MaxAccelerationScale(u16),
    /// Max turn-rate scale.
    MaxTurnRateScale(u16),
    /// Gain schedule.
    GainSchedule(u16),
    /// Current limit scale.
    CurrentLimitScale(u16),
    /// Balance mode lockout (true = locked out).
    BalanceLockout(bool),
    /// Operational mode.
    OperationalMode(DriveMode),
}

/// Why a controlled stop was asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopRequest {
    /// The run's duration ended.
    DurationEnd,
    /// A terminating signal arrived (its number: SIGINT, SIGTERM, SIGHUP, SIGQUIT).
    Signal(i32),
    /// Asked through the API ([`crate::executor::RunSignals::request_stop`]).
    Operator,
}

/// The name of a terminating signal (`SIGHUP`, …), or `signal N`.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGHUP => "SIGHUP",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGUSR1 => "SIGUSR1",
        _ => "signal",
    }
}

impl fmt::Display for StopRequest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopRequest::DurationEnd => f.write_str("duration end"),
            StopRequest::Signal(s) => match signal_name(*s) {
                "signal" => write!(f, "signal {s}"),
                name => write!(f, "signal {name}"),
            },
            StopRequest::Operator => f.write_str("operator request"),
        }
    }
}

/// What to put on the bus this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Zero motion, no configuration command.
    Zero,
    /// Zero motion with a configuration command (handshake).
    Configure(HandshakeCommand),
    /// Run the controller on the fresh status and send its filtered command.
    Control,
    /// Send nothing: waiting for the robot ([`State::Waiting`]).
    Idle,
    /// Send the last command again (degraded: no new control action).
    RepeatLast,
    /// Send this command (the stop ramp).
    Send {
        /// Forward velocity, m/s.
        v_m_s: f64,
        /// Turn rate, rad/s.
        omega_rad_s: f64,
    },
    /// The run is over: send nothing more and exit.
    Exit,
}

/// Handshake steps, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartStep {
    /// Zero commands until `settle_sets` consecutive complete status sets arrive.
    WaitStatus,
    /// Integrators reset, waiting for displacements to read about zero.
    ResetIntegrators,
    /// Sending scales one per cycle (index into the scale list).
    SetScales(u8),
    /// Operational mode requested, waiting for 0x406 and 0x680 to confirm it.
    SetMode,
}

/// Why the runtime safe-stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SafeStopReason {
    /// No complete status set for too long.
    StatusLost {
        /// Age of the last complete set, s.
        age_s: f64,
    },
    /// A CAN error frame (error-class bits) or a failed socket.
    Bus(BusFault),
    /// The transmit queue stayed full.
    TxQueueFull {
        /// Consecutive cycles.
        cycles: u32,
    },
    /// |pitch| beyond the tractor-mode limit.
    PitchLimit {
        /// Pitch, rad.
        pitch_rad: f64,
    },
    /// The controller reported a fault.
    ControllerFault,
    /// The robot set a 0x680 bit whose reaction is a safe stop (e-stop, safety shutdown,
    /// integrity fault, empty battery, …).
    RobotFault {
        /// The bits of reaction "safe stop" that were set.
        bits: HazardWords,
    },
    /// The robot left the commanded operational mode (0x406), switched its motors off or its
    /// balance-mode bit disagrees with the mode (0x680 word 1).
    ModeLost {
        /// Mode reported by 0x406.
        reported: Option<DriveMode>,
        /// 0x680 status word 1.
        status_word1: u16,
    },
    /// Tractor mode: the body stayed tilted past `fall_pitch_rad` without recovering (fallen
    /// onto its support).
    Fall {
        /// Pitch, rad.
        pitch_rad: f64,
        /// How long it had been tilted without recovering, s.
        tilted_s: f64,
    },
    /// Too many missed deadlines (overruns) within the window.
    Overruns {
        /// Missed deadlines within the window.
        missed_cycles: u32,
        /// The window, periods.
        window_cycles: u32,
    },
}

impl SafeStopReason {
    /// The variant's name (`StatusLost`, `Bus`, `RobotFault`, `Fall`, …): what log readers
    /// match on.
    pub fn name(&self) -> &'static str {
        match self {
            SafeStopReason::StatusLost { .. } => "StatusLost",
            SafeStopReason::Bus(BusFault::ErrorFrame(_)) => "ErrorFrame",
            SafeStopReason::Bus(BusFault::Down) => "BusDown",
            SafeStopReason::Bus(BusFault::SecondWriter) => "SecondWriter",
            SafeStopReason::TxQueueFull { .. } => "TxQueueFull",
            SafeStopReason::PitchLimit { .. } => "PitchLimit",
            SafeStopReason::ControllerFault => "ControllerFault",
            SafeStopReason::RobotFault { .. } => "RobotFault",
            SafeStopReason::ModeLost { .. } => "ModeLost",
            SafeStopReason::Fall { .. } => "Fall",
            SafeStopReason::Overruns { .. } => "Overruns",
        }
    }
}

impl fmt::Display for SafeStopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SafeStopReason::StatusLost { age_s } => {
                write!(f, "no complete status set for {:.0} ms", age_s * 1e3)
            }
            SafeStopReason::Bus(BusFault::ErrorFrame(c)) => {
                write!(f, "CAN error frame (class 0x{c:03X})")
            }
            SafeStopReason::Bus(BusFault::Down) => f.write_str("bus down (read or write failed)"),
            SafeStopReason::Bus(BusFault::SecondWriter) => {
                f.write_str("another program sends commands (0x413) on the bus")
            }
            SafeStopReason::TxQueueFull { cycles } => {
                write!(f, "transmit queue full for {cycles} cycles")
            }
            SafeStopReason::PitchLimit { pitch_rad } => {
                write!(f, "pitch {pitch_rad:.3} rad beyond the tractor-mode limit")
            }
            SafeStopReason::ControllerFault => f.write_str("controller or estimator fault"),
            SafeStopReason::RobotFault { bits } => write!(f, "robot reports {bits}"),
            SafeStopReason::ModeLost {
                reported,
                status_word1,
            } => write!(
                f,
                "robot left the commanded mode: 0x406 reports {}, word1 0x{status_word1:04X}",
                reported.map_or("no known mode", |m| m.as_str())
            ),
            SafeStopReason::Fall {
                pitch_rad,
                tilted_s,
            } => write!(
                f,
                "fall: pitch {pitch_rad:.3} rad for {tilted_s:.2} s without recovering"
            ),
            SafeStopReason::Overruns {
                missed_cycles,
                window_cycles,
            } => write!(
                f,
                "{missed_cycles} missed deadlines within {window_cycles} cycles"
            ),
        }
    }
}

/// Why start-up failed (the runtime refuses to arm).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StartupError {
    /// No complete status set within the timeout.
    #[error(
        "no complete status set (0x400-0x407, 0x680) from the RMP within {timeout_s} s; \
         {sets_seen} complete sets seen. Is the robot on, the bus at 500 kbit/s, the \
         interface right?"
    )]
    NoStatus {
        /// The timeout, s.
        timeout_s: f64,
        /// Complete sets seen (fewer than settle_sets in a row).
        sets_seen: u32,
    },
    /// Integrators did not read about zero after the reset.
    #[error(
        "integrators did not reset within {timeout_s} s: left {left_m:.4} m, right {right_m:.4} \
         m, fore/aft {fore_aft_m:.4} m, yaw {yaw_rad:.4} rad (0x403/0x404)"
    )]
    IntegratorsNotReset {
        /// Step timeout, s.
        timeout_s: f64,
        /// Last left wheel displacement, m.
        left_m: f64,
        /// Last right wheel displacement, m.
        right_m: f64,
        /// Last fore/aft displacement, m.
        fore_aft_m: f64,
        /// Last yaw displacement, rad.
        yaw_rad: f64,
    },
    /// The requested mode was not confirmed.
    #[error(
        "operational mode {requested:?} not confirmed within {timeout_s} s: 0x406 reports \
         {mode_406:?}, 0x680 reports {mode_680:?}"
    )]
    ModeNotConfirmed {
        /// Requested mode.
        requested: DriveMode,
        /// Step timeout, s.
        timeout_s: f64,
        /// Mode in 0x406.
        mode_406: Option<DriveMode>,
        /// Mode in 0x680.
        mode_680: Option<DriveMode>,
    },
    /// A 0x680 bit of reaction "safe stop" is set: refusing to arm.
    #[error("refusing to arm: the robot reports {bits} (0x680 status words)")]
    SafetyBits {
        /// The bits of reaction "safe stop" that were set.
        bits: HazardWords,
    },
    /// The bus failed during start-up.
    #[error("bus fault during start-up: {0:?}")]
    Bus(BusFault),
    /// Stopped before arming: by a signal, or because the run's duration ended during the
    /// start-up handshake (e.g. `--duration` shorter than the ~0.1 s it takes).
    #[error("stopped before the robot was armed: {0} (during the start-up handshake)")]
    Interrupted(StopRequest),
}

/// Supervisor state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum State {
    /// Waiting for the robot (silent or absent): nothing is sent until a complete status set
    /// arrives, then the handshake ([`Supervisor::with_wait_for_robot`]).
    Waiting,
    /// Start-up handshake.
    Starting(StartStep),
    /// Armed and controlling.
    Running,
    /// Status stale: repeating the last command.
    Degraded,
    /// Latched safe stop: zero every cycle until re-armed.
    SafeStop(SafeStopReason),
    /// Controlled stop after a signal: ramping down, then holding zero.
    Stopping,
    /// Start-up failed; zero is sent for the hold time, then the run exits with the error.
    Failed(StartupError),
    /// Done.
    Finished,
}

impl State {
    /// Short name for logs.
    pub fn name(&self) -> &'static str {
        match self {
            State::Waiting => "waiting",
            State::Starting(_) => "starting",
            State::Running => "running",
            State::Degraded => "degraded",
            State::SafeStop(_) => "safe-stop",
            State::Stopping => "stopping",
            State::Failed(_) => "failed",
            State::Finished => "finished",
        }
    }

    /// The state's kind as a small code, for an atomic another thread reads (the service
    /// notifier, [`crate::notify`]): the index of its name in [`State::NAMES`].
    pub fn code(&self) -> u8 {
        match self {
            State::Starting(_) => 0,
            State::Running => 1,
            State::Degraded => 2,
            State::SafeStop(_) => 3,
            State::Stopping => 4,
            State::Failed(_) => 5,
            State::Finished => 6,
            State::Waiting => 7,
        }
    }

    /// The names of the state kinds, in [`State::code`] order.
    pub const NAMES: [&'static str; 8] = [
        "starting",
        "running",
        "degraded",
        "safe-stop",
        "stopping",
        "failed",
        "finished",
        "waiting",
    ];

    /// The name of a [`State::code`] (`"unknown"` for a code no state has).
    pub fn name_of_code(code: u8) -> &'static str {
        Self::NAMES
            .get(usize::from(code))
            .copied()
            .unwrap_or("unknown")
    }
}

/// A transition worth logging.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    /// The handshake moved to a new step.
    Step(StartStep),
    /// All checks passed; the runtime controls the robot.
    Armed,
    /// Status went stale.
    Degraded,
    /// Status came back.
    Recovered,
    /// Latched safe stop.
    SafeStop(SafeStopReason),
    /// A transient full transmit queue (consecutive cycles so far).
    TxQueueFull(u32),
    /// Re-armed by the operator: handshake again.
    Rearmed,
    /// Waiting for the robot: at the start, or after its link was lost (the safe stop of the
    /// cycle before, when `Some`) or during the handshake.
    Waiting(WaitCause),
    /// Controlled stop begun, and why.
    Stopping(StopRequest),
    /// Start-up failed.
    Failed(StartupError),
    /// The run is over.
    Finished,
}

/// Why the supervisor waits for the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WaitCause {
    /// The run starts waiting.
    Start,
    /// The link was lost while armed (the safe stop's reason).
    LinkLost(SafeStopReason),
    /// The link was lost during the handshake: a bus fault, or no status set for
    /// `safe_stop_after_cycles`.
    HandshakeLost,
}

impl SafeStopReason {
    /// `true` for the reasons that are a lost link (a reconnection waits for the robot):
    /// the bus down, a CAN error frame, status lost. A second writer is not one.
    pub fn is_link_loss(&self) -> bool {
        matches!(
            self,
            SafeStopReason::StatusLost { .. }
                | SafeStopReason::Bus(BusFault::Down)
                | SafeStopReason::Bus(BusFault::ErrorFrame(_))
        )
    }
}

/// What changed in the robot's hazard bits this cycle (reactions "warn" and "degrade").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HazardChange {
    /// Bits of reaction "warn" that appeared.
    pub warn_raised: HazardWords,
    /// Bits of reaction "degrade" that appeared.
    pub degrade_raised: HazardWords,
    /// Bits of either reaction that cleared.
    pub cleared: HazardWords,
}

/// What changed in the loop's timing this cycle (the overrun policy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimingChange {
    /// More than `overrun_degrade_cycles` missed deadlines within the window: reduced limits.
    Degraded {
        /// Missed deadlines within the window.
        missed_cycles: u32,
    },
    /// Back at or below `overrun_degrade_cycles`: full limits.
    Recovered,
}

/// The reduced command limits of a degraded run (hazard bits or timing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DegradedLimits {
    /// Limit on |v|, m/s.
    pub v_max_m_s: f64,
    /// Limit on |ω|, rad/s.
    pub omega_max_rad_s: f64,
}

impl DegradedLimits {
    /// `(v, ω)` clipped to the limits (a NaN stays NaN: the filter and the encoder judge it).
    pub fn clamp(&self, v_m_s: f64, omega_rad_s: f64) -> (f64, f64) {
        (
            v_m_s.clamp(-self.v_max_m_s, self.v_max_m_s),
            omega_rad_s.clamp(-self.omega_max_rad_s, self.omega_max_rad_s),
        )
    }
}

/// What the supervisor decided this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// What to send.
    pub action: Action,
    /// The transition this cycle made, if any.
    pub transition: Option<Transition>,
    /// Hazard bits (warn, degrade) that appeared or cleared this cycle, if any.
    pub hazard: Option<HazardChange>,
    /// The overrun policy changed state this cycle, if it did.
    pub timing: Option<TimingChange>,
}

impl Decision {
    /// A decision with no hazard or timing change.
    pub const fn new(action: Action, transition: Option<Transition>) -> Self {
        Self {
            action,
            transition,
            hazard: None,
            timing: None,
        }
    }
}

/// Overrun events remembered for the window (each misses at least one deadline, so this
/// bounds `overrun_stop_cycles`).
const OVERRUN_EVENTS: usize = 64;

/// A body rotating back towards upright faster than this is recovering, not fallen, rad/s.
const FALL_RECOVERING_RATE_RAD_S: f64 = 0.3;

/// Extra time to stand up for a body that has not been upright since arming, s.
const STAND_UP_GRACE_S: f64 = 1.0;

/// The supervisor state machine. See the module doc.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    mode: DriveMode,
    period_s: f64,
    state: State,
    step_started_s: f64,
    start_s: Option<f64>,
    consecutive_sets: u32,
    total_sets: u32,
    cycles_in_step: u32,
    tx_full_cycles: u32,
    last_status: Option<StatusView>,
    last_sent: (f64, f64),
    hold_until_s: Option<f64>,
    failed_exit_s: f64,
    /// Stopping: the monitors still judge the inputs (false once a fault was seen).
    stop_monitors: bool,
    /// Hazard bits of reactions "warn" and "degrade" set in the last status set.
    hazards_seen: (HazardWords, HazardWords),
    /// Tractor mode: when the present tilted, not-recovering episode began.
    tilted_since_s: Option<f64>,
    /// Tractor mode: the body has been within `fall_pitch_rad` since arming.
    upright_since_armed: bool,
    /// Ring of recent overruns: (cycle time, missed deadlines).
    overruns: [(f64, u32); OVERRUN_EVENTS],
    overrun_next: usize,
    timing_degraded: bool,
    /// Wait for the robot instead of failing at the start-up timeout; reconnect after a link
    /// loss.
    wait_for_robot: bool,
    /// After a rejoin, hold a controller's own plan at zero until an operator re-arm.
    hold_plan: bool,
    /// The present arming is a rejoin (after a link loss), not the first or an operator's.
    rejoined: bool,
}

const SCALE_STEPS: u8 = 6;

impl Supervisor {
    /// A supervisor for `mode` at the executor period `period_s`.
    pub fn new(cfg: SupervisorConfig, mode: DriveMode, period_s: f64) -> Self {
        Self {
            cfg,
            mode,
            period_s,
            state: State::Starting(StartStep::WaitStatus),
            step_started_s: 0.0,
            start_s: None,
            consecutive_sets: 0,
            total_sets: 0,
            cycles_in_step: 0,
            tx_full_cycles: 0,
            last_status: None,
            last_sent: (0.0, 0.0),
            hold_until_s: None,
            failed_exit_s: f64::INFINITY,
            stop_monitors: false,
            hazards_seen: (HazardWords::default(), HazardWords::default()),
            tilted_since_s: None,
            upright_since_armed: false,
            overruns: [(f64::NEG_INFINITY, 0); OVERRUN_EVENTS],
            overrun_next: 0,
            timing_degraded: false,
            wait_for_robot: false,
            hold_plan: false,
            rejoined: false,
        }
    }

    /// Waits for the robot (module doc): starts in [`State::Waiting`], never fails for a
    /// silent robot, and waits again after a link loss. `hold_plan`: after such a rejoin,
    /// send zero instead of the controller's commands until an operator re-arm (for
    /// controllers with a plan of their own; `false` for one driven from outside).
    pub fn with_wait_for_robot(mut self, hold_plan: bool) -> Self {
        self.wait_for_robot = true;
        self.hold_plan = hold_plan;
        self.state = State::Waiting;
        self
    }

    /// `true` when the run waits for its robot ([`Supervisor::with_wait_for_robot`]).
    pub fn waits_for_robot(&self) -> bool {
        self.wait_for_robot
    }

    /// `true` while the present arming is a rejoin after a link loss (until an operator
    /// re-arm).
    pub fn rejoined(&self) -> bool {
        self.rejoined
    }

    /// Armed after a rejoin with a plan to hold: zero instead of the controller.
    fn holding(&self) -> bool {
        self.rejoined && self.hold_plan
    }

    fn wait(&mut self, cause: WaitCause, t_s: f64) -> Decision {
        self.state = State::Waiting;
        self.step_started_s = t_s;
        self.consecutive_sets = 0;
        self.tx_full_cycles = 0;
        if matches!(cause, WaitCause::LinkLost(_)) {
            self.rejoined = true;
        }
        Decision::new(Action::Idle, Some(Transition::Waiting(cause)))
    }

    /// The reduced command limits while a "degrade" hazard bit is set or the timing is
    /// degraded; `None` at full limits. The executor clips every command it sends to them.
    pub fn degraded_limits(&self) -> Option<DegradedLimits> {
        let hazard = !self.hazards_seen.1.is_empty();
        (hazard || self.timing_degraded).then_some(DegradedLimits {
            v_max_m_s: self.cfg.hazard_speed_limit_m_s,
            omega_max_rad_s: self.cfg.hazard_turn_limit_rad_s,
        })
    }

    /// Current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The drive mode.
    pub fn mode(&self) -> DriveMode {
        self.mode
    }

    /// `true` once the run is over.
    pub fn is_finished(&self) -> bool {
        matches!(self.state, State::Finished)
    }

    /// The executor reports the (v, ω) it actually sent this cycle (the ramp and the degraded
    /// repeat start from it).
    pub fn note_sent(&mut self, v_m_s: f64, omega_rad_s: f64) {
        self.last_sent = (v_m_s, omega_rad_s);
    }

    /// The (v, ω) last sent.
    pub fn last_sent(&self) -> (f64, f64) {
        self.last_sent
    }

    /// The controller failed in a cycle whose action was [`Action::Control`]: latch a safe
    /// stop at once; the executor then sends zero in the same cycle.
    pub fn controller_fault(&mut self) -> Transition {
        self.safe_stop(SafeStopReason::ControllerFault)
    }

    fn safe_stop(&mut self, reason: SafeStopReason) -> Transition {
        self.state = State::SafeStop(reason);
        Transition::SafeStop(reason)
    }

    fn enter_step(&mut self, step: StartStep, t_s: f64) -> Transition {
        self.state = State::Starting(step);
        self.step_started_s = t_s;
        self.cycles_in_step = 0;
        Transition::Step(step)
    }

    fn fail(&mut self, e: StartupError, t_s: f64) -> Decision {
        self.state = State::Failed(e);
        self.failed_exit_s = t_s + self.cfg.stop_hold_s;
        Decision::new(Action::Zero, Some(Transition::Failed(e)))
    }

    fn scale_command(&self, i: u8) -> HandshakeCommand {
        let s = self.cfg.scales;
        match i {
            0 => HandshakeCommand::MaxVelocityScale(s.max_velocity),
            1 => HandshakeCommand::MaxAccelerationScale(s.max_acceleration),
            2 => HandshakeCommand::MaxTurnRateScale(s.max_turn_rate),
            3 => HandshakeCommand::GainSchedule(s.gain_schedule),
            4 => HandshakeCommand::CurrentLimitScale(s.current_limit),
            _ => HandshakeCommand::BalanceLockout(self.mode == DriveMode::Tractor),
        }
    }

    /// The bits of reaction "safe stop" in a status set.
    fn stop_bits(s: &StatusView) -> HazardWords {
        HazardWords::with_reaction(Reaction::SafeStop, s.status_word1, s.status_word2)
    }

    /// Notes the warn/degrade bits of a fresh set; what appeared or cleared.
    fn note_hazards(&mut self, s: &StatusView) -> Option<HazardChange> {
        let warn = HazardWords::with_reaction(Reaction::Warn, s.status_word1, s.status_word2);
        let degrade = HazardWords::with_reaction(Reaction::Degrade, s.status_word1, s.status_word2);
        let (old_warn, old_degrade) = self.hazards_seen;
        self.hazards_seen = (warn, degrade);
        let old_both = HazardWords {
            word1: old_warn.word1 | old_degrade.word1,
            word2: old_warn.word2 | old_degrade.word2,
        };
        let both = HazardWords {
            word1: warn.word1 | degrade.word1,
            word2: warn.word2 | degrade.word2,
        };
        let change = HazardChange {
            warn_raised: warn.minus(old_warn),
            degrade_raised: degrade.minus(old_degrade),
            cleared: old_both.minus(both),
        };
        (change != HazardChange::default()).then_some(change)
    }

    /// Records this cycle's missed deadlines; the overrun policy's change, if any.
    fn note_overruns(&mut self, i: &Inputs) -> Option<TimingChange> {
        if i.missed_cycles > 0 {
            self.overruns[self.overrun_next] = (i.t_s, i.missed_cycles);
            self.overrun_next = (self.overrun_next + 1) % OVERRUN_EVENTS;
        }
        let missed = self.missed_in_window(i.t_s);
        let degraded = missed > self.cfg.overrun_degrade_cycles;
        if degraded == self.timing_degraded {
            return None;
        }
        self.timing_degraded = degraded;
        Some(if degraded {
            TimingChange::Degraded {
                missed_cycles: missed,
            }
        } else {
            TimingChange::Recovered
        })
    }

    /// Missed deadlines within the last `overrun_window_cycles` periods.
    fn missed_in_window(&self, t_s: f64) -> u32 {
        let window_s = f64::from(self.cfg.overrun_window_cycles) * self.period_s;
        self.overruns
            .iter()
            .filter(|(t, _)| t_s - t < window_s - 1e-9)
            .map(|&(_, n)| n)
            .fold(0u32, u32::saturating_add)
    }

    /// Tractor mode: a fall (tilted past `fall_pitch_rad`, not rotating back towards upright,
    /// for `fall_confirm_s`; a body not yet upright since arming gets `STAND_UP_GRACE_S` more).
    fn fall(&mut self, s: &StatusView, t_s: f64) -> Option<SafeStopReason> {
        if self.mode != DriveMode::Tractor {
            return None;
        }
        let tilt = s.pitch_rad.abs();
        if tilt < self.cfg.fall_pitch_rad {
            self.upright_since_armed = true;
            self.tilted_since_s = None;
            return None;
        }
        let towards_upright = -s.pitch_rate_rad_s * s.pitch_rad.signum();
        if towards_upright > FALL_RECOVERING_RATE_RAD_S {
            self.tilted_since_s = None;
            return None;
        }
        let since = *self.tilted_since_s.get_or_insert(t_s);
        let grace = if self.upright_since_armed {
            0.0
        } else {
            STAND_UP_GRACE_S
        };
        let tilted_s = t_s - since;
        (tilted_s >= self.cfg.fall_confirm_s + grace - 1e-9).then_some(SafeStopReason::Fall {
            pitch_rad: s.pitch_rad,
            tilted_s,
        })
    }

    fn integrators_zero(&self, s: &StatusView) -> bool {
        let tm = self.cfg.integrator_tolerance_m;
        s.left_wheel_m.abs() <= tm
            && s.right_wheel_m.abs() <= tm
            && s.fore_aft_m.abs() <= tm
            && s.yaw_rad.abs() <= self.cfg.integrator_tolerance_rad
    }

    /// One cycle: judge the inputs, move the state, say what to send.
    pub fn step(&mut self, i: &Inputs) -> Decision {
        let hazard = i.status.as_ref().and_then(|s| self.note_hazards(s));
        let timing = self.note_overruns(i);
        let mut d = self.step_state(i);
        d.hazard = hazard;
        d.timing = timing;
        d
    }

    fn step_state(&mut self, i: &Inputs) -> Decision {
        let first = self.start_s.is_none();
        if first {
            self.start_s = Some(i.t_s);
            self.step_started_s = i.t_s;
        }
        if let Some(s) = i.status {
            self.last_status = Some(s);
            self.total_sets += 1;
            self.consecutive_sets += 1;
        } else {
            self.consecutive_sets = 0;
        }
        // Transmit queue monitor (every state: a full queue is counted everywhere).
        let mut tx_transition = None;
        if i.tx_full {
            self.tx_full_cycles += 1;
            tx_transition = Some(Transition::TxQueueFull(self.tx_full_cycles));
        } else {
            self.tx_full_cycles = 0;
        }

        match self.state {
            State::Finished => Decision::new(Action::Exit, None),
            State::Waiting => self.step_waiting(i, first),
            State::Failed(_) => {
                if i.t_s >= self.failed_exit_s || i.stop_requested.is_some() {
                    self.state = State::Finished;
                    Decision::new(Action::Exit, Some(Transition::Finished))
                } else {
                    Decision::new(Action::Zero, None)
                }
            }
            State::Stopping => self.step_stopping(i),
            State::SafeStop(reason) => {
                if let Some(why) = i.stop_requested {
                    // the fault was reported when it latched: hold zero, then finish
                    return self.begin_stop(i, why, false);
                }
                if self.wait_for_robot && reason.is_link_loss() {
                    // the zero went out with the stop: wait for the robot to come back
                    return self.wait(WaitCause::LinkLost(reason), i.t_s);
                }
                if i.rearm_requested {
                    self.rejoined = false;
                    self.consecutive_sets = u32::from(i.status.is_some());
                    self.tx_full_cycles = 0;
                    self.enter_step(StartStep::WaitStatus, i.t_s);
                    return Decision::new(Action::Zero, Some(Transition::Rearmed));
                }
                Decision::new(Action::Zero, tx_transition)
            }
            State::Starting(step) => {
                if let Some(why) = i.stop_requested {
                    if self.wait_for_robot {
                        // a waiting driver's handshake is no start-up to refuse: a plain stop
                        return self.begin_stop(i, why, false);
                    }
                    return self.fail(StartupError::Interrupted(why), i.t_s);
                }
                if let Some(f) = i.bus_fault {
                    if self.wait_for_robot && f != BusFault::SecondWriter {
                        return self.wait(WaitCause::HandshakeLost, i.t_s);
                    }
                    return self.fail(StartupError::Bus(f), i.t_s);
                }
                if self.wait_for_robot && i.status.is_none() && self.handshake_silent(i) {
                    return self.wait(WaitCause::HandshakeLost, i.t_s);
                }
                self.step_starting(step, i)
            }
            State::Running | State::Degraded => {
                if let Some(why) = i.stop_requested {
                    return self.begin_stop(i, why, true);
                }
                if let Some(reason) = self.running_fault(i, false) {
                    return Decision::new(Action::Zero, Some(self.safe_stop(reason)));
                }
                if self.holding() && i.rearm_requested {
                    // the operator releases the hold: handshake again, the plan restarts
                    self.rejoined = false;
                    self.consecutive_sets = u32::from(i.status.is_some());
                    self.enter_step(StartStep::WaitStatus, i.t_s);
                    return Decision::new(Action::Zero, Some(Transition::Rearmed));
                }
                match i.status {
                    Some(_) => {
                        let was_degraded = self.state == State::Degraded;
                        self.state = State::Running;
                        let action = if self.holding() {
                            Action::Zero
                        } else {
                            Action::Control
                        };
                        Decision::new(
                            action,
                            if was_degraded {
                                Some(Transition::Recovered)
                            } else {
                                tx_transition
                            },
                        )
                    }
                    None => {
                        let age = self.status_age(i);
                        let degrade =
                            age >= f64::from(self.cfg.degraded_after_cycles) * self.period_s - 1e-9;
                        let transition = if degrade && self.state == State::Running {
                            self.state = State::Degraded;
                            Some(Transition::Degraded)
                        } else {
                            tx_transition
                        };
                        Decision::new(Action::RepeatLast, transition)
                    }
                }
            }
        }
    }

    /// Waiting: nothing is sent until a complete status set arrives; then the handshake.
    /// A stop request ends the run (the controlled stop: zero held, then finished).
    fn step_waiting(&mut self, i: &Inputs, first: bool) -> Decision {
        if let Some(why) = i.stop_requested {
            return self.begin_stop(i, why, false);
        }
        if i.status.is_some() {
            let tr = self.enter_step(StartStep::WaitStatus, i.t_s);
            return Decision::new(Action::Zero, Some(tr));
        }
        let transition = first.then_some(Transition::Waiting(WaitCause::Start));
        Decision::new(Action::Idle, transition)
    }

    /// During the handshake: no complete status set for longer than the armed robot's
    /// safe-stop budget (`safe_stop_after_cycles`).
    fn handshake_silent(&self, i: &Inputs) -> bool {
        let age = match i.last_status_rx_s {
            Some(rx) => i.t_s - rx,
            None => i.t_s - self.step_started_s,
        };
        age > f64::from(self.cfg.safe_stop_after_cycles) * self.period_s + 1e-9
    }

    fn status_age(&self, i: &Inputs) -> f64 {
        match i.last_status_rx_s {
            Some(rx) => i.t_s - rx,
            None => i.t_s - self.step_started_s,
        }
    }

    /// The monitors of an armed robot, in order; the first that trips. During the controlled
    /// stop (`stopping`) the fall monitor is off: in tractor mode the stop ramp itself lets the
    /// body settle onto its support with the command going to zero.
    fn running_fault(&mut self, i: &Inputs, stopping: bool) -> Option<SafeStopReason> {
        if let Some(f) = i.bus_fault {
            return Some(SafeStopReason::Bus(f));
        }
        if self.tx_full_cycles > self.cfg.tx_full_max_cycles {
            return Some(SafeStopReason::TxQueueFull {
                cycles: self.tx_full_cycles,
            });
        }
        if i.controller_fault {
            return Some(SafeStopReason::ControllerFault);
        }
        let missed = self.missed_in_window(i.t_s);
        if missed >= self.cfg.overrun_stop_cycles {
            return Some(SafeStopReason::Overruns {
                missed_cycles: missed,
                window_cycles: self.cfg.overrun_window_cycles,
            });
        }
        if let Some(s) = i.status {
            let bits = Self::stop_bits(&s);
            if !bits.is_empty() {
                return Some(SafeStopReason::RobotFault { bits });
            }
            let motors_on = s.status_word1 & MOTORS_ENABLED != 0;
            let balance_bit = s.status_word1 & BALANCE_MODE != 0;
            if s.mode_406 != Some(self.mode)
                || !motors_on
                || balance_bit != (self.mode == DriveMode::Balance)
            {
                return Some(SafeStopReason::ModeLost {
                    reported: s.mode_406,
                    status_word1: s.status_word1,
                });
            }
            let within = s.pitch_rad.abs() <= self.cfg.tractor_pitch_limit_rad;
            // a NaN pitch is not within any limit
            if self.mode == DriveMode::Tractor && !within {
                return Some(SafeStopReason::PitchLimit {
                    pitch_rad: s.pitch_rad,
                });
            }
            if !stopping
                && !self.holding()
                && let Some(fall) = self.fall(&s, i.t_s)
            {
                return Some(fall);
            }
        } else {
            // Waiting one more cycle would let the zero command go out later than
            // safe_stop_after_cycles periods after the last complete set.
            let age = self.status_age(i);
            let budget = f64::from(self.cfg.safe_stop_after_cycles) * self.period_s;
            if age + self.period_s > budget + 1e-9 {
                return Some(SafeStopReason::StatusLost { age_s: age });
            }
        }
        None
    }

    /// Begins the controlled stop; `monitors`: keep judging faults during it (false when it
    /// starts from a latched safe stop, whose fault was already reported).
    fn begin_stop(&mut self, i: &Inputs, why: StopRequest, monitors: bool) -> Decision {
        self.state = State::Stopping;
        self.hold_until_s = None;
        self.stop_monitors = monitors;
        let mut d = self.step_stopping(i);
        if d.transition.is_none() {
            d.transition = Some(Transition::Stopping(why));
        }
        d
    }

    fn step_stopping(&mut self, i: &Inputs) -> Decision {
        // A fault during the ramp or the hold is reported like any other and ends the ramp:
        // zero at once, held for stop_hold_s.
        if self.stop_monitors
            && let Some(reason) = self.running_fault(i, true)
        {
            self.stop_monitors = false;
            self.hold_until_s = Some(i.t_s + self.cfg.stop_hold_s);
            return Decision::new(Action::Zero, Some(Transition::SafeStop(reason)));
        }
        if let Some(until) = self.hold_until_s {
            if i.t_s >= until - 1e-9 {
                self.state = State::Finished;
                return Decision::new(Action::Exit, Some(Transition::Finished));
            }
            return Decision::new(Action::Zero, None);
        }
        let (v, w) = self.last_sent;
        let dv = self.cfg.stop_decel_m_s2 * self.period_s;
        let dw = self.cfg.stop_turn_decel_rad_s2 * self.period_s;
        let toward_zero = |x: f64, d: f64| {
            if !x.is_finite() || x.abs() <= d {
                0.0
            } else {
                x - d * x.signum()
            }
        };
        let (v, w) = (toward_zero(v, dv), toward_zero(w, dw));
        if v == 0.0 && w == 0.0 {
            // first zero goes out now; hold for stop_hold_s from here
            self.hold_until_s = Some(i.t_s + self.cfg.stop_hold_s);
            return Decision::new(Action::Zero, None);
        }
        Decision::new(
            Action::Send {
                v_m_s: v,
                omega_rad_s: w,
            },
            None,
        )
    }

    fn step_starting(&mut self, step: StartStep, i: &Inputs) -> Decision {
        let t = i.t_s;
        self.cycles_in_step += 1;
        let in_step = t - self.step_started_s;
        if let Some(s) = i.status
            && step != StartStep::WaitStatus
        {
            let bits = Self::stop_bits(&s);
            if !bits.is_empty() {
                return self.fail(StartupError::SafetyBits { bits }, t);
            }
        }
        match step {
            StartStep::WaitStatus => {
                if self.consecutive_sets >= self.cfg.settle_sets.max(1) {
                    let tr = self.enter_step(StartStep::ResetIntegrators, t);
                    return Decision::new(
                        Action::Configure(HandshakeCommand::ResetIntegrators(0x0F)),
                        Some(tr),
                    );
                }
                if in_step >= self.cfg.startup_timeout_s {
                    if self.wait_for_robot {
                        return self.wait(WaitCause::HandshakeLost, t);
                    }
                    return self.fail(
                        StartupError::NoStatus {
                            timeout_s: self.cfg.startup_timeout_s,
                            sets_seen: self.total_sets,
                        },
                        t,
                    );
                }
                Decision::new(Action::Zero, None)
            }
            StartStep::ResetIntegrators => {
                // a status from at least one cycle after the command counts
                if let Some(s) = i.status
                    && self.cycles_in_step >= 2
                    && self.integrators_zero(&s)
                {
                    let tr = self.enter_step(StartStep::SetScales(0), t);
                    return Decision::new(Action::Configure(self.scale_command(0)), Some(tr));
                }
                if in_step >= self.cfg.step_timeout_s {
                    let s = self.last_status.unwrap_or_default();
                    return self.fail(
                        StartupError::IntegratorsNotReset {
                            timeout_s: self.cfg.step_timeout_s,
                            left_m: s.left_wheel_m,
                            right_m: s.right_wheel_m,
                            fore_aft_m: s.fore_aft_m,
                            yaw_rad: s.yaw_rad,
                        },
                        t,
                    );
                }
                self.resend_or_zero(HandshakeCommand::ResetIntegrators(0x0F))
            }
            StartStep::SetScales(k) => {
                let next = k + 1;
                if next < SCALE_STEPS {
                    self.state = State::Starting(StartStep::SetScales(next));
                    Decision::new(Action::Configure(self.scale_command(next)), None)
                } else {
                    let tr = self.enter_step(StartStep::SetMode, t);
                    Decision::new(
                        Action::Configure(HandshakeCommand::OperationalMode(self.mode)),
                        Some(tr),
                    )
                }
            }
            StartStep::SetMode => {
                if let Some(s) = i.status
                    && self.cycles_in_step >= 2
                    && s.mode_406 == Some(self.mode)
                    && s.mode_680 == Some(self.mode)
                {
                    self.state = State::Running;
                    self.tx_full_cycles = 0;
                    self.tilted_since_s = None;
                    self.upright_since_armed = false;
                    return Decision::new(Action::Zero, Some(Transition::Armed));
                }
                if in_step >= self.cfg.step_timeout_s {
                    let s = self.last_status.unwrap_or_default();
                    return self.fail(
                        StartupError::ModeNotConfirmed {
                            requested: self.mode,
                            timeout_s: self.cfg.step_timeout_s,
                            mode_406: s.mode_406,
                            mode_680: s.mode_680,
                        },
                        t,
                    );
                }
                self.resend_or_zero(HandshakeCommand::OperationalMode(self.mode))
            }
        }
    }

    fn resend_or_zero(&self, cmd: HandshakeCommand) -> Decision {
        let every = self.cfg.resend_cycles.max(1);
        let action = if self.cycles_in_step.is_multiple_of(every) {
            Action::Configure(cmd)
        } else {
            Action::Zero
        };
        Decision::new(action, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stop ramps bypass the filter: never faster than the limits, never slowed by
    /// limits looser than they are.
    #[test]
    fn stop_ramps_are_capped_by_the_command_limits() {
        let balance = rmp_control::CommandLimits::balance(&rmp_model::Parameters::rmp100());
        let s = SupervisorConfig::default().within_limits(&balance);
        assert_eq!(s.stop_decel_m_s2, balance.max_accel_m_s2);
        assert!(s.stop_decel_m_s2 < SupervisorConfig::default().stop_decel_m_s2);
        assert_eq!(
            s.stop_turn_decel_rad_s2,
            SupervisorConfig::default()
                .stop_turn_decel_rad_s2
                .min(balance.max_yaw_accel_rad_s2)
        );
        let loose = rmp_control::CommandLimits::tractor(&rmp_model::Parameters::rmp100());
        let s = SupervisorConfig::default().within_limits(&loose);
        assert_eq!(
            s.stop_decel_m_s2,
            SupervisorConfig::default().stop_decel_m_s2
        );
    }

    const DT: f64 = 0.01;

    /// Drives a supervisor cycle by cycle with a status every cycle (unless told otherwise).
    struct Rig {
        sup: Supervisor,
        k: u64,
        last_rx: Option<f64>,
        /// status the robot reports; `mode` follows the OperationalMode command like firmware
        robot: StatusView,
        log: Vec<Decision>,
    }

    impl Rig {
        fn new(mode: DriveMode) -> Self {
            Self::with(SupervisorConfig::default(), mode)
        }
        fn with(cfg: SupervisorConfig, mode: DriveMode) -> Self {
            let robot = StatusView {
                mode_406: Some(DriveMode::Tractor),
                mode_680: Some(DriveMode::Tractor),
                left_wheel_m: 0.3,
                ..Default::default()
            };
            Self {
                sup: Supervisor::new(cfg, mode, DT),
                k: 0,
                last_rx: None,
                robot,
                log: Vec::new(),
            }
        }
        fn t(&self) -> f64 {
            self.k as f64 * DT
        }
        fn cycle_with(&mut self, status: bool, f: impl FnOnce(&mut Inputs)) -> Decision {
            let t = self.t();
            let mut i = Inputs {
                t_s: t,
                ..Default::default()
            };
            if status {
                i.status = Some(self.robot);
                self.last_rx = Some(t);
            }
            i.last_status_rx_s = self.last_rx;
            f(&mut i);
            let d = self.sup.step(&i);
            // firmware reaction
            match d.action {
                Action::Configure(HandshakeCommand::ResetIntegrators(_)) => {
                    self.robot.left_wheel_m = 0.0;
                    self.robot.right_wheel_m = 0.0;
                    self.robot.fore_aft_m = 0.0;
                    self.robot.yaw_rad = 0.0;
                }
                Action::Configure(HandshakeCommand::OperationalMode(m)) => {
                    self.robot.mode_406 = Some(m);
                    self.robot.mode_680 = Some(m);
                    self.robot.status_word1 = MOTORS_ENABLED
                        | if m == DriveMode::Balance {
                            BALANCE_MODE
                        } else {
                            0
                        };
                }
                Action::Send { v_m_s, omega_rad_s } => self.sup.note_sent(v_m_s, omega_rad_s),
                Action::Zero | Action::Configure(_) => self.sup.note_sent(0.0, 0.0),
                Action::Control => self.sup.note_sent(1.0, 0.5),
                _ => {}
            }
            self.k += 1;
            self.log.push(d);
            d
        }
        fn cycle(&mut self) -> Decision {
            self.cycle_with(true, |_| {})
        }
        fn arm(&mut self) {
            for _ in 0..200 {
                if self.sup.state() == State::Running {
                    return;
                }
                self.cycle();
            }
            panic!("did not arm: {:?}", self.sup.state());
        }
    }

    #[test]
    fn handshake_zero_then_reset_scales_mode_then_armed() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        let actions: Vec<Action> = r.log.iter().map(|d| d.action).collect();
        // zero until settled
        assert_eq!(actions[0], Action::Zero);
        assert_eq!(actions[1], Action::Zero);
        let pos = |c: HandshakeCommand| actions.iter().position(|a| *a == Action::Configure(c));
        let reset = pos(HandshakeCommand::ResetIntegrators(0x0F)).unwrap();
        let vel = pos(HandshakeCommand::MaxVelocityScale(16)).unwrap();
        let cur = pos(HandshakeCommand::CurrentLimitScale(256)).unwrap();
        let lock = pos(HandshakeCommand::BalanceLockout(false)).unwrap();
        let mode = pos(HandshakeCommand::OperationalMode(DriveMode::Balance)).unwrap();
        assert!(reset >= 2 && reset < vel && vel < cur && cur < lock && lock < mode);
        // nothing but zero motion before arming
        assert!(
            actions
                .iter()
                .all(|a| matches!(a, Action::Zero | Action::Configure(_)))
        );
        assert_eq!(r.log.last().unwrap().transition, Some(Transition::Armed));
        assert_eq!(r.cycle().action, Action::Control);
    }

    #[test]
    fn no_status_at_start_is_a_clear_error_after_the_timeout() {
        let mut r = Rig::new(DriveMode::Balance);
        let mut failed = None;
        for _ in 0..400 {
            let d = r.cycle_with(false, |_| {});
            assert!(matches!(d.action, Action::Zero | Action::Exit));
            if let Some(Transition::Failed(e)) = d.transition {
                failed = Some((r.t(), e));
                break;
            }
        }
        let (t, e) = failed.expect("must fail");
        assert!((t - 3.01).abs() < 0.011, "{t}");
        assert!(e.to_string().contains("no complete status set"), "{e}");
        // keeps zero for the hold time, then exits
        let mut exits = 0;
        for _ in 0..60 {
            if r.cycle_with(false, |_| {}).action == Action::Exit {
                exits += 1;
            }
        }
        assert!(exits > 0);
        assert!(r.sup.is_finished());
    }

    #[test]
    fn integrators_that_do_not_reset_refuse_to_arm() {
        let mut r = Rig::new(DriveMode::Balance);
        for _ in 0..300 {
            // robot ignores the reset
            r.robot.left_wheel_m = 0.3;
            let d = r.cycle();
            if let Some(Transition::Failed(e)) = d.transition {
                assert!(matches!(e, StartupError::IntegratorsNotReset { .. }), "{e}");
                assert!(e.to_string().contains("left 0.3000 m"), "{e}");
                return;
            }
            assert_ne!(d.action, Action::Control);
        }
        panic!("never failed");
    }

    #[test]
    fn unconfirmed_mode_refuses_to_arm_and_resends() {
        let mut r = Rig::new(DriveMode::Balance);
        let mut mode_cmds = 0;
        for _ in 0..300 {
            let d = r.cycle();
            // firmware refuses balance (e.g. tilted): mode stays tractor
            r.robot.mode_406 = Some(DriveMode::Tractor);
            r.robot.mode_680 = Some(DriveMode::Tractor);
            if d.action == Action::Configure(HandshakeCommand::OperationalMode(DriveMode::Balance))
            {
                mode_cmds += 1;
            }
            if let Some(Transition::Failed(e)) = d.transition {
                assert!(matches!(e, StartupError::ModeNotConfirmed { .. }), "{e}");
                assert!(mode_cmds >= 5, "resent {mode_cmds}");
                return;
            }
        }
        panic!("never failed");
    }

    #[test]
    fn mode_must_be_confirmed_in_both_406_and_680() {
        let mut r = Rig::new(DriveMode::Balance);
        for _ in 0..300 {
            let d = r.cycle();
            r.robot.mode_680 = Some(DriveMode::Tractor);
            assert_ne!(d.transition, Some(Transition::Armed));
            if matches!(d.transition, Some(Transition::Failed(_))) {
                return;
            }
        }
        panic!("never failed");
    }

    #[test]
    fn safety_bits_refuse_to_arm() {
        for which in 0..3 {
            let mut r = Rig::new(DriveMode::Tractor);
            match which {
                0 => r.robot.status_word2 = 0x0002,
                1 => r.robot.status_word1 = 0x0001,
                _ => r.robot.status_word1 = 0x0040,
            }
            let mut failed = false;
            for _ in 0..100 {
                let d = r.cycle();
                assert_ne!(d.action, Action::Control);
                if let Some(Transition::Failed(e)) = d.transition {
                    assert!(matches!(e, StartupError::SafetyBits { .. }));
                    assert!(e.to_string().starts_with("refusing to arm"), "{e}");
                    failed = true;
                    break;
                }
            }
            assert!(failed, "case {which}");
        }
    }

    #[test]
    fn tractor_mode_locks_balance_out() {
        let mut r = Rig::new(DriveMode::Tractor);
        r.arm();
        assert!(
            r.log
                .iter()
                .any(|d| d.action == Action::Configure(HandshakeCommand::BalanceLockout(true)))
        );
    }

    #[test]
    fn two_missing_sets_degrade_then_recover() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle();
        // one missing set: repeat, not yet degraded
        let d = r.cycle_with(false, |_| {});
        assert_eq!(d.action, Action::RepeatLast);
        assert_eq!(r.sup.state(), State::Running);
        let d = r.cycle_with(false, |_| {});
        assert_eq!(d.action, Action::RepeatLast);
        assert_eq!(d.transition, Some(Transition::Degraded));
        let d = r.cycle();
        assert_eq!(d.action, Action::Control);
        assert_eq!(d.transition, Some(Transition::Recovered));
    }

    #[test]
    fn status_lost_safe_stops_within_50_ms_and_latches() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle();
        let last = r.last_rx.unwrap();
        let mut stopped_at = None;
        for _ in 0..10 {
            let t = r.t();
            let d = r.cycle_with(false, |_| {});
            if let Some(Transition::SafeStop(SafeStopReason::StatusLost { .. })) = d.transition {
                assert_eq!(d.action, Action::Zero);
                stopped_at = Some(t);
                break;
            }
        }
        let t = stopped_at.expect("safe stop");
        assert!(t - last <= 0.050 + 1e-9, "{}", t - last);
        assert!(t - last >= 0.040 - 1e-9, "{}", t - last);
        // latched: status returns, still zero
        for _ in 0..50 {
            assert_eq!(r.cycle().action, Action::Zero);
        }
        assert!(matches!(r.sup.state(), State::SafeStop(_)));
    }

    #[test]
    fn status_read_late_in_the_cycle_still_stops_within_50_ms_of_arrival() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        // the last set arrived 7 ms before this cycle
        r.cycle();
        let arrival = r.t() - DT - 0.007;
        r.last_rx = Some(arrival);
        let mut t_stop = None;
        for _ in 0..10 {
            let t = r.t();
            if matches!(
                r.cycle_with(false, |_| {}).transition,
                Some(Transition::SafeStop(_))
            ) {
                t_stop = Some(t);
                break;
            }
        }
        assert!(t_stop.unwrap() - arrival <= 0.050 + 1e-9);
    }

    #[test]
    fn error_frame_safe_stops_in_the_same_cycle() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle();
        let d = r.cycle_with(true, |i| i.bus_fault = Some(BusFault::ErrorFrame(0x40)));
        assert_eq!(d.action, Action::Zero);
        assert_eq!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::Bus(
                BusFault::ErrorFrame(0x40)
            )))
        );
        for _ in 0..20 {
            assert_eq!(r.cycle().action, Action::Zero);
        }
    }

    #[test]
    fn tx_queue_full_is_transient_for_three_cycles_then_safe_stop() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle();
        for n in 1..=3 {
            let d = r.cycle_with(true, |i| i.tx_full = true);
            assert_eq!(d.action, Action::Control, "cycle {n}");
            assert_eq!(d.transition, Some(Transition::TxQueueFull(n)));
        }
        // recovers: counter resets
        r.cycle();
        for _ in 0..3 {
            assert_eq!(
                r.cycle_with(true, |i| i.tx_full = true).action,
                Action::Control
            );
        }
        let d = r.cycle_with(true, |i| i.tx_full = true);
        assert_eq!(d.action, Action::Zero);
        assert!(matches!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::TxQueueFull {
                cycles: 4
            }))
        ));
    }

    #[test]
    fn pitch_limit_only_in_tractor_mode() {
        let mut r = Rig::new(DriveMode::Tractor);
        r.arm();
        r.robot.pitch_rad = 0.3;
        assert_eq!(r.cycle().action, Action::Control);
        r.robot.pitch_rad = -0.36;
        let d = r.cycle();
        assert!(matches!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::PitchLimit { .. }))
        ));
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.robot.pitch_rad = 0.5;
        assert_eq!(r.cycle().action, Action::Control);
        // NaN pitch is beyond any limit
        let mut r = Rig::new(DriveMode::Tractor);
        r.arm();
        r.robot.pitch_rad = f64::NAN;
        assert!(matches!(
            r.cycle().transition,
            Some(Transition::SafeStop(_))
        ));
    }

    #[test]
    fn controller_fault_and_estop_safe_stop() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        assert_eq!(
            r.sup.controller_fault(),
            Transition::SafeStop(SafeStopReason::ControllerFault)
        );
        assert_eq!(r.cycle().action, Action::Zero);

        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        let d = r.cycle_with(true, |i| i.controller_fault = true);
        assert_eq!(d.action, Action::Zero);

        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.robot.status_word2 |= 0x0200;
        let d = r.cycle();
        assert_eq!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::RobotFault {
                bits: HazardWords {
                    word1: 0,
                    word2: 0x0200
                }
            }))
        );
    }

    #[test]
    fn leaving_the_mode_safe_stops() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.robot.mode_406 = Some(DriveMode::Tractor);
        assert!(matches!(
            r.cycle().transition,
            Some(Transition::SafeStop(SafeStopReason::ModeLost { .. }))
        ));
    }

    #[test]
    fn only_explicit_rearm_clears_a_safe_stop_and_it_redoes_the_handshake() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle_with(true, |i| i.bus_fault = Some(BusFault::Down));
        for _ in 0..500 {
            assert_eq!(r.cycle().action, Action::Zero);
        }
        let d = r.cycle_with(true, |i| i.rearm_requested = true);
        assert_eq!(d.transition, Some(Transition::Rearmed));
        assert_eq!(d.action, Action::Zero, "first frame after re-arm is zero");
        r.robot.left_wheel_m = 1.0;
        let start = r.log.len();
        r.arm();
        assert!(
            r.log[start..]
                .iter()
                .any(|d| d.action == Action::Configure(HandshakeCommand::ResetIntegrators(0x0F)))
        );
    }

    #[test]
    fn stop_ramps_at_the_decel_limit_holds_zero_then_exits() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle(); // sent (1.0, 0.5)
        let t_stop = r.t();
        let d = r.cycle_with(true, |i| i.stop_requested = Some(StopRequest::Signal(1)));
        assert_eq!(
            d.transition,
            Some(Transition::Stopping(StopRequest::Signal(1)))
        );
        assert_eq!(
            d.action,
            Action::Send {
                v_m_s: 0.99,
                omega_rad_s: 0.48
            }
        );
        let mut prev = (0.99f64, 0.48f64);
        let mut first_zero = None;
        let mut exit = None;
        for _ in 0..300 {
            let t = r.t();
            let d = r.cycle();
            match d.action {
                Action::Send { v_m_s, omega_rad_s } => {
                    assert!((prev.0 - v_m_s) <= 1.0 * DT + 1e-12);
                    assert!((prev.1 - omega_rad_s) <= 2.0 * DT + 1e-12);
                    assert!(v_m_s >= 0.0 && v_m_s < prev.0);
                    prev = (v_m_s, omega_rad_s);
                }
                Action::Zero => {
                    first_zero.get_or_insert(t);
                }
                Action::Exit => {
                    exit = Some(t);
                    break;
                }
                other => panic!("{other:?}"),
            }
        }
        let (z, e) = (first_zero.unwrap(), exit.unwrap());
        // ramp from 1 m/s at 1 m/s² takes about 1 s
        assert!((z - t_stop - 1.0).abs() < 0.015, "{}", z - t_stop);
        assert!((e - z - 0.5).abs() < 1e-6, "held {}", e - z);
        assert!(r.sup.is_finished());
    }

    #[test]
    fn stop_during_safe_stop_holds_zero_and_exits() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle_with(true, |i| i.bus_fault = Some(BusFault::Down));
        let d = r.cycle_with(true, |i| i.stop_requested = Some(StopRequest::DurationEnd));
        assert_eq!(d.action, Action::Zero);
        let mut n = 0;
        while r.cycle().action != Action::Exit {
            n += 1;
            assert!(n < 100);
        }
        // the stop cycle's zero plus 49: zero for 0.5 s
        assert_eq!(n, 49);
    }
    #[test]
    fn a_fault_during_the_stop_ramp_is_a_safe_stop_and_zero_at_once() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle(); // sent (1.0, 0.5)
        let stop = Some(StopRequest::DurationEnd);
        let d = r.cycle_with(true, |i| i.stop_requested = stop);
        assert!(matches!(d.action, Action::Send { .. }));
        r.cycle_with(true, |i| i.stop_requested = stop);
        r.robot.status_word2 |= 0x0002; // e-stop during the ramp
        let d = r.cycle_with(true, |i| i.stop_requested = stop);
        assert_eq!(d.action, Action::Zero);
        assert!(matches!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::RobotFault { .. }))
        ));
        // reported once; zero for the hold time, then the end
        let mut n = 0;
        loop {
            let d = r.cycle_with(true, |i| i.stop_requested = stop);
            assert!(!matches!(d.transition, Some(Transition::SafeStop(_))));
            if d.action == Action::Exit {
                break;
            }
            assert_eq!(d.action, Action::Zero);
            n += 1;
            assert!(n < 100);
        }
        assert_eq!(n, 49);
    }

    #[test]
    fn a_status_loss_during_the_hold_is_reported() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.cycle_with(true, |i| i.stop_requested = Some(StopRequest::Signal(15)));
        let mut stopped = false;
        for _ in 0..20 {
            let d = r.cycle_with(false, |i| i.stop_requested = Some(StopRequest::Signal(15)));
            if let Some(Transition::SafeStop(SafeStopReason::StatusLost { .. })) = d.transition {
                stopped = true;
                break;
            }
        }
        assert!(stopped);
    }

    /// Tractor-mode rig at rest upright, then the pitch (and rate) a test sets.
    fn tractor_armed() -> Rig {
        let mut r = Rig::new(DriveMode::Tractor);
        r.arm();
        r.cycle();
        r
    }

    #[test]
    fn resting_on_the_support_is_a_fall_after_the_confirm_time() {
        let mut r = tractor_armed();
        r.robot.pitch_rad = -0.262;
        let t0 = r.t();
        for _ in 0..100 {
            let t = r.t();
            let d = r.cycle();
            if let Some(Transition::SafeStop(SafeStopReason::Fall { tilted_s, .. })) = d.transition
            {
                assert_eq!(d.action, Action::Zero);
                assert!((t - t0 - 0.25).abs() < 1e-9, "{}", t - t0);
                assert!((tilted_s - 0.25).abs() < 1e-9);
                return;
            }
            assert_eq!(d.action, Action::Control);
        }
        panic!("no fall");
    }

    #[test]
    fn a_body_rotating_back_to_upright_is_not_a_fall() {
        let mut r = tractor_armed();
        r.robot.pitch_rad = 0.25;
        r.robot.pitch_rate_rad_s = -0.5; // towards upright
        for _ in 0..100 {
            assert_eq!(r.cycle().action, Action::Control);
        }
        // slower than 0.3 rad/s back is not recovering
        r.robot.pitch_rate_rad_s = -0.2;
        let stopped =
            (0..30).any(|_| matches!(r.cycle().transition, Some(Transition::SafeStop(_))));
        assert!(stopped);
    }

    #[test]
    fn a_start_on_the_support_gets_time_to_stand_up() {
        let mut r = Rig::new(DriveMode::Tractor);
        r.robot.pitch_rad = -0.26;
        r.arm();
        let armed = r.t();
        let mut fell_at = None;
        for _ in 0..200 {
            let t = r.t();
            if let Some(Transition::SafeStop(SafeStopReason::Fall { .. })) = r.cycle().transition {
                fell_at = Some(t);
                break;
            }
        }
        let dt = fell_at.expect("never stood up: a fall") - armed;
        assert!((dt - 1.25).abs() < 0.011, "{dt}");
        // balance mode has no fall monitor (the firmware balances, or trips)
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.robot.pitch_rad = 0.3;
        for _ in 0..200 {
            assert_eq!(r.cycle().action, Action::Control);
        }
    }

    #[test]
    fn the_fall_monitor_is_off_during_the_controlled_stop() {
        let mut r = tractor_armed();
        let stop = Some(StopRequest::DurationEnd);
        r.cycle_with(true, |i| i.stop_requested = stop);
        r.robot.pitch_rad = -0.26;
        loop {
            let d = r.cycle_with(true, |i| i.stop_requested = stop);
            assert!(
                !matches!(d.transition, Some(Transition::SafeStop(_))),
                "{d:?}"
            );
            if d.action == Action::Exit {
                break;
            }
        }
    }

    #[test]
    fn every_safe_stop_bit_refuses_to_arm_and_stops_a_running_robot() {
        for h in hazard::HAZARDS
            .iter()
            .filter(|h| h.reaction == Reaction::SafeStop)
        {
            let set = |r: &mut Rig| match h.word {
                hazard::Word::One => r.robot.status_word1 |= h.mask,
                hazard::Word::Two => r.robot.status_word2 |= h.mask & 0x00FF,
            };
            let mut r = Rig::new(DriveMode::Balance);
            r.arm();
            set(&mut r);
            let d = r.cycle();
            assert_eq!(d.action, Action::Zero, "{}", h.name);
            match d.transition {
                Some(Transition::SafeStop(SafeStopReason::RobotFault { bits })) => {
                    assert!(bits.to_string().contains(h.name), "{bits}")
                }
                other => panic!("{}: {other:?}", h.name),
            }
            let mut r = Rig::new(DriveMode::Balance);
            set(&mut r);
            let refused = (0..100).any(|_| {
                matches!(
                    r.cycle().transition,
                    Some(Transition::Failed(StartupError::SafetyBits { .. }))
                )
            });
            assert!(refused, "{}", h.name);
        }
    }

    #[test]
    fn degrade_bits_reduce_the_limits_while_set_and_warn_bits_only_log() {
        for h in hazard::HAZARDS.iter() {
            if !matches!(h.reaction, Reaction::Degrade | Reaction::Warn) {
                continue;
            }
            let mut r = Rig::new(DriveMode::Balance);
            r.arm();
            assert_eq!(r.sup.degraded_limits(), None);
            match h.word {
                hazard::Word::One => r.robot.status_word1 |= h.mask,
                hazard::Word::Two => r.robot.status_word2 |= h.mask & 0xFF00,
            }
            let d = r.cycle();
            assert_eq!(d.action, Action::Control, "{}", h.name);
            let change = d.hazard.expect("a hazard change");
            let raised = match h.reaction {
                Reaction::Degrade => change.degrade_raised,
                _ => change.warn_raised,
            };
            assert!(raised.to_string().contains(h.name), "{raised}");
            let limits = r.sup.degraded_limits();
            if h.reaction == Reaction::Degrade {
                assert_eq!(
                    limits,
                    Some(DegradedLimits {
                        v_max_m_s: 1.0,
                        omega_max_rad_s: 1.0
                    })
                );
            } else {
                assert_eq!(limits, None, "{}", h.name);
            }
            assert_eq!(r.cycle().hazard, None, "logged once while it stays");
            r.robot.status_word1 &= !h.mask;
            r.robot.status_word2 = 0;
            let d = r.cycle();
            assert!(
                d.hazard
                    .expect("cleared")
                    .cleared
                    .to_string()
                    .contains(h.name)
            );
            assert_eq!(r.sup.degraded_limits(), None);
        }
    }

    #[test]
    fn motors_off_or_a_wrong_balance_bit_is_mode_lost() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        r.robot.status_word1 &= !hazard::MOTORS_ENABLED;
        assert!(matches!(
            r.cycle().transition,
            Some(Transition::SafeStop(SafeStopReason::ModeLost { .. }))
        ));
        let mut r = Rig::new(DriveMode::Tractor);
        r.arm();
        r.robot.status_word1 |= hazard::BALANCE_MODE;
        assert!(matches!(
            r.cycle().transition,
            Some(Transition::SafeStop(SafeStopReason::ModeLost { .. }))
        ));
    }

    #[test]
    fn overruns_degrade_then_safe_stop_and_recover_when_the_window_clears() {
        let mut r = Rig::new(DriveMode::Balance);
        r.arm();
        // 5 missed deadlines in the window: still full limits
        for _ in 0..5 {
            let d = r.cycle_with(true, |i| i.missed_cycles = 1);
            assert_eq!(d.timing, None);
        }
        let d = r.cycle_with(true, |i| i.missed_cycles = 1);
        assert_eq!(d.timing, Some(TimingChange::Degraded { missed_cycles: 6 }));
        assert!(r.sup.degraded_limits().is_some());
        assert_eq!(d.action, Action::Control);
        // a clean second: back to full limits
        let mut recovered = false;
        for _ in 0..100 {
            if r.cycle().timing == Some(TimingChange::Recovered) {
                recovered = true;
                break;
            }
        }
        assert!(recovered);
        assert_eq!(r.sup.degraded_limits(), None);
        for _ in 0..100 {
            r.cycle();
        }
        // one stall of 30 cycles: safe stop
        let d = r.cycle_with(true, |i| i.missed_cycles = 30);
        assert_eq!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::Overruns {
                missed_cycles: 30,
                window_cycles: 100
            }))
        );
        assert_eq!(d.action, Action::Zero);
    }

    fn waiting_rig(hold_plan: bool) -> Rig {
        let mut r = Rig::new(DriveMode::Balance);
        r.sup = r.sup.clone().with_wait_for_robot(hold_plan);
        r
    }

    #[test]
    fn a_waiting_run_sends_nothing_until_the_robot_talks_then_arms() {
        let mut r = waiting_rig(false);
        assert_eq!(r.sup.state(), State::Waiting);
        let d = r.cycle_with(false, |_| {});
        assert_eq!(d.action, Action::Idle);
        assert_eq!(d.transition, Some(Transition::Waiting(WaitCause::Start)));
        // far past the start-up timeout: still waiting, nothing sent, no failure
        for _ in 0..1000 {
            let d = r.cycle_with(false, |i| i.bus_fault = Some(BusFault::Down));
            assert_eq!(d, Decision::new(Action::Idle, None));
        }
        let d = r.cycle();
        assert_eq!(
            d.action,
            Action::Zero,
            "the first frame once it talks is zero"
        );
        assert_eq!(d.transition, Some(Transition::Step(StartStep::WaitStatus)));
        r.arm();
        assert_eq!(r.cycle().action, Action::Control);
        assert!(!r.sup.rejoined());
    }

    #[test]
    fn a_stop_while_waiting_ends_the_run() {
        let mut r = waiting_rig(false);
        r.cycle_with(false, |_| {});
        let d = r.cycle_with(false, |i| i.stop_requested = Some(StopRequest::Signal(15)));
        assert_eq!(
            d.transition,
            Some(Transition::Stopping(StopRequest::Signal(15)))
        );
        let exited = (0..100).any(|_| {
            r.cycle_with(false, |i| i.stop_requested = Some(StopRequest::Signal(15)))
                .action
                == Action::Exit
        });
        assert!(exited);
    }

    #[test]
    fn a_stop_during_a_waiting_runs_handshake_is_a_plain_stop() {
        let mut r = waiting_rig(false);
        r.cycle();
        let d = r.cycle_with(true, |i| i.stop_requested = Some(StopRequest::Signal(2)));
        assert_eq!(
            d.transition,
            Some(Transition::Stopping(StopRequest::Signal(2)))
        );
        assert!((0..100).any(|_| r.cycle().action == Action::Exit));
    }

    #[test]
    fn a_handshake_that_goes_silent_waits_again() {
        let mut r = waiting_rig(false);
        r.cycle();
        r.cycle();
        let waited = (0..10).find_map(|_| match r.cycle_with(false, |_| {}).transition {
            Some(Transition::Waiting(c)) => Some(c),
            Some(Transition::Failed(e)) => panic!("failed: {e}"),
            _ => None,
        });
        assert_eq!(waited, Some(WaitCause::HandshakeLost));
        assert_eq!(r.sup.state(), State::Waiting);
        r.arm();
    }

    #[test]
    fn a_lost_link_safe_stops_then_waits_and_a_rejoin_holds_the_plan_until_a_rearm() {
        let mut r = waiting_rig(true);
        r.arm();
        assert_eq!(r.cycle().action, Action::Control);
        let d = r.cycle_with(false, |i| i.bus_fault = Some(BusFault::Down));
        assert_eq!(d.action, Action::Zero, "the stop's zero goes out");
        assert_eq!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::Bus(BusFault::Down)))
        );
        let d = r.cycle_with(false, |i| i.bus_fault = Some(BusFault::Down));
        assert_eq!(d.action, Action::Idle);
        assert_eq!(
            d.transition,
            Some(Transition::Waiting(WaitCause::LinkLost(
                SafeStopReason::Bus(BusFault::Down)
            )))
        );
        for _ in 0..300 {
            assert_eq!(r.cycle_with(false, |_| {}).action, Action::Idle);
        }
        // back: the handshake again (integrators reset), armed, and held at zero
        let start = r.log.len();
        r.arm();
        assert!(
            r.log[start..]
                .iter()
                .any(|d| d.action == Action::Configure(HandshakeCommand::ResetIntegrators(0x0F)))
        );
        assert!(r.sup.rejoined());
        for _ in 0..200 {
            assert_eq!(r.cycle().action, Action::Zero, "held after the rejoin");
        }
        let d = r.cycle_with(true, |i| i.rearm_requested = true);
        assert_eq!(d.transition, Some(Transition::Rearmed));
        r.arm();
        assert_eq!(r.cycle().action, Action::Control, "released by the re-arm");
        assert!(!r.sup.rejoined());
    }

    #[test]
    fn a_rejoin_without_a_plan_to_hold_controls_and_status_loss_is_a_link_loss() {
        let mut r = waiting_rig(false);
        r.arm();
        let lost = (0..10).find_map(|_| match r.cycle_with(false, |_| {}).transition {
            Some(Transition::SafeStop(reason)) => Some(reason),
            _ => None,
        });
        assert!(
            matches!(lost, Some(SafeStopReason::StatusLost { .. })),
            "{lost:?}"
        );
        assert!(matches!(
            r.cycle_with(false, |_| {}).transition,
            Some(Transition::Waiting(WaitCause::LinkLost(_)))
        ));
        r.arm();
        assert!(r.sup.rejoined());
        assert_eq!(r.cycle().action, Action::Control);
    }

    #[test]
    fn other_safe_stops_stay_latched_while_waiting_for_the_robot() {
        let mut r = waiting_rig(false);
        r.arm();
        r.robot.status_word2 |= 0x0200;
        assert!(matches!(
            r.cycle().transition,
            Some(Transition::SafeStop(SafeStopReason::RobotFault { .. }))
        ));
        r.robot.status_word2 = 0;
        for _ in 0..200 {
            assert_eq!(r.cycle(), Decision::new(Action::Zero, None));
        }
    }

    #[test]
    fn the_state_codes_name_their_states() {
        for s in [State::Waiting, State::Running, State::Finished] {
            assert_eq!(State::name_of_code(s.code()), s.name());
        }
    }

    #[test]
    fn the_policies_reject_bad_settings_by_field() {
        let ok = SupervisorConfig::default();
        assert_eq!(ok.check_policies(), Ok(()));
        let mut c = ok;
        c.overrun_stop_cycles = 65;
        assert_eq!(
            c.check_policies().unwrap_err().0,
            "supervisor.overrun_stop_cycles"
        );
        let mut c = ok;
        c.overrun_degrade_cycles = 30;
        assert_eq!(
            c.check_policies().unwrap_err().0,
            "supervisor.overrun_degrade_cycles"
        );
        let mut c = ok;
        c.fall_pitch_rad = f64::NAN;
        assert_eq!(
            c.check_policies().unwrap_err().0,
            "supervisor.fall_pitch_rad"
        );
        let mut c = ok;
        c.hazard_speed_limit_m_s = 0.0;
        assert_eq!(
            c.check_policies().unwrap_err().0,
            "supervisor.hazard_speed_limit_m_s"
        );
    }
}
