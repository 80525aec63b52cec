//! The executor: the deterministic 100 Hz read → update → write loop.
//!
//! Lifecycle: [`Executor::new`] (configure: everything allocated here), [`Executor::run`]
//! (start-up handshake, arm, run, stop — the supervisor's states), then the report. One cycle:
//!
//! ```text
//! wait for deadline k
//!   → read:      bus.sync(t) → every pending frame → StatusAssembler
//!   → estimate:  Estimator
//!   → supervise: Supervisor.step(monitors)
//!   → act:       Controller → SafetyFilter (or the supervisor's zero, repeat, ramp, handshake)
//!   → write:     encode one 0x413 → bus.send
//!   → record:    log records (non-blocking)
//!   → next deadline (late: count the overrun, skip missed cycles)
//! ```
//!
//! [`Executor::cycle`] calls one method per step, named for it.
//!
//! Time inside the loop is the cycle's nominal time `k · period` (deterministic in virtual time);
//! the clock only decides when the cycle runs. After [`Executor::new`] the cycle allocates
//! nothing (see `tests/no_alloc.rs`).

mod bus_down;
mod commands;
pub mod control_path;
pub mod phase;
mod report;
pub mod signals;
pub mod timing;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU8, AtomicU64, AtomicUsize, Ordering};

use rmp_can::{
    Command, ConfigCommand, CuStatus, OperationalMode, Platform, RawFrame, RmpStatus,
    StatusAssembler,
};
use rmp_control::{ControllerEvent, VelocityCommand};
use serde::{Deserialize, Serialize};

use crate::bus::{Bus, BusEvent, SendError};
use crate::clock::{Clock, Nanos, Schedule, monotonic_now_ns};
use crate::supervisor::{
    Action, BusFault, Decision, DriveMode, HandshakeCommand, Inputs, SafeStopReason, StartupError,
    State, StatusView, StopRequest, Supervisor, TimingChange, Transition, WaitCause,
};
use rmp_log::{
    CanFrameRecord, CommandRecord, CommandSource, EventKind, EventLevel, EventRecord, LogRecord,
    LogSender, PoseRecord, SignalList, SignalsRecord, SimTruthRecord, StatusRecord, TimingRecord,
};

pub use control_path::{ControlError, ControlOutput, ControlPath};
pub use timing::{TimingStats, TimingSummary};

/// Executor settings (the `[executor]` table of the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutorSettings {
    /// Control period, s (the RMP sends a status set every 10 ms).
    pub period_s: f64,
    /// Busy-wait this long before each deadline (real time only), µs; 0 = sleep all the way.
    /// Default 300 µs: on a stock kernel the absolute-deadline sleep alone wakes 0.1–0.5 ms
    /// late (jitter p99 266 µs measured); sleeping to 300 µs before the deadline and spinning
    /// on the clock brought p99 to 3 µs, for 3 % of one core.
    pub spin_us: u64,
    /// Most bus events read in one cycle: a flood of frames cannot starve the cycle (the rest wait
    /// for the next).
    pub max_frames_per_cycle: usize,
    /// Real time: when no status set has completed at the wake-up, wait up to this long (µs) for
    /// the set in flight (a set landing just after the deadline is used in this cycle, not the
    /// next). 0 = never wait.
    pub status_wait_us: u64,
    /// Real time: lock the cycle to the robot's status cadence (each cycle starts phase_guard_us
    /// after the expected arrival of a set's last frame); on losing the cadence (silence, jitter)
    /// the free grid, with an event on /events. Virtual time never locks.
    pub phase_lock: bool,
    /// Real time, locked: how long after the expected arrival of a set's last frame the cycle
    /// starts, µs (on links without arrival times, USB: how long before, so the set lands
    /// while the cycle waits for it).
    pub phase_guard_us: u64,
    /// Records the lock-free log queue holds; when full, records are dropped and counted, the cycle
    /// never waits (real time).
    pub log_queue_capacity: usize,
    /// Opt-in real-time treatment of the control thread; each fails with a clear error when not
    /// permitted. fifo_priority = 80: SCHED_FIFO priority 1..=99 (needs CAP_SYS_NICE or
    /// RLIMIT_RTPRIO; unset = normal scheduler); cpu = 1: pin the control thread to this CPU
    /// (unset = no pinning); lock_memory: mlockall.
    pub rt: crate::rt::RtOptions,
    /// Who may drive (as ROS's twist_mux): one outside source holds command authority while it
    /// sends (and while a goal it sent is driven to); others are refused and logged until it has
    /// been quiet for controller.external.motor_timeout_s. A source of strictly higher priority
    /// takes over at once. Stop (/rmp/stop, ~/stop, SIGINT) is not subject to it: it always wins,
    /// from anyone. Re-arm only clears a latched safe stop, and only from the owner or once it is
    /// quiet. Priorities 0..=255:
    pub authority: crate::authority::AuthoritySettings,
}

impl Default for ExecutorSettings {
    fn default() -> Self {
        Self {
            period_s: 0.01,
            spin_us: 300,
            max_frames_per_cycle: 256,
            status_wait_us: 2000,
            phase_lock: true,
            phase_guard_us: 300,
            log_queue_capacity: rmp_log::DEFAULT_QUEUE_CAPACITY,
            rt: crate::rt::RtOptions::default(),
            authority: crate::authority::AuthoritySettings::default(),
        }
    }
}

/// Requests from outside the loop (signal handlers, the operator): lock-free flags.
#[derive(Debug, Default)]
pub struct RunSignals {
    /// Stop requests (terminating signals and [`RunSignals::request_stop`]): 1 = controlled
    /// stop, 2 or more = exit at once.
    pub stops: AtomicUsize,
    /// The first stop request's signal number (0: none yet, or asked through the API).
    pub first_signal: AtomicI32,
    /// Re-arm request after a safe stop (SIGUSR1).
    pub rearm: AtomicBool,
    /// Cycles run so far (for a progress display), stored after every cycle: the loop's
    /// heartbeat, which the service notifier's watchdog reads ([`crate::notify`]).
    pub cycles: AtomicU64,
    /// The supervisor's state after the last cycle ([`crate::supervisor::State::code`]).
    pub state: AtomicU8,
}

impl RunSignals {
    /// Fresh flags.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// Asks for a controlled stop (what the first SIGINT does), as the operator.
    pub fn request_stop(&self) {
        self.stops.fetch_add(1, Ordering::SeqCst);
    }

    /// A terminating signal's stop request (async-signal-safe: atomics only). The first
    /// request's signal is kept as the stop cause.
    pub fn signal_stop(&self, sig: i32) {
        let _ = self
            .first_signal
            .compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst);
        self.stops.fetch_add(1, Ordering::SeqCst);
    }

    /// Why a stop was asked for, if it was.
    pub fn stop_request(&self) -> Option<StopRequest> {
        if self.stops.load(Ordering::Relaxed) == 0 {
            return None;
        }
        Some(match self.first_signal.load(Ordering::Relaxed) {
            0 => StopRequest::Operator,
            sig => StopRequest::Signal(sig),
        })
    }

    /// Asks for a re-arm.
    pub fn request_rearm(&self) {
        self.rearm.store(true, Ordering::SeqCst);
    }
}

/// Why the robot was stopped: the first of a safe stop, a stop request (signal, duration end,
/// operator) and a refused start-up since the run was last armed (a re-arm moves the cause
/// before it to [`EarlierStops`], so the final cause is the one that ended the run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopCause {
    /// A controlled stop was asked for.
    Requested(StopRequest),
    /// A monitor latched a safe stop.
    Fault(SafeStopReason),
    /// Start-up was refused (the robot was never armed).
    StartupFailed(StartupError),
}

impl std::fmt::Display for StopCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopCause::Requested(r) => write!(f, "{r}"),
            StopCause::Fault(r) => write!(f, "fault: {r}"),
            StopCause::StartupFailed(e) => write!(f, "start-up failed: {e}"),
        }
    }
}

/// The stops a re-arm cleared, oldest first: the first [`EarlierStops::CAPACITY`] kept (fixed
/// storage: the control thread allocates nothing), the rest counted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EarlierStops {
    kept: [Option<(f64, StopCause)>; EarlierStops::CAPACITY],
    len: usize,
    /// Earlier stops beyond the capacity (counted, not kept).
    pub more: u64,
}

