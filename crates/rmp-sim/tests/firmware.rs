//! Every firmware rule at the CAN boundary: frames in (0x413, 0x412), frames out (0x400–0x407,
//! 0x680), decoded with rmp-can.
// Tests build configs by mutating the documented defaults, which reads best here.
#![allow(clippy::field_reassign_with_default)]

mod common;
use common::{CYCLE_NS, Host};
use rmp_can::{
    BalanceLockout, ConfigCommand, GainSchedule, ModeRequest, OperationalMode, RawFrame,
    ResetIntegrators, Scale16, Scale256, StatusAssembler, StatusWord1, StatusWord2,
};
use rmp_sim::{ReceiveError, Reception, SimConfig};

fn tractor() -> Host {
    Host::new(SimConfig::default(), 1)
}

fn balance_request(h: &Host) -> RawFrame {
    h.config_command(ConfigCommand::OperationalMode(ModeRequest::Balance))
}

#[test]
fn status_set_every_10_ms_in_order() {
    let mut h = tractor();
    let stop = h.command(0.0, 0.0);
    let mut assembler = StatusAssembler::new(h.platform);
    let mut last_servo = None;
    for k in 1..=200u64 {
        let c = h.cycle(&[stop]);
        assert_eq!(
            c.ids(),
            vec![
                0x400, 0x401, 0x402, 0x403, 0x404, 0x405, 0x406, 0x407, 0x680
            ]
        );
        assert!(c.at_ns.iter().all(|&t| t == k * CYCLE_NS));
        assert_eq!(c.decode_errors, 0);
        assert!(c.frames.iter().all(|f| f.dlc() == 8));
        let servo = c.wheels.unwrap().servo_frames;
        if let Some(prev) = last_servo {
            assert_eq!(servo, u16::wrapping_add(prev, 1));
        }
        last_servo = Some(servo);
        let mut completed = 0;
        for f in &c.frames {
            let p = assembler.push(f);
            assert_eq!(p.event, None, "cycle {k}: {:?}", p.event);
            completed += usize::from(p.status.is_some());
        }
        assert_eq!(completed, 1);
    }
}

/// A real-time driver with nothing queued sleeps until `next_status_ns`: the next multiple of
/// the status period after the present, and nothing is queued before it.
#[test]
fn next_status_is_the_next_period_boundary() {
    let mut h = tractor();
    // Each turn starts on a boundary (the last turn's set) and moves within the period.
    for offset_ns in [1, 4_999_999, 9_999_999, 0, 5_000_000] {
        let t_ns = h.sim.now_ns() + offset_ns;
        h.sim.advance_to_ns(t_ns).unwrap();
        while h.sim.poll_transmit().is_some() {}
        let due = h.sim.next_status_ns();
        assert_eq!(due, (t_ns / CYCLE_NS + 1) * CYCLE_NS, "at {t_ns} ns");
        assert_eq!(h.sim.next_transmit_ns(), None, "at {t_ns} ns");
        h.sim.advance_to_ns(due - 1).unwrap();
        assert_eq!(
            h.sim.next_transmit_ns(),
            None,
            "a set queued before {due} ns"
        );
        h.sim.advance_to_ns(due).unwrap();
        assert_eq!(h.sim.next_transmit_ns(), Some(due));
    }
}

