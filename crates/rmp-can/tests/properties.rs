//! Property tests: round trips, saturation keeps the sign, wrap-safe deltas, no panics.

use proptest::prelude::*;
use rmp_can::*;

#[path = "../fuzz/check.rs"]
mod fuzz_check;

fn any_config() -> impl Strategy<Value = ConfigCommand> {
    prop_oneof![
        Just(ConfigCommand::None),
        (0u16..=16).prop_map(|v| ConfigCommand::MaxVelocityScale(Scale16::new(v).unwrap())),
        (0u16..=16).prop_map(|v| ConfigCommand::MaxAccelerationScale(Scale16::new(v).unwrap())),
        (0u16..=16).prop_map(|v| ConfigCommand::MaxTurnRateScale(Scale16::new(v).unwrap())),
        (0u16..=2).prop_map(|v| ConfigCommand::GainSchedule(GainSchedule::from_value(v).unwrap())),
        (0u16..=256).prop_map(|v| ConfigCommand::CurrentLimitScale(Scale256::new(v).unwrap())),
        any::<bool>().prop_map(|b| ConfigCommand::BalanceLockout(if b {
            BalanceLockout::LockedOut
        } else {
            BalanceLockout::Allowed
        })),
        prop_oneof![
            Just(ModeRequest::Tractor),
            Just(ModeRequest::Balance),
            Just(ModeRequest::PowerDown)
        ]
        .prop_map(ConfigCommand::OperationalMode),
        (0u16..=15)
            .prop_map(|v| ConfigCommand::ResetIntegrators(ResetIntegrators::from_bits(v).unwrap())),
    ]
}

fn any_raw_frame() -> impl Strategy<Value = RawFrame> {
    (
        prop_oneof![
            0x400u16..=0x407,
            Just(0x412u16),
            Just(0x413),
            Just(0x680),
            Just(0x688),
            0u16..=0x7FF
        ],
        prop_oneof![Just(8u8), 0u8..=15],
        any::<[u8; 8]>(),
    )
        .prop_map(|(id, dlc, data)| RawFrame::with_dlc(id, dlc, data).unwrap())
}

/// The eight frames of status set number `n`: every field carries `n`, so a snapshot that mixes
/// sets shows it in some field.
fn numbered_set(n: u16) -> [RawFrame; 8] {
    let k = n as i16;
    StatusFrames {
        set_start: SetStart { raw: [n; 4] },
        pitch_roll: PitchRoll {
            pitch_counts: k,
            pitch_rate_counts: k,
            roll_counts: k,
            roll_rate_counts: k,
        },
        wheel_velocity_yaw_rate: WheelVelocityYawRate {
            left_wheel_velocity_counts: k,
            right_wheel_velocity_counts: k,
            yaw_rate_counts: k,
            servo_frames: n,
        },
        wheel_displacement: WheelDisplacement {
            left_wheel_counts: k.into(),
            right_wheel_counts: k.into(),
        },
        fore_aft_yaw_displacement: ForeAftYawDisplacement {
            fore_aft_counts: k.into(),
            yaw_counts: k.into(),
        },
        motor_torque: MotorTorque {
            left_motor_torque_counts: k,
            right_motor_torque_counts: k,
            unused: [n; 2],
        },
        mode_battery: ModeBattery {
            operational_mode_raw: n,
            gain_schedule_raw: n,
            ui_battery_counts: n,
            powerbase_battery_counts: n,
        },
        command_echo: CommandEcho {
            velocity_command_counts: k,
            turn_command_counts: k,
            unused: [n; 2],
        },
    }
    .to_raw()
}

