//! The physical robot: rmp-model's nonlinear dynamics (4.4) with the planar pose (4.2),
//! integrated by classical RK4, plus what the model leaves out and a simulator needs: the extra
//! support that catches the body in tractor mode, the floor that stops a body that falls past
//! it, and pushes (impulses) on the body.
//!
//! Contacts are stiff damped unilateral springs on the pitch: a frictionless caster touching the
//! floor only pushes vertically, and a vertical force on a point of the body does virtual work
//! through the pitch alone, so its generalized force is a pure pitch torque
//! `τ_c = −max(0, k·δ + c·δ̇)·sign` (δ the penetration past the contact angle). It enters the
//! accelerations as `M(α)⁻¹ [0, 0, τ_c]`, inside every RK4 stage.

use rmp_model::dynamics::index;
use rmp_model::{Dynamics, Input, PlanarState, Pose, State};

/// Which tractor-mode supports the body has.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum SupportSides {
    /// A support ahead of and behind the axle (the default).
    #[default]
    Both,
    /// Only the front support.
    Front,
    /// Only the rear support.
    Rear,
    /// None: the body falls to the floor.
    None,
}

/// The third support point of tractor mode and the floor, as pitch stops.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupportConfig {
    /// Which supports exist (default both).
    pub sides: SupportSides,
    /// Pitch at which the body rests on its front support, rad (> 0). Default 0.26 rad
    /// (≈ 15°), a guess: the thesis adds a support but gives no angle.
    pub front_pitch_rad: f64,
    /// Pitch at which the body rests on its rear support, rad (< 0). Default −0.26 rad.
    pub rear_pitch_rad: f64,
    /// Pitch beyond which the body lies on the floor (both directions), rad. Default 1.45 rad
    /// (≈ 83°). Always present, so a falling body stops.
    pub floor_pitch_rad: f64,
    /// Contact stiffness, N·m/rad (default 20000: ≈ 1 mrad of sag at rest on the support).
    pub stiffness_nm_per_rad: f64,
    /// Contact damping, N·m·s/rad (default 600: ≈ 0.97 of critical on the RMP-100's pitch inertia).
    pub damping_nm_s_per_rad: f64,
}

impl Default for SupportConfig {
    fn default() -> Self {
        Self {
            sides: SupportSides::Both,
            front_pitch_rad: 0.26,
            rear_pitch_rad: -0.26,
            floor_pitch_rad: 1.45,
            stiffness_nm_per_rad: 20_000.0,
            damping_nm_s_per_rad: 600.0,
        }
    }
}

/// The robot's body and wheels.
#[derive(Debug, Clone)]
pub struct Plant {
    dynamics: Dynamics,
    state: PlanarState,
    front_rad: f64,
    rear_rad: f64,
    k: f64,
    c: f64,
    com_distance_m: f64,
    half_track_m: f64,
    wheel_radius_m: f64,
    diverged: u64,
}

impl Plant {
    /// A plant at the given initial state.
    pub fn new(dynamics: Dynamics, support: &SupportConfig, initial: PlanarState) -> Self {
        let p = *dynamics.parameters();
        let floor = support.floor_pitch_rad.abs();
        Self {
            dynamics,
            state: initial,
            front_rad: match support.sides {
                SupportSides::Both | SupportSides::Front => support.front_pitch_rad.min(floor),
                SupportSides::Rear | SupportSides::None => floor,
            },
            rear_rad: match support.sides {
                SupportSides::Both | SupportSides::Rear => support.rear_pitch_rad.max(-floor),
                SupportSides::Front | SupportSides::None => -floor,
            },
            k: support.stiffness_nm_per_rad,
            c: support.damping_nm_s_per_rad,
            com_distance_m: p.pendulum.com_distance_m,
            half_track_m: p.half_track_m,
            wheel_radius_m: p.wheel_radius_m,
            diverged: 0,
        }
    }

    /// The model.
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// The state.
    pub fn state(&self) -> &PlanarState {
        &self.state
    }

    /// Contact pitch torque at pitch `a`, pitch rate `ad`, N·m (0 when free).
    #[inline]
    fn contact_torque(&self, a: f64, ad: f64) -> f64 {
        if a > self.front_rad {
            let f = self.k * (a - self.front_rad) + self.c * ad;
            -f.max(0.0)
        } else if a < self.rear_rad {
            let f = self.k * (self.rear_rad - a) - self.c * ad;
            f.max(0.0)
        } else {
            0.0
        }
    }

    /// Whether the body touches a support or the floor.
    pub fn in_contact(&self) -> bool {
        let a = self.state.state[index::ALPHA];
        a > self.front_rad || a < self.rear_rad
    }

