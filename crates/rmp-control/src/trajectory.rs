//! Reference trajectories for the unicycle trackers (thesis §3.1.2).
//!
//! A trajectory is a twice-differentiable path p_d(t) = (x_d(t), y_d(t)); the unicycle
//! reference follows from it by
//! - (3.1) v_d = √(ẋ_d² + ẏ_d²),
//! - (3.2) θ_d = atan2(ẏ_d, ẋ_d),
//! - (3.3) ω_d = (ÿ_d ẋ_d − ẍ_d ẏ_d)/(ẋ_d² + ẏ_d²) (the thesis prints ÿ_d ẋ_d − ẋ_d ÿ_d, a
//!   typo: the numerator is the planar cross product of velocity and acceleration).
//!
//! Five shapes: the thesis' circle x_d = c sin ω₀t, y_d = c(1 − cos ω₀t) (§6.2.1, c = 1 m,
//! ω₀ = 2π/15 rad/s), a figure-eight (lemniscate of Gerono), a straight line at constant speed,
//! a C² cubic spline in time through user waypoints (clamped: it starts and ends at rest), and
//! `excitation`, multisines on the forward velocity and yaw rate for model identification
//! ([`crate::excitation`]; its `v_d` is signed and `θ_d` is the robot's heading).
//! Every trajectory is checked against the platform's [`CommandLimits`] before a run
//! ([`Trajectory::check_limits`]): speed, yaw rate, and their rates of change.

use core::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, finite, positive};
use crate::excitation::{Excitation, ExcitationSpec};
use crate::safety::CommandLimits;
use rmp_model::Parameters;

/// The reference at one instant: position and its first three derivatives, and the unicycle
/// reference (3.1)–(3.3) derived from them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    /// x_d (m).
    pub x_m: f64,
    /// y_d (m).
    pub y_m: f64,
    /// ẋ_d (m/s).
    pub vx_m_s: f64,
    /// ẏ_d (m/s).
    pub vy_m_s: f64,
    /// ẍ_d (m/s²).
    pub ax_m_s2: f64,
    /// ÿ_d (m/s²).
    pub ay_m_s2: f64,
    /// x⃛_d (m/s³).
    pub jx_m_s3: f64,
    /// y⃛_d (m/s³).
    pub jy_m_s3: f64,
    /// θ_d, (3.2) (rad, in (−π, π]).
    pub theta_rad: f64,
    /// v_d, (3.1) (m/s, ≥ 0; signed for `excitation`, negative when backing up).
    pub v_m_s: f64,
    /// ω_d, (3.3) (rad/s; 0 where v_d = 0).
    pub omega_rad_s: f64,
    /// dv_d/dt (m/s²).
    pub v_dot_m_s2: f64,
    /// dω_d/dt (rad/s²).
    pub omega_dot_rad_s2: f64,
}

/// Speeds below this are treated as "at rest" (heading taken from a neighbouring instant).
const REST_SPEED_M_S: f64 = 1e-9;

impl ReferenceSample {
    /// Fill the derived unicycle quantities (3.1)–(3.3) from the path derivatives.
    fn from_derivatives(p: [f64; 2], v: [f64; 2], a: [f64; 2], j: [f64; 2]) -> Self {
        let speed2 = v[0] * v[0] + v[1] * v[1];
        let speed = speed2.sqrt();
        let (theta, omega, v_dot, omega_dot) = if speed > REST_SPEED_M_S {
            let cross_va = v[0] * a[1] - v[1] * a[0];
            let omega = cross_va / speed2;
            let v_dot = (v[0] * a[0] + v[1] * a[1]) / speed;
            let cross_vj = v[0] * j[1] - v[1] * j[0];
            let omega_dot = cross_vj / speed2 - 2.0 * omega * v_dot / speed;
            (v[1].atan2(v[0]), omega, v_dot, omega_dot)
        } else {
            // At rest the heading is the direction of the acceleration (starting from rest).
            let a_norm = (a[0] * a[0] + a[1] * a[1]).sqrt();
            let theta = if a_norm > 0.0 { a[1].atan2(a[0]) } else { 0.0 };
            (theta, 0.0, a_norm, 0.0)
        };
        Self {
            x_m: p[0],
            y_m: p[1],
            vx_m_s: v[0],
            vy_m_s: v[1],
            ax_m_s2: a[0],
            ay_m_s2: a[1],
            jx_m_s3: j[0],
            jy_m_s3: j[1],
            theta_rad: theta,
            v_m_s: speed,
            omega_rad_s: omega,
            v_dot_m_s2: v_dot,
            omega_dot_rad_s2: omega_dot,
        }
    }
}

/// One waypoint of a spline trajectory: where to be and when.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time since the start of the run (s).
    pub t_s: f64,
    /// x (m).
    pub x_m: f64,
    /// y (m).
    pub y_m: f64,
}

