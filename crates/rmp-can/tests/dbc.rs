//! Keeps `rmp100.dbc` honest: it is parsed with the can-dbc crate, and on random frames every
//! signal it defines must decode to the same value as rmp-can (RMP-100 platform).

use can_dbc::{ByteOrder, Dbc, MessageId, Signal, ValueType};
use proptest::prelude::*;
use rmp_can::*;

fn dbc() -> &'static Dbc {
    static DBC: std::sync::LazyLock<Dbc> = std::sync::LazyLock::new(|| {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rmp100.dbc"))
            .expect("read rmp100.dbc");
        Dbc::try_from(text.as_str()).expect("rmp100.dbc parses")
    });
    &DBC
}

/// Extracts a signal's raw value from a payload following the DBC bit numbering.
fn raw_value(sig: &Signal, data: &[u8; 8]) -> i64 {
    let bit = |pos: u64| (data[(pos / 8) as usize] >> (pos % 8)) & 1;
    let mut v: u64 = 0;
    match sig.byte_order {
        ByteOrder::BigEndian => {
            // Motorola: start bit is the MSB; walk down within a byte, then to bit 7 of the next.
            let mut pos = sig.start_bit;
            for _ in 0..sig.size {
                v = (v << 1) | u64::from(bit(pos));
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
        }
        ByteOrder::LittleEndian => {
            for k in 0..sig.size {
                v |= u64::from(bit(sig.start_bit + k)) << k;
            }
        }
    }
    match sig.value_type {
        ValueType::Signed if v >> (sig.size - 1) & 1 == 1 => (v as i64) - (1i64 << sig.size),
        _ => v as i64,
    }
}

fn physical(sig: &Signal, data: &[u8; 8]) -> f64 {
    raw_value(sig, data) as f64 * sig.factor + sig.offset
}

/// What rmp-can says a DBC signal is, for a decoded frame.
fn expected(frame: &RmpFrame, signal: &str, p: &Platform) -> f64 {
    let flag1 = |w: StatusWord1, f: StatusWord1| f64::from(u8::from(w.contains(f)));
    let flag2 = |w: StatusWord2, f: StatusWord2| f64::from(u8::from(w.contains(f)));
    let lo = |v: i32| f64::from(v as u32 & 0xFFFF);
    let hi = |v: i32| f64::from(v >> 16);
    match frame {
        RmpFrame::SetStart(m) => match signal {
            "SetStartWord0" => m.raw[0].into(),
            "SetStartWord1" => m.raw[1].into(),
            "SetStartWord2" => m.raw[2].into(),
            "SetStartWord3" => m.raw[3].into(),
            _ => panic!("{signal}"),
        },
        RmpFrame::PitchRoll(m) => match signal {
            "PitchAngle" => m.pitch_rad(p),
            "PitchRate" => m.pitch_rate_rad_s(p),
            "RollAngle" => m.roll_rad(p),
            "RollRate" => m.roll_rate_rad_s(p),
            _ => panic!("{signal}"),
        },
        RmpFrame::WheelVelocityYawRate(m) => match signal {
            "LeftWheelVelocity" => m.left_wheel_velocity_m_s(p),
            "RightWheelVelocity" => m.right_wheel_velocity_m_s(p),
            "YawRate" => m.yaw_rate_rad_s(p),
            "ServoFrames" => p.servo_time_s(m.servo_frames),
            _ => panic!("{signal}"),
        },
        RmpFrame::WheelDisplacement(m) => match signal {
            "LeftWheelDisplacementLow" => lo(m.left_wheel_counts),
            "LeftWheelDisplacementHigh" => hi(m.left_wheel_counts),
            "RightWheelDisplacementLow" => lo(m.right_wheel_counts),
            "RightWheelDisplacementHigh" => hi(m.right_wheel_counts),
            _ => panic!("{signal}"),
        },
        RmpFrame::ForeAftYawDisplacement(m) => match signal {
            "ForeAftDisplacementLow" => lo(m.fore_aft_counts),
            "ForeAftDisplacementHigh" => hi(m.fore_aft_counts),
            "YawDisplacementLow" => lo(m.yaw_counts),
            "YawDisplacementHigh" => hi(m.yaw_counts),
            _ => panic!("{signal}"),
        },
        RmpFrame::MotorTorque(m) => match signal {
            "LeftMotorTorque" => m.left_motor_torque_nm(p),
            "RightMotorTorque" => m.right_motor_torque_nm(p),
            "MotorTorqueUnused2" => m.unused[0].into(),
            "MotorTorqueUnused3" => m.unused[1].into(),
            _ => panic!("{signal}"),
        },
        RmpFrame::ModeBattery(m) => match signal {
            "OperationalMode" => m.operational_mode_raw.into(),
            "GainSchedule" => m.gain_schedule_raw.into(),
            "UiBattery" => m.ui_battery_v(p),
            "PowerbaseBattery" => m.powerbase_battery_v(p),
            _ => panic!("{signal}"),
        },
        RmpFrame::CommandEcho(m) => match signal {
            "VelocityCommandEcho" => m.velocity_command_m_s(p),
            "TurnCommandEcho" => m.turn_command_rad_s(p),
            "CommandEchoUnused2" => m.unused[0].into(),
            "CommandEchoUnused3" => m.unused[1].into(),
            _ => panic!("{signal}"),
        },
        RmpFrame::CuStatus(m) => {
            let (w1, w2) = (m.status_word1, m.status_word2);
            match signal {
                "ControllerMode" => m.controller_mode_raw.into(),
                "CuStatusWord3" => m.raw3.into(),
                _ => {
                    // an undocumented bit: SW1_Bit11 is bit 11 of word 1
                    let bit = |n: &str| n.strip_prefix("Bit").and_then(|b| b.parse::<u16>().ok());
                    if let Some(b) = signal.strip_prefix("SW1_").and_then(bit) {
                        return f64::from((w1.bits() >> b) & 1);
                    }
                    if let Some(b) = signal.strip_prefix("SW2_").and_then(bit) {
                        return f64::from((w2.bits() >> b) & 1);
                    }
                    if let Some(name) = signal.strip_prefix("SW1_") {
                        let (_, f) = StatusWord1::all()
                            .iter_names()
                            .find(|(n, _)| n.replace('_', "").eq_ignore_ascii_case(name))
                            .unwrap_or_else(|| panic!("no status word 1 flag {name}"));
                        flag1(w1, f)
                    } else if let Some(name) = signal.strip_prefix("SW2_") {
                        let (_, f) = StatusWord2::all()
                            .iter_names()
                            .find(|(n, _)| n.replace('_', "").eq_ignore_ascii_case(name))
                            .unwrap_or_else(|| panic!("no status word 2 flag {name}"));
                        flag2(w2, f)
                    } else {
                        panic!("{signal}")
                    }
                }
            }
        }
        RmpFrame::UiHeartbeat(m) => match signal {
            "UiHeartbeatWord0" => m.raw[0].into(),
            "UiHeartbeatWord1" => m.raw[1].into(),
            "UiHeartbeatWord2Bits0to3" => (m.raw[2] & 0x000F).into(),
            "UiHeartbeatWord2Bits10to13" => ((m.raw[2] >> 10) & 0x000F).into(),
            "UiHeartbeatWord3" => m.raw[3].into(),
            "UiHeartbeatBatteryBits" => m.ui_battery_bits().into(),
            "UiHeartbeatStatusBits" => m.ui_status_bits().into(),
            _ => panic!("{signal}"),
        },
        RmpFrame::Shutdown(_) => panic!("shutdown has no signals: {signal}"),
        RmpFrame::Command(c) => {
            let si = Command::from_frame(c, p);
            match signal {
                "VelocityCommand" => si.velocity_m_s,
                "TurnCommand" => si.turn_rad_s,
                "ConfigCommandId" => c.config.id().into(),
                "ConfigCommandValue" => c.config.value().into(),
                _ => panic!("{signal}"),
            }
        }
    }
}

const RMP_IDS: [u16; 12] = [
    0x400, 0x401, 0x402, 0x403, 0x404, 0x405, 0x406, 0x407, 0x412, 0x413, 0x680, 0x688,
];

#[test]
fn the_dbc_describes_exactly_the_rmp_frames() {
    let dbc = dbc();
    let mut ids: Vec<u16> = dbc
        .messages
        .iter()
        .map(|m| match m.id {
            MessageId::Standard(id) => id,
            MessageId::Extended(id) => panic!("extended id {id:#x} in rmp100.dbc"),
        })
        .collect();
    ids.sort_unstable();
    assert_eq!(ids, RMP_IDS);
    for m in &dbc.messages {
        assert_eq!(m.size, 8, "{}", m.name);
    }
    // Both integrator words and the SI signals carry the RMP-100 factors.
    let sig = |id, name| dbc.signal_by_name(MessageId::Standard(id), name).unwrap();
    assert_eq!(sig(0x402, "LeftWheelVelocity").factor, 1.0 / 401.0);
    assert!(sig(0x402, "YawRate").factor < 0.0);
    assert!(sig(0x413, "TurnCommand").factor < 0.0);
    assert_eq!(
        sig(0x403, "LeftWheelDisplacementHigh").value_type,
        ValueType::Signed
    );
}

/// A frame of id `id` whose every field is random but valid (0x413 needs a valid config).
fn frame_for(id: u16, data: [u8; 8], cfg_pick: u16) -> RawFrame {
    if id == 0x413 {
        let cfgs = [
            ConfigCommand::None,
            ConfigCommand::MaxVelocityScale(Scale16::new(cfg_pick % 17).unwrap()),
            ConfigCommand::CurrentLimitScale(Scale256::new(cfg_pick % 257).unwrap()),
            ConfigCommand::GainSchedule(GainSchedule::from_value(cfg_pick % 3).unwrap()),
            ConfigCommand::OperationalMode(ModeRequest::Balance),
            ConfigCommand::ResetIntegrators(ResetIntegrators::from_bits(cfg_pick % 16).unwrap()),
        ];
        return CommandFrame {
            velocity_counts: i16::from_be_bytes([data[0], data[1]]),
            turn_counts: i16::from_be_bytes([data[2], data[3]]),
            config: cfgs[usize::from(cfg_pick) % cfgs.len()],
        }
        .to_raw();
    }
    RawFrame::new(id, &data).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]
    #[test]
    fn every_dbc_signal_decodes_like_rmp_can(idx in 0usize..RMP_IDS.len(), data in any::<[u8; 8]>(), pick in any::<u16>()) {
        let dbc = dbc();
        let platform = Platform::rmp100();
        let id = RMP_IDS[idx];
        let frame = frame_for(id, data, pick);
        let decoded = RmpFrame::try_from(&frame).unwrap();
        let msg = dbc.messages.iter().find(|m| m.id == MessageId::Standard(id)).unwrap();
        for sig in &msg.signals {
            let from_dbc = physical(sig, frame.payload());
            let from_rmp = expected(&decoded, &sig.name, &platform);
            prop_assert!(
                (from_dbc - from_rmp).abs() <= 1e-9 * (1.0 + from_rmp.abs()),
                "{:#x} {}: dbc {} rmp-can {}", id, sig.name, from_dbc, from_rmp
            );
        }
    }
}

#[test]
fn the_committed_dbc_is_the_generated_one() {
    let mut want = String::new();
    rmp_can::dbc::write_dbc(&mut want, &Platform::rmp100()).unwrap();
    let have = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rmp100.dbc"))
        .expect("read rmp100.dbc");
    assert!(
        have == want,
        "rmp100.dbc differs from rmp_can::dbc: regenerate it with \
         `cargo run -p rmp-can --example write_dbc > crates/rmp-can/rmp100.dbc`"
    );
}
