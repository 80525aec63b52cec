//! The reduced nonlinear dynamics (4.4) of the RMP: `M(q) q̈ + C(q, q̇) q̇ + g(q) = B τ`.
//!
//! # Coordinates and signs
//! - `q = [x, θ, α]`: forward displacement of the axle midpoint along the heading (the integral of
//!   the forward speed), heading (counter-clockwise positive), pitch of the body.
//! - **Pitch `α` is positive when the body leans forward** (its centre of mass ahead of the axle,
//!   in the direction of positive `x`). Upright is `α = 0`; `α̇ > 0` tips it further forward.
//! - State `z = [x, θ, α, ẋ, θ̇, α̇]`, input `τ = [τ_l, τ_r]`: the motor torque at each wheel
//!   axle, N·m, positive when it drives the wheel forward (see CONTRACTS.md).
//!
//! # Derivation (thesis appendix B.1, redone)
//! With `v = ẋ`, `ω = θ̇`, the kinetic energy of the pendulum (com at `l_p` from the axle) and of
//! the two rolling wheels (`φ̇_{l,r} = (v ∓ L ω)/r`, (4.3)) is
//!
//! ```text
//! K = ½ m_p [(v + l_p cα α̇)² + (l_p sα α̇)² + (l_p sα ω)²] + ½ I_py α̇² + ½ (I_px s²α + I_pz c²α) ω²
//!   + ½ (m_l + I_ly/r²)(v − Lω)² + ½ (m_r + I_ry/r²)(v + Lω)² + ½ (I_lz + I_rz) ω²
//! U = m_p g l_p cos α
//! ```
//!
//! so `K = ½ q̇ᵀ M(α) q̇` with
//!
//! ```text
//! m11 = m_p + m_l + m_r + (I_ly + I_ry)/r²            (= h of chapter 7, with m_b = 0)
//! m12 = L [(m_r + I_ry/r²) − (m_l + I_ly/r²)]          (0 for identical wheels)
//! m13 = m_p l_p cos α
//! m22 = I_lz + I_rz + I_pz + L² (m_l + m_r + (I_ly + I_ry)/r²) + (m_p l_p² + I_px − I_pz) sin² α
//! m33 = m_p l_p² + I_py,         m23 = 0
//! ```
//!
//! `C` holds the Christoffel terms of `M(α)` plus the two terms that the no-side-slip constraint
//! adds (the equations for the group variables `x, θ` are Euler–Poincaré/Hamel equations, not
//! plain Lagrange ones):
//!
//! ```text
//! C = [ 0            −m_p l_p sα ω    −m_p l_p sα α̇ ]
//!     [ m_p l_p sα ω   k sα cα α̇       k sα cα ω    ]      k = m_p l_p² + I_px − I_pz
//!     [ 0            −k sα cα ω        0            ]
//! g = [0, 0, −m_p g l_p sin α]
//! ```
//!
//! The input map follows from the power the motors deliver, `τ_i (φ̇_i − α̇)`: each motor sits
//! in the body and turns the wheel *relative to the body*, so its torque reacts on the pitch:
//!
//! ```text
//! B = [ 1/r   1/r ]                (InputMap::BodyReaction, the default)
//!     [ −L/r  L/r ]
//!     [ −1    −1  ]
//! ```
//!
//! Assumptions (as in the thesis): flat floor, rolling without slip, wheels axisymmetric (their
//! two diametral inertias equal, `I_lz`), wheel centres at constant height. The derivation is
//! checked in `tests/dynamics.rs` against an independent numerical one: the unconstrained
//! Lagrangian in `ρ = [X, Y, θ, α, φ_l, φ_r]` of appendix B.1, differentiated numerically and
//! projected onto the admissible velocities `ρ̇ = S(ρ) q̇`, `q̈ = (SᵀMS)⁻¹ Sᵀ(Eτ − MṠq̇ − Cρ̇ − g)`.
//!
//! # Differences from the printed (4.4) and why
//! - **Side-slip constraint terms**: the print has `C₁₂ = C₂₁ = 0`. The forward equation misses the
//!   centripetal `−m_p l_p sin α ω²` of the leaning centre of mass and the yaw equation the
//!   matching `m_p l_p sin α v ω`. They are quadratic in velocity, so the linearisation at rest
//!   (chapter 7) is unchanged; they matter when turning while leaning. Together they form a
//!   skew-symmetric part of `C`, so `Ṁ − 2C` stays skew and energy is conserved.
//! - **m22** is garbled in the print (`I_ix + I_px + I_rx`, `(I_rx − I_rx)`, `(I_iy − I_ry)`);
//!   the derivation gives the form above (appendix B's `(I_px − I_pz) sin²α` and `+(I_ly +
//!   I_ry) L²/r²` agree with it).
//! - **c1** is printed in (4.4) as `(m_p l_p² + (I_px − I_pz)) cα sα` and in appendix B as
//!   `(m_p l_p² − (I_px − I_pz)) cα sα`; the Christoffel symbols of `m22` give the former (`k`).
//! - **Input map**: the thesis uses absolute wheel angles with no `α̇` in the constraint, so its
//!   torques do not react on the body (`B₃ = [0, 0]`): [`InputMap::ThesisPrinted`]. That is not the
//!   RMP (its motors are in the body), so the simulator and controllers use
//!   [`InputMap::BodyReaction`]; the printed variant stays available to reproduce chapter 7.

