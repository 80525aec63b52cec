//! Fault injection at the CAN boundary, each fault given in the `--fault` grammar.
#![allow(clippy::field_reassign_with_default)]

mod common;
use common::{CYCLE_NS, Host};
use rmp_sim::{BusCondition, Reception, SimConfig, SimEventKind};

fn with_faults(spec: &str) -> Host {
    let mut config = SimConfig::default();
    config.faults = vec![spec.to_owned()];
    Host::new(config, 11)
}

#[test]
fn drop_status_for_an_interval() {
    let mut h = with_faults("drop-status@0.5+0.2");
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(100, &[stop]);
    for (k, c) in cycles.iter().enumerate() {
        let t_ns = (k as u64 + 1) * CYCLE_NS;
        let dropped = (500_000_000..700_000_000).contains(&t_ns);
        assert_eq!(c.frames.is_empty(), dropped, "t = {t_ns} ns");
    }
    assert_eq!(h.sim.stats().status_sets_dropped, 20);
    // The servo counter shows the gap: 20 sets missed.
    let before = cycles[48].wheels.unwrap().servo_frames;
    let after = cycles[69].wheels.unwrap().servo_frames;
    assert_eq!(after.wrapping_sub(before), 21);
}

#[test]
fn freeze_holds_the_reported_field_only() {
    let mut config = SimConfig::default();
    config.initial.pitch_rad = 0.02;
    config.faults = vec!["freeze:pitch@0.1+0.5".into()];
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(100, &[stop]);
    let frozen = cycles[10].pitch_roll.unwrap().pitch_counts;
    for c in &cycles[10..59] {
        assert_eq!(c.pitch_roll.unwrap().pitch_counts, frozen);
    }
    // The body kept falling meanwhile (tractor mode, onto the support), and the field resumes.
    let later = cycles[70].pitch_roll.unwrap().pitch_counts;
    assert!(later > frozen + 20, "{frozen} -> {later}");
    // Other fields were live.
    assert_ne!(
        cycles[11].pitch_roll.unwrap().pitch_rate_counts,
        cycles[30].pitch_roll.unwrap().pitch_rate_counts
    );
}

#[test]
fn corrupt_dlc_payload_and_unknown_ids() {
    let mut h = with_faults(
        "corrupt:dlc@0.1+0.03=5, corrupt:payload@0.3, corrupt:unknown-id@0.5+0.02=0x4f0",
    );
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(60, &[stop]);
    // 0.10, 0.11, 0.12 s: DLC 5 on every status frame.
    for c in &cycles[9..12] {
        assert!(c.frames.iter().all(|f| f.dlc() == 5));
        assert_eq!(c.decode_errors, 9);
    }
    assert!(cycles[12].frames.iter().all(|f| f.dlc() == 8));
    // 0.30 s only (no duration: one status set): random payloads, ids intact.
    let clean = &cycles[28];
    let bad = &cycles[29];
    assert_eq!(bad.ids(), clean.ids());
    assert_ne!(bad.frames[1].payload(), cycles[30].frames[1].payload());
    assert!(cycles[30].decode_errors == 0);
    // 0.50, 0.51 s: an extra frame with the unknown id after each set.
    for c in &cycles[49..51] {
        assert_eq!(c.frames.len(), 10);
        assert_eq!(c.frames[9].id(), 0x4F0);
    }
    assert_eq!(cycles[51].frames.len(), 9);
}

#[test]
fn bus_off_silences_both_directions() {
    let mut h = with_faults("bus-off@1.0+0.3");
    let go = h.command(0.5, 0.0);
    let cycles = h.run(150, &[go]);
    assert_eq!(cycles[99].bus_errors, vec![BusCondition::BusOff]);
    assert!(cycles[99].frames.is_empty());
    assert!(cycles[100..129].iter().all(|c| c.frames.is_empty()));
    assert_eq!(cycles[129].bus_errors, vec![BusCondition::Restarted]);
    assert_eq!(cycles[129].frames.len(), 9);
    // Commands sent while the bus was off were lost (counted).
    assert!(h.sim.stats().lost_bus_off >= 29);
    // A longer bus-off: 1 s without commands, so the watchdog stops the robot; afterwards the
    // commands get through again.
    let mut h = with_faults("bus-off@1.0+1.0");
    h.run(100, &[go]);
    assert_eq!(h.sim.receive(&go), Ok(Reception::LostBusOff));
    h.run(95, &[go]);
    assert!(
        h.sim.truth().velocity_m_s.abs() < 0.02,
        "{}",
        h.sim.truth().velocity_m_s
    );
    let c = h.run(10, &[go]).pop().unwrap();
    assert_eq!(c.echo.unwrap().velocity_command_counts, 201);
    assert!(h.sim.stats().lost_bus_off > 90);
}

