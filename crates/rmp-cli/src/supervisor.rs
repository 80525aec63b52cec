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
//! Monitors feed it one [`Inputs`] per cycle (status freshness, bus errors, transmit queue,
//! pitch, controller faults, the robot's safety bits, stop and re-arm requests); it answers with
//! one [`Decision`]: what to send, and the transition (if any) to log. Time is an argument; the
//! machine owns no clock and allocates nothing.

use serde::{Deserialize, Serialize};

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
    /// Max velocity scale, 0..=16 (16 = 1.0).
    pub max_velocity: u16,
    /// Max acceleration scale, 0..=16.
    pub max_acceleration: u16,
    /// Max turn-rate scale, 0..=16.
    pub max_turn_rate: u16,
    /// Gain schedule: 0 light/normal, 1 tall, 2 heavy.
    pub gain_schedule: u16,
    /// Current limit scale, 0..=256 (256 = 1.0).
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
    /// Give up start-up if no complete status set arrives within this time.
    pub startup_timeout_s: f64,
    /// Consecutive complete status sets required before any value is trusted (the CU emits
    /// noise for a while after power-up).
    pub settle_sets: u32,
    /// Time allowed for each handshake step (integrator reset, mode change) to be confirmed.
    pub step_timeout_s: f64,
    /// Resend an unconfirmed configuration command every this many cycles.
    pub resend_cycles: u32,
    /// After an integrator reset, wheel and fore/aft displacements must read within this.
    pub integrator_tolerance_m: f64,
    /// After an integrator reset, the yaw displacement must read within this.
    pub integrator_tolerance_rad: f64,
    /// Missing status sets before the runtime degrades (repeats its last command).
    pub degraded_after_cycles: u32,
    /// Status age (in cycles) after which the runtime safe-stops: the zero command goes out no
    /// later than this many periods after the last complete set was received.
    pub safe_stop_after_cycles: u32,
    /// Consecutive full-transmit-queue cycles tolerated before a safe stop.
    pub tx_full_max_cycles: u32,
    /// Safe stop if |pitch| exceeds this in tractor mode.
    pub tractor_pitch_limit_rad: f64,
    /// Deceleration of the stop ramp after SIGINT/SIGTERM.
    pub stop_decel_m_s2: f64,
    /// Turn-rate deceleration of the stop ramp.
    pub stop_turn_decel_rad_s2: f64,
    /// Zero commands are sent for this long after the ramp reaches zero.
    pub stop_hold_s: f64,
    /// Scales sent during the handshake.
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
            scales: ScaleSettings::default(),
        }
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
    /// Safety shutdown type 1 or 2 (status word 1, 0x0001 / 0x0004).
    pub safety_shutdown: bool,
    /// System integrity fault (status word 1, 0x0040).
    pub integrity_fault: bool,
    /// E-stop switch open, side A or B (status word 2, 0x0002 / 0x0200).
    pub estop: bool,
    /// Pitch, rad.
    pub pitch_rad: f64,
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
    /// SIGINT/SIGTERM arrived.
    pub stop_requested: bool,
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

/// What to put on the bus this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// Zero motion, no configuration command.
    Zero,
    /// Zero motion with a configuration command (handshake).
    Configure(HandshakeCommand),
    /// Run the controller on the fresh status and send its filtered command.
    Control,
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
    /// The robot reported e-stop, safety shutdown or integrity fault.
    RobotFault {
        /// E-stop switch open.
        estop: bool,
        /// Safety shutdown.
        safety_shutdown: bool,
        /// Integrity fault.
        integrity_fault: bool,
    },
    /// The robot left the commanded operational mode.
    ModeLost {
        /// Mode reported by 0x406.
        reported: Option<DriveMode>,
    },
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
    /// A safety bit is set: refusing to arm.
    #[error(
        "refusing to arm: the robot reports{}{}{} (0x680 status words)",
        if *estop { " e-stop switch open" } else { "" },
        if *safety_shutdown { " safety shutdown" } else { "" },
        if *integrity_fault { " system integrity fault" } else { "" }
    )]
    SafetyBits {
        /// E-stop open.
        estop: bool,
        /// Safety shutdown.
        safety_shutdown: bool,
        /// Integrity fault.
        integrity_fault: bool,
    },
    /// The bus failed during start-up.
    #[error("bus fault during start-up: {0:?}")]
    Bus(BusFault),
    /// Stopped before arming: by a signal, or because the run's duration ended during the
    /// start-up handshake (e.g. `--duration` shorter than the ~0.1 s it takes).
    #[error(
        "stopped before the robot was armed (a signal, or the run's duration ended during start-up)"
    )]
    Interrupted,
}

