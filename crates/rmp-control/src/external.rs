//! The `external` controller: commands from outside the process (a Foxglove client, a ROS 2
//! node, a program using rmp as a library) turned into a safe reference.
//!
//! The executor hands it commands with [`Controller::command`]; between commands it decides
//! on its own, every cycle:
//!
//! - **Before any command** the reference is zero: the robot stands still.
//! - **Velocity** (v, ω): held for `motor_timeout_s` (0.5 s, as the ROS `segway_rmp` node)
//!   after the time it was received, then ramped to zero at `timeout_decel_m_s2` /
//!   `timeout_turn_decel_rad_s2` (the supervisor's stop ramp, 1 m/s² and 2 rad/s²): a source
//!   that goes quiet gets a ramp, never a jump. Magnitudes are clipped to `limits` and every
//!   change of the reference is rate limited by `limits.max_accel_m_s2` /
//!   `max_yaw_accel_rad_s2`. `limits` (and the timeout ramp) never exceed what the balancing
//!   robot can follow, [`CommandLimits::balance`] of its parameters (the lean a steady
//!   acceleration needs, [`rmp_model::envelope`]): a larger configured value is lowered to it
//!   ([`ExternalConfig::within_envelope`]). That holds for goals too — the posture regulator
//!   drives within the same limits.
//! - **Goal pose** (x, y, θ in the odometry frame): driven to with the Oriolo posture regulator
//!   (3.8)–(3.9) of [`crate::unicycle::oriolo`], whose last phase aligns the heading; the goal
//!   is *reached* when the position is within `goal_tolerance_m` and the heading within
//!   `goal_tolerance_rad` ([`ControllerEvent::GoalReached`], once), and then held. Any newer goal
//!   or velocity replaces it.
//!
//! In self-balance mode ([`ExternalMode::Balance`], the firmware balances) the reference is the
//! command. In tractor mode ([`ExternalMode::Tractor`]) it is the reference of an LQR tracker
//! in the robot's own variables, the same design as [`crate::tractor::lqr::LqrTracker`]:
//! `x_ref += v_ref·dt`, `θ_ref += ω_ref·dt`, `τ = −K(z − z_ref)` with
//! `z_ref = [x_ref, θ_ref, 0, v_ref, ω_ref, 0]`, then (7.1)–(7.2) — rmp balances the robot and
//! follows the operator. The position and heading references are kept within
//! `tractor.max_position_error_m` / `max_heading_error_rad` of the robot, so a robot held
//! back (a wall, a saturated torque) does not wind the reference up.
//!
//! Like every controller its output then goes through the executor's `SafetyFilter` and the
//! supervisor. It is sans-IO: times are the observations' and the commands' own.

use rmp_model::{InputMap, Parameters, Pose};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, positive};
use crate::controller::{
    ControlFault, Controller, ControllerEvent, Signal, check_observation, wrap_angle,
};
use crate::observation::{Observation, VelocityCommand};
use crate::safety::CommandLimits;
use crate::tractor::lqr::{LqrDesign, LqrRegulatorConfig, TorqueStage};
use crate::tractor::tractor_state;
use crate::unicycle::oriolo::{OrioloRegulator, OrioloRegulatorConfig, RegulatorPhase};

/// Who balances the robot while it follows outside commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExternalMode {
    /// The firmware balances (self-balance mode): the reference is the command.
    #[default]
    Balance,
    /// rmp balances (tractor mode): the reference drives an LQR tracker.
    Tractor,
}

/// A command from outside, as the executor hands it over (already in SI and in the odometry
/// frame; where it came from is the executor's record, not the controller's concern).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExternalCommand {
    /// Drive at (v, ω), held for `motor_timeout_s` after `received_s`.
    Velocity {
        /// The command (m/s, rad/s).
        command: VelocityCommand,
        /// When it was received, on the observations' time line (s).
        received_s: f64,
    },
    /// Go to this pose (odometry frame) and stay there.
    Goal {
        /// The goal.
        pose: Pose,
    },
}