impl EarlierStops {
    /// Stops kept.
    pub const CAPACITY: usize = 16;

    /// Records a stop a re-arm cleared.
    pub fn push(&mut self, stop: (f64, StopCause)) {
        match self.kept.get_mut(self.len) {
            Some(slot) => {
                *slot = Some(stop);
                self.len += 1;
            }
            None => self.more += 1,
        }
    }

    /// The kept stops, oldest first: when (s) and why.
    pub fn iter(&self) -> impl Iterator<Item = (f64, StopCause)> + '_ {
        self.kept[..self.len].iter().flatten().copied()
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunEnd {
    /// Duration reached or signal: ramped to zero, held zero, finished.
    Completed,
    /// Second signal: left at once after one zero command.
    Aborted,
    /// Start-up refused (the robot was never armed).
    StartupFailed(StartupError),
}

/// Counters of everything unusual the loop saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RunCounters {
    /// Frames read.
    pub rx_frames: u64,
    /// Frames written.
    pub tx_frames: u64,
    /// Complete status sets.
    pub status_sets: u64,
    /// Assembler events (malformed, out of order, incomplete, …).
    pub assembly_events: u64,
    /// CAN error frames.
    pub error_frames: u64,
    /// 29-bit or remote frames (not part of the protocol).
    pub foreign_frames: u64,
    /// 0x413 commands read from the bus, which another program sent (`second-writer`).
    pub second_writer_frames: u64,
    /// USB link resynchronisations (bytes skipped, checksum errors; 0 on CAN).
    pub link_resyncs: u64,
    /// USB link checksum errors.
    pub link_checksum_errors: u64,
    /// Bytes the USB link discarded while resynchronising.
    pub link_discarded_bytes: u64,
    /// Writes refused because the transmit queue was full.
    pub tx_queue_full: u64,
    /// Bus read/write failures.
    pub bus_failures: u64,
    /// Cycles spent degraded.
    pub degraded_cycles: u64,
    /// Safe stops.
    pub safe_stops: u64,
    /// Controller / estimator / safety-filter faults.
    pub control_faults: u64,
    /// Cycles in which the command was quantised out of range (saturated in counts).
    pub command_saturations: u64,
    /// Cycles that hit `max_frames_per_cycle`.
    pub read_limit_hits: u64,
    /// 0x680 bits of reaction "warn" or "degrade" that appeared (each bit each time).
    pub hazard_warnings: u64,
    /// Cycles whose command was clipped to the supervisor's degraded limits.
    pub degraded_limit_cycles: u64,
    /// Times the overrun policy degraded the timing.
    pub timing_degradations: u64,
    /// Outside commands refused by the command arbiter (not the owner, not armed, stale,
    /// re-arm refused; see `authority.rs`).
    pub commands_refused: u64,
}

/// Tracking and attitude numbers for the run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MotionSummary {
    /// Controlled cycles with a reference.
    pub tracked_cycles: u64,
    /// RMS position error to the reference, estimate vs reference, m.
    pub tracking_rms_m: f64,
    /// Max position error, m.
    pub tracking_max_m: f64,
    /// Max position error over the second half of the run (t ≥ half the requested duration,
    /// the split `rmp log summary` uses too), m; NaN when no cycle of it was tracked.
    pub tracking_max_second_half_m: f64,
    /// Final position error, m.
    pub tracking_final_m: f64,
    /// Max |pitch| reported by the robot after arming, rad.
    pub max_abs_pitch_rad: f64,
    /// RMS distance between the estimate and the simulator's truth, m (0 without truth).
    pub estimate_error_rms_m: f64,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// How it ended.
    pub end: RunEnd,
    /// Cycles run.
    pub cycles: u64,
    /// Robot time covered, s.
    pub duration_s: f64,
    /// Time the robot was armed, s.
    pub armed_at_s: Option<f64>,
    /// The first safe stop: when and why.
    pub first_safe_stop: Option<(f64, SafeStopReason)>,
    /// Why the robot was stopped, and when (None: the loop ended without a stop, e.g. the
    /// second signal before the first was acted on).
    pub stop_cause: Option<(f64, StopCause)>,
    /// The stops before it that a re-arm cleared, oldest first.
    pub earlier_stops: EarlierStops,
    /// Timing.
    pub timing: TimingSummary,
    /// Counters.
    pub counters: RunCounters,
    /// Tracking and attitude.
    pub motion: MotionSummary,
    /// Log records dropped because the queue was full.
    pub log_dropped: u64,
}

#[derive(Debug, Default, Clone, Copy)]
struct MotionAcc {
    n: u64,
    sum_sq: f64,
    max: f64,
    max_late: f64,
    n_late: u64,
    last: f64,
    max_pitch: f64,
    est_n: u64,
    est_sum_sq: f64,
}

/// What step 1 (read) found.
#[derive(Debug, Clone, Copy)]
struct ReadOutcome {
    /// The last status set that completed this cycle.
    status: Option<RmpStatus>,
    /// When it completed (`CLOCK_MONOTONIC` ns, the status-to-command latency's start).
    complete_sw: Nanos,
    /// A bus fault of this cycle's read, or of the last cycle's write.
    bus_fault: Option<BusFault>,
    /// When the set's last frame reached the host, ns on the run's clock (see
    /// `frame_rx_ns`).
    rx_ns: u64,
    /// The set completed while the cycle waited for it (its read time is its arrival).
    after_wait: bool,
}

/// What step 2 (estimate) made of the set read.
#[derive(Debug, Clone, Copy)]
struct Estimate {
    /// The latest 0x680 (this cycle's or an earlier one).
    cu: Option<CuStatus>,
    /// The estimator's observation of the set.
    observation: Option<rmp_control::Observation>,
    /// The estimator's refusal of the set.
    fault: Option<ControlError>,
    /// The set's record, sent in step 6.
    status_record: Option<StatusRecord>,
    /// The pose's record, sent in step 6.
    pose_record: Option<PoseRecord>,
}

/// What step 4 (act) decided to send.
#[derive(Debug, Clone, Copy)]
struct Act {
    /// The command.
    command: Command,
    /// Where it came from.
    source: CommandSource,
    /// The controller's request before the safety filter (controller cycles only).
    requested: Option<VelocityCommand>,
    /// The controller's signals (controller cycles only), sent in step 6.
    signals: Option<SignalsRecord>,
}

/// What step 5 (write) sent.
#[derive(Debug, Clone, Copy)]
struct Written {
    /// The command in counts.
    encoded: rmp_can::EncodedCommand,
    /// When the write returned (`CLOCK_MONOTONIC` ns).
    written_sw: Nanos,
    /// The same on the run's clock, ns (the cycle's time in virtual time).
    written_run_ns: u64,
}

/// A cycle's times for its timing record.
#[derive(Debug, Clone, Copy)]
struct CycleTimes {
    /// The cycle's deadline and wake-up (the run's clock, ns).
    deadline_ns: Nanos,
    woke_ns: Nanos,
    /// Start of the cycle, completion of its set, end of its write (`CLOCK_MONOTONIC` ns).
    started_sw: Nanos,
    status_complete_sw: Option<Nanos>,
    written_sw: Nanos,
    /// Arrival of the set's last frame and the write, on the run's clock (status age).
    status_rx_ns: Option<u64>,
    written_run_ns: u64,
}

/// The executor. See the module doc.
pub struct Executor<B: Bus, C: Clock> {
    bus: B,
    clock: C,
    platform: Platform,
    assembler: StatusAssembler,
    control: ControlPath,
    supervisor: Supervisor,
    log: Option<LogSender>,
    settings: ExecutorSettings,
    signals: Arc<RunSignals>,
    period_s: f64,
    period_ns: Nanos,
    start_ns: Nanos,
    /// Real time: wall clock minus the run's clock (ns), measured at the start of each
    /// cycle's read, to place kernel receive timestamps (wall clock) on the run's time line.
    wall_minus_run_ns: i128,
    stats: TimingStats,
    counters: RunCounters,
    tx_full_last: bool,
    pending_fault: Option<BusFault>,
    /// Read and write failures as episodes: one `bus-down` event each, not one per failure.
    bus_down: bus_down::BusDown,
    last_status_rx_s: Option<f64>,
    last_command: (f64, f64),
    prev_wake_ns: Option<Nanos>,
    armed_at_s: Option<f64>,
    first_safe_stop: Option<(f64, SafeStopReason)>,
    stop_cause: Option<(f64, StopCause)>,
    earlier_stops: EarlierStops,
    startup_error: Option<StartupError>,
    /// Deadlines the last overrun skipped, for the next cycle's supervisor inputs.
    missed_cycles: u32,
    motion: MotionAcc,
    late_after_s: f64,
    commands: commands::CommandPath,
    /// Real time: the phase lock to the status cadence.
    phase: phase::PhaseLock,
    /// Times the run was armed (the first arm starts the pose at the initial pose).
    arms: u32,
}

