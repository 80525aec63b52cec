//! The physical bound on push recovery in tractor mode: the largest horizontal impulse at the
//! body's centre of mass from which *any* host controller can bring the RMP back upright.
//!
//! # What limits a tractor-mode controller
//! In tractor mode the host does not command torque: it commands a wheel speed (0x413), which
//! the firmware slews at most at its acceleration limit `a_max` (2 m/s², full acceleration
//! scale) and tracks with a PI servo per wheel saturated at the motor's peak torque (90.7 N·m).
//! So whatever the host sends, the wheels' set-point accelerates at most at `a_max`, their
//! torque stays within the peak, their speed within `v_max` (2.8 m/s) and the body must not
//! touch its support (0.26 rad) — that is "fell".
//!
//! # Why the first pitch peak decides
//! With the wheels following the set-point (a stiff servo), the pitch obeys
//! `(m₃₃ + r m₁₃ cos α) α̈ = m g l sin α + r m₁₃ sin α α̇² − (m₁₃ cos α + r m₁₁) a`
//! (eliminate the torque from the two planar rows of (4.4)), linearised `α̈ = ω² α − κ a`, a
//! saddle driven by the wheel acceleration `a ∈ [−a_max, a_max]`. The pitch at every instant
//! decreases with every earlier `a` (κ > 0 and the impulse response of a saddle is positive),
//! so no input keeps the first pitch peak lower than `a = +a_max` from the earliest instant:
//! a push whose first peak reaches the support with full acceleration is lost for every
//! controller. Conversely, once the peak is reached below the support, the `a = −a_max` orbit
//! through upright rest, `α̇ = −ω √(α² + 2 α α_a)` with `α_a = κ a_max / ω²`, crosses the
//! `+a_max` orbit from the peak at `α = (α_a² − (α_p − α_a)²)/(4α_a) > 0` (for `α_p < 2α_a`):
//! switching there lands on (0, 0) without undershoot. Necessary and sufficient (linear model):
//! the bound is the largest impulse whose full-acceleration first peak stays below the support
//! and whose speed stays within `v_max` on the way.
//!
//! [`push_bound_n_s`] computes it on the nonlinear model (rmp-model's dynamics, RK4 at 1 kHz)
//! with the firmware's ramp and PI servos, by bisection on the impulse. The push also hits the
//! servo: right after it the wheels roll at `Δẋ = (M⁻¹Jᵀ)₀ p` while the set-point is still at
//! rest, so the servo brakes them at full torque and its reaction pitches the body further
//! (Δα̇ ≈ κ Δẋ, ten times the push's own Δα̇) — the dominant term, and the one the host cannot
//! avoid through the velocity interface.
//!
//! # Default robot
//! RMP-100, tractor mode, the simulator's firmware (a_max = 2 m/s², servo 400 N·m·s/m and
//! 1600 N·m/m, 90.7 N·m per wheel), support at ±0.26 rad, no reaction delay: **28.9 N·s**
//! (unit-tested; the linear closed form [`linear_push_bound_n_s`] gives 28.7). A host that
//! reacts 10 ms late: 27.7 N·s. The body's mass ±20 %: 25.0 / 32.7 N·s; its centre-of-mass
//! distance ±15 %: 29.1 / 28.8 N·s. So the target of 1.5 × the LQR's 22 N·s (33 N·s)
//! is above what any controller can do through this interface; the aim is 90 % of the bound.
//!
//! A controller that commanded torque directly (no firmware ramp) would be limited by the wheel
//! speed instead: catching the body quickly leaves the robot at ≈ 0.0173 m/s per N·s
//! (momentum balance of (4.4)), so ≈ 160 N·s before 2.8 m/s — the RMP's velocity interface,
//! not its motors, is what limits push recovery in tractor mode.

use rmp_model::dynamics::index;
use rmp_model::{Dynamics, Input, Parameters, State};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, non_negative, positive};

