//! The physical range of every number in the configuration.
//!
//! [`BOUNDS`] lists, by dotted path, the range each number may take: what the robot, its CAN
//! protocol and this computer can do, with margin — never a tuning preference. A value outside
//! is refused by `rmp config check` and `rmp run` alike, with the file, line, column and the
//! dotted field, before anything is built or sent (an allocation of 10¹² log records, a 0 s
//! watchdog or a gain of 1e308 never reaches the code that would act on it).
//!
//! [`check`] walks every number of a configuration (each controller section too, active or
//! not). A number whose path no entry matches is refused as well unless it is the field's
//! default — so a new field without a range cannot be set to anything else, while runs with
//! its default go on — and a test walks the default configuration of every part to show each
//! default has a range and lies in it (that test fails until the new field has its line).
//!
//! To add a field: one line in [`BOUNDS`] (or in the `BOUNDS` of the library settings type that
//! holds it, see [`TABLES`]), `("section.field", lo, hi, unit)` for a closed
//! range, or [`Bound::above`] when the lower end is excluded (a period, a mass). In a path,
//! `*` stands for any one key or array index. Tables that appear at several places
//! (`[robot]` and `[sim.robot]`, `[limits]` and each controller's `limits`) are matched
//! through [`ALIASES`].

use std::f64::consts::{FRAC_PI_2, PI, TAU};

pub use rmp_runtime::bounds::Bound;

use Bound as B;

/// Largest distance from the origin of the odometry frame, m (a robot's working area).
const AREA_M: f64 = 1.0e4;
/// Longest run or trajectory, s (a week).
const WEEK_S: f64 = 604_800.0;
/// Largest weight of an LQR/MPC cost term.
const WEIGHT: f64 = 1.0e8;

