//! Identification of the robot's inertial and friction parameters from its own logged motion
//! (`rmp identify`). Pure: samples in, estimates out; reading logs is the caller's job.
//!
//! # What is measured
//! Every 10 ms status set gives the pitch `α` and its rate (0x401), the wheel displacements
//! `d_l, d_r` (0x403) and the motor torques (0x405; × the gear ratio at the wheel axle). From
//! (4.3), `x = (d_l + d_r)/2` and `θ = (d_r − d_l)/(2L)`; each wheel turns relative to the body
//! at `w_i = ḋ_i/r − α̇` (the rate the friction sees, [`crate::WheelFriction`]).
//!
//! # The equations, linear in the parameters
//! The model (4.4) `M(q) q̈ + C(q, q̇) q̇ + g(q) = B (τ + τ_f)` of [`crate::dynamics`], with the
//! friction `τ_f,i = −b w_i − c tanh(w_i/ε)` and the body-reaction input map, written out row by
//! row (symmetric wheels: `m12 = 0`; `Σw = w_l + w_r`, `Δw = w_r − w_l`, `T_i = tanh(w_i/ε)`,
//! `ΣT`, `ΔT`, `Στ = τ_l + τ_r`, `Δτ = τ_r − τ_l`, `sα = sin α`, `cα = cos α`):
//!
//! ```text
//! (I.1) r·m11 ẍ + r·m13 (cα α̈ − sα(θ̇² + α̇²)) + b Σw + c ΣT                = Στ
//! (I.2) (r/L)·m22₀ θ̈ + (r/L)·m13 sα ẋ θ̇ + b Δw + c ΔT                     = Δτ − (r/L) k (s²α θ̈ + 2 sα cα α̇ θ̇)
//! (I.3) m13 (cα ẍ − g sα) + m33 α̈ − b Σw − c ΣT                            = −Στ + k sα cα θ̇²
//! ```
//!
//! (I.1) is the forward row of (4.4) times `r`, (I.2) the yaw row times `r/L`, (I.3) the pitch
//! row. They are linear in the six base parameters
//!
//! ```text
//! p = [ m11 = m_p + m_l + m_r + (I_ly + I_ry)/r²,   m13 = m_p l_p,   m33 = m_p l_p² + I_py,
//!       m22₀ = I_lz + I_rz + I_pz + L²(m_l + m_r + (I_ly + I_ry)/r²),   b,   c ]        (I.4)
//! ```
//!
//! given the measured torques, which fix the scale (without them `M q̈ = …` is homogeneous in
//! the inertias). Gravity enters only through `m13 g` (`mgl = g m13`, not a parameter of its
//! own). `k = m_p l_p² + I_px − I_pz` multiplies terms of second order in the pitch and is
//! taken from the prior (table) parameters. The pendulum's parameters follow from `p` and the
//! wheels' table values:
//!
//! ```text
//! m_p = m11 − (m_l + m_r + (I_ly + I_ry)/r²),   l_p = m13 / m_p,   I_py = m33 − m13² / m_p,
//! I_pz = m22₀ − I_lz − I_rz − L²(m_l + m_r + (I_ly + I_ry)/r²)                         (I.5)
//! ```
//!
//! with standard errors by first-order propagation of the covariance of `p` through (I.5).
//! The mass is separable from the COM distance because (I.1) carries `m11` and (I.3) `m13`
//! against the same torque; without forward acceleration only `m13` is (the verdict says so).
//!
//! # The fit
//! 1. **Filtered regression.** Accelerations come from differentiating noisy, quantised
//!    signals; every signal (displacements, pitch, pitch rate, torques) is smoothed and
//!    differentiated by one zero-phase Gaussian kernel (`smoothing_s`, default 50 ms, ≈ 2.6 Hz
//!    at −3 dB, above the excitation's band), so both sides of (I.1)–(I.3) see the same
//!    filter. The Coulomb column `tanh(w/ε)` is formed from lightly smoothed rates (15 ms)
//!    and then filtered like the rest (the nonlinearity before the filter, as in the torque).
//!    Torques reported as means over the sample period ([`TorqueTiming::PeriodMean`]) are
//!    re-centred on the sample times first. Samples within 4σ of a
//!    segment's ends, and with `|α| > max_pitch_rad` (a support or the floor may touch the
//!    body: a force the model does not have), are left out.
//! 2. **Weighted, robust least squares** over all rows of all segments: each equation is
//!    weighted by the inverse square of its robust residual scale (1.4826 × median |residual|),
//!    Huber weights (`k = 1.345`) down-weight outliers (bumps, contacts, a dropped set), for
//!    `iterations` re-weighted solves (SVD of the column-scaled normal equations, nalgebra).
//! 3. **Standard errors** `σ² (AᵀWA)⁻¹` times `1 + 2Σρ_k`, the residuals' autocorrelation
//!    (smoothing correlates neighbouring rows; without it the errors would be ~5× too small),
//!    plus the covariance of a delete-a-block jackknife over 8 contiguous blocks of rows
//!    (`jackknife`): model error structures the residuals over seconds, and the blocks'
//!    refits then disagree by more than the analytic errors allow. A bias that stays the same
//!    all through the log is in neither: the fit's change when the smoothing doubles and when
//!    the torque moves by ±`torque_timing_uncertainty_s` (1 ms) is added too
//!    (`sensitivity`). A torque that is a
//!    snapshot ([`TorqueTiming::Snapshot`]) biases the fit by many standard errors in a way
//!    no residual statistic shows: every parameter is then `not identifiable (model error: …)`.
//! 4. **Verdicts.** A base parameter whose excitation is below a threshold (RMS forward,
//!    pitch, yaw acceleration, wheel rate relative to the body; wheel reversals for Coulomb) is
//!    not estimated but held at its prior value, and reported "not identifiable (missing
//!    excitation: …)". An estimated parameter whose standard error exceeds its bound is
//!    reported the same way, held at the prior, and the fit repeated without it. A log
//!    without excitation thus gives verdicts, never a confident wrong number.
//!
//! # Assumptions
//! Flat floor, rolling without slip, symmetric wheels whose mass and inertias are the prior's
//! (they only appear in sums with the pendulum's), the friction model of
//! [`crate::WheelFriction`] with a known smoothing `ε`, motor torques as the firmware reports
//! them (no separate current loop dynamics or gear losses: a loss is identified as friction),
//! and the model (4.4) as derived in [`crate::dynamics`] (the print's damaged `m22` and
//! missing side-slip terms corrected there). `I_px` is not identifiable from planar motion.
//!
//! # Validation
//! [`predict`] re-simulates short windows of the log with the RK4 model and the logged torques
//! and reports the RMS pitch and velocity errors, for the fitted and for any other parameter
//! set (the tables), see [`predict`].

