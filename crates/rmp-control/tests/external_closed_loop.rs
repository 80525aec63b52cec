//! The `external` controller: standing still before any command, the velocity hold and the
//! timeout ramp, goal poses through the posture regulator (a unicycle, self-balance mode), and
//! tractor mode balancing the nonlinear model (4.4) while it follows the velocity.

use rmp_control::controller::Controller;
use rmp_control::external::{External, ExternalCommand, ExternalConfig, ExternalMode};
use rmp_control::observation::{Observation, VelocityCommand};
use rmp_control::{ControllerEvent, factory};
use rmp_model::{Dynamics, Parameters, Pose, State};

const DT: f64 = 0.01;

fn balance() -> External {
    External::new(
        ExternalConfig::default(),
        ExternalMode::Balance,
        &Parameters::rmp100(),
    )
    .unwrap()
}

fn velocity(v: f64, w: f64, t: f64) -> ExternalCommand {
    ExternalCommand::Velocity {
        command: VelocityCommand::new(v, w),
        received_s: t,
    }
}

#[test]
fn stands_still_before_any_command() {
    for mode in [ExternalMode::Balance, ExternalMode::Tractor] {
        let mut c = External::new(ExternalConfig::default(), mode, &Parameters::rmp100()).unwrap();
        for k in 0..300 {
            let cmd = c
                .step(&Observation::at_rest(k as f64 * DT, Pose::ORIGIN))
                .unwrap();
            assert_eq!(cmd, VelocityCommand::ZERO, "{mode:?} step {k}");
        }
    }
}

#[test]
fn velocity_is_held_for_the_timeout_then_ramped_to_zero_at_the_deceleration_limit() {
    let mut c = balance();
    let cfg = *c.config();
    assert_eq!(cfg.motor_timeout_s, 0.5);
    // Within the balance envelope's ramps in 0.25 s (0.51 m/s², 7.9 rad/s²).
    assert!(c.command(&velocity(0.1, 0.5, 0.0)));
    let mut prev = VelocityCommand::ZERO;
    let mut timeout_at = None;
    let mut zero_at = None;
    for k in 0..300 {
        let t = k as f64 * DT;
        let cmd = c.step(&Observation::at_rest(t, Pose::ORIGIN)).unwrap();
        let dv = (cmd.v_m_s - prev.v_m_s).abs();
        let dw = (cmd.omega_rad_s - prev.omega_rad_s).abs();
        // Never a jump: the rate limits hold on every step.
        assert!(
            dv <= cfg.limits.max_accel_m_s2 * DT + 1e-12,
            "t {t}: dv {dv}"
        );
        assert!(
            dw <= cfg.limits.max_yaw_accel_rad_s2 * DT + 1e-12,
            "t {t}: dw {dw}"
        );
        if (0.25..=0.5).contains(&t) {
            assert_eq!(cmd, VelocityCommand::new(0.1, 0.5), "held at t {t}");
        }
        if let Some(ControllerEvent::CommandTimeout { age_s, .. }) = c.take_event() {
            assert!(age_s > 0.5 && age_s <= 0.5 + DT + 1e-9, "{age_s}");
            timeout_at = Some(t);
        }
        if t > 0.5 + 1e-9 {
            // Past the timeout: at the timeout deceleration, not faster.
            assert!(dv <= cfg.timeout_decel_m_s2 * DT + 1e-12, "t {t}: dv {dv}");
            assert!(cmd.v_m_s <= prev.v_m_s);
        }
        if cmd == VelocityCommand::ZERO && zero_at.is_none() && t > 0.5 {
            zero_at = Some(t);
        }
        prev = cmd;
    }
    let timeout_at = timeout_at.expect("a timeout event");
    assert!((timeout_at - 0.51).abs() < 1e-9, "{timeout_at}");
    // The timeout ramp at min(1 m/s², the 0.51 m/s² limit) and 2 rad/s²: 0.1 m/s takes
    // 0.2 s, 0.5 rad/s 0.25 s.
    assert!(cfg.timeout_decel_m_s2 <= cfg.limits.max_accel_m_s2);
    let ramp = (0.1 / cfg.timeout_decel_m_s2).max(0.5 / cfg.timeout_turn_decel_rad_s2);
    let zero_at = zero_at.expect("reaches zero");
    assert!((zero_at - (0.5 + ramp)).abs() <= 0.021, "zero at {zero_at}");
}

