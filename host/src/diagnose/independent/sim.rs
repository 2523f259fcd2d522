//! The independent tier's own continuous-time simulator: a mechanical plant (mass, spring,
//! damper, optionally behind a first-order actuator) with one textbook effect, integrated by
//! fixed-step fourth-order Runge–Kutta at a step well below the sample period, the input
//! evaluated inside the substeps as the signal really behaves between samples (held, linear
//! between samples, or a smooth formula), and a sensor sampled at the sample instants.
//!
//! Memory elements (backlash play, Bouc–Wen hysteresis, the sensor's play) are carried from
//! substep to substep: within one substep the play's output is its exact value for a monotone
//! input (the clamp of the stored position), and Bouc–Wen's variable is extrapolated to first
//! order in the input's change, so those effects converge at first order in the substep (the
//! plant's smooth part at fourth order).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use std::f64::consts::TAU;

/// How the input behaves between its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Intersample {
    /// Held over each sample period (a zero-order hold: a DAC's staircase).
    Held,
    /// A straight line from one sample to the next (a first-order hold).
    Linear,
    /// A smooth signal whose samples are its continuous-time formula's values.
    Smooth,
}

/// The input signal of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExcitationKind {
    /// Ten sines log-spaced over the band, random phases (smooth).
    Multisine,
    /// Random levels held for random times of the order of the plant's period (held).
    RandomSteps,
    /// Eighty sines evenly spaced over the band, Rayleigh amplitudes and random phases: a
    /// band-limited Gaussian noise as a continuous-time formula (smooth).
    BandLimitedNoise,
    /// Samples of a band-limited noise joined by straight lines (linear between samples).
    LinearProfile,
}

impl ExcitationKind {
    /// The signal's behaviour between samples.
    pub fn intersample(self) -> Intersample {
        match self {
            ExcitationKind::Multisine | ExcitationKind::BandLimitedNoise => Intersample::Smooth,
            ExcitationKind::RandomSteps => Intersample::Held,
            ExcitationKind::LinearProfile => Intersample::Linear,
        }
    }
}

/// An input signal defined at every instant (before t = 0 it is its value at 0).
#[derive(Debug, Clone)]
pub struct Signal {
    intersample: Intersample,
    /// Sample period, s.
    dt_s: f64,
    /// Sample values (held and linear signals).
    samples: Vec<f64>,
    /// (amplitude, frequency Hz, phase rad) of a smooth signal's sines.
    tones: Vec<(f64, f64, f64)>,
    /// A smooth signal's values on a grid of `table_step_s` from 0 (see [`Signal::tabulate`]).
    table: Vec<f64>,
    table_step_s: f64,
}

/// Tones of a multisine.
const MULTISINE_TONES: usize = 10;
/// Tones of a band-limited noise.
const NOISE_TONES: usize = 80;

impl Signal {
    /// A zero-mean `kind` signal of peak (over its samples) `peak`, `samples` long at `dt_s`,
    /// with content in `band_hz` and random holds in `hold_s` (random steps), from `seed`.
    pub fn new(
        kind: ExcitationKind,
        band_hz: (f64, f64),
        hold_s: (f64, f64),
        peak: f64,
        dt_s: f64,
        samples: usize,
        seed: u64,
    ) -> Signal {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (f0, f1) = band_hz;
        let mut signal = Signal {
            intersample: kind.intersample(),
            dt_s,
            samples: Vec::new(),
            tones: Vec::new(),
            table: Vec::new(),
            table_step_s: 1.0,
        };
        match kind {
            ExcitationKind::RandomSteps => {
                while signal.samples.len() < samples {
                    let level: f64 = rng.gen_range(-1.0..1.0);
                    let hold = (rng.gen_range(hold_s.0..hold_s.1) / dt_s).round() as usize;
                    let k = hold.clamp(1, samples - signal.samples.len());
                    signal.samples.extend(std::iter::repeat_n(level, k));
                }
            }
            ExcitationKind::Multisine => {
                signal.tones = (0..MULTISINE_TONES)
                    .map(|i| {
                        let f = f0 * (f1 / f0).powf(i as f64 / (MULTISINE_TONES - 1) as f64);
                        (1.0, f, rng.gen_range(0.0..TAU))
                    })
                    .collect();
            }
            ExcitationKind::BandLimitedNoise | ExcitationKind::LinearProfile => {
                signal.tones = (0..NOISE_TONES)
                    .map(|i| {
                        let f = f0 + (f1 - f0) * i as f64 / (NOISE_TONES - 1) as f64;
                        let (a, b): (f64, f64) = (
                            StandardNormal.sample(&mut rng),
                            StandardNormal.sample(&mut rng),
                        );
                        (a.hypot(b), f, rng.gen_range(0.0..TAU))
                    })
                    .collect();
                if kind == ExcitationKind::LinearProfile {
                    signal.samples = (0..samples)
                        .map(|k| signal.smooth_at(k as f64 * dt_s))
                        .collect();
                    signal.tones.clear();
                    signal.intersample = Intersample::Linear;
                }
            }
        }
        let largest = (0..samples)
            .map(|k| signal.at(k as f64 * dt_s).abs())
            .fold(1e-300, f64::max);
        let scale = peak / largest;
        signal.samples.iter_mut().for_each(|v| *v *= scale);
        signal.tones.iter_mut().for_each(|t| t.0 *= scale);
        signal
    }