mod jackknife;
mod predict;
mod regress;
mod sensitivity;
mod signals;
mod smooth;

pub use predict::{Prediction, TracePoint};
pub use signals::Smoothed;

use crate::dynamics::Constants;
use crate::params::{ParameterError, Parameters};
use regress::{COULOMB, M11, M13, M22, M33, N_BASE, RowConstants, Rows, VISCOUS};

/// One status set as the fit needs it, SI units, signs as in [`crate::dynamics`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time, s (uniformly spaced within a segment).
    pub t_s: f64,
    /// Pitch `α`, rad, forward positive.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Distance the left wheel rolled, m.
    pub left_wheel_m: f64,
    /// Distance the right wheel rolled, m.
    pub right_wheel_m: f64,
    /// Torque at the left wheel axle, N·m.
    pub left_torque_nm: f64,
    /// Torque at the right wheel axle, N·m.
    pub right_torque_nm: f64,
}

/// Settings of the fit. The defaults suit the RMP's 100 Hz status sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Standard deviation of the Gaussian smoothing kernel, s (default 0.05).
    pub smoothing_s: f64,
    /// Samples with a larger `|pitch|` are left out, rad (default 0.2, below the supports).
    pub max_pitch_rad: f64,
    /// Huber threshold in robust standard deviations (default 1.345).
    pub huber_k: f64,
    /// Re-weighted solves (default 8).
    pub iterations: usize,
    /// Excitation thresholds below which a parameter is not estimated.
    pub excitation: ExcitationThresholds,
    /// Largest standard error relative to the value before a parameter is called not
    /// identifiable, in the order of [`PARAMETER_PATHS`] (default 2.5 % mass and COM, 5 %
    /// inertias, 7.5 % friction: half the accuracy the project asks of each).
    pub max_relative_std: [f64; 6],
    /// Standard errors at or below these pass regardless of the value (a parameter that is
    /// truly ~0, e.g. friction): 0.02 N·m·s/rad viscous, 0.05 N·m Coulomb, 0 for the others.
    pub std_floor: [f64; 6],
    /// Re-simulation window of [`predict`], s (default 0.5).
    pub horizon_s: f64,
    /// What the logged torque of a sample is (default [`TorqueTiming::Instant`]).
    pub torque_timing: TorqueTiming,
    /// Moves the logged torque this much later against the motion signals, s (default 0): a
    /// known transport delay; the sensitivity fits use ±[`Options::torque_timing_uncertainty_s`].
    pub torque_shift_s: f64,
    /// How well the torque's time is known against the motion signals, s (default 1 ms: a status
    /// set spans ~2 ms of CAN frames, and where in the period the firmware samples each value
    /// is not in the log). The fit's change when the torque moves by ± this is part of every
    /// standard error (the sensitivity term of the module docs); 0 leaves it out.
    pub torque_timing_uncertainty_s: f64,
}

