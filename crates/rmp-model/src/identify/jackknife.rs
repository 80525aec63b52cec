//! Delete-a-block jackknife of the regression: the standard errors the data show, not only
//! the ones the model's noise assumptions promise.
//!
//! The analytic covariance `σ² (AᵀWA)⁻¹ (1 + 2Σρ_k)` assumes the residuals are noise, correlated
//! only by the smoothing. Model error (a torque that is not what the motion responded to,
//! unmodelled dynamics, a slow drift) makes them structured over seconds, and the analytic
//! errors too small. The jackknife refits with each of [`BLOCKS`] contiguous blocks of rows
//! left out in turn; the spread of those fits, `(B−1)/B Σ (p_b − p̄)(p_b − p̄)ᵀ`, is the
//! parameters' covariance as the blocks disagree. [`super::identify`] adds it to the analytic
//! one (both positive semi-definite, so the sum is; at most √2 × the larger of the two errors).

use super::regress::{self, N_BASE, Rows};

/// Blocks of the jackknife (each ≈ 1/8 of the log: several seconds of a 40–90 s run, long
/// against the residuals' correlation time of a few smoothing widths).
pub const BLOCKS: usize = 8;

/// `rows` without the rows `[start, end)`.
fn without(rows: &Rows, start: usize, end: usize) -> Rows {
    let keep = |i: &usize| *i < start || *i >= end;
    let idx: Vec<usize> = (0..rows.len()).filter(keep).collect();
    Rows {
        a: idx.iter().map(|&i| rows.a[i]).collect(),
        y: idx.iter().map(|&i| rows.y[i]).collect(),
        eq: idx.iter().map(|&i| rows.eq[i]).collect(),
        seg: idx.iter().map(|&i| rows.seg[i]).collect(),
    }
}

/// The jackknife covariance of the base parameters (zero for fixed ones); `None` when a
/// block's refit is rank deficient (then the log is too short to judge, and the caller keeps
/// the analytic covariance).
pub fn covariance(
    rows: &Rows,
    fixed: &[Option<f64>; N_BASE],
    huber_k: f64,
    iterations: usize,
) -> Option<[[f64; N_BASE]; N_BASE]> {
    // Whole samples (3 rows each) per block.
    let samples = rows.len() / 3;
    if samples < 2 * BLOCKS {
        return None;
    }
    let mut fits = Vec::with_capacity(BLOCKS);
    for b in 0..BLOCKS {
        let start = 3 * (b * samples / BLOCKS);
        let end = 3 * ((b + 1) * samples / BLOCKS);
        let sol = regress::solve(&without(rows, start, end), fixed, huber_k, iterations)?;
        fits.push(sol.p);
    }
    let mean: [f64; N_BASE] =
        core::array::from_fn(|j| fits.iter().map(|p| p[j]).sum::<f64>() / BLOCKS as f64);
    let scale = (BLOCKS as f64 - 1.0) / BLOCKS as f64;
    Some(core::array::from_fn(|i| {
        core::array::from_fn(|j| {
            scale
                * fits
                    .iter()
                    .map(|p| (p[i] - mean[i]) * (p[j] - mean[j]))
                    .sum::<f64>()
        })
    }))
}