    /// A signal held at `samples` (a zero-order hold) or joined linearly, at period `dt_s`.
    pub fn from_samples(intersample: Intersample, samples: Vec<f64>, dt_s: f64) -> Signal {
        Signal {
            intersample,
            dt_s,
            samples,
            tones: Vec::new(),
            table: Vec::new(),
            table_step_s: 1.0,
        }
    }

    /// A smooth signal: the sum of `tones` (amplitude, frequency Hz, phase rad) sines.
    pub fn from_tones(tones: Vec<(f64, f64, f64)>) -> Signal {
        Signal {
            intersample: Intersample::Smooth,
            dt_s: 1.0,
            samples: Vec::new(),
            tones,
            table: Vec::new(),
            table_step_s: 1.0,
        }
    }

    /// Keep a smooth signal's values at every `step_s` from 0 to `until_s`: the integrator asks
    /// for them again and again (every stage of every substep, for every machine played the same
    /// input), and a sum of many sines is the costliest part of a step. Times off the grid are
    /// still evaluated from the formula, so the signal is unchanged.
    pub fn tabulate(&mut self, step_s: f64, until_s: f64) {
        if self.intersample != Intersample::Smooth {
            return;
        }
        let n = (until_s / step_s).ceil() as usize + 1;
        self.table = (0..n).map(|i| self.smooth_at(i as f64 * step_s)).collect();
        self.table_step_s = step_s;
    }

    /// How the signal behaves between samples.
    pub fn intersample(&self) -> Intersample {
        self.intersample
    }

    fn smooth_at(&self, t_s: f64) -> f64 {
        self.tones
            .iter()
            .map(|(a, f, ph)| a * (TAU * f * t_s + ph).sin())
            .sum()
    }

    /// The value at time `t_s` (s).
    pub fn at(&self, t_s: f64) -> f64 {
        let t = t_s.max(0.0);
        match self.intersample {
            Intersample::Smooth => {
                let x = t / self.table_step_s;
                let i = x.round();
                match self.table.get(i as usize) {
                    Some(&v) if (x - i).abs() < 1e-6 => v,
                    _ => self.smooth_at(t),
                }
            }
            Intersample::Held | Intersample::Linear => {
                let Some(&last) = self.samples.last() else {
                    return 0.0;
                };
                // The substeps land on sample instants up to rounding: a relative nudge keeps
                // a held signal's jump at the instant itself.
                let x = t / self.dt_s * (1.0 + 1e-12);
                let k = x.floor() as usize;
                if k + 1 >= self.samples.len() {
                    return last;
                }
                match self.intersample {
                    Intersample::Held => self.samples[k],
                    _ => {
                        let frac = x - k as f64;
                        self.samples[k] + frac * (self.samples[k + 1] - self.samples[k])
                    }
                }
            }
        }
    }
}