/// What a sample's torque stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TorqueTiming {
    /// The torque at the sample's time.
    #[default]
    Instant,
    /// The mean over the sample period that ends at the sample's time (its centre is half a
    /// period earlier): the fit takes the mean of a sample and the next as the torque at the
    /// sample's time.
    PeriodMean,
    /// A snapshot of a torque that varies within the sample period (the simulator's default
    /// `torque_report = "instant"`: the last millisecond, while the tractor servos answer each
    /// 10 ms command step with a transient). The torque the motion responded to is not in the
    /// log; a fit on the snapshot is biased by far more than its standard errors (a 63 kg body
    /// came out 43.9 ± 0.8 kg). Every parameter is reported not identifiable (model error).
    Snapshot,
}

/// Minimum excitation of each kind (RMS over the used samples).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationThresholds {
    /// Forward acceleration `ẍ`, m/s² (default 0.05): `m11`, hence the mass and COM distance.
    pub forward_accel_m_s2: f64,
    /// Pitch acceleration `α̈`, rad/s² (default 0.2): `m13`, `m33`.
    pub pitch_accel_rad_s2: f64,
    /// Yaw acceleration `θ̈`, rad/s² (default 0.1): `m22₀`, the yaw inertia.
    pub yaw_accel_rad_s2: f64,
    /// Wheel rate relative to the body, rad/s (default 0.1): viscous friction.
    pub motor_rate_rad_s: f64,
    /// Fraction of samples with the wheel turning each way faster than 3ε (default 0.05):
    /// Coulomb friction.
    pub reversal_fraction: f64,
}

impl Default for ExcitationThresholds {
    fn default() -> Self {
        Self {
            forward_accel_m_s2: 0.05,
            pitch_accel_rad_s2: 0.2,
            yaw_accel_rad_s2: 0.1,
            motor_rate_rad_s: 0.1,
            reversal_fraction: 0.05,
        }
    }
}

impl Default for Options {
    fn default() -> Self {
        Self {
            smoothing_s: 0.05,
            max_pitch_rad: 0.2,
            huber_k: 1.345,
            iterations: 8,
            excitation: ExcitationThresholds::default(),
            max_relative_std: [0.025, 0.025, 0.05, 0.05, 0.075, 0.075],
            std_floor: [0.0, 0.0, 0.0, 0.0, 0.02, 0.05],
            horizon_s: 0.5,
            torque_timing: TorqueTiming::Instant,
            torque_shift_s: 0.0,
            torque_timing_uncertainty_s: 0.001,
        }
    }
}

/// The identified parameters, by their path in [`Parameters`]' TOML (`rmp` prefixes `robot.`).
pub const PARAMETER_PATHS: [&str; 6] = [
    "pendulum.mass_kg",
    "pendulum.com_distance_m",
    "pendulum.inertia_y_kg_m2",
    "pendulum.inertia_z_kg_m2",
    "friction.viscous_nm_s_rad",
    "friction.coulomb_nm",
];

/// Which base parameter of (I.4) each of [`PARAMETER_PATHS`] rests on.
const BASE_OF: [usize; 6] = [M11, M13, M33, M22, VISCOUS, COULOMB];

/// The excitation each base parameter of (I.4) needs, as the verdicts name it.
const NEEDS: [&str; N_BASE] = [
    "forward acceleration",
    "forward acceleration and pitch motion",
    "pitch acceleration",
    "yaw acceleration (turning)",
    "wheel motion relative to the body",
    "wheel reversals",
];

