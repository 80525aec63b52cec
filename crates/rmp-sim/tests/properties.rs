//! Properties: no input frame sequence panics or breaks the plant; the fault grammar round-trips.

use proptest::prelude::*;
use rmp_can::RawFrame;
use rmp_sim::{Fault, FaultPlan, Simulator};

fn frame() -> impl Strategy<Value = RawFrame> {
    (
        prop_oneof![Just(0x412u16), Just(0x413u16), 0u16..0x800],
        0u8..16,
        any::<[u8; 8]>(),
    )
        .prop_map(|(id, dlc, data)| RawFrame::with_dlc(id, dlc, data).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_frames_never_panic(frames in proptest::collection::vec(frame(), 1..40), balance in any::<bool>()) {
        let mut c = rmp_sim::SimConfig::default();
        if balance {
            c.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
        }
        let mut sim = Simulator::new(c, 3).unwrap();
        for (k, f) in frames.iter().enumerate() {
            let _ = sim.receive(f);
            sim.advance_to_ns((k as u64 + 1) * 25_000_000).unwrap();
            while sim.poll_transmit().is_some() {}
        }
        let t = sim.truth();
        prop_assert!(t.pitch_rad.is_finite() && t.pose.x_m.is_finite() && t.velocity_m_s.is_finite());
        prop_assert!(t.pitch_rad.abs() < 1.6);
        prop_assert_eq!(sim.stats().plant_diverged, 0);
        prop_assert_eq!(sim.stats().frames_received, frames.len() as u64);
    }

    #[test]
    fn fault_specs_round_trip(
        kind in 0usize..10,
        start_us in 0u64..100_000_000,
        dur_us in proptest::option::of(0u64..10_000_000),
        value in -1.0e3f64..1.0e3,
        sensor in 0usize..13,
    ) {
        let s = rmp_sim::Sensor::ALL[sensor];
        let start = start_us as f64 * 1e-6;
        let dur = dur_us.map(|d| format!("+{}", d as f64 * 1e-6)).unwrap_or_default();
        let text = match kind {
            0 => format!("drop-status@{start}+{}", dur_us.unwrap_or(1) as f64 * 1e-6),
            1 => format!("freeze:{s}@{start}{dur}"),
            2 => format!("bias:pitch-rate@{start}{dur}={value}"),
            3 => format!("corrupt:dlc@{start}{dur}={}", (value.abs() as u32) % 16),
            4 => format!("corrupt:payload@{start}{dur}"),
            5 => format!("corrupt:unknown-id@{start}{dur}={}", (value.abs() as u32) % 0x800),
            6 => format!("bus-off@{start}{dur}"),
            7 => format!("impulse@{start}={value}"),
            8 => format!("watchdog-stop@{start}{dur}"),
            _ => format!("estop@{start}"),
        };
        let f: Fault = text.parse().map_err(|e| TestCaseError::fail(format!("{text}: {e}")))?;
        let again: Fault = f.to_string().parse().unwrap();
        prop_assert_eq!(again, f);
        let plan: FaultPlan = format!("{f};{f}").parse().unwrap();
        prop_assert_eq!(plan.faults.len(), 2);
        prop_assert_eq!(plan.to_string().parse::<FaultPlan>().unwrap(), plan);
    }
}
