//! Excitation signals for identification experiments: steps, chirps, random-phase multisines and
//! PRBS. Every random choice comes from a seeded generator, so a signal is reproducible from its
//! settings alone.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A setting that cannot describe a signal, named by its field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("excitation `{field}`: {reason}")]
pub struct ExcitationError {
    /// The field at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

fn check(
    ok: bool,
    field: &'static str,
    reason: impl FnOnce() -> String,
) -> Result<(), ExcitationError> {
    if ok {
        Ok(())
    } else {
        Err(ExcitationError {
            field,
            reason: reason(),
        })
    }
}

fn check_dt(dt_s: f64) -> Result<(), ExcitationError> {
    check(dt_s.is_finite() && dt_s > 0.0, "dt_s", || {
        format!("{dt_s} s; need a finite period > 0")
    })
}

/// A staircase: `levels[i]` held for `hold_samples` samples each, starting from `levels[0]`.
pub fn steps(levels: &[f64], hold_samples: usize) -> Result<Vec<f64>, ExcitationError> {
    check(!levels.is_empty(), "levels", || "empty".into())?;
    check(hold_samples > 0, "hold_samples", || "0; need ≥ 1".into())?;
    check(levels.iter().all(|v| v.is_finite()), "levels", || {
        "a level is not finite".into()
    })?;
    Ok(levels
        .iter()
        .flat_map(|&v| std::iter::repeat_n(v, hold_samples))
        .collect())
}

/// How a chirp's instantaneous frequency moves from `f0` to `f1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sweep {
    /// Frequency linear in time.
    Linear,
    /// Frequency exponential in time (equal time per octave).
    Logarithmic,
}

/// A swept sine `amplitude·sin(φ(t))` whose frequency goes from `f0_hz` to `f1_hz` over
/// `duration_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chirp {
    /// Start frequency, Hz.
    pub f0_hz: f64,
    /// End frequency, Hz.
    pub f1_hz: f64,
    /// Sweep duration, s.
    pub duration_s: f64,
    /// Peak amplitude, in the input's unit.
    pub amplitude: f64,
    /// Linear or logarithmic sweep.
    pub sweep: Sweep,
}

impl Chirp {
    /// Instantaneous frequency at `t_s`, Hz.
    pub fn frequency_hz(&self, t_s: f64) -> f64 {
        let x = (t_s / self.duration_s).clamp(0.0, 1.0);
        match self.sweep {
            Sweep::Linear => self.f0_hz + (self.f1_hz - self.f0_hz) * x,
            Sweep::Logarithmic => self.f0_hz * (self.f1_hz / self.f0_hz).powf(x),
        }
    }

    /// Phase φ(t), rad: the integral of 2π·f.
    fn phase_rad(&self, t_s: f64) -> f64 {
        let (f0, f1, d) = (self.f0_hz, self.f1_hz, self.duration_s);
        match self.sweep {
            Sweep::Linear => 2.0 * PI * (f0 * t_s + (f1 - f0) * t_s * t_s / (2.0 * d)),
            Sweep::Logarithmic => {
                let k = (f1 / f0).ln() / d;
                if k.abs() < 1e-300 {
                    2.0 * PI * f0 * t_s
                } else {
                    2.0 * PI * f0 * ((k * t_s).exp() - 1.0) / k
                }
            }
        }
    }

    /// Samples at period `dt_s` over the sweep duration.
    pub fn samples(&self, dt_s: f64) -> Result<Vec<f64>, ExcitationError> {
        check_dt(dt_s)?;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        check(positive(self.f0_hz), "f0_hz", || {
            format!("{}; need > 0", self.f0_hz)
        })?;
        check(positive(self.f1_hz), "f1_hz", || {
            format!("{}; need > 0", self.f1_hz)
        })?;
        check(positive(self.duration_s), "duration_s", || {
            format!("{}; need > 0", self.duration_s)
        })?;
        check(self.amplitude.is_finite(), "amplitude", || {
            "not finite".into()
        })?;
        let nyquist = 0.5 / dt_s;
        check(self.f0_hz.max(self.f1_hz) < nyquist, "f1_hz", || {
            format!("above the Nyquist frequency {nyquist} Hz")
        })?;
        let n = (self.duration_s / dt_s).round() as usize;
        Ok((0..n)
            .map(|i| self.amplitude * self.phase_rad(i as f64 * dt_s).sin())
            .collect())
    }
}

