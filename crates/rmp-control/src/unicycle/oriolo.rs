//! Oriolo, De Luca, Vendittelli (2002): control of the unicycle by dynamic feedback
//! linearisation (thesis §3.2.2–3.2.3, experiments §6.1.1 and §6.2.1).
//!
//! # The compensator (3.8)
//! With the flat output (x, y) and one integrator ε on the forward speed,
//! `ε̇ = u₁ cos θ + u₂ sin θ`, `v_c = ε`, `ω_c = (u₂ cos θ − u₁ sin θ)/ε`, the closed loop from
//! (u₁, u₂) to (ẍ, ÿ) is two double integrators. `ẋ = ε cos θ` and `ẏ = ε sin θ` are computed
//! from the compensator state (no differentiation of measurements). ε is integrated by forward
//! Euler over the measured interval between observations.
//!
//! # Posture regulation (3.9), A1 and A2
//! `u₁ = −k_p1 x − k_d1 ẋ`, `u₂ = −k_p2 y − k_d2 ẏ` in the goal frame. The printed gain conditions
//! (3.10)–(3.11) are garbled; what the argument needs, and what [`OrioloRegulatorConfig::validate`]
//! enforces as **A1**, is:
//! 1. `k_pi > 0`, `k_di > 0`;
//! 2. both PD loops overdamped, `k_di² − 4k_pi > 0` (real eigenvalues: each coordinate reverses
//!    at most once, so the robot does not oscillate through the origin);
//! 3. every eigenvalue of the y loop faster than every eigenvalue of the x loop,
//!    `k_d2 − k_d1 > √(k_d1² − 4k_p1) + √(k_d2² − 4k_p2)`: then ẏ/ẋ → 0, the path enters the
//!    origin tangent to the x axis and θ → 0 (mod π), from any initial condition.
//!
//! The thesis' gains (k_p1 = 0.1385, k_d1 = 0.7447, k_p2 = 0.1805, k_d2 = 0.85) satisfy all three.
//! **A2**: `ε(0) < 0` (reverse) if `x(0) ≥ 0`, `ε(0) > 0` (forward) if `x(0) < 0`; the magnitude is
//! `epsilon0_m_s` (thesis 0.062 m/s).
//!
//! # The ε → 0 singularity guard
//! `ω_c` divides by ε, and ε = v_c passes through zero whenever the robot reverses — which the
//! thesis saw on the real robot (figure 6.4), where the balance loop's disturbances made the
//! robot oscillate about the goal. In the division, |ε| is held at no less than
//! `epsilon_min_m_s` (keeping its sign; an exact zero takes the A2 sign), and ω_c is saturated to
//! the platform limit. The guard's activity is exposed as the signal `guard` and as a
//! [`ControllerEvent::SingularityGuard`] when it engages.
//!
//! # Final heading alignment (an addition to the thesis)
//! Under (3.9) the heading converges only as fast as the robot creeps towards the goal: in an
//! ideal simulation θ(20 s) ≈ −0.49 rad with the position already within 5 mm, and θ(60 s) ≈
//! −0.07 rad at |p| ≈ 4 nm. A real, quantised plant stops long before that. So the regulator
//! has a last phase (on by default, `heading_alignment.enabled`): once the position is within
//! `position_tolerance_m` and |ε| below `speed_tolerance_m_s`, it stops (v_c = 0) and turns on
//! the spot with `ω_c = −k_θ·θ̃` (saturated) until |θ̃| < `heading_tolerance_rad`, then holds.
//! If the position drifts beyond `release_distance_m` it re-enters the Oriolo phase with ε
//! re-initialised by A2. With alignment disabled the controller is the thesis' law exactly.
//!
//! # Tracking (3.19)
//! `u₁ = ẍ_d + k_p1(x_d − x) + k_d1(ẋ_d − ẋ)`, `u₂ = ÿ_d + k_p2(y_d − y) + k_d2(ẏ_d − ẏ)` — the
//! feed-forward terms are the reference's accelerations (the print shows ẍ, ÿ). Any positive
//! gains; thesis: k_p1 = 0.23, k_d1 = 0.515, k_p2 = 0.059, k_d2 = 0.35. ε(0) is the measured
//! forward velocity (bumpless start), guarded like the regulator.