/// A mechanical plant: a mass on a spring and damper, driven through a gain, optionally behind
/// a first-order actuator (the third-order plant).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mechanics {
    /// Moving mass, kg.
    pub mass_kg: f64,
    /// Viscous damping, N·s/m.
    pub damping_n_s_per_m: f64,
    /// Spring stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Force per unit of input, N per input unit (1 for a force input in N).
    pub force_per_input: f64,
    /// Time constant of the actuator's force build-up, s (`None`: the force follows the input).
    pub actuator_tau_s: Option<f64>,
}

impl Mechanics {
    /// A mass `mass_kg` on a spring tuned to `natural_hz` with damping ratio `damping_ratio`,
    /// its force `force_per_input` times the input, built up with `actuator_tau_s`.
    pub fn oscillator(
        mass_kg: f64,
        natural_hz: f64,
        damping_ratio: f64,
        force_per_input: f64,
        actuator_tau_s: Option<f64>,
    ) -> Mechanics {
        let k = mass_kg * (TAU * natural_hz).powi(2);
        Mechanics {
            mass_kg,
            damping_n_s_per_m: 2.0 * damping_ratio * (k * mass_kg).sqrt(),
            stiffness_n_per_m: k,
            force_per_input,
            actuator_tau_s,
        }
    }

    /// The transfer function from input to position, descending powers of s:
    /// g / ((τs + 1)(m s² + c s + k)).
    pub fn transfer_function(&self) -> (Vec<f64>, Vec<f64>) {
        let (m, c, k) = (self.mass_kg, self.damping_n_s_per_m, self.stiffness_n_per_m);
        let den = match self.actuator_tau_s {
            None => vec![m, c, k],
            Some(tau) => vec![tau * m, tau * c + m, tau * k + c, k],
        };
        (vec![self.force_per_input], den)
    }

    /// Undamped natural frequency, Hz.
    pub fn natural_frequency_hz(&self) -> f64 {
        (self.stiffness_n_per_m / self.mass_kg).sqrt() / TAU
    }

    /// Static position per unit of input, m.
    pub fn static_gain_m(&self) -> f64 {
        self.force_per_input / self.stiffness_n_per_m
    }
}

/// Bouc–Wen hysteresis on the input, in the input's units: the drive is `w − h` with
/// ḣ = a·ẇ − β·|ẇ|·h − γ·ẇ·|h| (exponent 1), so h stays within a/(β + γ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoucWen {
    /// Share of the input's change that goes into the hysteretic part (dimensionless).
    pub a: f64,
    /// β, per input unit.
    pub beta_per_unit: f64,
    /// γ, per input unit.
    pub gamma_per_unit: f64,
}

impl BoucWen {
    /// dh/dw for an input moving in direction `sign`.
    fn slope(&self, h: f64, sign: f64) -> f64 {
        self.a - (self.beta_per_unit * sign * h + self.gamma_per_unit * h.abs())
    }

    /// h after the input moves by `dw` from h (four RK4 steps in w: the law is rate-independent,
    /// so it is integrated over the input's own change).
    fn advance(&self, h: f64, dw: f64) -> f64 {
        let sign = dw.signum();
        // Steps of at most half the law's own scale 1/(β + γ) in w keep RK4 well inside its
        // stability region.
        let steps = (dw.abs() * (self.beta_per_unit + self.gamma_per_unit) / 0.5)
            .ceil()
            .max(1.0);
        let step = dw / steps;
        (0..steps as usize).fold(h, |h, _| {
            let k1 = self.slope(h, sign);
            let k2 = self.slope(h + 0.5 * step * k1, sign);
            let k3 = self.slope(h + 0.5 * step * k2, sign);
            let k4 = self.slope(h + step * k3, sign);
            h + step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        })
    }
}

