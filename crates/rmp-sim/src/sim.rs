//! [`Simulator`]: the sans-IO virtual RMP. Frames in ([`Simulator::receive`]), time in
//! ([`Simulator::advance_to`]), frames out with their emission time ([`Simulator::poll_transmit`]),
//! ground truth beside them ([`Simulator::truth`]). No clock, no threads, no I/O: the same core
//! runs in lockstep inside the executor and behind a SocketCAN interface in `rmp sim --bus`.
//!
//! # Time
//! Time is integer nanoseconds from power-up. The plant and the firmware advance in fixed steps of
//! `physics_dt_s`; a status set is sampled and queued at every multiple of `status_period_s`
//! (the first at t = 0, on construction). A frame received by [`Simulator::receive`] acts from the
//! physics step that contains the present time (the plant lags the present by less than one
//! step when `advance_to` is given a time off the step grid). A fault scheduled at `T` takes
//! effect at the first step boundary at or after `T`, before that boundary's sample.
//!
//! # Order within one step `[t, t + dt)`
//! firmware step on the sample taken at `t` (watchdog, trips, ramps, control) → RK4 step of the
//! plant → faults due at `t + dt` (an impulse or a bias at `T` shows in the status set at `T`) →
//! sample the sensors at `t + dt` → if `t + dt` is a status instant, build, delay, freeze,
//! corrupt and queue the status set.
//!
//! # Determinism
//! Every random draw (sensor noise, corrupted payloads) comes from ChaCha8 streams fixed by the
//! seed, in a fixed order; nothing depends on wall time, hashing or allocation addresses. The
//! same config, seed and input frames at the same times give byte-identical output.

use std::collections::VecDeque;

use rmp_can::{
    CommandEcho, CommandFrame, CuStatus, ForeAftYawDisplacement, ModeBattery, MotorTorque,
    PitchRoll, Platform, Quantity, RawFrame, ResetIntegrators, RmpMessage, SetStart, StatusWord1,
    StatusWord2, WheelDisplacement, WheelVelocityYawRate,
};
use rmp_model::dynamics::index;
use rmp_model::{Dynamics, PlanarState, Pose, State};

use crate::balance::{Gain, LqrError, Mat6, dlqr};
use crate::config::{ConfigError, DesignPayload, SimConfig, Timing};
use crate::fault::{Corruption, Fault, FaultKind, HandMotionKind, NS_PER_S, Sensor};
use crate::firmware::{Firmware, FirmwareEvent, FirmwareSensors, OperationalMode, Power};
use crate::noise::NoiseSource;
use crate::plant::Plant;
use crate::sensors::{InjectedBias, Measurement, SensorModel};

/// A CAN bus condition the simulator reports beside its data frames (a SocketCAN error frame
/// on a real bus).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusCondition {
    /// The controller went bus-off: no frame moves until it restarts.
    BusOff,
    /// The controller restarted after a bus-off.
    Restarted,
}

/// What the simulator puts on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TxItem {
    /// A data frame.
    Frame(RawFrame),
    /// An error condition (an error frame, not a data frame).
    BusError(BusCondition),
}

/// One output item and the simulated time it leaves the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Transmit {
    /// Emission time, ns since power-up.
    pub at_ns: u64,
    /// The item.
    pub item: TxItem,
}

impl Transmit {
    /// Emission time, s.
    pub fn at_s(&self) -> f64 {
        self.at_ns as f64 / NS_PER_S as f64
    }

    /// The data frame, if this is one.
    pub fn frame(&self) -> Option<&RawFrame> {
        match &self.item {
            TxItem::Frame(f) => Some(f),
            TxItem::BusError(_) => None,
        }
    }
}

/// What [`Simulator::receive`] did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reception {
    /// A 0x413 command was applied (motion and configuration).
    Command,
    /// A 0x412 shutdown: motors cut.
    Shutdown,
    /// A frame the control unit does not act on (other ids, e.g. its own status frames looped
    /// back on a real bus).
    Ignored,
    /// Lost: the bus was off.
    LostBusOff,
}

/// A frame addressed to the control unit that it could not use.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReceiveError {
    /// A 0x413 with a DLC other than 8: ignored entirely (the watchdog is not fed).
    #[error("frame 0x413 ignored: {0}")]
    Malformed(rmp_can::Error),
    /// A 0x413 whose configuration slots are invalid: the motion slots were applied (and the
    /// watchdog fed), the configuration was rejected.
    #[error("frame 0x413: configuration rejected, motion applied: {0}")]
    ConfigRejected(rmp_can::Error),
}

/// Why [`Simulator::advance_to`] refused a time.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TimeError {
    /// Not finite or negative.
    #[error("time {0} s is not a finite, non-negative number")]
    Invalid(f64),
    /// Earlier than the simulator's present.
    #[error("time {requested_ns} ns is before the simulator's present {now_ns} ns")]
    Backwards {
        /// Present time, ns.
        now_ns: u64,
        /// Requested time, ns.
        requested_ns: u64,
    },
}

