//! The ROS 2 bridge: `rmp run --ros2` is a ROS 2 node that stock ROS 2 nodes (nav2,
//! teleop_twist_keyboard, rviz2) talk to, through a pure-Rust DDS participant (ros2-client on
//! RustDDS) — no ROS installation needed.
//!
//! ```text
//! rmp run --sim --realtime --ros2 [--config F]     (env ROS_DOMAIN_ID; --ros2 implies --realtime)
//! rmp run --bus can0 --controller external --ros2
//! ```
//!
//! # Contract (what the interop tests build on)
//!
//! - Messages: [`msg`], plain structs named by their ROS type in sub-modules by package
//!   (`msg::nav_msgs::Odometry`, …), fields as the ROS 2 Jazzy definitions (Humble's are the
//!   same). [`cdr::to_bytes`] / [`cdr::from_bytes`]: the payload as it is on the wire,
//!   `00 01 00 00` then little-endian CDR, through RustDDS's own serializer.
//! - Names: every topic and service is relative to `[ros2] namespace` (default "/"); services
//!   are the node's private names (`~/stop` = `/<ns>/<node>/stop`, i.e. `/rmp/stop`).
//!   [`dds_topic`], [`dds_request_topic`], [`dds_reply_topic`] give the DDS topic names
//!   (`rt/odom`, `rt/robot1/odom`, `rq/rmp/stopRequest`, `rr/rmp/stopReply`);
//!   [`dds_type_name`] the DDS type names (`nav_msgs::msg::dds_::Odometry_`); [`TOPICS`] and
//!   [`SERVICES`] list them all with their QoS.
//! - QoS ([`Qos`]): commands (`cmd_vel`, `goal_pose`) reliable, volatile, keep last 10 (the
//!   subscriber takes reliable writers only, as rclcpp's default); sensor data (`odom`,
//!   `joint_states`, `imu`, `battery/powerbase`, `battery/ui`) best effort, volatile, keep last
//!   5 (rclcpp's `SensorDataQoS`: a reliable reader does not match it — subscribe with
//!   best effort); `tf` reliable, volatile, keep last 100 (tf2's broadcaster QoS);
//!   `diagnostics` reliable, volatile, keep last 10; services reliable, volatile, keep last 10;
//!   `robot_description` reliable, **transient local**, keep last 1 (robot_state_publisher's).
//! - `/odom` at every status set (100 Hz): frame `odom_frame` ("odom"), child `base_frame`
//!   ("base_link"), planar; covariances: the table in [`convert`]. `/tf`: odom → base_link at
//!   the same rate, in the same message as base_link → `left_wheel` | `right_wheel` (the wheel
//!   joints at their latest `/joint_states` angles, as robot_state_publisher computes them
//!   from the URDF). `/joint_states` (100 Hz): names `left_wheel_joint`, `right_wheel_joint`
//!   ([`convert::JOINT_NAMES`]), position rad, velocity rad/s, effort N·m. `/imu` (100 Hz,
//!   frame `base_frame`): orientation from roll and pitch (yaw 0, variance 1e6), angular
//!   velocity from the roll, pitch and yaw rates, no linear acceleration
//!   (`linear_acceleration_covariance[0] = -1`). `/battery/powerbase`, `/battery/ui` once a
//!   second. `/diagnostics` every `diagnostics_period_s` (1 s) and at once on a change of the
//!   supervisor state or the status words: statuses `<node>: supervisor`, `<node>: status
//!   bits`, `<node>: timing`, `<node>: bus` ([`convert::diagnostics`]).
//! - `/robot_description` (std_msgs/String): the URDF of [`BridgeInfo::robot_description`]
//!   (`rmp urdf`), published once at start; its links and joints are the frames above.
//! - `/cmd_vel` (linear.x m/s, angular.z rad/s, negated by the invert flags; a
//!   `geometry_msgs/TwistStamped` with `[ros2] cmd_vel_stamped`, refused as `stale` when its
//!   header stamp is older than the command timeout by the node's wall clock, a zero stamp
//!   taken as "now" as diff_drive_controller does) and
//!   `/goal_pose` (frame `odom_frame` or empty) go into the command inbox as origin `ros2`
//!   ([`rmp_runtime::inbox::Origin::Ros2`]); only `--controller external` follows them, through the
//!   SafetyFilter and the supervisor, held `motor_timeout_s` then ramped to zero.
//!   `~/stop`: the controlled stop (as the first Ctrl-C); `~/rearm`: re-arm after a safe stop
//!   (SIGUSR1's rules); `~/reset_odometry`: the pose restarts at the initial pose (inbox
//!   `Command::ResetOdometry`, logged `odometry-reset`). `~/stop` and `~/rearm` answer
//!   `success = true` once the request is queued; `~/reset_odometry` answers with the loop's
//!   verdict (`success = false` with its reason when the loop refuses the reset: a goal being
//!   driven to, or another source holding command authority; or when no verdict came within
//!   0.5 s).
//! - Parameters ([`params`]): `ros2 param list|get|set|describe /rmp` over the six
//!   rcl_interfaces services (`~/list_parameters`, …, same QoS and mapping as `~/stop`);
//!   `/parameter_events` on each accepted set. Settable: `limits.max_v_m_s` and
//!   `limits.max_omega_rad_s` (lowered, up to the configured value), `ros2.motor_timeout_s`,
//!   the invert flags (at rest only); the rest read-only. Sets share the services' rate
//!   limit.
//! - Service request ids: `[ros2] service_mapping = "enhanced"` (Fast DDS, the default) or
//!   `"cyclone"` (rmw_cyclonedds_cpp: the 16-byte header before the request).

