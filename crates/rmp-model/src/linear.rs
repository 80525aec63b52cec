//! Linearisation of (4.4) about upright rest (chapter 7) and its zero-order-hold discretisation.
//!
//! `ż ≈ A z + B τ` about `z = 0, τ = 0`. Analytically, with `M₀ = M(0)`, `B_q` the input map and
//! `G = ∂g/∂q = diag(0, 0, −m_p g l_p)`:
//!
//! ```text
//! A = [ 0          I            ]      B = [ 0          ]
//!     [ −M₀⁻¹ G    M₀⁻¹ B_q F W ]          [ M₀⁻¹ B_q   ]
//! ```
//!
//! where `F W` is the friction slope at rest times the map from `q̇` to motor rates (zero
//! without friction; the Coriolis terms are quadratic in `q̇` and vanish). For identical wheels
//! and no friction this is chapter 7's pattern with
//!
//! ```text
//! D  = (m_p l_p² + I_py) h − m_p² l_p²,   h = m_p + m_l + m_r + (I_ly + I_ry)/r²
//! a1 = A[3,2] = −g m_p² l_p² / D           a2 = A[5,2] = g m_p l_p h / D
//! b2 = B[4,1] = L / (r m22(0))             m22(0) = I_lz + I_rz + I_pz + L² (m_l + m_r + (I_ly + I_ry)/r²)
//! body reaction:   b1 = ((m_p l_p² + I_py)/r + m_p l_p) / D,   b3 = (m_p l_p / r + h) / D
//! thesis printed:  b1 = (m_p l_p² + I_py) / (r D),             b3 = m_p l_p / (r D)
//! with B[3,·] = [b1, b1], B[4,·] = [−b2, b2], B[5,·] = [−b3, −b3].
//! ```
//!
//! # Differences from the printed chapter 7 and why
//! - **a1 sign**: printed positive. With `m13 = +m_p l_p cos α` the linearisation gives
//!   `a1 = −g m_p² l_p² / D`: a body leaning forward (α > 0) pushes the wheels backwards through
//!   the coupling; the printed sign would also violate `A[3,2]·B[5,0] > 0`, which holds in either
//!   pitch convention. The code computes `a1` from the model; [`ThesisCoefficients::printed`]
//!   keeps the printed (positive) value for comparison.
//! - **b1, b3**: the printed ones are those of [`crate::InputMap::ThesisPrinted`] (no reaction).
//! - **b2**: the printed denominator is damaged (`I_bz + I_pz + I_vz − I_lz + L²(m_l + m_r) −
//!   L²(I_ly − I_ry)/r²`, and table 4.2 has no `I_bz`). Read with `I_bz = 0`, `I_vz − I_lz` as
//!   `I_rz + I_lz` and `−(I_ly − I_ry)` as `+(I_ly + I_ry)` it is the derived `m22(0)` above,
//!   which is what [`ThesisCoefficients::printed`] uses. (The printed gain 7.836 on θ̇ implies
//!   `b2 ≈ 0.62`, i.e. `m22(0) ≈ 1.89 kg·m²`, which no reading of table 4.2 reproduces.)

use crate::dynamics::{Dynamics, Input, InputMap, State, index};
use crate::params::Parameters;
use nalgebra::{Complex, Matrix3, SMatrix, Vector3};

/// 6×6 state matrix.
pub type Matrix6 = SMatrix<f64, 6, 6>;
/// 6×2 input matrix.
pub type Matrix6x2 = SMatrix<f64, 6, 2>;

/// Why a linearisation or discretisation was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LinearizeError {
    /// The sample period is not finite and positive.
    #[error("sample period dt = {dt_s} s is invalid: must be finite and > 0")]
    InvalidStep {
        /// The rejected period, s.
        dt_s: f64,
    },
    /// The operating point or the result contains NaN or infinity.
    #[error("linearisation is not finite (operating point or step out of range)")]
    NonFinite,
}

/// Continuous-time linear model `ż = A z + B τ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearization {
    /// State matrix `∂f/∂z` (6×6).
    pub a: Matrix6,
    /// Input matrix `∂f/∂τ` (6×2).
    pub b: Matrix6x2,
}

/// Discrete-time linear model `z[k+1] = A_d z[k] + B_d τ[k]` for a zero-order-hold input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscreteLinearization {
    /// `A_d = e^{A dt}`.
    pub ad: Matrix6,
    /// `B_d = ∫₀^dt e^{A s} ds B`.
    pub bd: Matrix6x2,
    /// Sample period, s.
    pub dt_s: f64,
}