#[test]
fn frames_carry_quantised_truth() {
    let mut config = SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    let mut h = Host::new(config, 1);
    let cmd = h.command(0.4, 0.3);
    for _ in 0..150 {
        let c = h.cycle(&[cmd]);
        let t = h.sim.truth();
        let p = &h.platform;
        let pr = c.pitch_roll.unwrap();
        assert_eq!(
            pr.pitch_counts,
            (t.pitch_rad.to_degrees() * 7.8).round() as i16
        );
        assert_eq!(
            pr.pitch_rate_counts,
            (t.pitch_rate_rad_s.to_degrees() * 7.8).round() as i16
        );
        let w = c.wheels.unwrap();
        assert_eq!(
            w.left_wheel_velocity_counts,
            (t.wheel_velocity_m_s[0] * 401.0).round() as i16
        );
        assert_eq!(
            w.right_wheel_velocity_counts,
            (t.wheel_velocity_m_s[1] * 401.0).round() as i16
        );
        // Yaw rate is clockwise-positive on the wire (docs/protocol.md): the SI accessor undoes it.
        assert_eq!(
            w.yaw_rate_counts,
            -(t.yaw_rate_rad_s.to_degrees() * 7.8).round() as i16
        );
        let half_count = (0.5 / 7.8f64).to_radians();
        assert!((w.yaw_rate_rad_s(p) - t.yaw_rate_rad_s).abs() <= half_count + 1e-12);
        let d = c.displacement.unwrap();
        let r = h.sim.config().robot.wheel_radius_m;
        assert_eq!(
            d.left_wheel_counts,
            (t.wheel_angle_rad[0] * r * 40181.0).round() as i32
        );
        let fy = c.fore_aft_yaw.unwrap();
        assert_eq!(fy.fore_aft_counts, (t.forward_m * 40181.0).round() as i32);
        let yaw_counts =
            -(t.pose.theta_rad * 117031.0 / (2.0 * std::f64::consts::PI)).round() as i32;
        assert!(
            (fy.yaw_counts - yaw_counts).abs() <= 1,
            "{} vs {yaw_counts}",
            fy.yaw_counts
        );
        let tq = c.torque.unwrap();
        assert_eq!(
            tq.left_motor_torque_counts,
            (t.wheel_torque_nm[0] / 24.0 * 1463.0).round() as i16
        );
        let mb = c.mode.unwrap();
        assert_eq!(mb.operational_mode(), Some(OperationalMode::Balance));
        assert!((mb.powerbase_battery_v(p) - 73.6).abs() < 0.25);
        assert!((mb.ui_battery_v(p) - 7.2).abs() < 0.0125);
        let e = c.echo.unwrap();
        assert_eq!(e.velocity_command_counts, (0.4f64 * 401.0).round() as i16);
        assert!((e.turn_command_rad_s(p) - 0.3).abs() < 1.0 / 413.0);
    }
}

#[test]
fn command_count_limits() {
    let mut h = tractor();
    // 2000 velocity counts (5 m/s) and 2000 turn counts exceed ±1176 / ±1024.
    let mut p = [0u8; 8];
    p[0..2].copy_from_slice(&2000i16.to_be_bytes());
    let over = RawFrame::new(0x413, &p).unwrap();
    let c = h.run(300, &[over]).pop().unwrap();
    assert_eq!(c.echo.unwrap().velocity_command_counts, 1176);
    let v = c.velocity_m_s(&h.platform);
    assert!((v - 1176.0 / 401.0).abs() < 0.03, "{v}");
    let mut p = [0u8; 8];
    p[2..4].copy_from_slice(&(-2000i16).to_be_bytes());
    let over_turn = RawFrame::new(0x413, &p).unwrap();
    let c = h.run(200, &[over_turn]).pop().unwrap();
    assert_eq!(c.echo.unwrap().turn_command_counts, -1024);
    let w = h.sim.truth().yaw_rate_rad_s;
    // −1024 wire counts, clockwise positive on the wire: +1024/413.6755 rad/s counter-clockwise.
    assert!((w - 1024.0 / 413.6755).abs() < 0.05, "{w}");
}

#[test]
fn velocity_and_turn_scale_factors() {
    let mut h = tractor();
    let half = Scale16::new(8).unwrap();
    h.cycle(&[h.config_command(ConfigCommand::MaxVelocityScale(half))]);
    h.cycle(&[h.config_command(ConfigCommand::MaxTurnRateScale(Scale16::new(4).unwrap()))]);
    let cmd = h.command(1.0, 1.0);
    h.run(300, &[cmd]);
    let t = h.sim.truth();
    assert!((t.velocity_m_s - 0.5).abs() < 0.02, "{}", t.velocity_m_s);
    assert!(
        (t.yaw_rate_rad_s - 0.25).abs() < 0.02,
        "{}",
        t.yaw_rate_rad_s
    );
    // Scale 0 stops the robot and reports "speed limited to 0 mph"; ≤ 4 mph is flagged too.
    let c = h.cycle(&[h.config_command(ConfigCommand::MaxVelocityScale(Scale16::new(0).unwrap()))]);
    assert!(c.cu().status_word1.contains(StatusWord1::SPEED_LIMIT_0_MPH));
    let c = h.cycle(&[h.config_command(ConfigCommand::MaxVelocityScale(Scale16::new(8).unwrap()))]);
    assert!(c.cu().status_word1.contains(StatusWord1::SPEED_LIMIT_4_MPH));
    let c = h.cycle(&[h.config_command(ConfigCommand::MaxVelocityScale(Scale16::FULL))]);
    assert!(
        !c.cu()
            .status_word1
            .intersects(StatusWord1::SPEED_LIMIT_0_MPH | StatusWord1::SPEED_LIMIT_4_MPH)
    );
}

