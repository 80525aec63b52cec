//! The RMP control unit's behaviour as this simulator models it: command intake (limits, scale
//! factors, watchdog), configuration commands of thesis table 5.2, the operational modes, the
//! wheel servos (tractor) or the balance controller (balance), the safety trips, and the status
//! words of frame 0x680.
//!
//! Rules (each has a test at the CAN boundary in `tests/firmware.rs`):
//! - Velocity and turn commands are clamped to the platform's count limits (±1176, ±1024), then
//!   multiplied by the velocity / turn scale factors (config 10, 12; value/16).
//! - The set-points follow the scaled command at most at `max_acceleration_m_s2 ×
//!   acceleration scale` (config 11) and `max_yaw_acceleration_rad_s2 × acceleration scale`.
//! - Without a new 0x413 the last command is held 0.4 s, then the target becomes zero and the
//!   set-points ramp down at the unscaled acceleration limits (a stopped ramp must not keep a
//!   robot rolling).
//! - Per-wheel torque is saturated at `peak torque × current limit scale` (config 14,
//!   value/256).
//! - Config 13 selects the balance gain set (0 normal, 1 tall, 2 heavy); config 15 locks balance
//!   mode out (refuses to enter it; a balancing robot keeps balancing); config 16 = 1 tractor,
//!   2 balance (engages only with |pitch| ≤ 5° and no lockout, otherwise refused), 3 power down
//!   (motors off, like 0x412); config 50 resets the integrators of each set bit.
//! - 0x412 cuts motor power at once; so do |pitch| > 45°, |roll| > 60° (measured) and the e-stop.
//!   Power stays off (latched) until [`crate::Simulator::enable_motors`], the UI's motor button.
//! - In balance mode a position error beyond `position_error_limit_m` drops to tractor mode.
//! - In balance mode the balance controller's lean set-point saturates at `max_lean_rad` and
//!   the forward set-point ramp (and the watchdog's ramp to zero) at the steady acceleration of
//!   `ramp_lean_rad`: a real firmware limits its own lean and acceleration, so a command that
//!   needs more is followed more slowly instead of tipping the robot over.

use crate::balance::{BalanceController, BalanceInput, Gain};
use rmp_can::{
    BalanceLockout, ConfigCommand, GainSchedule, ModeRequest, ResetIntegrators, StatusWord1,
    StatusWord2,
};

/// What the firmware runs when its motors are powered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperationalMode {
    /// Wheel velocity servos only; nothing balances the body (it rests on its support).
    Tractor,
    /// The internal balance controller keeps the body upright while following the command.
    Balance,
}

/// Why the motors are off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PowerOffCause {
    /// Never enabled (configuration `motors_enabled = false`).
    NotEnabled,
    /// Frame 0x412 arrived.
    Shutdown,
    /// Configuration command 16 with value 3 (power down).
    PowerDown,
    /// Measured pitch beyond the trip angle.
    PitchTrip,
    /// Measured roll beyond the trip angle.
    RollTrip,
    /// The e-stop switch opened.
    EStop,
}

/// Motor power state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Power {
    /// Motors powered.
    On,
    /// Motors off (latched) and why.
    Off(PowerOffCause),
}

/// Why a balance-mode request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BalanceRefusal {
    /// Configuration command 15 locked balance mode out.
    LockedOut,
    /// The body was not within the engage angle of vertical.
    NotUpright,
    /// The motors are off.
    MotorsOff,
}

/// Something the firmware did, for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FirmwareEvent {
    /// The operational mode changed.
    ModeChanged(OperationalMode),
    /// A balance request was refused.
    BalanceRefused(BalanceRefusal),
    /// Motor power was cut.
    PowerOff(PowerOffCause),
    /// Motor power came on (UI button).
    PowerOn,
    /// The command watchdog expired: velocity and turn go to zero.
    WatchdogExpired,
    /// Commands resumed after the watchdog had expired.
    WatchdogRecovered,
    /// Balance dropped to tractor mode: position error too large (m).
    PositionErrorTrip(f64),
    /// Integrators reset (the mask).
    IntegratorsReset(ResetIntegrators),
}