#![warn(missing_docs)]

pub mod cdr;
pub mod convert;
pub mod msg;
mod node;
pub mod params;
mod settings;
mod sink;

pub use node::{BridgeInfo, BridgeStats, Ros2Bridge, Ros2Error};
pub use params::ParamInfo;
pub use settings::{Distro, Ros2Settings, ServiceMapping};
pub use sink::Ros2Sink;

/// A topic's QoS as the bridge uses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Commands: reliable, volatile, keep last 10.
    Command,
    /// Sensor data: best effort, volatile, keep last 5.
    SensorData,
    /// `/tf`: reliable, volatile, keep last 100.
    Tf,
    /// `/diagnostics` and services: reliable, volatile, keep last 10.
    Reliable,
    /// `/robot_description`: reliable, transient local, keep last 1 (robot_state_publisher's
    /// QoS: a subscriber that joins later still gets the one sample).
    Latched,
}

impl Qos {
    /// (reliable, keep-last depth).
    pub fn reliable_depth(self) -> (bool, u32) {
        match self {
            Qos::Command | Qos::Reliable => (true, 10),
            Qos::SensorData => (false, 5),
            Qos::Tf => (true, 100),
            Qos::Latched => (true, 1),
        }
    }

    /// Transient local durability (the writer keeps its last sample for late joiners);
    /// every other topic is volatile.
    pub fn transient_local(self) -> bool {
        self == Qos::Latched
    }
}

/// Which way a topic goes, seen from the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// The bridge subscribes.
    Subscribe,
    /// The bridge publishes.
    Publish,
}

/// One topic: its name relative to the namespace, ROS package and type, direction and QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicSpec {
    /// Relative ROS name (`odom`, `battery/ui`).
    pub name: &'static str,
    /// ROS package of the type.
    pub package: &'static str,
    /// ROS type name.
    pub type_name: &'static str,
    /// Subscribe or publish.
    pub direction: Direction,
    /// QoS.
    pub qos: Qos,
}

const fn topic(
    name: &'static str,
    package: &'static str,
    type_name: &'static str,
    direction: Direction,
    qos: Qos,
) -> TopicSpec {
    TopicSpec {
        name,
        package,
        type_name,
        direction,
        qos,
    }
}

