//! The records the 100 Hz loop hands to the logger.
//!
//! Every record is a fixed-size `Copy` value: creating one and sending it through the
//! [`LogSender`](super::LogSender) allocates nothing and encodes nothing, so the control path
//! stays allocation-free; every [`Sink`](super::Sink) gets the records themselves, typed (an
//! event's kind is an [`EventKind`], a command carries the supervisor's [`SupervisorState`]).
//! Every record carries the executor's `cycle` index and the time `t_ns` (nanoseconds since the
//! start of the run, in the executor's clock: virtual time in simulation, `CLOCK_MONOTONIC` on a
//! real bus), so a cycle's records join by `cycle` when the log is read back.

use core::fmt::{self, Write as _};

use arrayvec::ArrayString;
use serde::{Deserialize, Serialize};

/// Nanoseconds in one second, for converting record times.
pub const NS_PER_S: u64 = 1_000_000_000;

/// Converts a record time in nanoseconds to seconds.
pub fn ns_to_s(t_ns: u64) -> f64 {
    // Exact for t_ns < 2^53 (104 days), then one correctly rounded division.
    t_ns as f64 / NS_PER_S as f64
}

/// One classic CAN frame as it crossed the bus: `/can/rx` (with its receive time) or `/can/tx`
/// (with its write time).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanFrameRecord {
    /// Executor cycle during which the frame was received or sent.
    pub cycle: u64,
    /// Receive time (rx) or write time (tx), ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// 11-bit identifier.
    pub id: u16,
    /// Data length code as it was on the bus (0..=15; at most 8 data bytes are kept).
    pub dlc: u8,
    /// Payload; bytes past `min(dlc, 8)` are zero.
    pub data: [u8; 8],
}

impl CanFrameRecord {
    /// A frame record from its id, DLC and payload bytes (`data` longer than 8 bytes is cut).
    pub fn new(cycle: u64, t_ns: u64, id: u16, dlc: u8, data: &[u8]) -> Self {
        let mut bytes = [0u8; 8];
        let n = data.len().min(8).min(usize::from(dlc));
        bytes[..n].copy_from_slice(&data[..n]);
        Self {
            cycle,
            t_ns,
            id,
            dlc,
            data: bytes,
        }
    }

    /// The payload bytes actually carried (`min(dlc, 8)` of them).
    pub fn payload(&self) -> &[u8] {
        &self.data[..usize::from(self.dlc).min(8)]
    }
}

/// The decoded RMP status of one complete 10 ms status set, in SI units (`/rmp/status`).
///
/// Sign conventions are the project's public ones (x forward, z up, counter-clockwise yaw
/// positive), i.e. after the platform's sign mapping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusRecord {
    /// Executor cycle that assembled this status set.
    pub cycle: u64,
    /// Time the status set became complete, ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// Body pitch angle (0x401 slot 0).
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rad: f64,
    /// Body pitch rate (0x401 slot 1).
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rate_rad_s: f64,
    /// Body roll angle (0x401 slot 2).
    #[serde(deserialize_with = "de_f64")]
    pub roll_rad: f64,
    /// Body roll rate (0x401 slot 3).
    #[serde(deserialize_with = "de_f64")]
    pub roll_rate_rad_s: f64,
    /// Left wheel velocity (0x402 slot 0).
    #[serde(deserialize_with = "de_f64")]
    pub left_wheel_m_s: f64,
    /// Right wheel velocity (0x402 slot 1).
    #[serde(deserialize_with = "de_f64")]
    pub right_wheel_m_s: f64,
    /// Yaw rate, counter-clockwise positive (0x402 slot 2).
    #[serde(deserialize_with = "de_f64")]
    pub yaw_rate_rad_s: f64,
    /// Servo frame counter, 0.01 s per count, wrapping (0x402 slot 3).
    pub servo_frames: u16,
    /// Integrated left wheel displacement (0x403).
    #[serde(deserialize_with = "de_f64")]
    pub left_wheel_m: f64,
    /// Integrated right wheel displacement (0x403).
    #[serde(deserialize_with = "de_f64")]
    pub right_wheel_m: f64,
    /// Integrated fore/aft displacement (0x404).
    #[serde(deserialize_with = "de_f64")]
    pub fore_aft_m: f64,
    /// Integrated yaw displacement (0x404).
    #[serde(deserialize_with = "de_f64")]
    pub yaw_rad: f64,
    /// Left motor torque (0x405).
    #[serde(deserialize_with = "de_f64")]
    pub left_torque_nm: f64,
    /// Right motor torque (0x405).
    #[serde(deserialize_with = "de_f64")]
    pub right_torque_nm: f64,
    /// Operational mode (0x406 slot 0: 1 tractor, 2 balance, 3 power down).
    pub operational_mode: u16,
    /// Gain schedule (0x406 slot 1).
    pub gain_schedule: u16,
    /// UI battery voltage (0x406 slot 2).
    #[serde(deserialize_with = "de_f64")]
    pub ui_battery_v: f64,
    /// Powerbase battery voltage (0x406 slot 3).
    #[serde(deserialize_with = "de_f64")]
    pub base_battery_v: f64,
    /// Velocity command as the CU received it (0x407 slot 0).
    #[serde(deserialize_with = "de_f64")]
    pub velocity_echo_m_s: f64,
    /// Turn command as the CU received it (0x407 slot 1).
    #[serde(deserialize_with = "de_f64")]
    pub turn_echo_rad_s: f64,
    /// CU controller mode (0x680 slot 0).
    pub cu_mode: u16,
    /// CU status word 1 bit flags (0x680 slot 1).
    pub status_word1: u16,
    /// CU status word 2 bit flags (0x680 slot 2).
    pub status_word2: u16,
}