/// One textbook effect, in the physical terms of the machine.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Effect {
    /// The machine as modelled.
    None,
    /// A dead time between the command and the actuator.
    Delay {
        /// Delay, s.
        delay_s: f64,
    },
    /// A first-order lag on the command, not in the model.
    ActuatorLag {
        /// Time constant, s.
        tau_s: f64,
    },
    /// The command clipped symmetrically.
    Saturation {
        /// Limit, input units.
        limit: f64,
    },
    /// No drive within ± half the width around zero; beyond it the command less the half width.
    DeadZone {
        /// Half width, input units.
        half_width: f64,
    },
    /// A play between the command and the drive (input-side backlash).
    InputBacklash {
        /// Half the play, input units.
        half_width: f64,
    },
    /// A play between the mass and the sensor (output-side backlash).
    OutputBacklash {
        /// Half the play, m.
        half_width_m: f64,
    },
    /// Coulomb friction on the mass, Fc·tanh(v / v_ε) (a steep smooth sign).
    Coulomb {
        /// Coulomb force, N.
        force_n: f64,
        /// Velocity of the smoothing, m/s.
        smoothing_m_per_s: f64,
    },
    /// Stribeck friction on the mass, (Fc + (Fs − Fc)·exp(−(v/vs)²))·tanh(v / v_ε).
    Stribeck {
        /// Coulomb force, N.
        coulomb_n: f64,
        /// Static (breakaway) force, N.
        static_n: f64,
        /// Stribeck velocity, m/s.
        stribeck_m_per_s: f64,
        /// Velocity of the smoothing, m/s.
        smoothing_m_per_s: f64,
    },
    /// Bouc–Wen hysteresis on the command.
    Hysteresis(BoucWen),
    /// Creep: Kelvin–Voigt elements in series with the spring, each adding `share_each` of the
    /// spring's deflection with its own time constant (log-spaced: a log(t)-like response).
    Creep {
        /// Time constants, s.
        tau_s: Vec<f64>,
        /// Each element's static deflection per spring deflection (dimensionless).
        share_each: f64,
    },
    /// An extra lightly damped mode in parallel with the plant's.
    Resonance {
        /// Its natural frequency, Hz.
        frequency_hz: f64,
        /// Its damping ratio.
        damping_ratio: f64,
        /// Its static deflection per the plant's (dimensionless).
        share: f64,
    },
    /// A hardening spring: the restoring force k·x + k₃·x³.
    CubicStiffness {
        /// k₃, N/m³.
        k3_n_per_m3: f64,
    },
    /// The sensor rounds to a step.
    Quantization {
        /// Step, m.
        lsb_m: f64,
    },
    /// The sensor's offset drifts: a ramp plus a random walk.
    Drift {
        /// Ramp, m/s.
        rate_m_per_s: f64,
        /// Standard deviation of the walk's step per sample, m.
        walk_m: f64,
    },
}

impl Effect {
    /// The contract's effect name.
    pub fn contract_name(&self) -> &'static str {
        match self {
            Effect::None => "none",
            Effect::Delay { .. } => "delay",
            Effect::ActuatorLag { .. } => "actuator_lag",
            Effect::Saturation { .. } => "saturation",
            Effect::DeadZone { .. } => "dead_zone",
            Effect::InputBacklash { .. } | Effect::OutputBacklash { .. } => "backlash",
            Effect::Coulomb { .. } => "coulomb_friction",
            Effect::Stribeck { .. } => "stribeck_friction",
            Effect::Hysteresis(_) => "hysteresis",
            Effect::Creep { .. } => "creep",
            Effect::Resonance { .. } => "resonance",
            Effect::CubicStiffness { .. } => "cubic_stiffness",
            Effect::Quantization { .. } => "quantization",
            Effect::Drift { .. } => "drift",
        }
    }
}

/// The sensor's noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Noise {
    /// RMS, m.
    pub rms_m: f64,
    /// AR(1) coefficient (0: white).
    pub ar1: f64,
}

/// Substeps of the integration per sample period (the step is dt/20).
pub const SUBSTEPS: usize = 20;

/// The continuous state: position, velocity, actuator force, lag, resonance (position,
/// velocity), creep elements.
const X: usize = 0;
const V: usize = 1;
const FORCE: usize = 2;
const LAG: usize = 3;
const RES_X: usize = 4;
const RES_V: usize = 5;
const CREEP: usize = 6;
/// Creep elements at most.
pub const MAX_CREEP_ELEMENTS: usize = 4;
const STATES: usize = CREEP + MAX_CREEP_ELEMENTS;

type State = [f64; STATES];

/// A machine: mechanics with one effect.
#[derive(Debug, Clone)]
pub struct Machine {
    /// The mechanics.
    pub mechanics: Mechanics,
    /// The effect.
    pub effect: Effect,
}