impl Linearization {
    /// Zero-order-hold discretisation through one matrix exponential of the augmented matrix
    /// `[[A, B], [0, 0]] dt`, whose exponential is `[[A_d, B_d], [0, I]]` (Van Loan).
    /// With `std` this uses nalgebra's Padé exponential; without, [`expm_taylor`].
    pub fn discretize_zoh(&self, dt_s: f64) -> Result<DiscreteLinearization, LinearizeError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(LinearizeError::InvalidStep { dt_s });
        }
        let mut m = SMatrix::<f64, 8, 8>::zeros();
        m.fixed_view_mut::<6, 6>(0, 0).copy_from(&(self.a * dt_s));
        m.fixed_view_mut::<6, 2>(0, 6).copy_from(&(self.b * dt_s));
        if m.iter().any(|v| !v.is_finite()) {
            return Err(LinearizeError::NonFinite);
        }
        #[cfg(feature = "std")]
        let e = m.exp();
        #[cfg(not(feature = "std"))]
        let e = expm_taylor(&m);
        let ad: Matrix6 = e.fixed_view::<6, 6>(0, 0).into_owned();
        let bd: Matrix6x2 = e.fixed_view::<6, 2>(0, 6).into_owned();
        if ad.iter().chain(bd.iter()).any(|v| !v.is_finite()) {
            return Err(LinearizeError::NonFinite);
        }
        Ok(DiscreteLinearization { ad, bd, dt_s })
    }

    /// Eigenvalues of `A`, sorted by decreasing real part, then decreasing imaginary part.
    pub fn eigenvalues(&self) -> [Complex<f64>; 6] {
        let ev = self.a.complex_eigenvalues();
        let mut out = [Complex::new(0.0, 0.0); 6];
        for (o, e) in out.iter_mut().zip(ev.iter()) {
            *o = *e;
        }
        out.sort_unstable_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
        out
    }

    /// The chapter 7 coefficients read off this linearisation: `a1 = A[3,2]`, `a2 = A[5,2]`,
    /// `b1 = B[3,0]`, `b2 = B[4,1]`, `b3 = −B[5,0]`.
    pub fn coefficients(&self) -> ThesisCoefficients {
        ThesisCoefficients {
            a1: self.a[(index::X_DOT, index::ALPHA)],
            a2: self.a[(index::ALPHA_DOT, index::ALPHA)],
            b1: self.b[(index::X_DOT, index::TAU_LEFT)],
            b2: self.b[(index::THETA_DOT, index::TAU_RIGHT)],
            b3: -self.b[(index::ALPHA_DOT, index::TAU_LEFT)],
        }
    }
}

/// Matrix exponential by scaling and squaring of a Taylor series: `M` is halved until its
/// 1-norm is ≤ 0.5, the series is summed to 18 terms (truncation < 1e-22 relative), and the
/// result is squared back. The `no_std` path of [`Linearization::discretize_zoh`]; with `std`
/// nalgebra's Padé version is used and this one is kept as a cross-check.
pub fn expm_taylor<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    let mut norm = m
        .column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0u32;
    let mut scale = 1.0;
    while norm > 0.5 && squarings < 1100 {
        norm *= 0.5;
        scale *= 0.5;
        squarings += 1;
    }
    let scaled = m * scale;
    let mut term = SMatrix::<f64, N, N>::identity();
    let mut sum = term;
    for k in 1..=18 {
        term = term * scaled / k as f64;
        sum += term;
    }
    for _ in 0..squarings {
        sum = sum * sum;
    }
    sum
}

/// The scalar coefficients of chapter 7's `A` and `B`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThesisCoefficients {
    /// `A[3,2]`, forward acceleration per rad of pitch, m/s² per rad.
    pub a1: f64,
    /// `A[5,2]`, pitch acceleration per rad of pitch, 1/s² (its square root is the unstable pole).
    pub a2: f64,
    /// `B[3,0] = B[3,1]`, forward acceleration per N·m.
    pub b1: f64,
    /// `B[4,1] = −B[4,0]`, yaw acceleration per N·m.
    pub b2: f64,
    /// `−B[5,0] = −B[5,1]`, pitch acceleration per N·m (negated).
    pub b3: f64,
}

impl ThesisCoefficients {
    /// The closed forms as printed in chapter 7 (positive `a1`, no-reaction `b1`, `b3`; `b2` as
    /// read in the module docs), with `m_b = 0` and `g = gravity_m_s2`.
    pub fn printed(p: &Parameters) -> Self {
        let (mp, lp, ipy, r) = (
            p.pendulum.mass_kg,
            p.pendulum.com_distance_m,
            p.pendulum.inertia_y_kg_m2,
            p.wheel_radius_m,
        );
        let g = p.gravity_m_s2;
        let (h, d) = h_and_d(p);
        let m33 = mp * lp * lp + ipy;
        ThesisCoefficients {
            a1: g * mp * mp * lp * lp / d,
            a2: g * mp * lp * h / d,
            b1: m33 / (r * d),
            b2: p.half_track_m / (r * m22_upright(p)),
            b3: mp * lp / (r * d),
        }
    }

