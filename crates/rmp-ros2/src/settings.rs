//! The `[ros2]` table of the config.

use rmp_runtime::bounds::{self, Bound};
use serde::{Deserialize, Serialize};

/// Which ROS 2 distribution the peers run.
///
/// No message type the bridge uses differs between Jazzy and Humble (the same fields, order
/// and types; `super::msg`), nor do the type names or topic names. What differs is outside the
/// messages: the 16-byte (Jazzy, since Iron) against 24-byte (Humble) GID of
/// `ros_discovery_info`, which ros2-client fixes when it is compiled (this build: Jazzy's), and
/// which only the ROS graph tools read (`ros2 node list` may not show the node to a Humble
/// peer; topics and services match either way). `distro = "humble"` is accepted so a config
/// says what it talks to, and prints that warning at start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Distro {
    /// ROS 2 Jazzy Jalisco (the default).
    #[default]
    Jazzy,
    /// ROS 2 Humble Hawksbill.
    Humble,
}

/// How service requests and replies carry their request id (it depends on the peer's
/// middleware, not on the distribution).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ServiceMapping {
    /// rmw_fastrtps (Fast DDS, ROS 2's default middleware) and rmw_connextdds: the id travels
    /// as the RTPS related-sample-identity (the RPC over DDS "enhanced" mapping).
    #[default]
    Enhanced,
    /// rmw_cyclonedds_cpp: a 16-byte header (client GUID's last 8 bytes, sequence number)
    /// before the message in the payload.
    Cyclone,
}

/// Settings of the ROS 2 bridge (`[ros2]`; `rmp run --ros2` turns it on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Settings {
    /// Run the ROS 2 bridge (also `rmp run --ros2`). It paces a simulated run in real time.
    pub enabled: bool,
    /// Node name (segway_rmp: the node's name).
    pub node_name: String,
    /// Node namespace, "/" or "/a/b" ("" is "/", "a" is "/a"): every topic and service is
    /// under it (`/ns/odom`, `/ns/rmp/stop`, `/ns/tf`).
    pub namespace: String,
    /// DDS domain: -1 takes `ROS_DOMAIN_ID` from the environment (0 when unset), 0..=232
    /// overrides it.
    pub domain_id: i32,
    /// Frame of `/odom`'s pose and the parent of the TF (segway_rmp `odom_frame`).
    pub odom_frame: String,
    /// Frame of the robot, `/odom`'s child frame (segway_rmp `base_frame`).
    pub base_frame: String,
    /// Publish odom → base_frame on `/tf` (segway_rmp `broadcast_tf`).
    pub broadcast_tf: bool,
    /// How long a `/cmd_vel` is held before the ramp to zero, s (segway_rmp `motor_timeout`).
    /// 0 keeps `[controller.external] motor_timeout_s` (0.5 s); a value > 0 replaces it for
    /// the run — the controller's is the one timeout there is.
    pub motor_timeout_s: f64,
    /// Subscribe `cmd_vel` as `geometry_msgs/TwistStamped` (ros2_control's diff_drive_controller
    /// since Jazzy, nav2's `enable_stamped_cmd_vel`) instead of `geometry_msgs/Twist` (false,
    /// the default: teleop_twist_keyboard's). A stamped command whose header stamp is older
    /// than the command timeout (`motor_timeout_s`) by this machine's clock is refused and
    /// counted as `stale`; a zero stamp is taken as "now" (as diff_drive_controller does).
    pub cmd_vel_stamped: bool,
    /// Negate `/cmd_vel` linear.x (segway_rmp `invert_linear_vel_cmds`).
    pub invert_linear_vel_cmds: bool,
    /// Negate `/cmd_vel` angular.z (segway_rmp `invert_angular_vel_cmds`).
    pub invert_angular_vel_cmds: bool,
    /// The peers' ROS 2 distribution: "jazzy" or "humble" (the messages are the same).
    pub distro: Distro,
    /// Service request-id mapping of the peers' middleware: "enhanced" (Fast DDS, ROS 2's
    /// default) or "cyclone" (rmw_cyclonedds_cpp).
    pub service_mapping: ServiceMapping,
    /// IP addresses of the local interfaces DDS may use (multicast, advertised locators);
    /// empty: all. E.g. ["192.168.1.10"] keeps discovery on the robot's LAN.
    pub only_networks: Vec<String>,
    /// Period of `/diagnostics`, s (it is also sent at once when the supervisor state or the
    /// faults change).
    pub diagnostics_period_s: f64,
    /// Largest |linear.x| of a `/cmd_vel` accepted, m/s (the controller clips to its limits;
    /// beyond this a message is refused as out of range).
    pub max_abs_velocity_m_s: f64,
    /// Largest |angular.z| accepted, rad/s.
    pub max_abs_turn_rate_rad_s: f64,
    /// Largest |x|, |y| of a `/goal_pose` accepted, m.
    pub max_goal_distance_m: f64,
    /// `/cmd_vel` samples a second taken (token bucket over every writer; the live server's
    /// per-client limit); more are refused and counted as a flood.
    pub max_cmd_vel_per_s: f64,
    /// Burst of `/cmd_vel` samples allowed above that rate.
    pub burst_cmd_vel: f64,
    /// `~/rearm` calls a second taken (token bucket; `~/stop` is never limited nor refused);
    /// more are answered `success: false` and counted as a service flood.
    pub max_service_calls_per_s: f64,
    /// Burst of service calls allowed above that rate.
    pub burst_service_calls: f64,
    /// Bytes of the ring from the loop to the bridge (a full ring drops records, counted).
    pub tap_bytes: usize,
}