use crate::math;
use crate::params::{ParameterError, Parameters};
use crate::pose::Pose;
use nalgebra::{Matrix3, Matrix3x2, SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Dynamic state `[x, θ, α, ẋ, θ̇, α̇]` (m, rad, rad, m/s, rad/s, rad/s).
pub type State = SVector<f64, 6>;
/// Input `[τ_l, τ_r]`, wheel-axle torques, N·m.
pub type Input = Vector2<f64>;

/// Names of the state components, in order (used in JSON reports and logs).
pub const STATE_NAMES: [&str; 6] = ["x", "theta", "alpha", "x_dot", "theta_dot", "alpha_dot"];
/// Names of the input components, in order.
pub const INPUT_NAMES: [&str; 2] = ["tau_left", "tau_right"];

/// Indices into [`State`] and [`Input`].
pub mod index {
    /// Forward displacement `x`, m.
    pub const X: usize = 0;
    /// Heading `θ`, rad.
    pub const THETA: usize = 1;
    /// Pitch `α`, rad (positive leaning forward).
    pub const ALPHA: usize = 2;
    /// Forward speed `ẋ`, m/s.
    pub const X_DOT: usize = 3;
    /// Yaw rate `θ̇`, rad/s.
    pub const THETA_DOT: usize = 4;
    /// Pitch rate `α̇`, rad/s.
    pub const ALPHA_DOT: usize = 5;
    /// Left wheel torque `τ_l`, N·m.
    pub const TAU_LEFT: usize = 0;
    /// Right wheel torque `τ_r`, N·m.
    pub const TAU_RIGHT: usize = 1;
}

/// How the wheel torques enter the generalized forces of (4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InputMap {
    /// The motors sit in the body: torque on the wheel, reaction `−τ` on the pitch. Physically
    /// right for the RMP; the default.
    #[default]
    BodyReaction,
    /// The thesis' model (chapter 7 numbers): no reaction on the pitch.
    ThesisPrinted,
}

/// Parameter combinations of the model, computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Constants {
    pub m11: f64,
    pub m12: f64,
    /// `m_p l_p` (multiplies `cos α` in `m13`).
    pub m13: f64,
    pub m22_0: f64,
    /// `k = m_p l_p² + I_px − I_pz` (multiplies `sin² α` in `m22`).
    pub m22_sin2: f64,
    pub m33: f64,
    /// `m_p g l_p`.
    pub mgl: f64,
    pub inv_r: f64,
    pub l_over_r: f64,
}

impl Constants {
    pub(crate) fn from_parameters(p: &Parameters) -> Self {
        let r = p.wheel_radius_m;
        let l = p.half_track_m;
        let pe = &p.pendulum;
        let (wl, wr) = (&p.left_wheel, &p.right_wheel);
        let eff_l = wl.mass_kg + wl.inertia_spin_kg_m2 / (r * r);
        let eff_r = wr.mass_kg + wr.inertia_spin_kg_m2 / (r * r);
        let mpl = pe.mass_kg * pe.com_distance_m;
        Constants {
            m11: pe.mass_kg + eff_l + eff_r,
            m12: l * (eff_r - eff_l),
            m13: mpl,
            m22_0: wl.inertia_diametral_kg_m2
                + wr.inertia_diametral_kg_m2
                + pe.inertia_z_kg_m2
                + l * l * (eff_l + eff_r),
            m22_sin2: mpl * pe.com_distance_m + pe.inertia_x_kg_m2 - pe.inertia_z_kg_m2,
            m33: mpl * pe.com_distance_m + pe.inertia_y_kg_m2,
            mgl: mpl * p.gravity_m_s2,
            inv_r: 1.0 / r,
            l_over_r: l / r,
        }
    }
}