use rmp_model::Pose;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, positive};
use crate::controller::{ControlFault, Controller, ControllerEvent, Signal, check_observation};
use crate::observation::{Observation, VelocityCommand};
use crate::safety::CommandLimits;
use crate::trajectory::{Trajectory, TrajectoryConfig};
use crate::unicycle::in_goal_frame;

/// The last-phase heading alignment of the posture regulator (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadingAlignmentConfig {
    /// Run the alignment phase (false: the thesis' law alone).
    pub enabled: bool,
    /// Enter alignment when the goal is this close (m).
    pub position_tolerance_m: f64,
    /// … and |ε| is below this (m/s).
    pub speed_tolerance_m_s: f64,
    /// k_θ of `ω_c = −k_θ θ̃` (1/s).
    pub heading_gain_1_s: f64,
    /// Alignment is done (hold) below this heading error (rad).
    pub heading_tolerance_rad: f64,
    /// Return to the Oriolo phase if the position error grows beyond this (m).
    pub release_distance_m: f64,
}

impl Default for HeadingAlignmentConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            position_tolerance_m: 0.01,
            speed_tolerance_m_s: 0.02,
            heading_gain_1_s: 1.0,
            heading_tolerance_rad: 0.005,
            release_distance_m: 0.05,
        }
    }
}

impl HeadingAlignmentConfig {
    /// Every tolerance and gain positive; the release distance above the position tolerance.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("position_tolerance_m", self.position_tolerance_m)?;
        positive("speed_tolerance_m_s", self.speed_tolerance_m_s)?;
        positive("heading_gain_1_s", self.heading_gain_1_s)?;
        positive("heading_tolerance_rad", self.heading_tolerance_rad)?;
        positive("release_distance_m", self.release_distance_m)?;
        if self.release_distance_m <= self.position_tolerance_m {
            return Err(ConfigError::invalid(
                "release_distance_m",
                format!(
                    "must exceed position_tolerance_m ({}), got {}",
                    self.position_tolerance_m, self.release_distance_m
                ),
            ));
        }
        Ok(())
    }
}

/// Configuration of [`OrioloRegulator`]; defaults are the thesis' (§6.1.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrioloRegulatorConfig {
    /// k_p1 (1/s²). Thesis 0.1385.
    pub kp1: f64,
    /// k_d1 (1/s). Thesis 0.7447.
    pub kd1: f64,
    /// k_p2 (1/s²). Thesis 0.1805.
    pub kp2: f64,
    /// k_d2 (1/s). Thesis 0.85.
    pub kd2: f64,
    /// |ε(0)| (m/s); its sign follows A2. Thesis 0.062.
    pub epsilon0_m_s: f64,
    /// Smallest |ε| used in the division of (3.8) (m/s).
    pub epsilon_min_m_s: f64,
    /// The goal posture ξ_d (thesis: the origin).
    pub goal: Pose,
    /// Final heading alignment.
    pub heading_alignment: HeadingAlignmentConfig,
    /// Command limits (ω_c is saturated to them; ε is kept within ±max_v).
    pub limits: CommandLimits,
}

impl Default for OrioloRegulatorConfig {
    fn default() -> Self {
        Self {
            kp1: 0.1385,
            kd1: 0.7447,
            kp2: 0.1805,
            kd2: 0.85,
            epsilon0_m_s: 0.062,
            epsilon_min_m_s: 0.01,
            goal: Pose::ORIGIN,
            heading_alignment: HeadingAlignmentConfig::default(),
            limits: CommandLimits::RMP100,
        }
    }
}

