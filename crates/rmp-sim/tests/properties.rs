//! Properties: no input frame sequence panics or breaks the plant; the fault grammar round-trips.

use proptest::prelude::*;
use rmp_can::{
    BalanceLockout, CommandFrame, ConfigCommand, GainSchedule, ModeRequest, RawFrame,
    ResetIntegrators, RmpFrame, Scale16, Scale256,
};
use rmp_sim::fault::{MAX_HAND_ROLL_M, MAX_HAND_TILT_RAD};
use rmp_sim::firmware::FirmwareEvent;
use rmp_sim::link::LinkFault;
use rmp_sim::{Fault, FaultPlan, SimEventKind, Simulator};
use std::f64::consts::TAU;

/// A configuration command of thesis table 5.2 with a valid value (mode changes included).
fn valid_config() -> impl Strategy<Value = ConfigCommand> {
    prop_oneof![
        2 => Just(ConfigCommand::None),
        1 => (0u16..=16).prop_map(|v| ConfigCommand::MaxVelocityScale(Scale16::new(v).unwrap())),
        1 => (0u16..=16).prop_map(|v| ConfigCommand::MaxAccelerationScale(Scale16::new(v).unwrap())),
        1 => (0u16..=16).prop_map(|v| ConfigCommand::MaxTurnRateScale(Scale16::new(v).unwrap())),
        1 => (0u16..=2).prop_map(|v| ConfigCommand::GainSchedule(GainSchedule::from_value(v).unwrap())),
        1 => (0u16..=256).prop_map(|v| ConfigCommand::CurrentLimitScale(Scale256::new(v).unwrap())),
        1 => any::<bool>().prop_map(|b| ConfigCommand::BalanceLockout(if b {
            BalanceLockout::LockedOut
        } else {
            BalanceLockout::Allowed
        })),
        4 => prop_oneof![
            3 => Just(ModeRequest::Tractor),
            3 => Just(ModeRequest::Balance),
            1 => Just(ModeRequest::PowerDown)
        ]
        .prop_map(ConfigCommand::OperationalMode),
        1 => (0u16..=15)
            .prop_map(|v| ConfigCommand::ResetIntegrators(ResetIntegrators::from_bits(v).unwrap())),
    ]
}

/// Mostly well-formed 0x413 commands (moderate motion, a valid configuration request), some
/// shutdowns, and arbitrary frames of any id and DLC 0–15.
fn frame() -> impl Strategy<Value = RawFrame> {
    prop_oneof![
        8 => (-300i16..=300, -300i16..=300, valid_config()).prop_map(|(v, w, config)| {
            RmpFrame::Command(CommandFrame { velocity_counts: v, turn_counts: w, config }).to_raw()
        }),
        1 => Just(RmpFrame::Shutdown(Default::default()).to_raw()),
        3 => (
            prop_oneof![Just(0x412u16), Just(0x413u16), 0u16..0x800],
            0u8..16,
            any::<[u8; 8]>(),
        )
            .prop_map(|(id, dlc, data)| RawFrame::with_dlc(id, dlc, data).unwrap()),
    ]
}

/// What one case reached inside the firmware.
#[derive(Debug, Default, Clone, Copy)]
struct Reached {
    commands: u64,
    mode_changes: u64,
    balance_refusals: u64,
    integrator_resets: u64,
}