/// The tractor-mode LQR tracker's design (see [`LqrRegulatorConfig`] for the fields).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalTractorConfig {
    /// diag(Q) for z = [x, θ, α, ẋ, θ̇, α̇]. Default 100 each.
    pub q_diag: [f64; 6],
    /// diag(R) for [τ_l, τ_r]. Default 1 each.
    pub r_diag: [f64; 2],
    /// CARE (thesis) or DARE.
    pub design: LqrDesign,
    /// Control period (s).
    pub dt_s: f64,
    /// Which model the design uses.
    pub input_map: InputMap,
    /// A fixed gain instead of a design (rows τ_l, τ_r).
    pub gain: Option<[[f64; 6]; 2]>,
    /// Largest |x_ref − x_r| (m): the position reference never runs further ahead.
    pub max_position_error_m: f64,
    /// Largest |θ_ref − θ| (rad).
    pub max_heading_error_rad: f64,
}

impl Default for ExternalTractorConfig {
    fn default() -> Self {
        let r = LqrRegulatorConfig::default();
        Self {
            q_diag: r.q_diag,
            r_diag: r.r_diag,
            design: r.design,
            dt_s: r.dt_s,
            input_map: r.input_map,
            gain: None,
            max_position_error_m: 0.5,
            max_heading_error_rad: 0.5,
        }
    }
}

/// Configuration of [`External`] (`[controller.external]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalConfig {
    /// A velocity command is held this long after it was received (s), then ramped to zero.
    /// Default 0.5 s, as the ROS `segway_rmp` node's `motor_timeout`.
    pub motor_timeout_s: f64,
    /// Deceleration of the ramp to zero after a timeout (m/s²).
    pub timeout_decel_m_s2: f64,
    /// Yaw deceleration of that ramp (rad/s²).
    pub timeout_turn_decel_rad_s2: f64,
    /// A goal is reached within this distance (m).
    pub goal_tolerance_m: f64,
    /// … and this heading error (rad).
    pub goal_tolerance_rad: f64,
    /// Magnitude and rate limits of the reference (default: [`CommandLimits::balance`] of the
    /// RMP-100; never more than that of the robot in use, see
    /// [`ExternalConfig::within_envelope`]).
    pub limits: CommandLimits,
    /// The posture regulator driving to a goal (its `goal` is ignored; its heading alignment's
    /// position and heading tolerances are the goal tolerances above).
    pub regulator: OrioloRegulatorConfig,
    /// Tractor mode: the LQR tracker.
    pub tractor: ExternalTractorConfig,
}

impl Default for ExternalConfig {
    fn default() -> Self {
        Self {
            motor_timeout_s: 0.5,
            timeout_decel_m_s2: 1.0,
            timeout_turn_decel_rad_s2: 2.0,
            goal_tolerance_m: 0.05,
            goal_tolerance_rad: 0.05,
            limits: CommandLimits::default(),
            regulator: OrioloRegulatorConfig::default(),
            tractor: ExternalTractorConfig::default(),
        }
    }
}

impl ExternalConfig {
    /// Every time, rate and tolerance positive; the regulator valid with the goal tolerances.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("motor_timeout_s", self.motor_timeout_s)?;
        positive("timeout_decel_m_s2", self.timeout_decel_m_s2)?;
        positive("timeout_turn_decel_rad_s2", self.timeout_turn_decel_rad_s2)?;
        positive("goal_tolerance_m", self.goal_tolerance_m)?;
        positive("goal_tolerance_rad", self.goal_tolerance_rad)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        self.regulator_config()
            .validate()
            .map_err(|e| e.within("regulator"))?;
        positive(
            "tractor.max_position_error_m",
            self.tractor.max_position_error_m,
        )?;
        positive(
            "tractor.max_heading_error_rad",
            self.tractor.max_heading_error_rad,
        )?;
        Ok(())
    }

    /// This configuration with its reference limits within what the balancing robot `params`
    /// can follow ([`CommandLimits::balance`]: each limit the smaller of the two) and the
    /// timeout ramp within them, so no velocity command, goal or timeout asks for more lean
    /// than the robot has (in both modes: in tractor mode rmp's tracker balances the same body).
    pub fn within_envelope(mut self, params: &Parameters) -> Self {
        self.limits = self.limits.min(&CommandLimits::balance(params));
        self.timeout_decel_m_s2 = self.timeout_decel_m_s2.min(self.limits.max_accel_m_s2);
        self.timeout_turn_decel_rad_s2 = self
            .timeout_turn_decel_rad_s2
            .min(self.limits.max_yaw_accel_rad_s2);
        self
    }

    /// The regulator's configuration: alignment tolerances from the goal tolerances, the
    /// release distance at least twice the position tolerance, our limits.
    fn regulator_config(&self) -> OrioloRegulatorConfig {
        let mut r = self.regulator;
        r.heading_alignment.enabled = true;
        r.heading_alignment.position_tolerance_m = self.goal_tolerance_m;
        r.heading_alignment.heading_tolerance_rad = self.goal_tolerance_rad;
        r.heading_alignment.release_distance_m = r
            .heading_alignment
            .release_distance_m
            .max(2.0 * self.goal_tolerance_m);
        r.limits = self.limits;
        r.goal = Pose::ORIGIN;
        r
    }

    fn lqr_config(&self) -> LqrRegulatorConfig {
        LqrRegulatorConfig {
            q_diag: self.tractor.q_diag,
            r_diag: self.tractor.r_diag,
            design: self.tractor.design,
            dt_s: self.tractor.dt_s,
            input_map: self.tractor.input_map,
            gain: self.tractor.gain,
            limits: self.limits,
            ..LqrRegulatorConfig::default()
        }
    }
}

