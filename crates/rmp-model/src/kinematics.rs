//! Differential-drive kinematics: the configuration kinematic model (4.3) in both directions.
//!
//! Conventions: the left wheel sits at `+L` on the body's lateral axis (left of the heading),
//! the right wheel at `−L`; wheel angles grow when the wheel rolls forward. Then (4.3) rows 4–5
//! read `φ̇_l = (v − L ω)/r`, `φ̇_r = (v + L ω)/r`, and a positive yaw rate (turn left) spins the
//! right wheel faster. `DiffDrive` only knows `r` and `L`, so it serves any two-wheeled robot.

use crate::params::{ParameterError, Parameters};
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// Forward speed and yaw rate of the axle midpoint: `u = [v_c, ω_c]` of (4.1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Forward speed, m/s.
    pub v_m_s: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub omega_rad_s: f64,
}

/// Angular rates of the two wheels about the axle (absolute, i.e. relative to the floor), rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelRates {
    /// `φ̇_l`, rad/s.
    pub left_rad_s: f64,
    /// `φ̇_r`, rad/s.
    pub right_rad_s: f64,
}

/// Ground speeds of the two wheel contact points along the heading (`r φ̇`), m/s. This is what
/// the RMP reports as "wheel velocity".
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelSpeeds {
    /// Left wheel, m/s.
    pub left_m_s: f64,
    /// Right wheel, m/s.
    pub right_m_s: f64,
}

/// Every rate of the configuration kinematic model (4.3): `[ẋ, ẏ, θ̇, φ̇_l, φ̇_r, α̇]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ConfigurationRates {
    /// World dx/dt of the axle midpoint, m/s.
    pub x_m_s: f64,
    /// World dy/dt of the axle midpoint, m/s.
    pub y_m_s: f64,
    /// Yaw rate, rad/s.
    pub theta_rad_s: f64,
    /// Left wheel rate `φ̇_l`, rad/s.
    pub left_wheel_rad_s: f64,
    /// Right wheel rate `φ̇_r`, rad/s.
    pub right_wheel_rad_s: f64,
    /// Pitch rate `α̇`, rad/s.
    pub pitch_rad_s: f64,
}

/// Geometry of a differential drive: wheel radius `r` and half track `L`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiffDrive {
    wheel_radius_m: f64,
    half_track_m: f64,
}

impl DiffDrive {
    /// A drive with wheel radius `r` and half track `L` (both finite and > 0).
    pub fn new(wheel_radius_m: f64, half_track_m: f64) -> Result<Self, ParameterError> {
        if !(wheel_radius_m.is_finite() && wheel_radius_m > 0.0) {
            return Err(ParameterError::Invalid {
                field: "wheel_radius_m",
                value: wheel_radius_m,
                reason: "must be finite and > 0",
            });
        }
        if !(half_track_m.is_finite() && half_track_m > 0.0) {
            return Err(ParameterError::Invalid {
                field: "half_track_m",
                value: half_track_m,
                reason: "must be finite and > 0",
            });
        }
        Ok(DiffDrive {
            wheel_radius_m,
            half_track_m,
        })
    }

    /// The drive of a validated parameter set.
    pub fn from_parameters(p: &Parameters) -> Result<Self, ParameterError> {
        p.validate()?;
        Self::new(p.wheel_radius_m, p.half_track_m)
    }

    /// The RMP-100: `r = 0.2 m`, `L = 0.234 m` (table 4.2).
    pub const fn rmp100() -> Self {
        DiffDrive {
            wheel_radius_m: 0.2,
            half_track_m: 0.234,
        }
    }

    /// Wheel radius `r`, m.
    pub fn wheel_radius_m(&self) -> f64 {
        self.wheel_radius_m
    }

    /// Half track `L`, m.
    pub fn half_track_m(&self) -> f64 {
        self.half_track_m
    }

    /// (4.3) rows 4–5: wheel rates for a twist.
    #[inline]
    pub fn wheel_rates(&self, t: Twist) -> WheelRates {
        let s = self.wheel_speeds(t);
        WheelRates {
            left_rad_s: s.left_m_s / self.wheel_radius_m,
            right_rad_s: s.right_m_s / self.wheel_radius_m,
        }
    }

    /// Inverse of (4.3) rows 4–5: `v = r(φ̇_l + φ̇_r)/2`, `ω = r(φ̇_r − φ̇_l)/(2L)`.
    #[inline]
    pub fn twist_from_rates(&self, w: WheelRates) -> Twist {
        self.twist_from_speeds(WheelSpeeds {
            left_m_s: w.left_rad_s * self.wheel_radius_m,
            right_m_s: w.right_rad_s * self.wheel_radius_m,
        })
    }

    /// Contact-point ground speeds for a twist: `v ∓ L ω`.
    #[inline]
    pub fn wheel_speeds(&self, t: Twist) -> WheelSpeeds {
        WheelSpeeds {
            left_m_s: t.v_m_s - self.half_track_m * t.omega_rad_s,
            right_m_s: t.v_m_s + self.half_track_m * t.omega_rad_s,
        }
    }

    /// Twist from contact-point ground speeds: `v = (s_l + s_r)/2`, `ω = (s_r − s_l)/(2L)`.
    #[inline]
    pub fn twist_from_speeds(&self, s: WheelSpeeds) -> Twist {
        Twist {
            v_m_s: 0.5 * (s.left_m_s + s.right_m_s),
            omega_rad_s: (s.right_m_s - s.left_m_s) / (2.0 * self.half_track_m),
        }
    }

    /// The full configuration kinematic model (4.3) at heading `pose.theta_rad`.
    pub fn configuration_rates(
        &self,
        pose: &Pose,
        t: Twist,
        pitch_rate_rad_s: f64,
    ) -> ConfigurationRates {
        let pr = pose.rate(t.v_m_s, t.omega_rad_s);
        let w = self.wheel_rates(t);
        ConfigurationRates {
            x_m_s: pr.x_m_s,
            y_m_s: pr.y_m_s,
            theta_rad_s: pr.theta_rad_s,
            left_wheel_rad_s: w.left_rad_s,
            right_wheel_rad_s: w.right_rad_s,
            pitch_rad_s: pitch_rate_rad_s,
        }
    }

    /// Path length of the axle midpoint and heading change `(ds_m, dtheta_rad)` for the distances
    /// rolled by the two contact points (the integral of the inverse of (4.3)).
    #[inline]
    pub fn arc(&self, left_m: f64, right_m: f64) -> (f64, f64) {
        (
            0.5 * (left_m + right_m),
            (right_m - left_m) / (2.0 * self.half_track_m),
        )
    }
}