/// `cmd_vel`: geometry_msgs/Twist in.
pub const CMD_VEL: TopicSpec = topic(
    "cmd_vel",
    "geometry_msgs",
    "Twist",
    Direction::Subscribe,
    Qos::Command,
);
/// `cmd_vel` as geometry_msgs/TwistStamped in (`[ros2] cmd_vel_stamped = true`; the bridge
/// subscribes one of the two, never both: one topic has one type in ROS 2).
pub const CMD_VEL_STAMPED: TopicSpec = topic(
    "cmd_vel",
    "geometry_msgs",
    "TwistStamped",
    Direction::Subscribe,
    Qos::Command,
);
/// `goal_pose`: geometry_msgs/PoseStamped in.
pub const GOAL_POSE: TopicSpec = topic(
    "goal_pose",
    "geometry_msgs",
    "PoseStamped",
    Direction::Subscribe,
    Qos::Command,
);
/// `odom`: nav_msgs/Odometry out.
pub const ODOM: TopicSpec = topic(
    "odom",
    "nav_msgs",
    "Odometry",
    Direction::Publish,
    Qos::SensorData,
);
/// `tf`: tf2_msgs/TFMessage out (when `broadcast_tf`).
pub const TF: TopicSpec = topic("tf", "tf2_msgs", "TFMessage", Direction::Publish, Qos::Tf);
/// `joint_states`: sensor_msgs/JointState out.
pub const JOINT_STATES: TopicSpec = topic(
    "joint_states",
    "sensor_msgs",
    "JointState",
    Direction::Publish,
    Qos::SensorData,
);
/// `imu`: sensor_msgs/Imu out.
pub const IMU: TopicSpec = topic(
    "imu",
    "sensor_msgs",
    "Imu",
    Direction::Publish,
    Qos::SensorData,
);
/// `battery/powerbase`: sensor_msgs/BatteryState out (0x406 slot 3).
pub const BATTERY_POWERBASE: TopicSpec = topic(
    "battery/powerbase",
    "sensor_msgs",
    "BatteryState",
    Direction::Publish,
    Qos::SensorData,
);
/// `battery/ui`: sensor_msgs/BatteryState out (0x406 slot 2).
pub const BATTERY_UI: TopicSpec = topic(
    "battery/ui",
    "sensor_msgs",
    "BatteryState",
    Direction::Publish,
    Qos::SensorData,
);
/// `diagnostics`: diagnostic_msgs/DiagnosticArray out.
pub const DIAGNOSTICS: TopicSpec = topic(
    "diagnostics",
    "diagnostic_msgs",
    "DiagnosticArray",
    Direction::Publish,
    Qos::Reliable,
);
/// `robot_description`: std_msgs/String out, the URDF (published once at start, latched).
pub const ROBOT_DESCRIPTION: TopicSpec = topic(
    "robot_description",
    "std_msgs",
    "String",
    Direction::Publish,
    Qos::Latched,
);

/// Every topic of the bridge (with `cmd_vel` as Twist: [`CMD_VEL_STAMPED`] replaces it when
/// `cmd_vel_stamped` is set).
pub const TOPICS: [TopicSpec; 10] = [
    CMD_VEL,
    GOAL_POSE,
    ODOM,
    TF,
    JOINT_STATES,
    IMU,
    BATTERY_POWERBASE,
    BATTERY_UI,
    DIAGNOSTICS,
    ROBOT_DESCRIPTION,
];

/// A service: its private name (under `<ns>/<node>/`), package and type (QoS
/// [`Qos::Reliable`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Name under the node (`stop` → `/rmp/stop`).
    pub name: &'static str,
    /// ROS package.
    pub package: &'static str,
    /// ROS service type.
    pub type_name: &'static str,
}

/// `~/stop`: std_srvs/Trigger, a controlled stop.
pub const STOP: ServiceSpec = ServiceSpec {
    name: "stop",
    package: "std_srvs",
    type_name: "Trigger",
};
/// `~/rearm`: std_srvs/Trigger, re-arm after a safe stop.
pub const REARM: ServiceSpec = ServiceSpec {
    name: "rearm",
    package: "std_srvs",
    type_name: "Trigger",
};
/// `~/reset_odometry`: std_srvs/Trigger, odometry restarts at the initial pose (`[run]`'s,
/// usually the origin): the pose jumps there once, velocities and the wheel increments do not.
pub const RESET_ODOMETRY: ServiceSpec = ServiceSpec {
    name: "reset_odometry",
    package: "std_srvs",
    type_name: "Trigger",
};
/// Every service of the bridge.
pub const SERVICES: [ServiceSpec; 3] = [STOP, REARM, RESET_ODOMETRY];

