//! The `hand:` faults: an operator tilting, rolling and turning the robot (what `rmp bringup`
//! asks for), with the motors off.

use rmp_sim::{SimConfig, Simulator};

fn sim(faults: &str) -> Simulator {
    let mut cfg = SimConfig::default();
    cfg.firmware.motors_enabled = false;
    cfg.faults = vec![faults.to_string()];
    Simulator::new(cfg, 1).expect("valid config")
}

#[test]
fn tilt_goes_forward_and_back_and_leaves_the_body_at_rest() {
    let mut s = sim("hand:tilt@1+2=0.15");
    s.advance_to(1.5).unwrap();
    let t = s.truth();
    // sin²(π/4) = 0.5: half the amount, rising (rate = 0.15·π/2·sin(π/2)).
    assert!((t.pitch_rad - 0.075).abs() < 1e-9, "{}", t.pitch_rad);
    assert!((t.pitch_rate_rad_s - 0.15 * std::f64::consts::PI / 2.0).abs() < 1e-9);
    s.advance_to(2.0).unwrap();
    assert!((s.truth().pitch_rad - 0.15).abs() < 1e-9);
    s.advance_to(5.0).unwrap();
    let t = s.truth();
    assert_eq!(
        (t.pitch_rad, t.pitch_rate_rad_s, t.velocity_m_s),
        (0.0, 0.0, 0.0)
    );
    assert_eq!((t.pose.x_m, t.pose.theta_rad), (0.0, 0.0));
}

#[test]
fn roll_moves_both_wheels_forward_by_the_amount() {
    let mut s = sim("hand:roll@1+2=0.5");
    s.advance_to(2.0).unwrap();
    let t = s.truth();
    assert!((t.forward_m - 0.25).abs() < 1e-9);
    assert!(t.wheel_velocity_m_s[0] > 0.39 && t.wheel_velocity_m_s[1] > 0.39);
    s.advance_to(4.0).unwrap();
    let t = s.truth();
    assert!((t.forward_m - 0.5).abs() < 1e-12 && (t.pose.x_m - 0.5).abs() < 1e-12);
    assert_eq!((t.velocity_m_s, t.pitch_rad), (0.0, 0.0));
}

#[test]
fn turn_left_turns_counter_clockwise_in_place() {
    let mut s = sim("hand:turn@1+2=1.5");
    s.advance_to(2.0).unwrap();
    let t = s.truth();
    assert!(t.yaw_rate_rad_s > 1.1, "{}", t.yaw_rate_rad_s);
    // Left wheel backward, right wheel forward.
    assert!(t.wheel_velocity_m_s[0] < -0.2 && t.wheel_velocity_m_s[1] > 0.2);
    s.advance_to(4.0).unwrap();
    let t = s.truth();
    assert!((t.pose.theta_rad - 1.5).abs() < 1e-12);
    assert_eq!((t.pose.x_m, t.yaw_rate_rad_s), (0.0, 0.0));
}