/// The nonlinear model (4.4) of one robot: mass matrix, Coriolis, gravity, input map, forward
/// dynamics, RK4 integration, energy. Pure and deterministic; no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    params: Parameters,
    input_map: InputMap,
    c: Constants,
}

/// A dynamic state plus the planar position of the axle midpoint (4.2), so that a simulation
/// also knows where the robot is on the floor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanarState {
    /// The dynamic state `[x, θ, α, ẋ, θ̇, α̇]`.
    pub state: State,
    /// World x of the axle midpoint, m.
    pub x_m: f64,
    /// World y of the axle midpoint, m.
    pub y_m: f64,
}

impl PlanarState {
    /// The floor pose (heading from the dynamic state).
    pub fn pose(&self) -> Pose {
        Pose::new(self.x_m, self.y_m, self.state[index::THETA])
    }
}

impl Dynamics {
    /// The model of a validated parameter set, with the physically right [`InputMap::BodyReaction`].
    pub fn new(params: Parameters) -> Result<Self, ParameterError> {
        params.validate()?;
        Ok(Dynamics {
            params,
            input_map: InputMap::BodyReaction,
            c: Constants::from_parameters(&params),
        })
    }

    /// The RMP-100 of table 4.2.
    pub fn rmp100() -> Self {
        let params = Parameters::rmp100();
        Dynamics {
            params,
            input_map: InputMap::BodyReaction,
            c: Constants::from_parameters(&params),
        }
    }

    /// The same model with another input map (e.g. [`InputMap::ThesisPrinted`] to reproduce the
    /// thesis' chapter 7 numbers).
    pub fn with_input_map(mut self, input_map: InputMap) -> Self {
        self.input_map = input_map;
        self
    }

    /// The parameters.
    pub fn parameters(&self) -> &Parameters {
        &self.params
    }

    /// The input map in use.
    pub fn input_map(&self) -> InputMap {
        self.input_map
    }

    /// Mass (inertia) matrix `M(α)` of (4.4); symmetric positive definite for valid parameters.
    #[inline]
    pub fn mass_matrix(&self, alpha_rad: f64) -> Matrix3<f64> {
        let (s, co) = math::sin_cos(alpha_rad);
        let c = &self.c;
        let m13 = c.m13 * co;
        let m22 = c.m22_0 + c.m22_sin2 * s * s;
        Matrix3::new(c.m11, c.m12, m13, c.m12, m22, 0.0, m13, 0.0, c.m33)
    }

    /// `dM/dα`: `M` depends on the pitch only, so `Ṁ = (dM/dα) α̇`.
    pub fn mass_matrix_pitch_derivative(&self, alpha_rad: f64) -> Matrix3<f64> {
        let (s, co) = math::sin_cos(alpha_rad);
        let c = &self.c;
        let d13 = -c.m13 * s;
        let d22 = 2.0 * c.m22_sin2 * s * co;
        Matrix3::new(0.0, 0.0, d13, 0.0, d22, 0.0, d13, 0.0, 0.0)
    }

    /// Coriolis/centrifugal matrix `C(q, q̇)` of (4.4) (Christoffel terms plus the side-slip
    /// constraint terms; see the module docs), for `q̇ = [ẋ, θ̇, α̇]`.
    pub fn coriolis_matrix(&self, alpha_rad: f64, qd: &Vector3<f64>) -> Matrix3<f64> {
        let (s, co) = math::sin_cos(alpha_rad);
        let c = &self.c;
        let (w, ad) = (qd[1], qd[2]);
        let ksc = c.m22_sin2 * s * co;
        let nh = c.m13 * s * w;
        Matrix3::new(
            0.0,
            -nh,
            -c.m13 * s * ad,
            nh,
            ksc * ad,
            ksc * w,
            0.0,
            -ksc * w,
            0.0,
        )
    }

    /// Gravity vector `g(q) = ∂U/∂q = [0, 0, −m_p g l_p sin α]` of (4.4).
    pub fn gravity_vector(&self, alpha_rad: f64) -> Vector3<f64> {
        Vector3::new(0.0, 0.0, -self.c.mgl * math::sin(alpha_rad))
    }

    /// Input map `B` (3×2): generalized forces `[F_x, τ_θ, τ_α] = B [τ_l, τ_r]`.
    pub fn input_matrix(&self) -> Matrix3x2<f64> {
        let c = &self.c;
        let react = match self.input_map {
            InputMap::BodyReaction => -1.0,
            InputMap::ThesisPrinted => 0.0,
        };
        Matrix3x2::new(c.inv_r, c.inv_r, -c.l_over_r, c.l_over_r, react, react)
    }