#[test]
fn a_fresh_command_keeps_the_hold_and_a_newer_one_replaces_it() {
    let mut c = balance();
    for k in 0..200 {
        let t = k as f64 * DT;
        // a source at 20 Hz
        if k % 5 == 0 {
            let v = if t < 1.0 { 0.2 } else { -0.1 };
            assert!(c.command(&velocity(v, 0.0, t)));
        }
        let cmd = c.step(&Observation::at_rest(t, Pose::ORIGIN)).unwrap();
        if (0.5..1.0).contains(&t) {
            assert_eq!(cmd.v_m_s, 0.2, "t {t}");
        }
        // 0.3 m/s of change at 0.51 m/s².
        if t >= 1.7 {
            assert_eq!(cmd.v_m_s, -0.1, "t {t}");
        }
        assert!(c.take_event().is_none(), "no timeout at t {t}");
    }
}

#[test]
fn non_finite_commands_are_refused_and_change_nothing() {
    let mut c = balance();
    assert!(c.command(&velocity(0.1, 0.0, 0.0)));
    assert!(!c.command(&velocity(f64::NAN, 0.0, 0.0)));
    assert!(!c.command(&velocity(0.1, f64::INFINITY, 0.0)));
    assert!(!c.command(&velocity(0.1, 0.0, f64::NAN)));
    assert!(!c.command(&ExternalCommand::Goal {
        pose: Pose::new(f64::NAN, 0.0, 0.0)
    }));
    for k in 0..40 {
        c.step(&Observation::at_rest(k as f64 * DT, Pose::ORIGIN))
            .unwrap();
    }
    assert_eq!(c.reference().v_m_s, 0.1);
}

#[test]
fn magnitudes_are_clipped_to_the_limits() {
    let mut c = balance();
    assert!(c.command(&velocity(100.0, -100.0, 0.0)));
    let mut last = VelocityCommand::ZERO;
    for k in 0..50 {
        last = c
            .step(&Observation::at_rest(k as f64 * DT, Pose::ORIGIN))
            .unwrap();
    }
    // 0.5 s of a 0.5 s hold: rate limited (the balance envelope's 0.51 m/s², 7.9 rad/s²).
    let lim = c.config().limits;
    assert!(
        (last.v_m_s - 0.5 * lim.max_accel_m_s2).abs() < 0.01
            && last.omega_rad_s == -lim.max_omega_rad_s,
        "{last:?}"
    );
    for k in 50..500 {
        assert!(c.command(&velocity(100.0, -100.0, k as f64 * DT)));
        last = c
            .step(&Observation::at_rest(k as f64 * DT, Pose::ORIGIN))
            .unwrap();
    }
    // Up to the magnitude limits: the envelope of the robot, not the configured 2.8 m/s.
    assert_eq!(
        last,
        VelocityCommand::new(lim.max_v_m_s, -lim.max_omega_rad_s)
    );
}

