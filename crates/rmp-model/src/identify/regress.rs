//! The linear-in-the-parameters regression of [`super`]: rows of the forward (I.1), yaw (I.2)
//! and pitch (I.3) equations, an iteratively re-weighted least-squares solve (per-equation
//! scale, Huber weights), and the parameter covariance with the residuals' autocorrelation
//! taken into account.

use nalgebra::{DMatrix, DVector};

use super::signals::Smoothed;

/// `m11 = m_p + m_l + m_r + (I_ly + I_ry)/r²`, kg.
pub const M11: usize = 0;
/// `m13 = m_p l_p`, kg·m.
pub const M13: usize = 1;
/// `m33 = m_p l_p² + I_py`, kg·m².
pub const M33: usize = 2;
/// `m22₀ = I_lz + I_rz + I_pz + L²(m_l + m_r + (I_ly + I_ry)/r²)`, kg·m².
pub const M22: usize = 3;
/// Viscous friction `b`, N·m·s/rad.
pub const VISCOUS: usize = 4;
/// Coulomb friction `c`, N·m.
pub const COULOMB: usize = 5;
/// Number of base parameters.
pub const N_BASE: usize = 6;

/// Which equation a row comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Equation {
    /// (I.1), forward, multiplied by `r`.
    Forward = 0,
    /// (I.2), yaw, multiplied by `r/L`.
    Yaw = 1,
    /// (I.3), pitch.
    Pitch = 2,
}

/// Constants of the rows that the fit does not estimate.
#[derive(Debug, Clone, Copy)]
pub struct RowConstants {
    pub r: f64,
    pub l: f64,
    pub g: f64,
    /// `k = m_p l_p² + I_px − I_pz` of the prior (multiplies `sin²α` terms of second order).
    pub k: f64,
    /// Samples with `|α|` above this are left out (supports, floor).
    pub max_pitch_rad: f64,
}

/// The stacked regression `A p = y`.
#[derive(Debug, Clone, Default)]
pub struct Rows {
    pub a: Vec<[f64; N_BASE]>,
    pub y: Vec<f64>,
    pub eq: Vec<Equation>,
    /// Segment of each row (the residual autocorrelation is taken within a segment).
    pub seg: Vec<usize>,
}

impl Rows {
    /// Appends the three rows of every usable sample of `s`.
    pub fn push_segment(&mut self, seg: usize, s: &Smoothed, c: &RowConstants) {
        for i in 0..s.len() {
            let alpha = s.alpha_rad[i];
            if alpha.abs() > c.max_pitch_rad {
                continue;
            }
            let (sa, ca) = alpha.sin_cos();
            let (v, w, ad) = (s.v_m_s[i], s.omega_rad_s[i], s.alpha_dot_rad_s[i]);
            let (acc, wd, add) = (s.a_m_s2[i], s.omega_dot_rad_s2[i], s.alpha_ddot_rad_s2[i]);
            let (wl, wr) = (s.motor_rate_rad_s[0][i], s.motor_rate_rad_s[1][i]);
            let (tl, tr) = (s.torque_nm[0][i], s.torque_nm[1][i]);
            let (fl, fr) = (s.coulomb_tanh[0][i], s.coulomb_tanh[1][i]);
            let (sum_w, diff_w, sum_t, diff_t) = (wl + wr, wr - wl, fl + fr, fr - fl);
            let rl = c.r / c.l;
            // (I.1)·r: r m11 ẍ + r m13 (cα α̈ − sα(θ̇² + α̇²)) + b Σw + c Σtanh = Στ
            self.push(
                seg,
                Equation::Forward,
                [
                    c.r * acc,
                    c.r * (ca * add - sa * (w * w + ad * ad)),
                    0.0,
                    0.0,
                    sum_w,
                    sum_t,
                ],
                tl + tr,
            );
            // (I.2)·r/L: (r/L) m22₀ θ̈ + (r/L) m13 sα ẋ θ̇ + b Δw + c Δtanh
            //            = Δτ − (r/L) k (s²α θ̈ + 2 sα cα α̇ θ̇)
            self.push(
                seg,
                Equation::Yaw,
                [0.0, rl * sa * v * w, 0.0, rl * wd, diff_w, diff_t],
                tr - tl - rl * c.k * (sa * sa * wd + 2.0 * sa * ca * ad * w),
            );
            // (I.3): m13 (cα ẍ − g sα) + m33 α̈ − b Σw − c Σtanh = −Στ + k sα cα θ̇²
            self.push(
                seg,
                Equation::Pitch,
                [0.0, ca * acc - c.g * sa, add, 0.0, -sum_w, -sum_t],
                -(tl + tr) + c.k * sa * ca * w * w,
            );
        }
    }