/// Memory carried between substeps.
#[derive(Debug, Clone, Copy, Default)]
struct Memory {
    /// The input play's output (input units).
    play_in: f64,
    /// Bouc–Wen's variable h and the input it was last advanced to.
    hysteresis: f64,
    hysteresis_w: f64,
    /// The sensor play's output (m).
    play_out_m: f64,
}

impl Machine {
    /// The command after delay and lag, before the input nonlinearity.
    fn command(&self, signal: &Signal, t_s: f64, s: &State) -> f64 {
        match &self.effect {
            Effect::Delay { delay_s } => signal.at(t_s - delay_s),
            Effect::ActuatorLag { .. } => s[LAG],
            _ => signal.at(t_s),
        }
    }

    /// The drive after the input nonlinearity, for command `w` and memory `mem`.
    fn drive(&self, w: f64, mem: &Memory) -> f64 {
        match &self.effect {
            Effect::Saturation { limit } => w.clamp(-limit, *limit),
            Effect::DeadZone { half_width } => w.signum() * (w.abs() - half_width).max(0.0),
            Effect::InputBacklash { half_width } => {
                mem.play_in.clamp(w - half_width, w + half_width)
            }
            Effect::Hysteresis(bw) => {
                let dw = w - mem.hysteresis_w;
                w - (mem.hysteresis + bw.slope(mem.hysteresis, dw.signum()) * dw)
            }
            _ => w,
        }
    }

    fn derivative(&self, signal: &Signal, t_s: f64, s: &State, mem: &Memory) -> State {
        let p = &self.mechanics;
        let mut d = [0.0; STATES];
        let w = self.command(signal, t_s, s);
        if let Effect::ActuatorLag { tau_s } = self.effect {
            d[LAG] = (signal.at(t_s) - s[LAG]) / tau_s;
        }
        let commanded_force = p.force_per_input * self.drive(w, mem);
        let force = match p.actuator_tau_s {
            Some(tau) => {
                d[FORCE] = (commanded_force - s[FORCE]) / tau;
                s[FORCE]
            }
            None => commanded_force,
        };
        let (x, v) = (s[X], s[V]);
        let spring = p.stiffness_n_per_m * x
            + match self.effect {
                Effect::CubicStiffness { k3_n_per_m3 } => k3_n_per_m3 * x.powi(3),
                _ => 0.0,
            };
        let friction = match self.effect {
            Effect::Coulomb {
                force_n,
                smoothing_m_per_s,
            } => force_n * (v / smoothing_m_per_s).tanh(),
            Effect::Stribeck {
                coulomb_n,
                static_n,
                stribeck_m_per_s,
                smoothing_m_per_s,
            } => {
                (coulomb_n + (static_n - coulomb_n) * (-(v / stribeck_m_per_s).powi(2)).exp())
                    * (v / smoothing_m_per_s).tanh()
            }
            _ => 0.0,
        };
        d[X] = v;
        d[V] = (force - p.damping_n_s_per_m * v - spring - friction) / p.mass_kg;
        match &self.effect {
            Effect::Resonance {
                frequency_hz,
                damping_ratio,
                share,
            } => {
                let w_n = TAU * frequency_hz;
                d[RES_X] = s[RES_V];
                d[RES_V] = w_n * w_n * (share * force / p.stiffness_n_per_m - s[RES_X])
                    - 2.0 * damping_ratio * w_n * s[RES_V];
            }
            Effect::Creep { tau_s, share_each } => {
                for (i, tau) in tau_s.iter().take(MAX_CREEP_ELEMENTS).enumerate() {
                    d[CREEP + i] = (share_each * x - s[CREEP + i]) / tau;
                }
            }
            _ => {}
        }
        d
    }

    /// The position the sensor sees (before its play), m.
    fn position_m(&self, s: &State) -> f64 {
        s[X] + s[RES_X] + s[CREEP..].iter().sum::<f64>()
    }

    /// Bring the memory elements to the state `s` at `t_s`.
    fn update_memory(&self, signal: &Signal, t_s: f64, s: &State, mem: &mut Memory) {
        let w = self.command(signal, t_s, s);
        match &self.effect {
            Effect::InputBacklash { half_width } => {
                mem.play_in = mem.play_in.clamp(w - half_width, w + half_width);
            }
            Effect::Hysteresis(bw) => {
                mem.hysteresis = bw.advance(mem.hysteresis, w - mem.hysteresis_w);
                mem.hysteresis_w = w;
            }
            Effect::OutputBacklash { half_width_m } => {
                let x = self.position_m(s);
                mem.play_out_m = mem.play_out_m.clamp(x - half_width_m, x + half_width_m);
            }
            _ => {}
        }
    }