#[test]
fn acceleration_scale_limits_the_ramp() {
    for (sixteenths, accel) in [(16u16, 2.0), (4, 0.5)] {
        let mut h = tractor();
        h.cycle(&[h.config_command(ConfigCommand::MaxAccelerationScale(
            Scale16::new(sixteenths).unwrap(),
        ))]);
        let cmd = h.command(2.0, 0.0);
        h.run(50, &[cmd]);
        let (sp, _) = h.sim.truth().setpoint;
        // 0.5 s of ramp (the command acts from the first step after it arrived).
        assert!((sp - accel * 0.5).abs() < 0.02, "{sixteenths}: {sp}");
        let v = h.sim.truth().velocity_m_s;
        assert!((v - accel * 0.5).abs() < 0.1, "{sixteenths}: {v}");
    }
}

#[test]
fn current_limit_scale_saturates_motor_torque() {
    let mut h = tractor();
    h.cycle(&[h.config_command(ConfigCommand::CurrentLimitScale(Scale256::new(64).unwrap()))]);
    let cmd = h.command(2.5, 0.0);
    let limit_counts = (90.72 / 4.0 / 24.0 * 1463.0f64).round() as i16;
    let mut max = 0i16;
    for c in h.run(100, &[cmd]) {
        let t = c.torque.unwrap();
        max = max
            .max(t.left_motor_torque_counts.abs())
            .max(t.right_motor_torque_counts.abs());
    }
    assert_eq!(max, limit_counts, "saturated at a quarter of 70 A");
    // Full current: the same step reaches a higher torque.
    let mut h = tractor();
    let mut max_full = 0i16;
    for c in h.run(100, &[cmd]) {
        max_full = max_full.max(c.torque.unwrap().left_motor_torque_counts.abs());
    }
    assert!(max_full > limit_counts);
    assert!(max_full <= (3.78f64 * 1463.0).round() as i16);
}

#[test]
fn gain_schedule_is_reported_and_balances() {
    for g in [GainSchedule::Light, GainSchedule::Tall, GainSchedule::Heavy] {
        let mut h = Host::default_balance();
        let c = h.cycle(&[h.config_command(ConfigCommand::GainSchedule(g))]);
        assert_eq!(c.mode.unwrap().gain_schedule(), Some(g));
        let cmd = h.command(0.3, 0.0);
        let mut max_pitch = 0.0f64;
        for c in h.run(300, &[cmd]) {
            assert!(c.cu().balance_mode());
            max_pitch = max_pitch.max(c.pitch_rad(&h.platform).abs());
        }
        assert!(max_pitch < 10f64.to_radians(), "{g:?}: {max_pitch}");
    }
}

#[test]
fn balance_lockout_refuses_balance_mode() {
    let mut h = tractor();
    h.cycle(&[h.config_command(ConfigCommand::BalanceLockout(BalanceLockout::LockedOut))]);
    let c = h.cycle(&[balance_request(&h)]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Tractor)
    );
    assert!(!c.cu().balance_mode());
    h.cycle(&[h.config_command(ConfigCommand::BalanceLockout(BalanceLockout::Allowed))]);
    let c = h.cycle(&[balance_request(&h)]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Balance)
    );
    assert!(c.cu().balance_mode());
    assert!(c.cu().motors_enabled());
}

