//! Sensor model: seeded Gaussian noise, then quantisation to integer counts.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// A position sensor's resolution and noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorModel {
    /// One count, in the output's SI unit (m for a displacement, rad for an angle).
    #[serde(alias = "lsb_m")]
    pub lsb: f64,
    /// RMS of the white measurement noise, in the same unit.
    #[serde(alias = "noise_rms_m")]
    pub noise_rms: f64,
}

/// A sensor with its own noise stream: the same seed gives the same samples.
#[derive(Debug, Clone)]
pub struct NoisySensor {
    model: SensorModel,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
}

impl NoisySensor {
    /// A sensor of `model` whose noise is drawn from the stream `seed`.
    pub fn new(model: SensorModel, seed: u64) -> Self {
        let noise = (model.noise_rms > 0.0)
            .then(|| Normal::new(0.0, model.noise_rms).ok())
            .flatten();
        Self {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise,
        }
    }

    /// Counts read for the true value `y` (SI), saturated to the `i32` range.
    pub fn sample(&mut self, y: f64) -> i32 {
        let noisy = match &self.noise {
            Some(n) => y + n.sample(&mut self.rng),
            None => y,
        };
        to_counts(noisy, self.model.lsb)
    }
}

/// `value / lsb`, rounded and saturated to `i32`.
pub fn to_counts(value: f64, lsb: f64) -> i32 {
    let c = (value / lsb).round();
    if c.is_nan() {
        0
    } else {
        c.clamp(i32::MIN as f64, i32::MAX as f64) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_samples_and_noise_has_its_rms() {
        let m = SensorModel {
            lsb: 1e-9,
            noise_rms: 2e-9,
        };
        let mut a = NoisySensor::new(m, 7);
        let mut b = NoisySensor::new(m, 7);
        let xs: Vec<i32> = (0..10_000).map(|_| a.sample(1e-6)).collect();
        let ys: Vec<i32> = (0..10_000).map(|_| b.sample(1e-6)).collect();
        assert_eq!(xs, ys);
        let rms = (xs.iter().map(|&c| ((c - 1000) as f64).powi(2)).sum::<f64>() / 1e4).sqrt();
        assert!((rms - 2.0).abs() < 0.15, "rms {rms} counts");
        assert_eq!(to_counts(f64::NAN, 1e-9), 0);
        assert_eq!(to_counts(1.0, 1e-12), i32::MAX);
    }
}
