//! The runtime's records as ROS 2 messages (pure functions, no I/O: unit-tested here).
//!
//! # Frames and conventions
//!
//! - `/odom` and `/tf` are planar (REP 105): the pose is the estimator's (x, y, θ) in
//!   `odom_frame`, orientation the yaw θ alone; the twist is (v, 0, 0) and (0, 0, ω) in
//!   `base_frame`. The body's pitch is on `/imu` and `/joint_states`' wheels, not in the TF
//!   (nav2's costmaps assume a level base).
//! - `/imu`, frame `base_frame`: orientation from roll and pitch (0x401), yaw 0; angular
//!   velocity (roll rate, pitch rate, yaw rate) from 0x401/0x402; no linear acceleration (the
//!   RMP reports none): `linear_acceleration_covariance[0] = -1`, as sensor_msgs/Imu asks for
//!   a quantity that is not measured.
//! - `/joint_states`: [`JOINT_NAMES`], wheel angle = integrated wheel displacement (0x403) /
//!   wheel radius (rad), velocity = wheel velocity (0x402) / radius (rad/s), effort = motor
//!   torque (0x405, N·m).
//!
//! # Covariances (documented numbers)
//!
//! From the resolution of the quantities the estimator uses (the [`Resolution`] of the
//! platform's scale table, one count q; a rounded value errs uniformly within ±q/2: variance
//! q²/12) and, for the integrated pose, an error model of wheel odometry:
//!
//! | message | entry | variance |
//! |---|---|---|
//! | `/odom` pose | x, y | (0.01·s)² + q_d²/12, s = path length driven since arming (1 % of the distance: tyre radius and slip) |
//! | `/odom` pose | yaw | (0.02·Σ\|Δθ\| + 0.001·s)² + q_ψ²/12 (2 % of the angle turned: effective track; 1 mrad/m: wheel-radius mismatch) |
//! | `/odom` pose | z, roll, pitch | 1e6 (not estimated: planar odometry) |
//! | `/odom` twist | vx | q_v²/24 (mean of two wheel speeds) |
//! | `/odom` twist | wz | q_ω²/12 |
//! | `/odom` twist | vy, vz, wx, wy | 1e6 (not estimated) |
//! | `/imu` | orientation roll, pitch | q_α²/12; yaw 1e6 (not measured) |
//! | `/imu` | angular velocity x, y, z | q_ω²/12 each |
//! | `/imu` | linear acceleration | `[0]` = -1 (not measured) |
//!
//! Off-diagonal entries are 0. For the RMP-100 table (q_v = 1/401 m/s, q_ω = 1/7.8 °/s, q_α =
//! 1/7.8 °, q_d = 1/40181 m, q_ψ = 2π/117031 rad): twist vx 2.6e-7 (m/s)², wz 4.2e-7
//! (rad/s)²; at standstill after arming pose x, y 5.2e-11 m², yaw 2.4e-10 rad²; after 10 m
//! straight x, y 0.01 m² (σ 0.1 m), yaw 1.0e-4 rad².

use rmp_can::Platform;

use super::msg::builtin_interfaces::Time;
use super::msg::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use super::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistStamped, TwistWithCovariance, Vector3,
};
use super::msg::nav_msgs::Odometry;
use super::msg::sensor_msgs::{BatteryState, Imu, JointState};
use super::msg::std_msgs::Header;
use super::msg::tf2_msgs::TFMessage;
use rmp_log::{PoseRecord, StatusRecord};
use rmp_model::urdf;
use rmp_runtime::inbox::{Command, Rejection, unit_quaternion_yaw};
use rmp_runtime::supervisor::hazard::{HAZARDS, Reaction, Word};

/// The wheel joints of `/joint_states`, left first (the URDF's, [`rmp_model::urdf`]).
pub const JOINT_NAMES: [&str; 2] = [urdf::LEFT_WHEEL_JOINT, urdf::RIGHT_WHEEL_JOINT];

/// The wheel frames of `/tf` (the URDF's wheel links), left first.
pub const WHEEL_FRAMES: [&str; 2] = [urdf::LEFT_WHEEL_LINK, urdf::RIGHT_WHEEL_LINK];

/// Variance of a quantity the bridge does not estimate (REP 145's "large" convention).
pub const UNKNOWN_VARIANCE: f64 = 1.0e6;

/// Distance error of wheel odometry per metre driven.
pub const ODOM_DISTANCE_ERROR: f64 = 0.01;
/// Heading error of wheel odometry per radian turned.
pub const ODOM_TURN_ERROR: f64 = 0.02;
/// Heading error of wheel odometry per metre driven, rad/m.
pub const ODOM_HEADING_DRIFT_RAD_M: f64 = 0.001;

/// Frame ids and the command options of the `[ros2]` table the conversions need.
#[derive(Debug, Clone, PartialEq)]
pub struct Frames {
    /// The odometry frame.
    pub odom: String,
    /// The robot's base frame.
    pub base: String,
}

/// One count of each measured quantity, SI (from the platform's scale table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution {
    /// Wheel velocity, m/s.
    pub wheel_velocity_m_s: f64,
    /// Angular rate, rad/s.
    pub rate_rad_s: f64,
    /// Pitch and roll angle, rad.
    pub angle_rad: f64,
    /// Wheel displacement, m.
    pub displacement_m: f64,
    /// Yaw displacement, rad.
    pub yaw_rad: f64,
}