    /// `M(α)⁻¹ [0, 0, 1]`.
    fn inv_mass_pitch_column(&self, alpha: f64) -> [f64; 3] {
        let m = self.dynamics.mass_matrix(alpha);
        // M = [[a, b, d], [b, e, 0], [d, 0, f]]: third column of the inverse in closed form.
        let (a, b, d, e, f) = (m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 1)], m[(2, 2)]);
        let det = e * (a * f - d * d) - b * b * f;
        [-d * e / det, b * d / det, (a * e - b * b) / det]
    }

    #[inline]
    fn derivative(&self, z: &State, tau: &Input) -> State {
        let mut d = self.dynamics.derivative(z, tau);
        let a = z[index::ALPHA];
        let tc = self.contact_torque(a, z[index::ALPHA_DOT]);
        if tc != 0.0 {
            let col = self.inv_mass_pitch_column(a);
            d[3] += col[0] * tc;
            d[4] += col[1] * tc;
            d[5] += col[2] * tc;
        }
        d
    }

    /// One RK4 step of `dt_s` with wheel torques `[τ_l, τ_r]` held.
    ///
    /// The dynamic state is integrated by RK4; the floor position then follows (4.2) exactly
    /// along the arc that the step's forward displacement and heading change describe (one
    /// `sin_cos` per step instead of one per RK4 stage, and exact for constant curvature).
    pub fn step(&mut self, tau_nm: [f64; 2], dt_s: f64) {
        let tau = Input::new(tau_nm[0], tau_nm[1]);
        let z = &self.state.state;
        let h = 0.5 * dt_s;
        let k1 = self.derivative(z, &tau);
        let k2 = self.derivative(&(z + k1 * h), &tau);
        let k3 = self.derivative(&(z + k2 * h), &tau);
        let k4 = self.derivative(&(z + k3 * dt_s), &tau);
        let next = z + (k1 + (k2 + k3) * 2.0 + k4) * (dt_s / 6.0);
        if next.iter().all(|v| v.is_finite()) {
            let pose = self.state.pose().advanced_along_arc(
                next[index::X] - z[index::X],
                next[index::THETA] - z[index::THETA],
            );
            self.state = PlanarState {
                state: next,
                x_m: pose.x_m,
                y_m: pose.y_m,
            };
        } else {
            // Cannot happen with finite torques and valid parameters; if it does, stop the robot
            // where it is rather than propagate NaN into every frame.
            self.diverged += 1;
            for i in 3..6 {
                self.state.state[i] = 0.0;
            }
        }
    }

    /// Replaces the state (an operator's hands moving the robot: `hand:` faults).
    pub(crate) fn set_state(&mut self, state: PlanarState) {
        self.state = state;
    }

    /// How many steps produced a non-finite state (and were discarded).
    pub fn diverged_steps(&self) -> u64 {
        self.diverged
    }

    /// A horizontal impulse `p_n_s` (N·s, + forward along the heading) at the body's centre of
    /// mass: `Δq̇ = M(α)⁻¹ Jᵀ p` with `J = ∂(horizontal position of the com)/∂q = [1, 0, l_p cos α]`.
    pub fn apply_impulse(&mut self, p_n_s: f64) {
        if !p_n_s.is_finite() {
            return;
        }
        let a = self.state.state[index::ALPHA];
        let m = self.dynamics.mass_matrix(a);
        let j = nalgebra::Vector3::new(1.0, 0.0, self.com_distance_m * a.cos());
        if let Some(dq) = m.try_inverse().map(|mi| mi * j * p_n_s) {
            self.state.state[index::X_DOT] += dq[0];
            self.state.state[index::THETA_DOT] += dq[1];
            self.state.state[index::ALPHA_DOT] += dq[2];
        }
    }

    /// Floor pose of the axle midpoint.
    pub fn pose(&self) -> Pose {
        self.state.pose()
    }

    /// Left and right wheel: distance rolled over the floor, m (`x ∓ Lθ`, (4.3)).
    pub fn wheel_displacement_m(&self) -> [f64; 2] {
        let z = &self.state.state;
        let l = self.half_track_m;
        [
            z[index::X] - l * z[index::THETA],
            z[index::X] + l * z[index::THETA],
        ]
    }

    /// Left and right rim speed over the floor, m/s (`ẋ ∓ Lθ̇`).
    pub fn wheel_velocity_m_s(&self) -> [f64; 2] {
        let z = &self.state.state;
        let l = self.half_track_m;
        [
            z[index::X_DOT] - l * z[index::THETA_DOT],
            z[index::X_DOT] + l * z[index::THETA_DOT],
        ]
    }

    /// Absolute wheel angles `φ_l, φ_r` (rad) of (4.3), zero at the start position.
    pub fn wheel_angle_rad(&self) -> [f64; 2] {
        let d = self.wheel_displacement_m();
        [d[0] / self.wheel_radius_m, d[1] / self.wheel_radius_m]
    }

    /// What the sensors see.
    pub fn signals(&self) -> crate::sensors::PlantSignals {
        let z = &self.state.state;
        crate::sensors::PlantSignals {
            pitch_rad: z[index::ALPHA],
            pitch_rate_rad_s: z[index::ALPHA_DOT],
            yaw_rate_rad_s: z[index::THETA_DOT],
            wheel_velocity_m_s: self.wheel_velocity_m_s(),
            wheel_displacement_m: self.wheel_displacement_m(),
            fore_aft_m: z[index::X],
            yaw_rad: z[index::THETA],
        }
    }
}
