//! StatusAssembler: complete sets, every kind of broken set, servo counter checks, unwrapping.

use rmp_can::*;

/// A status set whose every field encodes `n`, so a snapshot built from two sets is detectable.
fn set(n: u16) -> StatusFrames {
    let k = n as i16;
    StatusFrames {
        set_start: SetStart { raw: [n, 0, 0, 0] },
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
            left_wheel_counts: i32::from(k),
            right_wheel_counts: i32::from(k),
        },
        fore_aft_yaw_displacement: ForeAftYawDisplacement {
            fore_aft_counts: i32::from(k),
            yaw_counts: i32::from(k),
        },
        motor_torque: MotorTorque {
            left_motor_torque_counts: k,
            right_motor_torque_counts: k,
            unused: [0; 2],
        },
        mode_battery: ModeBattery {
            operational_mode_raw: 2,
            gain_schedule_raw: 0,
            ui_battery_counts: n,
            powerbase_battery_counts: n,
        },
        command_echo: CommandEcho {
            velocity_command_counts: k,
            turn_command_counts: k,
            unused: [0; 2],
        },
    }
}

fn push_all(a: &mut StatusAssembler, frames: &[RawFrame]) -> (Vec<RmpStatus>, Vec<AssemblyEvent>) {
    let mut statuses = Vec::new();
    let mut events = Vec::new();
    for f in frames {
        let p = a.push(f);
        statuses.extend(p.status);
        events.extend(p.event);
    }
    (statuses, events)
}

#[test]
fn a_complete_set_yields_one_snapshot_in_si() {
    let mut a = StatusAssembler::new(Platform::rmp100());
    let frames = set(78).to_raw();
    for f in &frames[..7] {
        let p = a.push(f);
        assert_eq!((p.status, p.event), (None, None));
    }
    let p = a.push(&frames[7]);
    assert_eq!(p.event, None);
    let s = p.status.expect("set complete");
    assert_eq!(s.raw, set(78));
    assert!((s.pitch_rad - 10.0_f64.to_radians()).abs() < 1e-12);
    assert!((s.yaw_rate_rad_s + 10.0_f64.to_radians()).abs() < 1e-12);
    assert!((s.left_wheel_velocity_m_s - 78.0 / 401.0).abs() < 1e-12);
    assert!((s.fore_aft_displacement_m - 78.0 / 40181.0).abs() < 1e-12);
    assert_eq!(s.operational_mode, Some(OperationalMode::Balance));
    assert_eq!(s.gain_schedule, Some(GainSchedule::Light));
    assert_eq!(s.servo_frames, 78);
    assert_eq!(s, RmpStatus::from_frames(&set(78), &Platform::rmp100()));
    assert_eq!(a.stats().sets_completed, 1);
}

#[test]
fn consecutive_sets_and_servo_wrap_give_no_events() {
    let mut a = StatusAssembler::default();
    let mut frames = Vec::new();
    for n in [65534u16, 65535, 0, 1] {
        frames.extend(set(n).to_raw());
    }
    let (s, e) = push_all(&mut a, &frames);
    assert_eq!(s.len(), 4);
    assert!(e.is_empty(), "{e:?}");
}

#[test]
fn frames_before_the_first_set_start_are_orphans() {
    let mut a = StatusAssembler::default();
    let frames = set(5).to_raw();
    let (s, e) = push_all(&mut a, &frames[3..]);
    assert!(s.is_empty());
    assert_eq!(e.len(), 5);
    assert!(e.iter().all(|e| matches!(e, AssemblyEvent::Orphan { .. })));
    // The next complete set is fine.
    let (s, _) = push_all(&mut a, &set(6).to_raw());
    assert_eq!(s.len(), 1);
}

#[test]
fn a_missing_frame_abandons_the_set_and_never_mixes_sets() {
    let mut a = StatusAssembler::default();
    let one = set(1).to_raw();
    let two = set(2).to_raw();
    let mut frames: Vec<RawFrame> = one.to_vec();
    frames.remove(3); // 0x403 lost
    frames.extend(two);
    let (s, e) = push_all(&mut a, &frames);
    assert_eq!(
        e,
        vec![AssemblyEvent::OutOfOrder {
            id: 0x404,
            expected: 0x403
        }]
    );
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].raw, set(2));
    assert_eq!(a.stats().discarded, 3);
}

#[test]
fn a_new_set_start_reports_the_incomplete_set() {
    let mut a = StatusAssembler::default();
    let mut frames: Vec<RawFrame> = set(1).to_raw()[..5].to_vec();
    frames.extend(set(2).to_raw());
    let (s, e) = push_all(&mut a, &frames);
    assert_eq!(
        e,
        vec![AssemblyEvent::IncompleteSet {
            next_expected: 0x405
        }]
    );
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].raw, set(2));
}

#[test]
fn a_duplicate_abandons_the_set() {
    let mut a = StatusAssembler::default();
    let one = set(1).to_raw();
    let frames = [
        one[0], one[1], one[2], one[2], one[3], one[4], one[5], one[6], one[7],
    ];
    let (s, e) = push_all(&mut a, &frames);
    assert!(s.is_empty());
    assert_eq!(e, vec![AssemblyEvent::Duplicate { id: 0x402 }]);
}