/// Which harmonics of a multisine carry energy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineSelection {
    /// Every harmonic in the band.
    Full,
    /// Odd harmonics only (even ones stay empty to detect even nonlinear distortion).
    Odd,
    /// Random-odd: odd harmonics, with one in every group of `group` consecutive odd harmonics
    /// left empty at random (a detection line for odd nonlinear distortion).
    RandomOdd {
        /// Size of the groups of odd harmonics (≥ 2).
        group: usize,
    },
}

/// A periodic random-phase multisine of `period_samples` samples at `dt_s`: equal amplitudes on
/// the chosen harmonics of `1/(period_samples·dt_s)` within `[f_min_hz, f_max_hz]`, scaled to
/// `rms`.
#[derive(Debug, Clone, PartialEq)]
pub struct Multisine {
    /// Samples per period.
    pub period_samples: usize,
    /// Sample period, s.
    pub dt_s: f64,
    /// Lowest excited frequency, Hz.
    pub f_min_hz: f64,
    /// Highest excited frequency, Hz.
    pub f_max_hz: f64,
    /// RMS of the signal, in the input's unit.
    pub rms: f64,
    /// Which harmonics carry energy.
    pub lines: LineSelection,
    /// Seed of the random phases (and of the random-odd detection lines).
    pub seed: u64,
}

/// One period of a multisine and the harmonics it excites.
#[derive(Debug, Clone, PartialEq)]
pub struct MultisineSignal {
    /// One period of samples.
    pub samples: Vec<f64>,
    /// Excited harmonic numbers k (frequency k/(N·dt)), ascending.
    pub lines: Vec<usize>,
}

impl Multisine {
    /// Frequency resolution 1/(N·dt), Hz.
    pub fn resolution_hz(&self) -> f64 {
        1.0 / (self.period_samples as f64 * self.dt_s)
    }

    /// Generate one period.
    pub fn generate(&self) -> Result<MultisineSignal, ExcitationError> {
        check_dt(self.dt_s)?;
        check(self.period_samples >= 4, "period_samples", || {
            format!("{}; need ≥ 4", self.period_samples)
        })?;
        check(self.rms.is_finite() && self.rms > 0.0, "rms", || {
            format!("{}; need > 0", self.rms)
        })?;
        check(
            self.f_min_hz.is_finite()
                && self.f_max_hz.is_finite()
                && self.f_min_hz <= self.f_max_hz,
            "f_min_hz",
            || format!("band [{}, {}] Hz is empty", self.f_min_hz, self.f_max_hz),
        )?;
        let n = self.period_samples;
        let df = self.resolution_hz();
        // The tolerance keeps a band edge that is exactly a harmonic inside the band.
        let k_lo = (self.f_min_hz / df - 1e-9).ceil().max(1.0) as usize;
        let k_hi = ((self.f_max_hz / df + 1e-9).floor() as usize).min((n - 1) / 2);
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut lines: Vec<usize> = match self.lines {
            LineSelection::Full => (k_lo..=k_hi).collect(),
            LineSelection::Odd | LineSelection::RandomOdd { .. } => {
                (k_lo..=k_hi).filter(|k| k % 2 == 1).collect()
            }
        };
        if let LineSelection::RandomOdd { group } = self.lines {
            check(group >= 2, "lines.group", || format!("{group}; need ≥ 2"))?;
            let mut kept = Vec::with_capacity(lines.len());
            for chunk in lines.chunks(group) {
                let skip = rng.gen_range(0..chunk.len());
                kept.extend(
                    chunk
                        .iter()
                        .enumerate()
                        .filter(|&(i, _)| i != skip)
                        .map(|(_, &k)| k),
                );
            }
            lines = kept;
        }
        check(!lines.is_empty(), "f_max_hz", || {
            format!(
                "no harmonic of {df} Hz in [{}, {}] Hz",
                self.f_min_hz, self.f_max_hz
            )
        })?;
        let phases: Vec<f64> = lines.iter().map(|_| rng.gen_range(0.0..2.0 * PI)).collect();
        let mut samples: Vec<f64> = (0..n)
            .map(|i| {
                lines
                    .iter()
                    .zip(&phases)
                    .map(|(&k, &p)| (2.0 * PI * (k * i % n) as f64 / n as f64 + p).cos())
                    .sum()
            })
            .collect();
        let rms = (samples.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        for v in &mut samples {
            *v *= self.rms / rms;
        }
        Ok(MultisineSignal { samples, lines })
    }
}

/// A maximum-length pseudo-random binary sequence from an `order`-bit Fibonacci LFSR: period
/// 2^order − 1 bits, values ±`amplitude`, each bit held `samples_per_bit` samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Prbs {
    /// Register length, 2..=20 bits.
    pub order: u32,
    /// Samples per bit (the clock divider).
    pub samples_per_bit: usize,
    /// Level of a 1 bit; a 0 bit is `−amplitude`.
    pub amplitude: f64,
    /// Seed of the register's starting state (any value; the all-zero state is avoided).
    pub seed: u64,
}

