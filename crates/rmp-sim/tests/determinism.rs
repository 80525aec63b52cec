//! Determinism: the same seed, configuration and input frames give byte-identical output.
#![allow(clippy::field_reassign_with_default)]

use rmp_can::{Command, ConfigCommand, ModeRequest, Platform};
use rmp_sim::{SimConfig, Simulator, Transmit, TxItem};

fn noisy_faulty_config() -> SimConfig {
    let mut c = SimConfig::default();
    c.noise.pitch.std_dev = 0.002;
    c.noise.pitch_rate.std_dev = 0.01;
    c.noise.yaw_rate.std_dev = 0.005;
    c.noise.wheel_velocity.std_dev = 0.003;
    c.noise.roll.bias = 0.01;
    c.sensor_delay_cycles = 1;
    c.frame_spacing_s = 0.00023;
    c.faults = vec![
        "impulse@2.0=15, corrupt:payload@3.0+0.05, corrupt:unknown-id@3.5".into(),
        "drop-status@4.0+0.1; bus-off@4.5+0.05; freeze:yaw-rate@5+0.5".into(),
    ];
    c
}

/// Runs 8 s: balance request, a velocity/turn profile, commands every 10 ms with a 2 ms
/// offset; returns every output item.
fn run(config: SimConfig, seed: u64) -> Vec<Transmit> {
    let p = Platform::rmp100();
    let mut sim = Simulator::new(config, seed).unwrap();
    let mut out = Vec::new();
    let balance = Command::STOP
        .with_config(ConfigCommand::OperationalMode(ModeRequest::Balance))
        .encode(&p)
        .to_raw();
    let _ = sim.receive(&balance);
    for k in 0..800u64 {
        let t = k as f64 * 0.01;
        let v = if t < 1.0 { 0.0 } else { 0.5 * (0.7 * t).sin() };
        let w = if t < 3.0 { 0.0 } else { 0.4 };
        sim.advance_to_ns(k * 10_000_000 + 2_000_000).unwrap();
        let _ = sim.receive(&Command::new(v, w).encode(&p).to_raw());
        sim.advance_to_ns((k + 1) * 10_000_000).unwrap();
        while let Some(tx) = sim.poll_transmit() {
            out.push(tx);
        }
    }
    out
}

fn bytes(items: &[Transmit]) -> Vec<u8> {
    let mut b = Vec::new();
    for t in items {
        b.extend_from_slice(&t.at_ns.to_le_bytes());
        match t.item {
            TxItem::Frame(f) => {
                b.extend_from_slice(&f.id().to_le_bytes());
                b.push(f.dlc());
                b.extend_from_slice(f.payload());
            }
            TxItem::BusError(e) => b.push(0xE0 | e as u8),
        }
    }
    b
}

#[test]
fn same_seed_same_bytes() {
    let a = run(noisy_faulty_config(), 42);
    let b = run(noisy_faulty_config(), 42);
    assert!(a.len() > 7000, "{}", a.len());
    assert_eq!(bytes(&a), bytes(&b));
    // A cloned simulator continues identically too.
    let p = Platform::rmp100();
    let mut s1 = Simulator::new(noisy_faulty_config(), 9).unwrap();
    s1.advance_to(1.234).unwrap();
    let mut s2 = s1.clone();
    for sim in [&mut s1, &mut s2] {
        let _ = sim.receive(&Command::new(0.2, 0.1).encode(&p).to_raw());
        sim.advance_to(3.0).unwrap();
    }
    let drain = |s: &mut Simulator| std::iter::from_fn(|| s.poll_transmit()).collect::<Vec<_>>();
    assert_eq!(bytes(&drain(&mut s1)), bytes(&drain(&mut s2)));
}

#[test]
fn different_seed_different_noise() {
    let a = run(noisy_faulty_config(), 1);
    let b = run(noisy_faulty_config(), 2);
    assert_ne!(bytes(&a), bytes(&b));
    // Without noise or random faults the seed does not matter.
    let a = run(SimConfig::default(), 1);
    let b = run(SimConfig::default(), 2);
    assert_eq!(bytes(&a), bytes(&b));
}

#[test]
fn step_size_of_advance_does_not_matter() {
    // Advancing in odd increments gives the same frames as advancing cycle by cycle.
    let cfg = noisy_faulty_config();
    let p = Platform::rmp100();
    let cmd = Command::new(0.3, 0.0).encode(&p).to_raw();
    let mut a = Simulator::new(cfg.clone(), 3).unwrap();
    let mut b = Simulator::new(cfg, 3).unwrap();
    let _ = a.receive(&cmd);
    let _ = b.receive(&cmd);
    a.advance_to(2.5).unwrap();
    let mut t = 0u64;
    while t < 2_500_000_000 {
        t = (t + 3_333_333).min(2_500_000_000);
        b.advance_to_ns(t).unwrap();
    }
    let drain = |s: &mut Simulator| std::iter::from_fn(|| s.poll_transmit()).collect::<Vec<_>>();
    assert_eq!(bytes(&drain(&mut a)), bytes(&drain(&mut b)));
    assert_eq!(a.truth(), b.truth());
}