    /// The sensor's noise-free reading of the position (after its play), m.
    fn reading_m(&self, s: &State, mem: &Memory) -> f64 {
        match self.effect {
            Effect::OutputBacklash { .. } => mem.play_out_m,
            _ => self.position_m(s),
        }
    }

    /// The noise-free position read at each of `samples` sample instants `k·dt_s` (k from 0),
    /// the machine at rest at t = 0, integrated with `substeps` RK4 steps per sample.
    pub fn run(&self, signal: &Signal, dt_s: f64, samples: usize, substeps: usize) -> Vec<f64> {
        let mut s: State = [0.0; STATES];
        let mut mem = Memory::default();
        let h = dt_s / substeps as f64;
        let mut out = Vec::with_capacity(samples);
        for k in 0..samples {
            out.push(self.reading_m(&s, &mem));
            for j in 0..substeps {
                let t = (k * substeps + j) as f64 * h;
                let add = |a: &State, b: &State, f: f64| -> State {
                    std::array::from_fn(|i| a[i] + f * b[i])
                };
                let k1 = self.derivative(signal, t, &s, &mem);
                let k2 = self.derivative(signal, t + 0.5 * h, &add(&s, &k1, 0.5 * h), &mem);
                let k3 = self.derivative(signal, t + 0.5 * h, &add(&s, &k2, 0.5 * h), &mem);
                let k4 = self.derivative(signal, t + h, &add(&s, &k3, h), &mem);
                s = std::array::from_fn(|i| {
                    s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                });
                self.update_memory(signal, t + h, &s, &mut mem);
            }
        }
        out
    }

    /// The sensor's samples of `clean` (the noise-free reading from [`Machine::run`]): the
    /// effect's drift and rounding, and `noise` from `seed`, m.
    pub fn sense(&self, clean: &[f64], dt_s: f64, noise: Noise, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // The drift's walk has its own stream: the noise is the same with or without it.
        let mut walk_rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, 1));
        let innovation = noise.rms_m * (1.0 - noise.ar1 * noise.ar1).sqrt();
        let first: f64 = StandardNormal.sample(&mut rng);
        let mut coloured = noise.rms_m * first;
        let mut walk = 0.0;
        clean
            .iter()
            .enumerate()
            .map(|(k, &y)| {
                let n = coloured;
                let e: f64 = StandardNormal.sample(&mut rng);
                coloured = noise.ar1 * coloured + innovation * e;
                let drift = match self.effect {
                    Effect::Drift {
                        rate_m_per_s,
                        walk_m,
                    } => {
                        let step: f64 = StandardNormal.sample(&mut walk_rng);
                        walk += walk_m * step;
                        rate_m_per_s * k as f64 * dt_s + walk
                    }
                    _ => 0.0,
                };
                let measured = y + drift + n;
                match self.effect {
                    Effect::Quantization { lsb_m } => (measured / lsb_m).round() * lsb_m,
                    _ => measured,
                }
            })
            .collect()
    }
}