/// Why identification could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// No segment is long enough for the smoothing kernel.
    #[error("too few samples: {usable} usable, need at least {needed} in one segment")]
    TooFewSamples {
        /// Usable samples over all segments.
        usable: usize,
        /// Samples one segment needs.
        needed: usize,
    },
    /// Times are not finite, increasing and uniform (1 %) within a segment.
    #[error("segment {segment}: sample {index} breaks the uniform time grid")]
    BadTime {
        /// Segment index.
        segment: usize,
        /// Sample index within it.
        index: usize,
    },
    /// A value is NaN or infinite.
    #[error("segment {segment}: sample {index}: `{field}` is not finite")]
    NonFinite {
        /// Segment index.
        segment: usize,
        /// Sample index within it.
        index: usize,
        /// Field name of [`Sample`].
        field: &'static str,
    },
    /// The options are out of range.
    #[error("option `{field}` = {value}: {reason}")]
    BadOption {
        /// Field of [`Options`].
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// The prior parameters are invalid.
    #[error("prior parameters: {0}")]
    Prior(#[from] ParameterError),
    /// The identified parameters do not make a valid model (e.g. a negative inertia).
    #[error("the identified parameters are not a valid model: {0}")]
    Inconsistent(ParameterError),
}

/// Whether the data determined a parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Estimated within its bound.
    Identified,
    /// Not determined by these logs; the text names the missing excitation and its measure.
    NotIdentifiable(String),
    /// Not determined because the model of the data does not hold (the text says which part).
    ModelError(String),
}

impl Verdict {
    /// `identified` or `not identifiable (missing excitation: …)`.
    pub fn text(&self) -> String {
        match self {
            Verdict::Identified => "identified".to_string(),
            Verdict::NotIdentifiable(why) => {
                format!("not identifiable (missing excitation: {why})")
            }
            Verdict::ModelError(why) => format!("not identifiable (model error: {why})"),
        }
    }
}

/// One parameter's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Its path in [`Parameters`] (one of [`PARAMETER_PATHS`]).
    pub path: &'static str,
    /// The estimate (`None` when not identifiable).
    pub value: Option<f64>,
    /// Its standard error (`None` when not identifiable).
    pub std: Option<f64>,
    /// The prior (table) value.
    pub prior: f64,
    /// The verdict.
    pub verdict: Verdict,
    /// A qualification, e.g. that it rests on the table's mass.
    pub note: Option<&'static str>,
}

/// RMS excitation over the used samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Excitation {
    /// `ẍ`, m/s².
    pub forward_accel_m_s2: f64,
    /// `α̈`, rad/s².
    pub pitch_accel_rad_s2: f64,
    /// `θ̈`, rad/s².
    pub yaw_accel_rad_s2: f64,
    /// Wheel rate relative to the body (both wheels), rad/s.
    pub motor_rate_rad_s: f64,
    /// The smaller of the fractions of wheel samples turning forward / backward faster than 3ε.
    pub reversal_fraction: f64,
}

/// Statistics of the final solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// Segments used.
    pub segments: usize,
    /// Samples used (after the kernel's ends and the pitch limit).
    pub samples: usize,
    /// Rows of the regression (3 per sample).
    pub rows: usize,
    /// RMS residual of (I.1), (I.2), (I.3), N·m.
    pub residual_rms_nm: [f64; 3],
    /// Variance inflation for the residuals' autocorrelation.
    pub autocorrelation_inflation: f64,
    /// Fraction of rows the Huber weights down-weighted.
    pub downweighted_fraction: f64,
    /// The excitation the logs contain.
    pub excitation: Excitation,
    /// Base parameters (I.4) `[m11, m13, m33, m22₀, b, c]` as fitted (held ones at the prior).
    pub base: [f64; 6],
    /// Their standard errors (0 for held ones).
    pub base_std: [f64; 6],
}

/// The result of [`identify`].
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// One estimate per [`PARAMETER_PATHS`] entry, in that order.
    pub estimates: Vec<Estimate>,
    /// The prior with every identified value substituted (validated).
    pub parameters: Parameters,
    /// Fit statistics.
    pub fit: Fit,
}

impl Identification {
    /// The estimate for `path` (one of [`PARAMETER_PATHS`]).
    pub fn get(&self, path: &str) -> Option<&Estimate> {
        self.estimates.iter().find(|e| e.path == path)
    }
}