/// What the controller is following.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// Nothing yet: stand still.
    Idle,
    /// A velocity command received at `received_s`.
    Velocity {
        command: VelocityCommand,
        received_s: f64,
        timed_out: bool,
    },
    /// A goal pose; `reached` once the tolerances were met.
    Goal { pose: Pose, reached: bool },
}

impl Source {
    fn code(&self) -> f64 {
        match self {
            Source::Idle => 0.0,
            Source::Velocity { .. } => 1.0,
            Source::Goal { .. } => 2.0,
        }
    }
}

/// The tractor-mode tracker of a velocity reference (see the module docs).
#[derive(Debug, Clone)]
struct VelocityTracker {
    k: nalgebra::SMatrix<f64, 2, 6>,
    stage: TorqueStage,
    x_ref_m: f64,
    theta_ref_rad: f64,
    max_position_error_m: f64,
    max_heading_error_rad: f64,
    started: bool,
}

impl VelocityTracker {
    fn step(
        &mut self,
        obs: &Observation,
        reference: VelocityCommand,
        dt: f64,
    ) -> Result<VelocityCommand, ControlFault> {
        let z = tractor_state(obs);
        if !self.started {
            self.started = true;
            self.stage.start(obs);
            self.x_ref_m = z[0];
            self.theta_ref_rad = z[1];
        } else {
            self.x_ref_m += reference.v_m_s * dt;
            self.theta_ref_rad += reference.omega_rad_s * dt;
        }
        let (dx, dth) = (self.max_position_error_m, self.max_heading_error_rad);
        self.x_ref_m = self.x_ref_m.clamp(z[0] - dx, z[0] + dx);
        let th_err = wrap_angle(z[1] - self.theta_ref_rad).clamp(-dth, dth);
        self.theta_ref_rad = z[1] - th_err;
        let err = nalgebra::SMatrix::<f64, 6, 1>::from_column_slice(&[
            z[0] - self.x_ref_m,
            th_err,
            z[2],
            z[3] - reference.v_m_s,
            z[4] - reference.omega_rad_s,
            z[5],
        ]);
        let tau = -(self.k * err);
        self.stage.apply([tau[0], tau[1]], dt)
    }
}

/// The `external` controller (see the module docs). Factory name `external`.
#[derive(Debug, Clone)]
pub struct External {
    cfg: ExternalConfig,
    /// The configured hold time: a run-time one may only be shorter.
    configured_timeout_s: f64,
    mode: ExternalMode,
    source: Source,
    regulator: OrioloRegulator,
    tracker: Option<VelocityTracker>,
    reference: VelocityCommand,
    last_time_s: Option<f64>,
    event: Option<ControllerEvent>,
    signals: [Signal; 11],
}

