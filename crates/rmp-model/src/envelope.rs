//! The command envelope: the speeds, turn rates and accelerations a two-wheeled inverted
//! pendulum can follow, derived from the model (4.4) and a lean margin.
//!
//! # Why a balancing robot's acceleration is bounded by its lean
//! A balancing robot accelerates only by leaning: the wheel torque that accelerates it also
//! pitches the body back (its reaction, [`crate::InputMap::BodyReaction`]), and so does the
//! inertia of the body, so a steady acceleration needs a steady forward lean whose gravity
//! moment balances both. With `α̇ = α̈ = 0`, `θ̇ = 0` and `ẍ = a`, rows 1 and 3 of (4.4) are
//!
//! ```text
//! m11 a                 = (τ_l + τ_r)/r
//! m13(α) a − m_p g l_p sin α = −(τ_l + τ_r)
//! ⇒  a(α) = m_p g l_p sin α / (m_p l_p cos α + m11 r)              (steady_acceleration_m_s2)
//! ```
//!
//! (`m11 = m_p + m_l + m_r + (I_ly + I_ry)/r²`, `m13 = m_p l_p cos α`, [`crate::dynamics`]).
//! The point-mass rule `a = g tan α` is the special case without wheels and without the
//! reaction (`m11 r → 0`, the thesis' printed input map). The RMP-100's centre of mass is only
//! 0.15 m above its 0.2 m wheels, so the reaction dominates: `a ≈ 3.9 m/s² per rad` of lean
//! instead of 9.81, and the 0.26 rad (≈ 15°) at which the simulated body meets its supports
//! allows no more than 1.0 m/s². The old default of 5 m/s² needed more lean than the body
//! has room for.
//!
//! # The envelope ([`Envelope::balance`])
//! - **Acceleration**: `a_max = a(max_lean)`, the steady acceleration at the lean margin
//!   ([`EnvelopeMargins::max_lean_rad`], default 0.13 rad: half the support angle, so the
//!   transient lean of a step in acceleration — the body must first tip forward, so the wheels
//!   first roll back — and a push on top of it still fit).
//! - **Speed**: the wheels' speed budget is the platform limit `v_w` (table 4.1: 2.8 m/s).
//!   At speed the balance loop still needs room to speed the wheels up under a body that tips
//!   forward: the headroom is the speed gained at the acceleration of twice the lean margin over
//!   the body's fall time `1/λ`, `λ² = m_p g l_p / (m33 − m13²/m11)` (the unstable pole of the
//!   linearisation of (4.4) without torque, 4.61 1/s for the RMP-100). Of what is left a share
//!   ([`EnvelopeMargins::turn_share`]) is kept for turning at full speed:
//!   `v_max = (1 − s)(v_w − headroom)`.
//! - **Turn rate**: the smallest of the platform limit (table 4.1: 2.5 rad/s), the wheel-speed
//!   share (the outer wheel runs at `v + Lω`: `ω ≤ s(v_w − headroom)/L`), and the lateral
//!   acceleration `v·ω` at full speed within [`EnvelopeMargins::lateral_margin`] of the tipping
//!   one (`g L / (r + l_p)`: the centre of mass at `r + l_p` over a base of half-width `L`).
//! - **Yaw acceleration**: a share ([`EnvelopeMargins::yaw_torque_share`]) of the motors'
//!   continuous torque (table 4.1) turned into yaw acceleration, `ω̇ = Δτ L / (r m22(0))`
//!   (row 2 of (4.4) at rest), so turning never takes the torque the balance loop needs.
//!
//! [`Envelope::tractor_command`] is what a controller that balances the robot itself (tractor
//! mode, thesis chapter 7) may command: its velocity command is the wheel-speed set-point
//! through which the balance loop acts, so it gets the platform's speed and turn limits and the
//! rate a share of the peak torque gives through (7.1), not the lean-limited envelope — that one
//! bounds the *reference* it follows.

use crate::math;
use crate::params::Parameters;

/// The margins the envelope keeps (see the module docs for what each one bounds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeMargins {
    /// Largest steady lean the acceleration limit may need, rad. Default 0.13 (half the
    /// simulated support angle, 0.26 rad).
    pub max_lean_rad: f64,
    /// Share of the wheel speed budget kept for turning at full speed (0..1). Default 0.25.
    pub turn_share: f64,
    /// Share of the tipping lateral acceleration allowed at full speed and turn rate (0..1).
    /// Default 0.5.
    pub lateral_margin: f64,
    /// Share of the continuous wheel torque for yaw acceleration (0..1). Default 0.25.
    pub yaw_torque_share: f64,
    /// Share of the peak wheel torque a tractor-mode balance loop may apply through its
    /// command rate (0..1). Default 1/3.
    pub tractor_torque_share: f64,
}

