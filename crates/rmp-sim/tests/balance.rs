//! Balance mode at the CAN boundary: standing still, following a 0.5 m/s step, and the
//! non-minimum-phase coupling that perturbs the unicycle motion (thesis chapter 6).
// Tests build configs by mutating the documented defaults, which reads best here.
#![allow(clippy::field_reassign_with_default)]

mod common;
use common::Host;

#[test]
fn stands_within_one_degree() {
    let mut config = rmp_sim::SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.initial.pitch_rad = 3f64.to_radians();
    let mut h = Host::new(config, 3);
    let stop = h.command(0.0, 0.0);
    let mut max_after = 0.0f64;
    for k in 0..1000 {
        let c = h.cycle(&[stop]);
        assert!(c.cu().balance_mode(), "cycle {k}: left balance mode");
        let p = c.pitch_rad(&h.platform).to_degrees();
        if k >= 200 {
            max_after = max_after.max(p.abs());
        }
    }
    println!("standing: max |pitch| after 2 s = {max_after:.3} deg");
    assert!(max_after <= 1.0, "{max_after}");
}

#[test]
fn follows_half_metre_per_second_step() {
    let mut h = Host::default_balance();
    let stop = h.command(0.0, 0.0);
    h.run(100, &[stop]);
    let go = h.command(0.5, 0.0);
    let mut max_pitch = 0.0f64;
    let mut min_v = 0.0f64;
    let mut v_end = 0.0;
    for k in 0..500 {
        let c = h.cycle(&[go]);
        assert!(c.cu().balance_mode(), "cycle {k}: left balance mode");
        let p = c.pitch_rad(&h.platform);
        max_pitch = max_pitch.max(p.abs());
        let v = c.velocity_m_s(&h.platform);
        min_v = min_v.min(v);
        v_end = v;
    }
    let truth = h.sim.truth();
    println!(
        "step: max |pitch| {:.2} deg, undershoot {:.3} m/s, v(5 s) {:.3} m/s, x {:.2} m",
        max_pitch.to_degrees(),
        min_v,
        v_end,
        truth.forward_m
    );
    assert!(max_pitch < 10f64.to_radians());
    assert!((v_end - 0.5).abs() < 0.03, "{v_end}");
    assert!(truth.motors_on);
    // Non-minimum phase: the wheels first roll back to lean the body forward.
    assert!(min_v < -0.005, "{min_v}");
}

/// Chapter 6: the thesis treats the balancing robot as a unicycle, and its experiments show the
/// balance loop perturbing that motion. Driving a circle command from rest, the true path
/// departs from the ideal unicycle integration of the same commands by a bounded amount: not
/// zero (the balance coupling is there), not large (the unicycle model is still useful).
#[test]
fn balance_coupling_perturbs_the_unicycle_motion() {
    let mut h = Host::default_balance();
    let (v, w) = (0.5, 2.0 * std::f64::consts::PI / 15.0 * 2.0);
    let cmd = h.command(v, w);
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let mut max_dev = 0.0f64;
    let mut max_v_dev = 0.0f64;
    for _ in 0..1500 {
        let c = h.cycle(&[cmd]);
        // Ideal unicycle (4.2) with the commanded velocities, 10 ms Euler steps.
        x += v * th.cos() * 0.01;
        y += v * th.sin() * 0.01;
        th += w * 0.01;
        let t = h.sim.truth();
        max_dev = max_dev.max(((t.pose.x_m - x).powi(2) + (t.pose.y_m - y).powi(2)).sqrt());
        max_v_dev = max_v_dev.max((c.velocity_m_s(&h.platform) - v).abs());
        assert!(c.cu().balance_mode());
    }
    println!("unicycle deviation: max {max_dev:.3} m, max |v − v_c| {max_v_dev:.3} m/s");
    assert!(max_dev > 0.02 && max_dev < 0.5, "{max_dev}");
    assert!(max_v_dev > 0.1, "{max_v_dev}");
}