impl OrioloRegulatorConfig {
    /// Check gains (A1), ε settings, the goal and the nested configs.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("kp1", self.kp1)?;
        positive("kd1", self.kd1)?;
        positive("kp2", self.kp2)?;
        positive("kd2", self.kd2)?;
        let d1 = self.kd1 * self.kd1 - 4.0 * self.kp1;
        if d1 <= 0.0 {
            return Err(ConfigError::invalid(
                "kd1",
                format!("A1: the x loop must be overdamped, kd1² − 4·kp1 = {d1:.3e} must be > 0"),
            ));
        }
        let d2 = self.kd2 * self.kd2 - 4.0 * self.kp2;
        if d2 <= 0.0 {
            return Err(ConfigError::invalid(
                "kd2",
                format!("A1: the y loop must be overdamped, kd2² − 4·kp2 = {d2:.3e} must be > 0"),
            ));
        }
        let margin = self.kd2 - self.kd1 - d1.sqrt() - d2.sqrt();
        if margin <= 0.0 {
            return Err(ConfigError::invalid(
                "kd2",
                format!(
                    "A1: the y loop must be faster than the x loop, kd2 − kd1 − √(kd1²−4kp1) − √(kd2²−4kp2) = {margin:.3e} must be > 0"
                ),
            ));
        }
        positive("epsilon0_m_s", self.epsilon0_m_s)?;
        positive("epsilon_min_m_s", self.epsilon_min_m_s)?;
        for (field, v) in [
            ("goal.x_m", self.goal.x_m),
            ("goal.y_m", self.goal.y_m),
            ("goal.theta_rad", self.goal.theta_rad),
        ] {
            crate::config::finite(field, v)?;
        }
        self.heading_alignment
            .validate()
            .map_err(|e| e.within("heading_alignment"))?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        if self.epsilon0_m_s > self.limits.max_v_m_s {
            return Err(ConfigError::invalid(
                "epsilon0_m_s",
                format!(
                    "must not exceed limits.max_v_m_s = {}",
                    self.limits.max_v_m_s
                ),
            ));
        }
        Ok(())
    }
}

/// The phase of the posture regulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegulatorPhase {
    /// The Oriolo law (3.8)–(3.9).
    Approach,
    /// Turning on the spot towards the goal heading.
    Align,
    /// At the goal posture, commanding zero.
    Hold,
}

impl RegulatorPhase {
    /// Kebab-case name (as in [`ControllerEvent::PhaseChange`]).
    pub fn name(self) -> &'static str {
        match self {
            Self::Approach => "approach",
            Self::Align => "align",
            Self::Hold => "hold",
        }
    }
    /// Numeric code for the `phase` signal: 0 approach, 1 align, 2 hold.
    pub fn code(self) -> f64 {
        match self {
            Self::Approach => 0.0,
            Self::Align => 1.0,
            Self::Hold => 2.0,
        }
    }
}

/// The compensator of (3.8) with the ε guard.
#[derive(Debug, Clone, Copy)]
struct Compensator {
    epsilon: f64,
    epsilon_dot: f64,
    eps_min: f64,
    max_v: f64,
    max_omega: f64,
}

impl Compensator {
    /// Integrate ε over `dt` with the last ε̇.
    fn advance(&mut self, dt: f64) {
        self.epsilon = (self.epsilon + dt * self.epsilon_dot).clamp(-self.max_v, self.max_v);
    }

    /// (3.8): returns (v_c, ω_c, guard active); stores ε̇ for the next interval.
    fn output(&mut self, u1: f64, u2: f64, theta: f64, zero_sign: f64) -> (f64, f64, bool) {
        let (s, c) = theta.sin_cos();
        self.epsilon_dot = u1 * c + u2 * s;
        let guard = self.epsilon.abs() < self.eps_min;
        let denom = if guard {
            let sign = if self.epsilon > 0.0 {
                1.0
            } else if self.epsilon < 0.0 {
                -1.0
            } else {
                zero_sign
            };
            sign * self.eps_min
        } else {
            self.epsilon
        };
        let omega = ((u2 * c - u1 * s) / denom).clamp(-self.max_omega, self.max_omega);
        (self.epsilon, omega, guard)
    }
}