/// A trajectory as written in a config file (`kind = "circle" | "figure-eight" | "line" |
/// "spline"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TrajectoryConfig {
    /// x_d = x₀ + c sin(ω₀t), y_d = y₀ + c(1 − cos ω₀t): a circle through (x₀, y₀), starting
    /// along +x, counter-clockwise for ω₀ > 0 (thesis §6.2.1).
    Circle {
        /// c (m). Thesis: 1.0.
        #[serde(default = "default_radius")]
        radius_m: f64,
        /// ω₀ (rad/s). Thesis: 2π/15.
        #[serde(default = "default_rate")]
        angular_rate_rad_s: f64,
        /// Start point x₀ (m).
        #[serde(default)]
        start_x_m: f64,
        /// Start point y₀ (m).
        #[serde(default)]
        start_y_m: f64,
        /// Run length checked against the limits (s).
        #[serde(default = "default_duration")]
        duration_s: f64,
    },
    /// Lemniscate of Gerono x_d = a sin(ωt), y_d = (a/2) sin(2ωt), through the origin.
    FigureEight {
        /// a (m).
        #[serde(default = "default_radius")]
        amplitude_m: f64,
        /// Period of one full eight (s), ω = 2π/period.
        #[serde(default = "default_eight_period")]
        period_s: f64,
        /// Run length checked against the limits (s).
        #[serde(default = "default_duration")]
        duration_s: f64,
    },
    /// Constant-speed straight line from (x₀, y₀) along heading ψ.
    Line {
        /// x₀ (m).
        #[serde(default)]
        start_x_m: f64,
        /// y₀ (m).
        #[serde(default)]
        start_y_m: f64,
        /// ψ (rad).
        #[serde(default)]
        heading_rad: f64,
        /// Speed along the line (m/s, > 0).
        #[serde(default = "default_line_speed")]
        speed_m_s: f64,
        /// Run length checked against the limits (s).
        #[serde(default = "default_duration")]
        duration_s: f64,
    },
    /// C² cubic spline in time through the waypoints, at rest at the first and last one; the
    /// reference holds the last waypoint afterwards.
    Spline {
        /// At least two waypoints with strictly increasing times.
        waypoints: Vec<Waypoint>,
    },
    /// Multisines on the forward velocity and the yaw rate, for `rmp identify`
    /// ([`crate::excitation`]): rich in accelerations, inside the command limits and a
    /// quasi-static pitch envelope; the robot stays within about `a/(2π f_min)` of its start
    /// line when `forward_offset_m_s` is 0.
    Excitation {
        /// Peak of the forward-velocity multisine, m/s (default 0.3).
        #[serde(default = "default_forward_amplitude")]
        forward_amplitude_m_s: f64,
        /// Mean forward velocity, m/s (default 0; above the amplitude the robot never
        /// reverses, which `oriolo-tracker` needs).
        #[serde(default)]
        forward_offset_m_s: f64,
        /// Peak of the yaw-rate multisine, rad/s (default 0.6).
        #[serde(default = "default_yaw_amplitude")]
        yaw_amplitude_rad_s: f64,
        /// Lowest frequency, Hz (default 0.05).
        #[serde(default = "default_min_frequency")]
        min_frequency_hz: f64,
        /// Highest frequency, Hz (default 1.0).
        #[serde(default = "default_max_frequency")]
        max_frequency_hz: f64,
        /// Sines per channel (default 6, at most 32).
        #[serde(default = "default_components")]
        components: u32,
        /// Length of the manoeuvre, s (default 90); at rest afterwards.
        #[serde(default = "default_excitation_duration")]
        duration_s: f64,
        /// Fade in and out, s (default 2).
        #[serde(default = "default_ramp")]
        ramp_s: f64,
        /// Largest quasi-static lean the forward acceleration may ask for, rad (default 0.15,
        /// ≈ 8.6°; checked against the robot's parameters by the trackers).
        #[serde(default = "default_max_pitch")]
        max_pitch_rad: f64,
    },
}

fn default_forward_amplitude() -> f64 {
    0.3
}
fn default_yaw_amplitude() -> f64 {
    0.6
}
fn default_min_frequency() -> f64 {
    0.05
}
fn default_max_frequency() -> f64 {
    1.0
}
fn default_components() -> u32 {
    6
}
fn default_excitation_duration() -> f64 {
    90.0
}
fn default_ramp() -> f64 {
    2.0
}
fn default_max_pitch() -> f64 {
    0.15
}

fn default_radius() -> f64 {
    1.0
}
fn default_rate() -> f64 {
    2.0 * PI / 15.0
}
fn default_duration() -> f64 {
    60.0
}
fn default_eight_period() -> f64 {
    30.0
}
fn default_line_speed() -> f64 {
    0.5
}

impl Default for TrajectoryConfig {
    /// The thesis' circle (§6.2.1): c = 1 m, ω₀ = 2π/15 rad/s, 60 s.
    fn default() -> Self {
        Self::Circle {
            radius_m: default_radius(),
            angular_rate_rad_s: default_rate(),
            start_x_m: 0.0,
            start_y_m: 0.0,
            duration_s: default_duration(),
        }
    }
}