/// Why [`Simulator::new`] failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Something that happened inside the simulator, for logs and tests.
#[derive(Debug, Clone, PartialEq)]
pub enum SimEventKind {
    /// The firmware did something.
    Firmware(FirmwareEvent),
    /// A fault took effect.
    FaultStarted(Fault),
    /// A fault's interval ended.
    FaultEnded(Fault),
    /// A received frame was unusable.
    Rejected(ReceiveError),
}

/// A timestamped [`SimEventKind`].
#[derive(Debug, Clone, PartialEq)]
pub struct SimEvent {
    /// Simulated time, ns.
    pub at_ns: u64,
    /// What happened.
    pub kind: SimEventKind,
}

/// Counters of everything the simulator did (never reset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Frames handed to [`Simulator::receive`].
    pub frames_received: u64,
    /// 0x413 commands applied.
    pub commands: u64,
    /// 0x412 shutdowns.
    pub shutdowns: u64,
    /// Frames of other ids.
    pub ignored_frames: u64,
    /// 0x413 with a bad DLC.
    pub malformed_frames: u64,
    /// 0x413 with a rejected configuration.
    pub config_rejected: u64,
    /// Frames lost because the bus was off.
    pub lost_bus_off: u64,
    /// Status sets queued.
    pub status_sets_sent: u64,
    /// Status sets not sent (drop-status or bus-off).
    pub status_sets_dropped: u64,
    /// Data frames queued.
    pub frames_sent: u64,
    /// Events lost because nobody drained [`Simulator::poll_event`].
    pub events_overflowed: u64,
    /// Physics steps discarded as non-finite.
    pub plant_diverged: u64,
}

/// The true state of the simulated robot (for tests and logs; a real robot has none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Simulated time, ns.
    pub time_ns: u64,
    /// Floor pose of the axle midpoint (world frame).
    pub pose: Pose,
    /// Forward displacement along the path, m.
    pub forward_m: f64,
    /// Pitch, rad (forward positive).
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Forward velocity, m/s.
    pub velocity_m_s: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Absolute wheel angles `[φ_l, φ_r]`, rad (4.3).
    pub wheel_angle_rad: [f64; 2],
    /// Rim speeds `[left, right]`, m/s.
    pub wheel_velocity_m_s: [f64; 2],
    /// Wheel torques applied during the last step, N·m (at the wheel; the motor's is /24).
    pub wheel_torque_nm: [f64; 2],
    /// Whether the body rests on its support or on the floor.
    pub in_contact: bool,
    /// Whether the motors are powered.
    pub motors_on: bool,
    /// Operational mode.
    pub mode: OperationalMode,
    /// Firmware set-points: forward velocity (m/s), yaw rate (rad/s).
    pub setpoint: (f64, f64),
}

/// Everything a status set reports, in SI units before quantisation.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StatusReport {
    values: [f64; Sensor::ALL.len()],
    servo_frames: u16,
    mode_raw: u16,
    gain_schedule_raw: u16,
    ui_battery_v: f64,
    powerbase_v: f64,
    echo: (f64, f64),
    word1: StatusWord1,
    word2: StatusWord2,
}

#[derive(Debug, Clone)]
struct Scheduled {
    fault: Fault,
    started: bool,
    ended: bool,
    consumed: bool,
}

const EVENT_CAPACITY: usize = 4096;

/// A `hand:` fault in progress: the motion, its interval and the state it started from.
#[derive(Debug, Clone, Copy)]
struct HandActive {
    motion: HandMotionKind,
    amount: f64,
    start_ns: u64,
    duration_ns: u64,
    origin: PlanarState,
}

impl HandActive {
    /// The prescribed state at `t_ns` (clamped to the interval's end, where every velocity is
    /// zero).
    fn state_at(&self, t_ns: u64) -> PlanarState {
        let d = self.duration_ns.max(1) as f64;
        let s = ((t_ns.saturating_sub(self.start_ns)) as f64 / d).min(1.0);
        let done = s >= 1.0;
        let d_s = d * 1e-9;
        let pi = core::f64::consts::PI;
        let o = &self.origin;
        let mut z = o.state;
        for i in 3..6 {
            z[i] = 0.0;
        }
        let (mut x_m, mut y_m) = (o.x_m, o.y_m);
        match self.motion {
            HandMotionKind::Tilt => {
                let (sn, _) = (pi * s).sin_cos();
                z[index::ALPHA] =
                    o.state[index::ALPHA] + if done { 0.0 } else { self.amount * sn * sn };
                if !done {
                    z[index::ALPHA_DOT] = self.amount * pi / d_s * (2.0 * pi * s).sin();
                }
            }
            HandMotionKind::Roll | HandMotionKind::Turn => {
                let frac = if done {
                    1.0
                } else {
                    0.5 * (1.0 - (pi * s).cos())
                };
                let rate = if done {
                    0.0
                } else {
                    self.amount * pi / (2.0 * d_s) * (pi * s).sin()
                };
                if self.motion == HandMotionKind::Roll {
                    let dx = self.amount * frac;
                    z[index::X] = o.state[index::X] + dx;
                    z[index::X_DOT] = rate;
                    let (sn, cs) = o.state[index::THETA].sin_cos();
                    x_m += dx * cs;
                    y_m += dx * sn;
                } else {
                    z[index::THETA] = o.state[index::THETA] + self.amount * frac;
                    z[index::THETA_DOT] = rate;
                }
            }
        }
        PlanarState { state: z, x_m, y_m }
    }
}

