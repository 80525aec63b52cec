//! Benchmarks: `decode_status_set` (eight raw frames 0x400–0x407 through a `StatusAssembler`
//! into one `RmpStatus`) and `encode_command` (an SI `Command` to its 0x413 `RawFrame`).
//! Targets on the project's 2-core machine, median: ≤ 150 ns and ≤ 20 ns.

use criterion::{Criterion, criterion_group, criterion_main};
use rmp_can::{
    Command, CommandEcho, ConfigCommand, ForeAftYawDisplacement, ModeBattery, MotorTorque,
    PitchRoll, Platform, RawFrame, RmpMessage, SetStart, StatusAssembler, StatusFrames,
    WheelDisplacement, WheelVelocityYawRate,
};
use std::hint::black_box;

fn status_set() -> [RawFrame; 8] {
    StatusFrames {
        set_start: SetStart { raw: [0, 0, 0, 0] },
        pitch_roll: PitchRoll {
            pitch_counts: -9,
            pitch_rate_counts: 78,
            roll_counts: 3,
            roll_rate_counts: -2,
        },
        wheel_velocity_yaw_rate: WheelVelocityYawRate {
            left_wheel_velocity_counts: 120,
            right_wheel_velocity_counts: 118,
            yaw_rate_counts: -4,
            servo_frames: 0,
        },
        wheel_displacement: WheelDisplacement {
            left_wheel_counts: 123_456,
            right_wheel_counts: -506,
        },
        fore_aft_yaw_displacement: ForeAftYawDisplacement {
            fore_aft_counts: 61_475,
            yaw_counts: -1_000,
        },
        motor_torque: MotorTorque {
            left_motor_torque_counts: 300,
            right_motor_torque_counts: -280,
            unused: [0, 0],
        },
        mode_battery: ModeBattery {
            operational_mode_raw: 2,
            gain_schedule_raw: 0,
            ui_battery_counts: 470,
            powerbase_battery_counts: 294,
        },
        command_echo: CommandEcho {
            velocity_command_counts: 201,
            turn_command_counts: 83,
            unused: [0, 0],
        },
    }
    .to_raw()
}

fn decode_status_set(c: &mut Criterion) {
    let mut frames = status_set();
    let mut assembler = StatusAssembler::new(Platform::rmp100());
    let mut servo: u16 = 0;
    c.bench_function("decode_status_set", |b| {
        b.iter(|| {
            // Advance the servo counter as a live CU would (two byte stores).
            servo = servo.wrapping_add(1);
            frames[2] = WheelVelocityYawRate {
                left_wheel_velocity_counts: 120,
                right_wheel_velocity_counts: 118,
                yaw_rate_counts: -4,
                servo_frames: servo,
            }
            .to_raw();
            let mut out = None;
            for f in black_box(&frames) {
                if let Some(s) = assembler.push(f).status {
                    out = Some(s);
                }
            }
            black_box(out)
        })
    });
}

fn encode_command(c: &mut Criterion) {
    let platform = Platform::rmp100();
    let cmd = Command::new(0.5, -0.2).with_config(ConfigCommand::None);
    c.bench_function("encode_command", |b| {
        b.iter(|| black_box(black_box(&cmd).encode(black_box(&platform)).to_raw()))
    });
}

criterion_group!(benches, decode_status_set, encode_command);
criterion_main!(benches);