/// The firmware's tunable behaviour (part of [`crate::SimConfig`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FirmwareConfig {
    /// Command hold time of the watchdog, s (thesis 5.3.3: 0.4).
    pub watchdog_timeout_s: f64,
    /// Balance mode engages only with |pitch| at most this, rad (thesis 4.1: ±5°).
    pub balance_engage_limit_rad: f64,
    /// Pitch trip angle, rad (RMP user guide via the drivers: 45°).
    pub pitch_trip_rad: f64,
    /// Roll trip angle, rad (60°).
    pub roll_trip_rad: f64,
    /// Full-scale forward acceleration limit of the set-point ramp, m/s² (a guess: 2.0).
    pub max_acceleration_m_s2: f64,
    /// Full-scale yaw acceleration limit of the set-point ramp, rad/s² (a guess: 6.0).
    pub max_yaw_acceleration_rad_s2: f64,
    /// Wheel servo proportional gain, N·m per m/s of rim speed error (tractor mode).
    pub servo_kp_nm_s_per_m: f64,
    /// Wheel servo integral gain, N·m per m of integrated rim speed error.
    pub servo_ki_nm_per_m: f64,
    /// Balance mode: the largest lean set-point the balance controller asks for, rad (an
    /// assumption: 0.2, ≈ 11.5°, inside the 0.26 rad of the simulated supports). A command
    /// that needs more is followed more slowly (see `balance.rs`).
    pub max_lean_rad: f64,
    /// Balance mode: the set-point ramps accelerate at most at the steady acceleration of this
    /// lean, rad (an assumption: 0.15, so the transient lean of a ramp stays within
    /// `max_lean_rad`; 0.59 m/s² for the RMP-100). Also caps the watchdog's ramp to zero.
    pub ramp_lean_rad: f64,
    /// Balance mode drops to tractor when |x − x_ref| exceeds this, m (a guess: 1.0).
    pub position_error_limit_m: f64,
    /// The balance feedback clips the position error at this, m.
    pub position_error_clip_m: f64,
    /// The balance feedback clips the heading error at this, rad.
    pub heading_error_clip_rad: f64,
    /// Rate at which the balance controller forgets position and heading error, 1/s (0 = hold
    /// position exactly; see [`BalanceController::new`]).
    pub position_leak_per_s: f64,
    /// Wheel speed above which status word 2 reports "maximum velocity exceeded", m/s
    /// (table 4.1: 10 km/h).
    pub max_speed_m_s: f64,
    /// Power-up operational mode (the thesis: tractor is the default when motors are enabled).
    pub initial_mode: OperationalMode,
    /// Whether the motors are on at start (as if the UI's start and motor buttons were pressed).
    pub motors_enabled: bool,
    /// Power-up velocity scale (0..=1).
    pub initial_velocity_scale: f64,
    /// Power-up acceleration scale (0..=1).
    pub initial_acceleration_scale: f64,
    /// Power-up turn scale (0..=1).
    pub initial_turn_scale: f64,
    /// Power-up current limit scale (0..=1).
    pub initial_current_limit_scale: f64,
    /// Power-up gain schedule.
    pub initial_gain_schedule: GainSchedule,
    /// Power-up balance lockout.
    pub initial_balance_lockout: bool,
}