proptest! {
    #[test]
    fn decoding_arbitrary_frames_never_panics_and_round_trips(data in proptest::collection::vec(any::<u8>(), 0..200)) {
        fuzz_check::check(&data);
    }

    #[test]
    fn every_decodable_frame_reencodes(frame in any_raw_frame()) {
        let mut bytes = vec![(frame.id() >> 8) as u8, frame.id() as u8, frame.dlc()];
        bytes.extend_from_slice(frame.payload());
        fuzz_check::check(&bytes);
    }

    #[test]
    fn status_structs_round_trip(
        s in any::<[i16; 4]>(),
        u in any::<[u16; 4]>(),
        w in any::<[i32; 2]>(),
    ) {
        let pr = PitchRoll { pitch_counts: s[0], pitch_rate_counts: s[1], roll_counts: s[2], roll_rate_counts: s[3] };
        prop_assert_eq!(PitchRoll::try_from(&pr.to_raw()), Ok(pr));
        let wv = WheelVelocityYawRate { left_wheel_velocity_counts: s[0], right_wheel_velocity_counts: s[1], yaw_rate_counts: s[2], servo_frames: u[3] };
        prop_assert_eq!(WheelVelocityYawRate::try_from(&wv.to_raw()), Ok(wv));
        let wd = WheelDisplacement { left_wheel_counts: w[0], right_wheel_counts: w[1] };
        prop_assert_eq!(WheelDisplacement::try_from(&wd.to_raw()), Ok(wd));
        let fy = ForeAftYawDisplacement { fore_aft_counts: w[0], yaw_counts: w[1] };
        prop_assert_eq!(ForeAftYawDisplacement::try_from(&fy.to_raw()), Ok(fy));
        let mt = MotorTorque { left_motor_torque_counts: s[0], right_motor_torque_counts: s[1], unused: [u[2], u[3]] };
        prop_assert_eq!(MotorTorque::try_from(&mt.to_raw()), Ok(mt));
        let mb = ModeBattery { operational_mode_raw: u[0], gain_schedule_raw: u[1], ui_battery_counts: u[2], powerbase_battery_counts: u[3] };
        prop_assert_eq!(ModeBattery::try_from(&mb.to_raw()), Ok(mb));
        let ce = CommandEcho { velocity_command_counts: s[0], turn_command_counts: s[1], unused: [u[2], u[3]] };
        prop_assert_eq!(CommandEcho::try_from(&ce.to_raw()), Ok(ce));
        let cu = CuStatus { controller_mode_raw: u[0], status_word1: StatusWord1::from_bits_retain(u[1]), status_word2: StatusWord2::from_bits_retain(u[2]), raw3: u[3] };
        prop_assert_eq!(CuStatus::try_from(&cu.to_raw()), Ok(cu));
        let ss = SetStart { raw: u };
        prop_assert_eq!(SetStart::try_from(&ss.to_raw()), Ok(ss));
        let hb = UiHeartbeat { raw: u };
        prop_assert_eq!(UiHeartbeat::try_from(&hb.to_raw()), Ok(hb));
    }

    #[test]
    fn command_frames_round_trip(v in any::<i16>(), t in any::<i16>(), config in any_config()) {
        let c = CommandFrame { velocity_counts: v, turn_counts: t, config };
        prop_assert_eq!(CommandFrame::try_from(&c.to_raw()), Ok(c));
        prop_assert_eq!(RmpFrame::try_from(&c.to_raw()), Ok(RmpFrame::Command(c)));
        // The text form of the configuration parses back.
        prop_assert_eq!(config.to_string().parse::<ConfigCommand>(), Ok(config));
    }

    #[test]
    fn command_counts_round_trip_through_si(v in -1176i16..=1176, t in -1024i16..=1024, rmp200 in any::<bool>()) {
        let p = if rmp200 { Platform::rmp200() } else { Platform::rmp100() };
        let frame = CommandFrame { velocity_counts: v, turn_counts: t, config: ConfigCommand::None };
        let si = Command::from_frame(&frame, &p);
        let e = si.encode(&p);
        prop_assert_eq!(e.frame, frame);
        prop_assert!(e.is_in_range());
    }

    #[test]
    fn encoding_is_within_half_a_count(v in -2.9f64..2.9, t in -2.4f64..2.4) {
        let p = Platform::rmp100();
        let e = Command::new(v, t).encode(&p);
        prop_assert!((f64::from(e.frame.velocity_counts) - v * 401.0).abs() <= 0.5);
        prop_assert!((f64::from(e.frame.turn_counts) + t * 413.6755).abs() <= 0.5);
        let back = Command::from_frame(&e.frame, &p);
        prop_assert!((back.velocity_m_s - v).abs() <= 0.5 / 401.0 + 1e-12);
        prop_assert!((back.turn_rad_s - t).abs() <= 0.5 / 413.6755 + 1e-12);
    }

    #[test]
    fn saturation_keeps_the_sign(v in any::<f64>(), t in any::<f64>()) {
        let p = Platform::rmp100();
        let e = Command::new(v, t).encode(&p);
        let vc = e.frame.velocity_counts;
        let tc = e.frame.turn_counts;
        prop_assert!(vc.abs() <= 1176 && tc.abs() <= 1024);
        if v.is_finite() {
            prop_assert!(vc == 0 || (vc > 0) == (v > 0.0));
            if v.abs() * 401.0 >= 1176.5 { prop_assert_eq!(vc.abs(), 1176); prop_assert_eq!(e.velocity, Conversion::Saturated); }
        } else {
            prop_assert_eq!((vc, e.velocity), (0, Conversion::NonFinite));
        }
        if t.is_finite() {
            // Counter-clockwise positive at the API, clockwise positive on the wire.
            prop_assert!(tc == 0 || (tc < 0) == (t > 0.0));
            if t.abs() * 413.6755 >= 1024.5 { prop_assert_eq!(tc.abs(), 1024); }
        } else {
            prop_assert_eq!((tc, e.turn), (0, Conversion::NonFinite));
        }
    }

    #[test]
    fn rounding_ties_go_away_from_zero(n in -30000i64..30000) {
        let (r, c) = round_saturate(n as f64 + 0.5, i64::from(i16::MIN), i64::from(i16::MAX));
        prop_assert_eq!(c, Conversion::InRange);
        prop_assert_eq!(r, if n >= 0 { n + 1 } else { n });
        let (r, _) = round_saturate(n as f64 - 0.5, i64::from(i16::MIN), i64::from(i16::MAX));
        prop_assert_eq!(r, if n <= 0 { n - 1 } else { n });
    }

    #[test]
    fn si_to_counts_and_back_is_within_half_a_count(x in -1.0e3f64..1.0e3) {
        let p = Platform::rmp100();
        let q = p.to_counts_i32(Quantity::Displacement, x);
        prop_assert_eq!(q.conversion, Conversion::InRange);
        prop_assert!((p.to_si(Quantity::Displacement, q.counts.into()) - x).abs() <= 0.5 / 40181.0 + 1e-12);
        let y = x / 1.0e3;
        let q = p.to_counts_i16(Quantity::YawRate, y);
        prop_assert!((p.to_si(Quantity::YawRate, q.counts.into()) - y).abs() <= 0.5 / (7.8 * 180.0 / std::f64::consts::PI) + 1e-12);
    }

    #[test]
    fn wrapping_delta_is_exact_for_every_change_below_2_pow_31(a in any::<i32>(), d in (i32::MIN + 1)..=i32::MAX) {
        prop_assert_eq!(wrapping_delta(a, a.wrapping_add(d)), d);
    }

    #[test]
    fn unwrapper_tracks_the_true_total(start in any::<i32>(), steps in proptest::collection::vec((i32::MIN + 1)..=i32::MAX, 0..50)) {
        let mut u = Unwrapper::new();
        let mut raw = start;
        let mut truth = i64::from(start);
        prop_assert_eq!(u.update(raw), truth);
        for d in steps {
            raw = raw.wrapping_add(d);
            truth += i64::from(d);
            prop_assert_eq!(u.update(raw), truth);
        }
    }

    #[test]
    fn assembled_snapshots_never_mix_sets(
        sets in 1usize..40,
        ops in proptest::collection::vec(0u8..24, 8 * 40),
    ) {
        // Whole numbered sets in order (the first one untouched), then frames dropped (op 0),
        // repeated (1) or swapped with the next frame (2), across set boundaries too: every
        // snapshot must carry one set's number in every field, and every set that still arrives
        // whole and in order must give its snapshot.
        let stream: Vec<(u16, RawFrame)> = (1..=sets as u16)
            .flat_map(|n| numbered_set(n).into_iter().map(move |f| (n, f)))
            .collect();
        let mut frames: Vec<(u16, RawFrame)> = Vec::with_capacity(stream.len() + 8);
        let mut i = 0;
        while i < stream.len() {
            let op = if i < 8 { 99 } else { ops[i % ops.len()] };
            match op {
                0 => {}
                1 => { frames.push(stream[i]); frames.push(stream[i]); }
                2 if i + 1 < stream.len() => { frames.push(stream[i + 1]); frames.push(stream[i]); i += 1; }
                _ => frames.push(stream[i]),
            }
            i += 1;
        }
        let whole: Vec<u16> = frames
            .windows(8)
            .filter(|w| w.iter().all(|(n, _)| *n == w[0].0) && w.iter().map(|(_, f)| *f).eq(numbered_set(w[0].0)))
            .map(|w| w[0].0)
            .collect();
        let mut a = StatusAssembler::default();
        let mut snapshots = Vec::new();
        for (_, f) in &frames {
            if let Some(s) = a.push(f).status {
                let n = s.raw.set_start.raw[0];
                let k = n as i16;
                prop_assert_eq!(s.raw.pitch_roll.roll_rate_counts, k);
                prop_assert_eq!(s.raw.wheel_velocity_yaw_rate.servo_frames, n);
                prop_assert_eq!(s.raw.wheel_displacement.right_wheel_counts, i32::from(k));
                prop_assert_eq!(s.raw.fore_aft_yaw_displacement.yaw_counts, i32::from(k));
                prop_assert_eq!(s.raw.motor_torque.unused[1], n);
                prop_assert_eq!(s.raw.mode_battery.powerbase_battery_counts, n);
                prop_assert_eq!(s.raw.command_echo.unused[1], n);
                snapshots.push(n);
            }
        }
        prop_assert!(!snapshots.is_empty(), "no snapshot from {} frames", frames.len());
        prop_assert_eq!(snapshots[0], 1);
        for n in &whole {
            prop_assert!(snapshots.contains(n), "set {} arrived whole but gave no snapshot", n);
        }
    }
}