/// A unicycle (4.2) driven by the controller, as the firmware's balance loop makes the robot.
fn drive_unicycle(
    c: &mut External,
    mut pose: Pose,
    seconds: f64,
) -> (Pose, Option<(f64, f64, f64)>) {
    let mut reached = None;
    let steps = (seconds / DT).round() as usize;
    for k in 0..steps {
        let t = k as f64 * DT;
        let mut obs = Observation::at_rest(t, pose);
        let cmd = c.step(&obs).unwrap();
        if let Some(ControllerEvent::GoalReached {
            distance_m,
            heading_error_rad,
            ..
        }) = c.take_event()
        {
            assert!(reached.is_none(), "reached once");
            reached = Some((t, distance_m, heading_error_rad));
        }
        obs.forward_velocity_m_s = cmd.v_m_s;
        pose.x_m += cmd.v_m_s * pose.theta_rad.cos() * DT;
        pose.y_m += cmd.v_m_s * pose.theta_rad.sin() * DT;
        pose.theta_rad += cmd.omega_rad_s * DT;
    }
    (pose, reached)
}

#[test]
fn reaches_a_goal_pose_heading_included_then_holds() {
    let mut c = balance();
    let goal = Pose::new(0.8, 0.3, 0.6);
    assert!(c.command(&ExternalCommand::Goal { pose: goal }));
    let (pose, reached) = drive_unicycle(&mut c, Pose::ORIGIN, 60.0);
    let (t, d, h) = reached.expect("goal reached");
    println!("goal reached at {t:.2} s: {d:.4} m, {h:.4} rad; final {pose:?}");
    assert!(d <= 0.05 && h.abs() <= 0.05, "{d} {h}");
    assert!(c.goal_reached());
    let rel = pose.relative_to(&goal);
    assert!(rel.x_m.hypot(rel.y_m) <= 0.05, "{rel:?}");
    assert!(rel.theta_rad.abs() <= 0.05, "{rel:?}");
    // Held: zero command at the end.
    assert_eq!(c.reference(), VelocityCommand::ZERO);
}

#[test]
fn a_velocity_replaces_a_goal() {
    let mut c = balance();
    assert!(c.command(&ExternalCommand::Goal {
        pose: Pose::new(2.0, 0.0, 0.0)
    }));
    let (pose, _) = drive_unicycle(&mut c, Pose::ORIGIN, 2.0);
    let mut last = VelocityCommand::ZERO;
    for k in 0..300 {
        let t = 2.0 + k as f64 * DT;
        if k % 10 == 0 {
            assert!(c.command(&velocity(-0.1, 0.0, t)));
        }
        last = c.step(&Observation::at_rest(t, pose)).unwrap();
    }
    assert_eq!(last.v_m_s, -0.1);
    assert!(!c.goal_reached());
}

fn observe(t: f64, z: &State) -> Observation {
    let mut obs = Observation::at_rest(t, Pose::new(0.0, 0.0, z[1]));
    obs.forward_displacement_m = z[0];
    obs.pitch_rad = z[2];
    obs.forward_velocity_m_s = z[3];
    obs.yaw_rate_rad_s = z[4];
    obs.pitch_rate_rad_s = z[5];
    obs
}

