//! From logged samples to the smoothed quantities the equations of motion need: `x, θ` from the
//! wheel displacements (4.3), their first two derivatives, the pitch, its rate and acceleration,
//! each wheel's rate relative to the body, and the torques — all through one Gaussian kernel.

use super::smooth::Kernel;
use super::{IdentifyError, Sample, TorqueTiming};

/// One contiguous stretch of smoothed signals (the kernel's half-width dropped at each end).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Smoothed {
    /// Sample period, s.
    pub dt_s: f64,
    /// Times of the samples, s.
    pub t_s: Vec<f64>,
    /// Forward displacement `x = (d_l + d_r)/2`, m.
    pub x_m: Vec<f64>,
    /// Heading `θ = (d_r − d_l)/(2L)`, rad.
    pub theta_rad: Vec<f64>,
    /// Pitch `α`, rad.
    pub alpha_rad: Vec<f64>,
    /// `ẋ`, m/s.
    pub v_m_s: Vec<f64>,
    /// `θ̇`, rad/s.
    pub omega_rad_s: Vec<f64>,
    /// `α̇` (the smoothed pitch-rate sensor), rad/s.
    pub alpha_dot_rad_s: Vec<f64>,
    /// `ẍ`, m/s².
    pub a_m_s2: Vec<f64>,
    /// `θ̈`, rad/s².
    pub omega_dot_rad_s2: Vec<f64>,
    /// `α̈`, rad/s².
    pub alpha_ddot_rad_s2: Vec<f64>,
    /// Left and right wheel rate relative to the body, `φ̇ − α̇`, rad/s.
    pub motor_rate_rad_s: [Vec<f64>; 2],
    /// Left and right wheel-axle torque, N·m.
    pub torque_nm: [Vec<f64>; 2],
    /// Left and right `tanh(w/ε)` of the Coulomb friction, formed from lightly smoothed wheel
    /// rates and then smoothed like every other column (the nonlinearity before the filter,
    /// as the torque sees it).
    pub coulomb_tanh: [Vec<f64>; 2],
}

impl Smoothed {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
}

/// The sample period of a segment, checked uniform to 1 % and finite.
pub(crate) fn uniform_period(segment: usize, samples: &[Sample]) -> Result<f64, IdentifyError> {
    let n = samples.len();
    let dt = (samples[n - 1].t_s - samples[0].t_s) / (n - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(IdentifyError::BadTime { segment, index: 0 });
    }
    for (i, w) in samples.windows(2).enumerate() {
        let step = w[1].t_s - w[0].t_s;
        if step.is_nan() || (step - dt).abs() > 0.01 * dt {
            return Err(IdentifyError::BadTime {
                segment,
                index: i + 1,
            });
        }
    }
    Ok(dt)
}

fn column(samples: &[Sample], f: impl Fn(&Sample) -> f64) -> Vec<f64> {
    samples.iter().map(f).collect()
}

/// Standard deviation of the light smoothing before the Coulomb nonlinearity, s.
const LIGHT_SMOOTHING_S: f64 = 0.015;

/// Torques placed at their samples' times: period means are centred half a period early, so
/// the mean of two neighbours is the torque at the sample between them. `shift` (in samples)
/// then moves the torque that much later against the motion signals (linear interpolation,
/// held at the ends): the sensitivity fits of [`super::sensitivity`] use ±1 ms.
fn centred(mut tau: Vec<f64>, timing: TorqueTiming, shift: f64) -> Vec<f64> {
    if timing == TorqueTiming::PeriodMean {
        for i in 0..tau.len().saturating_sub(1) {
            tau[i] = 0.5 * (tau[i] + tau[i + 1]);
        }
    }
    if shift == 0.0 || tau.len() < 2 {
        return tau;
    }
    let last = (tau.len() - 1) as f64;
    (0..tau.len())
        .map(|i| {
            let at = (i as f64 - shift).clamp(0.0, last);
            let k = (at.floor() as usize).min(tau.len() - 2);
            let f = at - k as f64;
            tau[k] * (1.0 - f) + tau[k + 1] * f
        })
        .collect()
}

/// Smooths one segment with a Gaussian of `sigma_s`; `wheel_radius_m` and `half_track_m` turn
/// wheel displacements into `x, θ` and wheel rates (4.3).
pub(crate) fn smooth_segment(
    samples: &[Sample],
    dt_s: f64,
    sigma_s: f64,
    wheel_radius_m: f64,
    half_track_m: f64,
    (torque_timing, torque_shift_s): (TorqueTiming, f64),
    coulomb_smoothing_rad_s: f64,
) -> Smoothed {
    let shift = torque_shift_s / dt_s;
    let k = Kernel::gaussian(sigma_s, dt_s);
    let light = Kernel::gaussian(LIGHT_SMOOTHING_S.min(sigma_s), dt_s);
    let x = column(samples, |s| 0.5 * (s.left_wheel_m + s.right_wheel_m));
    let th = column(samples, |s| {
        (s.right_wheel_m - s.left_wheel_m) / (2.0 * half_track_m)
    });
    let pitch = column(samples, |s| s.pitch_rad);
    let rate = column(samples, |s| s.pitch_rate_rad_s);
    let dl = column(samples, |s| s.left_wheel_m);
    let dr = column(samples, |s| s.right_wheel_m);
    let alpha_dot = k.value(&rate);
    let wheel_rate = |d: &[f64]| -> Vec<f64> {
        k.first(d)
            .iter()
            .zip(&alpha_dot)
            .map(|(v, ad)| v / wheel_radius_m - ad)
            .collect()
    };
    let rate_light = light.value_same(&rate);
    let tanh_of = |d: &[f64]| -> Vec<f64> {
        let t: Vec<f64> = light
            .first_same(d)
            .iter()
            .zip(&rate_light)
            .map(|(v, ad)| ((v / wheel_radius_m - ad) / coulomb_smoothing_rad_s).tanh())
            .collect();
        k.value(&t)
    };
    Smoothed {
        coulomb_tanh: [tanh_of(&dl), tanh_of(&dr)],
        dt_s,
        t_s: column(
            &samples[k.half..samples.len().saturating_sub(k.half)],
            |s| s.t_s,
        ),
        x_m: k.value(&x),
        theta_rad: k.value(&th),
        alpha_rad: k.value(&pitch),
        v_m_s: k.first(&x),
        omega_rad_s: k.first(&th),
        a_m_s2: k.second(&x),
        omega_dot_rad_s2: k.second(&th),
        alpha_ddot_rad_s2: k.first(&rate),
        motor_rate_rad_s: [wheel_rate(&dl), wheel_rate(&dr)],
        torque_nm: [
            k.value(&centred(
                column(samples, |s| s.left_torque_nm),
                torque_timing,
                shift,
            )),
            k.value(&centred(
                column(samples, |s| s.right_torque_nm),
                torque_timing,
                shift,
            )),
        ],
        alpha_dot_rad_s: alpha_dot,
    }
}