impl StatusRecord {
    /// A status record with every measurement zero, to fill in field by field.
    pub fn zeroed(cycle: u64, t_ns: u64) -> Self {
        Self {
            cycle,
            t_ns,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            roll_rad: 0.0,
            roll_rate_rad_s: 0.0,
            left_wheel_m_s: 0.0,
            right_wheel_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
            servo_frames: 0,
            left_wheel_m: 0.0,
            right_wheel_m: 0.0,
            fore_aft_m: 0.0,
            yaw_rad: 0.0,
            left_torque_nm: 0.0,
            right_torque_nm: 0.0,
            operational_mode: 0,
            gain_schedule: 0,
            ui_battery_v: 0.0,
            base_battery_v: 0.0,
            velocity_echo_m_s: 0.0,
            turn_echo_rad_s: 0.0,
            cu_mode: 0,
            status_word1: 0,
            status_word2: 0,
        }
    }
}

/// The executor's estimate of the robot's planar pose and motion (`/rmp/pose`, written as a
/// `foxglove.PoseInFrame` with these fields alongside).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Estimate time, ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// Position x in the odometry frame.
    #[serde(deserialize_with = "de_f64")]
    pub x_m: f64,
    /// Position y in the odometry frame.
    #[serde(deserialize_with = "de_f64")]
    pub y_m: f64,
    /// Heading, counter-clockwise from the odometry x axis.
    #[serde(deserialize_with = "de_f64")]
    pub theta_rad: f64,
    /// Body pitch.
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rad: f64,
    /// Body pitch rate.
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rate_rad_s: f64,
    /// Forward velocity.
    #[serde(deserialize_with = "de_f64")]
    pub v_m_s: f64,
    /// Yaw rate.
    #[serde(deserialize_with = "de_f64")]
    pub omega_rad_s: f64,
}

/// Which part of the runtime decided the command of a cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandSource {
    /// The controller's output after the safety filter.
    Controller,
    /// Degraded: the last command repeated because the status set is stale.
    Hold,
    /// A zero command (start-up, safe stop, or the zero tail of a shutdown).
    Zero,
    /// The shutdown ramp towards zero at the acceleration limit.
    Ramp,
}