/// The virtual RMP-100.
#[derive(Debug, Clone)]
pub struct Simulator {
    timing: Timing,
    platform: Platform,
    config: SimConfig,
    gear_ratio: f64,
    plant: Plant,
    firmware: Firmware,
    sensors: SensorModel,
    corruption_rng: NoiseSource,
    bias: InjectedBias,
    meas: Measurement,
    /// Integrator offsets: left, right, fore/aft (m), yaw (rad).
    offsets: [f64; 4],
    clock_ns: u64,
    phys_ns: u64,
    faults: Vec<Scheduled>,
    delay: VecDeque<StatusReport>,
    /// Sum of the applied wheel torques and the steps since the last status set
    /// (`torque_report = period-mean`).
    torque_sum_nm: [f64; 2],
    torque_steps: u32,
    frozen: [Option<f64>; Sensor::ALL.len()],
    /// The operator's hands, while a `hand:` fault lasts.
    hand: Option<HandActive>,
    tx: VecDeque<Transmit>,
    events: VecDeque<SimEvent>,
    stats: SimStats,
}

/// The robot's parameters with a point payload added to the pendulum body.
fn with_payload(p: &rmp_model::Parameters, payload: &DesignPayload) -> rmp_model::Parameters {
    let mut q = *p;
    if payload.mass_kg > 0.0 {
        let pe = &p.pendulum;
        let m = pe.mass_kg + payload.mass_kg;
        let l = (pe.mass_kg * pe.com_distance_m + payload.mass_kg * payload.height_m) / m;
        let dl_body = pe.com_distance_m - l;
        let dl_load = payload.height_m - l;
        q.pendulum.mass_kg = m;
        q.pendulum.com_distance_m = l;
        q.pendulum.inertia_y_kg_m2 = pe.inertia_y_kg_m2
            + pe.mass_kg * dl_body * dl_body
            + payload.mass_kg * dl_load * dl_load;
        q.pendulum.inertia_x_kg_m2 = pe.inertia_x_kg_m2
            + pe.mass_kg * dl_body * dl_body
            + payload.mass_kg * dl_load * dl_load;
    }
    q
}

/// The balance gains of every gain schedule for `config` at a firmware step of `dt_s`.
pub fn design_balance_gains(config: &SimConfig, dt_s: f64) -> Result<[Gain; 3], ConfigError> {
    let d = &config.balance;
    let q = Mat6::from_diagonal(&nalgebra::Vector6::from_column_slice(&d.q_diag));
    let r = nalgebra::Matrix2::from_diagonal(&nalgebra::Vector2::new(d.r_diag[0], d.r_diag[1]));
    let mut out = [Gain::zeros(); 3];
    for (i, (name, payload)) in [
        ("light", &d.light_payload),
        ("tall", &d.tall_payload),
        ("heavy", &d.heavy_payload),
    ]
    .into_iter()
    .enumerate()
    {
        let params = with_payload(&config.robot, payload);
        let dynamics = Dynamics::new(params)?.with_input_map(config.input_map);
        let lin = dynamics
            .linearize_upright()
            .discretize_zoh(dt_s)
            .map_err(|_| ConfigError::Balance {
                schedule: name,
                error: LqrError::NonFinite,
            })?;
        out[i] = dlqr(&lin.ad, &lin.bd, &q, &r).map_err(|error| ConfigError::Balance {
            schedule: name,
            error,
        })?;
    }
    Ok(out)
}

fn wrap_counts(value: f64, counts_per_unit: f64) -> i32 {
    let c = value * counts_per_unit;
    if c.is_finite() {
        // Round to nearest (ties away from zero), then wrap like the CU's 32-bit counter.
        (c.round() as i64) as i32
    } else {
        0
    }
}