/// The DDS type name of a ROS message type: `nav_msgs`, `Odometry` →
/// `nav_msgs::msg::dds_::Odometry_`.
pub fn dds_type_name(package: &str, type_name: &str) -> String {
    format!("{package}::msg::dds_::{type_name}_")
}

/// The DDS type names of a service's request and reply: `std_srvs`, `Trigger` →
/// (`std_srvs::srv::dds_::Trigger_Request_`, `std_srvs::srv::dds_::Trigger_Response_`).
pub fn dds_service_type_names(package: &str, type_name: &str) -> (String, String) {
    (
        format!("{package}::srv::dds_::{type_name}_Request_"),
        format!("{package}::srv::dds_::{type_name}_Response_"),
    )
}

/// The absolute ROS name of `relative` under `namespace` ("/" or "/a/b"; "" and "a" are
/// taken as "/" and "/a"): `odom` → `/odom`, `/robot1/odom`.
pub fn resolve(namespace: &str, relative: &str) -> String {
    let ns = settings::normalize_namespace(namespace);
    let ns = ns.trim_end_matches('/');
    format!("{ns}/{relative}")
}

/// The absolute ROS name of a service: `/<ns>/<node>/<name>` (`/rmp/stop`).
pub fn service_name(namespace: &str, node: &str, service: &str) -> String {
    resolve(namespace, &format!("{node}/{service}"))
}

/// The DDS topic of a ROS topic: `rt` + its absolute name (`rt/odom`, `rt/robot1/odom`).
pub fn dds_topic(namespace: &str, relative: &str) -> String {
    format!("rt{}", resolve(namespace, relative))
}

/// The DDS request topic of a service: `rq/<ns>/<node>/<name>Request` (`rq/rmp/stopRequest`).
pub fn dds_request_topic(namespace: &str, node: &str, service: &str) -> String {
    format!("rq{}Request", service_name(namespace, node, service))
}

/// The DDS reply topic of a service: `rr/<ns>/<node>/<name>Reply` (`rr/rmp/stopReply`).
pub fn dds_reply_topic(namespace: &str, node: &str, service: &str) -> String {
    format!("rr{}Reply", service_name(namespace, node, service))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::{MessageTypeName, Name, NodeName};

    /// Our names against ros2-client's own mapping (absolute names: its relative-name path
    /// writes `rt//odom` for the root namespace).
    #[test]
    fn names_agree_with_ros2_client() {
        for ns in ["/", "/robot1", "/a/b"] {
            let node = NodeName::new(ns, "rmp").unwrap();
            for t in TOPICS {
                let abs = resolve(ns, t.name);
                let (prefix, base) = abs.rsplit_once('/').unwrap();
                let prefix = if prefix.is_empty() { "/" } else { prefix };
                let name = Name::new(prefix, base).unwrap();
                assert_eq!(name.to_dds_name("rt", &node, ""), dds_topic(ns, t.name));
                assert_eq!(
                    MessageTypeName::new(t.package, t.type_name).dds_msg_type(),
                    dds_type_name(t.package, t.type_name)
                );
            }
        }
        assert_eq!(dds_topic("/", "odom"), "rt/odom");
        assert_eq!(dds_topic("", "odom"), "rt/odom");
        assert_eq!(dds_topic("r1", "odom"), "rt/r1/odom");
        assert_eq!(dds_topic("/robot1", "battery/ui"), "rt/robot1/battery/ui");
        assert_eq!(dds_request_topic("/", "rmp", "stop"), "rq/rmp/stopRequest");
        assert_eq!(
            dds_reply_topic("/r2", "rmp", "rearm"),
            "rr/r2/rmp/rearmReply"
        );
        assert_eq!(
            dds_type_name("nav_msgs", "Odometry"),
            "nav_msgs::msg::dds_::Odometry_"
        );
        assert_eq!(
            dds_service_type_names("std_srvs", "Trigger").0,
            "std_srvs::srv::dds_::Trigger_Request_"
        );
    }
}