/// The command of one cycle (`/rmp/command`): what the controller asked for and what was
/// actually written in the 0x413 frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Time the command was written, ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// Forward velocity command actually sent (after safety filter and supervisor).
    #[serde(deserialize_with = "de_f64")]
    pub v_cmd_m_s: f64,
    /// Turn-rate command actually sent.
    #[serde(deserialize_with = "de_f64")]
    pub omega_cmd_rad_s: f64,
    /// Forward velocity the controller asked for (NaN when no controller ran this cycle).
    #[serde(deserialize_with = "de_f64")]
    pub v_ctrl_m_s: f64,
    /// Turn rate the controller asked for (NaN when no controller ran this cycle).
    #[serde(deserialize_with = "de_f64")]
    pub omega_ctrl_rad_s: f64,
    /// Velocity slot of the 0x413 frame, counts.
    pub velocity_counts: i16,
    /// Turn slot of the 0x413 frame, counts.
    pub turn_counts: i16,
    /// Configuration command id of the 0x413 frame (0 = none).
    pub config_id: u16,
    /// Configuration command value of the 0x413 frame.
    pub config_value: u16,
    /// Who decided this command.
    pub source: CommandSource,
    /// The supervisor's state when it decided (not in the log's JSON).
    #[serde(skip)]
    pub supervisor: SupervisorState,
}

/// Maximum number of controller signals one [`SignalList`] holds.
pub const SIGNAL_CAPACITY: usize = 16;

/// A fixed-capacity list of named controller signals (reference, errors, internal states).
///
/// Pushing beyond [`SIGNAL_CAPACITY`] drops the signal and counts it in
/// [`SignalList::overflowed`], it never allocates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalList {
    len: u8,
    overflowed: u8,
    names: [&'static str; SIGNAL_CAPACITY],
    values: [f64; SIGNAL_CAPACITY],
}

impl Default for SignalList {
    fn default() -> Self {
        Self::new()
    }
}

impl SignalList {
    /// An empty list.
    pub const fn new() -> Self {
        Self {
            len: 0,
            overflowed: 0,
            names: [""; SIGNAL_CAPACITY],
            values: [0.0; SIGNAL_CAPACITY],
        }
    }

    /// A list from `(name, value)` pairs; pairs beyond the capacity are counted as overflowed.
    pub fn from_pairs(pairs: &[(&'static str, f64)]) -> Self {
        let mut list = Self::new();
        for &(name, value) in pairs {
            list.push(name, value);
        }
        list
    }

    /// Appends a signal; returns false (and counts it) when the list is full.
    pub fn push(&mut self, name: &'static str, value: f64) -> bool {
        let i = usize::from(self.len);
        if i >= SIGNAL_CAPACITY {
            self.overflowed = self.overflowed.saturating_add(1);
            return false;
        }
        self.names[i] = name;
        self.values[i] = value;
        self.len += 1;
        true
    }

    /// Number of signals held.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True when no signal is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Signals that did not fit.
    pub fn overflowed(&self) -> usize {
        usize::from(self.overflowed)
    }

    /// The signals in push order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.names[..self.len()]
            .iter()
            .copied()
            .zip(self.values[..self.len()].iter().copied())
    }

    /// The value of the first signal called `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.iter().find(|(n, _)| *n == name).map(|(_, v)| v)
    }
}

/// The controller's internal signals of one cycle (`/control/<controller>`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalsRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Time of the controller step, ns since the start of the run.
    pub t_ns: u64,
    /// Kebab-case controller name; the channel is `/control/<controller>`.
    pub controller: &'static str,
    /// Signal values. A tracked reference is recognised by the tools under the names
    /// `x_ref_m`/`y_ref_m`/`theta_ref_rad` or `x_d_m`/`y_d_m`/`theta_d_rad`.
    pub signals: SignalList,
}

/// Timing of one executor cycle (`/executor/timing`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Deadline of this cycle, ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// Time since the previous cycle's wake-up.
    #[serde(deserialize_with = "de_f64")]
    pub period_s: f64,
    /// Wake-up time minus the deadline (how late the cycle started).
    #[serde(deserialize_with = "de_f64")]
    pub wake_jitter_s: f64,
    /// Time from wake-up to the command being written.
    #[serde(deserialize_with = "de_f64")]
    pub compute_s: f64,
    /// Time from the status set becoming complete to the command being written (NaN when no
    /// status set completed this cycle).
    #[serde(deserialize_with = "de_f64")]
    pub latency_s: f64,
    /// Status age: from the arrival of the set's last frame (its receive timestamp, or read
    /// time) to the command being written (NaN when no status set completed this cycle; 0 in
    /// virtual time, where both are the cycle's time).
    #[serde(default = "nan", deserialize_with = "de_f64")]
    pub status_age_s: f64,
    /// Cycles that finished after their next deadline, since the start of the run.
    pub overruns: u64,
    /// Cycles skipped because their deadline had already passed, since the start of the run.
    pub missed_cycles: u64,
}