impl External {
    /// The controller for `mode`; tractor mode designs its LQR gain for `params`.
    pub fn new(
        cfg: ExternalConfig,
        mode: ExternalMode,
        params: &Parameters,
    ) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let cfg = cfg.within_envelope(params);
        let regulator =
            OrioloRegulator::new(cfg.regulator_config()).map_err(|e| e.within("regulator"))?;
        let tracker = match mode {
            ExternalMode::Balance => None,
            ExternalMode::Tractor => {
                let lqr = cfg.lqr_config();
                let k = lqr.gain_for(params).map_err(|e| e.within("tractor"))?;
                Some(VelocityTracker {
                    k,
                    stage: TorqueStage::new(params, CommandLimits::tractor(params), lqr.dt_s),
                    x_ref_m: 0.0,
                    theta_ref_rad: 0.0,
                    max_position_error_m: cfg.tractor.max_position_error_m,
                    max_heading_error_rad: cfg.tractor.max_heading_error_rad,
                    started: false,
                })
            }
        };
        Ok(Self {
            configured_timeout_s: cfg.motor_timeout_s,
            cfg,
            mode,
            source: Source::Idle,
            regulator,
            tracker,
            reference: VelocityCommand::ZERO,
            last_time_s: None,
            event: None,
            signals: [
                ("source", 0.0),
                ("v_ref_m_s", 0.0),
                ("omega_ref_rad_s", 0.0),
                ("command_age_s", 0.0),
                ("goal_x_m", 0.0),
                ("goal_y_m", 0.0),
                ("goal_theta_rad", 0.0),
                ("goal_distance_m", 0.0),
                ("goal_heading_error_rad", 0.0),
                ("tau_left_nm", 0.0),
                ("tau_right_nm", 0.0),
            ],
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ExternalConfig {
        &self.cfg
    }

    /// Who balances the robot.
    pub fn mode(&self) -> ExternalMode {
        self.mode
    }

    /// The reference of the last step (after limits and ramps), before the tractor tracker.
    pub fn reference(&self) -> VelocityCommand {
        self.reference
    }

    /// True once the current goal has been reached (false without a goal).
    pub fn goal_reached(&self) -> bool {
        matches!(self.source, Source::Goal { reached: true, .. })
    }

    /// The wheel torques of the last tractor-mode step (zero in balance mode), [τ_l, τ_r] N·m.
    pub fn torque_nm(&self) -> [f64; 2] {
        self.tracker.as_ref().map_or([0.0; 2], |t| t.stage.tau)
    }

    /// The target of this step before the rate limit, and the rate limits to reach it with.
    fn target(&mut self, obs: &Observation) -> Result<(VelocityCommand, f64, f64), ControlFault> {
        let lim = self.cfg.limits;
        let normal = (lim.max_accel_m_s2, lim.max_yaw_accel_rad_s2);
        match &mut self.source {
            Source::Idle => Ok((VelocityCommand::ZERO, normal.0, normal.1)),
            Source::Velocity {
                command,
                received_s,
                timed_out,
            } => {
                if obs.time_s - *received_s <= self.cfg.motor_timeout_s {
                    let v = command.v_m_s.clamp(-lim.max_v_m_s, lim.max_v_m_s);
                    let w = command
                        .omega_rad_s
                        .clamp(-lim.max_omega_rad_s, lim.max_omega_rad_s);
                    return Ok((VelocityCommand::new(v, w), normal.0, normal.1));
                }
                if !*timed_out {
                    *timed_out = true;
                    self.event = Some(ControllerEvent::CommandTimeout {
                        time_s: obs.time_s,
                        age_s: obs.time_s - *received_s,
                    });
                }
                Ok((
                    VelocityCommand::ZERO,
                    self.cfg.timeout_decel_m_s2.min(normal.0),
                    self.cfg.timeout_turn_decel_rad_s2.min(normal.1),
                ))
            }
            Source::Goal { pose, reached } => {
                let goal = *pose;
                let cmd = self.regulator.step(obs)?;
                if self.regulator.phase() == RegulatorPhase::Hold && !*reached {
                    *reached = true;
                    let rel = obs.pose.relative_to(&goal);
                    self.event = Some(ControllerEvent::GoalReached {
                        time_s: obs.time_s,
                        distance_m: rel.x_m.hypot(rel.y_m),
                        heading_error_rad: rel.theta_rad,
                    });
                } else if let Some(ev) = self.regulator.take_event()
                    && self.event.is_none()
                {
                    self.event = Some(ev);
                }
                Ok((cmd, normal.0, normal.1))
            }
        }
    }

    fn update_signals(&mut self, obs: &Observation) {
        let (age, goal, dist, head) = match self.source {
            Source::Velocity { received_s, .. } => {
                (obs.time_s - received_s, [f64::NAN; 3], f64::NAN, f64::NAN)
            }
            Source::Goal { pose, .. } => {
                let rel = obs.pose.relative_to(&pose);
                (
                    f64::NAN,
                    [pose.x_m, pose.y_m, pose.theta_rad],
                    rel.x_m.hypot(rel.y_m),
                    rel.theta_rad,
                )
            }
            Source::Idle => (f64::NAN, [f64::NAN; 3], f64::NAN, f64::NAN),
        };
        let tau = self.torque_nm();
        let vals = [
            self.source.code(),
            self.reference.v_m_s,
            self.reference.omega_rad_s,
            age,
            goal[0],
            goal[1],
            goal[2],
            dist,
            head,
            tau[0],
            tau[1],
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
    }
}

/// Moves `from` towards `to` by at most `rate · dt`.
fn toward(from: f64, to: f64, rate: f64, dt: f64) -> f64 {
    let step = rate * dt;
    to.clamp(from - step, from + step)
}

impl Controller for External {
    fn name(&self) -> &'static str {
        "external"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        // The first step allows one nominal period of change (as the safety filter does).
        let dt_rate = if self.last_time_s.is_none() { 0.01 } else { dt };
        self.last_time_s = Some(obs.time_s);
        self.event = None;
        let (target, accel, yaw_accel) = self.target(obs)?;
        if !target.v_m_s.is_finite() || !target.omega_rad_s.is_finite() {
            return Err(ControlFault::NonFiniteOutput {
                signal: "reference",
            });
        }
        self.reference = VelocityCommand::new(
            toward(self.reference.v_m_s, target.v_m_s, accel, dt_rate),
            toward(
                self.reference.omega_rad_s,
                target.omega_rad_s,
                yaw_accel,
                dt_rate,
            ),
        );
        let reference = self.reference;
        let out = match self.tracker.as_mut() {
            None => reference,
            Some(t) => t.step(obs, reference, dt)?,
        };
        self.update_signals(obs);
        Ok(out)
    }

    fn reset(&mut self) {
        self.source = Source::Idle;
        self.regulator.reset();
        self.reference = VelocityCommand::ZERO;
        self.last_time_s = None;
        self.event = None;
        if let Some(t) = self.tracker.as_mut() {
            t.started = false;
            t.stage.tau = [0.0; 2];
        }
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }

    fn take_event(&mut self) -> Option<ControllerEvent> {
        self.event.take()
    }

    /// Back to idle (no velocity, no goal): the reference ramps to zero (the supervisor sends zero during
    /// a safe stop anyway; after the re-arm nothing old is followed).
    fn drop_commands(&mut self) {
        self.source = Source::Idle;
    }

    fn command_timeout_s(&self) -> Option<f64> {
        Some(self.cfg.motor_timeout_s)
    }

    /// Only down from the configured hold: a longer one would hold a quiet source's last
    /// command, and keep the others out, longer than the operator chose.
    fn set_command_timeout_s(&mut self, timeout_s: f64) -> bool {
        if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s <= self.configured_timeout_s) {
            return false;
        }
        self.cfg.motor_timeout_s = timeout_s;
        true
    }

    /// Takes a velocity or a goal (replacing whatever was followed). A command with a
    /// non-finite field is refused (false) and changes nothing.
    fn command(&mut self, cmd: &ExternalCommand) -> bool {
        match *cmd {
            ExternalCommand::Velocity {
                command,
                received_s,
            } => {
                if !(command.v_m_s.is_finite()
                    && command.omega_rad_s.is_finite()
                    && received_s.is_finite())
                {
                    return false;
                }
                self.source = Source::Velocity {
                    command,
                    received_s,
                    timed_out: false,
                };
                true
            }
            ExternalCommand::Goal { pose } => {
                let finite_pose = [pose.x_m, pose.y_m, pose.theta_rad]
                    .iter()
                    .all(|v| v.is_finite());
                if !finite_pose {
                    return false;
                }
                let mut rc = self.cfg.regulator_config();
                rc.goal = pose;
                // Validated at construction; only the goal changed (and it is finite).
                match OrioloRegulator::new(rc) {
                    Ok(r) => self.regulator = r,
                    Err(_) => return false,
                }
                self.source = Source::Goal {
                    pose,
                    reached: false,
                };
                true
            }
        }
    }
}