#[test]
fn balance_engages_only_within_five_degrees() {
    // Resting on the front support (≈ 15°): refused.
    let mut config = SimConfig::default();
    config.initial.pitch_rad = 0.2;
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let c = h.run(100, &[stop]).pop().unwrap();
    assert!(h.sim.truth().in_contact);
    assert!(c.pitch_rad(&h.platform) > 5f64.to_radians());
    let c = h.cycle(&[balance_request(&h)]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Tractor)
    );
    // Upright (4°): engages, and the body comes upright.
    let mut config = SimConfig::default();
    config.initial.pitch_rad = 4f64.to_radians();
    let mut h = Host::new(config, 1);
    let c = h.cycle(&[balance_request(&h)]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Balance)
    );
    let c = h.run(300, &[stop]).pop().unwrap();
    assert!(c.pitch_rad(&h.platform).abs() < 0.5f64.to_radians());
    // Back to tractor on request.
    let c = h.cycle(&[h.config_command(ConfigCommand::OperationalMode(ModeRequest::Tractor))]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Tractor)
    );
    assert!(!c.cu().balance_mode());
}

#[test]
fn tractor_with_zero_command_falls_onto_the_support() {
    let mut config = SimConfig::default();
    config.initial.pitch_rad = 0.01;
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let c = h.run(300, &[stop]).pop().unwrap();
    let t = h.sim.truth();
    assert!(t.in_contact);
    assert!((t.pitch_rad - 0.26).abs() < 0.005, "{}", t.pitch_rad);
    assert!(t.pitch_rate_rad_s.abs() < 1e-3);
    assert!(c.cu().motors_enabled());
    assert!((c.pitch_rad(&h.platform) - 0.26).abs() < 0.005);
}

#[test]
fn watchdog_holds_then_zeroes() {
    let mut h = tractor();
    let go = h.command(1.0, 0.0);
    h.run(200, &[go]);
    assert!((h.sim.truth().velocity_m_s - 1.0).abs() < 0.02);
    // Commands stop. Held for 0.4 s: echo still shows the command, speed still 1 m/s.
    let cycles = h.run(39, &[]);
    assert!(
        cycles
            .iter()
            .all(|c| c.echo.unwrap().velocity_command_counts == 401)
    );
    assert!((h.sim.truth().velocity_m_s - 1.0).abs() < 0.02);
    let c = h.run(2, &[]).pop().unwrap();
    assert_eq!(c.echo.unwrap().velocity_command_counts, 0);
    // Then ramped to zero (2 m/s² → 0.5 s) and stopped.
    let c = h.run(200, &[]).pop().unwrap();
    assert!(
        c.velocity_m_s(&h.platform).abs() < 0.01,
        "{:?} {:?}",
        c.velocity_m_s(&h.platform),
        h.sim.truth()
    );
    // A new command resumes motion.
    h.run(100, &[go]);
    assert!((h.sim.truth().velocity_m_s - 1.0).abs() < 0.05);
}

#[test]
fn watchdog_stop_fault_keeps_the_last_command() {
    let mut config = SimConfig::default();
    config.faults = vec!["watchdog-stop@1.5".into()];
    let mut h = Host::new(config, 1);
    let go = h.command(0.5, 0.0);
    h.run(200, &[go]);
    let c = h.run(200, &[]).pop().unwrap();
    assert_eq!(
        c.echo.unwrap().velocity_command_counts,
        (0.5f64 * 401.0).round() as i16
    );
    assert!((h.sim.truth().velocity_m_s - 0.5).abs() < 0.02);
}