/// Why a trajectory cannot be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The reference needs more than the platform can do.
    #[error("{quantity} reaches {value:.4} at t = {time_s:.3} s, above the limit {limit}")]
    ExceedsLimit {
        /// Which quantity (`v_d`, `omega_d`, `dv_d/dt`, `domega_d/dt`).
        quantity: &'static str,
        /// Its largest magnitude.
        value: f64,
        /// The limit.
        limit: f64,
        /// When it peaks (s since start).
        time_s: f64,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Spline1 {
    t: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>, // second derivatives at knots
}

impl Spline1 {
    /// Clamped cubic spline with zero end slopes.
    fn clamped(t: &[f64], y: &[f64]) -> Self {
        let n = t.len();
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        // Tridiagonal system for the knot second derivatives M_0..M_{n-1}.
        let mut sub = vec![0.0; n];
        let mut diag = vec![0.0; n];
        let mut sup = vec![0.0; n];
        let mut rhs = vec![0.0; n];
        diag[0] = 2.0 * h[0];
        sup[0] = h[0];
        rhs[0] = 6.0 * ((y[1] - y[0]) / h[0]);
        for i in 1..n - 1 {
            sub[i] = h[i - 1];
            diag[i] = 2.0 * (h[i - 1] + h[i]);
            sup[i] = h[i];
            rhs[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
        }
        sub[n - 1] = h[n - 2];
        diag[n - 1] = 2.0 * h[n - 2];
        rhs[n - 1] = 6.0 * (-(y[n - 1] - y[n - 2]) / h[n - 2]);
        // Thomas algorithm (diagonally dominant: stable).
        for i in 1..n {
            let w = sub[i] / diag[i - 1];
            diag[i] -= w * sup[i - 1];
            rhs[i] -= w * rhs[i - 1];
        }
        let mut m = vec![0.0; n];
        m[n - 1] = rhs[n - 1] / diag[n - 1];
        for i in (0..n - 1).rev() {
            m[i] = (rhs[i] - sup[i] * m[i + 1]) / diag[i];
        }
        Self {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// Value and first three derivatives at time `t` (held constant outside the knots).
    fn eval(&self, t: f64) -> [f64; 4] {
        let n = self.t.len();
        if t <= self.t[0] {
            return [self.y[0], 0.0, 0.0, 0.0];
        }
        if t >= self.t[n - 1] {
            return [self.y[n - 1], 0.0, 0.0, 0.0];
        }
        // Segment i with t_i <= t < t_{i+1}.
        let i = match self.t.binary_search_by(|probe| probe.total_cmp(&t)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i - 1,
        };
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        let h = t1 - t0;
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let a = t1 - t;
        let b = t - t0;
        let c0 = y0 / h - m0 * h / 6.0;
        let c1 = y1 / h - m1 * h / 6.0;
        let val = m0 * a * a * a / (6.0 * h) + m1 * b * b * b / (6.0 * h) + c0 * a + c1 * b;
        let d1 = -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) - c0 + c1;
        let d2 = m0 * a / h + m1 * b / h;
        let d3 = (m1 - m0) / h;
        [val, d1, d2, d3]
    }
}

/// A validated trajectory, evaluated without allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    shape: Shape,
    duration_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Circle {
        c: f64,
        w: f64,
        x0: f64,
        y0: f64,
    },
    Eight {
        a: f64,
        w: f64,
    },
    Line {
        x0: f64,
        y0: f64,
        psi: f64,
        speed: f64,
    },
    Spline {
        x: Spline1,
        y: Spline1,
    },
    Excitation(Box<Excitation>),
}

fn excitation_spec(cfg: &TrajectoryConfig) -> Result<Option<ExcitationSpec>, ConfigError> {
    let TrajectoryConfig::Excitation {
        forward_amplitude_m_s,
        forward_offset_m_s,
        yaw_amplitude_rad_s,
        min_frequency_hz,
        max_frequency_hz,
        components,
        duration_s,
        ramp_s,
        max_pitch_rad,
    } = cfg
    else {
        return Ok(None);
    };
    let non_negative = |field: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(ConfigError::invalid(
                field,
                format!("must be finite and >= 0, got {v}"),
            ))
        }
    };
    non_negative("forward_amplitude_m_s", *forward_amplitude_m_s)?;
    finite("forward_offset_m_s", *forward_offset_m_s)?;
    non_negative("yaw_amplitude_rad_s", *yaw_amplitude_rad_s)?;
    if *forward_amplitude_m_s == 0.0 && *yaw_amplitude_rad_s == 0.0 {
        return Err(ConfigError::invalid(
            "forward_amplitude_m_s",
            "an excitation needs a forward or a yaw amplitude above 0",
        ));
    }
    positive("min_frequency_hz", *min_frequency_hz)?;
    positive("max_frequency_hz", *max_frequency_hz)?;
    if max_frequency_hz <= min_frequency_hz || *max_frequency_hz > 10.0 {
        return Err(ConfigError::invalid(
            "max_frequency_hz",
            format!(
                "must be above min_frequency_hz ({min_frequency_hz}) and at most 10 Hz (the loop runs at 100 Hz), got {max_frequency_hz}"
            ),
        ));
    }
    if !(1..=32).contains(components) {
        return Err(ConfigError::invalid(
            "components",
            format!("must be 1..=32, got {components}"),
        ));
    }
    positive("ramp_s", *ramp_s)?;
    positive("duration_s", *duration_s)?;
    if *duration_s < 2.0 * ramp_s || *duration_s > 3600.0 {
        return Err(ConfigError::invalid(
            "duration_s",
            format!(
                "must be at least twice ramp_s ({ramp_s}) and at most 3600 s, got {duration_s}"
            ),
        ));
    }
    if !(max_pitch_rad.is_finite() && *max_pitch_rad > 0.0 && *max_pitch_rad <= 0.35) {
        return Err(ConfigError::invalid(
            "max_pitch_rad",
            format!("must be in (0, 0.35] rad, got {max_pitch_rad}"),
        ));
    }
    Ok(Some(ExcitationSpec {
        forward_amplitude_m_s: *forward_amplitude_m_s,
        forward_offset_m_s: *forward_offset_m_s,
        yaw_amplitude_rad_s: *yaw_amplitude_rad_s,
        min_frequency_hz: *min_frequency_hz,
        max_frequency_hz: *max_frequency_hz,
        components: *components as usize,
        duration_s: *duration_s,
        ramp_s: *ramp_s,
        max_pitch_rad: *max_pitch_rad,
    }))
}