/// Severity of an [`EventRecord`]; the numbers are `foxglove.Log`'s levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EventLevel {
    /// Diagnostic detail.
    Debug,
    /// Normal lifecycle events (armed, mode changes).
    Info,
    /// Something recoverable went wrong (degraded, a dropped frame).
    Warning,
    /// A fault: safe stop or refusal to arm.
    Error,
    /// The run cannot go on.
    Fatal,
}

impl EventLevel {
    /// The `foxglove.Log` level number (1 debug … 5 fatal).
    pub fn foxglove_level(self) -> u8 {
        match self {
            EventLevel::Debug => 1,
            EventLevel::Info => 2,
            EventLevel::Warning => 3,
            EventLevel::Error => 4,
            EventLevel::Fatal => 5,
        }
    }

    /// The level of a `foxglove.Log` level number (unknown numbers read as warnings).
    pub fn from_foxglove(level: u8) -> Self {
        match level {
            1 => EventLevel::Debug,
            2 => EventLevel::Info,
            4 => EventLevel::Error,
            5 => EventLevel::Fatal,
            _ => EventLevel::Warning,
        }
    }

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            EventLevel::Debug => "debug",
            EventLevel::Info => "info",
            EventLevel::Warning => "warning",
            EventLevel::Error => "error",
            EventLevel::Fatal => "fatal",
        }
    }
}

/// What an [`EventRecord`] reports: one variant per event the runtime emits. Sinks read the
/// kind, never its text; the text (`as_str`, e.g. `safe-stop`) is what `/events` carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// An outside command refused (command authority); the first of an episode. (`command-refused`)
    CommandRefused,
    /// The refusals of one episode, when it ends. (`command-refused-total`)
    CommandRefusedTotal,
    /// A controlled stop requested from outside. (`stop-requested`)
    StopRequested,
    /// A re-arm of the safe stop requested from outside. (`rearm-requested`)
    RearmRequested,
    /// Live client traffic refused (counted per kind). (`live-rejected`)
    LiveRejected,
    /// ROS 2 input refused or DDS degraded. (`ros2-rejected`)
    Ros2Rejected,
    /// A run-time setting changed (a ROS 2 parameter set), or refused by the loop.
    /// (`parameter-set`)
    ParameterSet,
    /// Command authority taken by a source. (`authority`)
    Authority,
    /// An outside command ignored: the controller takes none. (`command-ignored`)
    CommandIgnored,
    /// A goal pose received. (`goal`)
    Goal,
    /// The bus failed: the first failed read or write of an episode. (`bus-down`)
    BusDown,
    /// A cycle finished after the next deadline. (`overrun`)
    Overrun,
    /// A second stop signal: exiting at once. (`abort`)
    Abort,
    /// A start-up handshake step. (`startup`)
    Startup,
    /// Handshake complete: armed. (`armed`)
    Armed,
    /// Status stale: repeating the last command. (`degraded`)
    Degraded,
    /// Complete status sets again: control resumed. (`recovered`)
    Recovered,
    /// Latched safe stop. (`safe-stop`)
    SafeStop,
    /// The transmit queue was full: a command dropped. (`tx-queue-full`)
    TxQueueFull,
    /// Re-armed by the operator: start-up handshake again. (`rearm`)
    Rearm,
    /// Controlled stop: ramping to zero. (`stopping`)
    Stopping,
    /// Start-up refused: the robot was not armed. (`startup-failed`)
    StartupFailed,
    /// The run finished. (`finished`)
    Finished,
    /// The cycle locked to the robot's status cadence. (`phase-locked`)
    PhaseLocked,
    /// The status cadence lost: the free grid. (`phase-unlocked`)
    PhaseUnlocked,
    /// A CAN error frame. (`can-error`)
    CanError,
    /// An extended or remote frame ignored. (`foreign-frame`)
    ForeignFrame,
    /// An estimator or controller fault. (`fault`)
    Fault,
    /// The end of a bus-down episode. (`bus-down-end`)
    BusDownEnd,
    /// The serial link resynchronised. (`link-resync`)
    LinkResync,
    /// A robot hazard bit reduces the command limits. (`hazard-degrade`)
    HazardDegrade,
    /// A robot hazard bit set. (`hazard`)
    Hazard,
    /// A robot hazard bit cleared. (`hazard-cleared`)
    HazardCleared,
    /// Too many missed deadlines: limits reduced. (`timing-degraded`)
    TimingDegraded,
    /// Missed deadlines back within the policy. (`timing-recovered`)
    TimingRecovered,
    /// Status assembly: a frame rejected or a set incomplete. (`frame`)
    Frame,
    /// A 0x413 this process did not send. (`second-writer`)
    SecondWriter,
    /// The MPC did not solve: LQR command used. (`mpc-fallback`)
    MpcFallback,
    /// The controller changed phase. (`controller-phase`)
    ControllerPhase,
    /// The Oriolo compensator held at its minimum |ε|. (`singularity-guard`)
    SingularityGuard,
    /// The goal pose reached: holding. (`goal-reached`)
    GoalReached,
    /// An outside velocity command timed out: ramping to zero. (`command-timeout`)
    CommandTimeout,
    /// The simulator's scripted bus condition changed. (`bus-condition`)
    BusCondition,
    /// Waiting for the robot (silent, absent or its link lost): nothing sent. (`waiting`)
    Waiting,
    /// Odometry restarted at the initial pose (`~/reset_odometry`). (`odometry-reset`)
    OdometryReset,
    /// An event outside the runtime's own set (a user's program, a test), by its kebab-case
    /// name.
    Custom(&'static str),
}

