//! The simulated firmware's own balance controller (balance mode).
//!
//! The real RMP's balance law is not published; this one is a discrete LQR designed on
//! rmp-model's linearisation about upright rest (state `z = [x, θ, α, ẋ, θ̇, α̇]`, input wheel
//! torques `[τ_l, τ_r]`, ZOH at the firmware step), one gain matrix per gain schedule. It tracks
//! the firmware's ramped set-points by regulating `z − z_ref` with
//! `z_ref = [x_ref, θ_ref, 0, v_sp, ω_sp, 0]`, `ẋ_ref = v_sp`, `θ̇_ref = ω_sp`. To move forward the
//! body must first lean forward, so the wheels first roll back: this non-minimum-phase coupling,
//! and the pitch corrections superposed on every motion, are the perturbations of the unicycle
//! motion that the thesis observed in chapter 6.
//!
//! The position error `x − x_ref` is clipped in the feedback (so a push is recovered with bounded
//! effort) and reported, so the firmware can drop to tractor mode when it grows beyond its limit.
//!
//! # Lean saturation (an assumption: the RMP's firmware is not published)
//! A real balancing firmware limits the lean it asks for — a ridden Segway pushes back rather
//! than tip its rider over. This one does so by splitting the LQR law into a lean set-point and
//! a pitch loop: the torque the position and velocity errors ask for, `f = K_x e_x + K_v e_v`,
//! is the torque of a lean set-point `α_d = −(k_αᵀ f)/(k_αᵀ k_α)` (`k_α` the pitch column of
//! `K`, `f = −k_α α_d + r`), and the law is `u = −(r + k_α(α − sat(α_d)) + K_θ e_θ + K_ω e_ω +
//! k_α̇ α̇)`. Within `±max_lean_rad` this is the LQR law exactly; beyond it the robot leans at
//! most `max_lean_rad` and so accelerates at most at the steady acceleration of that lean
//! (rmp-model's `envelope`): a too-aggressive command is followed more slowly instead of
//! tipping the body over.

use nalgebra::{SMatrix, SVector};

/// 6×6 matrix.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// 6×2 matrix.
pub type Mat62 = SMatrix<f64, 6, 2>;
/// 2×6 gain matrix.
pub type Gain = SMatrix<f64, 2, 6>;

/// The LQR design failed (the Riccati iteration did not converge or a matrix was singular).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LqrError {
    /// A matrix that must be inverted was singular.
    #[error("singular matrix in the Riccati iteration (is the model controllable and R > 0?)")]
    Singular,
    /// The doubling iteration did not converge.
    #[error("Riccati iteration did not converge in {0} steps")]
    NoConvergence(usize),
    /// A weight or model entry is not finite.
    #[error("non-finite entry in A, B, Q or R")]
    NonFinite,
}

/// Discrete-time LQR gain `K` (`u = −K z`) for `z⁺ = A z + B u` minimising
/// `Σ zᵀQz + uᵀRu`, by the structure-preserving doubling algorithm (quadratic convergence, so a
/// 1 kHz design with eigenvalues near 1 needs a few dozen iterations, not thousands).
pub fn dlqr(a: &Mat6, b: &Mat62, q: &Mat6, r: &SMatrix<f64, 2, 2>) -> Result<Gain, LqrError> {
    let finite = a
        .iter()
        .chain(b.iter())
        .chain(q.iter())
        .chain(r.iter())
        .all(|v| v.is_finite());
    if !finite {
        return Err(LqrError::NonFinite);
    }
    let r_inv = r.try_inverse().ok_or(LqrError::Singular)?;
    let mut ak = *a;
    let mut gk = b * r_inv * b.transpose();
    let mut hk = *q;
    let id = Mat6::identity();
    const MAX_ITER: usize = 100;
    for _ in 0..MAX_ITER {
        let w = (id + gk * hk).try_inverse().ok_or(LqrError::Singular)?;
        let a_next = ak * w * ak;
        let g_next = gk + ak * w * gk * ak.transpose();
        let h_next = hk + ak.transpose() * hk * w * ak;
        let delta = (h_next - hk).norm();
        let scale = h_next.norm().max(1.0);
        ak = a_next;
        gk = g_next;
        hk = h_next;
        if delta <= 1e-12 * scale {
            let p = (hk + hk.transpose()) * 0.5;
            let s = r + b.transpose() * p * b;
            let s_inv = s.try_inverse().ok_or(LqrError::Singular)?;
            return Ok(s_inv * b.transpose() * p * a);
        }
    }
    Err(LqrError::NoConvergence(MAX_ITER))
}

/// The firmware's measurement of the balance state (its own sensors, SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BalanceInput {
    /// Fore/aft displacement from the wheel encoders, m.
    pub x_m: f64,
    /// Heading from the integrated yaw rate, rad.
    pub theta_rad: f64,
    /// Pitch angle (IMU), rad.
    pub pitch_rad: f64,
    /// Forward velocity from the wheel encoders, m/s.
    pub velocity_m_s: f64,
    /// Yaw rate (IMU), rad/s.
    pub yaw_rate_rad_s: f64,
    /// Pitch rate (IMU), rad/s.
    pub pitch_rate_rad_s: f64,
}

/// State of the balance controller: the integrated references.
#[derive(Debug, Clone, PartialEq)]
pub struct BalanceController {
    x_ref_m: f64,
    theta_ref_rad: f64,
    position_clip_m: f64,
    heading_clip_rad: f64,
    position_error_m: f64,
    leak_per_s: f64,
    max_lean_rad: f64,
    lean_setpoint_rad: f64,
}