/// The Oriolo et al. posture regulator (3.8)–(3.9) with A1, A2, the ε guard and the final
/// heading alignment described in the module docs. Factory name `oriolo-regulator`.
#[derive(Debug, Clone)]
pub struct OrioloRegulator {
    cfg: OrioloRegulatorConfig,
    comp: Compensator,
    a2_sign: f64,
    last_time_s: Option<f64>,
    phase: RegulatorPhase,
    guard_was_active: bool,
    event: Option<ControllerEvent>,
    signals: [Signal; 9],
}

impl OrioloRegulator {
    /// A regulator from a validated configuration.
    pub fn new(cfg: OrioloRegulatorConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            comp: Compensator {
                epsilon: 0.0,
                epsilon_dot: 0.0,
                eps_min: cfg.epsilon_min_m_s,
                max_v: cfg.limits.max_v_m_s,
                max_omega: cfg.limits.max_omega_rad_s,
            },
            a2_sign: 1.0,
            last_time_s: None,
            phase: RegulatorPhase::Approach,
            guard_was_active: false,
            event: None,
            signals: [
                ("x_err_m", 0.0),
                ("y_err_m", 0.0),
                ("theta_err_rad", 0.0),
                ("epsilon_m_s", 0.0),
                ("epsilon_dot_m_s2", 0.0),
                ("u1_m_s2", 0.0),
                ("u2_m_s2", 0.0),
                ("guard", 0.0),
                ("phase", 0.0),
            ],
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &OrioloRegulatorConfig {
        &self.cfg
    }

    /// The current phase.
    pub fn phase(&self) -> RegulatorPhase {
        self.phase
    }

    /// The compensator state ε (m/s).
    pub fn epsilon_m_s(&self) -> f64 {
        self.comp.epsilon
    }

    /// A2: start (or restart) the Oriolo phase from goal-frame x.
    fn start_approach(&mut self, x: f64) {
        self.a2_sign = if x >= 0.0 { -1.0 } else { 1.0 };
        self.comp.epsilon = self.a2_sign * self.cfg.epsilon0_m_s;
        self.comp.epsilon_dot = 0.0;
    }

    fn set_phase(&mut self, phase: RegulatorPhase, time_s: f64) {
        if phase != self.phase {
            self.phase = phase;
            self.event = Some(ControllerEvent::PhaseChange {
                time_s,
                phase: phase.name(),
            });
        }
    }
}

impl Controller for OrioloRegulator {
    fn name(&self) -> &'static str {
        "oriolo-regulator"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        let (x, y, th) = in_goal_frame(&obs.pose, &self.cfg.goal);
        let first = self.last_time_s.is_none();
        self.last_time_s = Some(obs.time_s);
        self.event = None;
        if first {
            self.phase = RegulatorPhase::Approach;
            self.start_approach(x);
        } else if self.phase == RegulatorPhase::Approach {
            self.comp.advance(dt);
        }

        let align = self.cfg.heading_alignment;
        let dist = x.hypot(y);
        if align.enabled {
            match self.phase {
                RegulatorPhase::Approach => {
                    if dist <= align.position_tolerance_m
                        && self.comp.epsilon.abs() <= align.speed_tolerance_m_s
                    {
                        self.set_phase(RegulatorPhase::Align, obs.time_s);
                    }
                }
                RegulatorPhase::Align | RegulatorPhase::Hold => {
                    if dist > align.release_distance_m {
                        self.set_phase(RegulatorPhase::Approach, obs.time_s);
                        self.start_approach(x);
                    } else if th.abs() < align.heading_tolerance_rad {
                        self.set_phase(RegulatorPhase::Hold, obs.time_s);
                    } else if th.abs() > 2.0 * align.heading_tolerance_rad {
                        self.set_phase(RegulatorPhase::Align, obs.time_s);
                    }
                }
            }
        }