#[test]
fn integrator_resets_each_bit() {
    let bits = [
        ResetIntegrators::RIGHT_WHEEL,
        ResetIntegrators::LEFT_WHEEL,
        ResetIntegrators::YAW,
        ResetIntegrators::FORE_AFT,
    ];
    for bit in bits {
        let mut h = tractor();
        let go = h.command(1.0, 0.5);
        let before = h.run(100, &[go]).pop().unwrap();
        let read = |c: &common::Cycle| {
            let d = c.displacement.unwrap();
            let f = c.fore_aft_yaw.unwrap();
            [
                d.right_wheel_counts,
                d.left_wheel_counts,
                f.yaw_counts,
                f.fore_aft_counts,
            ]
        };
        let b = read(&before);
        assert!(b.iter().all(|&x| x.abs() > 1000), "{b:?}");
        // The reset rides on a command frame; its effect shows in the next set.
        let reset = rmp_can::Command::new(1.0, 0.5)
            .with_config(ConfigCommand::ResetIntegrators(bit))
            .encode(&h.platform)
            .to_raw();
        let after = read(&h.cycle(&[reset]));
        for (i, b2) in bits.iter().enumerate() {
            if *b2 == bit {
                // Only 10 ms of motion since the reset.
                assert!(
                    after[i].abs() < b[i].abs() / 50,
                    "{bit:?}: {after:?} vs {b:?}"
                );
            } else {
                assert!(after[i].abs() > b[i].abs(), "{bit:?}: {after:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn shutdown_cuts_power_and_a_balancing_robot_falls() {
    // A noise-free plant balanced at exactly zero would stay up forever; a real IMU is noisy.
    let mut config = SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.noise.pitch.std_dev = 0.002;
    config.noise.pitch_rate.std_dev = 0.005;
    let mut h = Host::new(config, 5);
    let stop = h.command(0.0, 0.0);
    h.run(100, &[stop]);
    assert!(h.sim.truth().pitch_rad.abs() < 0.01);
    let shutdown = RawFrame::new(0x412, &[]).unwrap();
    assert_eq!(h.sim.receive(&shutdown), Ok(Reception::Shutdown));
    let c = h.run(300, &[stop]).pop().unwrap();
    let cu = c.cu();
    assert!(!cu.motors_enabled());
    assert!(!cu.balance_mode());
    assert!(cu.status_word1.contains(StatusWord1::SAFETY_SHUTDOWN_2));
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Disabled)
    );
    assert_eq!(c.torque.unwrap().left_motor_torque_counts, 0);
    let t = h.sim.truth();
    assert!(t.in_contact, "fell onto the support: {}", t.pitch_rad);
    assert!(t.pitch_rad.abs() > 0.25);
    // Commands do nothing until the UI's motor button.
    let c = h.run(50, &[balance_request(&h)]).pop().unwrap();
    assert!(!c.cu().motors_enabled());
    h.sim.enable_motors();
    let c = h.cycle(&[stop]);
    assert!(c.cu().motors_enabled());
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Tractor)
    );
}

#[test]
fn power_down_mode_command() {
    let mut h = Host::default_balance();
    let c = h.cycle(&[h.config_command(ConfigCommand::OperationalMode(ModeRequest::PowerDown))]);
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::PowerDown)
    );
    assert!(!c.cu().motors_enabled());
}

#[test]
fn pitch_beyond_45_degrees_trips() {
    let mut config = SimConfig::default();
    config.support.sides = rmp_sim::plant::SupportSides::None;
    config.initial.pitch_rad = 0.05;
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let mut tripped_at = None;
    for k in 0..300 {
        let c = h.cycle(&[stop]);
        let pitch = c.pitch_rad(&h.platform);
        if !c.cu().motors_enabled() && tripped_at.is_none() {
            tripped_at = Some(k);
            assert!(
                pitch > 45f64.to_radians(),
                "tripped at {}°",
                pitch.to_degrees()
            );
            assert!(
                pitch < 50f64.to_radians(),
                "tripped late at {}°",
                pitch.to_degrees()
            );
            let cu = c.cu();
            assert!(cu.status_word1.contains(StatusWord1::SAFETY_SHUTDOWN_1));
            assert!(
                cu.status_word2
                    .contains(StatusWord2::PITCH_LIMIT_A | StatusWord2::PITCH_LIMIT_B)
            );
        }
        if tripped_at.is_none() {
            assert!(pitch <= 45.2f64.to_radians());
        }
    }
    assert!(tripped_at.is_some());
    // It ends on the floor, motors still off.
    let t = h.sim.truth();
    assert!(t.in_contact && !t.motors_on);
}

