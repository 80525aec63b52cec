//! Tanner and Kyriakopoulos (2003): a discontinuous kinematic posture law with a backstepping
//! layer to acceleration inputs (thesis §3.2.2, experiments §6.1.2).
//!
//! # Kinematic law (3.13)–(3.14)
//! In the goal frame, with p = (x, y), h(θ) = (cos θ, sin θ) and the dipole field
//! f(p) = (x² − y², 2xy) — tangent to the circles through the goal that touch the x axis there —
//! the desired velocities are (the dots printed over v_d, ω_d are damage):
//!
//! - (3.13) `v_d = k_v σ(x) [(y² − x²) cos θ − 2xy sin θ] = −k_v σ(x) ⟨f(p), h(θ)⟩`, with
//!   `σ(x) = tanh(x / s)` (thesis: tanh x, i.e. s = 1 m; `sign_smoothing_m`),
//! - (3.14) `ω_d = k_ω e_θ`, `e_θ = θ_f − θ` reduced modulo π to [−π/2, π/2), where
//!   `θ_f = atan2(2xy, x² − y²)` is the direction of f. The thesis prints
//!   `atan(2xy/(x² − y²)) − θ`; the field has no orientation (v_d's sign picks the direction of
//!   travel), so the error is taken modulo π, which also removes the division by zero on x² = y².
//!
//! Moving along the field the robot slides along one of those circles into the goal and arrives
//! tangent to the x axis, i.e. with θ → 0. v_d scales with the squared distance, so the
//! approach is slow near the goal: an ideal simulation gives |p| ≈ 0.30 m at 20 s and 0.10 m at
//! 150 s from (−1, 1, 0) (the thesis: "x does not quite reach zero").
//!
//! # Backstepping (replaces the damaged (3.17)–(3.18))
//! The RMP takes velocity commands; the law is applied through the accelerations w₁ = v̇,
//! w₂ = ω̇, integrated into commands by (3.15)–(3.16): `v_c = ∫w₁ dt`, `ω_c = ∫w₂ dt`.
//! Let ṽ = v − v_d and ω̃ = ω − ω_d and take the Lyapunov function
//!
//! `V = λ V_k + ½ ṽ² + ½ ω̃²`, `V_k = ½ (x² + y²)`, λ ≥ 0 (`coupling`).
//!
//! Along ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, v̇ = w₁, ω̇ = w₂:
//!
//! `V̇ = λ ⟨p, h⟩ v + ṽ (w₁ − v̇_d) + ω̃ (w₂ − ω̇_d)`
//! `  = λ ⟨p, h⟩ v_d + ṽ (λ ⟨p, h⟩ + w₁ − v̇_d) + ω̃ (w₂ − ω̇_d)`   (v = v_d + ṽ).
//!
//! Choosing
//!
//! - `w₁ = v̇_d − λ ⟨p, h⟩ − K_v ṽ`,
//! - `w₂ = ω̇_d − K_ω ω̃`
//!
//! cancels the cross terms and leaves the dissipation equality
//!
//! `V̇ = λ V̇_k|_{v = v_d} − K_v ṽ² − K_ω ω̃²`,
//!
//! i.e. the velocity errors decay exponentially (rates K_v, K_ω: thesis k_xv = 0.225,
//! k_zω = 0.616) and V decreases whenever the kinematic law decreases V_k — when the heading
//! is aligned with the field, `V̇_k|_{v=v_d} = −k_v σ(x) x r² ≤ 0`. The derivatives of the
//! desired velocities are analytic:
//!
//! - `v̇_d = −k_v [σ'(x) ẋ ⟨f, h⟩ + σ(x)(⟨ḟ, h⟩ + ⟨f, ḣ⟩)]`, `σ' = (1 − σ²)/s`,
//!   `ḟ = (2xẋ − 2yẏ, 2ẋy + 2xẏ)`, `ḣ = ω (−sin θ, cos θ)`;
//! - `ω̇_d = k_ω (θ̇_f − ω)`, `θ̇_f = (f₁ ḟ₂ − f₂ ḟ₁)/|f|²`;
//!
//! evaluated with the controller's own v, ω (the integrator states, i.e. the commands — the
//! plant is assumed to follow them). On the switching set of the law (|e_θ| = π/2 and the
//! origin) v_d and ω_d jump; V jumps with them (the nonsmooth case Tanner and Kyriakopoulos
//! treat with generalised gradients) and decreases again between switches. The jumps are
//! exposed in the signal `switches`. λ (default 0.02 1/s²) adds a mild pull towards the goal;
//! λ = 0 tracks the kinematic law exactly (and reproduces the slow approach of the thesis).
//!
//! # Final heading alignment (an addition to the thesis)
//! Near the goal the field direction θ_f = 2·atan2(y, x) turns faster than the robot can follow
//! (θ̇_f ∝ v/r) and v_d ∝ r² vanishes, so the law leaves the final heading to chance: in the
//! simulator with the balance loop's disturbances it ends anywhere. As for the Oriolo regulator
//! ([`crate::unicycle::oriolo`]) a last phase (`heading_alignment`, on by default, 2 cm) stops
//! and turns on the spot to the goal heading, and hands back to the law if the position
//! drifts beyond `release_distance_m`.

