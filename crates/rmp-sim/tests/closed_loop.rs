//! Closed loops through the CAN boundary with rmp-control's controllers (dev-dependency only):
//! the host sees only quantised frames, as on the real robot.
#![allow(clippy::field_reassign_with_default)]

use rmp_can::{Command, RawFrame, RmpStatus, StatusAssembler};
use rmp_control::{Observation, VelocityCommand};
use rmp_model::Pose;
use rmp_sim::{SimConfig, Simulator, TxItem};

fn observation(t_s: f64, s: &RmpStatus) -> Observation {
    Observation {
        time_s: t_s,
        pose: Pose::new(s.fore_aft_displacement_m, 0.0, s.yaw_displacement_rad),
        forward_velocity_m_s: s.forward_velocity_m_s(),
        yaw_rate_rad_s: s.yaw_rate_rad_s,
        pitch_rad: s.pitch_rad,
        pitch_rate_rad_s: s.pitch_rate_rad_s,
        left_wheel_velocity_m_s: s.left_wheel_velocity_m_s,
        right_wheel_velocity_m_s: s.right_wheel_velocity_m_s,
        forward_displacement_m: s.fore_aft_displacement_m,
    }
}

/// The thesis' chapter 7 experiment: tractor mode, the host's LQR balances the body from
/// α(0) = 2° through velocity commands (7.2) that the firmware's wheel servos track.
#[test]
fn host_lqr_balances_in_tractor_mode() {
    let mut config = SimConfig::default();
    config.initial.pitch_rad = 0.0349;
    config.initial.heading_rad = 0.0174;
    let mut sim = Simulator::new(config, 1).unwrap();
    let platform = *sim.platform();
    let params = sim.config().robot;
    let mut ctl = rmp_control::factory::build("lqr-regulator", None, &params).unwrap();
    let mut assembler = StatusAssembler::new(platform);
    let mut cmd: Option<RawFrame> = None;
    let mut max_late_pitch = 0.0f64;
    for k in 1..=2000u64 {
        if let Some(c) = cmd {
            sim.receive(&c).unwrap();
        }
        sim.advance_to_ns(k * 10_000_000).unwrap();
        while let Some(tx) = sim.poll_transmit() {
            if let TxItem::Frame(f) = tx.item
                && let Some(s) = assembler.push(&f).status
            {
                let obs = observation(tx.at_s(), &s);
                let VelocityCommand { v_m_s, omega_rad_s } =
                    ctl.step(&obs).unwrap_or(VelocityCommand::ZERO);
                cmd = Some(Command::new(v_m_s, omega_rad_s).encode(&platform).to_raw());
            }
        }
        let t = sim.truth();
        assert!(
            !t.in_contact,
            "fell onto the support at {} s",
            k as f64 / 100.0
        );
        if k > 1000 {
            max_late_pitch = max_late_pitch.max(t.pitch_rad.abs());
        }
    }
    let t = sim.truth();
    println!(
        "tractor LQR: max |pitch| over 10–20 s {:.3}°, x {:.3} m, heading {:.4} rad",
        max_late_pitch.to_degrees(),
        t.forward_m,
        t.pose.theta_rad
    );
    assert!(max_late_pitch < 1f64.to_radians());
}