fn check_options(o: &Options) -> Result<(), IdentifyError> {
    let bad = |field, value, reason| {
        Err(IdentifyError::BadOption {
            field,
            value,
            reason,
        })
    };
    if !(o.smoothing_s.is_finite() && o.smoothing_s > 0.0 && o.smoothing_s <= 1.0) {
        return bad("smoothing_s", o.smoothing_s, "must be in (0, 1] s");
    }
    if !(o.max_pitch_rad.is_finite() && o.max_pitch_rad > 0.0) {
        return bad("max_pitch_rad", o.max_pitch_rad, "must be > 0");
    }
    if !(o.torque_shift_s.is_finite() && o.torque_shift_s.abs() <= 0.1) {
        return bad("torque_shift_s", o.torque_shift_s, "must be within ±0.1 s");
    }
    if !(o.torque_timing_uncertainty_s.is_finite()
        && (0.0..=0.01).contains(&o.torque_timing_uncertainty_s))
    {
        return bad(
            "torque_timing_uncertainty_s",
            o.torque_timing_uncertainty_s,
            "must be in [0, 0.01] s",
        );
    }
    if !(o.huber_k.is_finite() && o.huber_k > 0.0) {
        return bad("huber_k", o.huber_k, "must be > 0");
    }
    if !(o.horizon_s.is_finite() && o.horizon_s > 0.0) {
        return bad("horizon_s", o.horizon_s, "must be > 0");
    }
    Ok(())
}

fn check_finite(segment: usize, samples: &[Sample]) -> Result<(), IdentifyError> {
    for (index, s) in samples.iter().enumerate() {
        let fields = [
            ("t_s", s.t_s),
            ("pitch_rad", s.pitch_rad),
            ("pitch_rate_rad_s", s.pitch_rate_rad_s),
            ("left_wheel_m", s.left_wheel_m),
            ("right_wheel_m", s.right_wheel_m),
            ("left_torque_nm", s.left_torque_nm),
            ("right_torque_nm", s.right_torque_nm),
        ];
        if let Some((field, _)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(IdentifyError::NonFinite {
                segment,
                index,
                field,
            });
        }
    }
    Ok(())
}