/// The response from rest of the transfer function `num/den` (descending powers of s, proper)
/// to `signal`, sampled at `k·dt_s`: its controllable canonical state space integrated by RK4
/// with `substeps` steps per sample — a route apart from [`Machine::run`]'s physical states, to
/// check a nominal written as a transfer function against the machine it describes.
pub fn transfer_function_response(
    num: &[f64],
    den: &[f64],
    signal: &Signal,
    dt_s: f64,
    samples: usize,
    substeps: usize,
) -> Vec<f64> {
    let n = den.len().saturating_sub(1);
    if n == 0 || den[0] == 0.0 {
        return vec![0.0; samples];
    }
    let a: Vec<f64> = den[1..].iter().map(|v| v / den[0]).collect();
    // Numerator padded to n + 1 coefficients (descending), divided by the leading den.
    let mut b = vec![0.0; n + 1];
    for (i, v) in num.iter().rev().enumerate().take(n + 1) {
        b[n - i] = v / den[0];
    }
    let d0 = b[0];
    // c_i for x_i (x_1 the lowest derivative): b_{n-i+1}... in ascending powers.
    let c: Vec<f64> = (0..n).map(|i| b[n - i] - d0 * a[n - 1 - i]).collect();
    let deriv = |x: &[f64], u: f64| -> Vec<f64> {
        let mut dx = vec![0.0; n];
        dx[..n - 1].copy_from_slice(&x[1..n]);
        dx[n - 1] = u - (0..n).map(|i| a[n - 1 - i] * x[i]).sum::<f64>();
        dx
    };
    let mut x = vec![0.0; n];
    let h = dt_s / substeps as f64;
    let mut out = Vec::with_capacity(samples);
    for k in 0..samples {
        let t = k as f64 * dt_s;
        out.push(c.iter().zip(&x).map(|(c, x)| c * x).sum::<f64>() + d0 * signal.at(t));
        for j in 0..substeps {
            let t = (k * substeps + j) as f64 * h;
            let at = |x: &[f64], d: &[f64], f: f64| -> Vec<f64> {
                x.iter().zip(d).map(|(x, d)| x + f * d).collect()
            };
            let k1 = deriv(&x, signal.at(t));
            let k2 = deriv(&at(&x, &k1, 0.5 * h), signal.at(t + 0.5 * h));
            let k3 = deriv(&at(&x, &k2, 0.5 * h), signal.at(t + 0.5 * h));
            let k4 = deriv(&at(&x, &k3, h), signal.at(t + h));
            for i in 0..n {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }
    out
}

/// Uniform random seeds from a case seed (each stream of a case its own).
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream);
    rng.gen()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 Hz, ζ = 0.05 mass–spring–damper (0.5 kg), force in N.
    fn msd() -> Mechanics {
        Mechanics::oscillator(0.5, 10.0, 0.05, 1.0, None)
    }

    fn clean(m: Mechanics) -> Machine {
        Machine {
            mechanics: m,
            effect: Effect::None,
        }
    }

    /// The play follows a reversing input only after it crosses the play's width, and the
    /// Bouc–Wen variable stays within a/(β + γ).
    #[test]
    fn the_memory_elements_behave_as_their_laws_say() {
        let p = msd();
        let dt = 1e-3;
        // Slow triangle, 0 → 10 → 0 N over 4 s: quasi-static, x ≈ drive/k.
        let tri: Vec<f64> = (0..4000)
            .map(|k| 10.0 * (1.0 - ((k as f64 - 2000.0) / 2000.0).abs()))
            .collect();
        let u = Signal::from_samples(Intersample::Linear, tri, dt);
        let play = Machine {
            mechanics: p,
            effect: Effect::InputBacklash { half_width: 1.0 },
        };
        let x = play.run(&u, dt, 4000, SUBSTEPS);
        let k = p.stiffness_n_per_m;
        // Rising, the drive trails the input by the half width; falling, it leads it.
        assert!((x[1000] * k - 4.0).abs() < 0.05, "{}", x[1000] * k);
        assert!((x[3000] * k - 6.0).abs() < 0.05, "{}", x[3000] * k);
        let bw = BoucWen {
            a: 0.3,
            beta_per_unit: 0.1,
            gamma_per_unit: 0.1,
        };
        let bound = bw.a / (bw.beta_per_unit + bw.gamma_per_unit);
        let h = bw.advance(0.0, 100.0);
        assert!(
            h <= bound * (1.0 + 1e-9) && h > 0.99 * bound,
            "{h} vs {bound}"
        );
    }

    /// AR(1) noise has the RMS asked for and the lag-one correlation of its coefficient.
    #[test]
    fn coloured_noise_has_its_rms_and_correlation() {
        let m = clean(msd());
        let noise = Noise {
            rms_m: 2e-5,
            ar1: 0.9,
        };
        let y = m.sense(&vec![0.0; 40_000], 1e-3, noise, 11);
        let n = y.len() as f64;
        let rms = (y.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let r1 = y.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (n * rms * rms);
        assert!((rms / noise.rms_m - 1.0).abs() < 0.1, "{rms}");
        assert!((r1 - 0.9).abs() < 0.03, "{r1}");
    }
}