#[test]
fn tractor_mode_balances_and_follows_the_velocity_then_stands_still() {
    let p = Parameters::rmp100();
    let mut c = External::new(ExternalConfig::default(), ExternalMode::Tractor, &p).unwrap();
    let plant = Dynamics::rmp100();
    // From 2° of pitch (the HIL tractor case's start).
    let mut z = State::from_column_slice(&[0.0, 0.0, 2f64.to_radians(), 0.0, 0.0, 0.0]);
    let mut max_pitch_late = 0.0f64;
    let mut v_at_6 = 0.0;
    let mut x_at_8 = 0.0;
    for k in 0..(20.0 / DT) as usize {
        let t = k as f64 * DT;
        // 0.3 m/s and 0.2 rad/s at 20 Hz from t = 2 s to 8 s, then silence.
        if (2.0..8.0).contains(&t) && k % 5 == 0 {
            assert!(c.command(&velocity(0.3, 0.2, t)));
        }
        let cmd = c.step(&observe(t, &z)).unwrap();
        assert!(cmd.v_m_s.abs() <= 2.8 && cmd.omega_rad_s.abs() <= 2.5);
        let tau = c.torque_nm();
        z = plant.rk4_step(&z, &nalgebra::Vector2::new(tau[0], tau[1]), DT);
        assert!(z.iter().all(|v| v.is_finite()));
        if t > 1.0 {
            max_pitch_late = max_pitch_late.max(z[2].abs());
        }
        if (t - 6.0).abs() < 1e-9 {
            v_at_6 = z[3];
            assert!((z[4] - 0.2).abs() < 0.03, "yaw rate {}", z[4]);
        }
        if (t - 8.0).abs() < 1e-9 {
            x_at_8 = z[0];
        }
    }
    println!(
        "tractor: v(6 s) = {v_at_6:.3} m/s, x(8 s) = {x_at_8:.3} m, x(20 s) = {:.3} m, v(20 s) = {:.4}, max |α| after 1 s {:.3}°",
        z[0],
        z[3],
        max_pitch_late.to_degrees()
    );
    // Measured: 0.336 m/s at 6 s (the LQR's velocity error oscillates), 1.80 m by 8 s, 4.9°
    // of lean while it starts and stops at the reference's 5 m/s².
    assert!((v_at_6 - 0.3).abs() < 0.05, "follows 0.3 m/s: {v_at_6}");
    assert!(x_at_8 > 1.4, "moved: {x_at_8}");
    assert!(max_pitch_late < 8f64.to_radians(), "upright");
    // Stands still after the timeout and ramp, upright.
    assert!(z[3].abs() < 0.01 && z[4].abs() < 0.01, "{z:?}");
    assert!(z[2].abs() < 0.2f64.to_radians(), "{z:?}");
}

#[test]
fn built_in_controllers_refuse_outside_commands() {
    let p = Parameters::rmp100();
    for name in factory::CONTROLLER_NAMES {
        let mut c = factory::build(name, None, &p).unwrap();
        let accepted = c.command(&velocity(0.2, 0.0, 0.0));
        assert_eq!(accepted, *name == "external", "{name}");
    }
    let mut c = factory::build_external(None, &p, ExternalMode::Tractor).unwrap();
    assert_eq!(c.name(), "external");
    assert!(c.command(&velocity(0.2, 0.0, 0.0)));
}

#[test]
fn config_errors_name_the_field() {
    let p = Parameters::rmp100();
    let err = factory::build("external", Some("motor_timeout_s = 0.0"), &p)
        .err()
        .expect("must fail");
    assert!(
        err.to_string().contains("external.motor_timeout_s"),
        "{err}"
    );
    let err = factory::build("external", Some("goal_tolerance_rad = -1.0"), &p)
        .err()
        .expect("must fail");
    assert!(
        err.to_string().contains("external.goal_tolerance_rad"),
        "{err}"
    );
    let err = factory::build("external", Some("[regulator]\nkp1 = -1.0"), &p)
        .err()
        .expect("must fail");
    assert!(err.to_string().contains("external.regulator.kp1"), "{err}");
}

/// The hold time may be shortened at run time, never lengthened past the configured one (a
/// longer hold keeps a quiet source's last command and the arbiter's lock-out longer).
#[test]
fn the_hold_time_is_set_only_down_from_the_configured_one() {
    let mut c = balance();
    let configured = c.command_timeout_s().unwrap();
    assert!(!c.set_command_timeout_s(configured + 0.1));
    assert!(!c.set_command_timeout_s(60.0));
    assert!(!c.set_command_timeout_s(0.0) && !c.set_command_timeout_s(f64::NAN));
    assert_eq!(c.command_timeout_s(), Some(configured));
    assert!(c.set_command_timeout_s(0.5 * configured));
    assert_eq!(c.command_timeout_s(), Some(0.5 * configured));
    // Back up to the configured one, not past it.
    assert!(c.set_command_timeout_s(configured));
    assert!(!c.set_command_timeout_s(configured * 1.01));
}