impl Default for Ros2Settings {
    fn default() -> Self {
        Self {
            enabled: false,
            node_name: "rmp".into(),
            namespace: "/".into(),
            domain_id: -1,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            broadcast_tf: true,
            motor_timeout_s: 0.0,
            cmd_vel_stamped: false,
            invert_linear_vel_cmds: false,
            invert_angular_vel_cmds: false,
            distro: Distro::Jazzy,
            service_mapping: ServiceMapping::Enhanced,
            only_networks: Vec::new(),
            diagnostics_period_s: 1.0,
            max_abs_velocity_m_s: 10.0,
            max_abs_turn_rate_rad_s: 10.0,
            max_goal_distance_m: 1000.0,
            max_cmd_vel_per_s: 200.0,
            burst_cmd_vel: 50.0,
            max_service_calls_per_s: 5.0,
            burst_service_calls: 10.0,
            tap_bytes: 1 << 20,
        }
    }
}

/// A ROS name token: a letter or `_` first, then letters, digits, `_`, no `__`.
fn is_token(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !s.contains("__")
}

/// "/" or "/a/b" from "", "/", "a", "/a/b/", …
pub(crate) fn normalize_namespace(ns: &str) -> String {
    let inner = ns.trim().trim_matches('/');
    format!("/{inner}")
}