/// Feedback taps (1-based bit positions) of a maximal LFSR per order, from the standard tables
/// (Xilinx XAPP052).
fn taps(order: u32) -> Option<&'static [u32]> {
    Some(match order {
        2 => &[2, 1],
        3 => &[3, 2],
        4 => &[4, 3],
        5 => &[5, 3],
        6 => &[6, 5],
        7 => &[7, 6],
        8 => &[8, 6, 5, 4],
        9 => &[9, 5],
        10 => &[10, 7],
        11 => &[11, 9],
        12 => &[12, 6, 4, 1],
        13 => &[13, 4, 3, 1],
        14 => &[14, 5, 3, 1],
        15 => &[15, 14],
        16 => &[16, 15, 13, 4],
        17 => &[17, 14],
        18 => &[18, 11],
        19 => &[19, 6, 2, 1],
        20 => &[20, 17],
        _ => return None,
    })
}

impl Prbs {
    /// Bits per period, 2^order − 1.
    pub fn period_bits(&self) -> usize {
        (1usize << self.order) - 1
    }

    /// `periods` full periods of samples.
    pub fn samples(&self, periods: usize) -> Result<Vec<f64>, ExcitationError> {
        let taps = taps(self.order).ok_or_else(|| ExcitationError {
            field: "order",
            reason: format!("{}; need 2..=20", self.order),
        })?;
        check(self.samples_per_bit > 0, "samples_per_bit", || {
            "0; need ≥ 1".into()
        })?;
        check(self.amplitude.is_finite(), "amplitude", || {
            "not finite".into()
        })?;
        let mask = (1u32 << self.order) - 1;
        let mut state = (self.seed as u32) & mask;
        if state == 0 {
            state = 1;
        }
        let bits = self.period_bits() * periods;
        let mut out = Vec::with_capacity(bits * self.samples_per_bit);
        for _ in 0..bits {
            let level = if state & 1 == 1 {
                self.amplitude
            } else {
                -self.amplitude
            };
            out.extend(std::iter::repeat_n(level, self.samples_per_bit));
            let feedback = taps
                .iter()
                .fold(0, |acc, &t| acc ^ (state >> (self.order - t)) & 1);
            state = (state >> 1) | (feedback << (self.order - 1));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// |X(k)|² of one period by a direct DFT.
    fn power(x: &[f64]) -> Vec<f64> {
        let n = x.len();
        (0..n / 2)
            .map(|k| {
                let (mut re, mut im) = (0.0, 0.0);
                for (i, v) in x.iter().enumerate() {
                    let a = 2.0 * PI * (k * i % n) as f64 / n as f64;
                    re += v * a.cos();
                    im -= v * a.sin();
                }
                re * re + im * im
            })
            .collect()
    }

    proptest! {
        #[test]
        fn multisine_energy_only_on_its_lines(seed in 0u64..1000, n in 64usize..256,
                                              odd in 0usize..3, rms in 0.1f64..100.0) {
            let lines = [LineSelection::Full, LineSelection::Odd,
                         LineSelection::RandomOdd { group: 3 }][odd];
            let ms = Multisine { period_samples: n, dt_s: 1e-3, f_min_hz: 20.0, f_max_hz: 300.0,
                                 rms, lines, seed };
            let sig = ms.generate().unwrap();
            let got = (sig.samples.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
            prop_assert!((got - rms).abs() < 1e-9 * rms);
            let p = power(&sig.samples);
            let total: f64 = p.iter().sum();
            for (k, pk) in p.iter().enumerate() {
                let on = sig.lines.contains(&k);
                if on {
                    prop_assert!(*pk > 1e-3 * total / sig.lines.len() as f64);
                } else {
                    prop_assert!(*pk < 1e-18 * total.max(1.0), "bin {} has {}", k, pk);
                }
                let f = k as f64 * ms.resolution_hz();
                prop_assert!(!on || (19.999..=300.001).contains(&f));
                prop_assert!(!on || lines == LineSelection::Full || k % 2 == 1);
            }
            if let LineSelection::RandomOdd { group } = lines {
                let odd_in_band = (1..n / 2).filter(|k| k % 2 == 1
                    && (19.999..=300.001).contains(&(*k as f64 * ms.resolution_hz()))).count();
                prop_assert_eq!(sig.lines.len(), odd_in_band - odd_in_band.div_ceil(group));
            }
        }

        #[test]
        fn prbs_is_maximal_and_balanced(order in 2u32..=12, seed in any::<u64>(), spb in 1usize..4) {
            let prbs = Prbs { order, samples_per_bit: spb, amplitude: 2.5, seed };
            let two = prbs.samples(2).unwrap();
            let len = prbs.period_bits() * spb;
            prop_assert_eq!(two.len(), 2 * len);
            prop_assert_eq!(&two[..len], &two[len..]);
            let bits: Vec<f64> = two[..len].iter().step_by(spb).copied().collect();
            let ones = bits.iter().filter(|&&v| v > 0.0).count();
            prop_assert_eq!(ones, bits.len() / 2 + 1);
            // Maximal length: no shorter period divides the sequence.
            for p in 1..bits.len() {
                if bits.len() % p == 0 {
                    prop_assert!((0..bits.len()).any(|i| bits[i] != bits[(i + p) % bits.len()]));
                }
            }
        }

        #[test]
        fn chirp_stays_in_amplitude_and_band(f0 in 0.1f64..10.0, ratio in 1.5f64..20.0,
                                             log in any::<bool>(), a in 0.1f64..10.0) {
            let c = Chirp { f0_hz: f0, f1_hz: f0 * ratio, duration_s: 5.0, amplitude: a,
                            sweep: if log { Sweep::Logarithmic } else { Sweep::Linear } };
            let x = c.samples(1e-3).unwrap();
            prop_assert_eq!(x.len(), 5000);
            prop_assert!(x.iter().all(|v| v.abs() <= a + 1e-12));
            prop_assert!((c.frequency_hz(0.0) - f0).abs() < 1e-9);
            prop_assert!((c.frequency_hz(5.0) - f0 * ratio).abs() < 1e-6 * f0 * ratio);
            // Zero crossings per second track the instantaneous frequency near the end.
            let tail = &x[4000..];
            let crossings = tail.windows(2).filter(|w| w[0] < 0.0 && w[1] >= 0.0).count() as f64;
            let mean_f = (c.frequency_hz(4.0) + c.frequency_hz(5.0)) / 2.0;
            prop_assert!((crossings - mean_f).abs() <= 0.1 * mean_f + 1.5);
        }
    }

    #[test]
    fn seeds_reproduce_and_vary_the_signals() {
        let ms = |seed| {
            Multisine {
                period_samples: 128,
                dt_s: 1e-3,
                f_min_hz: 10.0,
                f_max_hz: 200.0,
                rms: 1.0,
                lines: LineSelection::RandomOdd { group: 4 },
                seed,
            }
            .generate()
            .unwrap()
        };
        assert_eq!(ms(3), ms(3));
        assert_ne!(ms(3).samples, ms(4).samples);
        let prbs = |seed| {
            Prbs {
                order: 7,
                samples_per_bit: 1,
                amplitude: 1.0,
                seed,
            }
            .samples(1)
            .unwrap()
        };
        assert_eq!(prbs(9), prbs(9));
        assert_ne!(prbs(9), prbs(10));
    }

    #[test]
    fn steps_hold_each_level() {
        assert_eq!(steps(&[0.0, 1.0], 2).unwrap(), [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(steps(&[], 2).unwrap_err().field, "levels");
    }

    #[test]
    fn bad_settings_name_their_field() {
        let c = Chirp {
            f0_hz: 1.0,
            f1_hz: 600.0,
            duration_s: 1.0,
            amplitude: 1.0,
            sweep: Sweep::Linear,
        };
        assert_eq!(c.samples(1e-3).unwrap_err().field, "f1_hz");
        assert_eq!(c.samples(0.0).unwrap_err().field, "dt_s");
        let p = Prbs {
            order: 40,
            samples_per_bit: 1,
            amplitude: 1.0,
            seed: 1,
        };
        assert_eq!(p.samples(1).unwrap_err().field, "order");
        let m = Multisine {
            period_samples: 64,
            dt_s: 1e-3,
            f_min_hz: 100.0,
            f_max_hz: 10.0,
            rms: 1.0,
            lines: LineSelection::Odd,
            seed: 0,
        };
        assert_eq!(m.generate().unwrap_err().field, "f_min_hz");
    }
}