/// Smooths every segment long enough for the kernel (shorter ones are skipped).
pub fn smooth_segments(
    segments: &[Vec<Sample>],
    prior: &Parameters,
    options: &Options,
) -> Result<Vec<Smoothed>, IdentifyError> {
    check_options(options)?;
    prior.validate()?;
    let mut out = Vec::new();
    let mut usable = 0;
    let mut needed = usize::MAX;
    for (i, seg) in segments.iter().enumerate() {
        check_finite(i, seg)?;
        if seg.len() < 3 {
            continue;
        }
        let dt = signals::uniform_period(i, seg)?;
        let half = ((4.0 * options.smoothing_s / dt).ceil() as usize).max(1);
        needed = needed.min(2 * half + 10);
        if seg.len() < 2 * half + 10 {
            continue;
        }
        let s = signals::smooth_segment(
            seg,
            dt,
            options.smoothing_s,
            prior.wheel_radius_m,
            prior.half_track_m,
            (options.torque_timing, options.torque_shift_s),
            prior.friction.coulomb_smoothing_rad_s,
        );
        usable += s.len();
        out.push(s);
    }
    if out.is_empty() {
        return Err(IdentifyError::TooFewSamples {
            usable,
            needed: if needed == usize::MAX { 10 } else { needed },
        });
    }
    Ok(out)
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

fn measure_excitation(segments: &[Smoothed], options: &Options, eps: f64) -> Excitation {
    let used = |s: &Smoothed, i: usize| s.alpha_rad[i].abs() <= options.max_pitch_rad;
    let collect = |f: &dyn Fn(&Smoothed, usize) -> f64| {
        rms(segments
            .iter()
            .flat_map(|s| (0..s.len()).filter(|&i| used(s, i)).map(move |i| (s, i)))
            .map(|(s, i)| f(s, i)))
    };
    let mut fwd = 0usize;
    let mut back = 0usize;
    let mut total = 0usize;
    for s in segments {
        for i in (0..s.len()).filter(|&i| used(s, i)) {
            for w in [s.motor_rate_rad_s[0][i], s.motor_rate_rad_s[1][i]] {
                total += 1;
                if w > 3.0 * eps {
                    fwd += 1;
                } else if w < -3.0 * eps {
                    back += 1;
                }
            }
        }
    }
    Excitation {
        forward_accel_m_s2: collect(&|s, i| s.a_m_s2[i]),
        pitch_accel_rad_s2: collect(&|s, i| s.alpha_ddot_rad_s2[i]),
        yaw_accel_rad_s2: collect(&|s, i| s.omega_dot_rad_s2[i]),
        motor_rate_rad_s: (0.5
            * (collect(&|s, i| s.motor_rate_rad_s[0][i]).powi(2)
                + collect(&|s, i| s.motor_rate_rad_s[1][i]).powi(2)))
        .sqrt(),
        reversal_fraction: fwd.min(back) as f64 / total.max(1) as f64,
    }
}

/// The base parameters (I.4) of a parameter set.
fn base_of(p: &Parameters) -> [f64; N_BASE] {
    let c = Constants::from_parameters(p);
    [
        c.m11,
        c.m13,
        c.m33,
        c.m22_0,
        p.friction.viscous_nm_s_rad,
        p.friction.coulomb_nm,
    ]
}

/// `m_l + m_r + (I_ly + I_ry)/r²`: the wheels' share of `m11`.
fn wheel_mass(p: &Parameters) -> f64 {
    let r2 = p.wheel_radius_m * p.wheel_radius_m;
    p.left_wheel.mass_kg
        + p.right_wheel.mass_kg
        + (p.left_wheel.inertia_spin_kg_m2 + p.right_wheel.inertia_spin_kg_m2) / r2
}

/// The wheels' share of `m22₀`.
fn wheel_yaw(p: &Parameters) -> f64 {
    p.left_wheel.inertia_diametral_kg_m2
        + p.right_wheel.inertia_diametral_kg_m2
        + p.half_track_m * p.half_track_m * wheel_mass(p)
}

/// (I.5): values and gradients with respect to the base parameters.
fn derive(base: &[f64; N_BASE], prior: &Parameters) -> [(f64, [f64; N_BASE]); 6] {
    let (m11, m13, m33, m22) = (base[M11], base[M13], base[M33], base[M22]);
    let mp = m11 - wheel_mass(prior);
    let unit = |j: usize| {
        let mut g = [0.0; N_BASE];
        g[j] = 1.0;
        g
    };
    let mut g_l = [0.0; N_BASE];
    g_l[M11] = -m13 / (mp * mp);
    g_l[M13] = 1.0 / mp;
    let mut g_iy = [0.0; N_BASE];
    g_iy[M11] = m13 * m13 / (mp * mp);
    g_iy[M13] = -2.0 * m13 / mp;
    g_iy[M33] = 1.0;
    [
        (mp, unit(M11)),
        (m13 / mp, g_l),
        (m33 - m13 * m13 / mp, g_iy),
        (m22 - wheel_yaw(prior), unit(M22)),
        (base[VISCOUS], unit(VISCOUS)),
        (base[COULOMB], unit(COULOMB)),
    ]
}

fn propagate(grad: &[f64; N_BASE], cov: &[[f64; N_BASE]; N_BASE]) -> f64 {
    let mut v = 0.0;
    for i in 0..N_BASE {
        for j in 0..N_BASE {
            v += grad[i] * cov[i][j] * grad[j];
        }
    }
    v.max(0.0).sqrt()
}

/// What each base parameter needs, and whether the logs have it.
fn excitation_gates(x: &Excitation, t: &ExcitationThresholds) -> [Option<String>; N_BASE] {
    let gate = |what: &str, have: f64, need: f64, unit: &str| {
        (have < need).then(|| format!("{what}: RMS {have:.3} {unit} < {need} {unit}"))
    };
    let forward = gate(
        "forward acceleration",
        x.forward_accel_m_s2,
        t.forward_accel_m_s2,
        "m/s²",
    );
    let pitch = gate(
        "pitch acceleration",
        x.pitch_accel_rad_s2,
        t.pitch_accel_rad_s2,
        "rad/s²",
    );
    let reversals = (x.reversal_fraction < t.reversal_fraction).then(|| {
        format!(
            "wheel reversals: {:.1} % of samples each way < {:.1} %",
            100.0 * x.reversal_fraction,
            100.0 * t.reversal_fraction
        )
    });
    [
        forward.clone(),
        pitch.clone().or(forward),
        pitch,
        gate(
            "yaw acceleration (turning)",
            x.yaw_accel_rad_s2,
            t.yaw_accel_rad_s2,
            "rad/s²",
        ),
        gate(
            "wheel motion relative to the body",
            x.motor_rate_rad_s,
            t.motor_rate_rad_s,
            "rad/s",
        ),
        reversals,
    ]
}

/// Fits the parameters of [`PARAMETER_PATHS`] to the samples of one or more logs.
///
/// Each segment is a run of samples on a uniform time grid (split a log at gaps). `prior`
/// supplies what is not identified (wheels, geometry, `I_px`, the friction smoothing) and the
/// value held for any parameter the data cannot determine.
pub fn identify(
    segments: &[Vec<Sample>],
    prior: &Parameters,
    options: &Options,
) -> Result<Identification, IdentifyError> {
    let smoothed = smooth_segments(segments, prior, options)?;
    let eps = prior.friction.coulomb_smoothing_rad_s;
    let rows = rows_of(&smoothed, prior, options);
    let excitation = measure_excitation(&smoothed, options, eps);
    let prior_base = base_of(prior);
    let mut held: [Option<String>; N_BASE] = excitation_gates(&excitation, &options.excitation);
    if options.torque_timing == TorqueTiming::Snapshot {
        held = core::array::from_fn(|_| Some(SNAPSHOT.to_string()));
    }
    let needed = 2 * ((4.0 * options.smoothing_s / smoothed[0].dt_s).ceil() as usize) + 10;
    if rows.len() < 3 * N_BASE {
        return Err(IdentifyError::TooFewSamples {
            usable: rows.len() / 3,
            needed,
        });
    }
    loop {
        let fixed: [Option<f64>; N_BASE] =
            core::array::from_fn(|j| held[j].as_ref().map(|_| prior_base[j]));
        let solution = if fixed.iter().all(Option::is_some) {
            None
        } else {
            regress::solve(&rows, &fixed, options.huber_k, options.iterations)
        };
        let solution = solution.map(|s| {
            let s = with_jackknife(s, &rows, &fixed, options);
            sensitivity::with_sensitivity(s, segments, prior, options, &fixed)
        });
        let Some(sol) = solution else {
            // Rank deficient (or nothing left to fit): every free parameter is unidentifiable.
            let mut changed = false;
            for j in 0..N_BASE {
                if held[j].is_none() {
                    held[j] = Some(format!(
                        "{}: the logs do not separate it from the others",
                        NEEDS[j]
                    ));
                    changed = true;
                }
            }
            if changed {
                continue;
            }
            return finish(
                prior,
                &prior_base,
                None,
                &held,
                &rows,
                &smoothed,
                excitation,
                options,
            );
        };
        let derived = derive(&sol.p, prior);
        let mut newly_held = false;
        for (k, (value, grad)) in derived.iter().enumerate() {
            let j = BASE_OF[k];
            if held[j].is_some() {
                continue;
            }
            let std = propagate(grad, &sol.cov);
            let bound = (options.max_relative_std[k] * value.abs()).max(options.std_floor[k]);
            if std.is_nan() || std > bound {
                held[j] = Some(format!(
                    "{}: too little to determine it, standard error {std:.3e} > {bound:.3e}",
                    NEEDS[j]
                ));
                newly_held = true;
            }
        }
        if !newly_held {
            return finish(
                prior,
                &prior_base,
                Some(sol),
                &held,
                &rows,
                &smoothed,
                excitation,
                options,
            );
        }
    }
}

/// The stacked rows of (I.1)–(I.3) for every sample of `smoothed`.
fn rows_of(smoothed: &[Smoothed], prior: &Parameters, options: &Options) -> Rows {
    let consts = RowConstants {
        r: prior.wheel_radius_m,
        l: prior.half_track_m,
        g: prior.gravity_m_s2,
        k: Constants::from_parameters(prior).m22_sin2,
        max_pitch_rad: options.max_pitch_rad,
    };
    let mut rows = Rows::default();
    for (i, s) in smoothed.iter().enumerate() {
        rows.push_segment(i, s, &consts);
    }
    rows
}

/// The verdict text of [`TorqueTiming::Snapshot`].
const SNAPSHOT: &str = "the logged torque is a snapshot of the last millisecond, not the torque \
     the motion responded to (tractor servo transients); log the period mean (`[sim] \
     torque_report = \"period-mean\"`) or pass `--torque instant` if the torque is smooth";

/// `sol` with the block jackknife's covariance added to the analytic one (see [`jackknife`]).
fn with_jackknife(
    mut sol: regress::Solution,
    rows: &Rows,
    fixed: &[Option<f64>; N_BASE],
    options: &Options,
) -> regress::Solution {
    if let Some(jk) = jackknife::covariance(rows, fixed, options.huber_k, options.iterations) {
        for (row, jk_row) in sol.cov.iter_mut().zip(jk.iter()) {
            for (c, j) in row.iter_mut().zip(jk_row.iter()) {
                *c += j;
            }
        }
    }
    sol
}

#[allow(clippy::too_many_arguments)]
fn finish(
    prior: &Parameters,
    prior_base: &[f64; N_BASE],
    sol: Option<regress::Solution>,
    held: &[Option<String>; N_BASE],
    rows: &Rows,
    smoothed: &[Smoothed],
    excitation: Excitation,
    _options: &Options,
) -> Result<Identification, IdentifyError> {
    let base = sol.as_ref().map_or(*prior_base, |s| s.p);
    let cov = sol.as_ref().map_or([[0.0; N_BASE]; N_BASE], |s| s.cov);
    let derived = derive(&base, prior);
    let prior_derived = derive(prior_base, prior);
    let mut params = *prior;
    let mut estimates = Vec::with_capacity(6);
    for (k, path) in PARAMETER_PATHS.iter().enumerate() {
        let j = BASE_OF[k];
        let (value, grad) = derived[k];
        let (verdict, value, std) = match &held[j] {
            Some(why) if why == SNAPSHOT => (Verdict::ModelError(why.clone()), None, None),
            Some(why) => (Verdict::NotIdentifiable(why.clone()), None, None),
            None => (
                Verdict::Identified,
                Some(value),
                Some(propagate(&grad, &cov)),
            ),
        };
        let note = match k {
            1 | 2 if held[M11].is_some() && value.is_some() => {
                Some("with the prior's pendulum mass (the mass is not identifiable)")
            }
            0..=3 => Some("wheel masses and inertias from the prior"),
            _ => None,
        };
        if let Some(v) = value {
            set_path(&mut params, path, v);
        }
        estimates.push(Estimate {
            path,
            value,
            std,
            prior: prior_derived[k].0,
            verdict,
            note,
        });
    }
    params.validate().map_err(IdentifyError::Inconsistent)?;
    let (rms, inflation, down) = sol.as_ref().map_or(([f64::NAN; 3], 1.0, 0.0), |s| {
        (s.rms_nm, s.inflation, s.downweighted)
    });
    let base_std = core::array::from_fn(|j| cov[j][j].max(0.0).sqrt());
    Ok(Identification {
        estimates,
        parameters: params,
        fit: Fit {
            segments: smoothed.len(),
            samples: rows.len() / 3,
            rows: rows.len(),
            residual_rms_nm: rms,
            autocorrelation_inflation: inflation,
            downweighted_fraction: down,
            excitation,
            base,
            base_std,
        },
    })
}

fn set_path(p: &mut Parameters, path: &str, v: f64) {
    match path {
        "pendulum.mass_kg" => p.pendulum.mass_kg = v,
        "pendulum.com_distance_m" => p.pendulum.com_distance_m = v,
        "pendulum.inertia_y_kg_m2" => p.pendulum.inertia_y_kg_m2 = v,
        "pendulum.inertia_z_kg_m2" => p.pendulum.inertia_z_kg_m2 = v,
        "friction.viscous_nm_s_rad" => p.friction.viscous_nm_s_rad = v,
        "friction.coulomb_nm" => p.friction.coulomb_nm = v,
        _ => {}
    }
}

/// Re-simulates windows of `options.horizon_s` of the logs with `params` and the logged
/// torques (validation; see [`predict::Prediction`]).
pub fn predict(
    segments: &[Vec<Sample>],
    smoothing_prior: &Parameters,
    params: &Parameters,
    options: &Options,
) -> Result<Prediction, IdentifyError> {
    let smoothed = smooth_segments(segments, smoothing_prior, options)?;
    predict::predict_smoothed(&smoothed, params, options.horizon_s, options.max_pitch_rad)
        .map_err(IdentifyError::Inconsistent)
}

#[cfg(test)]
mod tests;