/// `κ` of [`Excitation::peak_lean`] for a robot: `(m_p l_p + r m11)/(m_p l_p g)`, rad per
/// m/s² of forward acceleration (≈ 0.25 for the RMP-100).
fn lean_per_acceleration(p: &Parameters) -> f64 {
    let r = p.wheel_radius_m;
    let m11 = p.pendulum.mass_kg
        + p.left_wheel.mass_kg
        + p.right_wheel.mass_kg
        + (p.left_wheel.inertia_spin_kg_m2 + p.right_wheel.inertia_spin_kg_m2) / (r * r);
    let m13 = p.pendulum.mass_kg * p.pendulum.com_distance_m;
    (m13 + r * m11) / (m13 * p.gravity_m_s2)
}

impl Trajectory {
    /// Validate a config and build the trajectory. Errors name the offending field.
    pub fn new(cfg: &TrajectoryConfig) -> Result<Self, ConfigError> {
        if let Some(spec) = excitation_spec(cfg)? {
            return Ok(Self {
                shape: Shape::Excitation(Box::new(Excitation::new(spec))),
                duration_s: spec.duration_s,
            });
        }
        match cfg {
            TrajectoryConfig::Circle {
                radius_m,
                angular_rate_rad_s,
                start_x_m,
                start_y_m,
                duration_s,
            } => {
                positive("radius_m", *radius_m)?;
                finite("angular_rate_rad_s", *angular_rate_rad_s)?;
                if *angular_rate_rad_s == 0.0 {
                    return Err(ConfigError::invalid(
                        "angular_rate_rad_s",
                        "must be non-zero",
                    ));
                }
                finite("start_x_m", *start_x_m)?;
                finite("start_y_m", *start_y_m)?;
                positive("duration_s", *duration_s)?;
                Ok(Self {
                    shape: Shape::Circle {
                        c: *radius_m,
                        w: *angular_rate_rad_s,
                        x0: *start_x_m,
                        y0: *start_y_m,
                    },
                    duration_s: *duration_s,
                })
            }
            TrajectoryConfig::FigureEight {
                amplitude_m,
                period_s,
                duration_s,
            } => {
                positive("amplitude_m", *amplitude_m)?;
                positive("period_s", *period_s)?;
                positive("duration_s", *duration_s)?;
                Ok(Self {
                    shape: Shape::Eight {
                        a: *amplitude_m,
                        w: 2.0 * PI / period_s,
                    },
                    duration_s: *duration_s,
                })
            }
            TrajectoryConfig::Line {
                start_x_m,
                start_y_m,
                heading_rad,
                speed_m_s,
                duration_s,
            } => {
                finite("start_x_m", *start_x_m)?;
                finite("start_y_m", *start_y_m)?;
                finite("heading_rad", *heading_rad)?;
                positive("speed_m_s", *speed_m_s)?;
                positive("duration_s", *duration_s)?;
                Ok(Self {
                    shape: Shape::Line {
                        x0: *start_x_m,
                        y0: *start_y_m,
                        psi: *heading_rad,
                        speed: *speed_m_s,
                    },
                    duration_s: *duration_s,
                })
            }
            TrajectoryConfig::Spline { waypoints } => {
                if waypoints.len() < 2 {
                    return Err(ConfigError::invalid(
                        "waypoints",
                        format!("need at least 2 waypoints, got {}", waypoints.len()),
                    ));
                }
                for (i, w) in waypoints.iter().enumerate() {
                    finite(&format!("waypoints[{i}].t_s"), w.t_s)?;
                    finite(&format!("waypoints[{i}].x_m"), w.x_m)?;
                    finite(&format!("waypoints[{i}].y_m"), w.y_m)?;
                    if i > 0 && w.t_s <= waypoints[i - 1].t_s {
                        return Err(ConfigError::invalid(
                            format!("waypoints[{i}].t_s"),
                            format!(
                                "times must increase strictly: {} after {}",
                                w.t_s,
                                waypoints[i - 1].t_s
                            ),
                        ));
                    }
                }
                let t: Vec<f64> = waypoints.iter().map(|w| w.t_s).collect();
                let x: Vec<f64> = waypoints.iter().map(|w| w.x_m).collect();
                let y: Vec<f64> = waypoints.iter().map(|w| w.y_m).collect();
                let duration_s = t[t.len() - 1];
                Ok(Self {
                    shape: Shape::Spline {
                        x: Spline1::clamped(&t, &x),
                        y: Spline1::clamped(&t, &y),
                    },
                    duration_s,
                })
            }
            TrajectoryConfig::Excitation { .. } => unreachable!("handled by excitation_spec"),
        }
    }

