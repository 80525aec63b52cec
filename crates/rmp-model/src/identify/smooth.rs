//! Zero-phase Gaussian smoothing and differentiation of uniformly sampled signals (the
//! "filtered regression" of [`super`]: every signal and its derivatives pass through the same
//! kernel, so the equations of motion hold between the filtered quantities up to the small
//! error of filtering a product term by term).

/// A symmetric Gaussian kernel of standard deviation `σ` and its first two derivative kernels,
/// normalised to be exact on polynomials up to degree 1 (value, first derivative) and 2
/// (second derivative).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Kernel {
    /// Samples on each side of the centre (`⌈4σ/Δt⌉`).
    pub half: usize,
    w0: Vec<f64>,
    w1: Vec<f64>,
    w2: Vec<f64>,
}

impl Kernel {
    /// The kernel for standard deviation `sigma_s` at sample period `dt_s` (both > 0).
    pub fn gaussian(sigma_s: f64, dt_s: f64) -> Self {
        let half = ((4.0 * sigma_s / dt_s).ceil() as usize).max(1);
        let taps = 2 * half + 1;
        let tau = |j: usize| (j as f64 - half as f64) * dt_s;
        let g: Vec<f64> = (0..taps)
            .map(|j| (-0.5 * (tau(j) / sigma_s).powi(2)).exp())
            .collect();
        let sum_g: f64 = g.iter().sum();
        let w0: Vec<f64> = g.iter().map(|v| v / sum_g).collect();
        // −g'(τ) ∝ τ g(τ); scaled so that Σ w1 τ = 1 (exact on a ramp).
        let mut w1: Vec<f64> = (0..taps).map(|j| tau(j) * g[j]).collect();
        let m1: f64 = (0..taps).map(|j| w1[j] * tau(j)).sum();
        w1.iter_mut().for_each(|v| *v /= m1);
        // g''(τ) ∝ (τ²/σ² − 1) g(τ); made to sum to zero, then scaled so Σ w2 τ²/2 = 1.
        let mut w2: Vec<f64> = (0..taps)
            .map(|j| ((tau(j) / sigma_s).powi(2) - 1.0) * g[j])
            .collect();
        let s2: f64 = w2.iter().sum();
        for (v, base) in w2.iter_mut().zip(&w0) {
            *v -= s2 * base;
        }
        let m2: f64 = (0..taps).map(|j| w2[j] * 0.5 * tau(j).powi(2)).sum();
        w2.iter_mut().for_each(|v| *v /= m2);
        Self { half, w0, w1, w2 }
    }

    fn apply(weights: &[f64], y: &[f64], half: usize) -> Vec<f64> {
        if y.len() <= 2 * half {
            return Vec::new();
        }
        (half..y.len() - half)
            .map(|i| {
                weights
                    .iter()
                    .zip(&y[i - half..=i + half])
                    .map(|(w, v)| w * v)
                    .sum()
            })
            .collect()
    }

    /// The first derivative at every sample, the window clamped to the ends ("same" size).
    pub fn first_same(&self, y: &[f64]) -> Vec<f64> {
        Self::apply_same(&self.w1, y, self.half)
    }

    /// The smoothed signal at every sample, the window clamped to the ends ("same" size).
    pub fn value_same(&self, y: &[f64]) -> Vec<f64> {
        Self::apply_same(&self.w0, y, self.half)
    }

    fn apply_same(weights: &[f64], y: &[f64], half: usize) -> Vec<f64> {
        let n = y.len() as isize;
        (0..n)
            .map(|i| {
                weights
                    .iter()
                    .enumerate()
                    .map(|(j, w)| {
                        let k = (i + j as isize - half as isize).clamp(0, n - 1);
                        w * y[k as usize]
                    })
                    .sum()
            })
            .collect()
    }

    /// The smoothed signal at samples `half .. n − half`.
    pub fn value(&self, y: &[f64]) -> Vec<f64> {
        Self::apply(&self.w0, y, self.half)
    }

    /// Its first derivative (per second).
    pub fn first(&self, y: &[f64]) -> Vec<f64> {
        Self::apply(&self.w1, y, self.half)
    }

    /// Its second derivative (per second²).
    pub fn second(&self, y: &[f64]) -> Vec<f64> {
        Self::apply(&self.w2, y, self.half)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_on_quadratics_and_accurate_on_slow_sines() {
        let dt = 0.01;
        let k = Kernel::gaussian(0.03, dt);
        let y: Vec<f64> = (0..200)
            .map(|i| {
                let t = i as f64 * dt;
                1.0 + 2.0 * t + 3.0 * t * t
            })
            .collect();
        let (v, d1, d2) = (k.value(&y), k.first(&y), k.second(&y));
        for (j, i) in (k.half..200 - k.half).enumerate() {
            let t = i as f64 * dt;
            // The value of a quadratic is biased by 3σ² (the kernel's variance), exactly.
            assert!((v[j] - (1.0 + 2.0 * t + 3.0 * t * t) - 3.0 * 0.03f64.powi(2)).abs() < 1e-4);
            assert!(
                (d1[j] - (2.0 + 6.0 * t)).abs() < 1e-9,
                "{} {}",
                d1[j],
                2.0 + 6.0 * t
            );
            assert!((d2[j] - 6.0).abs() < 1e-9, "{}", d2[j]);
        }
        // 1 Hz sine: the Gaussian's gain exp(−(2π f σ)²/2) ≈ 0.982.
        let w = std::f64::consts::TAU;
        let y: Vec<f64> = (0..300).map(|i| (w * i as f64 * dt).sin()).collect();
        let d2 = k.second(&y);
        let gain = (-0.5 * (w * 0.03f64).powi(2)).exp();
        for (j, i) in (k.half..300 - k.half).enumerate() {
            let exact = -w * w * (w * i as f64 * dt).sin() * gain;
            assert!((d2[j] - exact).abs() < 2e-3 * w * w, "{} {}", d2[j], exact);
        }
    }
}