    fn push(&mut self, seg: usize, eq: Equation, a: [f64; N_BASE], y: f64) {
        self.a.push(a);
        self.y.push(y);
        self.eq.push(eq);
        self.seg.push(seg);
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.y.len()
    }
}

/// The result of one weighted, robust solve.
#[derive(Debug, Clone)]
pub struct Solution {
    /// All base parameters (fixed ones at their given value).
    pub p: [f64; N_BASE],
    /// Their covariance (zero rows and columns for fixed ones).
    pub cov: [[f64; N_BASE]; N_BASE],
    /// RMS residual per equation over the rows with full weight, N·m.
    pub rms_nm: [f64; 3],
    /// Variance inflation for the residuals' autocorrelation (≥ 1).
    pub inflation: f64,
    /// Fraction of rows the Huber weights down-weighted.
    pub downweighted: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Solves for the free parameters; `fixed[j] = Some(value)` holds parameter `j` at `value`.
/// `None` when the free columns are rank deficient.
pub fn solve(
    rows: &Rows,
    fixed: &[Option<f64>; N_BASE],
    huber_k: f64,
    iterations: usize,
) -> Option<Solution> {
    let free: Vec<usize> = (0..N_BASE).filter(|&j| fixed[j].is_none()).collect();
    let nf = free.len();
    let n = rows.len();
    // y minus the fixed columns' contribution.
    let y: Vec<f64> = (0..n)
        .map(|i| {
            rows.y[i]
                - (0..N_BASE)
                    .filter_map(|j| fixed[j].map(|v| v * rows.a[i][j]))
                    .sum::<f64>()
        })
        .collect();
    let mut p = [0.0; N_BASE];
    for j in 0..N_BASE {
        if let Some(v) = fixed[j] {
            p[j] = v;
        }
    }
    if nf == 0 || n <= nf {
        return None;
    }
    // Column scales for conditioning.
    let col_scale: Vec<f64> = free
        .iter()
        .map(|&j| {
            let s = (rows.a.iter().map(|r| r[j] * r[j]).sum::<f64>() / n as f64).sqrt();
            if s > 0.0 { 1.0 / s } else { 1.0 }
        })
        .collect();
    let mut scale = [1.0f64; 3];
    let mut huber = vec![1.0f64; n];
    let mut theta = DVector::<f64>::zeros(nf);
    let mut normal_inv = DMatrix::<f64>::zeros(nf, nf);
    let mut resid = vec![0.0f64; n];
    for _ in 0..iterations.max(1) {
        let mut ata = DMatrix::<f64>::zeros(nf, nf);
        let mut aty = DVector::<f64>::zeros(nf);
        for i in 0..n {
            let w = huber[i] / scale[rows.eq[i] as usize].powi(2);
            for (ci, &jc) in free.iter().enumerate() {
                let ac = rows.a[i][jc] * col_scale[ci];
                aty[ci] += w * ac * y[i];
                for (ri, &jr) in free.iter().enumerate().skip(ci) {
                    ata[(ci, ri)] += w * ac * rows.a[i][jr] * col_scale[ri];
                }
            }
        }
        for ci in 0..nf {
            for ri in 0..ci {
                ata[(ci, ri)] = ata[(ri, ci)];
            }
        }
        let svd = ata.clone().svd(true, true);
        let smax = svd.singular_values.max();
        let smin = svd.singular_values.min();
        if smin.is_nan() || smin <= 1e-12 * smax {
            return None;
        }
        normal_inv = svd.pseudo_inverse(0.0).ok()?;
        theta = &normal_inv * aty;
        for i in 0..n {
            let fit: f64 = free
                .iter()
                .enumerate()
                .map(|(ci, &j)| rows.a[i][j] * col_scale[ci] * theta[ci])
                .sum();
            resid[i] = y[i] - fit;
        }
        for (e, s) in scale.iter_mut().enumerate() {
            let abs: Vec<f64> = (0..n)
                .filter(|&i| rows.eq[i] as usize == e)
                .map(|i| resid[i].abs())
                .collect();
            let m = 1.4826 * median(abs);
            *s = if m > 1e-9 { m } else { 1e-9 };
        }
        for i in 0..n {
            let u = (resid[i] / scale[rows.eq[i] as usize]).abs();
            huber[i] = if u <= huber_k { 1.0 } else { huber_k / u };
        }
    }
    for (ci, &j) in free.iter().enumerate() {
        p[j] = theta[ci] * col_scale[ci];
    }
    // Residual variance of the normalised, weighted residuals, and its autocorrelation.
    let u: Vec<f64> = (0..n)
        .map(|i| resid[i] / scale[rows.eq[i] as usize] * huber[i].sqrt())
        .collect();
    let sigma2 = u.iter().map(|v| v * v).sum::<f64>() / (n - nf) as f64;
    let inflation = autocorrelation_inflation(rows, &u);
    let mut cov = [[0.0; N_BASE]; N_BASE];
    for (ci, &jc) in free.iter().enumerate() {
        for (ri, &jr) in free.iter().enumerate() {
            cov[jc][jr] = normal_inv[(ci, ri)] * col_scale[ci] * col_scale[ri] * sigma2 * inflation;
        }
    }
    let mut rms = [0.0f64; 3];
    let mut count = [0usize; 3];
    for (r, eq) in resid.iter().zip(&rows.eq) {
        let e = *eq as usize;
        rms[e] += r * r;
        count[e] += 1;
    }
    for e in 0..3 {
        rms[e] = (rms[e] / count[e].max(1) as f64).sqrt();
    }
    let downweighted = huber.iter().filter(|&&w| w < 1.0).count() as f64 / n as f64;
    Some(Solution {
        p,
        cov,
        rms_nm: rms,
        inflation,
        downweighted,
    })
}

/// `1 + 2 Σ ρ_k` of the normalised residuals (each equation within each segment), summed
/// until the autocorrelation first drops below zero, at most 300 lags; the largest over the
/// equations. Smoothing correlates neighbouring rows, so the plain least-squares covariance
/// would be too small by about this factor.
fn autocorrelation_inflation(rows: &Rows, u: &[f64]) -> f64 {
    let mut worst = 1.0f64;
    for e in 0..3 {
        // Sequences of equation e per segment, in row order.
        let mut seqs: Vec<Vec<f64>> = Vec::new();
        let mut last_seg = usize::MAX;
        for ((ui, eq), seg) in u.iter().zip(&rows.eq).zip(&rows.seg) {
            if *eq as usize != e {
                continue;
            }
            if *seg != last_seg {
                seqs.push(Vec::new());
                last_seg = *seg;
            }
            if let Some(s) = seqs.last_mut() {
                s.push(*ui);
            }
        }
        let var: f64 = seqs.iter().flatten().map(|v| v * v).sum();
        if var <= 0.0 {
            continue;
        }
        let mut factor = 1.0;
        for lag in 1..300 {
            let c: f64 = seqs
                .iter()
                .filter(|s| s.len() > lag)
                .map(|s| s.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>())
                .sum();
            let rho = c / var;
            if rho <= 0.0 {
                break;
            }
            factor += 2.0 * rho;
        }
        worst = worst.max(factor);
    }
    worst
}