impl Default for FirmwareConfig {
    fn default() -> Self {
        Self {
            watchdog_timeout_s: 0.4,
            balance_engage_limit_rad: 5f64.to_radians(),
            pitch_trip_rad: 45f64.to_radians(),
            roll_trip_rad: 60f64.to_radians(),
            max_acceleration_m_s2: 2.0,
            max_yaw_acceleration_rad_s2: 6.0,
            servo_kp_nm_s_per_m: 400.0,
            servo_ki_nm_per_m: 1600.0,
            max_lean_rad: 0.2,
            ramp_lean_rad: 0.15,
            position_error_limit_m: 1.0,
            position_error_clip_m: 0.3,
            heading_error_clip_rad: 0.5,
            position_leak_per_s: 1.0,
            max_speed_m_s: 10.0 / 3.6,
            initial_mode: OperationalMode::Tractor,
            motors_enabled: true,
            initial_velocity_scale: 1.0,
            initial_acceleration_scale: 1.0,
            initial_turn_scale: 1.0,
            initial_current_limit_scale: 1.0,
            initial_gain_schedule: GainSchedule::Light,
            initial_balance_lockout: false,
        }
    }
}

/// What the firmware senses (its own sensors, noise and bias included), SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FirmwareSensors {
    /// Pitch, rad (forward positive).
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Roll, rad.
    pub roll_rad: f64,
    /// Yaw rate, rad/s (counter-clockwise positive).
    pub yaw_rate_rad_s: f64,
    /// Left and right wheel rim speed, m/s.
    pub wheel_velocity_m_s: [f64; 2],
    /// Fore/aft displacement (not resettable), m.
    pub fore_aft_m: f64,
    /// Heading (not resettable), rad.
    pub yaw_rad: f64,
}

/// The firmware state machine.
#[derive(Debug, Clone)]
pub struct Firmware {
    cfg: FirmwareConfig,
    half_track_m: f64,
    peak_torque_nm: f64,
    gains: [Gain; 3],
    power: Power,
    mode: OperationalMode,
    balance_lockout: bool,
    gain_schedule: GainSchedule,
    velocity_scale: f64,
    acceleration_scale: f64,
    turn_scale: f64,
    current_limit_scale: f64,
    watchdog: crate::watchdog::CommandWatchdog,
    watchdog_was_expired: bool,
    command_m_s: f64,
    command_rad_s: f64,
    velocity_sp_m_s: f64,
    yaw_rate_sp_rad_s: f64,
    servos: [crate::servo::WheelServo; 2],
    balance: BalanceController,
    position_error_latched: bool,
    balance_accel_m_s2: f64,
    last_torque_nm: [f64; 2],
    last_sensors: FirmwareSensors,
    events: Vec<FirmwareEvent>,
}

impl Firmware {
    /// A firmware with the given behaviour, robot half track (m), peak wheel torque (N·m) and
    /// balance gains per gain schedule.
    pub fn new(
        cfg: FirmwareConfig,
        half_track_m: f64,
        peak_torque_nm: f64,
        gains: [Gain; 3],
    ) -> Self {
        let timeout_ns = (cfg.watchdog_timeout_s * 1e9).round() as u64;
        let power = if cfg.motors_enabled {
            Power::On
        } else {
            Power::Off(PowerOffCause::NotEnabled)
        };
        Self {
            half_track_m,
            peak_torque_nm,
            gains,
            power,
            mode: cfg.initial_mode,
            balance_lockout: cfg.initial_balance_lockout,
            gain_schedule: cfg.initial_gain_schedule,
            velocity_scale: cfg.initial_velocity_scale,
            acceleration_scale: cfg.initial_acceleration_scale,
            turn_scale: cfg.initial_turn_scale,
            current_limit_scale: cfg.initial_current_limit_scale,
            watchdog: crate::watchdog::CommandWatchdog::new(timeout_ns),
            watchdog_was_expired: true,
            command_m_s: 0.0,
            command_rad_s: 0.0,
            velocity_sp_m_s: 0.0,
            yaw_rate_sp_rad_s: 0.0,
            servos: [
                crate::servo::WheelServo::new(cfg.servo_kp_nm_s_per_m, cfg.servo_ki_nm_per_m),
                crate::servo::WheelServo::new(cfg.servo_kp_nm_s_per_m, cfg.servo_ki_nm_per_m),
            ],
            balance: BalanceController::new(
                cfg.position_error_clip_m,
                cfg.heading_error_clip_rad,
                cfg.position_leak_per_s,
            )
            .with_max_lean(cfg.max_lean_rad),
            position_error_latched: false,
            balance_accel_m_s2: f64::INFINITY,
            last_torque_nm: [0.0; 2],
            last_sensors: FirmwareSensors::default(),
            events: Vec::new(),
            cfg,
        }
    }