    /// The run length the trajectory was checked for (spline: time of the last waypoint).
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Position and derivatives at `t_s` seconds since the start of the run.
    pub fn sample(&self, t_s: f64) -> ReferenceSample {
        match &self.shape {
            Shape::Circle { c, w, x0, y0 } => {
                let (s, co) = (w * t_s).sin_cos();
                let p = [x0 + c * s, y0 + c * (1.0 - co)];
                let v = [c * w * co, c * w * s];
                let a = [-c * w * w * s, c * w * w * co];
                let j = [-c * w * w * w * co, -c * w * w * w * s];
                ReferenceSample::from_derivatives(p, v, a, j)
            }
            Shape::Eight { a, w } => {
                let (s1, c1) = (w * t_s).sin_cos();
                let (s2, c2) = (2.0 * w * t_s).sin_cos();
                let p = [a * s1, 0.5 * a * s2];
                let v = [a * w * c1, a * w * c2];
                let acc = [-a * w * w * s1, -2.0 * a * w * w * s2];
                let j = [-a * w * w * w * c1, -4.0 * a * w * w * w * c2];
                ReferenceSample::from_derivatives(p, v, acc, j)
            }
            Shape::Line { x0, y0, psi, speed } => {
                let (s, c) = psi.sin_cos();
                let p = [x0 + speed * c * t_s, y0 + speed * s * t_s];
                let mut out = ReferenceSample::from_derivatives(
                    p,
                    [speed * c, speed * s],
                    [0.0; 2],
                    [0.0; 2],
                );
                out.theta_rad = *psi;
                out
            }
            Shape::Spline { x, y } => {
                let ex = x.eval(t_s);
                let ey = y.eval(t_s);
                let mut out = ReferenceSample::from_derivatives(
                    [ex[0], ey[0]],
                    [ex[1], ey[1]],
                    [ex[2], ey[2]],
                    [ex[3], ey[3]],
                );
                if out.v_m_s <= REST_SPEED_M_S {
                    // Before the start / after the end: keep the heading of the motion there.
                    let t0 = x.t[0];
                    let t1 = x.t[x.t.len() - 1];
                    let probe = if t_s <= t0 + 1e-6 {
                        t0 + 1e-3 * (t1 - t0)
                    } else {
                        t1 - 1e-3 * (t1 - t0)
                    };
                    let px = x.eval(probe);
                    let py = y.eval(probe);
                    out.theta_rad = py[1].atan2(px[1]);
                }
                out
            }
            Shape::Excitation(ex) => {
                let e = ex.sample(t_s);
                let (s, c) = e.theta.sin_cos();
                let (v, vd, vdd) = (e.v.v, e.v.d1, e.v.d2);
                let (w, wd) = (e.omega.v, e.omega.d1);
                ReferenceSample {
                    x_m: e.x,
                    y_m: e.y,
                    vx_m_s: v * c,
                    vy_m_s: v * s,
                    ax_m_s2: vd * c - v * w * s,
                    ay_m_s2: vd * s + v * w * c,
                    jx_m_s3: vdd * c - 2.0 * vd * w * s - v * wd * s - v * w * w * c,
                    jy_m_s3: vdd * s + 2.0 * vd * w * c + v * wd * c - v * w * w * s,
                    theta_rad: crate::controller::wrap_angle(e.theta),
                    v_m_s: v,
                    omega_rad_s: w,
                    v_dot_m_s2: vd,
                    omega_dot_rad_s2: wd,
                }
            }
        }
    }

    /// Checks the quasi-static lean an `excitation` asks of a balancing robot with `params`
    /// against its `max_pitch_rad` (other shapes: always fine). Trackers call it at build time.
    pub fn check_pitch_envelope(&self, params: &Parameters) -> Result<(), TrajectoryError> {
        let Shape::Excitation(ex) = &self.shape else {
            return Ok(());
        };
        let (lean, time_s) = ex.peak_lean(lean_per_acceleration(params));
        if lean.is_nan() || lean > ex.spec.max_pitch_rad {
            return Err(TrajectoryError::ExceedsLimit {
                quantity: "quasi-static pitch (rad)",
                value: lean,
                limit: ex.spec.max_pitch_rad,
                time_s,
            });
        }
        Ok(())
    }

    /// The span from 0 over which the speed, yaw rate and their rates take every value they
    /// take over the run: one period 2π/ω of a circle or a figure eight, an instant of a line
    /// (all constant), the whole of a spline; never longer than the run.
    fn limit_check_span_s(&self) -> f64 {
        let span = match &self.shape {
            Shape::Circle { w, .. } | Shape::Eight { w, .. } if *w != 0.0 => {
                std::f64::consts::TAU / w.abs()
            }
            Shape::Line { .. } => 0.0,
            _ => self.duration_s,
        };
        span.min(self.duration_s)
    }

    /// The largest speed, |yaw rate|, |dv/dt| and |dω/dt| over `[0, span_s]` sampled every
    /// millisecond, each with its time (NaN wins).
    fn worst_over(&self, span_s: f64) -> [(f64, f64); 4] {
        let dt = 1e-3;
        let steps = (span_s / dt).ceil() as usize;
        let mut worst: [(f64, f64); 4] = [(0.0, 0.0); 4];
        for k in 0..=steps {
            let t = (k as f64 * dt).min(span_s);
            let s = self.sample(t);
            let vals = [
                s.v_m_s.abs(),
                s.omega_rad_s.abs(),
                s.v_dot_m_s2.abs(),
                s.omega_dot_rad_s2.abs(),
            ];
            for (w, v) in worst.iter_mut().zip(vals) {
                if v > w.0 || v.is_nan() {
                    *w = (v, t);
                }
            }
        }
        worst
    }