fn drive_mode_of(m: Option<OperationalMode>) -> Option<DriveMode> {
    match m {
        Some(OperationalMode::Balance) => Some(DriveMode::Balance),
        Some(OperationalMode::Tractor) => Some(DriveMode::Tractor),
        _ => None,
    }
}

/// The controller mode of 0x680 slot 0 (low bits, same values as 0x406: 1 tractor,
/// 2 balance). The mask is undocumented; the low two bits are taken.
pub fn cu_mode(cu: &CuStatus) -> Option<DriveMode> {
    drive_mode_of(OperationalMode::from_value(cu.controller_mode_raw & 0x0003))
}

/// The supervisor's view of a status set and the latest 0x680.
pub fn status_view(s: &RmpStatus, cu: Option<&CuStatus>) -> StatusView {
    StatusView {
        mode_406: drive_mode_of(s.operational_mode),
        mode_680: cu.and_then(cu_mode),
        status_word1: cu.map_or(0, |c| c.status_word1.bits()),
        status_word2: cu.map_or(0, |c| c.status_word2.bits()),
        pitch_rad: s.pitch_rad,
        pitch_rate_rad_s: s.pitch_rate_rad_s,
        left_wheel_m: s.left_wheel_displacement_m,
        right_wheel_m: s.right_wheel_displacement_m,
        fore_aft_m: s.fore_aft_displacement_m,
        yaw_rad: s.yaw_displacement_rad,
    }
}

/// The rmp-can configuration command for a handshake step.
pub fn config_command(h: HandshakeCommand) -> ConfigCommand {
    use rmp_can::{BalanceLockout, GainSchedule, ModeRequest, ResetIntegrators, Scale16, Scale256};
    let s16 = |v: u16| Scale16::new(v.min(16)).unwrap_or(Scale16::FULL);
    match h {
        HandshakeCommand::ResetIntegrators(mask) => {
            ConfigCommand::ResetIntegrators(ResetIntegrators::from_bits_truncate(mask))
        }
        HandshakeCommand::MaxVelocityScale(v) => ConfigCommand::MaxVelocityScale(s16(v)),
        HandshakeCommand::MaxAccelerationScale(v) => ConfigCommand::MaxAccelerationScale(s16(v)),
        HandshakeCommand::MaxTurnRateScale(v) => ConfigCommand::MaxTurnRateScale(s16(v)),
        HandshakeCommand::GainSchedule(v) => {
            ConfigCommand::GainSchedule(GainSchedule::from_value(v).unwrap_or(GainSchedule::Light))
        }
        HandshakeCommand::CurrentLimitScale(v) => {
            ConfigCommand::CurrentLimitScale(Scale256::new(v.min(256)).unwrap_or(Scale256::FULL))
        }
        HandshakeCommand::BalanceLockout(locked) => ConfigCommand::BalanceLockout(if locked {
            BalanceLockout::LockedOut
        } else {
            BalanceLockout::Allowed
        }),
        HandshakeCommand::OperationalMode(m) => ConfigCommand::OperationalMode(match m {
            DriveMode::Balance => ModeRequest::Balance,
            DriveMode::Tractor => ModeRequest::Tractor,
        }),
    }
}

fn status_record(cycle: u64, t_ns: u64, s: &RmpStatus, cu: Option<&CuStatus>) -> StatusRecord {
    let mut r = StatusRecord::zeroed(cycle, t_ns);
    r.pitch_rad = s.pitch_rad;
    r.pitch_rate_rad_s = s.pitch_rate_rad_s;
    r.roll_rad = s.roll_rad;
    r.roll_rate_rad_s = s.roll_rate_rad_s;
    r.left_wheel_m_s = s.left_wheel_velocity_m_s;
    r.right_wheel_m_s = s.right_wheel_velocity_m_s;
    r.yaw_rate_rad_s = s.yaw_rate_rad_s;
    r.servo_frames = s.servo_frames;
    r.left_wheel_m = s.left_wheel_displacement_m;
    r.right_wheel_m = s.right_wheel_displacement_m;
    r.fore_aft_m = s.fore_aft_displacement_m;
    r.yaw_rad = s.yaw_displacement_rad;
    r.left_torque_nm = s.left_motor_torque_nm;
    r.right_torque_nm = s.right_motor_torque_nm;
    r.operational_mode = s.raw.mode_battery.operational_mode_raw;
    r.gain_schedule = s.gain_schedule.map_or(u16::MAX, |g| g.value());
    r.ui_battery_v = s.ui_battery_v;
    r.base_battery_v = s.powerbase_battery_v;
    r.velocity_echo_m_s = s.velocity_command_m_s;
    r.turn_echo_rad_s = s.turn_command_rad_s;
    if let Some(cu) = cu {
        r.cu_mode = cu.controller_mode_raw;
        r.status_word1 = cu.status_word1.bits();
        r.status_word2 = cu.status_word2.bits();
    }
    r
}