        let (cmd, u1, u2, guard) = match self.phase {
            RegulatorPhase::Approach => {
                let (s, c) = th.sin_cos();
                let xd = self.comp.epsilon * c;
                let yd = self.comp.epsilon * s;
                let u1 = -self.cfg.kp1 * x - self.cfg.kd1 * xd;
                let u2 = -self.cfg.kp2 * y - self.cfg.kd2 * yd;
                let (v, w, guard) = self.comp.output(u1, u2, th, self.a2_sign);
                (VelocityCommand::new(v, w), u1, u2, guard)
            }
            RegulatorPhase::Align => {
                self.comp.epsilon = 0.0;
                self.comp.epsilon_dot = 0.0;
                let w = (-align.heading_gain_1_s * th).clamp(
                    -self.cfg.limits.max_omega_rad_s,
                    self.cfg.limits.max_omega_rad_s,
                );
                (VelocityCommand::new(0.0, w), 0.0, 0.0, false)
            }
            RegulatorPhase::Hold => {
                self.comp.epsilon = 0.0;
                self.comp.epsilon_dot = 0.0;
                (VelocityCommand::ZERO, 0.0, 0.0, false)
            }
        };
        if guard && !self.guard_was_active && self.event.is_none() {
            self.event = Some(ControllerEvent::SingularityGuard { time_s: obs.time_s });
        }
        self.guard_was_active = guard;
        if !cmd.v_m_s.is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "v_c" });
        }
        if !cmd.omega_rad_s.is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "omega_c" });
        }
        let vals = [
            x,
            y,
            th,
            self.comp.epsilon,
            self.comp.epsilon_dot,
            u1,
            u2,
            f64::from(u8::from(guard)),
            self.phase.code(),
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(cmd)
    }

    fn reset(&mut self) {
        self.last_time_s = None;
        self.phase = RegulatorPhase::Approach;
        self.comp.epsilon = 0.0;
        self.comp.epsilon_dot = 0.0;
        self.guard_was_active = false;
        self.event = None;
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }

    fn take_event(&mut self) -> Option<ControllerEvent> {
        self.event.take()
    }
}

/// Configuration of [`OrioloTracker`]; defaults are the thesis' (§6.2.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrioloTrackerConfig {
    /// k_p1 (1/s²). Thesis 0.23.
    pub kp1: f64,
    /// k_d1 (1/s). Thesis 0.515.
    pub kd1: f64,
    /// k_p2 (1/s²). Thesis 0.059.
    pub kp2: f64,
    /// k_d2 (1/s). Thesis 0.35.
    pub kd2: f64,
    /// Smallest |ε| used in the division of (3.8) (m/s).
    pub epsilon_min_m_s: f64,
    /// The reference path (thesis: the 1 m, 15 s circle).
    pub trajectory: TrajectoryConfig,
    /// Command limits (the trajectory is checked against them; ω_c is saturated to them).
    pub limits: CommandLimits,
}

impl Default for OrioloTrackerConfig {
    fn default() -> Self {
        Self {
            kp1: 0.23,
            kd1: 0.515,
            kp2: 0.059,
            kd2: 0.35,
            epsilon_min_m_s: 0.05,
            trajectory: TrajectoryConfig::default(),
            limits: CommandLimits::RMP100,
        }
    }
}

impl OrioloTrackerConfig {
    /// Positive gains, valid trajectory within the limits.
    pub fn validate(&self) -> Result<Trajectory, ConfigError> {
        positive("kp1", self.kp1)?;
        positive("kd1", self.kd1)?;
        positive("kp2", self.kp2)?;
        positive("kd2", self.kd2)?;
        positive("epsilon_min_m_s", self.epsilon_min_m_s)?;
        self.limits.validate().map_err(|e| e.within("limits"))?;
        let tr = Trajectory::new(&self.trajectory).map_err(|e| e.within("trajectory"))?;
        tr.check_limits(&self.limits)
            .map_err(|e| ConfigError::invalid("trajectory", e.to_string()))?;
        Ok(tr)
    }
}