    /// The same firmware with its balance-mode set-point ramps capped at `accel_m_s2`, the
    /// steady acceleration of `ramp_lean_rad` for the robot (the simulator computes it with
    /// rmp-model's `envelope`; infinite: no cap).
    pub fn with_balance_acceleration(mut self, accel_m_s2: f64) -> Self {
        self.balance_accel_m_s2 = accel_m_s2;
        self
    }

    /// A 0x413 motion command arrived: its SI values after the platform's count limits.
    pub fn on_motion(&mut self, velocity_m_s: f64, turn_rad_s: f64) {
        self.command_m_s = velocity_m_s;
        self.command_rad_s = turn_rad_s;
        self.watchdog.feed();
        if self.watchdog_was_expired {
            self.watchdog_was_expired = false;
            self.events.push(FirmwareEvent::WatchdogRecovered);
        }
    }

    /// A configuration request of a 0x413 arrived. Returns the integrator mask to reset, if any
    /// (the integrators live with the sensors).
    pub fn on_config(&mut self, req: ConfigCommand) -> Option<ResetIntegrators> {
        match req {
            ConfigCommand::None => {}
            ConfigCommand::MaxVelocityScale(s) => self.velocity_scale = s.fraction(),
            ConfigCommand::MaxAccelerationScale(s) => self.acceleration_scale = s.fraction(),
            ConfigCommand::MaxTurnRateScale(s) => self.turn_scale = s.fraction(),
            ConfigCommand::GainSchedule(g) => self.gain_schedule = g,
            ConfigCommand::CurrentLimitScale(s) => self.current_limit_scale = s.fraction(),
            ConfigCommand::BalanceLockout(l) => {
                self.balance_lockout = l == BalanceLockout::LockedOut;
            }
            ConfigCommand::OperationalMode(ModeRequest::Tractor) => {
                self.set_mode(OperationalMode::Tractor);
            }
            ConfigCommand::OperationalMode(ModeRequest::Balance) => self.request_balance(),
            ConfigCommand::OperationalMode(ModeRequest::PowerDown) => {
                self.power_off(PowerOffCause::PowerDown);
            }
            ConfigCommand::ResetIntegrators(mask) => {
                if !mask.is_empty() {
                    self.events.push(FirmwareEvent::IntegratorsReset(mask));
                    return Some(mask);
                }
            }
        }
        None
    }

    /// Frame 0x412: motors off at once.
    pub fn on_shutdown(&mut self) {
        self.power_off(PowerOffCause::Shutdown);
    }

    /// The e-stop switch opened.
    pub fn on_estop(&mut self) {
        self.power_off(PowerOffCause::EStop);
    }

    /// The UI's motor button: power on in tractor mode, trips cleared.
    pub fn enable_motors(&mut self) {
        if self.power != Power::On {
            self.power = Power::On;
            self.events.push(FirmwareEvent::PowerOn);
            self.reset_loops();
            if self.mode != OperationalMode::Tractor {
                self.mode = OperationalMode::Tractor;
                self.events
                    .push(FirmwareEvent::ModeChanged(OperationalMode::Tractor));
            }
        }
        self.position_error_latched = false;
    }

    fn power_off(&mut self, cause: PowerOffCause) {
        if self.power == Power::On {
            self.power = Power::Off(cause);
            self.events.push(FirmwareEvent::PowerOff(cause));
        } else if let Power::Off(PowerOffCause::NotEnabled) = self.power {
            self.power = Power::Off(cause);
        }
        self.last_torque_nm = [0.0; 2];
    }