#[test]
fn swapped_frames_are_out_of_order() {
    let mut a = StatusAssembler::default();
    let mut one = set(1).to_raw();
    one.swap(4, 5);
    let (s, e) = push_all(&mut a, &one);
    assert!(s.is_empty());
    assert_eq!(
        e[0],
        AssemblyEvent::OutOfOrder {
            id: 0x405,
            expected: 0x404
        }
    );
}

#[test]
fn servo_counter_stall_and_jump_are_reported_with_the_status() {
    let mut a = StatusAssembler::default();
    push_all(&mut a, &set(10).to_raw());
    let (s, e) = push_all(&mut a, &set(10).to_raw());
    assert_eq!(s.len(), 1);
    assert_eq!(
        e,
        vec![AssemblyEvent::ServoCounterStalled { servo_frames: 10 }]
    );
    let (s, e) = push_all(&mut a, &set(13).to_raw());
    assert_eq!(s.len(), 1);
    assert_eq!(
        e,
        vec![AssemblyEvent::ServoCounterJumped { from: 10, to: 13 }]
    );
    assert_eq!(a.stats().servo_stalls, 1);
    assert_eq!(a.stats().servo_jumps, 1);
}

#[test]
fn bad_frames_are_reported_and_do_not_break_the_set() {
    let mut a = StatusAssembler::default();
    let one = set(1).to_raw();
    let mut frames = one[..4].to_vec();
    frames.push(RawFrame::new(0x123, &[0; 8]).unwrap());
    frames.push(RawFrame::new(0x688, &[0; 8]).unwrap());
    frames.push(RawFrame::new(0x680, &[0, 0, 0, 0x80, 0, 0, 0, 0]).unwrap());
    frames.extend_from_slice(&one[4..]);
    let mut cu = None;
    let mut statuses = Vec::new();
    let mut events = Vec::new();
    for f in &frames {
        let p = a.push(f);
        cu = cu.or(p.cu_status);
        statuses.extend(p.status);
        events.extend(p.event);
    }
    assert_eq!(statuses.len(), 1);
    assert_eq!(
        events,
        vec![AssemblyEvent::Decode(Error::UnknownId { id: 0x123 })]
    );
    assert!(cu.unwrap().motors_enabled());
    assert!(a.latest_cu_status().unwrap().motors_enabled());
    assert_eq!(a.stats().other_frames, 1);
    // A status frame with the wrong DLC is a decode error and leaves the set incomplete.
    let short = RawFrame::new(0x401, &[0; 4]).unwrap();
    let p = a.push(&one[0]);
    assert_eq!(p.event, None);
    assert_eq!(
        a.push(&short).event,
        Some(AssemblyEvent::Decode(Error::WrongDlc { id: 0x401, dlc: 4 }))
    );
    assert_eq!(
        a.push(&one[2]).event,
        Some(AssemblyEvent::OutOfOrder {
            id: 0x402,
            expected: 0x401
        })
    );
}

#[test]
fn flush_abandons_an_open_set() {
    let mut a = StatusAssembler::default();
    push_all(&mut a, &set(1).to_raw()[..3]);
    assert_eq!(
        a.flush(),
        Some(AssemblyEvent::IncompleteSet {
            next_expected: 0x403
        })
    );
    assert_eq!(a.flush(), None);
    let (s, e) = push_all(&mut a, &set(1).to_raw()[3..]);
    assert!(s.is_empty());
    assert_eq!(e.len(), 5);
}

#[test]
fn integrators_unwrap_across_counter_wrap() {
    let mut a = StatusAssembler::default();
    let mut f = set(1);
    let mut totals = Vec::new();
    let start = i32::MAX - 40181; // one metre before the wrap
    for (i, step) in [0i32, 40181, 40181, 40181].iter().enumerate() {
        let raw = start.wrapping_add(*step * i as i32);
        f.wheel_displacement.left_wheel_counts = raw;
        f.fore_aft_yaw_displacement.yaw_counts = raw.wrapping_neg();
        f.wheel_velocity_yaw_rate.servo_frames = i as u16;
        let (s, _) = push_all(&mut a, &f.to_raw());
        totals.push(s[0]);
    }
    for (i, s) in totals.iter().enumerate() {
        assert_eq!(
            s.integrated.left_wheel_counts,
            i64::from(start) + 40181 * i as i64
        );
        let expected_m = (i64::from(start) + 40181 * i as i64) as f64 / 40181.0;
        assert!((s.left_wheel_displacement_m - expected_m).abs() < 1e-9);
    }
    // The raw counter did wrap.
    assert!(totals[3].raw.wheel_displacement.left_wheel_counts < 0);
    // Yaw went the other way across the wrap.
    assert_eq!(
        totals[3].integrated.yaw_counts,
        -(i64::from(start) + 3 * 40181)
    );
    // After a commanded reset the totals start again from the raw value.
    a.rebase_integrators(ResetIntegrators::LEFT_WHEEL);
    f.wheel_displacement.left_wheel_counts = 12;
    f.wheel_velocity_yaw_rate.servo_frames = 4;
    let (s, _) = push_all(&mut a, &f.to_raw());
    assert_eq!(s[0].integrated.left_wheel_counts, 12);
}