/// The Oriolo et al. trajectory tracker (3.8) + (3.19) with reference-acceleration feed-forward.
/// Factory name `oriolo-tracker`.
#[derive(Debug, Clone)]
pub struct OrioloTracker {
    cfg: OrioloTrackerConfig,
    trajectory: Trajectory,
    comp: Compensator,
    t0_s: Option<f64>,
    last_time_s: Option<f64>,
    signals: [Signal; 11],
}

impl OrioloTracker {
    /// A tracker from a validated configuration (the trajectory is checked against the limits).
    pub fn new(cfg: OrioloTrackerConfig) -> Result<Self, ConfigError> {
        let trajectory = cfg.validate()?;
        Ok(Self {
            comp: Compensator {
                epsilon: 0.0,
                epsilon_dot: 0.0,
                eps_min: cfg.epsilon_min_m_s,
                max_v: cfg.limits.max_v_m_s,
                max_omega: cfg.limits.max_omega_rad_s,
            },
            cfg,
            trajectory,
            t0_s: None,
            last_time_s: None,
            signals: [
                ("x_d_m", 0.0),
                ("y_d_m", 0.0),
                ("theta_d_rad", 0.0),
                ("v_d_m_s", 0.0),
                ("omega_d_rad_s", 0.0),
                ("x_err_m", 0.0),
                ("y_err_m", 0.0),
                ("epsilon_m_s", 0.0),
                ("u1_m_s2", 0.0),
                ("u2_m_s2", 0.0),
                ("guard", 0.0),
            ],
        })
    }

    /// The reference trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The configuration in use.
    pub fn config(&self) -> &OrioloTrackerConfig {
        &self.cfg
    }
}

impl Controller for OrioloTracker {
    fn name(&self) -> &'static str {
        "oriolo-tracker"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        if self.last_time_s.is_none() {
            self.t0_s = Some(obs.time_s);
            self.comp.epsilon = obs
                .forward_velocity_m_s
                .clamp(-self.cfg.limits.max_v_m_s, self.cfg.limits.max_v_m_s);
            self.comp.epsilon_dot = 0.0;
        } else {
            self.comp.advance(dt);
        }
        self.last_time_s = Some(obs.time_s);
        let t = obs.time_s - self.t0_s.unwrap_or(obs.time_s);
        let r = self.trajectory.sample(t);
        let th = obs.pose.theta_rad;
        let (s, c) = th.sin_cos();
        let xd = self.comp.epsilon * c;
        let yd = self.comp.epsilon * s;
        let ex = r.x_m - obs.pose.x_m;
        let ey = r.y_m - obs.pose.y_m;
        let u1 = r.ax_m_s2 + self.cfg.kp1 * ex + self.cfg.kd1 * (r.vx_m_s - xd);
        let u2 = r.ay_m_s2 + self.cfg.kp2 * ey + self.cfg.kd2 * (r.vy_m_s - yd);
        let (v, w, guard) = self.comp.output(u1, u2, th, 1.0);
        if !v.is_finite() || !w.is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "omega_c" });
        }
        let vals = [
            r.x_m,
            r.y_m,
            r.theta_rad,
            r.v_m_s,
            r.omega_rad_s,
            ex,
            ey,
            self.comp.epsilon,
            u1,
            u2,
            f64::from(u8::from(guard)),
        ];
        for (sig, v) in self.signals.iter_mut().zip(vals) {
            sig.1 = v;
        }
        Ok(VelocityCommand::new(v, w))
    }

    fn reset(&mut self) {
        self.t0_s = None;
        self.last_time_s = None;
        self.comp.epsilon = 0.0;
        self.comp.epsilon_dot = 0.0;
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }
}