impl Simulator {
    /// A simulator for `config`; `seed` fixes every random stream (sensor noise, corrupted
    /// payloads). Emits the first status set at t = 0.
    pub fn new(config: SimConfig, seed: u64) -> Result<Self, SimError> {
        let timing = config.validate()?;
        let plan = config.fault_plan()?;
        let platform = config.platform.build().map_err(ConfigError::Platform)?;
        let dt_s = timing.dt_ns as f64 * 1e-9;
        let gains = design_balance_gains(&config, dt_s)?;
        let dynamics = Dynamics::new(config.robot)
            .map_err(ConfigError::Parameters)?
            .with_input_map(config.input_map);
        let init = &config.initial;
        let mut state = State::zeros();
        state[index::THETA] = init.heading_rad;
        state[index::ALPHA] = init.pitch_rad;
        state[index::X_DOT] = init.velocity_m_s;
        state[index::THETA_DOT] = init.yaw_rate_rad_s;
        state[index::ALPHA_DOT] = init.pitch_rate_rad_s;
        let planar = PlanarState {
            state,
            x_m: init.x_m,
            y_m: init.y_m,
        };
        let plant = Plant::new(dynamics, &config.support, planar);
        let limits = config.robot.limits;
        let firmware = Firmware::new(
            config.firmware.clone(),
            config.robot.half_track_m,
            limits.peak_wheel_torque_nm(),
            gains,
        )
        .with_balance_acceleration(rmp_model::envelope::steady_acceleration_m_s2(
            &config.robot,
            config.firmware.ramp_lean_rad,
        ));
        let sensors = SensorModel::new(config.noise.clone(), seed);
        let bias = InjectedBias::default();
        let meas = Measurement::default();
        let mut faults: Vec<Scheduled> = plan
            .faults
            .into_iter()
            .map(|fault| Scheduled {
                fault,
                started: false,
                ended: false,
                consumed: false,
            })
            .collect();
        // Stable sort: same-time faults keep their written order.
        faults.sort_by_key(|s| s.fault.start_ns);
        let mut sim = Self {
            timing,
            platform,
            gear_ratio: limits.gear_ratio,
            plant,
            firmware,
            sensors,
            corruption_rng: NoiseSource::new(seed ^ 0x9E37_79B9_7F4A_7C15),
            bias,
            meas,
            offsets: [0.0; 4],
            clock_ns: 0,
            phys_ns: 0,
            faults,
            delay: VecDeque::new(),
            torque_sum_nm: [0.0; 2],
            torque_steps: 0,
            frozen: [None; Sensor::ALL.len()],
            hand: None,
            tx: VecDeque::new(),
            events: VecDeque::new(),
            stats: SimStats::default(),
            config,
        };
        sim.process_faults(0);
        sim.meas = sim.sensors.sample(&sim.plant.signals(), &sim.bias);
        sim.firmware.power_up(&Self::firmware_view(&sim.meas));
        // Offsets start at the initial displacements so the integrators read zero at power-up.
        sim.offsets = [
            sim.meas.wheel_displacement_m[0],
            sim.meas.wheel_displacement_m[1],
            sim.meas.fore_aft_m,
            sim.meas.yaw_rad,
        ];
        sim.emit_status(0);
        Ok(sim)
    }

    /// The default RMP-100 ([`SimConfig::default`]) with `seed`.
    ///
    /// # Panics
    /// Never in practice: the default configuration is valid (checked by the crate's tests);
    /// use [`Simulator::new`] for configurations that come from input.
    pub fn rmp100(seed: u64) -> Self {
        match Self::new(SimConfig::default(), seed) {
            Ok(s) => s,
            // The default configuration is validated by the crate's tests.
            Err(e) => panic!("default simulator configuration is invalid: {e}"),
        }
    }

    fn firmware_view(m: &Measurement) -> FirmwareSensors {
        FirmwareSensors {
            pitch_rad: m.pitch_rad,
            pitch_rate_rad_s: m.pitch_rate_rad_s,
            roll_rad: m.roll_rad,
            yaw_rate_rad_s: m.yaw_rate_rad_s,
            wheel_velocity_m_s: m.wheel_velocity_m_s,
            fore_aft_m: m.fore_aft_m,
            yaw_rad: m.yaw_rad,
        }
    }

    /// The scale table the frames are encoded with.
    pub fn platform(&self) -> &Platform {
        &self.platform
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Present simulated time, ns.
    pub fn now_ns(&self) -> u64 {
        self.clock_ns
    }

    /// Present simulated time, s.
    pub fn now_s(&self) -> f64 {
        self.clock_ns as f64 / NS_PER_S as f64
    }

    /// Counters.
    pub fn stats(&self) -> SimStats {
        let mut s = self.stats;
        s.plant_diverged = self.plant.diverged_steps();
        s
    }

    /// The firmware state (mode, power, scales, set-points).
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }

    /// The plant's full state (dynamic state and floor position).
    pub fn plant_state(&self) -> &PlanarState {
        self.plant.state()
    }

    /// The true state of the robot.
    pub fn truth(&self) -> GroundTruth {
        let z = &self.plant.state().state;
        GroundTruth {
            time_ns: self.phys_ns,
            pose: self.plant.pose(),
            forward_m: z[index::X],
            pitch_rad: z[index::ALPHA],
            pitch_rate_rad_s: z[index::ALPHA_DOT],
            velocity_m_s: z[index::X_DOT],
            yaw_rate_rad_s: z[index::THETA_DOT],
            wheel_angle_rad: self.plant.wheel_angle_rad(),
            wheel_velocity_m_s: self.plant.wheel_velocity_m_s(),
            wheel_torque_nm: self.firmware.torque_nm(),
            in_contact: self.plant.in_contact(),
            motors_on: self.firmware.power() == Power::On,
            mode: self.firmware.mode(),
            setpoint: self.firmware.setpoints(),
        }
    }

