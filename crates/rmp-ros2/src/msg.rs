//! The ROS 2 message types the bridge uses, as plain structs named by their ROS type and
//! grouped by package, with the fields of the ROS 2 Jazzy `.msg`/`.srv` definitions in their
//! order and with their types (`float64` → `f64`, `float32` → `f32`, `uint8`/`byte` → `u8`,
//! `int32` → `i32`, `uint32` → `u32`, `string` → `String`, `T[]` → `Vec<T>`, `T[N]` →
//! `[T; N]`). Serde's derive in field order is exactly the CDR layout (XCDR1, what rmw
//! writes): the same structs go through RustDDS's CDR serializer onto the wire
//! ([`super::cdr`]).
//!
//! Jazzy and Humble: none of these types differs between the two distributions (the same
//! fields, order and types in both). The `[ros2] distro` switch exists for what does differ
//! outside the messages (see [`super::Distro`]).

use serde::{Deserialize, Serialize};

/// Serde for `float64[36]` (serde derives arrays only up to 32): a CDR fixed array is its
/// elements without a length, i.e. a tuple.
mod array36 {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(a: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for x in a {
            t.serialize_element(x)?;
        }
        t.end()
    }

    struct V;

    impl<'de> Visitor<'de> for V {
        type Value = [f64; 36];

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("36 float64 values")
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 36], A::Error> {
            let mut a = [0.0; 36];
            for (i, slot) in a.iter_mut().enumerate() {
                *slot = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
            }
            Ok(a)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        d.deserialize_tuple(36, V)
    }
}

/// `builtin_interfaces`.
pub mod builtin_interfaces {
    use super::*;

    /// `builtin_interfaces/msg/Time`.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
    pub struct Time {
        /// `int32 sec`.
        pub sec: i32,
        /// `uint32 nanosec` (0..1e9).
        pub nanosec: u32,
    }

    impl Time {
        /// The time `ns` nanoseconds after the epoch of its clock (seconds saturate at
        /// `i32::MAX`).
        pub fn from_ns(ns: u64) -> Self {
            Self {
                sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
                nanosec: (ns % 1_000_000_000) as u32,
            }
        }
    }
}

/// `std_msgs`.
pub mod std_msgs {
    use super::*;

    /// `std_msgs/msg/Header`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct Header {
        /// `builtin_interfaces/Time stamp`.
        pub stamp: builtin_interfaces::Time,
        /// `string frame_id`.
        pub frame_id: String,
    }

    /// `std_msgs/msg/String` (named `StringMsg` here so as not to shadow Rust's `String`).
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct StringMsg {
        /// `string data`.
        pub data: String,
    }
}

/// `geometry_msgs`.
pub mod geometry_msgs {
    use super::*;

    /// `geometry_msgs/msg/Vector3`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Vector3 {
        /// `float64 x`.
        pub x: f64,
        /// `float64 y`.
        pub y: f64,
        /// `float64 z`.
        pub z: f64,
    }

    /// `geometry_msgs/msg/Point`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Point {
        /// `float64 x`.
        pub x: f64,
        /// `float64 y`.
        pub y: f64,
        /// `float64 z`.
        pub z: f64,
    }

    /// `geometry_msgs/msg/Quaternion` (ROS's default is the identity, w = 1).
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Quaternion {
        /// `float64 x`.
        pub x: f64,
        /// `float64 y`.
        pub y: f64,
        /// `float64 z`.
        pub z: f64,
        /// `float64 w`.
        pub w: f64,
    }

    impl Default for Quaternion {
        fn default() -> Self {
            Self {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }
        }
    }

    /// `geometry_msgs/msg/Pose`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Pose {
        /// `Point position`.
        pub position: Point,
        /// `Quaternion orientation`.
        pub orientation: Quaternion,
    }

    /// `geometry_msgs/msg/PoseWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct PoseWithCovariance {
        /// `Pose pose`.
        pub pose: Pose,
        /// `float64[36] covariance`: row-major 6×6 over (x, y, z, rotation about x, y, z).
        #[serde(with = "array36")]
        pub covariance: [f64; 36],
    }

    impl Default for PoseWithCovariance {
        fn default() -> Self {
            Self {
                pose: Pose::default(),
                covariance: [0.0; 36],
            }
        }
    }

    /// `geometry_msgs/msg/Twist`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Twist {
        /// `Vector3 linear`.
        pub linear: Vector3,
        /// `Vector3 angular`.
        pub angular: Vector3,
    }

    /// `geometry_msgs/msg/TwistWithCovariance`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct TwistWithCovariance {
        /// `Twist twist`.
        pub twist: Twist,
        /// `float64[36] covariance`: row-major 6×6 over (vx, vy, vz, ωx, ωy, ωz).
        #[serde(with = "array36")]
        pub covariance: [f64; 36],
    }

    impl Default for TwistWithCovariance {
        fn default() -> Self {
            Self {
                twist: Twist::default(),
                covariance: [0.0; 36],
            }
        }
    }

    /// `geometry_msgs/msg/TwistStamped` (`[ros2] cmd_vel_stamped`: ros2_control's
    /// diff_drive_controller takes only this since Jazzy).
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct TwistStamped {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `Twist twist`.
        pub twist: Twist,
    }

    /// `geometry_msgs/msg/PoseStamped`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct PoseStamped {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `Pose pose`.
        pub pose: Pose,
    }

    /// `geometry_msgs/msg/Transform`.
    #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
    pub struct Transform {
        /// `Vector3 translation`.
        pub translation: Vector3,
        /// `Quaternion rotation`.
        pub rotation: Quaternion,
    }

    /// `geometry_msgs/msg/TransformStamped`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct TransformStamped {
        /// `std_msgs/Header header` (the parent frame).
        pub header: std_msgs::Header,
        /// `string child_frame_id`.
        pub child_frame_id: String,
        /// `Transform transform`.
        pub transform: Transform,
    }
}

