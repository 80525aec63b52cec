//! Validation of a parameter set against a log: short open-loop re-simulations of the RK4
//! model (4.4) driven by the logged torques, each started from the logged state, compared with
//! the logged pitch and velocities.
//!
//! The upright pendulum is unstable (its pole near 4.6 /s), so one re-simulation of a whole
//! run diverges whatever the parameters; windows of `horizon_s` (default 0.5 s, where an error
//! grows ~10×) compare the models on equal terms.

use super::signals::Smoothed;
use crate::dynamics::{Dynamics, Input, State};
use crate::params::{ParameterError, Parameters};

/// One logged sample and its re-simulated counterpart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TracePoint {
    /// Time, s.
    pub t_s: f64,
    /// Logged (smoothed) pitch, rad.
    pub pitch_logged_rad: f64,
    /// Re-simulated pitch, rad.
    pub pitch_simulated_rad: f64,
    /// Logged forward velocity, m/s.
    pub velocity_logged_m_s: f64,
    /// Re-simulated forward velocity, m/s.
    pub velocity_simulated_m_s: f64,
    /// Logged yaw rate, rad/s.
    pub yaw_rate_logged_rad_s: f64,
    /// Re-simulated yaw rate, rad/s.
    pub yaw_rate_simulated_rad_s: f64,
}

/// RMS errors of the windowed re-simulation, and its trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Window length, s.
    pub horizon_s: f64,
    /// Number of windows.
    pub windows: usize,
    /// RMS pitch error, rad.
    pub pitch_rms_rad: f64,
    /// RMS forward-velocity error, m/s.
    pub velocity_rms_m_s: f64,
    /// RMS yaw-rate error, rad/s.
    pub yaw_rate_rms_rad_s: f64,
    /// Every compared sample, in time order.
    pub trace: Vec<TracePoint>,
}

/// Re-simulates windows of `horizon_s` of each segment with `params`.
pub(crate) fn predict_smoothed(
    segments: &[Smoothed],
    params: &Parameters,
    horizon_s: f64,
    max_pitch_rad: f64,
) -> Result<Prediction, ParameterError> {
    let model = Dynamics::new(*params)?;
    let mut trace = Vec::new();
    let mut windows = 0;
    for s in segments {
        let steps = ((horizon_s / s.dt_s).round() as usize).max(1);
        let sub = ((s.dt_s / 1e-3).round() as usize).max(1);
        let h = s.dt_s / sub as f64;
        let mut start = 0;
        while start + steps < s.len() {
            let window = start..=start + steps;
            start += steps;
            if window.clone().any(|i| s.alpha_rad[i].abs() > max_pitch_rad) {
                continue;
            }
            windows += 1;
            let i0 = *window.start();
            let mut z = State::new(
                s.x_m[i0],
                s.theta_rad[i0],
                s.alpha_rad[i0],
                s.v_m_s[i0],
                s.omega_rad_s[i0],
                s.alpha_dot_rad_s[i0],
            );
            for i in i0..i0 + steps {
                for k in 0..sub {
                    let f = (k as f64 + 0.5) / sub as f64;
                    let tau = |w: usize| s.torque_nm[w][i] * (1.0 - f) + s.torque_nm[w][i + 1] * f;
                    z = model.rk4_step(&z, &Input::new(tau(0), tau(1)), h);
                }
                trace.push(TracePoint {
                    t_s: s.t_s[i + 1],
                    pitch_logged_rad: s.alpha_rad[i + 1],
                    pitch_simulated_rad: z[2],
                    velocity_logged_m_s: s.v_m_s[i + 1],
                    velocity_simulated_m_s: z[3],
                    yaw_rate_logged_rad_s: s.omega_rad_s[i + 1],
                    yaw_rate_simulated_rad_s: z[4],
                });
            }
        }
    }
    let rms = |f: &dyn Fn(&TracePoint) -> f64| {
        if trace.is_empty() {
            f64::NAN
        } else {
            (trace.iter().map(|p| f(p).powi(2)).sum::<f64>() / trace.len() as f64).sqrt()
        }
    };
    Ok(Prediction {
        horizon_s,
        windows,
        pitch_rms_rad: rms(&|p| p.pitch_simulated_rad - p.pitch_logged_rad),
        velocity_rms_m_s: rms(&|p| p.velocity_simulated_m_s - p.velocity_logged_m_s),
        yaw_rate_rms_rad_s: rms(&|p| p.yaw_rate_simulated_rad_s - p.yaw_rate_logged_rad_s),
        trace,
    })
}