use rmp_model::Pose;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, finite, non_negative, positive};
use crate::controller::ControllerEvent;
use crate::controller::{ControlFault, Controller, Signal, check_observation};
use crate::observation::{Observation, VelocityCommand};
use crate::safety::CommandLimits;
use crate::unicycle::in_goal_frame;
use crate::unicycle::oriolo::{HeadingAlignmentConfig, RegulatorPhase};

/// Configuration of [`TannerRegulator`]; defaults are the thesis' gains (§6.1.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TannerRegulatorConfig {
    /// k_v of (3.13) (1/(m·s)). Thesis 0.355.
    pub kv: f64,
    /// k_ω of (3.14) (1/s). Thesis 0.633.
    pub komega: f64,
    /// K_v, the speed-error decay rate of the backstepping layer (1/s). Thesis k_xv = 0.225.
    pub kv_backstep: f64,
    /// K_ω, the yaw-rate-error decay rate (1/s). Thesis k_zω = 0.616.
    pub komega_backstep: f64,
    /// λ, weight of the position potential in the Lyapunov function (1/s²).
    pub coupling: f64,
    /// s in σ(x) = tanh(x/s) (m). Thesis: 1 m.
    pub sign_smoothing_m: f64,
    /// Goal posture (thesis: the origin).
    pub goal: Pose,
    /// Final heading alignment (see the module docs); default on, 2 cm position tolerance.
    pub heading_alignment: HeadingAlignmentConfig,
    /// Command limits (the integrators are kept within them).
    pub limits: CommandLimits,
}

impl Default for TannerRegulatorConfig {
    fn default() -> Self {
        Self {
            kv: 0.355,
            komega: 0.633,
            kv_backstep: 0.225,
            komega_backstep: 0.616,
            coupling: 0.02,
            sign_smoothing_m: 1.0,
            goal: Pose::ORIGIN,
            heading_alignment: HeadingAlignmentConfig {
                position_tolerance_m: 0.02,
                ..HeadingAlignmentConfig::default()
            },
            limits: CommandLimits::RMP100,
        }
    }
}

impl TannerRegulatorConfig {
    /// Positive gains, finite goal, valid limits.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("kv", self.kv)?;
        positive("komega", self.komega)?;
        positive("kv_backstep", self.kv_backstep)?;
        positive("komega_backstep", self.komega_backstep)?;
        non_negative("coupling", self.coupling)?;
        positive("sign_smoothing_m", self.sign_smoothing_m)?;
        finite("goal.x_m", self.goal.x_m)?;
        finite("goal.y_m", self.goal.y_m)?;
        finite("goal.theta_rad", self.goal.theta_rad)?;
        self.heading_alignment
            .validate()
            .map_err(|e| e.within("heading_alignment"))?;
        self.limits.validate().map_err(|e| e.within("limits"))
    }
}

/// The kinematic law and its derivatives at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicLaw {
    /// v_d (3.13) (m/s).
    pub v_d: f64,
    /// ω_d (3.14) (rad/s).
    pub omega_d: f64,
    /// dv_d/dt along the motion (m/s²).
    pub v_d_dot: f64,
    /// dω_d/dt along the motion (rad/s²).
    pub omega_d_dot: f64,
    /// Heading error to the field, modulo π (rad).
    pub heading_error_rad: f64,
    /// ⟨p, h⟩ = ∂V_k/∂p · h (m).
    pub p_dot_h_m: f64,
}

