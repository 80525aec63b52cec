//! The robot's sensors as the firmware and the status frames see them: the IMU (pitch, pitch
//! rate, roll, roll rate, yaw rate) with optional seeded Gaussian noise and bias, the wheel
//! encoders (rim speeds, integrated displacements), and the faults that act on readings (bias
//! steps; freezes act later, on the reported values).

use crate::fault::Sensor;
use crate::noise::{NoiseSource, NoiseSpec};

/// Noise and bias per continuous sensor (SI units of each sensor). All zero by default: the
/// readings are then the truth, quantised only by the frames.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoiseConfig {
    /// Pitch angle, rad.
    pub pitch: NoiseSpec,
    /// Pitch rate, rad/s.
    pub pitch_rate: NoiseSpec,
    /// Roll angle, rad.
    pub roll: NoiseSpec,
    /// Roll rate, rad/s.
    pub roll_rate: NoiseSpec,
    /// Yaw rate, rad/s.
    pub yaw_rate: NoiseSpec,
    /// Each wheel's rim speed, m/s.
    pub wheel_velocity: NoiseSpec,
}

/// The truth the plant exposes to its sensors, SI units, right-handed (yaw counter-clockwise
/// positive), pitch forward positive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantSignals {
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Left and right rim speed over the ground, m/s.
    pub wheel_velocity_m_s: [f64; 2],
    /// Left and right distance rolled, m.
    pub wheel_displacement_m: [f64; 2],
    /// Fore/aft displacement, m.
    pub fore_aft_m: f64,
    /// Heading (integrated yaw), rad.
    pub yaw_rad: f64,
}

/// One sample of every sensor (noise and bias applied), SI units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Pitch, rad.
    pub pitch_rad: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate_rad_s: f64,
    /// Roll, rad.
    pub roll_rad: f64,
    /// Roll rate, rad/s.
    pub roll_rate_rad_s: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
    /// Left, right rim speed, m/s.
    pub wheel_velocity_m_s: [f64; 2],
    /// Left, right distance rolled since power-up (not reset), m.
    pub wheel_displacement_m: [f64; 2],
    /// Fore/aft displacement since power-up (not reset), m.
    pub fore_aft_m: f64,
    /// Yaw displacement since power-up (not reset), rad.
    pub yaw_rad: f64,
}

/// Bias steps injected by faults, per continuous sensor (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InjectedBias {
    offsets: [f64; Sensor::ALL.len()],
}

impl InjectedBias {
    /// Adds `offset` to `sensor`'s bias.
    pub fn add(&mut self, sensor: Sensor, offset: f64) {
        self.offsets[sensor.index()] += offset;
    }

    /// Whether no bias is injected.
    #[inline]
    pub fn is_zero(&self) -> bool {
        self.offsets.iter().all(|&o| o == 0.0)
    }

    /// Current bias of `sensor`.
    pub fn get(&self, sensor: Sensor) -> f64 {
        self.offsets[sensor.index()]
    }
}

/// Samples the sensors.
#[derive(Debug, Clone)]
pub struct SensorModel {
    noise: SensorNoiseConfig,
    rng: NoiseSource,
    /// No noise and no configured bias: readings are the truth (fast path).
    exact: bool,
}

impl SensorModel {
    /// A sensor model with its noise configuration and seed.
    pub fn new(noise: SensorNoiseConfig, seed: u64) -> Self {
        let exact = [
            &noise.pitch,
            &noise.pitch_rate,
            &noise.roll,
            &noise.roll_rate,
            &noise.yaw_rate,
            &noise.wheel_velocity,
        ]
        .iter()
        .all(|n| n.std_dev == 0.0 && n.bias == 0.0);
        Self {
            noise,
            rng: NoiseSource::new(seed),
            exact,
        }
    }

    /// Draws random bytes from the same seeded stream (corrupted payloads).
    pub fn random_bytes(&mut self, out: &mut [u8]) {
        self.rng.bytes(out);
    }

    /// One sample of every sensor. Draws from the noise stream in a fixed order.
    #[inline]
    pub fn sample(&mut self, s: &PlantSignals, bias: &InjectedBias) -> Measurement {
        if self.exact && bias.is_zero() {
            return Measurement {
                pitch_rad: s.pitch_rad,
                pitch_rate_rad_s: s.pitch_rate_rad_s,
                roll_rad: 0.0,
                roll_rate_rad_s: 0.0,
                yaw_rate_rad_s: s.yaw_rate_rad_s,
                wheel_velocity_m_s: s.wheel_velocity_m_s,
                wheel_displacement_m: s.wheel_displacement_m,
                fore_aft_m: s.fore_aft_m,
                yaw_rad: s.yaw_rad,
            };
        }
        let n = &self.noise;
        let rng = &mut self.rng;
        Measurement {
            pitch_rad: rng.apply(&n.pitch, s.pitch_rad) + bias.get(Sensor::Pitch),
            pitch_rate_rad_s: rng.apply(&n.pitch_rate, s.pitch_rate_rad_s)
                + bias.get(Sensor::PitchRate),
            roll_rad: rng.apply(&n.roll, 0.0) + bias.get(Sensor::Roll),
            roll_rate_rad_s: rng.apply(&n.roll_rate, 0.0) + bias.get(Sensor::RollRate),
            yaw_rate_rad_s: rng.apply(&n.yaw_rate, s.yaw_rate_rad_s) + bias.get(Sensor::YawRate),
            wheel_velocity_m_s: [
                rng.apply(&n.wheel_velocity, s.wheel_velocity_m_s[0])
                    + bias.get(Sensor::LeftWheelVelocity),
                rng.apply(&n.wheel_velocity, s.wheel_velocity_m_s[1])
                    + bias.get(Sensor::RightWheelVelocity),
            ],
            wheel_displacement_m: s.wheel_displacement_m,
            fore_aft_m: s.fore_aft_m,
            yaw_rad: s.yaw_rad,
        }
    }
}
