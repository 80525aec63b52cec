//! Writes a candump -L log of an RMP-100 standing still in balance mode, built entirely with
//! rmp-can's encoders: `examples/rmp100-status.candump` in the repository was made with
//!
//! ```sh
//! cargo run -p rmp-can --example standing_robot_log > examples/rmp100-status.candump
//! ```
//!
//! Every 10 ms the host sends a zero 0x413 command, then the CU sends its status set
//! 0x400–0x407 (the 0x407 echoing that command) and a 0x680. The body sways by a few tenths of
//! a degree and the wheels creep back and forth to hold it, as a balancing robot does.
//! Deterministic: the "sensor noise" is a fixed xorshift sequence.

use rmp_can::*;
use std::f64::consts::PI;

/// Number of 10 ms cycles (0.3 s).
const CYCLES: u32 = 30;
/// Log start time, s since the epoch.
const T0: f64 = 1_700_000_000.0;

struct Noise(u64);

impl Noise {
    /// Uniform in [-1, 1).
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

fn line(t: f64, frame: RawFrame) {
    println!("({t:.6}) can0 {frame}");
}

fn main() {
    let p = Platform::rmp100();
    let mut noise = Noise(0x0005_EED0_FA11_D0C5);
    // Integrators at power-up plus whatever the robot already rolled.
    let mut left_m = 0.3071;
    let mut right_m = 0.2984;
    let mut yaw_rad = 0.0123;
    let command = Command::STOP;
    let encoded = command.encode(&p);
    let dt = 0.01;
    for k in 0..CYCLES {
        let t = f64::from(k) * dt;
        let base = T0 + t;
        // Host command, sent at the start of the cycle.
        line(base + 0.000_180, encoded.to_raw());

        // The body sways at about 1.1 Hz by ±0.35°; the wheels chase it.
        let w = 2.0 * PI * 1.1;
        let pitch = 0.35_f64.to_radians() * (w * t).sin() + 0.0004 * noise.next();
        let pitch_rate = 0.35_f64.to_radians() * w * (w * t).cos() + 0.002 * noise.next();
        let roll = 0.0021 + 0.0003 * noise.next();
        let roll_rate = 0.002 * noise.next();
        let v = 0.035 * (w * t + 0.4).sin();
        let v_left = v + 0.002 * noise.next();
        let v_right = v + 0.002 * noise.next();
        let yaw_rate = (v_right - v_left) / 0.54;
        left_m += v_left * dt;
        right_m += v_right * dt;
        yaw_rad += yaw_rate * dt;
        let fore_aft_m = 0.5 * (left_m + right_m);
        // About 2.5 N·m per degree of lean at each motor, plus ripple.
        let torque = 2.5 * pitch.to_degrees() + 0.15 * noise.next();

        let i16c = |q, x| p.to_counts_i16(q, x).counts;
        let i32c = |q, x| p.to_counts_i32(q, x).counts;
        let set = StatusFrames {
            set_start: SetStart { raw: [0; 4] },
            pitch_roll: PitchRoll {
                pitch_counts: i16c(Quantity::Angle, pitch),
                pitch_rate_counts: i16c(Quantity::AngularRate, pitch_rate),
                roll_counts: i16c(Quantity::Angle, roll),
                roll_rate_counts: i16c(Quantity::AngularRate, roll_rate),
            },
            wheel_velocity_yaw_rate: WheelVelocityYawRate {
                left_wheel_velocity_counts: i16c(Quantity::WheelVelocity, v_left),
                right_wheel_velocity_counts: i16c(Quantity::WheelVelocity, v_right),
                yaw_rate_counts: i16c(Quantity::YawRate, yaw_rate),
                servo_frames: (4_242 + k) as u16,
            },
            wheel_displacement: WheelDisplacement {
                left_wheel_counts: i32c(Quantity::Displacement, left_m),
                right_wheel_counts: i32c(Quantity::Displacement, right_m),
            },
            fore_aft_yaw_displacement: ForeAftYawDisplacement {
                fore_aft_counts: i32c(Quantity::Displacement, fore_aft_m),
                yaw_counts: i32c(Quantity::YawDisplacement, yaw_rad),
            },
            motor_torque: MotorTorque {
                left_motor_torque_counts: i16c(Quantity::MotorTorque, torque),
                right_motor_torque_counts: i16c(Quantity::MotorTorque, torque * 0.97),
                unused: [0; 2],
            },
            mode_battery: ModeBattery {
                operational_mode_raw: OperationalMode::Balance.value(),
                gain_schedule_raw: GainSchedule::Light.value(),
                ui_battery_counts: p.ui_battery_counts(7.30).counts,
                powerbase_battery_counts: p
                    .powerbase_battery_counts(72.4 + 0.3 * noise.next())
                    .counts,
            },
            command_echo: CommandEcho {
                velocity_command_counts: encoded.frame.velocity_counts,
                turn_command_counts: encoded.frame.turn_counts,
                unused: [0; 2],
            },
        };
        for (j, frame) in set.to_raw().into_iter().enumerate() {
            line(base + 0.001_020 + 0.000_232 * j as f64, frame);
        }
        let cu = CuStatus {
            controller_mode_raw: 0,
            status_word1: StatusWord1::MOTORS_ENABLED | StatusWord1::BALANCE_MODE,
            status_word2: StatusWord2::empty(),
            raw3: 0,
        };
        line(base + 0.002_950, cu.to_raw());
    }
}