impl Resolution {
    /// The resolution of `p`'s scale table.
    pub fn of(p: &Platform) -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            wheel_velocity_m_s: 1.0 / p.wheel_velocity_counts_per_m_s,
            rate_rad_s: deg / p.angular_rate_counts_per_deg_s,
            angle_rad: deg / p.angle_counts_per_deg,
            displacement_m: 1.0 / p.displacement_counts_per_m,
            yaw_rad: std::f64::consts::TAU / p.yaw_displacement_counts_per_rev,
        }
    }
}

/// The quaternion of roll φ (about x), pitch α (about y), yaw θ (about z), applied as
/// R = Rz(θ)·Ry(α)·Rx(φ) (ROS's `setRPY`).
pub fn quaternion_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Quaternion {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    Quaternion {
        x: sr * cp * cy - cr * sp * sy,
        y: cr * sp * cy + sr * cp * sy,
        z: cr * cp * sy - sr * sp * cy,
        w: cr * cp * cy + sr * sp * sy,
    }
}

/// The yaw of a quaternion (rotation about z of its z-y-x Euler angles), rad.
pub fn yaw_of(q: &Quaternion) -> f64 {
    (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

/// The path driven and the angle turned since arming, for the pose covariance.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdomError {
    last: Option<(f64, f64, f64)>,
    /// Path length, m.
    pub path_m: f64,
    /// Sum of |Δθ|, rad.
    pub turned_rad: f64,
}

impl OdomError {
    /// Folds in the next pose estimate.
    pub fn observe(&mut self, x: f64, y: f64, theta: f64) {
        if let Some((x0, y0, t0)) = self.last {
            let ds = (x - x0).hypot(y - y0);
            let dt = (theta - t0 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            if ds.is_finite() && dt.is_finite() {
                self.path_m += ds;
                self.turned_rad += dt.abs();
            }
        }
        self.last = Some((x, y, theta));
    }

    /// Starts again (the estimator restarts at every arming).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

fn diag6(d: [f64; 6]) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (i, v) in d.into_iter().enumerate() {
        c[i * 7] = v;
    }
    c
}

fn diag3(d: [f64; 3]) -> [f64; 9] {
    let mut c = [0.0; 9];
    for (i, v) in d.into_iter().enumerate() {
        c[i * 4] = v;
    }
    c
}

fn header(stamp: Time, frame: &str) -> Header {
    Header {
        stamp,
        frame_id: frame.to_string(),
    }
}

/// `/odom` from a pose estimate (see the module docs for the covariances).
pub fn odometry(
    p: &PoseRecord,
    stamp: Time,
    frames: &Frames,
    res: &Resolution,
    err: &OdomError,
) -> Odometry {
    let s = err.path_m;
    let var_xy = (ODOM_DISTANCE_ERROR * s).powi(2) + res.displacement_m.powi(2) / 12.0;
    let var_yaw = (ODOM_TURN_ERROR * err.turned_rad + ODOM_HEADING_DRIFT_RAD_M * s).powi(2)
        + res.yaw_rad.powi(2) / 12.0;
    let u = UNKNOWN_VARIANCE;
    Odometry {
        header: header(stamp, &frames.odom),
        child_frame_id: frames.base.clone(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: p.x_m,
                    y: p.y_m,
                    z: 0.0,
                },
                orientation: quaternion_from_rpy(0.0, 0.0, p.theta_rad),
            },
            covariance: diag6([var_xy, var_xy, u, u, u, var_yaw]),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: p.v_m_s,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: p.omega_rad_s,
                },
            },
            covariance: diag6([
                res.wheel_velocity_m_s.powi(2) / 24.0,
                u,
                u,
                u,
                u,
                res.rate_rad_s.powi(2) / 12.0,
            ]),
        },
    }
}

/// `/tf`: odom → base, planar.
pub fn tf(p: &PoseRecord, stamp: Time, frames: &Frames) -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: header(stamp, &frames.odom),
            child_frame_id: frames.base.clone(),
            transform: Transform {
                translation: Vector3 {
                    x: p.x_m,
                    y: p.y_m,
                    z: 0.0,
                },
                rotation: quaternion_from_rpy(0.0, 0.0, p.theta_rad),
            },
        }],
    }
}

/// `/tf`: base → each wheel, the transform of its URDF joint at the `/joint_states` angle
/// (origin `(0, ±L, r)`, turned about y), as robot_state_publisher computes it: with it
/// rviz2's RobotModel draws the wheels without a robot_state_publisher.
pub fn wheel_tf(
    s: &StatusRecord,
    stamp: Time,
    frames: &Frames,
    wheel_radius_m: f64,
    half_track_m: f64,
) -> TFMessage {
    let wheel = |frame: &str, y: f64, d: f64| TransformStamped {
        header: header(stamp, &frames.base),
        child_frame_id: frame.to_string(),
        transform: Transform {
            translation: Vector3 {
                x: 0.0,
                y,
                z: wheel_radius_m,
            },
            rotation: quaternion_from_rpy(0.0, d / wheel_radius_m, 0.0),
        },
    };
    TFMessage {
        transforms: vec![
            wheel(WHEEL_FRAMES[0], half_track_m, s.left_wheel_m),
            wheel(WHEEL_FRAMES[1], -half_track_m, s.right_wheel_m),
        ],
    }
}