/// Supervisor state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum State {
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
            State::Starting(_) => "starting",
            State::Running => "running",
            State::Degraded => "degraded",
            State::SafeStop(_) => "safe-stop",
            State::Stopping => "stopping",
            State::Failed(_) => "failed",
            State::Finished => "finished",
        }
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
    /// Controlled stop begun.
    Stopping,
    /// Start-up failed.
    Failed(StartupError),
    /// The run is over.
    Finished,
}

/// What the supervisor decided this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// What to send.
    pub action: Action,
    /// The transition this cycle made, if any.
    pub transition: Option<Transition>,
}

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
        }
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
        Decision {
            action: Action::Zero,
            transition: Some(Transition::Failed(e)),
        }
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

    fn bits_set(s: &StatusView) -> bool {
        s.estop || s.safety_shutdown || s.integrity_fault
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
        if self.start_s.is_none() {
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
            State::Finished => Decision {
                action: Action::Exit,
                transition: None,
            },
            State::Failed(_) => {
                if i.t_s >= self.failed_exit_s || i.stop_requested {
                    self.state = State::Finished;
                    Decision {
                        action: Action::Exit,
                        transition: Some(Transition::Finished),
                    }
                } else {
                    Decision {
                        action: Action::Zero,
                        transition: None,
                    }
                }
            }
            State::Stopping => self.step_stopping(i),
            State::SafeStop(_) => {
                if i.stop_requested {
                    return self.begin_stop(i);
                }
                if i.rearm_requested {
                    self.consecutive_sets = u32::from(i.status.is_some());
                    self.tx_full_cycles = 0;
                    self.enter_step(StartStep::WaitStatus, i.t_s);
                    return Decision {
                        action: Action::Zero,
                        transition: Some(Transition::Rearmed),
                    };
                }
                Decision {
                    action: Action::Zero,
                    transition: tx_transition,
                }
            }
            State::Starting(step) => {
                if i.stop_requested {
                    return self.fail(StartupError::Interrupted, i.t_s);
                }
                if let Some(f) = i.bus_fault {
                    return self.fail(StartupError::Bus(f), i.t_s);
                }
                self.step_starting(step, i)
            }
            State::Running | State::Degraded => {
                if i.stop_requested {
                    return self.begin_stop(i);
                }
                if let Some(reason) = self.running_fault(i) {
                    return Decision {
                        action: Action::Zero,
                        transition: Some(self.safe_stop(reason)),
                    };
                }
                match i.status {
                    Some(_) => {
                        let was_degraded = self.state == State::Degraded;
                        self.state = State::Running;
                        Decision {
                            action: Action::Control,
                            transition: if was_degraded {
                                Some(Transition::Recovered)
                            } else {
                                tx_transition
                            },
                        }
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
                        Decision {
                            action: Action::RepeatLast,
                            transition,
                        }
                    }
                }
            }
        }
    }

    fn status_age(&self, i: &Inputs) -> f64 {
        match i.last_status_rx_s {
            Some(rx) => i.t_s - rx,
            None => i.t_s - self.step_started_s,
        }
    }

    fn running_fault(&self, i: &Inputs) -> Option<SafeStopReason> {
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
        if let Some(s) = i.status {
            if Self::bits_set(&s) {
                return Some(SafeStopReason::RobotFault {
                    estop: s.estop,
                    safety_shutdown: s.safety_shutdown,
                    integrity_fault: s.integrity_fault,
                });
            }
            if s.mode_406 != Some(self.mode) {
                return Some(SafeStopReason::ModeLost {
                    reported: s.mode_406,
                });
            }
            let within = s.pitch_rad.abs() <= self.cfg.tractor_pitch_limit_rad;
            // a NaN pitch is not within any limit
            if self.mode == DriveMode::Tractor && !within {
                return Some(SafeStopReason::PitchLimit {
                    pitch_rad: s.pitch_rad,
                });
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

    fn begin_stop(&mut self, i: &Inputs) -> Decision {
        self.state = State::Stopping;
        self.hold_until_s = None;
        let mut d = self.step_stopping(i);
        d.transition = Some(Transition::Stopping);
        d
    }

    fn step_stopping(&mut self, i: &Inputs) -> Decision {
        if let Some(until) = self.hold_until_s {
            if i.t_s >= until - 1e-9 {
                self.state = State::Finished;
                return Decision {
                    action: Action::Exit,
                    transition: Some(Transition::Finished),
                };
            }
            return Decision {
                action: Action::Zero,
                transition: None,
            };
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
            return Decision {
                action: Action::Zero,
                transition: None,
            };
        }
        Decision {
            action: Action::Send {
                v_m_s: v,
                omega_rad_s: w,
            },
            transition: None,
        }
    }

    fn step_starting(&mut self, step: StartStep, i: &Inputs) -> Decision {
        let t = i.t_s;
        self.cycles_in_step += 1;
        let in_step = t - self.step_started_s;
        if let Some(s) = i.status
            && Self::bits_set(&s)
            && step != StartStep::WaitStatus
        {
            return self.fail(
                StartupError::SafetyBits {
                    estop: s.estop,
                    safety_shutdown: s.safety_shutdown,
                    integrity_fault: s.integrity_fault,
                },
                t,
            );
        }
        match step {
            StartStep::WaitStatus => {
                if self.consecutive_sets >= self.cfg.settle_sets.max(1) {
                    let tr = self.enter_step(StartStep::ResetIntegrators, t);
                    return Decision {
                        action: Action::Configure(HandshakeCommand::ResetIntegrators(0x0F)),
                        transition: Some(tr),
                    };
                }
                if in_step >= self.cfg.startup_timeout_s {
                    return self.fail(
                        StartupError::NoStatus {
                            timeout_s: self.cfg.startup_timeout_s,
                            sets_seen: self.total_sets,
                        },
                        t,
                    );
                }
                Decision {
                    action: Action::Zero,
                    transition: None,
                }
            }
            StartStep::ResetIntegrators => {
                // a status from at least one cycle after the command counts
                if let Some(s) = i.status
                    && self.cycles_in_step >= 2
                    && self.integrators_zero(&s)
                {
                    let tr = self.enter_step(StartStep::SetScales(0), t);
                    return Decision {
                        action: Action::Configure(self.scale_command(0)),
                        transition: Some(tr),
                    };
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
                    Decision {
                        action: Action::Configure(self.scale_command(next)),
                        transition: None,
                    }
                } else {
                    let tr = self.enter_step(StartStep::SetMode, t);
                    Decision {
                        action: Action::Configure(HandshakeCommand::OperationalMode(self.mode)),
                        transition: Some(tr),
                    }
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
                    return Decision {
                        action: Action::Zero,
                        transition: Some(Transition::Armed),
                    };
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
        Decision {
            action,
            transition: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
                0 => r.robot.estop = true,
                1 => r.robot.safety_shutdown = true,
                _ => r.robot.integrity_fault = true,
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
        r.robot.estop = true;
        let d = r.cycle();
        assert!(matches!(
            d.transition,
            Some(Transition::SafeStop(SafeStopReason::RobotFault {
                estop: true,
                ..
            }))
        ));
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
        let d = r.cycle_with(true, |i| i.stop_requested = true);
        assert_eq!(d.transition, Some(Transition::Stopping));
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
        let d = r.cycle_with(true, |i| i.stop_requested = true);
        assert_eq!(d.action, Action::Zero);
        let mut n = 0;
        while r.cycle().action != Action::Exit {
            n += 1;
            assert!(n < 100);
        }
        // the stop cycle's zero plus 49: zero for 0.5 s
        assert_eq!(n, 49);
    }
}