impl EventKind {
    /// Every kind of the runtime's own set (not [`EventKind::Custom`]).
    pub const ALL: [EventKind; 45] = [
        EventKind::CommandRefused,
        EventKind::CommandRefusedTotal,
        EventKind::StopRequested,
        EventKind::RearmRequested,
        EventKind::LiveRejected,
        EventKind::Ros2Rejected,
        EventKind::ParameterSet,
        EventKind::Authority,
        EventKind::CommandIgnored,
        EventKind::Goal,
        EventKind::BusDown,
        EventKind::Overrun,
        EventKind::Abort,
        EventKind::Startup,
        EventKind::Armed,
        EventKind::Degraded,
        EventKind::Recovered,
        EventKind::SafeStop,
        EventKind::TxQueueFull,
        EventKind::Rearm,
        EventKind::Stopping,
        EventKind::StartupFailed,
        EventKind::Finished,
        EventKind::PhaseLocked,
        EventKind::PhaseUnlocked,
        EventKind::CanError,
        EventKind::ForeignFrame,
        EventKind::Fault,
        EventKind::BusDownEnd,
        EventKind::LinkResync,
        EventKind::HazardDegrade,
        EventKind::Hazard,
        EventKind::HazardCleared,
        EventKind::TimingDegraded,
        EventKind::TimingRecovered,
        EventKind::Frame,
        EventKind::SecondWriter,
        EventKind::MpcFallback,
        EventKind::ControllerPhase,
        EventKind::SingularityGuard,
        EventKind::GoalReached,
        EventKind::CommandTimeout,
        EventKind::BusCondition,
        EventKind::Waiting,
        EventKind::OdometryReset,
    ];