/// The ranges of this crate's tables and of the libraries' tables without a settings type that
/// carries its own, by path. Tables listed under [`ALIASES`] are written once, under their first
/// name.
pub const BOUNDS: &[Bound] = &[
    // ---- run
    B::closed("run.duration_s", 0.0, WEEK_S, "s"),
    B::closed("run.x0.0", -AREA_M, AREA_M, "m"),
    B::closed("run.x0.1", -AREA_M, AREA_M, "m"),
    B::closed("run.x0.2", -TAU, TAU, "rad"),
    B::closed("run.x0.3", -FRAC_PI_2, FRAC_PI_2, "rad"),
    B::closed("run.seed", 0.0, i64::MAX as f64, ""),
    // a part of 10^6 MB (1 TB) or a week; 0 turns each off
    B::closed("run.log_split_mb", 0.0, 1.0e6, "MB"),
    B::closed("run.log_split_minutes", 0.0, WEEK_S / 60.0, "min"),
    // a petabyte; ten years
    B::closed("run.log_keep_gb", 0.0, 1.0e6, "GB"),
    B::closed("run.log_keep_days", 0.0, 3650.0, "days"),
    // ---- executor
    B::closed("executor.period_s", 0.001, 1.0, "s"),
    B::closed("executor.spin_us", 0.0, 1.0e6, "µs"),
    B::closed("executor.max_frames_per_cycle", 1.0, 65_536.0, "frames"),
    B::closed("executor.status_wait_us", 0.0, 1.0e6, "µs"),
    // a set's frames take ~0.2 ms on a 500 kbit/s bus; more than 3 ms gives away the lock's
    // point (a fresh set), and the lock never aims outside a quarter period
    B::closed("executor.phase_guard_us", 0.0, 3000.0, "µs"),
    // 2^20 records hold minutes of backlog at 100 Hz; more is memory, not safety
    B::closed("executor.log_queue_capacity", 64.0, 1_048_576.0, "records"),
    B::closed("executor.rt.fifo_priority", 1.0, 99.0, ""),
    B::closed("executor.rt.cpu", 0.0, 1023.0, ""),
    B::closed("executor.authority.*", 0.0, 255.0, "priority"),
    // ---- supervisor
    B::above("supervisor.startup_timeout_s", 0.0, 600.0, "s"),
    B::closed("supervisor.settle_sets", 1.0, 1000.0, "status sets"),
    B::above("supervisor.step_timeout_s", 0.0, 60.0, "s"),
    B::closed("supervisor.resend_cycles", 1.0, 1000.0, "cycles"),
    B::above("supervisor.integrator_tolerance_m", 0.0, 1.0, "m"),
    B::above("supervisor.integrator_tolerance_rad", 0.0, 1.0, "rad"),
    B::closed("supervisor.degraded_after_cycles", 1.0, 1000.0, "cycles"),
    B::closed("supervisor.safe_stop_after_cycles", 1.0, 1000.0, "cycles"),
    B::closed("supervisor.tx_full_max_cycles", 0.0, 1000.0, "cycles"),
    B::above("supervisor.tractor_pitch_limit_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("supervisor.stop_decel_m_s2", 0.0, 20.0, "m/s²"),
    B::above("supervisor.stop_turn_decel_rad_s2", 0.0, 50.0, "rad/s²"),
    B::closed("supervisor.stop_hold_s", 0.0, 60.0, "s"),
    B::above("supervisor.fall_pitch_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("supervisor.fall_confirm_s", 0.0, 10.0, "s"),
    B::above("supervisor.hazard_speed_limit_m_s", 0.0, 10.0, "m/s"),
    B::above("supervisor.hazard_turn_limit_rad_s", 0.0, 20.0, "rad/s"),
    B::closed("supervisor.overrun_window_cycles", 1.0, 100_000.0, "cycles"),
    B::closed("supervisor.overrun_degrade_cycles", 0.0, 64.0, "cycles"),
    B::closed("supervisor.overrun_stop_cycles", 1.0, 64.0, "cycles"),
    B::closed("supervisor.scales.max_velocity", 0.0, 16.0, "/16"),
    B::closed("supervisor.scales.max_acceleration", 0.0, 16.0, "/16"),
    B::closed("supervisor.scales.max_turn_rate", 0.0, 16.0, "/16"),
    B::closed("supervisor.scales.gain_schedule", 0.0, 2.0, ""),
    B::closed("supervisor.scales.current_limit", 0.0, 256.0, "/256"),
    // ---- limits (also every controller's `limits`)
    B::above("limits.max_v_m_s", 0.0, 10.0, "m/s"),
    B::above("limits.max_omega_rad_s", 0.0, 20.0, "rad/s"),
    B::above("limits.max_accel_m_s2", 0.0, 50.0, "m/s²"),
    B::above("limits.max_yaw_accel_rad_s2", 0.0, 100.0, "rad/s²"),
    // ---- controllers: design
    B::above("controller.*.dt_s", 0.0, 1.0, "s"),
    B::above("controller.*.control_period_s", 0.0, 1.0, "s"),
    B::closed("controller.*.q_diag.*", 0.0, WEIGHT, ""),
    B::closed("controller.*.r_diag.*", 0.0, WEIGHT, ""),
    B::closed("controller.*.gain.*.*", -1.0e5, 1.0e5, ""),
    B::closed("controller.*.setpoint_theta_rad", -TAU, TAU, "rad"),
    B::closed("controller.*.setpoint_x_m", -AREA_M, AREA_M, "m"),
    B::above("controller.*.integral_limit_m_s", 0.0, 100.0, "m/s"),
    B::closed("controller.*.horizon", 1.0, 500.0, "steps"),
    B::closed("controller.*.max_iterations", 1.0, 10_000.0, ""),
    B::above("controller.*.max_solve_time_s", 0.0, 10.0, "s"),
    B::above("controller.*.pitch_soft_limit_rad", 0.0, FRAC_PI_2, "rad"),
    B::closed("controller.*.slack_linear_weight", 0.0, WEIGHT, ""),
    B::closed("controller.*.slack_quadratic_weight", 0.0, WEIGHT, ""),
    B::closed("controller.*.terminal_weight", 0.0, WEIGHT, ""),
    B::closed("controller.*.velocity_weight", 0.0, WEIGHT, ""),
    B::closed("controller.*.velocity_correction_per_s", 0.0, 1000.0, "1/s"),
    B::closed("controller.*.velocity_lag_s", 0.0, 10.0, "s"),
    // ---- controllers: unicycle gains (thesis §6.1, §6.2: all well below 10)
    // lqr-recovery: the set-point ramp it plans with, its capture thresholds
    B::above("controller.*.setpoint_accel_m_s2", 0.0, 50.0, "m/s²"),
    B::above("controller.*.enter_capture_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("controller.*.exit_capture_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("controller.*.exit_pitch_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("controller.*.switch_fraction", 0.0, 1.0, ""),
    B::closed("controller.*.kp1", 0.0, 1000.0, ""),
    B::closed("controller.*.kp2", 0.0, 1000.0, ""),
    B::closed("controller.*.kd1", 0.0, 1000.0, ""),
    B::closed("controller.*.kd2", 0.0, 1000.0, ""),
    B::closed("controller.*.kv", 0.0, 1000.0, ""),
    B::closed("controller.*.kv_backstep", 0.0, 1000.0, ""),
    B::closed("controller.*.komega", 0.0, 1000.0, ""),
    B::closed("controller.*.komega_backstep", 0.0, 1000.0, ""),
    B::closed("controller.*.coupling", 0.0, 1000.0, ""),
    B::above("controller.*.sign_smoothing_m", 0.0, 100.0, "m"),
    B::closed("controller.*.epsilon0_m_s", 0.0, 10.0, "m/s"),
    B::closed("controller.*.epsilon_min_m_s", 0.0, 10.0, "m/s"),
    B::closed("controller.*.goal.x_m", -AREA_M, AREA_M, "m"),
    B::closed("controller.*.goal.y_m", -AREA_M, AREA_M, "m"),
    B::closed("controller.*.goal.theta_rad", -TAU, TAU, "rad"),
    B::closed(
        "controller.*.heading_alignment.heading_gain_1_s",
        0.0,
        100.0,
        "1/s",
    ),
    B::above(
        "controller.*.heading_alignment.heading_tolerance_rad",
        0.0,
        PI,
        "rad",
    ),
    B::above(
        "controller.*.heading_alignment.position_tolerance_m",
        0.0,
        10.0,
        "m",
    ),
    B::closed(
        "controller.*.heading_alignment.release_distance_m",
        0.0,
        100.0,
        "m",
    ),
    B::above(
        "controller.*.heading_alignment.speed_tolerance_m_s",
        0.0,
        10.0,
        "m/s",
    ),
    // ---- controllers: trajectories
    B::above("controller.*.trajectory.radius_m", 0.0, AREA_M, "m"),
    B::closed(
        "controller.*.trajectory.angular_rate_rad_s",
        -20.0,
        20.0,
        "rad/s",
    ),
    B::above("controller.*.trajectory.duration_s", 0.0, WEEK_S, "s"),
    B::closed("controller.*.trajectory.start_x_m", -AREA_M, AREA_M, "m"),
    B::closed("controller.*.trajectory.start_y_m", -AREA_M, AREA_M, "m"),
    B::above("controller.*.trajectory.amplitude_m", 0.0, AREA_M, "m"),
    B::above("controller.*.trajectory.period_s", 0.0, WEEK_S, "s"),
    B::closed("controller.*.trajectory.heading_rad", -TAU, TAU, "rad"),
    B::above("controller.*.trajectory.speed_m_s", 0.0, 10.0, "m/s"),
    // excitation (rmp identify): amplitudes within any RMP's command range, a band the 100 Hz
    // loop can follow, a lean below the tractor pitch limit.
    B::closed(
        "controller.*.trajectory.forward_amplitude_m_s",
        0.0,
        10.0,
        "m/s",
    ),
    B::closed(
        "controller.*.trajectory.forward_offset_m_s",
        -10.0,
        10.0,
        "m/s",
    ),
    B::closed(
        "controller.*.trajectory.yaw_amplitude_rad_s",
        0.0,
        10.0,
        "rad/s",
    ),
    B::above("controller.*.trajectory.min_frequency_hz", 0.0, 10.0, "Hz"),
    B::above("controller.*.trajectory.max_frequency_hz", 0.0, 10.0, "Hz"),
    B::closed("controller.*.trajectory.components", 1.0, 32.0, ""),
    B::above("controller.*.trajectory.ramp_s", 0.0, 600.0, "s"),
    B::above("controller.*.trajectory.max_pitch_rad", 0.0, 0.35, "rad"),
    B::closed("controller.*.trajectory.waypoints.*.t_s", 0.0, WEEK_S, "s"),
    B::closed(
        "controller.*.trajectory.waypoints.*.x_m",
        -AREA_M,
        AREA_M,
        "m",
    ),
    B::closed(
        "controller.*.trajectory.waypoints.*.y_m",
        -AREA_M,
        AREA_M,
        "m",
    ),
    // ---- the external controller (its `regulator` and `tractor` tables: ALIASES)
    B::above("controller.*.motor_timeout_s", 0.0, 60.0, "s"),
    B::above("controller.*.timeout_decel_m_s2", 0.0, 50.0, "m/s²"),
    B::above(
        "controller.*.timeout_turn_decel_rad_s2",
        0.0,
        100.0,
        "rad/s²",
    ),
    B::above("controller.*.goal_tolerance_m", 0.0, 10.0, "m"),
    B::above("controller.*.goal_tolerance_rad", 0.0, PI, "rad"),
    B::above("controller.*.max_position_error_m", 0.0, 100.0, "m"),
    B::above("controller.*.max_heading_error_rad", 0.0, PI, "rad"),
    // ---- robot (also [sim.robot])
    B::closed("robot.gravity_m_s2", 1.0, 30.0, "m/s²"),
    B::closed("robot.wheel_radius_m", 0.01, 2.0, "m"),
    B::closed("robot.half_track_m", 0.01, 5.0, "m"),
    B::above("robot.pendulum.mass_kg", 0.0, 1000.0, "kg"),
    B::closed("robot.pendulum.com_distance_m", -5.0, 5.0, "m"),
    B::closed("robot.pendulum.inertia_x_kg_m2", 0.0, 1000.0, "kg·m²"),
    B::closed("robot.pendulum.inertia_y_kg_m2", 0.0, 1000.0, "kg·m²"),
    B::closed("robot.pendulum.inertia_z_kg_m2", 0.0, 1000.0, "kg·m²"),
    B::above("robot.*_wheel.mass_kg", 0.0, 200.0, "kg"),
    B::closed("robot.*_wheel.inertia_spin_kg_m2", 0.0, 100.0, "kg·m²"),
    B::closed("robot.*_wheel.inertia_diametral_kg_m2", 0.0, 100.0, "kg·m²"),
    B::above("robot.limits.max_velocity_m_s", 0.0, 20.0, "m/s"),
    B::above("robot.limits.max_yaw_rate_rad_s", 0.0, 50.0, "rad/s"),
    B::above(
        "robot.limits.motor_torque_constant_nm_a",
        0.0,
        10.0,
        "N·m/A",
    ),
    B::above("robot.limits.motor_peak_current_a", 0.0, 1000.0, "A"),
    B::above("robot.limits.motor_continuous_current_a", 0.0, 1000.0, "A"),
    B::above("robot.limits.gear_ratio", 0.0, 1000.0, ""),
    B::closed("robot.friction.viscous_nm_s_rad", 0.0, 1000.0, "N·m·s/rad"),
    B::closed("robot.friction.coulomb_nm", 0.0, 1000.0, "N·m"),
    B::above(
        "robot.friction.coulomb_smoothing_rad_s",
        0.0,
        100.0,
        "rad/s",
    ),
    // ---- platform scale overrides (also [sim.platform])
    B::above("platform.*_counts_per_*", 0.0, 1.0e7, "counts"),
    B::closed("platform.ui_battery_offset_v", -100.0, 100.0, "V"),
    B::above("platform.ui_battery_v_per_count", 0.0, 10.0, "V"),
    B::above("platform.servo_frame_s", 0.0, 1.0, "s"),
    B::closed("platform.*_limit_counts", 1.0, 32_767.0, "counts"),
    // ---- simulator
    B::closed("sim.physics_dt_s", 1.0e-5, 0.01, "s"),
    B::closed("sim.status_period_s", 0.001, 1.0, "s"),
    B::closed("sim.frame_spacing_s", 0.0, 0.01, "s"),
    B::closed("sim.sensor_delay_cycles", 0.0, 100.0, "cycles"),
    B::closed("sim.clock_drift_ppm", -500.0, 500.0, "ppm"),
    B::closed("sim.clock_phase_s", 0.0, 1.0, "s"),
    B::closed("sim.startup_noise_s", 0.0, 60.0, "s"),
    B::closed("sim.build_id", 0.0, 65_535.0, ""),
    B::closed("sim.firmware.watchdog_timeout_s", 0.01, 10.0, "s"),
    B::above(
        "sim.firmware.balance_engage_limit_rad",
        0.0,
        FRAC_PI_2,
        "rad",
    ),
    B::above("sim.firmware.pitch_trip_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("sim.firmware.roll_trip_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("sim.firmware.max_acceleration_m_s2", 0.0, 50.0, "m/s²"),
    B::above(
        "sim.firmware.max_yaw_acceleration_rad_s2",
        0.0,
        100.0,
        "rad/s²",
    ),
    B::closed("sim.firmware.servo_kp_nm_s_per_m", 0.0, 1.0e6, "N·m·s/m"),
    B::closed("sim.firmware.servo_ki_nm_per_m", 0.0, 1.0e7, "N·m/m"),
    B::above("sim.firmware.max_lean_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("sim.firmware.ramp_lean_rad", 0.0, FRAC_PI_2, "rad"),
    B::above("sim.firmware.position_error_limit_m", 0.0, 100.0, "m"),
    B::above("sim.firmware.position_error_clip_m", 0.0, 100.0, "m"),
    B::above("sim.firmware.heading_error_clip_rad", 0.0, TAU, "rad"),
    B::closed("sim.firmware.position_leak_per_s", 0.0, 1000.0, "1/s"),
    B::above("sim.firmware.max_speed_m_s", 0.0, 20.0, "m/s"),
    B::closed("sim.firmware.initial_*_scale", 0.0, 1.0, ""),
    B::closed("sim.balance.q_diag.*", 0.0, WEIGHT, ""),
    B::closed("sim.balance.r_diag.*", 0.0, WEIGHT, ""),
    B::closed("sim.balance.*_payload.mass_kg", 0.0, 500.0, "kg"),
    B::closed("sim.balance.*_payload.height_m", 0.0, 5.0, "m"),
    B::closed("sim.support.front_pitch_rad", 0.0, FRAC_PI_2, "rad"),
    B::closed("sim.support.rear_pitch_rad", -FRAC_PI_2, 0.0, "rad"),
    B::above("sim.support.floor_pitch_rad", 0.0, FRAC_PI_2, "rad"),
    B::closed("sim.support.stiffness_nm_per_rad", 0.0, 1.0e8, "N·m/rad"),
    B::closed("sim.support.damping_nm_s_per_rad", 0.0, 1.0e7, "N·m·s/rad"),
    B::closed("sim.noise.*.std_dev", 0.0, 10.0, "SI unit of the sensor"),
    B::closed("sim.noise.*.bias", -10.0, 10.0, "SI unit of the sensor"),
    B::closed("sim.battery.*_v", 0.0, 200.0, "V"),
    B::closed("sim.initial.x_m", -AREA_M, AREA_M, "m"),
    B::closed("sim.initial.y_m", -AREA_M, AREA_M, "m"),
    B::closed("sim.initial.heading_rad", -TAU, TAU, "rad"),
    B::closed("sim.initial.pitch_rad", -FRAC_PI_2, FRAC_PI_2, "rad"),
    B::closed("sim.initial.pitch_rate_rad_s", -50.0, 50.0, "rad/s"),
    B::closed("sim.initial.velocity_m_s", -20.0, 20.0, "m/s"),
    B::closed("sim.initial.yaw_rate_rad_s", -50.0, 50.0, "rad/s"),
];

/// Every range: [`BOUNDS`] and the tables the library settings types carry next to their own
/// check (`[live]`: [`rmp_live::LiveSettings::BOUNDS`], `[ros2]`:
/// [`rmp_ros2::Ros2Settings::BOUNDS`]), so the file's check and the library's read one row.
pub const TABLES: &[&[Bound]] = &[
    BOUNDS,
    rmp_live::LiveSettings::BOUNDS,
    rmp_ros2::Ros2Settings::BOUNDS,
];

fn all() -> impl Iterator<Item = &'static Bound> {
    TABLES.iter().flat_map(|t| t.iter())
}

/// Tables that appear under several paths: a path starting with the first prefix is matched as
/// if it started with the second.
pub const ALIASES: &[(&str, &str)] = &[
    ("sim.robot.", "robot."),
    ("sim.platform.", "platform."),
    ("controller.*.limits.", "limits."),
    // the external controller's posture regulator and tractor-mode LQR tables
    ("controller.*.regulator.limits.", "limits."),
    ("controller.*.regulator.", "controller.*."),
    ("controller.*.tractor.", "controller.*."),
    // lqr-recovery's balance law (the lqr-regulator table)
    ("controller.*.lqr.", "controller.*."),
];

/// A number outside its range (or without one).
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Dotted path of the number (`run.x0.3`, `controller.mpc-balance.q_diag.5`).
    pub path: String,
    /// What is wrong.
    pub message: String,
}

/// Whether pattern segment `pat` (with `*` wildcards inside it) matches `seg`. No allocation:
/// a sweep validates a configuration per case, and this runs for every number against every
/// range.
fn segment_matches(pat: &str, seg: &str) -> bool {
    let Some((first, tail)) = pat.split_once('*') else {
        return pat == seg;
    };
    let (mids, last) = tail.rsplit_once('*').unwrap_or(("", tail));
    if seg.len() < first.len() + last.len() || !seg.starts_with(first) || !seg.ends_with(last) {
        return false;
    }
    let mut rest = &seg[first.len()..seg.len() - last.len()];
    for mid in mids.split('*').filter(|m| !m.is_empty()) {
        match rest.find(mid) {
            Some(i) => rest = &rest[i + mid.len()..],
            None => return false,
        }
    }
    true
}

/// Whether dotted `pattern` matches `path` segment for segment (same length).
fn path_matches(pattern: &str, path: &[&str]) -> bool {
    let mut segs = path.iter();
    for p in pattern.split('.') {
        match segs.next() {
            Some(s) if segment_matches(p, s) => {}
            _ => return false,
        }
    }
    segs.next().is_none()
}

/// The range of the number at `path` (segments), following [`ALIASES`].
pub fn bound_of(path: &[&str]) -> Option<&'static Bound> {
    if let Some(b) = all().find(|b| path_matches(b.path, path)) {
        return Some(b);
    }
    for (from, to) in ALIASES {
        let from = from.trim_end_matches('.');
        let n = from.split('.').count();
        if path.len() > n
            && from
                .split('.')
                .zip(path)
                .all(|(p, s)| segment_matches(p, s))
        {
            let mut aliased: Vec<&str> = to.trim_end_matches('.').split('.').collect();
            aliased.extend_from_slice(&path[n..]);
            if let Some(b) = bound_of(&aliased) {
                return Some(b);
            }
        }
    }
    None
}

/// Checks every number in `value` (a whole configuration as TOML), depth first, in key order;
/// the first violation is returned. `defaults` is the default configuration: a number without
/// a range passes only where it equals the default.
pub fn check(value: &toml::Value, defaults: &toml::Value) -> Result<(), Violation> {
    walk(value, Some(defaults), &mut Vec::new())
}

fn walk(
    value: &toml::Value,
    default: Option<&toml::Value>,
    path: &mut Vec<String>,
) -> Result<(), Violation> {
    let number = match value {
        toml::Value::Integer(i) => *i as f64,
        toml::Value::Float(f) => *f,
        toml::Value::Table(t) => {
            for (k, v) in t {
                path.push(k.clone());
                walk(v, default.and_then(|d| d.get(k)), path)?;
                path.pop();
            }
            return Ok(());
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                path.push(i.to_string());
                walk(v, default.and_then(|d| d.get(i)), path)?;
                path.pop();
            }
            return Ok(());
        }
        _ => return Ok(()),
    };
    let segments: Vec<&str> = path.iter().map(String::as_str).collect();
    match bound_of(&segments) {
        Some(b) if b.contains(number) => Ok(()),
        Some(b) => Err(Violation {
            path: segments.join("."),
            message: b.refusal(&shown(value)),
        }),
        None if default == Some(value) => Ok(()),
        None => Err(Violation {
            path: segments.join("."),
            message: format!(
                "{} has no physical range defined (rmp-cli config/bounds.rs): refused",
                shown(value)
            ),
        }),
    }
}

fn shown(v: &toml::Value) -> String {
    match v {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

/// An array given with another number of elements than the configuration holds (a fifth value
/// of `run.x0`, which a fixed-size array would drop silently): compares what the file says
/// (`given`) with what was read from it (`read`), element counts only.
pub fn check_lengths(given: &toml::Value, read: &toml::Value) -> Result<(), Violation> {
    lengths(given, read, &mut Vec::new())
}

fn lengths(
    given: &toml::Value,
    read: &toml::Value,
    path: &mut Vec<String>,
) -> Result<(), Violation> {
    match (given, read) {
        (toml::Value::Table(g), toml::Value::Table(r)) => {
            for (k, gv) in g {
                if let Some(rv) = r.get(k) {
                    path.push(k.clone());
                    lengths(gv, rv, path)?;
                    path.pop();
                }
            }
            Ok(())
        }
        (toml::Value::Array(g), toml::Value::Array(r)) => {
            if g.len() != r.len() {
                return Err(Violation {
                    path: path.join("."),
                    message: format!("has {} values, expected {}", g.len(), r.len()),
                });
            }
            for (i, (gv, rv)) in g.iter().zip(r).enumerate() {
                path.push(i.to_string());
                lengths(gv, rv, path)?;
                path.pop();
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(p: &str) -> Option<&'static Bound> {
        bound_of(&p.split('.').collect::<Vec<_>>())
    }

    #[test]
    fn wildcards_and_aliases_match() {
        assert_eq!(at("run.x0.3").unwrap().hi, FRAC_PI_2);
        assert!(at("run.x0.4").is_none());
        assert_eq!(at("robot.left_wheel.mass_kg").unwrap().unit, "kg");
        assert_eq!(at("sim.robot.right_wheel.mass_kg").unwrap().unit, "kg");
        assert_eq!(
            at("controller.mpc-balance.limits.max_v_m_s").unwrap().path,
            "limits.max_v_m_s"
        );
        assert_eq!(
            at("sim.platform.wheel_velocity_counts_per_m_s")
                .unwrap()
                .path,
            "platform.*_counts_per_*"
        );
        assert!(at("platform.velocity_command_limit_counts").is_some());
        assert!(at("robot.nothing").is_none());
        assert!(segment_matches("*_v", "low_v"));
        assert!(!segment_matches("*_v", "_"));
        assert!(segment_matches("initial_*_scale", "initial_turn_scale"));
        assert!(segment_matches("*", ""));
        assert!(segment_matches("a*b*c", "abc"));
        assert!(!segment_matches("a*b*c", "acb"));
        assert!(!segment_matches("ab*ba", "aba"));
        assert!(path_matches(
            "controller.*.q_diag.*",
            &["controller", "lqr", "q_diag", "0"]
        ));
        assert!(!path_matches(
            "controller.*.q_diag",
            &["controller", "lqr", "q_diag", "0"]
        ));
        assert!(!path_matches(
            "controller.*.q_diag.*",
            &["controller", "lqr", "q_diag"]
        ));
    }

    /// A glob matcher by backtracking, the reference for the allocation-free one.
    fn glob(pat: &[u8], seg: &[u8]) -> bool {
        match (pat.first(), seg.first()) {
            (None, None) => true,
            (Some(b'*'), _) => glob(&pat[1..], seg) || (!seg.is_empty() && glob(pat, &seg[1..])),
            (Some(p), Some(s)) if p == s => glob(&pat[1..], &seg[1..]),
            _ => false,
        }
    }

    proptest::proptest! {
        #[test]
        fn segment_matching_is_globbing(pat in "[ab*_]{0,7}", seg in "[ab_]{0,7}") {
            proptest::prop_assert_eq!(segment_matches(&pat, &seg), glob(pat.as_bytes(), seg.as_bytes()));
        }
    }

    #[test]
    fn ranges_refuse_zero_nan_and_huge_values() {
        let wd = at("sim.firmware.watchdog_timeout_s").unwrap();
        assert!(!wd.contains(0.0) && wd.contains(0.4) && !wd.contains(f64::NAN));
        let q = at("executor.log_queue_capacity").unwrap();
        assert!(!q.contains(1e12) && q.contains(8192.0));
        assert!(
            !at("controller.lqr-regulator.q_diag.0")
                .unwrap()
                .contains(1e308)
        );
        assert!(!at("supervisor.settle_sets").unwrap().contains(0.0));
        let p = at("executor.period_s").unwrap();
        assert_eq!(p.describe(), "0.001..=1 s");
        assert_eq!(
            at("robot.pendulum.mass_kg").unwrap().describe(),
            "(0, 1000] kg"
        );
    }

    #[test]
    fn check_names_the_dotted_path() {
        let none = toml::Value::Table(toml::Table::new());
        let v: toml::Value = toml::from_str("[run]\nx0 = [0.0, 0.0, 0.0, 3.0]\n").unwrap();
        let e = check(&v, &none).unwrap_err();
        assert_eq!(e.path, "run.x0.3");
        assert!(
            e.message.contains("-1.570796..=1.570796 rad"),
            "{}",
            e.message
        );
        // a field without a range: its default passes, any other value is refused
        let v: toml::Value = toml::from_str("[robot]\nshoe_size = 42\n").unwrap();
        assert!(
            check(&v, &none)
                .unwrap_err()
                .message
                .contains("no physical range")
        );
        assert!(check(&v, &v).is_ok());
        let other: toml::Value = toml::from_str("[robot]\nshoe_size = 43\n").unwrap();
        assert!(check(&other, &v).is_err());
    }

    #[test]
    fn lengths_compare_given_and_read() {
        let given: toml::Value = toml::from_str("x0 = [1, 2, 3, 4, 5]").unwrap();
        let read: toml::Value = toml::from_str("x0 = [1, 2, 3, 4]").unwrap();
        let e = check_lengths(&given, &read).unwrap_err();
        assert_eq!(e.path, "x0");
        assert_eq!(e.message, "has 5 values, expected 4");
        assert!(check_lengths(&read, &read).is_ok());
    }

    /// A value just outside each end of each range a library settings type carries: the
    /// configuration file refuses it, the type's own check refuses it, with the same message.
    #[test]
    fn library_ranges_refuse_as_the_file_does() {
        let defaults = super::super::Config::default_tree();
        let mut tried = 0;
        for b in TABLES[1..].iter().flat_map(|t| t.iter()) {
            let (table, key) = b.path.split_once('.').expect("table.key");
            let integer = defaults[table][key].is_integer();
            let outside = if integer {
                [b.lo - 1.0, b.hi + 1.0]
            } else {
                [
                    if b.lo_open { b.lo } else { b.lo.next_down() },
                    b.hi.next_up(),
                ]
            };
            for v in outside {
                let line = if integer {
                    format!("{key} = {}", v as i64)
                } else {
                    format!("{key} = {v:?}")
                };
                let mut t = defaults[table].as_table().cloned().expect("a table");
                t.insert(
                    key.into(),
                    toml::from_str::<toml::Table>(&line).expect(&line)[key].clone(),
                );
                let lib = match table {
                    "live" => t.try_into::<rmp_live::LiveSettings>().map(|s| s.check()),
                    _ => t.try_into::<rmp_ros2::Ros2Settings>().map(|s| s.check()),
                };
                let (field, message) = match lib {
                    Ok(Err(e)) => e,
                    other => panic!("{}: {line} not refused by the library: {other:?}", b.path),
                };
                assert_eq!(field, b.path);
                let file =
                    super::super::Config::from_toml_str(&format!("[{table}]\n{line}\n"), None)
                        .expect_err(&line)
                        .to_string();
                assert!(
                    file.contains(&message),
                    "{line}: file says {file}, library {message}"
                );
                tried += 1;
            }
        }
        assert_eq!(tried, 2 * (16 + 11));
    }
}