/// `/joint_states` of both wheels.
pub fn joint_states(
    s: &StatusRecord,
    stamp: Time,
    frames: &Frames,
    wheel_radius_m: f64,
) -> JointState {
    JointState {
        header: header(stamp, &frames.base),
        name: JOINT_NAMES.iter().map(|n| n.to_string()).collect(),
        position: vec![
            s.left_wheel_m / wheel_radius_m,
            s.right_wheel_m / wheel_radius_m,
        ],
        velocity: vec![
            s.left_wheel_m_s / wheel_radius_m,
            s.right_wheel_m_s / wheel_radius_m,
        ],
        effort: vec![s.left_torque_nm, s.right_torque_nm],
    }
}

/// `/imu` from a status set.
pub fn imu(s: &StatusRecord, stamp: Time, frames: &Frames, res: &Resolution) -> Imu {
    let va = res.angle_rad.powi(2) / 12.0;
    let vr = res.rate_rad_s.powi(2) / 12.0;
    let mut no_accel = [0.0; 9];
    no_accel[0] = -1.0;
    Imu {
        header: header(stamp, &frames.base),
        orientation: quaternion_from_rpy(s.roll_rad, s.pitch_rad, 0.0),
        orientation_covariance: diag3([va, va, UNKNOWN_VARIANCE]),
        angular_velocity: Vector3 {
            x: s.roll_rate_rad_s,
            y: s.pitch_rate_rad_s,
            z: s.yaw_rate_rad_s,
        },
        angular_velocity_covariance: diag3([vr, vr, vr]),
        linear_acceleration: Vector3::default(),
        linear_acceleration_covariance: no_accel,
    }
}

/// Which battery a `BatteryState` is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Battery {
    /// The powerbase (drive) battery, 0x406 slot 3.
    Powerbase,
    /// The user-interface battery, 0x406 slot 2.
    Ui,
}

/// Status word 1: empty battery hazard.
const W1_EMPTY: u16 = 0x0400;
/// Status word 2 (both sides): battery empty, temperature out of range.
const W2_EMPTY: u16 = 0x1010;
const W2_TEMPERATURE: u16 = 0x2020;

/// `/battery/powerbase` or `/battery/ui`: the voltage; charge, current and temperature are
/// not reported (NaN); health from the status bits (powerbase: dead when empty, overheat
/// when its temperature is out of range, else good; the UI battery has no bits: unknown).
pub fn battery(s: &StatusRecord, which: Battery, stamp: Time, frames: &Frames) -> BatteryState {
    let (voltage, health, location) = match which {
        Battery::Powerbase => {
            let health = if s.status_word1 & W1_EMPTY != 0 || s.status_word2 & W2_EMPTY != 0 {
                BatteryState::POWER_SUPPLY_HEALTH_DEAD
            } else if s.status_word2 & W2_TEMPERATURE != 0 {
                2 // POWER_SUPPLY_HEALTH_OVERHEAT
            } else {
                BatteryState::POWER_SUPPLY_HEALTH_GOOD
            };
            (s.base_battery_v, health, "powerbase")
        }
        Battery::Ui => (
            s.ui_battery_v,
            BatteryState::POWER_SUPPLY_HEALTH_UNKNOWN,
            "ui",
        ),
    };
    BatteryState {
        header: header(stamp, &frames.base),
        voltage: voltage as f32,
        temperature: f32::NAN,
        current: f32::NAN,
        charge: f32::NAN,
        capacity: f32::NAN,
        design_capacity: f32::NAN,
        percentage: f32::NAN,
        power_supply_status: BatteryState::POWER_SUPPLY_STATUS_DISCHARGING,
        power_supply_health: health,
        power_supply_technology: BatteryState::POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
        present: true,
        cell_voltage: Vec::new(),
        cell_temperature: Vec::new(),
        location: location.to_string(),
        serial_number: String::new(),
    }
}

/// The `/cmd_vel` options of `[ros2]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandOptions {
    /// Negate linear.x.
    pub invert_linear: bool,
    /// Negate angular.z.
    pub invert_angular: bool,
    /// Largest |linear.x|, m/s.
    pub max_v: f64,
    /// Largest |angular.z|, rad/s.
    pub max_w: f64,
    /// Largest |x|, |y| of a goal, m.
    pub max_goal: f64,
}

/// The velocity command of a `/cmd_vel` (linear.x, angular.z; the other axes are ignored, as
/// segway_rmp does), or why it is refused.
pub fn velocity_command(t: &Twist, o: &CommandOptions) -> Result<Command, Rejection> {
    let (v, w) = (t.linear.x, t.angular.z);
    if !(v.is_finite() && w.is_finite() && v.abs() <= o.max_v && w.abs() <= o.max_w) {
        return Err(Rejection::OutOfRange);
    }
    Ok(Command::Velocity {
        v_m_s: if o.invert_linear { -v } else { v },
        omega_rad_s: if o.invert_angular { -w } else { w },
    })
}