    /// Check the reference against the platform limits over `[0, duration]`, sampled every
    /// millisecond. Periodic shapes are sampled over one period (the same values repeat), so
    /// the check costs the same for a one-hour run as for one lap. Run this before a run
    /// starts.
    pub fn check_limits(&self, limits: &CommandLimits) -> Result<(), TrajectoryError> {
        let worst = self.worst_over(self.limit_check_span_s());
        let checks = [
            ("v_d", limits.max_v_m_s),
            ("omega_d", limits.max_omega_rad_s),
            ("dv_d/dt", limits.max_accel_m_s2),
            ("domega_d/dt", limits.max_yaw_accel_rad_s2),
        ];
        for ((quantity, limit), (value, time_s)) in checks.into_iter().zip(worst) {
            if value.is_nan() || value > limit {
                return Err(TrajectoryError::ExceedsLimit {
                    quantity,
                    value,
                    limit,
                    time_s,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn num_diff(tr: &Trajectory, t: f64) -> ReferenceSample {
        let h = 1e-5;
        let a = tr.sample(t - h);
        let b = tr.sample(t + h);
        ReferenceSample {
            x_m: (b.x_m - a.x_m) / (2.0 * h),
            y_m: (b.y_m - a.y_m) / (2.0 * h),
            vx_m_s: (b.vx_m_s - a.vx_m_s) / (2.0 * h),
            vy_m_s: (b.vy_m_s - a.vy_m_s) / (2.0 * h),
            ax_m_s2: (b.ax_m_s2 - a.ax_m_s2) / (2.0 * h),
            ay_m_s2: (b.ay_m_s2 - a.ay_m_s2) / (2.0 * h),
            theta_rad: crate::controller::wrap_angle(b.theta_rad - a.theta_rad) / (2.0 * h),
            v_m_s: (b.v_m_s - a.v_m_s) / (2.0 * h),
            omega_rad_s: (b.omega_rad_s - a.omega_rad_s) / (2.0 * h),
            ..Default::default()
        }
    }

    fn all_shapes() -> Vec<Trajectory> {
        vec![
            Trajectory::new(&TrajectoryConfig::default()).unwrap(),
            Trajectory::new(&TrajectoryConfig::FigureEight {
                amplitude_m: 1.5,
                period_s: 30.0,
                duration_s: 60.0,
            })
            .unwrap(),
            Trajectory::new(&TrajectoryConfig::Line {
                start_x_m: 1.0,
                start_y_m: -1.0,
                heading_rad: 0.3,
                speed_m_s: 0.4,
                duration_s: 20.0,
            })
            .unwrap(),
            Trajectory::new(&TrajectoryConfig::Spline {
                waypoints: vec![
                    Waypoint {
                        t_s: 0.0,
                        x_m: 0.0,
                        y_m: 0.0,
                    },
                    Waypoint {
                        t_s: 6.0,
                        x_m: 2.0,
                        y_m: 0.5,
                    },
                    Waypoint {
                        t_s: 12.0,
                        x_m: 3.0,
                        y_m: 2.5,
                    },
                    Waypoint {
                        t_s: 20.0,
                        x_m: 1.0,
                        y_m: 3.0,
                    },
                ],
            })
            .unwrap(),
        ]
    }

    #[test]
    fn derivatives_are_consistent() {
        for tr in all_shapes() {
            for k in 1..40 {
                let t = k as f64 * 0.47;
                let s = tr.sample(t);
                let d = num_diff(&tr, t);
                assert_relative_eq!(d.x_m, s.vx_m_s, epsilon = 1e-6);
                assert_relative_eq!(d.y_m, s.vy_m_s, epsilon = 1e-6);
                assert_relative_eq!(d.vx_m_s, s.ax_m_s2, epsilon = 1e-5);
                assert_relative_eq!(d.vy_m_s, s.ay_m_s2, epsilon = 1e-5);
                // (3.3): ω_d is the derivative of (3.2); (3.1) and its derivative.
                if s.v_m_s > 1e-3 {
                    assert_relative_eq!(d.theta_rad, s.omega_rad_s, epsilon = 1e-5);
                    assert_relative_eq!(d.v_m_s, s.v_dot_m_s2, epsilon = 1e-5);
                    assert_relative_eq!(d.omega_rad_s, s.omega_dot_rad_s2, epsilon = 1e-4);
                }
            }
        }
    }

    #[test]
    fn thesis_circle_values() {
        let tr = Trajectory::new(&TrajectoryConfig::default()).unwrap();
        let w0 = 2.0 * PI / 15.0;
        for k in 0..30 {
            let s = tr.sample(k as f64 * 0.5);
            assert_relative_eq!(s.v_m_s, w0, epsilon = 1e-12);
            assert_relative_eq!(s.omega_rad_s, w0, epsilon = 1e-12);
        }
        let s = tr.sample(7.5);
        assert_relative_eq!(s.x_m, 0.0, epsilon = 1e-12);
        assert_relative_eq!(s.y_m, 2.0, epsilon = 1e-12);
        assert_relative_eq!(s.theta_rad.abs(), PI, epsilon = 1e-12);
        assert!(tr.check_limits(&CommandLimits::RMP100).is_ok());
    }

    #[test]
    fn spline_interpolates_and_rests_at_ends() {
        let wps = vec![
            Waypoint {
                t_s: 1.0,
                x_m: 0.0,
                y_m: 0.0,
            },
            Waypoint {
                t_s: 4.0,
                x_m: 1.0,
                y_m: 1.0,
            },
            Waypoint {
                t_s: 9.0,
                x_m: 2.0,
                y_m: 0.0,
            },
        ];
        let tr = Trajectory::new(&TrajectoryConfig::Spline {
            waypoints: wps.clone(),
        })
        .unwrap();
        for w in &wps {
            let s = tr.sample(w.t_s);
            assert_relative_eq!(s.x_m, w.x_m, epsilon = 1e-12);
            assert_relative_eq!(s.y_m, w.y_m, epsilon = 1e-12);
        }
        let s0 = tr.sample(0.0);
        let s9 = tr.sample(20.0);
        assert_eq!((s0.v_m_s, s9.v_m_s), (0.0, 0.0));
        assert_eq!((s9.x_m, s9.y_m), (2.0, 0.0));
        // Heading at rest follows the motion there: going up-right at the start, down-right at the end.
        assert!(s0.theta_rad > 0.0 && s0.theta_rad < PI / 2.0);
        assert!(s9.theta_rad < 0.0 && s9.theta_rad > -PI / 2.0);
        // C²: second derivative continuous across the interior knot.
        let a = tr.sample(4.0 - 1e-9);
        let b = tr.sample(4.0 + 1e-9);
        assert_relative_eq!(a.ax_m_s2, b.ax_m_s2, epsilon = 1e-6);
        assert_relative_eq!(a.ay_m_s2, b.ay_m_s2, epsilon = 1e-6);
    }

    #[test]
    fn limits_are_enforced() {
        let fast = Trajectory::new(&TrajectoryConfig::Circle {
            radius_m: 1.0,
            angular_rate_rad_s: 3.0,
            start_x_m: 0.0,
            start_y_m: 0.0,
            duration_s: 10.0,
        })
        .unwrap();
        match fast.check_limits(&CommandLimits::RMP100) {
            Err(TrajectoryError::ExceedsLimit { quantity, .. }) => assert_eq!(quantity, "v_d"),
            other => panic!("{other:?}"),
        }
        let jumpy = Trajectory::new(&TrajectoryConfig::Spline {
            waypoints: vec![
                Waypoint {
                    t_s: 0.0,
                    x_m: 0.0,
                    y_m: 0.0,
                },
                Waypoint {
                    t_s: 1.0,
                    x_m: 2.0,
                    y_m: 0.0,
                },
            ],
        })
        .unwrap();
        assert!(jumpy.check_limits(&CommandLimits::RMP100).is_err());
        for tr in all_shapes() {
            assert!(tr.check_limits(&CommandLimits::RMP100).is_ok(), "{tr:?}");
        }
    }

    /// One period of a circle or a figure eight sees the same extremes as the whole run (to
    /// the 1 ms sampling), a line's are constant, and a run shorter than a period is checked
    /// over the run only.
    #[test]
    fn periodic_shapes_are_checked_over_one_period() {
        for (w, duration_s) in [
            (0.3, 100.0),
            (2.0 * PI / 15.0, 60.0),
            (1.7, 37.3),
            (0.5, 4.0),
        ] {
            let shapes = [
                TrajectoryConfig::Circle {
                    radius_m: 0.8,
                    angular_rate_rad_s: w,
                    start_x_m: 0.1,
                    start_y_m: -0.2,
                    duration_s,
                },
                TrajectoryConfig::FigureEight {
                    amplitude_m: 1.3,
                    period_s: 2.0 * PI / w,
                    duration_s,
                },
            ];
            for cfg in shapes {
                let tr = Trajectory::new(&cfg).unwrap();
                let span = tr.limit_check_span_s();
                assert!(
                    span <= duration_s && span <= 2.0 * PI / w + 1e-12,
                    "{cfg:?}"
                );
                let one = tr.worst_over(span);
                let all = tr.worst_over(duration_s);
                for (a, b) in one.iter().zip(all) {
                    assert_relative_eq!(a.0, b.0, max_relative = 1e-5, epsilon = 1e-12);
                }
            }
        }
        let line = Trajectory::new(&TrajectoryConfig::Line {
            start_x_m: 0.0,
            start_y_m: 0.0,
            heading_rad: 0.4,
            speed_m_s: 0.7,
            duration_s: 30.0,
        })
        .unwrap();
        assert_eq!(line.limit_check_span_s(), 0.0);
        assert_eq!(line.worst_over(0.0)[0].0, line.worst_over(30.0)[0].0);
    }

    #[test]
    fn bad_configs_name_the_field() {
        let err = Trajectory::new(&TrajectoryConfig::Spline {
            waypoints: vec![
                Waypoint {
                    t_s: 0.0,
                    x_m: 0.0,
                    y_m: 0.0,
                },
                Waypoint {
                    t_s: 0.0,
                    x_m: 1.0,
                    y_m: 0.0,
                },
            ],
        })
        .unwrap_err();
        assert!(err.to_string().contains("waypoints[1].t_s"), "{err}");
        let err = Trajectory::new(&TrajectoryConfig::Circle {
            radius_m: f64::NAN,
            angular_rate_rad_s: 1.0,
            start_x_m: 0.0,
            start_y_m: 0.0,
            duration_s: 1.0,
        })
        .unwrap_err();
        assert!(err.to_string().contains("radius_m"), "{err}");
    }

    #[test]
    fn toml_round_trip() {
        let text = r#"
kind = "spline"
waypoints = [ { t_s = 0.0, x_m = 0.0, y_m = 0.0 }, { t_s = 5.0, x_m = 1.0, y_m = 2.0 } ]
"#;
        let cfg: TrajectoryConfig = toml::from_str(text).unwrap();
        assert!(matches!(cfg, TrajectoryConfig::Spline { ref waypoints } if waypoints.len() == 2));
        let cfg: TrajectoryConfig = toml::from_str("kind = \"circle\"").unwrap();
        assert_eq!(cfg, TrajectoryConfig::default());
    }
}

#[cfg(test)]
mod excitation_tests {
    use super::*;
    use approx::assert_relative_eq;

    fn default_excitation() -> TrajectoryConfig {
        toml::from_str("kind = \"excitation\"").unwrap()
    }

    /// The closed-form derivatives agree with numerical ones of the sampled path, the path
    /// is the integral of the unicycle, and the reference starts and ends at rest.
    #[test]
    fn excitation_is_a_consistent_unicycle_reference() {
        let tr = Trajectory::new(&default_excitation()).unwrap();
        assert_eq!(tr.duration_s(), 90.0);
        let h = 1e-4;
        for k in 1..200 {
            let t = k as f64 * 0.447;
            let (a, s, b) = (tr.sample(t - h), tr.sample(t), tr.sample(t + h));
            let d = |f: fn(&ReferenceSample) -> f64| (f(&b) - f(&a)) / (2.0 * h);
            assert_relative_eq!(d(|r| r.x_m), s.vx_m_s, epsilon = 1e-5);
            assert_relative_eq!(d(|r| r.y_m), s.vy_m_s, epsilon = 1e-5);
            assert_relative_eq!(d(|r| r.vx_m_s), s.ax_m_s2, epsilon = 1e-5);
            assert_relative_eq!(d(|r| r.ay_m_s2), s.jy_m_s3, epsilon = 1e-4);
            assert_relative_eq!(d(|r| r.v_m_s), s.v_dot_m_s2, epsilon = 1e-5);
            assert_relative_eq!(d(|r| r.omega_rad_s), s.omega_dot_rad_s2, epsilon = 1e-5);
            let dth = crate::controller::wrap_angle(b.theta_rad - a.theta_rad) / (2.0 * h);
            assert_relative_eq!(dth, s.omega_rad_s, epsilon = 1e-4);
        }
        for t in [0.0, 90.0, 100.0] {
            let s = tr.sample(t);
            assert_eq!(
                (s.v_m_s, s.omega_rad_s, s.v_dot_m_s2),
                (0.0, 0.0, 0.0),
                "t = {t}"
            );
        }
        // It backs up as well as driving forward, and turns both ways.
        let vs: Vec<ReferenceSample> = (0..9000).map(|k| tr.sample(k as f64 * 0.01)).collect();
        assert!(vs.iter().any(|r| r.v_m_s < -0.1) && vs.iter().any(|r| r.v_m_s > 0.1));
        assert!(vs.iter().any(|r| r.omega_rad_s < -0.2) && vs.iter().any(|r| r.omega_rad_s > 0.2));
        assert!(
            vs.iter()
                .all(|r| r.v_m_s.abs() <= 0.3 + 1e-12 && r.omega_rad_s.abs() <= 0.6 + 1e-12)
        );
        assert!(tr.check_limits(&CommandLimits::RMP100).is_ok());
        let env = tr.check_pitch_envelope(&Parameters::rmp100());
        assert!(env.is_ok(), "{env:?}");
    }

    #[test]
    fn excitation_limits_and_envelope_are_enforced() {
        let fast: TrajectoryConfig = toml::from_str(
            "kind = \"excitation\"\nforward_amplitude_m_s = 2.0\nmax_frequency_hz = 3.0",
        )
        .unwrap();
        let tr = Trajectory::new(&fast).unwrap();
        // Too steep for the pitch envelope of a balancing RMP-100.
        let err = tr.check_pitch_envelope(&Parameters::rmp100()).unwrap_err();
        assert!(err.to_string().contains("quasi-static pitch"), "{err}");
        let reverse: TrajectoryConfig = toml::from_str(
            "kind = \"excitation\"\nforward_amplitude_m_s = 0.05\nforward_offset_m_s = -2.9",
        )
        .unwrap();
        // Backing up faster than the limit is caught too (|v_d|, not v_d).
        let err = Trajectory::new(&reverse)
            .unwrap()
            .check_limits(&CommandLimits::RMP100)
            .unwrap_err();
        assert!(
            matches!(
                err,
                TrajectoryError::ExceedsLimit {
                    quantity: "v_d",
                    ..
                }
            ),
            "{err}"
        );
        for (text, field) in [
            ("components = 0", "components"),
            ("max_frequency_hz = 0.01", "max_frequency_hz"),
            ("duration_s = 3.0", "duration_s"),
            ("max_pitch_rad = 1.0", "max_pitch_rad"),
            (
                "forward_amplitude_m_s = 0.0\nyaw_amplitude_rad_s = 0.0",
                "forward_amplitude_m_s",
            ),
            ("yaw_amplitude_rad_s = -1.0", "yaw_amplitude_rad_s"),
        ] {
            let cfg: TrajectoryConfig =
                toml::from_str(&format!("kind = \"excitation\"\n{text}")).unwrap();
            let err = Trajectory::new(&cfg).unwrap_err();
            assert!(err.to_string().contains(field), "{text}: {err}");
        }
    }
}