#[test]
fn power_up_in_balance_keeps_the_initial_heading_and_refuses_when_tilted() {
    let mut config = rmp_sim::SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.initial.heading_rad = 1.0;
    let mut h = Host::new(config.clone(), 1);
    let stop = h.command(0.0, 0.0);
    let c = h.run(300, &[stop]).pop().unwrap();
    assert!(c.cu().balance_mode());
    assert!((h.sim.truth().pose.theta_rad - 1.0).abs() < 1e-9);
    config.initial.pitch_rad = 0.2;
    let mut h = Host::new(config, 1);
    let c = h.cycle(&[stop]);
    assert!(!c.cu().balance_mode());
    assert_eq!(
        c.mode.unwrap().operational_mode(),
        Some(rmp_can::OperationalMode::Tractor)
    );
}

#[test]
fn stands_within_one_degree_with_noisy_sensors() {
    let mut config = rmp_sim::SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.noise.pitch.std_dev = 0.003;
    config.noise.pitch.bias = 0.002;
    config.noise.pitch_rate.std_dev = 0.01;
    config.noise.wheel_velocity.std_dev = 0.005;
    config.sensor_delay_cycles = 1;
    let mut h = Host::new(config, 21);
    let stop = h.command(0.0, 0.0);
    let mut max_pitch = 0.0f64;
    for _ in 0..3000 {
        h.cycle(&[stop]);
        max_pitch = max_pitch.max(h.sim.truth().pitch_rad.abs());
    }
    let t = h.sim.truth();
    println!(
        "noisy standing: max |pitch| {:.3}°, drift {:.3} m in 30 s",
        max_pitch.to_degrees(),
        t.forward_m
    );
    assert!(max_pitch < 1f64.to_radians());
}

/// A too-aggressive command sent straight to the firmware (no host limits: 1, 2, 10 m/s and
/// −2 m/s held 0.8 s, then zero): the firmware limits its own lean and acceleration and
/// follows more slowly instead of falling. Before the lean saturation and the lean-limited
/// ramp (the ramp at 2 m/s²): 1 m/s held 0.8 s pitched the body onto its support (max
/// 0.309 rad), ran it 1.22 m backwards and left balance mode 1.0 s after the command (position
/// error). After: 0.125 rad, 1.6 cm back, 0.38 m forward (lean saturation alone: 0.197 rad).
#[test]
fn a_too_aggressive_command_is_followed_more_slowly_not_fallen_from() {
    for v in [1.0, 2.0, 10.0, -2.0] {
        too_aggressive(v, rmp_sim::SimConfig::default(), 0.2);
    }
    // The lean saturation alone (the ramp at the full 2 m/s², not lean-limited): the lean
    // set-point stops at 0.2 rad, the body a little beyond it while the pitch loop catches it.
    let mut config = rmp_sim::SimConfig::default();
    config.firmware.ramp_lean_rad = 1.5;
    for v in [1.0, -2.0] {
        too_aggressive(v, config.clone(), 0.25);
    }
}

fn too_aggressive(v: f64, mut config: rmp_sim::SimConfig, max_pitch_rad: f64) {
    {
        config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
        let mut h = Host::new(config, 1);
        let stop = h.command(0.0, 0.0);
        h.run(50, &[stop]);
        let go = h.command(v, 0.0);
        let (mut max_pitch, mut back) = (0.0f64, 0.0f64);
        for k in 0..500 {
            let frame = if k < 80 { go } else { stop };
            let c = h.cycle(&[frame]);
            assert!(
                c.cu().balance_mode(),
                "{v} m/s, cycle {k}: left balance mode"
            );
            max_pitch = max_pitch.max(c.pitch_rad(&h.platform).abs());
            back = back.min(v.signum() * h.sim.truth().forward_m);
        }
        println!(
            "{v} m/s for 0.8 s: max |pitch| {max_pitch:.3} rad, backwards {back:.3} m, x {:.2} m",
            h.sim.truth().forward_m
        );
        assert!(max_pitch < max_pitch_rad, "{v} m/s: pitch {max_pitch}");
        assert!(back > -0.05, "{v} m/s: went {back} m the wrong way");
        assert!(
            v.signum() * h.sim.truth().forward_m > 0.2,
            "{v} m/s: did not move"
        );
    }
}
