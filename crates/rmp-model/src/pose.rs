//! Planar pose of the robot and the pose kinematic model (4.2).
//!
//! Conventions: world frame x forward at start, y to the left, z up; `theta_rad` is the heading,
//! counter-clockwise positive (a positive yaw rate turns left). Headings are kept continuous
//! (not wrapped) so that integrated angles never jump; use [`Pose::heading_wrapped_rad`] for
//! `(-π, π]`.

use crate::math;
use serde::{Deserialize, Serialize};

/// Position of the axle midpoint and heading in the world (floor) frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// World x of the axle midpoint, m.
    pub x_m: f64,
    /// World y of the axle midpoint, m.
    pub y_m: f64,
    /// Heading, rad, counter-clockwise from world x (continuous, not wrapped).
    pub theta_rad: f64,
}

/// Time derivative of a [`Pose`], the left side of (4.2).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseRate {
    /// dx/dt, m/s.
    pub x_m_s: f64,
    /// dy/dt, m/s.
    pub y_m_s: f64,
    /// dθ/dt, rad/s.
    pub theta_rad_s: f64,
}

impl Pose {
    /// The world origin, heading along world x.
    pub const ORIGIN: Pose = Pose {
        x_m: 0.0,
        y_m: 0.0,
        theta_rad: 0.0,
    };

    /// A pose from its coordinates.
    pub const fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Pose {
            x_m,
            y_m,
            theta_rad,
        }
    }

    /// The pose kinematic model (4.2) of a unicycle: `[ẋ, ẏ, θ̇] = [v cos θ, v sin θ, ω]` for
    /// forward speed `v_m_s` and yaw rate `omega_rad_s`.
    #[inline]
    pub fn rate(&self, v_m_s: f64, omega_rad_s: f64) -> PoseRate {
        let (s, c) = math::sin_cos(self.theta_rad);
        PoseRate {
            x_m_s: v_m_s * c,
            y_m_s: v_m_s * s,
            theta_rad_s: omega_rad_s,
        }
    }

    /// Moves the pose along a circular arc of length `ds_m` (along the path of the axle midpoint)
    /// over which the heading changes by `dtheta_rad`: the exact solution of (4.2) for constant
    /// curvature, straight lines and turns on the spot included.
    #[inline]
    pub fn advanced_along_arc(&self, ds_m: f64, dtheta_rad: f64) -> Pose {
        let half = 0.5 * dtheta_rad;
        let chord = ds_m * math::sinc(half);
        let (s, c) = math::sin_cos(self.theta_rad + half);
        Pose {
            x_m: self.x_m + chord * c,
            y_m: self.y_m + chord * s,
            theta_rad: self.theta_rad + dtheta_rad,
        }
    }

    /// Heading wrapped to `(-π, π]`, rad.
    pub fn heading_wrapped_rad(&self) -> f64 {
        math::wrap_angle(self.theta_rad)
    }

    /// This pose expressed in the frame of `reference` (x forward, y left of `reference`);
    /// the heading difference is wrapped to `(-π, π]`. Tracking errors in the robot frame are
    /// `target.relative_to(&robot)`.
    pub fn relative_to(&self, reference: &Pose) -> Pose {
        let dx = self.x_m - reference.x_m;
        let dy = self.y_m - reference.y_m;
        let (s, c) = math::sin_cos(reference.theta_rad);
        Pose {
            x_m: c * dx + s * dy,
            y_m: -s * dx + c * dy,
            theta_rad: math::wrap_angle(self.theta_rad - reference.theta_rad),
        }
    }

    /// Distance between the positions of two poses, m.
    pub fn distance_m(&self, other: &Pose) -> f64 {
        let dx = self.x_m - other.x_m;
        let dy = self.y_m - other.y_m;
        math::sqrt(dx * dx + dy * dy)
    }

    /// Bearing of `other`'s position seen from this pose's position, world frame, rad.
    pub fn bearing_to_rad(&self, other: &Pose) -> f64 {
        math::atan2(other.y_m - self.y_m, other.x_m - self.x_m)
    }
}