    fn reset_loops(&mut self) {
        for s in &mut self.servos {
            s.reset();
        }
        self.velocity_sp_m_s = 0.0;
        self.yaw_rate_sp_rad_s = 0.0;
    }

    fn set_mode(&mut self, mode: OperationalMode) {
        if self.mode != mode {
            self.mode = mode;
            for s in &mut self.servos {
                s.reset();
            }
            if mode == OperationalMode::Balance {
                let input = self.balance_input(&self.last_sensors.clone());
                self.balance.engage(&input);
                self.position_error_latched = false;
            }
            self.events.push(FirmwareEvent::ModeChanged(mode));
        }
    }

    fn request_balance(&mut self) {
        if self.mode == OperationalMode::Balance {
            return;
        }
        let refusal = if self.power != Power::On {
            Some(BalanceRefusal::MotorsOff)
        } else if self.balance_lockout {
            Some(BalanceRefusal::LockedOut)
        } else if self.last_sensors.pitch_rad.abs() > self.cfg.balance_engage_limit_rad {
            Some(BalanceRefusal::NotUpright)
        } else {
            None
        };
        match refusal {
            Some(r) => self.events.push(FirmwareEvent::BalanceRefused(r)),
            None => self.set_mode(OperationalMode::Balance),
        }
    }

    fn balance_input(&self, s: &FirmwareSensors) -> BalanceInput {
        BalanceInput {
            x_m: s.fore_aft_m,
            theta_rad: s.yaw_rad,
            pitch_rad: s.pitch_rad,
            velocity_m_s: 0.5 * (s.wheel_velocity_m_s[0] + s.wheel_velocity_m_s[1]),
            yaw_rate_rad_s: s.yaw_rate_rad_s,
            pitch_rate_rad_s: s.pitch_rate_rad_s,
        }
    }

    /// Power-up: takes the first sensor reading without running the control law. If the
    /// configuration starts in balance mode, the balance controller engages here (references at
    /// the present position and heading) — or, with the body beyond the engage angle, the
    /// firmware starts in tractor mode and reports the refusal.
    pub fn power_up(&mut self, sensors: &FirmwareSensors) {
        self.last_sensors = *sensors;
        if self.mode == OperationalMode::Balance {
            if sensors.pitch_rad.abs() > self.cfg.balance_engage_limit_rad {
                self.mode = OperationalMode::Tractor;
                self.events
                    .push(FirmwareEvent::BalanceRefused(BalanceRefusal::NotUpright));
            } else {
                let input = self.balance_input(sensors);
                self.balance.engage(&input);
            }
        }
    }