#[test]
fn bus_off_without_duration_is_only_an_error_item() {
    let mut h = with_faults("bus-off@0.2");
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(30, &[stop]);
    assert_eq!(cycles[19].bus_errors, vec![BusCondition::BusOff]);
    assert!(cycles.iter().all(|c| c.frames.len() == 9));
}

#[test]
fn impulse_pushes_the_body() {
    let mut config = SimConfig::default();
    config.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    config.faults = vec!["impulse@1.0=20".into()];
    let mut h = Host::new(config, 1);
    let stop = h.command(0.0, 0.0);
    h.run(99, &[stop]);
    let before = h.sim.truth();
    h.cycle(&[stop]);
    let after = h.sim.truth();
    assert!(before.velocity_m_s.abs() < 1e-6);
    assert!(after.velocity_m_s > 0.1, "{}", after.velocity_m_s);
    // The balance controller recovers: upright and back near rest within 5 s.
    let mut max_pitch = 0.0f64;
    for c in h.run(500, &[stop]) {
        max_pitch = max_pitch.max(c.pitch_rad(&h.platform).abs());
        assert!(c.cu().balance_mode());
    }
    let t = h.sim.truth();
    println!(
        "impulse 20 N·s: max |pitch| {:.2}°, drift {:.3} m",
        max_pitch.to_degrees(),
        t.forward_m
    );
    assert!(t.pitch_rad.abs() < 0.5f64.to_radians());
    assert!(t.velocity_m_s.abs() < 0.02);
}

#[test]
fn events_report_faults_and_firmware_actions() {
    let mut h = with_faults("watchdog-stop@0.1+0.1");
    h.run(30, &[]);
    let mut kinds = Vec::new();
    while let Some(e) = h.sim.poll_event() {
        kinds.push((e.at_ns, e.kind));
    }
    assert!(
        kinds
            .iter()
            .any(|(t, k)| *t == 100_000_000 && matches!(k, SimEventKind::FaultStarted(_)))
    );
    assert!(
        kinds
            .iter()
            .any(|(t, k)| *t == 200_000_000 && matches!(k, SimEventKind::FaultEnded(_)))
    );
}

#[test]
fn faults_can_be_injected_at_run_time() {
    let mut h = Host::default_balance();
    let stop = h.command(0.0, 0.0);
    h.run(50, &[stop]);
    let f: rmp_sim::Fault = "impulse@0.6=-15".parse().unwrap();
    h.sim.inject(f);
    h.run(11, &[stop]);
    assert!(h.sim.truth().velocity_m_s < -0.05);
}

#[test]
fn bad_fault_specs_are_config_errors() {
    let mut config = SimConfig::default();
    config.faults = vec!["estop@1".into(), "impulse@2".into()];
    let err = rmp_sim::Simulator::new(config, 1).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("faults[1]") && msg.contains("needs an `=value`"),
        "{msg}"
    );
}

#[test]
fn spaced_frames_and_bus_errors_leave_in_time_order() {
    let mut config = SimConfig::default();
    config.frame_spacing_s = 0.00023;
    config.faults = vec!["bus-off@0.101+0.05".into()];
    let mut sim = rmp_sim::Simulator::new(config, 1).unwrap();
    let mut last = 0;
    let mut n = 0;
    for k in 1..=2000u64 {
        sim.advance_to_ns(k * 100_000).unwrap();
        while let Some(tx) = sim.poll_transmit() {
            assert!(tx.at_ns >= last && tx.at_ns <= k * 100_000);
            last = tx.at_ns;
            n += 1;
        }
    }
    // Sets at 0, 10, …, 190 ms, 5 of them lost to the bus-off, the first frame of the set at
    // 200 ms (its others leave after 200 ms), plus the two error items.
    assert_eq!(n, 9 * (20 - 5) + 1 + 2);
}

#[test]
fn startup_noise_then_clean_sets() {
    let mut config = SimConfig::default();
    config.startup_noise_s = 0.1;
    let mut h = Host::new(config, 4);
    let stop = h.command(0.0, 0.0);
    let cycles = h.run(30, &[stop]);
    // Random payloads: ids and DLCs intact, contents garbage (some fail to decode, e.g. 0x680
    // never does, so count differing payloads instead).
    let clean = &cycles[20];
    assert!(cycles[..9].iter().all(|c| c.ids() == clean.ids()));
    assert!(
        cycles[..9]
            .iter()
            .any(|c| c.frames[1].payload() != clean.frames[1].payload())
    );
    assert!(
        cycles[10..]
            .iter()
            .all(|c| c.frames[0].payload()[0..2] == [0x01, 0x00])
    );
}
