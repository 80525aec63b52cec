//! Tractor mode controllers: the RMP's balance loop is off and the controller balances the
//! pendulum itself (thesis chapter 7).
//!
//! The controllers compute wheel torques τ = [τ_l, τ_r] on the linearised model (rmp-model's
//! [`rmp_model::Linearization`], state z = [x, θ, α, ẋ, θ̇, α̇]) and turn them into the
//! velocity commands the RMP accepts with the torque-to-velocity conversion (7.1)–(7.2)
//! ([`TorqueToVelocity`]).
//!
//! - [`lqr`]: LQR regulator (3.20)–(3.22), trajectory tracker, and the 7-state variant with
//!   integral action on x_r (§7.1.1).
//! - [`push_bound`]: the largest push any tractor-mode controller can recover from.
//! - [`recovery`]: `lqr-recovery`, the LQR with a bang-bang push-recovery mode.
//! - [`crate::mpc`] holds the constrained MPC on the same model.

pub mod lqr;
pub mod push_bound;
pub mod recovery;

use rmp_model::Parameters;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, positive};
use crate::observation::{Observation, VelocityCommand};
use crate::safety::CommandLimits;

/// The model state z = [x, θ, α, ẋ, θ̇, α̇] from an observation (x = the forward displacement
/// x_r, θ the odometry heading, α the pitch).
pub fn tractor_state(obs: &Observation) -> [f64; 6] {
    [
        obs.forward_displacement_m,
        obs.pose.theta_rad,
        obs.pitch_rad,
        obs.forward_velocity_m_s,
        obs.yaw_rate_rad_s,
        obs.pitch_rate_rad_s,
    ]
}

/// The masses of the torque-to-velocity conversion (7.1): wheel masses and inertias neglected
/// as in the thesis except in the totals it prints, m_b + m_w and I_bz + I_wz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConversionMasses {
    /// m_b + m_w: total mass (kg). RMP-100: m_p + m_l + m_r = 58.3825.
    pub mass_kg: f64,
    /// I_bz + I_wz: yaw inertia (kg·m²). RMP-100: I_pz + I_lz + I_rz = 1.8958.
    pub yaw_inertia_kg_m2: f64,
    /// r (m).
    pub wheel_radius_m: f64,
    /// L (m).
    pub half_track_m: f64,
}

impl ConversionMasses {
    /// The totals for a robot: body (pendulum) plus both wheels; the base is part of the
    /// pendulum body in rmp-model (table 4.2 lists no separate m_b, I_bz).
    pub fn from_parameters(p: &Parameters) -> Self {
        Self {
            mass_kg: p.pendulum.mass_kg + p.left_wheel.mass_kg + p.right_wheel.mass_kg,
            yaw_inertia_kg_m2: p.pendulum.inertia_z_kg_m2
                + p.left_wheel.inertia_diametral_kg_m2
                + p.right_wheel.inertia_diametral_kg_m2,
            wheel_radius_m: p.wheel_radius_m,
            half_track_m: p.half_track_m,
        }
    }

    /// Every field finite and > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("mass_kg", self.mass_kg)?;
        positive("yaw_inertia_kg_m2", self.yaw_inertia_kg_m2)?;
        positive("wheel_radius_m", self.wheel_radius_m)?;
        positive("half_track_m", self.half_track_m)
    }

    /// dv_c/dt per unit of τ_l + τ_r: 1/(r(m_b + m_w)), (7.1).
    pub fn accel_per_torque_sum(&self) -> f64 {
        1.0 / (self.wheel_radius_m * self.mass_kg)
    }

    /// dω_c/dt per unit of τ_r − τ_l: L/(r(I_bz + I_wz)), (7.1).
    pub fn yaw_accel_per_torque_diff(&self) -> f64 {
        self.half_track_m / (self.wheel_radius_m * self.yaw_inertia_kg_m2)
    }
}

/// The torque-to-velocity conversion (7.1)–(7.2):
/// `v_c = (1/(r(m_b + m_w))) ∫(τ_r + τ_l) dt`, `ω_c = (L/(r(I_bz + I_wz))) ∫(τ_r − τ_l) dt`.
///
/// The integrals are kept within the platform's command limits (anti-windup). A step applies
/// the new torque over one control period — the measured previous interval, or the nominal
/// period on the first step — so the command is the velocity the torque would reach by the
/// next cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueToVelocity {
    masses: ConversionMasses,
    limits: CommandLimits,
    nominal_dt_s: f64,
    v_c: f64,
    omega_c: f64,
}

impl TorqueToVelocity {
    /// A converter at rest.
    pub fn new(masses: ConversionMasses, limits: CommandLimits, nominal_dt_s: f64) -> Self {
        Self {
            masses,
            limits,
            nominal_dt_s,
            v_c: 0.0,
            omega_c: 0.0,
        }
    }

    /// The conversion constants.
    pub fn masses(&self) -> &ConversionMasses {
        &self.masses
    }

    /// Start the integrals at the given command (bumpless start from the measured velocities).
    pub fn set(&mut self, cmd: VelocityCommand) {
        self.v_c = cmd
            .v_m_s
            .clamp(-self.limits.max_v_m_s, self.limits.max_v_m_s);
        self.omega_c = cmd
            .omega_rad_s
            .clamp(-self.limits.max_omega_rad_s, self.limits.max_omega_rad_s);
    }

    /// The current command.
    pub fn command(&self) -> VelocityCommand {
        VelocityCommand::new(self.v_c, self.omega_c)
    }

    /// (7.2) over `dt_s` (≤ 0 or non-finite: the nominal period) with torques `[τ_l, τ_r]`.
    pub fn step(&mut self, tau: [f64; 2], dt_s: f64) -> VelocityCommand {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            self.nominal_dt_s
        };
        let sum = tau[0] + tau[1];
        let diff = tau[1] - tau[0];
        self.v_c = (self.v_c + dt * self.masses.accel_per_torque_sum() * sum)
            .clamp(-self.limits.max_v_m_s, self.limits.max_v_m_s);
        self.omega_c = (self.omega_c + dt * self.masses.yaw_accel_per_torque_diff() * diff)
            .clamp(-self.limits.max_omega_rad_s, self.limits.max_omega_rad_s);
        self.command()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn conversion_matches_7_1() {
        let m = ConversionMasses::from_parameters(&Parameters::rmp100());
        assert_relative_eq!(m.mass_kg, 58.3825, epsilon = 1e-9);
        assert_relative_eq!(m.yaw_inertia_kg_m2, 1.8958, epsilon = 1e-9);
        let mut c = TorqueToVelocity::new(m, CommandLimits::RMP100, 0.01);
        // 1 s of 5 N·m on each wheel: v = 10 / (0.2 · 58.3825) m/s.
        for _ in 0..100 {
            c.step([5.0, 5.0], 0.01);
        }
        assert_relative_eq!(c.command().v_m_s, 10.0 / (0.2 * 58.3825), epsilon = 1e-9);
        assert_eq!(c.command().omega_rad_s, 0.0);
        // Opposite torques turn: ω = L/(r I) ∫(τ_r − τ_l).
        let mut c = TorqueToVelocity::new(m, CommandLimits::RMP100, 0.01);
        c.step([-0.1, 0.1], 0.5);
        assert_relative_eq!(
            c.command().omega_rad_s,
            0.5 * 0.234 * 0.2 / (0.2 * 1.8958),
            epsilon = 1e-9
        );
        // Anti-windup at the limits.
        c.step([500.0, 500.0], 10.0);
        assert_eq!(c.command().v_m_s, 2.8);
    }
}
