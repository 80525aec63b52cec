//! The fit's sensitivity to two choices the data cannot settle, as part of its standard errors.
//!
//! The analytic and jackknife covariances see noise and model error that varies over the log.
//! A bias that stays the same all through a log is seen by neither, and it grows against them
//! as the log gets longer. On 92 s simulated runs, the COM distance came out 3.1 standard
//! errors off and the viscous friction 4.2. Two such biases are measurable:
//! - **the smoothing**: the Gaussian filter (`smoothing_s`) trades noise against the
//!   distortion of the nonlinear terms (`sin α`, `θ̇²`, the Coulomb `tanh`). The fit moves when
//!   the width doubles, and that move is taken as one standard error of the filter's bias;
//! - **the torque's timing**: the torque the motion responded to is known to within about a
//!   millisecond (`torque_timing_uncertainty_s`): where in the period the firmware sampled it,
//!   and how a period mean is centred. A torque that lags the motion looks like damping
//!   (0.02 N·m·s/rad per 5 ms on the default robot). The fits with the torque moved by ± the
//!   uncertainty are taken as ± one standard error.
//!
//! Each refit holds the same parameters fixed as the main fit. Their deviations `d` from it add
//! `Σ w·d dᵀ` to the covariance: weight 1 for the smoothing and ½ for each timing side. This is
//! positive semi-definite, so the sum with the other terms is too.

use super::regress::{self, N_BASE};
use super::{Options, Sample, rows_of, smooth_segments};
use crate::params::Parameters;

/// `sol` with the sensitivity covariance added.
pub(super) fn with_sensitivity(
    mut sol: regress::Solution,
    segments: &[Vec<Sample>],
    prior: &Parameters,
    options: &Options,
    fixed: &[Option<f64>; N_BASE],
) -> regress::Solution {
    let extra = covariance(&sol.p, segments, prior, options, fixed);
    for (row, e_row) in sol.cov.iter_mut().zip(extra.iter()) {
        for (c, e) in row.iter_mut().zip(e_row.iter()) {
            *c += e;
        }
    }
    sol
}

/// The refits and their weights (see the module docs).
fn variants(options: &Options) -> [(Options, f64); 3] {
    let d = options.torque_timing_uncertainty_s;
    let timing_weight = if d > 0.0 { 0.5 } else { 0.0 };
    [
        (
            Options {
                smoothing_s: 2.0 * options.smoothing_s,
                ..*options
            },
            1.0,
        ),
        (
            Options {
                torque_shift_s: options.torque_shift_s + d,
                ..*options
            },
            timing_weight,
        ),
        (
            Options {
                torque_shift_s: options.torque_shift_s - d,
                ..*options
            },
            timing_weight,
        ),
    ]
}

/// `Σ w (p_v − p)(p_v − p)ᵀ` over the refits `p_v` of [`variants`] (a refit the data cannot
/// support, e.g. segments too short for the wider kernel, is left out).
fn covariance(
    p: &[f64; N_BASE],
    segments: &[Vec<Sample>],
    prior: &Parameters,
    options: &Options,
    fixed: &[Option<f64>; N_BASE],
) -> [[f64; N_BASE]; N_BASE] {
    let mut cov = [[0.0; N_BASE]; N_BASE];
    for (o, w) in variants(options) {
        if w == 0.0 {
            continue;
        }
        let Some(q) = refit(segments, prior, &o, fixed) else {
            continue;
        };
        let d: [f64; N_BASE] = core::array::from_fn(|j| q[j] - p[j]);
        for (i, row) in cov.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c += w * d[i] * d[j];
            }
        }
    }
    cov
}

fn refit(
    segments: &[Vec<Sample>],
    prior: &Parameters,
    options: &Options,
    fixed: &[Option<f64>; N_BASE],
) -> Option<[f64; N_BASE]> {
    let smoothed = smooth_segments(segments, prior, options).ok()?;
    let rows = rows_of(&smoothed, prior, options);
    let sol = regress::solve(&rows, fixed, options.huber_k, options.iterations)?;
    sol.p.iter().all(|x| x.is_finite()).then_some(sol.p)
}