impl Ros2Settings {
    /// Each field within its bounds: `(dotted field, message)` of the first that is not.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !is_token(&self.node_name) {
            return Err((
                "ros2.node_name",
                format!(
                    "'{}' is not a ROS name (a letter or _ first, then letters, digits, _)",
                    self.node_name
                ),
            ));
        }
        let ns = self.ros_namespace();
        if ns != "/" && !ns[1..].split('/').all(is_token) {
            return Err((
                "ros2.namespace",
                format!(
                    "'{}' is not a ROS namespace (\"/\" or \"/a/b\": tokens of letters, digits, _)",
                    self.namespace
                ),
            ));
        }
        for (f, v) in [
            ("ros2.odom_frame", &self.odom_frame),
            ("ros2.base_frame", &self.base_frame),
        ] {
            let ok = !v.is_empty()
                && v.len() <= 256
                && v.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_/-.".contains(c));
            if !ok {
                return Err((
                    f,
                    format!("'{v}' is not a frame id (1..=256 of letters, digits, _ / - .)"),
                ));
            }
        }
        if self.odom_frame == self.base_frame {
            return Err((
                "ros2.base_frame",
                format!("'{}' is also the odometry frame", self.base_frame),
            ));
        }
        for a in &self.only_networks {
            if a.parse::<std::net::IpAddr>().is_err() {
                return Err((
                    "ros2.only_networks",
                    format!("'{a}' is not an IP address of a local interface"),
                ));
            }
        }
        bounds::check(Self::BOUNDS, &self.numbers())
    }

    /// The range of every number of `[ros2]` (`domain_id` -1: `ROS_DOMAIN_ID`'s): the one table
    /// this check and the configuration file's check (rmp-cli `config/bounds.rs`) read.
    pub const BOUNDS: &'static [Bound] = &[
        Bound::closed("ros2.domain_id", -1.0, 232.0, ""),
        Bound::closed("ros2.motor_timeout_s", 0.0, 60.0, "s"),
        Bound::closed("ros2.diagnostics_period_s", 0.1, 60.0, "s"),
        Bound::above("ros2.max_abs_velocity_m_s", 0.0, 100.0, "m/s"),
        Bound::above("ros2.max_abs_turn_rate_rad_s", 0.0, 100.0, "rad/s"),
        Bound::above("ros2.max_goal_distance_m", 0.0, 1.0e4, "m"),
        Bound::closed("ros2.max_cmd_vel_per_s", 1.0, 100_000.0, "messages/s"),
        Bound::closed("ros2.burst_cmd_vel", 1.0, 100_000.0, "messages"),
        Bound::closed("ros2.max_service_calls_per_s", 0.01, 10_000.0, "calls/s"),
        Bound::closed("ros2.burst_service_calls", 1.0, 10_000.0, "calls"),
        Bound::closed("ros2.tap_bytes", 65_536.0, 256.0 * 1_048_576.0, "bytes"),
    ];

    /// Every number, by dotted path, for [`Self::BOUNDS`].
    fn numbers(&self) -> [(&'static str, f64); 11] {
        [
            ("ros2.domain_id", f64::from(self.domain_id)),
            ("ros2.motor_timeout_s", self.motor_timeout_s),
            ("ros2.diagnostics_period_s", self.diagnostics_period_s),
            ("ros2.max_abs_velocity_m_s", self.max_abs_velocity_m_s),
            ("ros2.max_abs_turn_rate_rad_s", self.max_abs_turn_rate_rad_s),
            ("ros2.max_goal_distance_m", self.max_goal_distance_m),
            ("ros2.max_cmd_vel_per_s", self.max_cmd_vel_per_s),
            ("ros2.burst_cmd_vel", self.burst_cmd_vel),
            ("ros2.max_service_calls_per_s", self.max_service_calls_per_s),
            ("ros2.burst_service_calls", self.burst_service_calls),
            ("ros2.tap_bytes", self.tap_bytes as f64),
        ]
    }

    /// The namespace as an absolute ROS namespace: "/" or "/a/b" (a leading `/` added, a
    /// trailing one dropped; "" is "/").
    pub fn ros_namespace(&self) -> String {
        normalize_namespace(&self.namespace)
    }

    /// The DDS domain: `domain_id`, or `ROS_DOMAIN_ID` (`env`) when it is -1, else 0.
    pub fn resolve_domain(&self, env: Option<&str>) -> Result<u16, String> {
        if self.domain_id >= 0 {
            return Ok(self.domain_id as u16);
        }
        match env.map(str::trim) {
            None | Some("") => Ok(0),
            Some(t) => match t.parse::<u16>() {
                Ok(d) if d <= 232 => Ok(d),
                _ => Err(format!(
                    "ROS_DOMAIN_ID='{t}' is not a DDS domain id (0..=232)"
                )),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_each_bad_field_is_named() {
        assert_eq!(Ros2Settings::default().check(), Ok(()));
        let bad = |f: &dyn Fn(&mut Ros2Settings)| {
            let mut s = Ros2Settings::default();
            f(&mut s);
            s.check().unwrap_err().0
        };
        assert_eq!(bad(&|s| s.node_name = "9rmp".into()), "ros2.node_name");
        assert_eq!(bad(&|s| s.namespace = "/a//b".into()), "ros2.namespace");
        assert_eq!(bad(&|s| s.namespace = "/9a".into()), "ros2.namespace");
        assert_eq!(bad(&|s| s.namespace = "/a b".into()), "ros2.namespace");
        for (given, want) in [("", "/"), ("/", "/"), ("r1", "/r1"), ("/a/b/", "/a/b")] {
            let s = Ros2Settings {
                namespace: given.into(),
                ..Ros2Settings::default()
            };
            assert_eq!(s.check(), Ok(()), "{given}");
            assert_eq!(s.ros_namespace(), want);
        }
        assert_eq!(bad(&|s| s.odom_frame = String::new()), "ros2.odom_frame");
        assert_eq!(bad(&|s| s.base_frame = "odom".into()), "ros2.base_frame");
        assert_eq!(bad(&|s| s.domain_id = 233), "ros2.domain_id");
        assert_eq!(
            bad(&|s| s.only_networks = vec!["eth0".into()]),
            "ros2.only_networks"
        );
        assert_eq!(
            bad(&|s| s.motor_timeout_s = f64::NAN),
            "ros2.motor_timeout_s"
        );
        let mut ok = Ros2Settings {
            namespace: "/robot_1/base".into(),
            ..Ros2Settings::default()
        };
        ok.only_networks = vec!["10.0.0.2".into(), "::1".into()];
        assert_eq!(ok.check(), Ok(()));
    }

    #[test]
    fn the_domain_comes_from_ros_domain_id_unless_configured() {
        let s = Ros2Settings::default();
        assert_eq!(s.resolve_domain(None), Ok(0));
        assert_eq!(s.resolve_domain(Some("7")), Ok(7));
        assert!(
            s.resolve_domain(Some("x"))
                .unwrap_err()
                .contains("ROS_DOMAIN_ID")
        );
        assert!(s.resolve_domain(Some("300")).is_err());
        let fixed = Ros2Settings {
            domain_id: 42,
            ..Ros2Settings::default()
        };
        assert_eq!(fixed.resolve_domain(Some("7")), Ok(42));
    }
}