/// Feeds `frames` (one every 25 ms) to a simulator starting in tractor or balance mode: no
/// panic, a finite plant that never diverges, every frame counted.
fn feed(frames: &[RawFrame], balance: bool) -> Result<Reached, TestCaseError> {
    let mut c = rmp_sim::SimConfig::default();
    if balance {
        c.firmware.initial_mode = rmp_sim::OperationalMode::Balance;
    }
    let mut sim = Simulator::new(c, 3).unwrap();
    let mut reached = Reached::default();
    for (k, f) in frames.iter().enumerate() {
        let _ = sim.receive(f);
        sim.advance_to_ns((k as u64 + 1) * 25_000_000).unwrap();
        while sim.poll_transmit().is_some() {}
        while let Some(e) = sim.poll_event() {
            match e.kind {
                SimEventKind::Firmware(FirmwareEvent::ModeChanged(_)) => reached.mode_changes += 1,
                SimEventKind::Firmware(FirmwareEvent::BalanceRefused(_)) => {
                    reached.balance_refusals += 1
                }
                SimEventKind::Firmware(FirmwareEvent::IntegratorsReset(_)) => {
                    reached.integrator_resets += 1
                }
                _ => {}
            }
        }
    }
    let t = sim.truth();
    prop_assert!(t.pitch_rad.is_finite() && t.pose.x_m.is_finite() && t.velocity_m_s.is_finite());
    prop_assert!(t.pitch_rad.abs() < 1.6);
    prop_assert_eq!(sim.stats().plant_diverged, 0);
    prop_assert_eq!(sim.stats().frames_received, frames.len() as u64);
    reached.commands = sim.stats().commands;
    Ok(reached)
}

/// Cases of [`arbitrary_frames_never_panic`].
const CASES: u32 = 256;