impl<B: Bus, C: Clock> Executor<B, C> {
    /// Configures an executor (all allocation happens here). `late_after_s` is where the
    /// "second half" of the tracking statistics starts.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        bus: B,
        clock: C,
        platform: Platform,
        control: ControlPath,
        supervisor: Supervisor,
        log: Option<LogSender>,
        settings: ExecutorSettings,
        signals: Arc<RunSignals>,
    ) -> Self {
        let period_s = settings.period_s;
        let period_ns = (period_s * 1e9).round().max(1.0) as Nanos;
        let phase = phase::PhaseLock::new(
            period_ns,
            settings.phase_guard_us * 1000,
            settings.status_wait_us * 1000,
        );
        Self {
            bus,
            clock,
            assembler: StatusAssembler::new(platform),
            platform,
            control,
            supervisor,
            log,
            settings,
            signals,
            period_s,
            period_ns,
            start_ns: 0,
            wall_minus_run_ns: 0,
            stats: TimingStats::new(),
            counters: RunCounters::default(),
            tx_full_last: false,
            pending_fault: None,
            bus_down: bus_down::BusDown::default(),
            last_status_rx_s: None,
            last_command: (0.0, 0.0),
            prev_wake_ns: None,
            armed_at_s: None,
            first_safe_stop: None,
            stop_cause: None,
            earlier_stops: EarlierStops::default(),
            startup_error: None,
            missed_cycles: 0,
            motion: MotionAcc::default(),
            late_after_s: f64::INFINITY,
            commands: commands::CommandPath::default(),
            phase,
            arms: 0,
        }
    }

    /// The bus.
    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus, mutably.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The control path.
    pub fn control(&self) -> &ControlPath {
        &self.control
    }

    /// Counters so far.
    pub fn counters(&self) -> &RunCounters {
        &self.counters
    }

    /// Timing so far.
    pub fn timing(&self) -> &TimingStats {
        &self.stats
    }

    /// Ends the executor, giving back its bus and clock.
    pub fn into_parts(self) -> (B, C) {
        (self.bus, self.clock)
    }

    /// Takes the log sender out (dropping it tells the writer to finish).
    pub fn take_log(&mut self) -> Option<LogSender> {
        self.log.take()
    }

    #[inline]
    fn log(&mut self, r: impl Into<LogRecord>) {
        if let Some(l) = self.log.as_mut() {
            if self.clock.is_virtual() {
                l.send_or_wait(r);
            } else {
                l.try_send(r);
            }
        }
    }

    #[inline]
    /// One failed bus read or write: the `bus-down` event at the first failure of an
    /// episode only (the rest are counted until `bus-down-end`).
    fn bus_failed(
        &mut self,
        k: u64,
        t_ns: u64,
        message: &'static str,
        err: &dyn std::fmt::Display,
    ) {
        if self.bus_down.on_failure(t_ns) {
            let e = EventRecord::new(k, t_ns, EventLevel::Error, EventKind::BusDown, message)
                .with_detail(format_args!("{err}"));
            self.event(e);
        }
    }

    fn event(&mut self, e: EventRecord) {
        self.log(e);
    }

    /// The receive time of the frame just read, ns since the start: in virtual time the
    /// cycle's time `cycle_ns` (the simulator emits the set at the period boundary); in real
    /// time the kernel's receive timestamp when the bus has one, mapped from the wall clock onto
    /// the run's monotonic clock, else the time it was read.
    fn frame_rx_ns(&mut self, cycle_ns: u64) -> u64 {
        if self.clock.is_virtual() {
            return cycle_ns;
        }
        let now_ns = self.clock.now_ns().saturating_sub(self.start_ns);
        let Some(rx) = self.bus.last_receive_time() else {
            return now_ns;
        };
        let wall_ns = match rx.duration_since(std::time::UNIX_EPOCH) {
            Ok(d) => d.as_nanos() as i128,
            Err(_) => return now_ns,
        };
        // Never later than now (a frame cannot arrive after it is read), never before the
        // start.
        let run_ns = wall_ns - self.wall_minus_run_ns;
        u64::try_from(run_ns.clamp(0, i128::from(now_ns))).unwrap_or(now_ns)
    }

    /// Wall clock minus the run's clock, ns: the tightest of three (wall, run, wall) reads,
    /// so a preemption between the reads does not skew it.
    fn measure_wall_minus_run_ns(&mut self) -> i128 {
        let wall = || {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as i128)
                .unwrap_or(0)
        };
        let mut best: Option<(i128, i128)> = None;
        for _ in 0..3 {
            let w1 = wall();
            let run = i128::from(self.clock.now_ns().saturating_sub(self.start_ns));
            let w2 = wall();
            let spread = w2 - w1;
            if best.is_none_or(|(s, _)| spread < s) {
                best = Some((spread, (w1 + w2) / 2 - run));
            }
        }
        best.map_or(0, |(_, offset)| offset)
    }

    /// Runs until the supervisor finishes: `duration_s` of robot time (then a controlled stop),
    /// or until a signal. Returns the report.
    pub fn run(&mut self, duration_s: Option<f64>) -> RunReport {
        self.late_after_s = duration_s.map_or(f64::INFINITY, |d| 0.5 * d);
        self.start_ns = self.clock.now_ns();
        let mut schedule = Schedule::new(self.start_ns, self.period_ns);
        let mut k: u64 = 0;
        let mut aborted = false;
        loop {
            let deadline = schedule.deadline(k);
            let woke = self.clock.wait_until(deadline);
            if self.signals.stops.load(Ordering::Relaxed) >= 2 {
                self.abort_cycle(k);
                aborted = true;
                break;
            }
            let t_s = k as f64 * self.period_s;
            let keep_going = self.cycle(k, t_s, deadline, woke, duration_s);
            self.signals
                .state
                .store(self.supervisor.state().code(), Ordering::Relaxed);
            self.signals
                .cycles
                .store(self.stats.cycles, Ordering::Relaxed);
            if !keep_going {
                break;
            }
            let done = self.clock.now_ns();
            let next = schedule.next_after(k, done);
            self.missed_cycles = u32::try_from(next.skipped).unwrap_or(u32::MAX);
            if next.skipped > 0 {
                self.stats.overruns += 1;
                self.stats.skipped_cycles += next.skipped;
                let e = EventRecord::new(
                    k,
                    t_s_ns(t_s),
                    EventLevel::Warning,
                    EventKind::Overrun,
                    "cycle finished after the next deadline; missed cycles skipped",
                )
                .with_value(next.skipped as f64)
                .with_value((done - deadline) as f64 * 1e-9);
                self.event(e);
            }
            k = next.cycle;
            // The phase lock moves the next deadline (bounded; zero unless locked).
            if self.phase_locking() {
                let run_ns = schedule.deadline(k).saturating_sub(self.start_ns);
                let arrivals = self.bus.receive_times_are_arrivals();
                schedule.slew(self.phase.correction_ns(run_ns, arrivals));
            }
        }
        if let Some(ep) = self.bus_down.on_run_end(k * self.period_ns) {
            self.bus_down_end(k, k * self.period_ns, ep);
        }
        let end = if aborted {
            RunEnd::Aborted
        } else if let Some(e) = self.startup_error {
            RunEnd::StartupFailed(e)
        } else {
            RunEnd::Completed
        };
        self.report(end, k)
    }

    fn abort_cycle(&mut self, k: u64) {
        let t_ns = k * self.period_ns;
        let enc = Command::STOP.encode(&self.platform);
        let raw = enc.to_raw();
        let _ = self.bus.try_send(&raw);
        self.log(LogRecord::CanTx(CanFrameRecord::new(
            k,
            t_ns,
            raw.id(),
            raw.dlc(),
            raw.data(),
        )));
        let e = EventRecord::new(
            k,
            t_ns,
            EventLevel::Warning,
            EventKind::Abort,
            "second stop signal: one zero command sent, exiting at once",
        );
        self.event(e);
    }

    fn report(&self, end: RunEnd, k: u64) -> RunReport {
        let m = &self.motion;
        RunReport {
            end,
            cycles: self.stats.cycles,
            duration_s: k as f64 * self.period_s,
            armed_at_s: self.armed_at_s,
            first_safe_stop: self.first_safe_stop,
            stop_cause: self.stop_cause,
            earlier_stops: self.earlier_stops,
            timing: self.stats.summary(),
            counters: RunCounters {
                commands_refused: self.commands.refused(),
                ..self.counters
            },
            motion: MotionSummary {
                tracked_cycles: m.n,
                tracking_rms_m: if m.n > 0 {
                    (m.sum_sq / m.n as f64).sqrt()
                } else {
                    0.0
                },
                tracking_max_m: m.max,
                tracking_max_second_half_m: if m.n_late > 0 { m.max_late } else { f64::NAN },
                tracking_final_m: m.last,
                max_abs_pitch_rad: m.max_pitch,
                estimate_error_rms_m: if m.est_n > 0 {
                    (m.est_sum_sq / m.est_n as f64).sqrt()
                } else {
                    0.0
                },
            },
            log_dropped: self.log.as_ref().map_or(0, |l| l.dropped()),
        }
    }

    fn on_transition(&mut self, k: u64, t_s: f64, tr: Transition) {
        let t_ns = t_s_ns(t_s);
        let e = match tr {
            Transition::Step(step) => EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::Startup,
                "start-up handshake step",
            )
            .with_detail(format_args!("{step:?}")),
            Transition::Armed => {
                self.armed_at_s = Some(t_s);
                let outside = self.control.controller().command_timeout_s().is_some();
                if self.supervisor.rejoined() || (outside && self.arms > 0) {
                    self.control.arm_keeping_pose();
                } else {
                    self.control.arm();
                }
                self.arms += 1;
                self.commands.armed(t_s);
                EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::Armed,
                    "handshake complete: integrators reset, mode confirmed, armed",
                )
                .with_detail(format_args!("mode {}", self.supervisor.mode().as_str()))
            }
            Transition::Degraded => EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::Degraded,
                "no complete status set for 2 cycles: repeating the last command",
            ),
            Transition::Recovered => EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::Recovered,
                "complete status sets again: control resumed",
            ),
            Transition::SafeStop(reason) => {
                self.counters.safe_stops += 1;
                self.drop_held_commands();
                if self.first_safe_stop.is_none() {
                    self.first_safe_stop = Some((t_s, reason));
                }
                self.stop_cause
                    .get_or_insert((t_s, StopCause::Fault(reason)));
                let (msg, v) = safe_stop_text(&reason);
                // the variant's name first (readers match on it), then the plain words (the
                // detail is cut at 64 bytes; the value carries the number)
                EventRecord::new(k, t_ns, EventLevel::Error, EventKind::SafeStop, msg)
                    .with_detail(format_args!("{}: {reason}", reason.name()))
                    .with_value(v)
            }
            Transition::TxQueueFull(n) => EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::TxQueueFull,
                "transmit queue full (ENOBUFS/EAGAIN): command dropped",
            )
            .with_value(f64::from(n)),
            Transition::Rearmed => {
                // The stop this re-arm clears is history: the run's cause is what ends it next.
                if let Some(c) = self.stop_cause.take() {
                    self.earlier_stops.push(c);
                }
                EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::Rearm,
                    "re-armed by the operator: start-up handshake again",
                )
            }
            Transition::Waiting(cause) => self.waiting_event(k, t_ns, cause),
            Transition::Stopping(why) => {
                self.drop_held_commands();
                self.stop_cause
                    .get_or_insert((t_s, StopCause::Requested(why)));
                EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::Stopping,
                    "controlled stop: ramping to zero, then zero for the hold time",
                )
                .with_detail(format_args!("cause: {why}"))
            }
            Transition::Failed(e) => {
                self.startup_error = Some(e);
                self.stop_cause
                    .get_or_insert((t_s, StopCause::StartupFailed(e)));
                EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Fatal,
                    EventKind::StartupFailed,
                    "start-up refused: the robot was not armed",
                )
                .with_detail(format_args!("{e}"))
            }
            Transition::Finished => {
                self.report_refusals(k, t_s, true);
                if let Some(ep) = self.bus_down.on_run_end(t_ns) {
                    self.bus_down_end(k, t_ns, ep);
                }
                let ev = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::Finished,
                    "run finished",
                );
                match self.stop_cause {
                    Some((_, cause)) => ev.with_detail(format_args!("stop cause: {cause}")),
                    None => ev,
                }
            }
        };
        self.event(e);
    }

    /// The `waiting` event: the run waits for the robot on its bus (at the start, or after a
    /// lost link, whose safe stop a reconnection moves to the earlier stops).
    fn waiting_event(&mut self, k: u64, t_ns: u64, cause: WaitCause) -> EventRecord {
        self.control.rebase_pose();
        let msg = match cause {
            WaitCause::Start => "waiting for the RMP: nothing is sent until its status sets arrive",
            WaitCause::LinkLost(_) => {
                if let Some(c) = self.stop_cause.take() {
                    self.earlier_stops.push(c);
                }
                "link lost: waiting for the RMP to come back (then the handshake again)"
            }
            WaitCause::HandshakeLost => "link lost during the handshake: waiting for the RMP again",
        };
        EventRecord::new(k, t_ns, EventLevel::Warning, EventKind::Waiting, msg)
            .with_detail(format_args!("{}", self.bus.describe()))
    }

    /// One cycle at nominal time `t_s` (deadline `deadline_ns`, woken at `woke_ns`): the six
    /// steps of ARCHITECTURE.md's "One cycle", one method each. Returns `false` when the run
    /// is over. Allocation-free.
    pub fn cycle(
        &mut self,
        k: u64,
        t_s: f64,
        deadline_ns: Nanos,
        woke_ns: Nanos,
        duration_s: Option<f64>,
    ) -> bool {
        let started_sw = monotonic_now_ns();
        self.stats.cycles += 1;
        let read = self.read(k, t_s, woke_ns);
        let estimate = self.estimate(k, t_s, read.status.as_ref());
        let decision = self.supervise(k, t_s, &read, &estimate, duration_s);
        if decision.action == Action::Idle {
            // Waiting for the robot: nothing is written (what was received is logged).
            self.record_received(&estimate);
            return true;
        }
        let Some(act) = self.act(k, t_s, decision.action, estimate.observation, deadline_ns) else {
            // No command this cycle, but what was received is still logged.
            self.record_received(&estimate);
            return false;
        };
        let written = self.write(k, t_s, &act.command);
        let times = CycleTimes {
            deadline_ns,
            woke_ns,
            started_sw,
            status_complete_sw: read.status.is_some().then_some(read.complete_sw),
            written_sw: written.written_sw,
            status_rx_ns: read.status.is_some().then_some(read.rx_ns),
            written_run_ns: written.written_run_ns,
        };
        self.record(k, t_s, &estimate, &act, &written, &times);
        true
    }

    /// Step 1, read: brings the bus to the cycle's time and reads every pending event (at most
    /// `max_frames_per_cycle`). In real time, if no set has completed yet, waits up to
    /// `status_wait_us` after the wake-up for the set in flight, so a set that lands just
    /// after the deadline is used in this cycle instead of the next.
    fn read(&mut self, k: u64, t_s: f64, woke_ns: Nanos) -> ReadOutcome {
        let t_ns = t_s_ns(t_s);
        self.bus.sync(t_s);
        if !self.clock.is_virtual() {
            self.wall_minus_run_ns = self.measure_wall_minus_run_ns();
        }
        let mut out = ReadOutcome {
            status: None,
            complete_sw: 0,
            bus_fault: self.pending_fault.take(),
            rx_ns: 0,
            after_wait: false,
        };
        let mut waited = false;
        let mut n = 0usize;
        let wait_until_ns = if self.clock.is_virtual() || self.settings.status_wait_us == 0 {
            0
        } else {
            woke_ns + self.settings.status_wait_us * 1000
        };
        loop {
            loop {
                if n >= self.settings.max_frames_per_cycle {
                    self.counters.read_limit_hits += 1;
                    break;
                }
                match self.bus.try_recv() {
                    Ok(None) => break,
                    Ok(Some(ev)) => {
                        n += 1;
                        self.on_bus_working(k, t_ns);
                        let had = out.status.is_some();
                        self.on_bus_event(k, t_s, t_ns, ev, &mut out);
                        if !had && out.status.is_some() {
                            out.after_wait = waited;
                        }
                    }
                    Err(err) => {
                        self.counters.bus_failures += 1;
                        out.bus_fault = Some(BusFault::Down);
                        self.bus_failed(
                            k,
                            t_ns,
                            "bus read failed (further failures counted, not logged, until \
                             bus-down-end)",
                            &err,
                        );
                        break;
                    }
                }
            }
            if out.status.is_some()
                || out.bus_fault.is_some()
                || wait_until_ns == 0
                || n >= self.settings.max_frames_per_cycle
            {
                break;
            }
            let now = self.clock.now_ns();
            waited = true;
            if now >= wait_until_ns
                || !self
                    .bus
                    .wait_readable(std::time::Duration::from_nanos(wait_until_ns - now))
            {
                break;
            }
        }
        if self.phase_locking() {
            self.track_phase(k, t_ns, woke_ns, &out);
        }
        out
    }

    /// Whether this run locks to the status cadence (real time, `phase_lock` on).
    fn phase_locking(&self) -> bool {
        self.settings.phase_lock && !self.clock.is_virtual()
    }

    /// The read's part of the phase lock: this cycle's set (if any) to the estimator, the
    /// silence check, and a change of lock state on `/events`.
    fn track_phase(&mut self, k: u64, t_ns: u64, woke_ns: Nanos, read: &ReadOutcome) {
        let woke_run_ns = woke_ns.saturating_sub(self.start_ns);
        let mut ev = None;
        if read.status.is_some() {
            ev = if read.after_wait || self.bus.receive_times_are_arrivals() {
                self.phase.on_arrival(read.rx_ns)
            } else {
                self.phase.on_arrival_before(woke_run_ns)
            };
        }
        let now_run_ns = monotonic_now_ns().saturating_sub(self.start_ns);
        ev = ev.or(self.phase.on_cycle(now_run_ns));
        let e = match ev {
            None => return,
            Some(phase::LockEvent::Locked { period_ns }) => EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::PhaseLocked,
                "cycle locked to the robot's status cadence",
            )
            .with_detail(format_args!(
                "period {:.3} µs ({:+.0} ppm)",
                period_ns * 1e-3,
                (self.period_ns as f64 / period_ns - 1.0) * 1e6
            ))
            .with_value(period_ns * 1e-9),
            Some(phase::LockEvent::Unlocked(why)) => EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::PhaseUnlocked,
                "status cadence lost: the cycle runs on the free grid",
            )
            .with_detail(format_args!("{}", why.as_str())),
        };
        self.event(e);
    }

    /// One event read from the bus: a frame to the assembler, an error frame as this cycle's
    /// bus fault, foreign frames and USB resynchronisations counted and logged.
    fn on_bus_event(&mut self, k: u64, t_s: f64, t_ns: u64, ev: BusEvent, out: &mut ReadOutcome) {
        match ev {
            BusEvent::Frame(f) => self.on_frame(k, t_s, &f, out),
            BusEvent::Error { class, data } => {
                self.counters.error_frames += 1;
                out.bus_fault = Some(BusFault::ErrorFrame(class));
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Error,
                    EventKind::CanError,
                    "CAN error frame",
                )
                .with_detail(format_args!("class 0x{class:03X} data {:02X?}", data))
                .with_value(f64::from(class));
                self.event(e);
            }
            BusEvent::LinkResync {
                discarded_bytes,
                checksum_error,
            } => self.on_link_resync(k, t_ns, discarded_bytes, checksum_error),
            BusEvent::Foreign { id, .. } => {
                self.counters.foreign_frames += 1;
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::ForeignFrame,
                    "extended or remote frame ignored",
                )
                .with_value(f64::from(id));
                self.event(e);
            }
        }
    }

    /// Step 2, estimate: the set that completed this cycle (if any) through the estimator.
    /// Its status and pose records are kept for the record step, after the command is written:
    /// their JSON (encoded by the sender) stays off the status-to-command path.
    fn estimate(&mut self, k: u64, t_s: f64, status: Option<&RmpStatus>) -> Estimate {
        let t_ns = t_s_ns(t_s);
        let cu = self.assembler.latest_cu_status().copied();
        let mut est = Estimate {
            cu,
            observation: None,
            fault: None,
            status_record: None,
            pose_record: None,
        };
        let Some(s) = status else {
            return est;
        };
        est.status_record = Some(status_record(k, t_ns, s, cu.as_ref()));
        match self.control.observe(t_s, s) {
            Ok(o) => {
                est.observation = Some(o);
                est.pose_record = Some(PoseRecord {
                    cycle: k,
                    t_ns,
                    x_m: o.pose.x_m,
                    y_m: o.pose.y_m,
                    theta_rad: o.pose.theta_rad,
                    pitch_rad: o.pitch_rad,
                    pitch_rate_rad_s: o.pitch_rate_rad_s,
                    v_m_s: o.forward_velocity_m_s,
                    omega_rad_s: o.yaw_rate_rad_s,
                });
            }
            // Not controlling (waiting, the handshake, a safe stop): the pose is not used, and
            // the counters jump (a robot back with counters of its own, the integrator reset):
            // the next set is the new baseline, the pose stays where it is.
            Err(_) if !self.controlling() => self.control.rebase_pose(),
            Err(e) => est.fault = Some(e),
        }
        if self.armed_at_s.is_some() {
            self.motion.max_pitch = self.motion.max_pitch.max(s.pitch_rad.abs());
        }
        est
    }

    /// The supervisor lets the controller act (armed, degraded) or ramps it down (stopping).
    fn controlling(&self) -> bool {
        matches!(
            self.supervisor.state(),
            State::Running | State::Degraded | State::Stopping
        )
    }

    /// Step 3, supervise: this cycle's inputs (the read, the estimate, outside commands,
    /// signals, the duration) to the supervisor; its notices and transition logged.
    fn supervise(
        &mut self,
        k: u64,
        t_s: f64,
        read: &ReadOutcome,
        est: &Estimate,
        duration_s: Option<f64>,
    ) -> Decision {
        let t_ns = t_s_ns(t_s);
        let outside = self.take_commands(k, t_s);
        let duration_over = duration_s.is_some_and(|d| t_s >= d - 1e-9);
        let inputs = Inputs {
            t_s,
            status: read
                .status
                .as_ref()
                .map(|s| status_view(s, est.cu.as_ref())),
            last_status_rx_s: self.last_status_rx_s,
            bus_fault: read.bus_fault,
            tx_full: self.tx_full_last,
            controller_fault: est.fault.is_some() && self.armed_at_s.is_some(),
            missed_cycles: std::mem::take(&mut self.missed_cycles),
            stop_requested: self
                .signals
                .stop_request()
                .or(outside.stop.then_some(StopRequest::Operator))
                .or(duration_over.then_some(StopRequest::DurationEnd)),
            rearm_requested: self.signals.rearm.swap(false, Ordering::Relaxed) || outside.rearm,
        };
        let decision = self.supervisor.step(&inputs);
        self.on_notices(k, t_ns, &decision);
        if let Some(tr) = decision.transition {
            self.on_transition(k, t_s, tr);
        }
        self.publish_authority(t_s);
        if let Some(e) = &est.fault {
            self.counters.control_faults += 1;
            let ev = EventRecord::new(
                k,
                t_ns,
                EventLevel::Error,
                EventKind::Fault,
                "estimator fault",
            )
            .with_detail(format_args!("{e}"));
            self.event(ev);
        }
        decision
    }

    /// Step 4, act: the supervisor's action as the command to send (the controller's, within
    /// the degraded limits; a repeat; zero; a handshake step; the stop ramp). `None`: the run
    /// is over (`Action::Exit`).
    fn act(
        &mut self,
        k: u64,
        t_s: f64,
        action: Action,
        observation: Option<rmp_control::Observation>,
        deadline_ns: Nanos,
    ) -> Option<Act> {
        let t_ns = t_s_ns(t_s);
        let act = |command, source, requested, signals| Act {
            command,
            source,
            requested,
            signals,
        };
        Some(match action {
            Action::Exit => return None,
            // handled by the cycle (nothing written); zero if it ever got here
            Action::Idle => act(Command::STOP, CommandSource::Zero, None, None),
            Action::Control => match observation {
                Some(o) => match self.control_with_budget(&o, deadline_ns) {
                    Ok(out) => {
                        let signals = self.controller_signals(k, t_ns, &o);
                        self.log_controller_event(k, t_ns);
                        let (v, w) = self.within_degraded_limits(
                            out.filtered.command.v_m_s,
                            out.filtered.command.omega_rad_s,
                        );
                        act(
                            Command::new(v, w),
                            CommandSource::Controller,
                            Some(out.requested),
                            Some(signals),
                        )
                    }
                    Err(e) => {
                        self.counters.control_faults += 1;
                        let ev = EventRecord::new(
                            k,
                            t_ns,
                            EventLevel::Error,
                            EventKind::Fault,
                            "control fault",
                        )
                        .with_detail(format_args!("{e}"));
                        self.event(ev);
                        let tr = self.supervisor.controller_fault();
                        self.on_transition(k, t_s, tr);
                        act(Command::STOP, CommandSource::Zero, None, None)
                    }
                },
                None => {
                    let tr = self.supervisor.controller_fault();
                    self.on_transition(k, t_s, tr);
                    act(Command::STOP, CommandSource::Zero, None, None)
                }
            },
            Action::RepeatLast => {
                self.counters.degraded_cycles += 1;
                let (v, w) = self.within_degraded_limits(self.last_command.0, self.last_command.1);
                act(Command::new(v, w), CommandSource::Hold, None, None)
            }
            Action::Zero => act(Command::STOP, CommandSource::Zero, None, None),
            Action::Configure(h) => {
                if let HandshakeCommand::ResetIntegrators(mask) = h {
                    self.assembler
                        .rebase_integrators(rmp_can::ResetIntegrators::from_bits_truncate(mask));
                }
                act(
                    Command::STOP.with_config(config_command(h)),
                    CommandSource::Zero,
                    None,
                    None,
                )
            }
            Action::Send { v_m_s, omega_rad_s } => act(
                Command::new(v_m_s, omega_rad_s),
                CommandSource::Ramp,
                None,
                None,
            ),
        })
    }

    /// Step 5, write: the command encoded for the platform and written as one 0x413. A full
    /// queue is `Inputs::tx_full` next cycle, a failed write a bus fault next cycle; the
    /// supervisor learns what was sent (the stop ramp and `RepeatLast` start from it).
    fn write(&mut self, k: u64, t_s: f64, cmd: &Command) -> Written {
        let t_ns = t_s_ns(t_s);
        let encoded = cmd.encode(&self.platform);
        if !encoded.is_in_range() {
            self.counters.command_saturations += 1;
        }
        let raw = encoded.to_raw();
        self.tx_full_last = false;
        match self.bus.try_send(&raw) {
            Ok(()) => {
                self.counters.tx_frames += 1;
                self.on_bus_working(k, t_ns);
                self.log(LogRecord::CanTx(CanFrameRecord::new(
                    k,
                    t_ns,
                    raw.id(),
                    raw.dlc(),
                    raw.data(),
                )));
            }
            Err(SendError::QueueFull(_)) => {
                self.counters.tx_queue_full += 1;
                self.tx_full_last = true;
            }
            Err(SendError::Io(err)) => {
                self.counters.bus_failures += 1;
                self.pending_fault = Some(BusFault::Down);
                self.bus_failed(
                    k,
                    t_ns,
                    "bus write failed (further failures counted, not logged, until \
                     bus-down-end)",
                    &err,
                );
            }
        }
        let written_sw = monotonic_now_ns();
        self.last_command = (cmd.velocity_m_s, cmd.turn_rad_s);
        self.supervisor.note_sent(cmd.velocity_m_s, cmd.turn_rad_s);
        // The real clock is CLOCK_MONOTONIC; the virtual clock is not read (a scripted clock
        // advances on every read).
        let written_run_ns = if self.clock.is_virtual() {
            t_ns
        } else {
            written_sw.saturating_sub(self.start_ns)
        };
        Written {
            encoded,
            written_sw,
            written_run_ns,
        }
    }

    /// The bus read or wrote at `t_ns`: ends an open failure episode with its event.
    fn on_bus_working(&mut self, k: u64, t_ns: u64) {
        if let Some(ep) = self.bus_down.on_success(t_ns) {
            self.bus_down_end(k, t_ns, ep);
        }
    }

    /// The `bus-down-end` event of an episode: its failure count and duration.
    fn bus_down_end(&mut self, k: u64, t_ns: u64, ep: bus_down::Episode) {
        let (level, msg) = match ep.end {
            bus_down::End::Recovered => (EventLevel::Info, "bus works again"),
            bus_down::End::RunEnded => (EventLevel::Error, "bus still down at the end of the run"),
        };
        let e = EventRecord::new(k, t_ns, level, EventKind::BusDownEnd, msg)
            .with_detail(format_args!(
                "{} failed reads/writes over {:.3} s",
                ep.failures, ep.duration_s
            ))
            .with_value(ep.failures as f64)
            .with_value(ep.duration_s);
        self.event(e);
    }

    /// The status and pose records of the set read this cycle.
    fn record_received(&mut self, est: &Estimate) {
        if let Some(r) = est.status_record {
            self.log(r);
        }
        if let Some(r) = est.pose_record {
            self.log(r);
        }
    }

    /// Step 6, record: the cycle's records (status, pose, controller signals, command, the
    /// simulator's truth, timing) and the run statistics they feed.
    fn record(
        &mut self,
        k: u64,
        t_s: f64,
        est: &Estimate,
        act: &Act,
        written: &Written,
        times: &CycleTimes,
    ) {
        let t_ns = t_s_ns(t_s);
        self.record_received(est);
        if let Some(r) = act.signals {
            self.log(r);
        }
        let (v_ctrl, w_ctrl) = act
            .requested
            .map_or((f64::NAN, f64::NAN), |r: VelocityCommand| {
                (r.v_m_s, r.omega_rad_s)
            });
        let cmd = &act.command;
        let enc = &written.encoded;
        self.log(CommandRecord {
            cycle: k,
            t_ns,
            v_cmd_m_s: cmd.velocity_m_s,
            omega_cmd_rad_s: cmd.turn_rad_s,
            v_ctrl_m_s: v_ctrl,
            omega_ctrl_rad_s: w_ctrl,
            velocity_counts: enc.frame.velocity_counts,
            turn_counts: enc.frame.turn_counts,
            config_id: enc.frame.config.id(),
            config_value: enc.frame.config.value(),
            source: act.source,
            supervisor: record_state(self.supervisor.state()),
        });
        if let Some(truth) = self.bus.truth() {
            self.log(SimTruthRecord {
                cycle: k,
                t_ns,
                x_m: truth.x_m,
                y_m: truth.y_m,
                theta_rad: truth.theta_rad,
                pitch_rad: truth.pitch_rad,
                pitch_rate_rad_s: truth.pitch_rate_rad_s,
                v_m_s: truth.v_m_s,
                omega_rad_s: truth.omega_rad_s,
            });
            if let (Some(o), true) = (est.observation, self.armed_at_s.is_some()) {
                let d = (o.pose.x_m - truth.x_m).hypot(o.pose.y_m - truth.y_m);
                self.motion.est_n += 1;
                self.motion.est_sum_sq += d * d;
            }
        }
        let jitter_s = times.woke_ns.saturating_sub(times.deadline_ns) as f64 * 1e-9;
        let period_s = self.prev_wake_ns.map_or(self.period_s, |p| {
            times.woke_ns.saturating_sub(p) as f64 * 1e-9
        });
        self.prev_wake_ns = Some(times.woke_ns);
        let compute_s = times.written_sw.saturating_sub(times.started_sw) as f64 * 1e-9;
        let latency_s = times.status_complete_sw.map_or(f64::NAN, |c| {
            times.written_sw.saturating_sub(c) as f64 * 1e-9
        });
        self.stats.wake_jitter.record(jitter_s);
        if self.stats.cycles > 1 {
            self.stats.period.record(period_s);
        }
        self.stats.compute.record(compute_s);
        if times.status_complete_sw.is_some() {
            self.stats.status_to_command.record(latency_s);
        }
        let status_age_s = times.status_rx_ns.map_or(f64::NAN, |rx| {
            times.written_run_ns.saturating_sub(rx) as f64 * 1e-9
        });
        if times.status_rx_ns.is_some() {
            self.stats.status_age.record(status_age_s);
        }
        self.log(TimingRecord {
            cycle: k,
            t_ns,
            period_s,
            wake_jitter_s: jitter_s,
            compute_s,
            latency_s,
            status_age_s,
            overruns: self.stats.overruns,
            missed_cycles: self.stats.skipped_cycles,
        });
    }

    /// Counts and logs a USB resynchronisation (no effect on the supervisor).
    fn on_link_resync(&mut self, k: u64, t_ns: u64, discarded_bytes: u32, checksum_error: bool) {
        self.counters.link_resyncs += 1;
        self.counters.link_checksum_errors += u64::from(checksum_error);
        self.counters.link_discarded_bytes += u64::from(discarded_bytes);
        let what = if checksum_error {
            "USB frame checksum error: slid one byte"
        } else {
            "USB bytes skipped to the next start of frame"
        };
        let e = EventRecord::new(k, t_ns, EventLevel::Warning, EventKind::LinkResync, what)
            .with_value(f64::from(discarded_bytes));
        self.event(e);
    }

    /// `(v, ω)` clipped to the supervisor's degraded limits while it has them (counted).
    fn within_degraded_limits(&mut self, v_m_s: f64, omega_rad_s: f64) -> (f64, f64) {
        let Some(lim) = self.supervisor.degraded_limits() else {
            return (v_m_s, omega_rad_s);
        };
        let (v, w) = lim.clamp(v_m_s, omega_rad_s);
        if v != v_m_s || w != omega_rad_s {
            self.counters.degraded_limit_cycles += 1;
        }
        (v, w)
    }

    /// Logs the hazard bits that appeared or cleared and the overrun policy's changes.
    fn on_notices(&mut self, k: u64, t_ns: u64, d: &Decision) {
        if let Some(h) = d.hazard {
            if !h.degrade_raised.is_empty() {
                self.counters.hazard_warnings += h.degrade_raised.rows().count() as u64;
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::HazardDegrade,
                    "robot hazard bit: command limits reduced while it is set",
                )
                .with_detail(format_args!("{}", h.degrade_raised));
                self.event(e);
            }
            if !h.warn_raised.is_empty() {
                self.counters.hazard_warnings += h.warn_raised.rows().count() as u64;
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::Hazard,
                    "robot hazard bit set",
                )
                .with_detail(format_args!("{}", h.warn_raised));
                self.event(e);
            }
            if !h.cleared.is_empty() {
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::HazardCleared,
                    "robot hazard bit cleared",
                )
                .with_detail(format_args!("{}", h.cleared));
                self.event(e);
            }
        }
        match d.timing {
            Some(TimingChange::Degraded { missed_cycles }) => {
                self.counters.timing_degradations += 1;
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Warning,
                    EventKind::TimingDegraded,
                    "too many missed deadlines: command limits reduced",
                )
                .with_value(f64::from(missed_cycles));
                self.event(e);
            }
            Some(TimingChange::Recovered) => {
                let e = EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::TimingRecovered,
                    "missed deadlines back within the policy: full limits",
                );
                self.event(e);
            }
            None => {}
        }
    }

    fn on_frame(&mut self, k: u64, t_s: f64, f: &RawFrame, out: &mut ReadOutcome) {
        let t_ns = t_s_ns(t_s);
        self.counters.rx_frames += 1;
        let rx_ns = self.frame_rx_ns(t_ns);
        self.log(LogRecord::CanRx(CanFrameRecord::new(
            k,
            rx_ns,
            f.id(),
            f.dlc(),
            f.data(),
        )));
        if f.id() == rmp_can::id::COMMAND {
            self.on_second_writer(k, t_ns, f);
            out.bus_fault.get_or_insert(BusFault::SecondWriter);
            return;
        }
        let p = self.assembler.push(f);
        if let Some(ev) = p.event {
            self.counters.assembly_events += 1;
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::Frame,
                "status assembly: frame rejected or set incomplete",
            )
            .with_detail(format_args!("{ev:?}"))
            .with_value(f64::from(f.id()));
            self.event(e);
        }
        if let Some(s) = p.status {
            self.counters.status_sets += 1;
            out.complete_sw = monotonic_now_ns();
            // The set's age counts from when its last frame reached the host (the kernel's
            // timestamp on a real bus), so a status loss is judged from the bus, not from the
            // cycle that happened to read the set.
            self.last_status_rx_s = Some(if self.clock.is_virtual() {
                t_s
            } else {
                rx_ns as f64 * 1e-9
            });
            out.status = Some(s);
            out.rx_ns = if self.clock.is_virtual() { t_ns } else { rx_ns };
        }
    }

    /// A 0x413 command read from the bus: no bus returns this process's own frames (SocketCAN
    /// does not loop them back to the sending socket, USB and the simulator never echo them), so
    /// another program is commanding the robot. Two commanders interleave on a balancing robot
    /// that follows whichever came last: a bus fault, so a safe stop (latched; a re-arm fails
    /// its handshake while the other writer goes on). The first frame is an event, every one
    /// counted (`second_writer_frames`).
    fn on_second_writer(&mut self, k: u64, t_ns: u64, f: &RawFrame) {
        self.counters.second_writer_frames += 1;
        if self.counters.second_writer_frames == 1 {
            let e = EventRecord::new(
                k,
                t_ns,
                EventLevel::Error,
                EventKind::SecondWriter,
                "a 0x413 command this process did not send: another program commands the robot",
            )
            .with_detail(format_args!("data {:02X?}", f.data()));
            self.event(e);
        }
    }

    /// Runs the controller with the time left in this cycle as its solver budget; the margin
    /// leaves room for the write and the log records. In virtual time the budget is infinite:
    /// no wall-clock limit, so a run does not depend on how busy the machine is.
    fn control_with_budget(
        &mut self,
        o: &rmp_control::Observation,
        deadline_ns: Nanos,
    ) -> Result<ControlOutput, ControlError> {
        let budget_s = if self.clock.is_virtual() {
            f64::INFINITY
        } else {
            const MARGIN_NS: Nanos = 1_000_000;
            let end_ns = deadline_ns.saturating_add(self.period_ns);
            let left_ns = end_ns
                .saturating_sub(self.clock.now_ns())
                .saturating_sub(MARGIN_NS);
            left_ns as f64 * 1e-9
        };
        self.control.controller_mut().set_time_budget(budget_s);
        self.control.control(o)
    }

    /// Logs what the controller reported about its last step (MPC fallback to LQR, phase
    /// change, singularity guard) on `/events`.
    fn log_controller_event(&mut self, k: u64, t_ns: u64) {
        let Some(ev) = self.control.controller_mut().take_event() else {
            return;
        };
        let e = match ev {
            ControllerEvent::MpcFallback {
                status,
                solve_time_s,
                ..
            } => EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::MpcFallback,
                "MPC did not solve; LQR command used",
            )
            .with_detail(format_args!("solver status {status}"))
            .with_value(solve_time_s),
            ControllerEvent::PhaseChange { phase, .. } => EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::ControllerPhase,
                "controller changed phase",
            )
            .with_detail(format_args!("{phase}")),
            ControllerEvent::SingularityGuard { .. } => EventRecord::new(
                k,
                t_ns,
                EventLevel::Warning,
                EventKind::SingularityGuard,
                "Oriolo compensator held at its minimum |ε|",
            ),
            ControllerEvent::GoalReached {
                distance_m,
                heading_error_rad,
                ..
            } => {
                self.commands.goal_done(t_ns as f64 * 1e-9);
                EventRecord::new(
                    k,
                    t_ns,
                    EventLevel::Info,
                    EventKind::GoalReached,
                    "goal pose reached within the tolerances: holding",
                )
                .with_value(distance_m)
                .with_value(heading_error_rad)
            }
            ControllerEvent::CommandTimeout { age_s, .. } => EventRecord::new(
                k,
                t_ns,
                EventLevel::Info,
                EventKind::CommandTimeout,
                "outside velocity command older than motor_timeout_s: ramping to zero",
            )
            .with_value(age_s),
        };
        self.event(e);
    }

    /// The controller's signals of this cycle as a record (sent after the command is
    /// written), and the tracking statistics from its reference.
    fn controller_signals(
        &mut self,
        k: u64,
        t_ns: u64,
        o: &rmp_control::Observation,
    ) -> SignalsRecord {
        let sig = self.control.controller().signals();
        let mut xr = None;
        let mut yr = None;
        for &(name, v) in sig {
            match name {
                "x_ref_m" | "x_d_m" => xr = Some(v),
                "y_ref_m" | "y_d_m" => yr = Some(v),
                _ => {}
            }
        }
        let record = SignalsRecord {
            cycle: k,
            t_ns,
            controller: self.control.controller().name(),
            signals: SignalList::from_pairs(sig),
        };
        if let (Some(xr), Some(yr)) = (xr, yr) {
            let e = (o.pose.x_m - xr).hypot(o.pose.y_m - yr);
            let m = &mut self.motion;
            m.n += 1;
            m.sum_sq += e * e;
            m.max = m.max.max(e);
            m.last = e;
            if o.time_s >= self.late_after_s {
                m.max_late = m.max_late.max(e);
                m.n_late += 1;
            }
        }
        record
    }
}