    /// The UI's motor button: powers the motors (tractor mode) after a shutdown, trip or e-stop.
    pub fn enable_motors(&mut self) {
        self.firmware.enable_motors();
        self.drain_firmware_events(self.clock_ns);
    }

    /// Schedules one more fault (times are absolute, ns since power-up).
    pub fn inject(&mut self, fault: Fault) {
        let pos = self
            .faults
            .iter()
            .position(|s| s.fault.start_ns > fault.start_ns)
            .unwrap_or(self.faults.len());
        self.faults.insert(
            pos,
            Scheduled {
                fault,
                started: false,
                ended: false,
                consumed: false,
            },
        );
    }

    /// Schedules every fault of a plan (e.g. the parsed `--fault` argument).
    pub fn inject_plan(&mut self, plan: crate::fault::FaultPlan) {
        for f in plan.faults {
            self.inject(f);
        }
    }

    /// A frame from the bus, acting at the present time.
    pub fn receive(&mut self, frame: &RawFrame) -> Result<Reception, ReceiveError> {
        self.stats.frames_received += 1;
        if self.bus_off_at(self.clock_ns) {
            self.stats.lost_bus_off += 1;
            return Ok(Reception::LostBusOff);
        }
        match frame.id() {
            rmp_can::Shutdown::ID => {
                self.stats.shutdowns += 1;
                self.firmware.on_shutdown();
                self.drain_firmware_events(self.clock_ns);
                Ok(Reception::Shutdown)
            }
            CommandFrame::ID => {
                if frame.dlc() != 8 {
                    self.stats.malformed_frames += 1;
                    let e = ReceiveError::Malformed(rmp_can::Error::WrongDlc {
                        id: frame.id(),
                        dlc: frame.dlc(),
                    });
                    self.push_event(self.clock_ns, SimEventKind::Rejected(e));
                    return Err(e);
                }
                let p = frame.payload();
                let v_counts = i16::from_be_bytes([p[0], p[1]]);
                let w_counts = i16::from_be_bytes([p[2], p[3]]);
                let vlim = self.platform.velocity_command_limit_counts;
                let wlim = self.platform.turn_command_limit_counts;
                let v = self.platform.to_si(
                    Quantity::VelocityCommand,
                    i64::from(v_counts.clamp(-vlim, vlim)),
                );
                let w = self.platform.to_si(
                    Quantity::TurnCommand,
                    i64::from(w_counts.clamp(-wlim, wlim)),
                );
                self.stats.commands += 1;
                self.firmware.on_motion(v, w);
                let result = match CommandFrame::decode(frame) {
                    Ok(cmd) => {
                        if let Some(mask) = self.firmware.on_config(cmd.config) {
                            self.reset_integrators(mask);
                        }
                        Ok(Reception::Command)
                    }
                    Err(e) => {
                        self.stats.config_rejected += 1;
                        let e = ReceiveError::ConfigRejected(e);
                        self.push_event(self.clock_ns, SimEventKind::Rejected(e));
                        Err(e)
                    }
                };
                self.drain_firmware_events(self.clock_ns);
                result
            }
            _ => {
                self.stats.ignored_frames += 1;
                Ok(Reception::Ignored)
            }
        }
    }

    fn reset_integrators(&mut self, mask: ResetIntegrators) {
        let m = &self.meas;
        if mask.contains(ResetIntegrators::LEFT_WHEEL) {
            self.offsets[0] = m.wheel_displacement_m[0];
        }
        if mask.contains(ResetIntegrators::RIGHT_WHEEL) {
            self.offsets[1] = m.wheel_displacement_m[1];
        }
        if mask.contains(ResetIntegrators::FORE_AFT) {
            self.offsets[2] = m.fore_aft_m;
        }
        if mask.contains(ResetIntegrators::YAW) {
            self.offsets[3] = m.yaw_rad;
        }
    }

    /// Advances simulated time to `t_s` seconds since power-up (rounded to the nearest ns).
    pub fn advance_to(&mut self, t_s: f64) -> Result<(), TimeError> {
        if !(0.0..1.8e10).contains(&t_s) {
            return Err(TimeError::Invalid(t_s));
        }
        self.advance_to_ns((t_s * NS_PER_S as f64).round() as u64)
    }

    /// Advances simulated time to `t_ns` nanoseconds since power-up: runs every physics step
    /// that ends at or before `t_ns` and queues the status sets due.
    pub fn advance_to_ns(&mut self, t_ns: u64) -> Result<(), TimeError> {
        if t_ns < self.clock_ns {
            return Err(TimeError::Backwards {
                now_ns: self.clock_ns,
                requested_ns: t_ns,
            });
        }
        self.clock_ns = t_ns;
        let dt = self.timing.dt_ns;
        while self.phys_ns + dt <= t_ns {
            self.step();
        }
        Ok(())
    }

