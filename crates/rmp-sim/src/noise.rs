//! Seeded sensor noise: Gaussian white noise and a constant bias per continuous sensor, drawn
//! from a ChaCha8 stream so the same seed gives the same noise, bit for bit, on every machine.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Noise on one sensor: `reading = truth + bias + std_dev · N(0, 1)` (SI unit of the sensor).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseSpec {
    /// Standard deviation of the white noise, SI unit of the sensor (0 = none).
    pub std_dev: f64,
    /// Constant bias, SI unit of the sensor.
    pub bias: f64,
}

/// A seeded noise source.
#[derive(Debug, Clone)]
pub struct NoiseSource {
    rng: ChaCha8Rng,
}

impl NoiseSource {
    /// A source whose stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// `truth` corrupted per `spec`; draws from the stream only when `std_dev > 0`.
    #[inline]
    pub fn apply(&mut self, spec: &NoiseSpec, truth: f64) -> f64 {
        if spec.std_dev > 0.0 {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            truth + spec.bias + spec.std_dev * z
        } else {
            truth + spec.bias
        }
    }

    /// Fills `out` with random bytes (corrupted payloads).
    pub fn bytes(&mut self, out: &mut [u8]) {
        use rand_chacha::rand_core::Rng;
        self.rng.fill_bytes(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_right_moments() {
        let spec = NoiseSpec {
            std_dev: 0.5,
            bias: 1.0,
        };
        let mut a = NoiseSource::new(7);
        let mut b = NoiseSource::new(7);
        let n = 20_000;
        let mut sum = 0.0;
        let mut sq = 0.0;
        for _ in 0..n {
            let x = a.apply(&spec, 0.0);
            assert_eq!(x.to_bits(), b.apply(&spec, 0.0).to_bits());
            sum += x;
            sq += x * x;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!((mean - 1.0).abs() < 0.02, "{mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "{var}");
        let mut c = NoiseSource::new(8);
        assert_ne!(
            c.apply(&spec, 0.0).to_bits(),
            NoiseSource::new(7).apply(&spec, 0.0).to_bits()
        );
    }
}