/// What limits a push recovery through the RMP's velocity interface in tractor mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushLimits {
    /// Set-point acceleration limit of the firmware, m/s² (simulator default 2.0).
    pub setpoint_accel_m_s2: f64,
    /// Wheel speed limit, m/s (2.8).
    pub speed_m_s: f64,
    /// Pitch at which the body touches its support, rad (0.26, both sides).
    pub support_pitch_rad: f64,
    /// Peak torque per wheel, N·m (the robot's: 90.72).
    pub torque_nm: f64,
    /// Wheel servo proportional gain, N·m per m/s (simulator default 400).
    pub servo_kp_nm_s_per_m: f64,
    /// Wheel servo integral gain, N·m per m (simulator default 1600).
    pub servo_ki_nm_per_m: f64,
    /// Time from the push until the set-point starts to ramp, s (0: the bound for any
    /// controller; a host needs about one status period).
    pub reaction_delay_s: f64,
}

impl Default for PushLimits {
    fn default() -> Self {
        Self::for_robot(&Parameters::rmp100())
    }
}

impl PushLimits {
    /// The simulator's firmware and supports for a robot (its peak torque and speed limit).
    pub fn for_robot(params: &Parameters) -> Self {
        Self {
            setpoint_accel_m_s2: 2.0,
            speed_m_s: params.limits.max_velocity_m_s,
            support_pitch_rad: 0.26,
            torque_nm: params.limits.peak_wheel_torque_nm(),
            servo_kp_nm_s_per_m: 400.0,
            servo_ki_nm_per_m: 1600.0,
            reaction_delay_s: 0.0,
        }
    }

    fn validate(&self) -> Result<(), ConfigError> {
        positive("setpoint_accel_m_s2", self.setpoint_accel_m_s2)?;
        positive("speed_m_s", self.speed_m_s)?;
        positive("support_pitch_rad", self.support_pitch_rad)?;
        positive("torque_nm", self.torque_nm)?;
        non_negative("servo_kp_nm_s_per_m", self.servo_kp_nm_s_per_m)?;
        non_negative("servo_ki_nm_per_m", self.servo_ki_nm_per_m)?;
        non_negative("reaction_delay_s", self.reaction_delay_s)
    }
}

/// The pitch saddle `α̈ = ω² α − κ a` of a body whose wheels follow the set-point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchSaddle {
    /// ω, rad/s.
    pub omega_rad_s: f64,
    /// κ, rad per m (pitch acceleration per unit wheel acceleration).
    pub kappa_rad_per_m: f64,
}

impl PitchSaddle {
    /// The saddle of a robot, linearised upright: `ω² = m g l / (m₃₃ + r m₁₃)`,
    /// `κ = (m₁₃ + r m₁₁) / (m₃₃ + r m₁₃)`.
    pub fn of(params: &Parameters) -> Result<Self, ConfigError> {
        let d = Dynamics::new(*params).map_err(|e| ConfigError::Design {
            what: "pitch saddle".into(),
            message: e.to_string(),
        })?;
        let m = d.mass_matrix(0.0);
        let (m11, m13, m33) = (m[(0, 0)], m[(0, 2)], m[(2, 2)]);
        let r = params.wheel_radius_m;
        let mgl = params.pendulum.mass_kg * params.gravity_m_s2 * params.pendulum.com_distance_m;
        let den = m33 + r * m13;
        Ok(Self {
            omega_rad_s: (mgl / den).sqrt(),
            kappa_rad_per_m: (m13 + r * m11) / den,
        })
    }

    /// α_a = κ a / ω²: the pitch a steady wheel acceleration `a` holds, rad.
    pub fn held_pitch_rad(&self, accel_m_s2: f64) -> f64 {
        self.kappa_rad_per_m * accel_m_s2 / (self.omega_rad_s * self.omega_rad_s)
    }
}

/// Integration step of the analysis, s (the simulator's physics step).
const DT_S: f64 = 0.001;
/// Longest time to the first pitch peak that is searched, s.
const HORIZON_S: f64 = 3.0;