impl TannerRegulatorConfig {
    /// Evaluate (3.13)–(3.14) and their time derivatives at goal-frame (x, y, θ) moving with
    /// (v, ω).
    pub fn law(&self, x: f64, y: f64, th: f64, v: f64, w: f64) -> KinematicLaw {
        let (s, c) = th.sin_cos();
        let sm = self.sign_smoothing_m;
        let sigma = (x / sm).tanh();
        let dsigma = (1.0 - sigma * sigma) / sm;
        let f1 = x * x - y * y;
        let f2 = 2.0 * x * y;
        let fh = f1 * c + f2 * s;
        let v_d = -self.kv * sigma * fh;
        let xd = v * c;
        let yd = v * s;
        let f1d = 2.0 * x * xd - 2.0 * y * yd;
        let f2d = 2.0 * xd * y + 2.0 * x * yd;
        let fdot_h = f1d * c + f2d * s;
        let f_hdot = w * (-f1 * s + f2 * c);
        let v_d_dot = -self.kv * (dsigma * xd * fh + sigma * (fdot_h + f_hdot));

        let theta_f = f2.atan2(f1);
        let mut e = theta_f - th;
        e -= core::f64::consts::PI * (e / core::f64::consts::PI + 0.5).floor();
        let omega_d = self.komega * e;
        let f_norm2 = f1 * f1 + f2 * f2;
        let theta_f_dot = if f_norm2 > 1e-24 {
            (f1 * f2d - f2 * f1d) / f_norm2
        } else {
            0.0
        };
        let omega_d_dot = self.komega * (theta_f_dot - w);
        KinematicLaw {
            v_d,
            omega_d,
            v_d_dot,
            omega_d_dot,
            heading_error_rad: e,
            p_dot_h_m: x * c + y * s,
        }
    }

    /// The Lyapunov function V = λ·½r² + ½ṽ² + ½ω̃² at goal-frame (x, y, θ) with velocities
    /// (v, ω) (see the module docs).
    pub fn lyapunov(&self, x: f64, y: f64, th: f64, v: f64, w: f64) -> f64 {
        let law = self.law(x, y, th, v, w);
        let ev = v - law.v_d;
        let ew = w - law.omega_d;
        0.5 * self.coupling * (x * x + y * y) + 0.5 * ev * ev + 0.5 * ew * ew
    }
}

/// Tanner–Kyriakopoulos posture regulator with the backstepping derived in the module docs.
/// Factory name `tanner-regulator`.
#[derive(Debug, Clone)]
pub struct TannerRegulator {
    cfg: TannerRegulatorConfig,
    v_c: f64,
    omega_c: f64,
    w1: f64,
    w2: f64,
    last_time_s: Option<f64>,
    last_heading_error: f64,
    switches: u64,
    phase: RegulatorPhase,
    event: Option<ControllerEvent>,
    signals: [Signal; 12],
}