    /// One firmware step of `dt_ns`: watchdog, trips, set-point ramps, control law. Returns the
    /// wheel torques `[τ_l, τ_r]`, N·m, saturated. `watchdog_stopped` freezes the watchdog's
    /// clock (fault injection).
    pub fn step(
        &mut self,
        sensors: &FirmwareSensors,
        dt_ns: u64,
        watchdog_stopped: bool,
    ) -> [f64; 2] {
        self.last_sensors = *sensors;
        let dt_s = dt_ns as f64 * 1e-9;
        self.watchdog.tick(dt_ns, watchdog_stopped);
        let expired = self.watchdog.expired();
        if expired && !self.watchdog_was_expired {
            self.watchdog_was_expired = true;
            self.events.push(FirmwareEvent::WatchdogExpired);
        }

        if self.power == Power::On {
            if sensors.pitch_rad.abs() > self.cfg.pitch_trip_rad {
                self.power_off(PowerOffCause::PitchTrip);
            } else if sensors.roll_rad.abs() > self.cfg.roll_trip_rad {
                self.power_off(PowerOffCause::RollTrip);
            }
        }

        // Set-point ramps toward the (scaled) command, or toward zero after the watchdog.
        let (target_v, target_w, accel_v, accel_w) = if expired {
            (
                0.0,
                0.0,
                self.cfg.max_acceleration_m_s2,
                self.cfg.max_yaw_acceleration_rad_s2,
            )
        } else {
            (
                self.command_m_s * self.velocity_scale,
                self.command_rad_s * self.turn_scale,
                self.cfg.max_acceleration_m_s2 * self.acceleration_scale,
                self.cfg.max_yaw_acceleration_rad_s2 * self.acceleration_scale,
            )
        };
        // A balancing robot accelerates only by leaning: cap the ramps at what the lean allows.
        let accel_v = match self.mode {
            OperationalMode::Balance => accel_v.min(self.balance_accel_m_s2),
            OperationalMode::Tractor => accel_v,
        };
        if self.power != Power::On {
            self.velocity_sp_m_s = 0.0;
            self.yaw_rate_sp_rad_s = 0.0;
            self.last_torque_nm = [0.0; 2];
            return self.last_torque_nm;
        }
        self.velocity_sp_m_s = ramp(self.velocity_sp_m_s, target_v, accel_v * dt_s);
        self.yaw_rate_sp_rad_s = ramp(self.yaw_rate_sp_rad_s, target_w, accel_w * dt_s);

        let limit = self.peak_torque_nm * self.current_limit_scale;
        let torque = match self.mode {
            OperationalMode::Tractor => {
                let l = self.half_track_m;
                let sp = [
                    self.velocity_sp_m_s - l * self.yaw_rate_sp_rad_s,
                    self.velocity_sp_m_s + l * self.yaw_rate_sp_rad_s,
                ];
                [
                    self.servos[0].update(sp[0], sensors.wheel_velocity_m_s[0], limit, dt_s),
                    self.servos[1].update(sp[1], sensors.wheel_velocity_m_s[1], limit, dt_s),
                ]
            }
            OperationalMode::Balance => {
                let input = self.balance_input(sensors);
                let gain = self.gains[usize::from(self.gain_schedule.value())];
                let u = self.balance.update(
                    &gain,
                    &input,
                    self.velocity_sp_m_s,
                    self.yaw_rate_sp_rad_s,
                    dt_s,
                );
                let err = self.balance.position_error_m();
                if err.abs() > self.cfg.position_error_limit_m {
                    self.position_error_latched = true;
                    self.events.push(FirmwareEvent::PositionErrorTrip(err));
                    self.set_mode(OperationalMode::Tractor);
                }
                [u[0].clamp(-limit, limit), u[1].clamp(-limit, limit)]
            }
        };
        let torque = [finite_or_zero(torque[0]), finite_or_zero(torque[1])];
        self.last_torque_nm = torque;
        torque
    }

    /// Whether events are waiting.
    #[inline]
    pub fn has_events(&self) -> bool {
        !self.events.is_empty()
    }