/// `nav_msgs`.
pub mod nav_msgs {
    use super::*;

    /// `nav_msgs/msg/Odometry`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct Odometry {
        /// `std_msgs/Header header` (frame of the pose: the odometry frame).
        pub header: std_msgs::Header,
        /// `string child_frame_id` (frame of the twist: the robot's base).
        pub child_frame_id: String,
        /// `geometry_msgs/PoseWithCovariance pose`.
        pub pose: geometry_msgs::PoseWithCovariance,
        /// `geometry_msgs/TwistWithCovariance twist`.
        pub twist: geometry_msgs::TwistWithCovariance,
    }
}

/// `tf2_msgs`.
pub mod tf2_msgs {
    use super::*;

    /// `tf2_msgs/msg/TFMessage`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct TFMessage {
        /// `geometry_msgs/TransformStamped[] transforms`.
        pub transforms: Vec<geometry_msgs::TransformStamped>,
    }
}

/// `sensor_msgs`.
pub mod sensor_msgs {
    use super::*;

    /// `sensor_msgs/msg/JointState`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct JointState {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `string[] name`.
        pub name: Vec<String>,
        /// `float64[] position`, rad.
        pub position: Vec<f64>,
        /// `float64[] velocity`, rad/s.
        pub velocity: Vec<f64>,
        /// `float64[] effort`, N·m.
        pub effort: Vec<f64>,
    }

    /// `sensor_msgs/msg/Imu`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct Imu {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `geometry_msgs/Quaternion orientation`.
        pub orientation: geometry_msgs::Quaternion,
        /// `float64[9] orientation_covariance` (row-major about x, y, z).
        pub orientation_covariance: [f64; 9],
        /// `geometry_msgs/Vector3 angular_velocity`, rad/s.
        pub angular_velocity: geometry_msgs::Vector3,
        /// `float64[9] angular_velocity_covariance`.
        pub angular_velocity_covariance: [f64; 9],
        /// `geometry_msgs/Vector3 linear_acceleration`, m/s².
        pub linear_acceleration: geometry_msgs::Vector3,
        /// `float64[9] linear_acceleration_covariance`.
        pub linear_acceleration_covariance: [f64; 9],
    }

    /// `sensor_msgs/msg/BatteryState` (its constants are the `POWER_SUPPLY_*` consts here).
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct BatteryState {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `float32 voltage`, V.
        pub voltage: f32,
        /// `float32 temperature`, °C (NaN: not measured).
        pub temperature: f32,
        /// `float32 current`, A (NaN: not measured).
        pub current: f32,
        /// `float32 charge`, Ah (NaN: not measured).
        pub charge: f32,
        /// `float32 capacity`, Ah (NaN: not measured).
        pub capacity: f32,
        /// `float32 design_capacity`, Ah (NaN: not measured).
        pub design_capacity: f32,
        /// `float32 percentage`, 0..1 (NaN: not measured).
        pub percentage: f32,
        /// `uint8 power_supply_status`.
        pub power_supply_status: u8,
        /// `uint8 power_supply_health`.
        pub power_supply_health: u8,
        /// `uint8 power_supply_technology`.
        pub power_supply_technology: u8,
        /// `bool present`.
        pub present: bool,
        /// `float32[] cell_voltage`.
        pub cell_voltage: Vec<f32>,
        /// `float32[] cell_temperature`.
        pub cell_temperature: Vec<f32>,
        /// `string location`.
        pub location: String,
        /// `string serial_number`.
        pub serial_number: String,
    }

    impl BatteryState {
        /// `POWER_SUPPLY_STATUS_UNKNOWN`.
        pub const POWER_SUPPLY_STATUS_UNKNOWN: u8 = 0;
        /// `POWER_SUPPLY_STATUS_DISCHARGING`.
        pub const POWER_SUPPLY_STATUS_DISCHARGING: u8 = 2;
        /// `POWER_SUPPLY_HEALTH_UNKNOWN`.
        pub const POWER_SUPPLY_HEALTH_UNKNOWN: u8 = 0;
        /// `POWER_SUPPLY_HEALTH_GOOD`.
        pub const POWER_SUPPLY_HEALTH_GOOD: u8 = 1;
        /// `POWER_SUPPLY_HEALTH_DEAD`.
        pub const POWER_SUPPLY_HEALTH_DEAD: u8 = 3;
        /// `POWER_SUPPLY_HEALTH_UNSPEC_FAILURE`.
        pub const POWER_SUPPLY_HEALTH_UNSPEC_FAILURE: u8 = 5;
        /// `POWER_SUPPLY_TECHNOLOGY_UNKNOWN`.
        pub const POWER_SUPPLY_TECHNOLOGY_UNKNOWN: u8 = 0;
    }
}