impl TannerRegulator {
    /// A regulator from a validated configuration.
    pub fn new(cfg: TannerRegulatorConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            v_c: 0.0,
            omega_c: 0.0,
            w1: 0.0,
            w2: 0.0,
            last_time_s: None,
            last_heading_error: 0.0,
            switches: 0,
            phase: RegulatorPhase::Approach,
            event: None,
            signals: [
                ("v_d_m_s", 0.0),
                ("omega_d_rad_s", 0.0),
                ("v_err_m_s", 0.0),
                ("omega_err_rad_s", 0.0),
                ("w1_m_s2", 0.0),
                ("w2_rad_s2", 0.0),
                ("heading_err_rad", 0.0),
                ("lyapunov", 0.0),
                ("distance_m", 0.0),
                ("switches", 0.0),
                ("p_dot_h_m", 0.0),
                ("phase", 0.0),
            ],
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &TannerRegulatorConfig {
        &self.cfg
    }

    /// The current phase (approach under the law, heading alignment, hold).
    pub fn phase(&self) -> RegulatorPhase {
        self.phase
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

    /// How many times the kinematic law switched branch (e_θ jumped by π) so far.
    pub fn switches(&self) -> u64 {
        self.switches
    }
}

impl Controller for TannerRegulator {
    fn name(&self) -> &'static str {
        "tanner-regulator"
    }

    fn step(&mut self, obs: &Observation) -> Result<VelocityCommand, ControlFault> {
        let dt = check_observation(obs, self.last_time_s)?;
        let lim = self.cfg.limits;
        if self.last_time_s.is_none() {
            self.v_c = obs
                .forward_velocity_m_s
                .clamp(-lim.max_v_m_s, lim.max_v_m_s);
            self.omega_c = obs
                .yaw_rate_rad_s
                .clamp(-lim.max_omega_rad_s, lim.max_omega_rad_s);
        } else {
            // (3.15)–(3.16), forward Euler, kept within the platform limits (anti-windup).
            self.v_c = (self.v_c + dt * self.w1).clamp(-lim.max_v_m_s, lim.max_v_m_s);
            self.omega_c =
                (self.omega_c + dt * self.w2).clamp(-lim.max_omega_rad_s, lim.max_omega_rad_s);
        }
        let first = self.last_time_s.is_none();
        self.last_time_s = Some(obs.time_s);

        let (x, y, th) = in_goal_frame(&obs.pose, &self.cfg.goal);
        self.event = None;
        let align = self.cfg.heading_alignment;
        if align.enabled {
            let dist = x.hypot(y);
            match self.phase {
                RegulatorPhase::Approach => {
                    if dist <= align.position_tolerance_m
                        && self.v_c.abs() <= align.speed_tolerance_m_s
                    {
                        self.set_phase(RegulatorPhase::Align, obs.time_s);
                    }
                }
                RegulatorPhase::Align | RegulatorPhase::Hold => {
                    if dist > align.release_distance_m {
                        self.set_phase(RegulatorPhase::Approach, obs.time_s);
                    } else if th.abs() < align.heading_tolerance_rad {
                        self.set_phase(RegulatorPhase::Hold, obs.time_s);
                    } else if th.abs() > 2.0 * align.heading_tolerance_rad {
                        self.set_phase(RegulatorPhase::Align, obs.time_s);
                    }
                }
            }
            if self.phase != RegulatorPhase::Approach {
                // Stop, then turn on the spot to the goal heading; the integrators restart
                // from this command if the law takes over again.
                self.v_c = 0.0;
                self.omega_c = if self.phase == RegulatorPhase::Align {
                    (-align.heading_gain_1_s * th).clamp(-lim.max_omega_rad_s, lim.max_omega_rad_s)
                } else {
                    0.0
                };
                self.w1 = 0.0;
                self.w2 = 0.0;
                for (s, v) in self.signals.iter_mut().zip([0.0; 12]) {
                    s.1 = v;
                }
                self.signals[6].1 = th;
                self.signals[8].1 = x.hypot(y);
                self.signals[9].1 = self.switches as f64;
                self.signals[11].1 = self.phase.code();
                return Ok(VelocityCommand::new(self.v_c, self.omega_c));
            }
        }
        let law = self.cfg.law(x, y, th, self.v_c, self.omega_c);
        let ev = self.v_c - law.v_d;
        let ew = self.omega_c - law.omega_d;
        self.w1 = law.v_d_dot - self.cfg.coupling * law.p_dot_h_m - self.cfg.kv_backstep * ev;
        self.w2 = law.omega_d_dot - self.cfg.komega_backstep * ew;
        // A switch of the discontinuous law: e_θ jumps by about π between two steps.
        if !first
            && (law.heading_error_rad - self.last_heading_error).abs()
                > core::f64::consts::FRAC_PI_2
        {
            self.switches += 1;
        }
        self.last_heading_error = law.heading_error_rad;
        if !self.w1.is_finite() || !self.w2.is_finite() {
            return Err(ControlFault::NonFiniteOutput { signal: "w" });
        }
        let lyap = 0.5 * self.cfg.coupling * (x * x + y * y) + 0.5 * ev * ev + 0.5 * ew * ew;
        let vals = [
            law.v_d,
            law.omega_d,
            ev,
            ew,
            self.w1,
            self.w2,
            law.heading_error_rad,
            lyap,
            x.hypot(y),
            self.switches as f64,
            law.p_dot_h_m,
            self.phase.code(),
        ];
        for (s, v) in self.signals.iter_mut().zip(vals) {
            s.1 = v;
        }
        Ok(VelocityCommand::new(self.v_c, self.omega_c))
    }

    fn reset(&mut self) {
        self.v_c = 0.0;
        self.omega_c = 0.0;
        self.w1 = 0.0;
        self.w2 = 0.0;
        self.last_time_s = None;
        self.switches = 0;
        self.last_heading_error = 0.0;
        self.phase = RegulatorPhase::Approach;
        self.event = None;
    }

    fn signals(&self) -> &[Signal] {
        &self.signals
    }

    fn take_event(&mut self) -> Option<ControllerEvent> {
        self.event.take()
    }
}