    /// Advances by `dt_s` seconds.
    pub fn advance_by(&mut self, dt_s: f64) -> Result<(), TimeError> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(TimeError::Invalid(dt_s));
        }
        self.advance_to_ns(self.clock_ns + (dt_s * NS_PER_S as f64).round() as u64)
    }

    /// The next output item due at or before the present time, oldest first.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        match self.tx.front() {
            Some(t) if t.at_ns <= self.clock_ns => self.tx.pop_front(),
            _ => None,
        }
    }

    /// The emission time of the next queued item (due or not), ns: when a real-time driver should
    /// wake up to send it.
    pub fn next_transmit_ns(&self) -> Option<u64> {
        self.tx.front().map(|t| t.at_ns)
    }

    /// When the next status set falls due (the next multiple of the status period after the
    /// present), ns: a real-time driver with nothing queued sleeps until then, not for a
    /// fixed tick (`rmp sim` slept ≤ 1 ms and sent its sets up to 1.1 ms late, a sawtooth
    /// against its own clock that a host's phase lock chased).
    pub fn next_status_ns(&self) -> u64 {
        let p = self.timing.period_ns.max(1);
        (self.clock_ns / p + 1) * p
    }

    /// The next event (firmware actions, faults, rejected frames), oldest first.
    pub fn poll_event(&mut self) -> Option<SimEvent> {
        self.events.pop_front()
    }

    fn push_event(&mut self, at_ns: u64, kind: SimEventKind) {
        if self.events.len() >= EVENT_CAPACITY {
            self.events.pop_front();
            self.stats.events_overflowed += 1;
        }
        self.events.push_back(SimEvent { at_ns, kind });
    }

    fn drain_firmware_events(&mut self, at_ns: u64) {
        if !self.firmware.has_events() {
            return;
        }
        let evs: Vec<FirmwareEvent> = self.firmware.drain_events().collect();
        for e in evs {
            self.push_event(at_ns, SimEventKind::Firmware(e));
        }
    }

    fn bus_off_at(&self, t: u64) -> bool {
        self.faults.iter().any(|s| {
            s.started
                && matches!(s.fault.kind, FaultKind::BusOff)
                && s.fault.duration_ns.is_some()
                && s.fault.active_at(t)
        })
    }

    fn active(&self, t: u64, pred: impl Fn(&FaultKind) -> bool) -> bool {
        self.faults
            .iter()
            .any(|s| s.started && !s.ended && pred(&s.fault.kind) && s.fault.active_at(t))
    }

    /// Queues an item behind every item due no later than it (frames of a set spread by
    /// `frame_spacing_s` may still be waiting).
    fn queue_in_time_order(&mut self, item: Transmit) {
        let pos = self
            .tx
            .iter()
            .position(|q| q.at_ns > item.at_ns)
            .unwrap_or(self.tx.len());
        self.tx.insert(pos, item);
    }

    fn process_faults(&mut self, t: u64) {
        for i in 0..self.faults.len() {
            let f = self.faults[i].fault;
            if !self.faults[i].started && t >= f.start_ns {
                self.faults[i].started = true;
                self.push_event(t, SimEventKind::FaultStarted(f));
                match f.kind {
                    FaultKind::Impulse { impulse_n_s } => {
                        self.plant.apply_impulse(impulse_n_s);
                        self.faults[i].ended = true;
                    }
                    FaultKind::EStop => {
                        self.firmware.on_estop();
                        self.faults[i].ended = true;
                    }
                    FaultKind::Bias { sensor, offset } => self.bias.add(sensor, offset),
                    FaultKind::BusOff => {
                        self.queue_in_time_order(Transmit {
                            at_ns: t,
                            item: TxItem::BusError(BusCondition::BusOff),
                        });
                        if f.duration_ns.is_none() {
                            self.faults[i].ended = true;
                        }
                    }
                    FaultKind::Hand { motion, amount } => {
                        self.hand = Some(HandActive {
                            motion,
                            amount,
                            start_ns: t,
                            duration_ns: f.duration_ns.unwrap_or(0),
                            origin: *self.plant.state(),
                        });
                        self.apply_hand(t);
                    }
                    FaultKind::DropStatus
                    | FaultKind::Freeze(_)
                    | FaultKind::Corrupt(_)
                    | FaultKind::WatchdogStop => {}
                }
            }
            let s = &self.faults[i];
            if s.started && !s.ended && f.end_ns().is_some_and(|e| t >= e) {
                self.faults[i].ended = true;
                self.push_event(t, SimEventKind::FaultEnded(f));
                match f.kind {
                    FaultKind::Bias { sensor, offset } => self.bias.add(sensor, -offset),
                    FaultKind::BusOff => self.queue_in_time_order(Transmit {
                        at_ns: t,
                        item: TxItem::BusError(BusCondition::Restarted),
                    }),
                    FaultKind::Freeze(sensor) => self.frozen[sensor.index()] = None,
                    _ => {}
                }
            }
        }
        self.drain_firmware_events(t);
    }

    fn step(&mut self) {
        let t = self.phys_ns;
        let dt = self.timing.dt_ns;
        let watchdog_stopped =
            !self.faults.is_empty() && self.active(t, |k| matches!(k, FaultKind::WatchdogStop));
        let view = Self::firmware_view(&self.meas);
        let torque = self.firmware.step(&view, dt, watchdog_stopped);
        self.torque_sum_nm[0] += torque[0];
        self.torque_sum_nm[1] += torque[1];
        self.torque_steps += 1;
        self.drain_firmware_events(t);
        self.plant.step(torque, dt as f64 * 1e-9);
        self.phys_ns = t + dt;
        if self.hand.is_some() {
            self.apply_hand(self.phys_ns);
        }
        if !self.faults.is_empty() {
            self.process_faults(self.phys_ns);
        }
        self.meas = self.sensors.sample(&self.plant.signals(), &self.bias);
        if self.phys_ns.is_multiple_of(self.timing.period_ns) {
            self.emit_status(self.phys_ns);
        }
    }

    /// Puts the plant where the operator's hands hold it at `t`; releases it (at rest) at the
    /// end of the motion.
    fn apply_hand(&mut self, t: u64) {
        let Some(h) = self.hand else {
            return;
        };
        self.plant.set_state(h.state_at(t));
        if t >= h.start_ns.saturating_add(h.duration_ns) {
            self.hand = None;
        }
    }

    fn build_report(&self, t: u64) -> StatusReport {
        let m = &self.meas;
        let fw = &self.firmware;
        let torque = match self.config.torque_report {
            crate::config::TorqueReport::PeriodMean if self.torque_steps > 0 => {
                let n = f64::from(self.torque_steps);
                [self.torque_sum_nm[0] / n, self.torque_sum_nm[1] / n]
            }
            _ => fw.torque_nm(),
        };
        let mut values = [0.0; Sensor::ALL.len()];
        values[Sensor::Pitch.index()] = m.pitch_rad;
        values[Sensor::PitchRate.index()] = m.pitch_rate_rad_s;
        values[Sensor::Roll.index()] = m.roll_rad;
        values[Sensor::RollRate.index()] = m.roll_rate_rad_s;
        values[Sensor::YawRate.index()] = m.yaw_rate_rad_s;
        values[Sensor::LeftWheelVelocity.index()] = m.wheel_velocity_m_s[0];
        values[Sensor::RightWheelVelocity.index()] = m.wheel_velocity_m_s[1];
        values[Sensor::LeftWheelPosition.index()] = m.wheel_displacement_m[0] - self.offsets[0];
        values[Sensor::RightWheelPosition.index()] = m.wheel_displacement_m[1] - self.offsets[1];
        values[Sensor::ForeAftPosition.index()] = m.fore_aft_m - self.offsets[2];
        values[Sensor::YawPosition.index()] = m.yaw_rad - self.offsets[3];
        values[Sensor::LeftTorque.index()] = torque[0] / self.gear_ratio;
        values[Sensor::RightTorque.index()] = torque[1] / self.gear_ratio;
        let max_wheel = m.wheel_velocity_m_s[0]
            .abs()
            .max(m.wheel_velocity_m_s[1].abs());
        let (mut word1, mut word2) = fw.status_words(max_wheel);
        let b = &self.config.battery;
        if b.powerbase_v < b.low_v {
            word1 |= StatusWord1::LOW_BATTERY_HAZARD;
            word2 |= StatusWord2::LOW_BUS_VOLTAGE_A | StatusWord2::LOW_BUS_VOLTAGE_B;
        }
        if b.powerbase_v < b.empty_v {
            word1 |= StatusWord1::EMPTY_BATTERY_HAZARD;
            word2 |= StatusWord2::BATTERY_EMPTY_A | StatusWord2::BATTERY_EMPTY_B;
        }
        StatusReport {
            values,
            servo_frames: (t / self.timing.period_ns) as u16,
            mode_raw: fw.reported_mode().value(),
            gain_schedule_raw: fw.gain_schedule().value(),
            ui_battery_v: b.ui_v,
            powerbase_v: b.powerbase_v,
            echo: fw.command_in_effect(),
            word1,
            word2,
        }
    }

    fn encode(&self, r: &StatusReport) -> [RawFrame; 9] {
        let p = &self.platform;
        let v = |s: Sensor| r.values[s.index()];
        let c16 = |q: Quantity, x: f64| p.to_counts_i16(q, x).counts;
        let c32 = |q: Quantity, x: f64| wrap_counts(x, p.counts_per_unit(q));
        [
            SetStart {
                raw: [self.config.build_id, 0, 0, 0],
            }
            .to_raw(),
            PitchRoll {
                pitch_counts: c16(Quantity::Pitch, v(Sensor::Pitch)),
                pitch_rate_counts: c16(Quantity::PitchRate, v(Sensor::PitchRate)),
                roll_counts: c16(Quantity::Roll, v(Sensor::Roll)),
                roll_rate_counts: c16(Quantity::RollRate, v(Sensor::RollRate)),
            }
            .to_raw(),
            WheelVelocityYawRate {
                left_wheel_velocity_counts: c16(
                    Quantity::LeftWheelVelocity,
                    v(Sensor::LeftWheelVelocity),
                ),
                right_wheel_velocity_counts: c16(
                    Quantity::RightWheelVelocity,
                    v(Sensor::RightWheelVelocity),
                ),
                yaw_rate_counts: c16(Quantity::YawRate, v(Sensor::YawRate)),
                servo_frames: r.servo_frames,
            }
            .to_raw(),
            WheelDisplacement {
                left_wheel_counts: c32(
                    Quantity::LeftWheelDisplacement,
                    v(Sensor::LeftWheelPosition),
                ),
                right_wheel_counts: c32(
                    Quantity::RightWheelDisplacement,
                    v(Sensor::RightWheelPosition),
                ),
            }
            .to_raw(),
            ForeAftYawDisplacement {
                fore_aft_counts: c32(Quantity::Displacement, v(Sensor::ForeAftPosition)),
                yaw_counts: c32(Quantity::YawDisplacement, v(Sensor::YawPosition)),
            }
            .to_raw(),
            MotorTorque {
                left_motor_torque_counts: c16(Quantity::MotorTorque, v(Sensor::LeftTorque)),
                right_motor_torque_counts: c16(Quantity::MotorTorque, v(Sensor::RightTorque)),
                unused: [0, 0],
            }
            .to_raw(),
            ModeBattery {
                operational_mode_raw: r.mode_raw,
                gain_schedule_raw: r.gain_schedule_raw,
                ui_battery_counts: p.ui_battery_counts(r.ui_battery_v).counts,
                powerbase_battery_counts: p.powerbase_battery_counts(r.powerbase_v).counts,
            }
            .to_raw(),
            CommandEcho {
                velocity_command_counts: c16(Quantity::VelocityCommand, r.echo.0),
                turn_command_counts: c16(Quantity::TurnEcho, r.echo.1),
                unused: [0, 0],
            }
            .to_raw(),
            CuStatus {
                controller_mode_raw: r.mode_raw,
                status_word1: r.word1,
                status_word2: r.word2,
                raw3: 0,
            }
            .to_raw(),
        ]
    }

    fn emit_status(&mut self, t: u64) {
        let report = self.build_report(t);
        self.torque_sum_nm = [0.0; 2];
        self.torque_steps = 0;
        let keep = self.config.sensor_delay_cycles as usize + 1;
        self.delay.push_back(report);
        while self.delay.len() > keep {
            self.delay.pop_front();
        }
        let mut out = match self.delay.front() {
            Some(r) => *r,
            None => report,
        };
        // The servo frame counter is the CU's own set counter: never delayed.
        out.servo_frames = report.servo_frames;
        // Freezes: capture at the first set after the start, then hold.
        for s in &self.faults {
            if let FaultKind::Freeze(sensor) = s.fault.kind
                && s.started
                && !s.ended
                && s.fault.active_at(t)
            {
                let slot = &mut self.frozen[sensor.index()];
                let held = *slot.get_or_insert(out.values[sensor.index()]);
                out.values[sensor.index()] = held;
            }
        }
        let dropped = self.bus_off_at(t) || self.active(t, |k| matches!(k, FaultKind::DropStatus));
        if dropped {
            self.stats.status_sets_dropped += 1;
            return;
        }
        let mut frames = self.encode(&out);
        let mut extra: Option<u16> = None;
        for i in 0..self.faults.len() {
            let s = &self.faults[i];
            let FaultKind::Corrupt(c) = s.fault.kind else {
                continue;
            };
            let applies = s.started
                && !s.ended
                && if s.fault.duration_ns.is_some() {
                    s.fault.active_at(t)
                } else {
                    !s.consumed
                };
            if !applies {
                continue;
            }
            self.faults[i].consumed = true;
            match c {
                Corruption::Dlc(dlc) => {
                    for f in &mut frames {
                        if let Ok(g) = RawFrame::with_dlc(f.id(), dlc, *f.payload()) {
                            *f = g;
                        }
                    }
                }
                Corruption::Payload => {
                    for f in &mut frames {
                        let mut bytes = [0u8; 8];
                        self.corruption_rng.bytes(&mut bytes);
                        if let Ok(g) = RawFrame::with_dlc(f.id(), 8, bytes) {
                            *f = g;
                        }
                    }
                }
                Corruption::UnknownId(id) => extra = Some(id),
            }
        }
        let spacing = self.timing.spacing_ns;
        let mut at = t;
        for f in frames {
            self.tx.push_back(Transmit {
                at_ns: at,
                item: TxItem::Frame(f),
            });
            at += spacing;
        }
        self.stats.frames_sent += 9;
        if let Some(id) = extra {
            let mut bytes = [0u8; 8];
            self.corruption_rng.bytes(&mut bytes);
            if let Ok(f) = RawFrame::with_dlc(id, 8, bytes) {
                self.tx.push_back(Transmit {
                    at_ns: at,
                    item: TxItem::Frame(f),
                });
                self.stats.frames_sent += 1;
            }
        }
        self.stats.status_sets_sent += 1;
    }
}