fn t_s_ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

fn safe_stop_text(r: &SafeStopReason) -> (&'static str, f64) {
    match r {
        SafeStopReason::StatusLost { age_s } => {
            ("no complete status set: safe stop (latched)", *age_s)
        }
        SafeStopReason::Bus(BusFault::ErrorFrame(c)) => (
            "CAN error frame / bus-off: safe stop (latched)",
            f64::from(*c),
        ),
        SafeStopReason::Bus(BusFault::Down) => ("bus down: safe stop (latched)", 0.0),
        SafeStopReason::Bus(BusFault::SecondWriter) => {
            ("second writer on the bus: safe stop (latched)", 0.0)
        }
        SafeStopReason::TxQueueFull { cycles } => (
            "transmit queue full for too long: safe stop (latched)",
            f64::from(*cycles),
        ),
        SafeStopReason::PitchLimit { pitch_rad } => (
            "pitch beyond the tractor-mode limit: safe stop (latched)",
            *pitch_rad,
        ),
        SafeStopReason::ControllerFault => ("controller fault: safe stop (latched)", 0.0),
        SafeStopReason::RobotFault { bits } => (
            "robot reports a 0x680 fault bit (e-stop, shutdown, battery, ...): safe stop (latched)",
            f64::from(u32::from(bits.word1) << 16 | u32::from(bits.word2)),
        ),
        SafeStopReason::ModeLost { status_word1, .. } => (
            "robot left the commanded operational mode: safe stop (latched)",
            f64::from(*status_word1),
        ),
        SafeStopReason::Fall { pitch_rad, .. } => (
            "tractor mode: fallen onto the support (tilted, not recovering): safe stop (latched)",
            *pitch_rad,
        ),
        SafeStopReason::Overruns { missed_cycles, .. } => (
            "too many missed deadlines (overruns): safe stop (latched)",
            f64::from(*missed_cycles),
        ),
    }
}

/// The supervisor's state as the records carry it.
fn record_state(s: State) -> rmp_log::SupervisorState {
    use rmp_log::SupervisorState as R;
    match s {
        State::Waiting => R::Waiting,
        State::Starting(_) => R::Starting,
        State::Running => R::Running,
        State::Degraded => R::Degraded,
        State::SafeStop(_) => R::SafeStop,
        State::Stopping => R::Stopping,
        State::Failed(_) => R::Failed,
        State::Finished => R::Finished,
    }
}