/// The velocity command of a stamped `/cmd_vel` (`[ros2] cmd_vel_stamped`) received at
/// `now_ns` (wall clock, ns since the Unix epoch: the clock ROS stamps are on), or why it is
/// refused: [`Rejection::Stale`] when the header stamp is more than `max_age_s` (the command
/// timeout) before `now_ns` — a command that old would already have timed out had it arrived
/// when it was sent. A zero stamp is "now" (diff_drive_controller does the same for senders
/// that leave it unset); a stamp ahead of `now_ns` (clock skew) is taken, the loop's own
/// timeout counts from the receive time anyway. The ranges as [`velocity_command`].
pub fn stamped_velocity_command(
    t: &TwistStamped,
    now_ns: u64,
    max_age_s: f64,
    o: &CommandOptions,
) -> Result<Command, Rejection> {
    let cmd = velocity_command(&t.twist, o)?;
    let st = t.header.stamp;
    if st.sec == 0 && st.nanosec == 0 {
        return Ok(cmd);
    }
    let stamp_ns = i128::from(st.sec) * 1_000_000_000 + i128::from(st.nanosec);
    let age_s = (i128::from(now_ns) - stamp_ns) as f64 / 1e9;
    if age_s > max_age_s {
        return Err(Rejection::Stale);
    }
    Ok(cmd)
}

/// The goal of a `/goal_pose` (frame `odom_frame` or empty; a leading `/` is ignored), or why
/// it is refused.
pub fn goal_command(
    p: &PoseStamped,
    frames: &Frames,
    o: &CommandOptions,
) -> Result<Command, Rejection> {
    let frame = p.header.frame_id.trim_start_matches('/');
    if !(frame.is_empty() || frame == frames.odom.trim_start_matches('/')) {
        return Err(Rejection::WrongSchema);
    }
    let (x, y) = (p.pose.position.x, p.pose.position.y);
    let q = &p.pose.orientation;
    // not normalised, not zeroed: a quaternion that is not a rotation is refused
    let th = unit_quaternion_yaw(q.x, q.y, q.z, q.w).ok_or(Rejection::OutOfRange)?;
    let ok = [x, y].iter().all(|v| v.is_finite()) && x.abs() <= o.max_goal && y.abs() <= o.max_goal;
    if !ok {
        return Err(Rejection::OutOfRange);
    }
    Ok(Command::Goal {
        x_m: x,
        y_m: y,
        theta_rad: th,
    })
}

/// The supervisor's state, as the loop's command records carry it.
pub use rmp_log::SupervisorState;

/// The diagnostic level of a supervisor state.
pub fn state_level(state: SupervisorState) -> u8 {
    match state {
        SupervisorState::Running | SupervisorState::Finished => DiagnosticStatus::OK,
        SupervisorState::Waiting
        | SupervisorState::Starting
        | SupervisorState::Degraded
        | SupervisorState::Stopping => DiagnosticStatus::WARN,
        SupervisorState::SafeStop | SupervisorState::Failed => DiagnosticStatus::ERROR,
    }
}

/// What `/diagnostics` reports, gathered by the bridge from the loop's records.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticsInput {
    /// The supervisor's state.
    pub state: SupervisorState,
    /// The last fault or stop event (`kind: message detail`), empty if none.
    pub last_fault: String,
    /// While waiting: the bus waited on (`can0`, `usb:/dev/ttyUSB0`: the `waiting` event's
    /// detail); the supervisor status then says `waiting for the RMP on <bus>`.
    pub waiting_on: String,
    /// Safe stops so far.
    pub safe_stops: u64,
    /// Status word 1 of the last status set.
    pub status_word1: u16,
    /// Status word 2 of the last status set.
    pub status_word2: u16,
    /// Operational mode of the last status set (0x406).
    pub operational_mode: u16,
    /// The last cycle's timing: period, wake jitter, compute, status-to-command latency, s.
    pub timing_s: [f64; 4],
    /// Overruns and missed cycles so far.
    pub overruns: u64,
    /// Cycles skipped so far.
    pub missed_cycles: u64,
    /// CAN frames received and sent so far.
    pub can_rx_frames: u64,
    /// CAN frames sent so far.
    pub can_tx_frames: u64,
    /// Bus trouble events so far (`can-error`, `bus-down`, `frame`, `foreign-frame`,
    /// `link-resync`).
    pub bus_events: u64,
    /// Loop records the bridge lost (its ring was full).
    pub records_dropped: u64,
    /// ROS 2 input refused so far (malformed, out of range, inbox full).
    pub rejected: u64,
    /// … by kind, as `kind=count` pairs (e.g. `bad-cdr=3 flood=950`), empty when none.
    pub rejected_kinds: String,
    /// DDS write or read failures so far.
    pub dds_errors: u64,
}

/// The names of the set bits of status words 1 and 2, with their reactions, and the worst
/// level among them (safe stop: error; degrade or warn: warn; state bits: ok).
pub fn status_bits(word1: u16, word2: u16) -> (String, u8) {
    let mut names = Vec::new();
    let mut level = DiagnosticStatus::OK;
    for h in HAZARDS.iter() {
        let set = match h.word {
            Word::One => word1 & h.mask != 0,
            Word::Two => word2 & h.mask != 0,
        };
        if !set {
            continue;
        }
        names.push(format!("{} ({})", h.name, h.reaction.as_str()));
        let l = match h.reaction {
            Reaction::SafeStop => DiagnosticStatus::ERROR,
            Reaction::Degrade | Reaction::Warn => DiagnosticStatus::WARN,
            Reaction::State => DiagnosticStatus::OK,
        };
        level = level.max(l);
    }
    (names.join(", "), level)
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.to_string(),
        value: value.to_string(),
    }
}

