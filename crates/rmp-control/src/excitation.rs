//! The `excitation` reference of [`crate::trajectory`]: multisines on the forward velocity and
//! the yaw rate, for model identification (`rmp identify`).
//!
//! `v_d(t) = e(t) (v₀ + Σ_k a_v sin(2π f_k t + φ_k))`, `ω_d(t) = e(t) Σ_k a_ω sin(2π g_k t + ψ_k)`:
//! `2n` frequencies log-spaced over `[f_min, f_max]`, alternately given to the forward
//! (`f_k`) and the yaw (`g_k`) channel so that the two never share a frequency (their effects
//! stay separable in the fit); Schroeder phases `φ_k = −π k(k+1)/n` keep the crest factor low;
//! each sine has `1/n` of the channel's peak amplitude, so `|v_d − e v₀| ≤ a` and `|ω_d| ≤ a_ω`
//! hold exactly. `e(t)` fades in and out over `ramp_s` with a quintic smoothstep (C², so the
//! reference starts and ends at rest with zero acceleration).
//!
//! The path follows by integrating the unicycle (4.2): `θ_d = ∫ω_d`, `ẋ_d = v_d cos θ_d`,
//! `ẏ_d = v_d sin θ_d`, precomputed every 10 ms by Simpson's rule and interpolated by cubic
//! Hermite polynomials (value and exact derivative at each knot); velocities, accelerations and
//! jerks are evaluated in closed form. `v_d` is signed: the robot backs up when it is negative,
//! and `θ_d` is its heading (not the direction of travel). Trackers singular at `v = 0`
//! (`oriolo-tracker`) need an offset `v₀` above the amplitude.

use core::f64::consts::{PI, TAU};

/// Knot spacing of the precomputed path, s.
const KNOT_DT_S: f64 = 0.01;

/// Value and first two derivatives of a scalar signal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Deriv {
    pub v: f64,
    pub d1: f64,
    pub d2: f64,
}

#[derive(Debug, Clone, PartialEq)]
struct Multisine {
    /// (angular frequency rad/s, amplitude, phase)
    parts: Vec<(f64, f64, f64)>,
}

impl Multisine {
    fn eval(&self, t: f64) -> Deriv {
        self.parts
            .iter()
            .fold(Deriv::default(), |acc, &(w, a, ph)| {
                let (s, c) = (w * t + ph).sin_cos();
                Deriv {
                    v: acc.v + a * s,
                    d1: acc.d1 + a * w * c,
                    d2: acc.d2 - a * w * w * s,
                }
            })
    }
}

/// The validated settings of an excitation (see [`crate::trajectory::TrajectoryConfig::Excitation`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ExcitationSpec {
    pub forward_amplitude_m_s: f64,
    pub forward_offset_m_s: f64,
    pub yaw_amplitude_rad_s: f64,
    pub min_frequency_hz: f64,
    pub max_frequency_hz: f64,
    pub components: usize,
    pub duration_s: f64,
    pub ramp_s: f64,
    pub max_pitch_rad: f64,
}

/// The excitation reference, with its path precomputed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Excitation {
    pub spec: ExcitationSpec,
    forward: Multisine,
    yaw: Multisine,
    /// Heading and position at each knot.
    knots: Vec<[f64; 3]>,
}

/// One evaluation: the unicycle reference and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct ExcitationSample {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: Deriv,
    pub omega: Deriv,
}

/// Quintic smoothstep on `u ∈ [0, 1]` with its derivatives in `u`.
fn smoothstep(u: f64) -> Deriv {
    let u = u.clamp(0.0, 1.0);
    Deriv {
        v: u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
        d1: 30.0 * u * u * (1.0 - u) * (1.0 - u),
        d2: 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    }
}

/// `(p₀ v)` with its derivatives for `p = e·(offset + m)`.
fn product(e: Deriv, offset: f64, m: Deriv) -> Deriv {
    let f = offset + m.v;
    Deriv {
        v: e.v * f,
        d1: e.d1 * f + e.v * m.d1,
        d2: e.d2 * f + 2.0 * e.d1 * m.d1 + e.v * m.d2,
    }
}

/// Cubic Hermite interpolation on `[0, h]` at `s`.
fn hermite(p0: f64, d0: f64, p1: f64, d1: f64, h: f64, s: f64) -> f64 {
    let u = s / h;
    let (u2, u3) = (u * u, u * u * u);
    (2.0 * u3 - 3.0 * u2 + 1.0) * p0
        + (u3 - 2.0 * u2 + u) * h * d0
        + (-2.0 * u3 + 3.0 * u2) * p1
        + (u3 - u2) * h * d1
}