    /// The kebab-case name `/events` carries (`kind`, and `name` as `rmp.<kind>`).
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::CommandRefused => "command-refused",
            EventKind::CommandRefusedTotal => "command-refused-total",
            EventKind::StopRequested => "stop-requested",
            EventKind::RearmRequested => "rearm-requested",
            EventKind::LiveRejected => "live-rejected",
            EventKind::Ros2Rejected => "ros2-rejected",
            EventKind::ParameterSet => "parameter-set",
            EventKind::Authority => "authority",
            EventKind::CommandIgnored => "command-ignored",
            EventKind::Goal => "goal",
            EventKind::BusDown => "bus-down",
            EventKind::Overrun => "overrun",
            EventKind::Abort => "abort",
            EventKind::Startup => "startup",
            EventKind::Armed => "armed",
            EventKind::Degraded => "degraded",
            EventKind::Recovered => "recovered",
            EventKind::SafeStop => "safe-stop",
            EventKind::TxQueueFull => "tx-queue-full",
            EventKind::Rearm => "rearm",
            EventKind::Stopping => "stopping",
            EventKind::StartupFailed => "startup-failed",
            EventKind::Finished => "finished",
            EventKind::PhaseLocked => "phase-locked",
            EventKind::PhaseUnlocked => "phase-unlocked",
            EventKind::CanError => "can-error",
            EventKind::ForeignFrame => "foreign-frame",
            EventKind::Fault => "fault",
            EventKind::BusDownEnd => "bus-down-end",
            EventKind::LinkResync => "link-resync",
            EventKind::HazardDegrade => "hazard-degrade",
            EventKind::Hazard => "hazard",
            EventKind::HazardCleared => "hazard-cleared",
            EventKind::TimingDegraded => "timing-degraded",
            EventKind::TimingRecovered => "timing-recovered",
            EventKind::Frame => "frame",
            EventKind::SecondWriter => "second-writer",
            EventKind::MpcFallback => "mpc-fallback",
            EventKind::ControllerPhase => "controller-phase",
            EventKind::SingularityGuard => "singularity-guard",
            EventKind::GoalReached => "goal-reached",
            EventKind::CommandTimeout => "command-timeout",
            EventKind::BusCondition => "bus-condition",
            EventKind::Waiting => "waiting",
            EventKind::OdometryReset => "odometry-reset",
            EventKind::Custom(name) => name,
        }
    }

    /// True for the events that count as trouble on the bus (CAN error frames, bus-down,
    /// rejected frames, foreign frames, serial link resyncs).
    pub fn is_bus_trouble(self) -> bool {
        matches!(
            self,
            EventKind::CanError
                | EventKind::BusDown
                | EventKind::Frame
                | EventKind::ForeignFrame
                | EventKind::LinkResync
        )
    }

    /// True for the events that stop or refuse the robot (what a status report calls the
    /// last fault).
    pub fn is_fault(self) -> bool {
        matches!(
            self,
            EventKind::SafeStop
                | EventKind::StartupFailed
                | EventKind::Fault
                | EventKind::BusDown
                | EventKind::Stopping
        )
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The supervisor's state as the records carry it (every [`CommandRecord`]), so a sink reports
/// the state itself instead of rebuilding it from events.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SupervisorState {
    /// Waiting for the robot: nothing sent until its status sets arrive.
    Waiting,
    /// Start-up handshake (also after a re-arm).
    #[default]
    Starting,
    /// Armed and controlling.
    Running,
    /// Status stale: repeating the last command.
    Degraded,
    /// Latched safe stop.
    SafeStop,
    /// Controlled stop: ramping down, then holding zero.
    Stopping,
    /// Start-up failed.
    Failed,
    /// Done.
    Finished,
}

impl SupervisorState {
    /// Short kebab-case name (`running`, `safe-stop`, …).
    pub fn as_str(self) -> &'static str {
        match self {
            SupervisorState::Waiting => "waiting",
            SupervisorState::Starting => "starting",
            SupervisorState::Running => "running",
            SupervisorState::Degraded => "degraded",
            SupervisorState::SafeStop => "safe-stop",
            SupervisorState::Stopping => "stopping",
            SupervisorState::Failed => "failed",
            SupervisorState::Finished => "finished",
        }
    }
}

/// Capacity in bytes of an event's free-text detail.
pub const EVENT_DETAIL_CAPACITY: usize = 64;
/// Number of numeric values an event can carry.
pub const EVENT_VALUE_CAPACITY: usize = 4;

/// Where an outside command came from: the source named on its events (`EventRecord::origin`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Origin {
    /// A client of the live server (its connection id).
    Live {
        /// The server's client id.
        client: u32,
    },
    /// The ROS 2 bridge.
    Ros2,
    /// A program using rmp-cli as a library.
    Api,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::Live { client } => write!(f, "live client {client}"),
            other => f.write_str(other.as_str()),
        }
    }
}

impl Origin {
    /// Kebab-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Origin::Live { .. } => "live",
            Origin::Ros2 => "ros2",
            Origin::Api => "api",
        }
    }

    /// The live client id, or 0.
    pub fn client(self) -> u32 {
        match self {
            Origin::Live { client } => client,
            _ => 0,
        }
    }
}