#[test]
fn roll_beyond_60_degrees_trips() {
    let mut config = SimConfig::default();
    // The plant is planar: a biased roll sensor is how roll exceeds 60° here.
    config.faults = vec!["bias:roll@0.5=1.1".into()];
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(100, &[stop]);
    assert!(cycles[40].cu().motors_enabled());
    let c = &cycles[99];
    assert!(c.pitch_roll.unwrap().roll_rad(&h.platform) > 60f64.to_radians());
    assert!(!c.cu().motors_enabled());
    assert!(
        c.cu()
            .status_word2
            .contains(StatusWord2::ROLL_LIMIT_A | StatusWord2::ROLL_LIMIT_B)
    );
}

#[test]
fn estop_cuts_power() {
    let mut config = SimConfig::default();
    config.faults = vec!["estop@0.3".into()];
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(50, &[stop]);
    assert!(cycles[20].cu().motors_enabled());
    assert!(cycles[40].cu().estop_open());
    assert!(!cycles[40].cu().motors_enabled());
}

#[test]
fn large_position_error_drops_to_tractor() {
    let mut config = SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.firmware.position_error_limit_m = 0.05;
    config.faults = vec!["impulse@0.5=60".into()];
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(200, &[stop]);
    assert!(cycles[40].cu().balance_mode());
    let c = &cycles[199];
    assert!(!c.cu().balance_mode());
    assert!(
        c.cu()
            .status_word2
            .contains(StatusWord2::POSITION_ERROR_A | StatusWord2::POSITION_ERROR_B)
    );
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(OperationalMode::Tractor)
    );
}

#[test]
fn max_velocity_exceeded_is_flagged() {
    let mut h = tractor();
    let fast = h.command(2.9, 0.0);
    let c = h.run(300, &[fast]).pop().unwrap();
    assert!(c.velocity_m_s(&h.platform) > 2.78);
    assert!(
        c.cu()
            .status_word2
            .contains(StatusWord2::MAX_VELOCITY_A | StatusWord2::MAX_VELOCITY_B)
    );
    let c = h.run(300, &[h.command(1.0, 0.0)]).pop().unwrap();
    assert!(!c.cu().status_word2.intersects(StatusWord2::MAX_VELOCITY_A));
}

#[test]
fn malformed_commands_are_typed_errors() {
    let mut h = tractor();
    let go = h.command(1.0, 0.0);
    h.run(100, &[go]);
    // DLC 4: ignored, the watchdog is not fed.
    let short = RawFrame::new(0x413, &[0, 100, 0, 0]).unwrap();
    assert!(matches!(
        h.sim.receive(&short),
        Err(ReceiveError::Malformed(_))
    ));
    // Unknown configuration id 99: motion applied, configuration rejected.
    let mut p = [0u8; 8];
    p[0..2].copy_from_slice(&200i16.to_be_bytes());
    p[4..6].copy_from_slice(&99u16.to_be_bytes());
    let bad_config = RawFrame::new(0x413, &p).unwrap();
    assert!(matches!(
        h.sim.receive(&bad_config),
        Err(ReceiveError::ConfigRejected(_))
    ));
    let c = h.cycle(&[]);
    assert_eq!(c.echo.unwrap().velocity_command_counts, 200);
    // Only short frames from now on: the watchdog expires.
    let c = h.run(60, &[short]).pop().unwrap();
    assert_eq!(c.echo.unwrap().velocity_command_counts, 0);
    // Other ids are ignored.
    let other = RawFrame::new(0x123, &[1, 2]).unwrap();
    assert_eq!(h.sim.receive(&other), Ok(Reception::Ignored));
    let s = h.sim.stats();
    assert_eq!(s.malformed_frames, 61);
    assert_eq!(s.config_rejected, 1);
    assert_eq!(s.ignored_frames, 1);
}

#[test]
fn sensor_delay_of_whole_cycles() {
    let mut config = SimConfig::default();
    config.sensor_delay_cycles = 3;
    config.initial.pitch_rad = 0.02;
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let mut truth_pitch = Vec::new();
    let mut reported = Vec::new();
    for _ in 0..60 {
        let c = h.cycle(&[stop]);
        truth_pitch.push((h.sim.truth().pitch_rad.to_degrees() * 7.8).round() as i16);
        reported.push(c.pitch_roll.unwrap().pitch_counts);
    }
    for k in 3..60 {
        assert_eq!(reported[k], truth_pitch[k - 3], "cycle {k}");
    }
}