    /// The closed forms of this crate's model (module docs) for identical wheels and no friction.
    pub fn derived(p: &Parameters, input_map: InputMap) -> Self {
        let (mp, lp, ipy, r) = (
            p.pendulum.mass_kg,
            p.pendulum.com_distance_m,
            p.pendulum.inertia_y_kg_m2,
            p.wheel_radius_m,
        );
        let g = p.gravity_m_s2;
        let (h, d) = h_and_d(p);
        let m33 = mp * lp * lp + ipy;
        let (b1, b3) = match input_map {
            InputMap::BodyReaction => ((m33 / r + mp * lp) / d, (mp * lp / r + h) / d),
            InputMap::ThesisPrinted => (m33 / (r * d), mp * lp / (r * d)),
        };
        ThesisCoefficients {
            a1: -g * mp * mp * lp * lp / d,
            a2: g * mp * lp * h / d,
            b1,
            b2: p.half_track_m / (r * m22_upright(p)),
            b3,
        }
    }
}

fn h_and_d(p: &Parameters) -> (f64, f64) {
    let (mp, lp, ipy, r) = (
        p.pendulum.mass_kg,
        p.pendulum.com_distance_m,
        p.pendulum.inertia_y_kg_m2,
        p.wheel_radius_m,
    );
    let h = mp
        + p.left_wheel.mass_kg
        + p.right_wheel.mass_kg
        + (p.left_wheel.inertia_spin_kg_m2 + p.right_wheel.inertia_spin_kg_m2) / (r * r);
    let d = (mp * lp * lp + ipy) * h - mp * mp * lp * lp;
    (h, d)
}

fn m22_upright(p: &Parameters) -> f64 {
    let r = p.wheel_radius_m;
    let l = p.half_track_m;
    p.left_wheel.inertia_diametral_kg_m2
        + p.right_wheel.inertia_diametral_kg_m2
        + p.pendulum.inertia_z_kg_m2
        + l * l
            * (p.left_wheel.mass_kg
                + p.right_wheel.mass_kg
                + (p.left_wheel.inertia_spin_kg_m2 + p.right_wheel.inertia_spin_kg_m2) / (r * r))
}

impl Dynamics {
    /// Analytic linearisation about upright rest (`z = 0`, `τ = 0`; any `x`, `θ` give the same).
    pub fn linearize_upright(&self) -> Linearization {
        let c = self.constants();
        let m0 = self.mass_matrix(0.0);
        // Valid parameters make M(0) positive definite; fall back to zeros only if they are not.
        let m0_inv = m0.try_inverse().unwrap_or_else(Matrix3::zeros);
        let bq = self.input_matrix();
        let mut a = Matrix6::zeros();
        a.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        // −M₀⁻¹ ∂g/∂q: only the α column, ∂g₃/∂α = −m_p g l_p.
        let ga = m0_inv * Vector3::new(0.0, 0.0, c.mgl);
        a.fixed_view_mut::<3, 1>(3, index::ALPHA).copy_from(&ga);
        let f = &self.parameters().friction;
        if f.is_active() {
            // Motor rates = W q̇; friction torque = slope · W q̇.
            let react = match self.input_map() {
                InputMap::BodyReaction => -1.0,
                InputMap::ThesisPrinted => 0.0,
            };
            let w =
                SMatrix::<f64, 2, 3>::new(c.inv_r, -c.l_over_r, react, c.inv_r, c.l_over_r, react);
            let damp = m0_inv * bq * w * f.slope_at_rest();
            a.fixed_view_mut::<3, 3>(3, 3).copy_from(&damp);
        }
        let mut b = Matrix6x2::zeros();
        b.fixed_view_mut::<3, 2>(3, 0).copy_from(&(m0_inv * bq));
        Linearization { a, b }
    }

    /// Linearisation at any operating point by central differences of [`Dynamics::derivative`]
    /// (step `1e-6·max(1, |value|)` per component). Used to cross-check
    /// [`Dynamics::linearize_upright`] and to linearise along trajectories.
    pub fn linearize_numeric(
        &self,
        state: &State,
        tau: &Input,
    ) -> Result<Linearization, LinearizeError> {
        if state.iter().chain(tau.iter()).any(|v| !v.is_finite()) {
            return Err(LinearizeError::NonFinite);
        }
        let mut a = Matrix6::zeros();
        for j in 0..6 {
            let h = 1e-6 * state[j].abs().max(1.0);
            let mut zp = *state;
            let mut zm = *state;
            zp[j] += h;
            zm[j] -= h;
            let col = (self.derivative(&zp, tau) - self.derivative(&zm, tau)) / (2.0 * h);
            a.set_column(j, &col);
        }
        let mut b = Matrix6x2::zeros();
        for j in 0..2 {
            let h = 1e-6 * tau[j].abs().max(1.0);
            let mut tp = *tau;
            let mut tm = *tau;
            tp[j] += h;
            tm[j] -= h;
            let col = (self.derivative(state, &tp) - self.derivative(state, &tm)) / (2.0 * h);
            b.set_column(j, &col);
        }
        if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
            return Err(LinearizeError::NonFinite);
        }
        Ok(Linearization { a, b })
    }
}