/// The velocity change `M(0)⁻¹ Jᵀ p` of a push `p` (N·s) at the centre of mass of a body
/// upright at rest: `[ẋ, θ̇, α̇]`.
pub fn push_velocity_change(dynamics: &Dynamics, impulse_n_s: f64) -> [f64; 3] {
    let l = dynamics.parameters().pendulum.com_distance_m;
    let rhs = nalgebra::Vector3::new(1.0, 0.0, l) * impulse_n_s;
    let dq = dynamics.solve_mass_matrix(0.0, &rhs);
    [dq[0], dq[1], dq[2]]
}

/// The best any controller can do against a push of `impulse_n_s` (> 0, forward): the
/// set-point at full acceleration towards the push from `reaction_delay_s` on, the servos
/// tracking it. Returns the largest |pitch| up to the first pitch peak (rad) and the largest
/// wheel speed up to it (m/s); a pitch that never peaks within the horizon gives infinity.
pub fn best_first_peak(dynamics: &Dynamics, limits: &PushLimits, impulse_n_s: f64) -> (f64, f64) {
    let dq = push_velocity_change(dynamics, impulse_n_s);
    let mut z = State::zeros();
    z[index::X_DOT] = dq[0];
    z[index::ALPHA_DOT] = dq[2];
    let (mut setpoint, mut integral) = (0.0f64, 0.0f64);
    let (mut peak_pitch, mut peak_speed) = (0.0f64, dq[0].abs());
    let steps = (HORIZON_S / DT_S) as usize;
    for k in 0..steps {
        if k as f64 * DT_S >= limits.reaction_delay_s {
            setpoint = (setpoint + limits.setpoint_accel_m_s2 * DT_S).min(limits.speed_m_s);
        }
        let tau = servo(limits, setpoint, z[index::X_DOT], &mut integral);
        z = dynamics.rk4_step(&z, &Input::new(tau, tau), DT_S);
        peak_pitch = peak_pitch.max(z[index::ALPHA].abs());
        peak_speed = peak_speed.max(z[index::X_DOT].abs());
        if z[index::ALPHA] >= limits.support_pitch_rad || z[index::ALPHA_DOT] <= 0.0 {
            return (peak_pitch, peak_speed);
        }
    }
    (f64::INFINITY, peak_speed)
}

/// One step of the firmware's PI wheel servo (conditional integration), both wheels alike.
fn servo(limits: &PushLimits, setpoint: f64, speed: f64, integral: &mut f64) -> f64 {
    let err = setpoint - speed;
    let candidate = *integral + err * DT_S;
    let unsat = limits.servo_kp_nm_s_per_m * err + limits.servo_ki_nm_per_m * candidate;
    let out = unsat.clamp(-limits.torque_nm, limits.torque_nm);
    if unsat == out || (unsat > out && err < 0.0) || (unsat < out && err > 0.0) {
        *integral = candidate;
    }
    out
}

/// Whether some controller can recover from a forward push of `impulse_n_s` (see the module
/// docs: the full-acceleration first peak stays below the support, the speed within its limit).
pub fn recoverable(dynamics: &Dynamics, limits: &PushLimits, impulse_n_s: f64) -> bool {
    let (pitch, speed) = best_first_peak(dynamics, limits, impulse_n_s);
    pitch < limits.support_pitch_rad && speed <= limits.speed_m_s
}

