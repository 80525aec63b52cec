//! Sensor noise and bias as they appear in the frames.
#![allow(clippy::field_reassign_with_default)]

mod common;
use common::Host;
use rmp_sim::SimConfig;

fn mean_std(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

#[test]
fn gaussian_noise_and_bias_in_the_frames() {
    let mut config = SimConfig::default();
    // At rest on the floor in tractor mode: the truth is constant, the frames show the noise.
    config.initial.pitch_rad = 0.3;
    config.noise.yaw_rate.std_dev = 0.02;
    config.noise.yaw_rate.bias = 0.05;
    config.noise.roll.std_dev = 0.01;
    let mut h = Host::new(config, 77);
    let stop = h.command(0.0, 0.0);
    h.run(100, &[stop]);
    let mut yaw = Vec::new();
    let mut roll = Vec::new();
    for c in h.run(3000, &[stop]) {
        yaw.push(c.yaw_rate_rad_s(&h.platform));
        roll.push(c.pitch_roll.unwrap().roll_rad(&h.platform));
    }
    let (m, s) = mean_std(&yaw);
    assert!((m - 0.05).abs() < 0.002, "{m}");
    assert!((s - 0.02).abs() < 0.0015, "{s}");
    let (m, s) = mean_std(&roll);
    assert!(m.abs() < 0.001, "{m}");
    assert!((s - 0.01).abs() < 0.001, "{s}");
    // The truth did not move.
    assert!(h.sim.truth().yaw_rate_rad_s.abs() < 1e-9);
}

#[test]
fn noise_free_frames_are_exact_quantisation() {
    let mut h = Host::new(SimConfig::default(), 0);
    let stop = h.command(0.0, 0.0);
    for c in h.run(50, &[stop]) {
        let pr = c.pitch_roll.unwrap();
        assert_eq!((pr.roll_counts, pr.roll_rate_counts), (0, 0));
        assert_eq!(c.wheels.unwrap().yaw_rate_counts, 0);
    }
}