    /// Takes the events since the last call.
    pub fn drain_events(&mut self) -> impl Iterator<Item = FirmwareEvent> + '_ {
        self.events.drain(..)
    }

    /// Motor power state.
    pub fn power(&self) -> Power {
        self.power
    }

    /// Operational mode (meaningful while powered).
    pub fn mode(&self) -> OperationalMode {
        self.mode
    }

    /// Whether the body is being balanced (powered and in balance mode).
    pub fn balancing(&self) -> bool {
        self.power == Power::On && self.mode == OperationalMode::Balance
    }

    /// Gain schedule in effect.
    pub fn gain_schedule(&self) -> GainSchedule {
        self.gain_schedule
    }

    /// Balance lockout in effect.
    pub fn balance_lockout(&self) -> bool {
        self.balance_lockout
    }

    /// Scale factors in effect: velocity, acceleration, turn, current limit (0..=1).
    pub fn scales(&self) -> [f64; 4] {
        [
            self.velocity_scale,
            self.acceleration_scale,
            self.turn_scale,
            self.current_limit_scale,
        ]
    }

    /// Set-points of the last step: forward velocity (m/s) and yaw rate (rad/s).
    pub fn setpoints(&self) -> (f64, f64) {
        (self.velocity_sp_m_s, self.yaw_rate_sp_rad_s)
    }

    /// Wheel torques of the last step, N·m.
    pub fn torque_nm(&self) -> [f64; 2] {
        self.last_torque_nm
    }

    /// The command in effect for the 0x407 echo (m/s, rad/s): the last received one while the
    /// watchdog holds it, zero after it expired.
    pub fn command_in_effect(&self) -> (f64, f64) {
        if self.watchdog.expired() {
            (0.0, 0.0)
        } else {
            (self.command_m_s, self.command_rad_s)
        }
    }

    /// Whether the watchdog has expired (no command for longer than the hold time).
    pub fn watchdog_expired(&self) -> bool {
        self.watchdog.expired()
    }

    /// 0x406 slot 0 / 0x680 slot 0 operational mode code: 0 disabled (motors off), 1 tractor,
    /// 2 balance, 3 power down.
    pub fn reported_mode(&self) -> rmp_can::OperationalMode {
        match self.power {
            Power::On => match self.mode {
                OperationalMode::Tractor => rmp_can::OperationalMode::Tractor,
                OperationalMode::Balance => rmp_can::OperationalMode::Balance,
            },
            Power::Off(PowerOffCause::PowerDown) => rmp_can::OperationalMode::PowerDown,
            Power::Off(_) => rmp_can::OperationalMode::Disabled,
        }
    }

    /// The 0x680 status words for the present state. `wheel_speed_m_s` is the largest measured
    /// wheel speed magnitude; battery flags come from the caller.
    pub fn status_words(&self, max_wheel_speed_m_s: f64) -> (StatusWord1, StatusWord2) {
        let mut w1 = StatusWord1::empty();
        let mut w2 = StatusWord2::empty();
        match self.power {
            Power::On => {
                w1 |= StatusWord1::MOTORS_ENABLED;
                if self.mode == OperationalMode::Balance {
                    w1 |= StatusWord1::BALANCE_MODE;
                }
            }
            Power::Off(PowerOffCause::PitchTrip) => {
                w1 |= StatusWord1::SAFETY_SHUTDOWN_1;
                w2 |= StatusWord2::PITCH_LIMIT_A | StatusWord2::PITCH_LIMIT_B;
            }
            Power::Off(PowerOffCause::RollTrip) => {
                w1 |= StatusWord1::SAFETY_SHUTDOWN_1;
                w2 |= StatusWord2::ROLL_LIMIT_A | StatusWord2::ROLL_LIMIT_B;
            }
            Power::Off(PowerOffCause::EStop) => {
                w1 |= StatusWord1::SAFETY_SHUTDOWN_1;
                w2 |= StatusWord2::ESTOP_OPEN_A | StatusWord2::ESTOP_OPEN_B;
            }
            Power::Off(PowerOffCause::Shutdown) | Power::Off(PowerOffCause::PowerDown) => {
                w1 |= StatusWord1::SAFETY_SHUTDOWN_2;
            }
            Power::Off(PowerOffCause::NotEnabled) => {}
        }
        if self.position_error_latched {
            w2 |= StatusWord2::POSITION_ERROR_A | StatusWord2::POSITION_ERROR_B;
        }
        if max_wheel_speed_m_s > self.cfg.max_speed_m_s {
            w2 |= StatusWord2::MAX_VELOCITY_A | StatusWord2::MAX_VELOCITY_B;
        }
        let vmax = self.velocity_scale * self.cfg.max_speed_m_s;
        if self.velocity_scale <= 0.0 {
            w1 |= StatusWord1::SPEED_LIMIT_0_MPH;
        } else if vmax <= 4.0 * 0.44704 {
            w1 |= StatusWord1::SPEED_LIMIT_4_MPH;
        }
        (w1, w2)
    }
}

fn ramp(from: f64, to: f64, max_step: f64) -> f64 {
    let d = to - from;
    if d.abs() <= max_step {
        to
    } else {
        from + max_step.copysign(d)
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}