impl Default for EnvelopeMargins {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl EnvelopeMargins {
    /// The default margins.
    pub const DEFAULT: Self = Self {
        max_lean_rad: 0.13,
        turn_share: 0.25,
        lateral_margin: 0.5,
        yaw_torque_share: 0.25,
        tractor_torque_share: 1.0 / 3.0,
    };
}

/// Speed, turn-rate and acceleration limits (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest |v|, m/s.
    pub max_v_m_s: f64,
    /// Largest |ω|, rad/s.
    pub max_omega_rad_s: f64,
    /// Largest |dv/dt|, m/s².
    pub max_accel_m_s2: f64,
    /// Largest |dω/dt|, rad/s².
    pub max_yaw_accel_rad_s2: f64,
}

/// `m11 = m_p + m_l + m_r + (I_ly + I_ry)/r²` of (4.4), kg.
fn m11(p: &Parameters) -> f64 {
    let r2 = p.wheel_radius_m * p.wheel_radius_m;
    p.pendulum.mass_kg
        + p.left_wheel.mass_kg
        + p.right_wheel.mass_kg
        + (p.left_wheel.inertia_spin_kg_m2 + p.right_wheel.inertia_spin_kg_m2) / r2
}

/// `m_p l_p`, kg·m.
fn mpl(p: &Parameters) -> f64 {
    p.pendulum.mass_kg * p.pendulum.com_distance_m
}

/// The steady forward acceleration at a constant lean `lean_rad` (rows 1 and 3 of (4.4) with
/// `α̇ = α̈ = 0`): `a = m_p g l_p sin α / (m_p l_p cos α + m11 r)`, m/s².
pub fn steady_acceleration_m_s2(p: &Parameters, lean_rad: f64) -> f64 {
    let (s, c) = math::sin_cos(lean_rad);
    mpl(p) * p.gravity_m_s2 * s / (mpl(p) * c + m11(p) * p.wheel_radius_m)
}

/// The constant lean a steady acceleration `a` needs, rad (the inverse of
/// [`steady_acceleration_m_s2`]; NaN when no lean gives it). From
/// `m_p g l_p sin α − a m_p l_p cos α = a m11 r`: `α = φ + asin(a m11 r / R)` with
/// `R = √((m_p g l_p)² + (a m_p l_p)²)`, `φ = atan2(a m_p l_p, m_p g l_p)`.
pub fn lean_for_acceleration_rad(p: &Parameters, accel_m_s2: f64) -> f64 {
    let mgl = mpl(p) * p.gravity_m_s2;
    let am = accel_m_s2 * mpl(p);
    let rr = math::sqrt(mgl * mgl + am * am);
    math::atan2(am, mgl) + math::asin(accel_m_s2 * m11(p) * p.wheel_radius_m / rr)
}

/// The unstable pole of the upright body without wheel torque, 1/s:
/// `λ² = m_p g l_p / (m33 − m13²/m11)` (rows 1 and 3 of the linearised (4.4) with `τ = 0`).
pub fn fall_rate_per_s(p: &Parameters) -> f64 {
    let m33 = mpl(p) * p.pendulum.com_distance_m + p.pendulum.inertia_y_kg_m2;
    let m13 = mpl(p);
    math::sqrt(mpl(p) * p.gravity_m_s2 / (m33 - m13 * m13 / m11(p)))
}

/// The wheel speed the balance loop keeps in reserve at full speed, m/s: the speed gained at
/// the acceleration of twice the lean margin over the fall time `1/λ`.
pub fn speed_headroom_m_s(p: &Parameters, m: &EnvelopeMargins) -> f64 {
    steady_acceleration_m_s2(p, 2.0 * m.max_lean_rad) / fall_rate_per_s(p)
}

/// The lateral acceleration at which the robot tips over a wheel, m/s²: `g L / (r + l_p)`.
pub fn tipping_lateral_acceleration_m_s2(p: &Parameters) -> f64 {
    p.gravity_m_s2 * p.half_track_m / (p.wheel_radius_m + p.pendulum.com_distance_m)
}

/// `m22` of (4.4) upright: the yaw inertia the wheel torques accelerate, kg·m².
fn m22_upright(p: &Parameters) -> f64 {
    let r2 = p.wheel_radius_m * p.wheel_radius_m;
    let (wl, wr) = (&p.left_wheel, &p.right_wheel);
    wl.inertia_diametral_kg_m2
        + wr.inertia_diametral_kg_m2
        + p.pendulum.inertia_z_kg_m2
        + p.half_track_m
            * p.half_track_m
            * (wl.mass_kg + wr.mass_kg + (wl.inertia_spin_kg_m2 + wr.inertia_spin_kg_m2) / r2)
}