/// The largest recoverable forward push, N·s, to 0.01 N·s (bisection on [`recoverable`]).
pub fn push_bound_n_s(params: &Parameters, limits: &PushLimits) -> Result<f64, ConfigError> {
    limits.validate()?;
    let dynamics = Dynamics::new(*params).map_err(|e| ConfigError::Design {
        what: "push bound".into(),
        message: e.to_string(),
    })?;
    let (mut lo, mut hi) = (0.0f64, 400.0f64);
    if recoverable(&dynamics, limits, hi) {
        return Ok(hi);
    }
    while hi - lo > 0.01 {
        let mid = 0.5 * (lo + hi);
        if recoverable(&dynamics, limits, mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

/// The same bound in closed form on the linear model with an ideal servo and no delay: the
/// push leaves the pitch rate `Δα̇ + κ Δẋ` per N·s (its own, plus the servo braking the wheels
/// back to the set-point), and the full-acceleration orbit from α = 0 peaks below the support
/// `α_s` when `α̇/ω ≤ √(α_s (2α_a − α_s))` (`α_s < α_a`; otherwise `α̇/ω ≤ α_a`).
pub fn linear_push_bound_n_s(params: &Parameters, limits: &PushLimits) -> Result<f64, ConfigError> {
    limits.validate()?;
    let dynamics = Dynamics::new(*params).map_err(|e| ConfigError::Design {
        what: "push bound".into(),
        message: e.to_string(),
    })?;
    let saddle = PitchSaddle::of(params)?;
    let dq = push_velocity_change(&dynamics, 1.0);
    let rate_per_n_s = dq[2] + saddle.kappa_rad_per_m * dq[0];
    let held = saddle.held_pitch_rad(limits.setpoint_accel_m_s2);
    let support = limits.support_pitch_rad;
    let max_xi = if support < held {
        (support * (2.0 * held - support)).sqrt()
    } else {
        held
    };
    Ok(max_xi * saddle.omega_rad_s / rate_per_n_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bound(p: &Parameters, l: &PushLimits) -> f64 {
        push_bound_n_s(p, l).unwrap()
    }

    #[test]
    fn saddle_of_the_rmp100() {
        let s = PitchSaddle::of(&Parameters::rmp100()).unwrap();
        // m g l = 79.7 N·m, m₃₃ + r m₁₃ = 6.45 kg·m², m₁₃ + r m₁₁ = 20.35 kg·m.
        assert!((s.omega_rad_s - 3.52).abs() < 0.02, "{s:?}");
        assert!((s.kappa_rad_per_m - 3.16).abs() < 0.02, "{s:?}");
        assert!((s.held_pitch_rad(2.0) - 0.51).abs() < 0.01, "{s:?}");
    }

    #[test]
    fn default_robot_bound() {
        let p = Parameters::rmp100();
        let l = PushLimits::default();
        let b = bound(&p, &l);
        let lin = linear_push_bound_n_s(&p, &l).unwrap();
        println!("push bound, default robot: {b:.2} N·s (linear closed form {lin:.2})");
        // Known answer of this analysis, and the independent closed form within 2 %.
        assert!((b - 28.86).abs() < 0.05, "{b}");
        assert!((b - lin).abs() < 0.02 * lin, "{b} vs {lin}");
        let d = Dynamics::new(p).unwrap();
        assert!(recoverable(&d, &l, b - 0.05));
        assert!(!recoverable(&d, &l, b + 0.05));
    }

    #[test]
    fn the_bound_moves_with_the_limits() {
        let p = Parameters::rmp100();
        let l = PushLimits::default();
        let b = bound(&p, &l);
        let faster = PushLimits {
            setpoint_accel_m_s2: 3.0,
            ..l
        };
        let later = PushLimits {
            reaction_delay_s: 0.01,
            ..l
        };
        let lower_support = PushLimits {
            support_pitch_rad: 0.2,
            ..l
        };
        assert!(bound(&p, &faster) > b + 3.0);
        assert!(bound(&p, &later) < b - 0.5);
        assert!(bound(&p, &lower_support) < b - 2.0);
        let mut heavy = p;
        heavy.pendulum.mass_kg *= 1.2;
        assert!(bound(&heavy, &l) > b + 2.0);
        let e = push_bound_n_s(
            &p,
            &PushLimits {
                speed_m_s: 0.0,
                ..l
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("speed_m_s"), "{e}");
    }
}
