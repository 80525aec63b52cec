//! What a controller sees each cycle and what it answers.

use rmp_model::Pose;

/// One cycle's estimate of the robot's state, in SI units, as assembled by the executor from
/// a coherent RMP status set (odometry pose, pitch from the balance sensors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Time of the status set this observation comes from (monotonic, seconds).
    pub time_s: f64,
    /// Planar pose from odometry (x, y in metres, heading in radians, world frame).
    pub pose: Pose,
    /// Fore/aft velocity of the wheel axle midpoint, positive forward (m/s).
    pub forward_velocity_m_s: f64,
    /// Yaw rate, positive counter-clockwise seen from above (rad/s).
    pub yaw_rate_rad_s: f64,
    /// Pitch of the body; the sign follows rmp-model's `alpha` (rad).
    pub pitch_rad: f64,
    /// Pitch rate (rad/s).
    pub pitch_rate_rad_s: f64,
    /// Left wheel ground speed (m/s).
    pub left_wheel_velocity_m_s: f64,
    /// Right wheel ground speed (m/s).
    pub right_wheel_velocity_m_s: f64,
    /// Integrated fore/aft displacement since the run started (the thesis' x_r) (m).
    pub forward_displacement_m: f64,
}

impl Observation {
    /// An observation of a robot at rest at `pose` at time `time_s`.
    pub fn at_rest(time_s: f64, pose: Pose) -> Self {
        Self {
            time_s,
            pose,
            forward_velocity_m_s: 0.0,
            yaw_rate_rad_s: 0.0,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            left_wheel_velocity_m_s: 0.0,
            right_wheel_velocity_m_s: 0.0,
            forward_displacement_m: 0.0,
        }
    }

    /// The name of the first non-finite field, if any (controllers reject such observations).
    pub fn first_non_finite_field(&self) -> Option<&'static str> {
        let fields: [(&'static str, f64); 11] = [
            ("time_s", self.time_s),
            ("pose.x_m", self.pose.x_m),
            ("pose.y_m", self.pose.y_m),
            ("pose.theta_rad", self.pose.theta_rad),
            ("forward_velocity_m_s", self.forward_velocity_m_s),
            ("yaw_rate_rad_s", self.yaw_rate_rad_s),
            ("pitch_rad", self.pitch_rad),
            ("pitch_rate_rad_s", self.pitch_rate_rad_s),
            ("left_wheel_velocity_m_s", self.left_wheel_velocity_m_s),
            ("right_wheel_velocity_m_s", self.right_wheel_velocity_m_s),
            ("forward_displacement_m", self.forward_displacement_m),
        ];
        fields
            .iter()
            .find(|(_, v)| !v.is_finite())
            .map(|(name, _)| *name)
    }
}

/// The command the RMP accepts (message 0x413 in SI): fore/aft velocity and yaw rate, (4.1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VelocityCommand {
    /// Commanded fore/aft velocity v_c (m/s).
    pub v_m_s: f64,
    /// Commanded yaw rate ω_c (rad/s).
    pub omega_rad_s: f64,
}

impl VelocityCommand {
    /// Zero velocity and zero yaw rate.
    pub const ZERO: Self = Self {
        v_m_s: 0.0,
        omega_rad_s: 0.0,
    };

    /// A command from its two components.
    pub const fn new(v_m_s: f64, omega_rad_s: f64) -> Self {
        Self { v_m_s, omega_rad_s }
    }
}