    /// Rate at which each motor turns its wheel: relative to the body (`φ̇ − α̇`) with
    /// [`InputMap::BodyReaction`], relative to the floor (`φ̇`) with the thesis' map. This is the
    /// speed the friction model and the motor's back-EMF see, rad/s.
    #[inline]
    pub fn motor_rates_rad_s(&self, state: &State) -> Input {
        let c = &self.c;
        let v = state[index::X_DOT] * c.inv_r;
        let w = state[index::THETA_DOT] * c.l_over_r;
        let ad = match self.input_map {
            InputMap::BodyReaction => state[index::ALPHA_DOT],
            InputMap::ThesisPrinted => 0.0,
        };
        Input::new(v - w - ad, v + w - ad)
    }

    /// Absolute wheel rates `[φ̇_l, φ̇_r]` of (4.3), rad/s.
    pub fn wheel_rates_rad_s(&self, state: &State) -> Input {
        let c = &self.c;
        let v = state[index::X_DOT] * c.inv_r;
        let w = state[index::THETA_DOT] * c.l_over_r;
        Input::new(v - w, v + w)
    }

    /// Friction torque on each wheel (zero unless `parameters().friction` is active), N·m.
    #[inline]
    pub fn friction_torques(&self, state: &State) -> Input {
        let f = &self.params.friction;
        if !f.is_active() {
            return Input::zeros();
        }
        let w = self.motor_rates_rad_s(state);
        Input::new(f.torque_nm(w[0]), f.torque_nm(w[1]))
    }

    /// Generalized accelerations `q̈ = M⁻¹ (B (τ + τ_f) − C q̇ − g)`, the forward dynamics of (4.4).
    ///
    /// Uses the closed-form inverse of the structured `M` (its determinant is positive for valid
    /// parameters at every pitch). Non-finite inputs give non-finite outputs, never a panic.
    #[inline]
    pub fn accelerations(&self, state: &State, tau: &Input) -> Vector3<f64> {
        self.accelerations_with_external(state, tau, &Vector3::zeros())
    }

    /// Forward dynamics with an extra generalized force `q_ext = [F_x (N), τ_θ (N·m), τ_α (N·m)]`
    /// on the right-hand side: `q̈ = M⁻¹ (B (τ + τ_f) + q_ext − C q̇ − g)`. For forces the model
    /// does not know: a support or the floor touching the body (`[0, 0, τ]`), a push, a slope.
    /// A force `f` at a body point with position Jacobian `J` (∂position/∂q) enters as `Jᵀ f`.
    #[inline]
    pub fn accelerations_with_external(
        &self,
        state: &State,
        tau: &Input,
        q_ext: &Vector3<f64>,
    ) -> Vector3<f64> {
        let c = &self.c;
        let (s, co) = math::sin_cos(state[index::ALPHA]);
        let (v, w, ad) = (
            state[index::X_DOT],
            state[index::THETA_DOT],
            state[index::ALPHA_DOT],
        );
        let tau = if self.params.friction.is_active() {
            tau + self.friction_torques(state)
        } else {
            *tau
        };
        let (tl, tr) = (tau[0], tau[1]);
        let sum = tl + tr;
        let react = match self.input_map {
            InputMap::BodyReaction => -sum,
            InputMap::ThesisPrinted => 0.0,
        };
        let mpls = c.m13 * s;
        let ksc = c.m22_sin2 * s * co;
        // Right-hand side B τ + q_ext − C q̇ − g.
        let rhs = Vector3::new(
            sum * c.inv_r + mpls * (w * w + ad * ad) + q_ext[0],
            (tr - tl) * c.l_over_r - mpls * v * w - 2.0 * ksc * ad * w + q_ext[1],
            react + ksc * w * w + c.mgl * s + q_ext[2],
        );
        self.solve_mass_sc(s, co, &rhs)
    }

    /// `M(α)⁻¹ rhs` in closed form (e.g. the velocity change `M⁻¹ Jᵀ p` of an impulse `p`).
    #[inline]
    pub fn solve_mass_matrix(&self, alpha_rad: f64, rhs: &Vector3<f64>) -> Vector3<f64> {
        let (s, co) = math::sin_cos(alpha_rad);
        self.solve_mass_sc(s, co, rhs)
    }