/// `diagnostic_msgs`.
pub mod diagnostic_msgs {
    use super::*;

    /// `diagnostic_msgs/msg/KeyValue`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct KeyValue {
        /// `string key`.
        pub key: String,
        /// `string value`.
        pub value: String,
    }

    /// `diagnostic_msgs/msg/DiagnosticStatus`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct DiagnosticStatus {
        /// `byte level` (`OK`, `WARN`, `ERROR`, `STALE`).
        pub level: u8,
        /// `string name`.
        pub name: String,
        /// `string message`.
        pub message: String,
        /// `string hardware_id`.
        pub hardware_id: String,
        /// `KeyValue[] values`.
        pub values: Vec<KeyValue>,
    }

    impl DiagnosticStatus {
        /// `OK`.
        pub const OK: u8 = 0;
        /// `WARN`.
        pub const WARN: u8 = 1;
        /// `ERROR`.
        pub const ERROR: u8 = 2;
        /// `STALE`.
        pub const STALE: u8 = 3;
    }

    /// `diagnostic_msgs/msg/DiagnosticArray`.
    #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
    pub struct DiagnosticArray {
        /// `std_msgs/Header header`.
        pub header: std_msgs::Header,
        /// `DiagnosticStatus[] status`.
        pub status: Vec<DiagnosticStatus>,
    }
}

/// `std_srvs`.
pub mod std_srvs {
    use super::*;

    /// `std_srvs/srv/Trigger` request. The `.srv` request is empty; rosidl gives every empty
    /// structure one `uint8 structure_needs_at_least_one_member` (IDL has no empty structs),
    /// so the request is one byte on the wire.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
    pub struct TriggerRequest {
        /// rosidl's placeholder member (always 0).
        pub structure_needs_at_least_one_member: u8,
    }

    /// `std_srvs/srv/Trigger` response.
    #[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
    pub struct TriggerResponse {
        /// `bool success`.
        pub success: bool,
        /// `string message`.
        pub message: String,
    }
}

macro_rules! ros_message {
    ($($t:ty),* $(,)?) => { $(impl ros2_client::Message for $t {})* };
}

ros_message!(
    builtin_interfaces::Time,
    std_msgs::Header,
    geometry_msgs::Vector3,
    geometry_msgs::Point,
    geometry_msgs::Quaternion,
    geometry_msgs::Pose,
    geometry_msgs::PoseWithCovariance,
    geometry_msgs::Twist,
    geometry_msgs::TwistWithCovariance,
    geometry_msgs::TwistStamped,
    geometry_msgs::PoseStamped,
    geometry_msgs::Transform,
    geometry_msgs::TransformStamped,
    nav_msgs::Odometry,
    tf2_msgs::TFMessage,
    sensor_msgs::JointState,
    sensor_msgs::Imu,
    sensor_msgs::BatteryState,
    diagnostic_msgs::KeyValue,
    diagnostic_msgs::DiagnosticStatus,
    diagnostic_msgs::DiagnosticArray,
    std_srvs::TriggerRequest,
    std_srvs::TriggerResponse,
);