/// A lifecycle event or fault (`/events`, written as `foxglove.Log`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EventRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Event time, ns since the start of the run.
    pub t_ns: u64,
    /// Severity.
    pub level: EventLevel,
    /// What happened.
    pub kind: EventKind,
    /// Human-readable message.
    pub message: &'static str,
    /// Optional formatted detail (frame id, field name), truncated to
    /// [`EVENT_DETAIL_CAPACITY`] bytes.
    pub detail: ArrayString<EVENT_DETAIL_CAPACITY>,
    /// The outside source the event concerns (a refused command's sender, a reset's caller),
    /// typed, so a source reads its own verdicts without parsing the detail.
    pub origin: Option<Origin>,
    values: [f64; EVENT_VALUE_CAPACITY],
    n_values: u8,
}

impl EventRecord {
    /// An event without values or detail.
    pub fn new(
        cycle: u64,
        t_ns: u64,
        level: EventLevel,
        kind: EventKind,
        message: &'static str,
    ) -> Self {
        Self {
            cycle,
            t_ns,
            level,
            kind,
            message,
            detail: ArrayString::new(),
            origin: None,
            values: [0.0; EVENT_VALUE_CAPACITY],
            n_values: 0,
        }
    }

    /// Adds a numeric value (ignored beyond [`EVENT_VALUE_CAPACITY`]).
    pub fn with_value(mut self, value: f64) -> Self {
        let i = usize::from(self.n_values);
        if i < EVENT_VALUE_CAPACITY {
            self.values[i] = value;
            self.n_values += 1;
        }
        self
    }

    /// Sets the detail text from format arguments, without allocating; text beyond the
    /// capacity is cut at a character boundary.
    pub fn with_detail(mut self, args: fmt::Arguments<'_>) -> Self {
        self.detail.clear();
        let mut w = Truncating(&mut self.detail);
        let _ = w.write_fmt(args);
        self
    }

    /// Names the outside source the event concerns.
    pub fn with_origin(mut self, origin: Origin) -> Self {
        self.origin = Some(origin);
        self
    }

    /// The numeric values carried.
    pub fn values(&self) -> &[f64] {
        &self.values[..usize::from(self.n_values)]
    }
}

/// Writes into an `ArrayString`, keeping as many whole characters as fit.
struct Truncating<'a, const N: usize>(&'a mut ArrayString<N>);

impl<const N: usize> fmt::Write for Truncating<'_, N> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        for c in s.chars() {
            if self.0.try_push(c).is_err() {
                break;
            }
        }
        Ok(())
    }
}

/// The simulator's ground truth of one cycle (`/sim/truth`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimTruthRecord {
    /// Executor cycle.
    pub cycle: u64,
    /// Simulation time, ns since the start of the run.
    #[serde(skip)]
    pub t_ns: u64,
    /// True position x.
    #[serde(deserialize_with = "de_f64")]
    pub x_m: f64,
    /// True position y.
    #[serde(deserialize_with = "de_f64")]
    pub y_m: f64,
    /// True heading.
    #[serde(deserialize_with = "de_f64")]
    pub theta_rad: f64,
    /// True body pitch.
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rad: f64,
    /// True body pitch rate.
    #[serde(deserialize_with = "de_f64")]
    pub pitch_rate_rad_s: f64,
    /// True forward velocity.
    #[serde(deserialize_with = "de_f64")]
    pub v_m_s: f64,
    /// True yaw rate.
    #[serde(deserialize_with = "de_f64")]
    pub omega_rad_s: f64,
}

/// Anything the loop logs. Fixed size (see the test `records_are_small`), `Copy`, no heap.
// The signal list makes one variant large; boxing it would put an allocation on the control
// path, which is what this type exists to avoid. The queue holds records by value.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LogRecord {
    /// A received frame, `/can/rx`.
    CanRx(CanFrameRecord),
    /// A sent frame, `/can/tx`.
    CanTx(CanFrameRecord),
    /// A decoded status set, `/rmp/status`.
    Status(StatusRecord),
    /// The pose estimate, `/rmp/pose`.
    Pose(PoseRecord),
    /// The command of the cycle, `/rmp/command`.
    Command(CommandRecord),
    /// Controller signals, `/control/<name>`.
    Signals(SignalsRecord),
    /// Cycle timing, `/executor/timing`.
    Timing(TimingRecord),
    /// An event, `/events`.
    Event(EventRecord),
    /// Simulator ground truth, `/sim/truth`.
    SimTruth(SimTruthRecord),
}