/// `/diagnostics`: four statuses, `<node>: supervisor`, `<node>: status bits`,
/// `<node>: timing`, `<node>: bus`, hardware id `hardware_id`.
pub fn diagnostics(
    d: &DiagnosticsInput,
    stamp: Time,
    node: &str,
    hardware_id: &str,
) -> DiagnosticArray {
    let (bits, bits_level) = status_bits(d.status_word1, d.status_word2);
    let status = |level: u8, what: &str, message: String, values: Vec<KeyValue>| DiagnosticStatus {
        level,
        name: format!("{node}: {what}"),
        message,
        hardware_id: hardware_id.to_string(),
        values,
    };
    let ms = |s: f64| format!("{:.3}", s * 1e3);
    let bus_level = if d.bus_events > 0 || d.dds_errors > 0 || d.records_dropped > 0 {
        DiagnosticStatus::WARN
    } else {
        DiagnosticStatus::OK
    };
    DiagnosticArray {
        header: header(stamp, ""),
        status: vec![
            status(
                state_level(d.state),
                "supervisor",
                if d.state == SupervisorState::Waiting && !d.waiting_on.is_empty() {
                    format!("waiting for the RMP on {}", d.waiting_on)
                } else {
                    d.state.as_str().to_string()
                },
                vec![
                    kv("state", d.state.as_str()),
                    kv("last_fault", &d.last_fault),
                    kv("safe_stops", d.safe_stops),
                    kv("operational_mode", d.operational_mode),
                ],
            ),
            status(
                bits_level,
                "status bits",
                if bits.is_empty() {
                    "none set".to_string()
                } else {
                    bits.clone()
                },
                vec![
                    kv("status_word1", format!("0x{:04x}", d.status_word1)),
                    kv("status_word2", format!("0x{:04x}", d.status_word2)),
                    kv("set", bits),
                ],
            ),
            status(
                if d.overruns > 0 {
                    DiagnosticStatus::WARN
                } else {
                    DiagnosticStatus::OK
                },
                "timing",
                format!("{} overruns", d.overruns),
                vec![
                    kv("period_ms", ms(d.timing_s[0])),
                    kv("wake_jitter_ms", ms(d.timing_s[1])),
                    kv("compute_ms", ms(d.timing_s[2])),
                    kv("status_to_command_ms", ms(d.timing_s[3])),
                    kv("overruns", d.overruns),
                    kv("missed_cycles", d.missed_cycles),
                ],
            ),
            status(
                bus_level,
                "bus",
                format!("{} bus events", d.bus_events),
                vec![
                    kv("can_rx_frames", d.can_rx_frames),
                    kv("can_tx_frames", d.can_tx_frames),
                    kv("bus_events", d.bus_events),
                    kv("ros2_records_dropped", d.records_dropped),
                    kv("ros2_rejected", d.rejected),
                    kv("ros2_rejected_kinds", &d.rejected_kinds),
                    kv("ros2_dds_errors", d.dds_errors),
                ],
            ),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::std_msgs::Header;

    fn frames() -> Frames {
        Frames {
            odom: "odom".into(),
            base: "base_link".into(),
        }
    }

    fn pose(x: f64, y: f64, th: f64, v: f64, w: f64) -> PoseRecord {
        PoseRecord {
            cycle: 1,
            t_ns: 10_000_000,
            x_m: x,
            y_m: y,
            theta_rad: th,
            pitch_rad: 0.05,
            pitch_rate_rad_s: 0.0,
            v_m_s: v,
            omega_rad_s: w,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// The rotation matrix of a unit quaternion.
    fn matrix(q: &Quaternion) -> [[f64; 3]; 3] {
        let (x, y, z, w) = (q.x, q.y, q.z, q.w);
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }

    #[test]
    fn quaternions_known_answers() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // Yaw 90° about z.
        let q = quaternion_from_rpy(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!(close(q.x, 0.0, 1e-15) && close(q.y, 0.0, 1e-15));
        assert!(close(q.z, h, 1e-15) && close(q.w, h, 1e-15), "{q:?}");
        // Pitch 0.1 rad about y: (0, sin 0.05, 0, cos 0.05).
        let q = quaternion_from_rpy(0.0, 0.1, 0.0);
        assert!(close(q.y, 0.05f64.sin(), 1e-15) && close(q.w, 0.05f64.cos(), 1e-15));
        assert!(close(q.x, 0.0, 1e-15) && close(q.z, 0.0, 1e-15));
        // Pitch 0.2 then yaw 1.0: the matrix is Rz(1.0)·Ry(0.2), computed by hand.
        let (a, t) = (0.2f64, 1.0f64);
        let want = [
            [t.cos() * a.cos(), -t.sin(), t.cos() * a.sin()],
            [t.sin() * a.cos(), t.cos(), t.sin() * a.sin()],
            [-a.sin(), 0.0, a.cos()],
        ];
        let m = matrix(&quaternion_from_rpy(0.0, a, t));
        for i in 0..3 {
            for j in 0..3 {
                assert!(close(m[i][j], want[i][j], 1e-12), "{i}{j}: {m:?}");
            }
        }
        // A forward lean tips the body's x axis down (z component −sin α): pitch positive
        // forward, as the project's convention.
        assert!(m[2][0] < 0.0);
        assert!(close(
            yaw_of(&quaternion_from_rpy(0.0, 0.0, -2.5)),
            -2.5,
            1e-12
        ));
    }

    #[test]
    fn odometry_frames_pose_twist_and_covariances() {
        let res = Resolution::of(&Platform::rmp100());
        let mut err = OdomError::default();
        err.observe(0.0, 0.0, 0.0);
        let stamp = Time { sec: 5, nanosec: 7 };
        let o = odometry(
            &pose(1.0, 2.0, 0.5, 0.3, -0.2),
            stamp,
            &frames(),
            &res,
            &err,
        );
        assert_eq!(
            o.header,
            Header {
                stamp,
                frame_id: "odom".into()
            }
        );
        assert_eq!(o.child_frame_id, "base_link");
        assert_eq!((o.pose.pose.position.x, o.pose.pose.position.y), (1.0, 2.0));
        assert!(close(yaw_of(&o.pose.pose.orientation), 0.5, 1e-12));
        assert_eq!(o.twist.twist.linear.x, 0.3);
        assert_eq!(o.twist.twist.angular.z, -0.2);
        let tc = &o.twist.covariance;
        // (1/401)^2 / 24 and ((π/180)/7.8)^2 / 12.
        assert!(close(tc[0], 2.591e-7, 1e-10), "{}", tc[0]);
        assert!(close(tc[35], 4.172e-7, 1e-10), "{}", tc[35]);
        assert_eq!(tc[7], UNKNOWN_VARIANCE);
        let pc = &o.pose.covariance;
        assert!(close(pc[0], 5.16e-11, 1e-13), "{}", pc[0]);
        assert_eq!(pc[0], pc[7]);
        assert_eq!(pc[14], UNKNOWN_VARIANCE);
        let off_diagonal = (0..36).filter(|i| i % 7 != 0);
        assert!(off_diagonal.clone().all(|i| pc[i] == 0.0 && tc[i] == 0.0));
        // 10 m straight: σ_xy = 0.1 m, yaw 1 mrad/m · 10 m.
        for k in 1..=100 {
            err.observe(0.1 * f64::from(k), 0.0, 0.0);
        }
        assert!(close(err.path_m, 10.0, 1e-9));
        let o = odometry(
            &pose(10.0, 0.0, 0.0, 0.0, 0.0),
            stamp,
            &frames(),
            &res,
            &err,
        );
        assert!(close(o.pose.covariance[0], 0.01, 1e-9));
        assert!(close(o.pose.covariance[35], 1.0e-4, 1e-8));
        // A half turn on the spot across ±π: 2 % of π.
        let mut spin = OdomError::default();
        for k in 0..=20 {
            let th = 3.0 + 0.05 * f64::from(k);
            let wrapped = (th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            spin.observe(0.0, 0.0, wrapped);
        }
        assert!(close(spin.turned_rad, 1.0, 1e-9), "{}", spin.turned_rad);
        let t = tf(&pose(1.0, 2.0, 0.5, 0.0, 0.0), stamp, &frames());
        assert_eq!(t.transforms.len(), 1);
        let ts = &t.transforms[0];
        assert_eq!(
            (ts.header.frame_id.as_str(), ts.child_frame_id.as_str()),
            ("odom", "base_link")
        );
        assert_eq!(ts.transform.rotation, o_rot(0.5));
    }

    fn o_rot(th: f64) -> Quaternion {
        quaternion_from_rpy(0.0, 0.0, th)
    }

    fn status() -> StatusRecord {
        let mut s = StatusRecord::zeroed(3, 30_000_000);
        s.pitch_rad = 0.1;
        s.roll_rad = -0.02;
        s.pitch_rate_rad_s = 0.3;
        s.roll_rate_rad_s = 0.01;
        s.yaw_rate_rad_s = -0.4;
        s.left_wheel_m = 0.5;
        s.right_wheel_m = 0.75;
        s.left_wheel_m_s = 0.2;
        s.right_wheel_m_s = -0.1;
        s.left_torque_nm = 1.5;
        s.right_torque_nm = -2.0;
        s.base_battery_v = 72.25;
        s.ui_battery_v = 7.4;
        s
    }

    /// The wheel transforms are the URDF's joints (origin, axis) at the `/joint_states`
    /// angles: what robot_state_publisher would broadcast from `rmp urdf`.
    #[test]
    fn wheel_tf_is_the_urdf_joint_at_the_joint_state_angle() {
        let p = rmp_model::Parameters::rmp100();
        let stamp = Time::from_ns(7);
        let s = status();
        let j = joint_states(&s, stamp, &frames(), p.wheel_radius_m);
        let m = wheel_tf(&s, stamp, &frames(), p.wheel_radius_m, p.half_track_m);
        let sides = [urdf::Side::Left, urdf::Side::Right];
        assert_eq!(m.transforms.len(), 2);
        for ((t, side), angle) in m.transforms.iter().zip(sides).zip(&j.position) {
            assert_eq!(t.header.frame_id, "base_link");
            let origin = urdf::wheel_origin_m(&p, side);
            let tr = &t.transform.translation;
            assert_eq!([tr.x, tr.y, tr.z], origin, "{}", t.child_frame_id);
            // A rotation about the joint's axis +y by the joint angle.
            let q = &t.transform.rotation;
            let half = 0.5 * angle;
            assert!((q.y - half.sin()).abs() < 1e-15 && (q.w - half.cos()).abs() < 1e-15);
            assert!(q.x == 0.0 && q.z == 0.0, "{q:?}");
        }
        assert_eq!(m.transforms[0].child_frame_id, "left_wheel");
        assert_eq!(m.transforms[1].child_frame_id, "right_wheel");
        let doc = urdf::urdf(&p, &urdf::UrdfOptions::default());
        for (joint, link) in JOINT_NAMES.iter().zip(WHEEL_FRAMES) {
            assert!(doc.contains(&format!("<joint name=\"{joint}\" type=\"continuous\">")));
            assert!(doc.contains(&format!("<child link=\"{link}\"/>")));
        }
    }

    #[test]
    fn joint_states_imu_and_batteries() {
        let res = Resolution::of(&Platform::rmp100());
        let stamp = Time::from_ns(1_500_000_001);
        assert_eq!(
            stamp,
            Time {
                sec: 1,
                nanosec: 500_000_001
            }
        );
        let j = joint_states(&status(), stamp, &frames(), 0.25);
        assert_eq!(j.name, ["left_wheel_joint", "right_wheel_joint"]);
        assert_eq!(j.position, [2.0, 3.0]);
        assert_eq!(j.velocity, [0.8, -0.4]);
        assert_eq!(j.effort, [1.5, -2.0]);
        let i = imu(&status(), stamp, &frames(), &res);
        assert_eq!(i.header.frame_id, "base_link");
        let want = quaternion_from_rpy(-0.02, 0.1, 0.0);
        assert_eq!(i.orientation, want);
        assert_eq!(
            (
                i.angular_velocity.x,
                i.angular_velocity.y,
                i.angular_velocity.z
            ),
            (0.01, 0.3, -0.4)
        );
        assert_eq!(i.linear_acceleration_covariance[0], -1.0);
        assert_eq!(i.orientation_covariance[8], UNKNOWN_VARIANCE);
        assert!(close(i.orientation_covariance[0], 4.172e-7, 1e-10));
        let b = battery(&status(), Battery::Powerbase, stamp, &frames());
        assert_eq!((b.voltage, b.location.as_str()), (72.25, "powerbase"));
        assert_eq!(
            b.power_supply_health,
            BatteryState::POWER_SUPPLY_HEALTH_GOOD
        );
        assert!(b.percentage.is_nan() && b.present);
        let mut empty = status();
        empty.status_word2 = 0x1000; // battery empty, side B
        let b = battery(&empty, Battery::Powerbase, stamp, &frames());
        assert_eq!(
            b.power_supply_health,
            BatteryState::POWER_SUPPLY_HEALTH_DEAD
        );
        let u = battery(&empty, Battery::Ui, stamp, &frames());
        assert_eq!((u.voltage, u.power_supply_health), (7.4, 0));
    }

    fn options(invert_linear: bool, invert_angular: bool) -> CommandOptions {
        CommandOptions {
            invert_linear,
            invert_angular,
            max_v: 10.0,
            max_w: 10.0,
            max_goal: 1000.0,
        }
    }

    fn twist(v: f64, w: f64) -> Twist {
        let mut t = Twist::default();
        t.linear.x = v;
        t.angular.z = w;
        t.linear.y = 9.0; // ignored, as segway_rmp does
        t
    }

    fn stamped(v: f64, sec: i32, nanosec: u32) -> TwistStamped {
        TwistStamped {
            header: Header {
                stamp: Time { sec, nanosec },
                frame_id: "base_link".into(),
            },
            twist: twist(v, 0.0),
        }
    }

    #[test]
    fn a_stamped_cmd_vel_older_than_the_timeout_is_stale() {
        let o = options(false, false);
        let now = 1_700_000_010_000_000_000u64;
        let go = Ok(Command::Velocity {
            v_m_s: 0.3,
            omega_rad_s: 0.0,
        });
        // 0.4 s old against a 0.5 s timeout: taken; 0.6 s: stale.
        let fresh = stamped(0.3, 1_700_000_009, 600_000_000);
        assert_eq!(stamped_velocity_command(&fresh, now, 0.5, &o), go);
        let old = stamped(0.3, 1_700_000_009, 400_000_000);
        assert_eq!(
            stamped_velocity_command(&old, now, 0.5, &o),
            Err(Rejection::Stale)
        );
        // exactly the timeout: taken (the loop holds a command for the timeout inclusive)
        let edge = stamped(0.3, 1_700_000_009, 500_000_000);
        assert_eq!(stamped_velocity_command(&edge, now, 0.5, &o), go);
        // unset stamp: now; a stamp ahead (skew): taken; a negative stamp: stale
        assert_eq!(
            stamped_velocity_command(&stamped(0.3, 0, 0), now, 0.5, &o),
            go
        );
        let ahead = stamped(0.3, 1_700_000_012, 0);
        assert_eq!(stamped_velocity_command(&ahead, now, 0.5, &o), go);
        let negative = stamped(0.3, -5, 0);
        assert_eq!(
            stamped_velocity_command(&negative, now, 0.5, &o),
            Err(Rejection::Stale)
        );
        // the range check first: a wild value is out of range whatever its age
        let wild = stamped(f64::NAN, 1_700_000_000, 0);
        assert_eq!(
            stamped_velocity_command(&wild, now, 0.5, &o),
            Err(Rejection::OutOfRange)
        );
    }

    #[test]
    fn cmd_vel_and_the_invert_flags() {
        let c = velocity_command(&twist(0.5, -0.25), &options(false, false));
        assert_eq!(
            c,
            Ok(Command::Velocity {
                v_m_s: 0.5,
                omega_rad_s: -0.25
            })
        );
        let c = velocity_command(&twist(0.5, -0.25), &options(true, false));
        assert_eq!(
            c,
            Ok(Command::Velocity {
                v_m_s: -0.5,
                omega_rad_s: -0.25
            })
        );
        let c = velocity_command(&twist(0.5, -0.25), &options(false, true));
        assert_eq!(
            c,
            Ok(Command::Velocity {
                v_m_s: 0.5,
                omega_rad_s: 0.25
            })
        );
        let o = options(false, false);
        assert_eq!(
            velocity_command(&twist(f64::NAN, 0.0), &o),
            Err(Rejection::OutOfRange)
        );
        assert_eq!(
            velocity_command(&twist(0.0, 11.0), &o),
            Err(Rejection::OutOfRange)
        );
    }

    #[test]
    fn goal_pose_frame_and_heading() {
        let o = options(false, false);
        let mut p = PoseStamped::default();
        p.pose.position.x = 1.0;
        p.pose.position.y = -2.0;
        p.pose.orientation = quaternion_from_rpy(0.0, 0.0, 2.0);
        for frame in ["odom", "/odom", ""] {
            p.header.frame_id = frame.into();
            match goal_command(&p, &frames(), &o) {
                Ok(Command::Goal {
                    x_m,
                    y_m,
                    theta_rad,
                }) => {
                    assert_eq!((x_m, y_m), (1.0, -2.0));
                    assert!(close(theta_rad, 2.0, 1e-12));
                }
                other => panic!("{frame}: {other:?}"),
            }
        }
        p.header.frame_id = "map".into();
        assert_eq!(goal_command(&p, &frames(), &o), Err(Rejection::WrongSchema));
        p.header.frame_id = "odom".into();
        p.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert_eq!(goal_command(&p, &frames(), &o), Err(Rejection::OutOfRange));
        // not a unit quaternion: refused, not normalised (issue 22)
        for (z, w) in [(0.0, 2.0), (0.5, 0.5), (0.0, 0.98)] {
            p.pose.orientation = Quaternion {
                x: 0.0,
                y: 0.0,
                z,
                w,
            };
            assert_eq!(
                goal_command(&p, &frames(), &o),
                Err(Rejection::OutOfRange),
                "{z} {w}"
            );
        }
        p.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.995,
        };
        assert!(goal_command(&p, &frames(), &o).is_ok());
    }

    #[test]
    fn diagnostics_follow_the_state_and_the_status_bits() {
        assert_eq!(SupervisorState::default(), SupervisorState::Starting);
        for (state, want) in [
            (SupervisorState::Waiting, DiagnosticStatus::WARN),
            (SupervisorState::Starting, DiagnosticStatus::WARN),
            (SupervisorState::Running, DiagnosticStatus::OK),
            (SupervisorState::Degraded, DiagnosticStatus::WARN),
            (SupervisorState::SafeStop, DiagnosticStatus::ERROR),
            (SupervisorState::Stopping, DiagnosticStatus::WARN),
            (SupervisorState::Failed, DiagnosticStatus::ERROR),
            (SupervisorState::Finished, DiagnosticStatus::OK),
        ] {
            assert_eq!(state_level(state), want, "{state:?}");
        }
        // E-stop (word 2, side A) and low battery (word 1 0x4000): error, both named.
        let (names, level) = status_bits(0x4000 | 0x0080, 0x0002);
        assert_eq!(level, DiagnosticStatus::ERROR);
        assert!(names.contains("e-stop switch open (safe stop)"), "{names}");
        assert!(names.contains("low battery hazard (degrade)"), "{names}");
        assert!(names.contains("motors enabled (state)"), "{names}");
        assert_eq!(status_bits(0x0080, 0).1, DiagnosticStatus::OK);
        let input = DiagnosticsInput {
            state: SupervisorState::SafeStop,
            status_word2: 0x0002,
            overruns: 2,
            ..DiagnosticsInput::default()
        };
        let a = diagnostics(&input, Time::default(), "rmp", "segway-rmp100");
        let names: Vec<&str> = a.status.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "rmp: supervisor",
                "rmp: status bits",
                "rmp: timing",
                "rmp: bus"
            ]
        );
        assert_eq!(a.status[0].level, DiagnosticStatus::ERROR);
        assert_eq!(a.status[0].message, "safe-stop");
        assert_eq!(a.status[1].level, DiagnosticStatus::ERROR);
        assert_eq!(a.status[2].level, DiagnosticStatus::WARN);
        assert_eq!(a.status[3].level, DiagnosticStatus::OK);
        assert!(a.status.iter().all(|s| s.hardware_id == "segway-rmp100"));
        // Waiting: the bus in the message, the state as the key says it.
        let input = DiagnosticsInput {
            state: SupervisorState::Waiting,
            waiting_on: "usb:/dev/rmp".into(),
            ..DiagnosticsInput::default()
        };
        let a = diagnostics(&input, Time::default(), "rmp", "segway-rmp100");
        assert_eq!(a.status[0].level, DiagnosticStatus::WARN);
        assert_eq!(a.status[0].message, "waiting for the RMP on usb:/dev/rmp");
        assert_eq!(a.status[0].values[0].value, "waiting");
    }
}