#[test]
fn arbitrary_frames_never_panic() {
    let config = ProptestConfig {
        cases: CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    };
    let mut runner = proptest::test_runner::TestRunner::new(config);
    let totals = std::cell::Cell::new((0u32, 0u32, 0u32, 0u32));
    let strategy = (proptest::collection::vec(frame(), 1..40), any::<bool>());
    runner
        .run(&strategy, |(frames, balance)| {
            let r = feed(&frames, balance)?;
            let (a, b, c, d) = totals.get();
            totals.set((
                a + u32::from(r.commands > 0),
                b + u32::from(r.mode_changes > 0),
                c + u32::from(r.balance_refusals > 0),
                d + u32::from(r.integrator_resets > 0),
            ));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    let (commands, modes, refusals, resets) = totals.get();
    println!(
        "{CASES} cases: {commands} applied commands, {modes} changed the mode, {refusals} had a balance request refused, {resets} reset integrators"
    );
    // The generator must reach the firmware's configuration paths, not only its rejections
    // (measured with 256 cases: 253 applied commands, 130 mode changes, 135 refused balance
    // requests, 144 integrator resets; the earlier uniform id/DLC generator, 48 cases: 13 applied
    // commands and none of the others).
    assert!(
        commands * 10 >= CASES * 8,
        "only {commands} of {CASES} cases applied a command"
    );
    assert!(
        modes * 4 >= CASES,
        "only {modes} of {CASES} cases changed the mode"
    );
    assert!(
        refusals * 4 >= CASES,
        "only {refusals} of {CASES} cases had balance refused"
    );
    assert!(
        resets * 4 >= CASES,
        "only {resets} of {CASES} cases reset integrators"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn fault_specs_round_trip(
        kind in 0usize..13,
        start_us in 0u64..100_000_000,
        dur_us in proptest::option::of(0u64..10_000_000),
        value in -1.0e3f64..1.0e3,
        sensor in 0usize..13,
    ) {
        let s = rmp_sim::Sensor::ALL[sensor];
        let start = start_us as f64 * 1e-6;
        let dur = dur_us.map(|d| format!("+{}", d as f64 * 1e-6)).unwrap_or_default();
        let hand_dur = dur_us.unwrap_or(1) as f64 * 1e-6;
        let text = match kind {
            0 => format!("drop-status@{start}+{}", dur_us.unwrap_or(1) as f64 * 1e-6),
            1 => format!("freeze:{s}@{start}{dur}"),
            // within the physical ranges (±50 rad/s, ±300 N·s)
            2 => format!("bias:pitch-rate@{start}{dur}={}", value * 0.05),
            3 => format!("corrupt:dlc@{start}{dur}={}", (value.abs() as u32) % 16),
            4 => format!("corrupt:payload@{start}{dur}"),
            5 => format!("corrupt:unknown-id@{start}{dur}={}", (value.abs() as u32) % 0x800),
            6 => format!("bus-off@{start}{dur}"),
            7 => format!("impulse@{start}={}", value * 0.3),
            8 => format!("watchdog-stop@{start}{dur}"),
            9 => format!("estop@{start}"),
            // The operator's hands (a duration and a value within each motion's range).
            10 => format!("hand:tilt@{start}+{}={}", hand_dur, value * 1e-3 * MAX_HAND_TILT_RAD),
            11 => format!("hand:roll@{start}+{}={}", hand_dur, value * 1e-3 * MAX_HAND_ROLL_M),
            _ => format!("hand:turn@{start}+{}={}", hand_dur, value * 1e-3 * TAU),
        };
        let f: Fault = text.parse().map_err(|e| TestCaseError::fail(format!("{text}: {e}")))?;
        if let rmp_sim::FaultKind::Hand { motion, amount } = f.kind {
            prop_assert_eq!(format!("hand:{}", motion.name()), text.split('@').next().unwrap());
            let limit = match motion {
                rmp_sim::HandMotionKind::Tilt => MAX_HAND_TILT_RAD,
                rmp_sim::HandMotionKind::Roll => MAX_HAND_ROLL_M,
                rmp_sim::HandMotionKind::Turn => TAU,
            };
            prop_assert!(amount.abs() <= limit, "{}", text);
        }
        let again: Fault = f.to_string().parse().unwrap();
        prop_assert_eq!(again, f);
        let plan: FaultPlan = format!("{f};{f}").parse().unwrap();
        prop_assert_eq!(plan.faults.len(), 2);
        prop_assert_eq!(plan.to_string().parse::<FaultPlan>().unwrap(), plan);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// The USB link's faults (`usb-*`, parsed apart from the robot's faults) print back in
    /// their grammar, and parsing what they print gives the same fault: every kind, with and
    /// without a duration and a rate.
    #[test]
    fn link_fault_specs_round_trip(
        kind in 0usize..5,
        start_us in 0u64..100_000_000,
        dur_us in proptest::option::of(1u64..10_000_000),
        rate_mhz in proptest::option::of(1u64..100_000_000),
    ) {
        let start = start_us as f64 * 1e-6;
        let dur = dur_us.map(|d| format!("+{}", d as f64 * 1e-6)).unwrap_or_default();
        let rate = rate_mhz.map(|r| format!("={}", r as f64 * 1e-3)).unwrap_or_default();
        let text = match kind {
            0 => format!("usb-garbage@{start}{dur}{rate}"),
            1 => format!("usb-bad-frame@{start}{dur}{rate}"),
            2 => format!("usb-checksum@{start}{dur}{rate}"),
            3 => format!("usb-drop-byte@{start}{dur}{rate}"),
            // A stall needs a duration and takes no rate.
            _ => format!("usb-stall@{start}+{}", dur_us.unwrap_or(1) as f64 * 1e-6),
        };
        prop_assert!(rmp_sim::link::is_link_fault(&text), "{}", text);
        let f: LinkFault = text.parse().map_err(|e| TestCaseError::fail(format!("{text}: {e}")))?;
        prop_assert_eq!(f.kind.name(), text.split('@').next().unwrap());
        prop_assert_eq!(f.start_ns, start_us * 1000);
        if kind < 4 {
            prop_assert_eq!(f.duration_ns, dur_us.map(|d| d * 1000));
        }
        let printed = f.to_string();
        let again: LinkFault = printed
            .parse()
            .map_err(|e| TestCaseError::fail(format!("{text} printed as {printed}: {e}")))?;
        prop_assert_eq!(again, f, "{} printed as {}", text, printed);
        // A link fault is not a robot fault.
        prop_assert!(printed.parse::<Fault>().is_err(), "{}", printed);
    }
}