impl LogRecord {
    /// The record's time, ns since the start of the run (the MCAP log time).
    pub fn t_ns(&self) -> u64 {
        match self {
            LogRecord::CanRx(r) | LogRecord::CanTx(r) => r.t_ns,
            LogRecord::Status(r) => r.t_ns,
            LogRecord::Pose(r) => r.t_ns,
            LogRecord::Command(r) => r.t_ns,
            LogRecord::Signals(r) => r.t_ns,
            LogRecord::Timing(r) => r.t_ns,
            LogRecord::Event(r) => r.t_ns,
            LogRecord::SimTruth(r) => r.t_ns,
        }
    }

    /// The executor cycle the record belongs to.
    pub fn cycle(&self) -> u64 {
        match self {
            LogRecord::CanRx(r) | LogRecord::CanTx(r) => r.cycle,
            LogRecord::Status(r) => r.cycle,
            LogRecord::Pose(r) => r.cycle,
            LogRecord::Command(r) => r.cycle,
            LogRecord::Signals(r) => r.cycle,
            LogRecord::Timing(r) => r.cycle,
            LogRecord::Event(r) => r.cycle,
            LogRecord::SimTruth(r) => r.cycle,
        }
    }
}

macro_rules! impl_from_record {
    ($($ty:ty => $variant:ident),* $(,)?) => {
        $(impl From<$ty> for LogRecord {
            fn from(r: $ty) -> Self {
                LogRecord::$variant(r)
            }
        })*
    };
}

impl_from_record!(
    StatusRecord => Status,
    PoseRecord => Pose,
    CommandRecord => Command,
    SignalsRecord => Signals,
    TimingRecord => Timing,
    EventRecord => Event,
    SimTruthRecord => SimTruth,
);

/// Reads a JSON number, or `null` (how JSON writes NaN and infinities) as NaN.
/// NaN: the value of a float field a log written before the field existed does not have.
fn nan() -> f64 {
    f64::NAN
}

pub(crate) fn de_f64<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_are_small() {
        // The queue holds records by value; keep them well under a cache-friendly bound.
        let size = core::mem::size_of::<LogRecord>();
        assert!(size <= 448, "LogRecord is {size} bytes");
    }

    #[test]
    fn signal_list_overflow_is_counted() {
        let mut list = SignalList::new();
        for _ in 0..SIGNAL_CAPACITY {
            assert!(list.push("e", 1.0));
        }
        assert!(!list.push("extra", 2.0));
        assert_eq!(list.len(), SIGNAL_CAPACITY);
        assert_eq!(list.overflowed(), 1);
        assert_eq!(list.get("extra"), None);
    }

    #[test]
    fn event_detail_truncates_at_char_boundary() {
        let long = "é".repeat(100);
        let e = EventRecord::new(1, 2, EventLevel::Error, EventKind::Fault, "bad")
            .with_detail(format_args!("{long}"));
        assert!(e.detail.len() <= EVENT_DETAIL_CAPACITY);
        assert!(e.detail.chars().all(|c| c == 'é'));
        let e = e.with_value(1.0).with_value(2.0);
        assert_eq!(e.values(), &[1.0, 2.0]);
    }

    #[test]
    fn event_kinds_have_distinct_kebab_case_names() {
        let mut names: Vec<&str> = EventKind::ALL.iter().map(|k| k.as_str()).collect();
        for n in &names {
            assert!(
                !n.is_empty()
                    && n.bytes()
                        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-'),
                "{n}"
            );
        }
        let n = names.len();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), n, "a name is used twice");
        assert_eq!(EventKind::Custom("mine").as_str(), "mine");
        assert_eq!(EventKind::SafeStop.to_string(), "safe-stop");
    }

    #[test]
    fn can_frame_keeps_dlc_bytes() {
        let f = CanFrameRecord::new(0, 0, 0x401, 4, &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(f.payload(), &[1, 2, 3, 4]);
        assert_eq!(f.data[4..], [0, 0, 0, 0]);
        let f = CanFrameRecord::new(0, 0, 0x401, 15, &[1; 8]);
        assert_eq!(f.payload().len(), 8);
    }

    #[test]
    fn ns_to_s_is_exact_for_whole_cycles() {
        assert_eq!(ns_to_s(10_000_000), 0.01);
        assert_eq!(ns_to_s(60 * NS_PER_S), 60.0);
    }
}