impl Excitation {
    /// Builds the multisines and integrates the path (the spec is validated by the caller).
    pub fn new(spec: ExcitationSpec) -> Self {
        let n = spec.components;
        let total = 2 * n;
        let ratio = if total > 1 {
            (spec.max_frequency_hz / spec.min_frequency_hz).powf(1.0 / (total - 1) as f64)
        } else {
            1.0
        };
        let freq = |i: usize| spec.min_frequency_hz * ratio.powi(i as i32);
        let channel = |offset: usize, amplitude: f64| Multisine {
            parts: (0..n)
                .map(|k| {
                    let phase = -PI * (k * (k + 1)) as f64 / n as f64;
                    (TAU * freq(2 * k + offset), amplitude / n as f64, phase)
                })
                .collect(),
        };
        let mut ex = Self {
            spec,
            forward: channel(0, spec.forward_amplitude_m_s),
            yaw: channel(1, spec.yaw_amplitude_rad_s),
            knots: Vec::new(),
        };
        ex.integrate();
        ex
    }

    fn envelope(&self, t: f64) -> Deriv {
        let (r, d) = (self.spec.ramp_s, self.spec.duration_s);
        if t <= 0.0 || t >= d {
            Deriv::default()
        } else if t < r {
            let s = smoothstep(t / r);
            Deriv {
                v: s.v,
                d1: s.d1 / r,
                d2: s.d2 / (r * r),
            }
        } else if t > d - r {
            let s = smoothstep((d - t) / r);
            Deriv {
                v: s.v,
                d1: -s.d1 / r,
                d2: s.d2 / (r * r),
            }
        } else {
            Deriv {
                v: 1.0,
                d1: 0.0,
                d2: 0.0,
            }
        }
    }

    /// `v_d` and `ω_d` with their first two derivatives.
    fn rates(&self, t: f64) -> (Deriv, Deriv) {
        let e = self.envelope(t);
        (
            product(e, self.spec.forward_offset_m_s, self.forward.eval(t)),
            product(e, 0.0, self.yaw.eval(t)),
        )
    }

    /// `[θ̇, ẋ, ẏ]` at `t` for heading `theta`.
    fn path_rate(&self, t: f64, theta: f64) -> [f64; 3] {
        let (v, w) = self.rates(t);
        let (s, c) = theta.sin_cos();
        [w.v, v.v * c, v.v * s]
    }

    fn integrate(&mut self) {
        let n = (self.spec.duration_s / KNOT_DT_S).ceil() as usize;
        let h = KNOT_DT_S;
        let mut z = [0.0f64; 3];
        self.knots.reserve(n + 1);
        self.knots.push(z);
        for k in 0..n {
            // Classical RK4 of the unicycle over one knot interval (the heading enters ẋ, ẏ).
            let t = k as f64 * h;
            let f = |t: f64, z: &[f64; 3]| self.path_rate(t, z[0]);
            let add = |z: &[f64; 3], d: &[f64; 3], s: f64| {
                [z[0] + s * d[0], z[1] + s * d[1], z[2] + s * d[2]]
            };
            let k1 = f(t, &z);
            let k2 = f(t + 0.5 * h, &add(&z, &k1, 0.5 * h));
            let k3 = f(t + 0.5 * h, &add(&z, &k2, 0.5 * h));
            let k4 = f(t + h, &add(&z, &k3, h));
            for i in 0..3 {
                z[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            }
            self.knots.push(z);
        }
    }

    /// The reference at `t` (at rest at the origin before 0, at the end point after the end).
    pub fn sample(&self, t: f64) -> ExcitationSample {
        let last = self.knots.len() - 1;
        let t = t.clamp(0.0, self.spec.duration_s);
        let k = ((t / KNOT_DT_S).floor() as usize).min(last.saturating_sub(1));
        let t0 = k as f64 * KNOT_DT_S;
        let (a, b) = (self.knots[k], self.knots[(k + 1).min(last)]);
        let (ra, rb) = (
            self.path_rate(t0, a[0]),
            self.path_rate(t0 + KNOT_DT_S, b[0]),
        );
        let s = t - t0;
        let theta = hermite(a[0], ra[0], b[0], rb[0], KNOT_DT_S, s);
        let x = hermite(a[1], ra[1], b[1], rb[1], KNOT_DT_S, s);
        let y = hermite(a[2], ra[2], b[2], rb[2], KNOT_DT_S, s);
        let (v, omega) = self.rates(t);
        ExcitationSample {
            x,
            y,
            theta,
            v,
            omega,
        }
    }

    /// The quasi-static lean `atan(κ |v̇_d|)` the reference asks of a balancing robot, where
    /// `κ = (m_p l_p + r m11)/(m_p l_p g)` follows from the forward and pitch rows of (4.4) at
    /// constant acceleration with the motor's reaction on the body; the largest over the run,
    /// sampled every 10 ms, with its time.
    pub fn peak_lean(&self, kappa_s2_m: f64) -> (f64, f64) {
        let n = (self.spec.duration_s / KNOT_DT_S).ceil() as usize;
        (0..=n)
            .map(|k| {
                let t = (k as f64 * KNOT_DT_S).min(self.spec.duration_s);
                ((kappa_s2_m * self.rates(t).0.d1.abs()).atan(), t)
            })
            .fold((0.0, 0.0), |best, c| if c.0 > best.0 { c } else { best })
    }
}