impl Envelope {
    /// What a balancing robot can follow (self-balance mode's commands, and the reference of a
    /// controller that balances it in tractor mode). See the module docs.
    pub fn balance(p: &Parameters, m: &EnvelopeMargins) -> Self {
        let budget = p.limits.max_velocity_m_s - speed_headroom_m_s(p, m);
        let max_v = (1.0 - m.turn_share) * budget;
        let turn_wheels = m.turn_share * budget / p.half_track_m;
        let turn_lateral = m.lateral_margin * tipping_lateral_acceleration_m_s2(p) / max_v;
        let yaw_torque = m.yaw_torque_share * 2.0 * p.limits.continuous_wheel_torque_nm();
        Self {
            max_v_m_s: max_v,
            max_omega_rad_s: p
                .limits
                .max_yaw_rate_rad_s
                .min(turn_wheels)
                .min(turn_lateral),
            max_accel_m_s2: steady_acceleration_m_s2(p, m.max_lean_rad),
            max_yaw_accel_rad_s2: yaw_torque * p.half_track_m / (p.wheel_radius_m * m22_upright(p)),
        }
    }

    /// What a tractor-mode balance loop may command: the platform's speed and turn limits
    /// (table 4.1), and the command rates a share of the peak wheel torque gives through the
    /// torque-to-velocity conversion (7.1) (`dv/dt = Στ/(r m)`, `dω/dt = Δτ L/(r I_z)` with the
    /// conversion's masses `m = m_p + m_l + m_r`, `I_z = I_pz + I_lz + I_rz`).
    pub fn tractor_command(p: &Parameters, m: &EnvelopeMargins) -> Self {
        let torque = m.tractor_torque_share * 2.0 * p.limits.peak_wheel_torque_nm();
        let mass = p.pendulum.mass_kg + p.left_wheel.mass_kg + p.right_wheel.mass_kg;
        let yaw_inertia = p.pendulum.inertia_z_kg_m2
            + p.left_wheel.inertia_diametral_kg_m2
            + p.right_wheel.inertia_diametral_kg_m2;
        Self {
            max_v_m_s: p.limits.max_velocity_m_s,
            max_omega_rad_s: p.limits.max_yaw_rate_rad_s,
            max_accel_m_s2: torque / (p.wheel_radius_m * mass),
            max_yaw_accel_rad_s2: torque * p.half_track_m / (p.wheel_radius_m * yaw_inertia),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Dynamics, Input, State};

    /// At the lean and torque of a steady acceleration the model's pitch acceleration is zero
    /// and its forward acceleration is `a`.
    #[test]
    fn steady_acceleration_is_an_equilibrium_of_the_model() {
        let p = Parameters::rmp100();
        let model = Dynamics::new(p).unwrap();
        for lean in [0.05, 0.13, 0.26] {
            let a = steady_acceleration_m_s2(&p, lean);
            let tau = m11(&p) * p.wheel_radius_m * a / 2.0;
            let z = State::new(0.0, 0.0, lean, 1.0, 0.0, 0.0);
            let qdd = model.accelerations(&z, &Input::new(tau, tau));
            assert!((qdd[0] - a).abs() < 1e-9, "{lean}: ẍ {} vs {a}", qdd[0]);
            assert!(qdd[2].abs() < 1e-9, "{lean}: α̈ {}", qdd[2]);
            assert!((lean_for_acceleration_rad(&p, a) - lean).abs() < 1e-12);
        }
        // The RMP-100 numbers of the docs.
        assert!((steady_acceleration_m_s2(&p, 0.26) - 1.02).abs() < 0.01);
        assert!((fall_rate_per_s(&p) - 4.6146).abs() < 1e-3);
        // The old 5 m/s² default needs more lean than there is.
        assert!(
            lean_for_acceleration_rad(&p, 5.0).is_nan() || lean_for_acceleration_rad(&p, 5.0) > 1.0
        );
    }

    #[test]
    fn the_default_envelope_of_the_rmp100() {
        let p = Parameters::rmp100();
        let e = Envelope::balance(&p, &EnvelopeMargins::DEFAULT);
        assert!((e.max_accel_m_s2 - 0.51).abs() < 0.01, "{e:?}");
        assert!(e.max_v_m_s > 1.5 && e.max_v_m_s < 2.0, "{e:?}");
        assert!(e.max_omega_rad_s > 1.5 && e.max_omega_rad_s <= 2.5, "{e:?}");
        // Full speed and full turn rate fit the wheel budget.
        assert!(e.max_v_m_s + p.half_track_m * e.max_omega_rad_s <= p.limits.max_velocity_m_s);
        let t = Envelope::tractor_command(&p, &EnvelopeMargins::DEFAULT);
        assert!(t.max_accel_m_s2 > 5.0 && t.max_accel_m_s2 < 5.5, "{t:?}");
        assert!(t.max_v_m_s >= e.max_v_m_s && t.max_omega_rad_s >= e.max_omega_rad_s);
    }
}