    #[inline(always)]
    fn solve_mass_sc(&self, s: f64, co: f64, r: &Vector3<f64>) -> Vector3<f64> {
        let c = &self.c;
        // M = [[a, b, d], [b, e, 0], [d, 0, f]].
        let (a, b, d, e, f) = (
            c.m11,
            c.m12,
            c.m13 * co,
            c.m22_0 + c.m22_sin2 * s * s,
            c.m33,
        );
        let af_dd = a * f - d * d;
        let inv_det = 1.0 / (e * af_dd - b * b * f);
        let i11 = e * f;
        let i12 = -b * f;
        let i13 = -d * e;
        let i22 = af_dd;
        let i23 = b * d;
        let i33 = a * e - b * b;
        Vector3::new(
            (i11 * r[0] + i12 * r[1] + i13 * r[2]) * inv_det,
            (i12 * r[0] + i22 * r[1] + i23 * r[2]) * inv_det,
            (i13 * r[0] + i23 * r[1] + i33 * r[2]) * inv_det,
        )
    }

    /// State derivative with an extra generalized force (see
    /// [`Dynamics::accelerations_with_external`]).
    #[inline]
    pub fn derivative_with_external(
        &self,
        state: &State,
        tau: &Input,
        q_ext: &Vector3<f64>,
    ) -> State {
        let qdd = self.accelerations_with_external(state, tau, q_ext);
        State::new(state[3], state[4], state[5], qdd[0], qdd[1], qdd[2])
    }

    /// State derivative `ż = [q̇, q̈]`.
    #[inline]
    pub fn derivative(&self, state: &State, tau: &Input) -> State {
        let qdd = self.accelerations(state, tau);
        State::new(state[3], state[4], state[5], qdd[0], qdd[1], qdd[2])
    }

    /// One classical Runge–Kutta (RK4) step of `dt_s` with the input held constant.
    #[inline]
    pub fn rk4_step(&self, state: &State, tau: &Input, dt_s: f64) -> State {
        let h = 0.5 * dt_s;
        let k1 = self.derivative(state, tau);
        let k2 = self.derivative(&(state + k1 * h), tau);
        let k3 = self.derivative(&(state + k2 * h), tau);
        let k4 = self.derivative(&(state + k3 * dt_s), tau);
        state + (k1 + (k2 + k3) * 2.0 + k4) * (dt_s / 6.0)
    }

    /// Derivative of a [`PlanarState`]: the dynamics plus the pose model (4.2).
    pub fn planar_derivative(&self, s: &PlanarState, tau: &Input) -> (State, f64, f64) {
        let d = self.derivative(&s.state, tau);
        let (sn, cs) = math::sin_cos(s.state[index::THETA]);
        let v = s.state[index::X_DOT];
        (d, v * cs, v * sn)
    }

    /// One RK4 step of the dynamics together with the planar position of the axle midpoint.
    pub fn rk4_step_planar(&self, s: &PlanarState, tau: &Input, dt_s: f64) -> PlanarState {
        let add = |base: &PlanarState, k: &(State, f64, f64), h: f64| PlanarState {
            state: base.state + k.0 * h,
            x_m: base.x_m + k.1 * h,
            y_m: base.y_m + k.2 * h,
        };
        let h = 0.5 * dt_s;
        let k1 = self.planar_derivative(s, tau);
        let k2 = self.planar_derivative(&add(s, &k1, h), tau);
        let k3 = self.planar_derivative(&add(s, &k2, h), tau);
        let k4 = self.planar_derivative(&add(s, &k3, dt_s), tau);
        let w = dt_s / 6.0;
        PlanarState {
            state: s.state + (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * w,
            x_m: s.x_m + (k1.1 + 2.0 * (k2.1 + k3.1) + k4.1) * w,
            y_m: s.y_m + (k1.2 + 2.0 * (k2.2 + k3.2) + k4.2) * w,
        }
    }

    /// Kinetic energy `½ q̇ᵀ M q̇`, J.
    pub fn kinetic_energy_j(&self, state: &State) -> f64 {
        let qd = Vector3::new(state[3], state[4], state[5]);
        0.5 * qd.dot(&(self.mass_matrix(state[index::ALPHA]) * qd))
    }

    /// Potential energy `U = m_p g l_p cos α` (zero at the axle height), J.
    pub fn potential_energy_j(&self, state: &State) -> f64 {
        self.c.mgl * math::cos(state[index::ALPHA])
    }

    /// Total mechanical energy, J. Conserved by the unforced, frictionless model.
    pub fn energy_j(&self, state: &State) -> f64 {
        self.kinetic_energy_j(state) + self.potential_energy_j(state)
    }

    /// Mechanical power the inputs deliver, `τ · (motor rates)`, W (`dE/dt` without friction).
    pub fn input_power_w(&self, state: &State, tau: &Input) -> f64 {
        tau.dot(&self.motor_rates_rad_s(state))
    }

    pub(crate) fn constants(&self) -> &Constants {
        &self.c
    }
}