impl BalanceController {
    /// A controller whose feedback clips the position error at `±position_clip_m` and the
    /// heading error at `±heading_clip_rad`.
    ///
    /// `leak_per_s` lets the position and heading references drift toward the measured ones at
    /// that rate (1/s): the controller then regulates velocity with a decaying memory of position
    /// error, like a ridden Segway, instead of holding a position forever (0 = exact position
    /// hold).
    pub fn new(position_clip_m: f64, heading_clip_rad: f64, leak_per_s: f64) -> Self {
        Self {
            x_ref_m: 0.0,
            theta_ref_rad: 0.0,
            position_clip_m,
            heading_clip_rad,
            position_error_m: 0.0,
            leak_per_s,
            max_lean_rad: f64::INFINITY,
            lean_setpoint_rad: 0.0,
        }
    }

    /// The same controller with its lean set-point saturated at `±max_lean_rad` (see the
    /// module docs; infinite: the plain LQR law).
    pub fn with_max_lean(mut self, max_lean_rad: f64) -> Self {
        self.max_lean_rad = max_lean_rad;
        self
    }

    /// The lean set-point of the last update (before saturation), rad.
    pub fn lean_setpoint_rad(&self) -> f64 {
        self.lean_setpoint_rad
    }

    /// Engage: references start at the present position and heading (bumpless).
    pub fn engage(&mut self, input: &BalanceInput) {
        self.x_ref_m = input.x_m;
        self.theta_ref_rad = input.theta_rad;
        self.position_error_m = 0.0;
    }

    /// The unclipped position error `x − x_ref` of the last update, m.
    pub fn position_error_m(&self) -> f64 {
        self.position_error_m
    }

    /// One step: advance the references by the set-points over `dt_s`, return the wheel
    /// torques `[τ_l, τ_r]` (N·m, unsaturated).
    pub fn update(
        &mut self,
        gain: &Gain,
        input: &BalanceInput,
        velocity_sp_m_s: f64,
        yaw_rate_sp_rad_s: f64,
        dt_s: f64,
    ) -> [f64; 2] {
        let leak = (self.leak_per_s * dt_s).min(1.0);
        self.x_ref_m += velocity_sp_m_s * dt_s + leak * (input.x_m - self.x_ref_m);
        self.theta_ref_rad +=
            yaw_rate_sp_rad_s * dt_s + leak * (input.theta_rad - self.theta_ref_rad);
        let ex = input.x_m - self.x_ref_m;
        self.position_error_m = ex;
        let etheta = input.theta_rad - self.theta_ref_rad;
        let e = SVector::<f64, 6>::new(
            ex.clamp(-self.position_clip_m, self.position_clip_m),
            etheta.clamp(-self.heading_clip_rad, self.heading_clip_rad),
            input.pitch_rad,
            input.velocity_m_s - velocity_sp_m_s,
            input.yaw_rate_rad_s - yaw_rate_sp_rad_s,
            input.pitch_rate_rad_s,
        );
        [
            -self.saturated_law(gain, &e, 0),
            -self.saturated_law(gain, &e, 1),
        ]
    }

    /// `(K e)_row` with the lean set-point the forward errors ask for saturated (module docs).
    fn saturated_law(&mut self, gain: &Gain, e: &SVector<f64, 6>, row: usize) -> f64 {
        let k_alpha = gain.column(2);
        let forward = gain.column(0) * e[0] + gain.column(3) * e[3];
        let norm2 = k_alpha.dot(&k_alpha);
        let alpha_d = if norm2 > 0.0 {
            -k_alpha.dot(&forward) / norm2
        } else {
            0.0
        };
        if row == 0 {
            self.lean_setpoint_rad = alpha_d;
        }
        let residual = forward[row] + k_alpha[row] * alpha_d;
        let alpha_c = alpha_d.clamp(-self.max_lean_rad, self.max_lean_rad);
        residual
            + k_alpha[row] * (e[2] - alpha_c)
            + gain[(row, 1)] * e[1]
            + gain[(row, 4)] * e[4]
            + gain[(row, 5)] * e[5]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dlqr_matches_scalar_riccati() {
        // Decoupled double integrators in every pair of states, checked against the scalar
        // closed form for a 1-state system embedded in the first coordinate.
        let a = Mat6::identity() * 0.9;
        let mut b = Mat62::zeros();
        b[(0, 0)] = 1.0;
        b[(1, 1)] = 1.0;
        let q = Mat6::identity();
        let r = SMatrix::<f64, 2, 2>::identity();
        let k = dlqr(&a, &b, &q, &r).unwrap();
        // Scalar DARE: p = q + a² p − a² p² / (r + p) with a = 0.9, q = r = 1.
        let (aa, qq) = (0.9f64, 1.0f64);
        let mut p = 1.0;
        for _ in 0..10_000 {
            p = qq + aa * aa * p - aa * aa * p * p / (1.0 + p);
        }
        let k_scalar = aa * p / (1.0 + p);
        assert!(
            (k[(0, 0)] - k_scalar).abs() < 1e-9,
            "{} vs {k_scalar}",
            k[(0, 0)]
        );
        assert!((k[(1, 1)] - k_scalar).abs() < 1e-9);
        assert!(k[(0, 1)].abs() < 1e-12);
    }

    #[test]
    fn dlqr_rejects_non_finite() {
        let mut a = Mat6::identity();
        a[(0, 0)] = f64::NAN;
        let r = SMatrix::<f64, 2, 2>::identity();
        assert_eq!(
            dlqr(&a, &Mat62::zeros(), &Mat6::identity(), &r),
            Err(LqrError::NonFinite)
        );
    }
}
