//! XY piezo nano-positioning stage of seed 1 (a compliant parallel mechanism for AFM).
//!
//! Per axis `i` (X = 0, Y = 1), with drive `u_i` (V, zero-order hold over the control period):
//! ```text
//! x_i'' = ω²·(q_i − x_i) − 2ζω·x_i'
//! q_i   = g·(u_i − h_i) + c·g·(u_j − h_j) + Σ_k z_ik          (quasi-static target, m)
//! dh_i  = α·du_i − |du_i|·(β·h_i + γ·sgn(du_i)·|h_i|)           (Bouc–Wen, n = 1, volts)
//! z_ik' = (κ_k·g·u_i − z_ik)/τ_k                                (creep, when switched on)
//! ```
//! `g = A·d` is the stage's static gain (stack `d` times the flexure amplification `A`), `c` the
//! crosstalk into the other axis, `ω = 2π·resonance_hz`, `ζ` the damping ratio. The Bouc–Wen
//! state moves with the voltage jump at each sample (rate-independent), integrated in the voltage
//! domain by RK4 in sub-steps of at most 0.1 V; the mechanics (linear, with `q_i` held over the
//! period) by their exact zero-order-hold transition `exp(A·dt)`, computed once per period
//! length; creep by its exact first-order step.

use super::{InvalidPlant, Plant};
use crate::sensor::SensorModel;
use plantlab_shared::params::{BoucWenParams, SEED1_AMPLIFICATION, SEED1_D_M_PER_V};
use serde::{Deserialize, Serialize};

/// Creep of a piezo stack: first-order (Kelvin–Voigt) elements, one per decade of time constant,
/// each of weight `per_decade·g`: their sum approximates the logarithmic creep law
/// `x(t) ≈ x(t0)·(1 + per_decade·log10(t/t0))` over the decades spanned by `tau_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreepParams {
    /// Creep per decade of time, as a fraction of the static displacement (typ. 0.01–0.02).
    pub per_decade: f64,
    /// Time constants of the elements, in s (one per decade).
    pub tau_s: Vec<f64>,
}

impl Default for CreepParams {
    fn default() -> Self {
        Self {
            per_decade: 0.015,
            tau_s: vec![0.01, 0.1, 1.0, 10.0],
        }
    }
}

/// Truth effects the nominal model lacks, switched on per run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiezoStageEffects {
    /// Creep (drift after a step), off when absent.
    pub creep: Option<CreepParams>,
}

/// Parameters of the XY piezo stage (TOML `kind = "piezo_stage"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiezoStageParams {
    /// First resonance of each axis, in Hz.
    pub resonance_hz: f64,
    /// Damping ratio of that mode, dimensionless.
    pub damping_ratio: f64,
    /// Piezo stack coefficient d, in m/V.
    pub stack_d_m_per_v: f64,
    /// Flexure amplification A, dimensionless.
    pub amplification: f64,
    /// Fraction of an axis's displacement that appears on the other axis.
    pub crosstalk: f64,
    /// Bouc–Wen hysteresis of each stack.
    pub bouc_wen: BoucWenParams,
    /// Lowest voltage the amplifier delivers, in V.
    pub u_min_v: f64,
    /// Highest voltage the amplifier delivers, in V.
    pub u_max_v: f64,
    /// One DAC count, in V.
    pub dac_lsb_v: f64,
    /// Position sensor of each axis.
    pub sensor: SensorModel,
    /// Switchable truth effects.
    #[serde(default)]
    pub effects: PiezoStageEffects,
}

impl PiezoStageParams {
    /// The seed-1 stage: 800 Hz, ζ = 0.05, d = 1.62e-7 m/V, A = 5.6, 1 % crosstalk, the seed's
    /// Bouc–Wen set, a semi-bipolar −30…150 V amplifier with a 16-bit DAC (see
    /// `plantlab_shared::params::PiezoStageParams::seed1` for why −30 V), a 1 nm sensor with 1 nm RMS noise,
    /// no effects.
    pub fn seed1() -> Self {
        Self {
            resonance_hz: 800.0,
            damping_ratio: 0.05,
            stack_d_m_per_v: SEED1_D_M_PER_V as f64,
            amplification: SEED1_AMPLIFICATION as f64,
            crosstalk: 0.01,
            bouc_wen: BoucWenParams::SEED1,
            u_min_v: -30.0,
            u_max_v: 150.0,
            dac_lsb_v: 180.0 / 65535.0,
            sensor: SensorModel {
                lsb_m: 1e-9,
                noise_rms_m: 1e-9,
            },
            effects: PiezoStageEffects::default(),
        }
    }

    /// Static gain `g = A·d`, in m/V.
    pub fn gain_m_per_v(&self) -> f64 {
        self.stack_d_m_per_v * self.amplification
    }

    /// Check ranges; the first offending field is named.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        let positive = [
            ("resonance_hz", self.resonance_hz),
            ("damping_ratio", self.damping_ratio),
            ("stack_d_m_per_v", self.stack_d_m_per_v),
            ("amplification", self.amplification),
            ("dac_lsb_v", self.dac_lsb_v),
            ("sensor.lsb_m", self.sensor.lsb_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(InvalidPlant::new(field, v, "must be finite and > 0"));
            }
        }
        let finite = [
            ("crosstalk", self.crosstalk),
            ("u_min_v", self.u_min_v),
            ("u_max_v", self.u_max_v),
            ("sensor.noise_rms_m", self.sensor.noise_rms_m),
            ("bouc_wen.alpha", self.bouc_wen.alpha as f64),
            ("bouc_wen.beta_per_v", self.bouc_wen.beta_per_v as f64),
            ("bouc_wen.gamma_per_v", self.bouc_wen.gamma_per_v as f64),
        ];
        for (field, v) in finite {
            if !v.is_finite() {
                return Err(InvalidPlant::new(field, v, "must be finite"));
            }
        }
        if self.u_max_v <= self.u_min_v {
            return Err(InvalidPlant::new(
                "u_max_v",
                self.u_max_v,
                "must exceed u_min_v",
            ));
        }
        if self.sensor.noise_rms_m < 0.0 {
            let v = self.sensor.noise_rms_m;
            return Err(InvalidPlant::new("sensor.noise_rms_m", v, "must be ≥ 0"));
        }
        if let Some(c) = &self.effects.creep {
            if !(c.per_decade.is_finite() && c.per_decade >= 0.0) {
                let v = c.per_decade;
                return Err(InvalidPlant::new(
                    "effects.creep.per_decade",
                    v,
                    "must be ≥ 0",
                ));
            }
            if let Some(&t) = c.tau_s.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
                return Err(InvalidPlant::new("effects.creep.tau_s", t, "must be > 0"));
            }
        }
        Ok(())
    }
}

/// State of one axis.
#[derive(Debug, Clone, Default)]
struct Axis {
    x: f64,
    v: f64,
    h: f64,
    u: f64,
    creep: Vec<f64>,
}

/// The simulated stage.
#[derive(Debug, Clone)]
pub struct PiezoStage {
    p: PiezoStageParams,
    axes: [Axis; 2],
    omega2: f64,
    two_zeta_omega: f64,
    /// Zero-order-hold transition of `(x, v)` over `transition_dt`: `exp(A·dt)` with
    /// `A = [[0, 1], [−ω², −2ζω]]`; the held target `q` enters as `(I − Φ)·(q, 0)`.
    transition: [[f64; 2]; 2],
    /// Period the transition was computed for, in s (NaN: not yet).
    transition_dt: f64,
    /// Weight of every creep element, `per_decade·g`, in m/V.
    creep_gain: f64,
    /// `exp(−dt/τ_k)` of each creep element for the period `creep_decay_dt`.
    creep_decay: Vec<f64>,
    /// Period the decays were computed for, in s (NaN: not yet).
    creep_decay_dt: f64,
}

/// Largest voltage increment of one RK4 sub-step of the hysteresis, in V.
const HYSTERESIS_SUBSTEP_V: f64 = 0.1;

impl PiezoStage {
    /// A stage at rest (0 V, no hysteresis, no creep) with parameters `p` (validated).
    pub fn new(p: PiezoStageParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let omega = 2.0 * core::f64::consts::PI * p.resonance_hz;
        // One element per decade: each settles over about one decade around its τ, so the sum
        // rises by per_decade of the static displacement per decade of time.
        let (creep_gain, elements) = p.effects.creep.as_ref().map_or((0.0, 0), |c| {
            (c.per_decade * p.gain_m_per_v(), c.tau_s.len())
        });
        let axis = Axis {
            creep: vec![0.0; elements],
            ..Axis::default()
        };
        Ok(Self {
            omega2: omega * omega,
            two_zeta_omega: 2.0 * p.damping_ratio * omega,
            transition: [[1.0, 0.0], [0.0, 1.0]],
            transition_dt: f64::NAN,
            axes: [axis.clone(), axis],
            creep_gain,
            creep_decay: vec![0.0; elements],
            creep_decay_dt: f64::NAN,
            p,
        })
    }

    fn bouc_wen_rate(&self, h: f64, du_sign: f64) -> f64 {
        let bw = &self.p.bouc_wen;
        bw.alpha as f64
            - du_sign * (bw.beta_per_v as f64 * h + bw.gamma_per_v as f64 * du_sign * h.abs())
    }

    /// Move the hysteresis of one axis through the voltage jump `du` (RK4 in the voltage domain).
    fn hysteresis_step(&self, mut h: f64, du: f64) -> f64 {
        if du == 0.0 {
            return h;
        }
        let n = (du.abs() / HYSTERESIS_SUBSTEP_V).ceil().max(1.0);
        let step = du / n;
        let s = du.signum();
        // dh/du = α − sgn(du)·β·h − γ·|h|, i.e. the Bouc–Wen rate divided by u'.
        for _ in 0..n as u64 {
            let k1 = self.bouc_wen_rate(h, s);
            let k2 = self.bouc_wen_rate(h + 0.5 * step * k1, s);
            let k3 = self.bouc_wen_rate(h + 0.5 * step * k2, s);
            let k4 = self.bouc_wen_rate(h + step * k3, s);
            h += step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        h
    }
}

impl Plant for PiezoStage {
    fn inputs(&self) -> usize {
        2
    }

    fn outputs(&self) -> usize {
        2
    }

    fn input_limits(&self) -> (f64, f64) {
        (self.p.u_min_v, self.p.u_max_v)
    }

    fn dac_lsb(&self) -> f64 {
        self.p.dac_lsb_v
    }

    fn sensor(&self) -> &SensorModel {
        &self.p.sensor
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let g = self.p.gain_m_per_v();
        let (lo, hi) = self.input_limits();
        for (i, &ui) in u.iter().take(2).enumerate() {
            let ui = if ui.is_finite() { ui.clamp(lo, hi) } else { lo };
            let du = ui - self.axes[i].u;
            self.axes[i].h = self.hysteresis_step(self.axes[i].h, du);
            self.axes[i].u = ui;
        }
        let stack = [
            g * (self.axes[0].u - self.axes[0].h),
            g * (self.axes[1].u - self.axes[1].h),
        ];
        if self.transition_dt != dt_s {
            let a = nalgebra::Matrix2::new(0.0, 1.0, -self.omega2, -self.two_zeta_omega);
            let phi = (a * dt_s).exp();
            self.transition = [[phi[(0, 0)], phi[(0, 1)]], [phi[(1, 0)], phi[(1, 1)]]];
            self.transition_dt = dt_s;
        }
        let [[p11, p12], [p21, p22]] = self.transition;
        let c = self.p.crosstalk;
        for i in 0..2 {
            let creep: f64 = self.axes[i].creep.iter().sum();
            let q = stack[i] + c * stack[1 - i] + creep;
            let a = &mut self.axes[i];
            // (x, v) ← Φ·(x, v) + (I − Φ)·(q, 0): exact for q held over the period.
            let (x, v) = (a.x, a.v);
            a.x = p11 * x + p12 * v + (1.0 - p11) * q;
            a.v = p21 * x + p22 * v - p21 * q;
        }
        if let Some(creep) = &self.p.effects.creep {
            if self.creep_decay_dt != dt_s {
                for (decay, tau) in self.creep_decay.iter_mut().zip(&creep.tau_s) {
                    *decay = (-dt_s / tau).exp();
                }
                self.creep_decay_dt = dt_s;
            }
            let k = self.creep_gain;
            for a in &mut self.axes {
                for (z, decay) in a.creep.iter_mut().zip(&self.creep_decay) {
                    *z = decay * *z + (1.0 - decay) * k * a.u;
                }
            }
        }
    }

    fn outputs_si(&self, y: &mut [f64]) {
        for (yi, a) in y.iter_mut().zip(&self.axes) {
            *yi = a.x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settle(stage: &mut PiezoStage, u: [f64; 2], seconds: f64) -> [f64; 2] {
        for _ in 0..(seconds / 1e-4) as usize {
            stage.advance(&u, 1e-4);
        }
        let mut y = [0.0; 2];
        stage.outputs_si(&mut y);
        y
    }

    #[test]
    fn static_gain_and_hysteresis_match_the_seed_loop() {
        let mut s = PiezoStage::new(PiezoStageParams::seed1()).unwrap();
        // Ramp up to 140 V slowly: the stage settles on the ascending branch.
        for k in 0..=1400 {
            s.advance(&[k as f64 * 0.1, 0.0], 1e-4);
        }
        let y = settle(&mut s, [140.0, 0.0], 0.05);
        // Stack 18 µm at 140 V, times the amplification 5.6.
        assert!((y[0] - 5.6 * 18.0e-6).abs() < 1.0e-6, "x = {}", y[0]);
        // 1 % crosstalk onto Y.
        assert!((y[1] - 0.01 * y[0]).abs() < 0.05e-6, "y = {}", y[1]);
    }

    #[test]
    fn resonance_rings_at_the_configured_frequency() {
        let mut s = PiezoStage::new(PiezoStageParams::seed1()).unwrap();
        let dt = 1e-5;
        let mut y = [0.0; 2];
        let mut crossings = Vec::new();
        let mut prev = 0.0;
        let target = {
            let mut t = s.clone();
            settle(&mut t, [10.0, 0.0], 0.1)[0]
        };
        for k in 0..2000 {
            s.advance(&[10.0, 0.0], dt);
            s.outputs_si(&mut y);
            let e = y[0] - target;
            if prev < 0.0 && e >= 0.0 {
                crossings.push(k as f64 * dt);
            }
            prev = e;
        }
        let period = (crossings[3] - crossings[1]) / 2.0;
        let f_d = 800.0 * (1.0f64 - 0.05 * 0.05).sqrt();
        assert!((1.0 / period - f_d).abs() < 5.0, "f = {}", 1.0 / period);
    }

    #[test]
    fn mechanics_follow_the_analytic_step_response() {
        // A held target q from rest: x(t) = q·(1 − e^{−ζωt}·(cos ω_d t + ζ/√(1−ζ²)·sin ω_d t)).
        let p = PiezoStageParams::seed1();
        let (omega, zeta) = (
            2.0 * core::f64::consts::PI * p.resonance_hz,
            p.damping_ratio,
        );
        let omega_d = omega * (1.0 - zeta * zeta).sqrt();
        let mut stage = PiezoStage::new(p).unwrap();
        // Below the hysteresis: a small, steady drive, so q is constant after the first period.
        stage.advance(&[1.0, 0.0], 1e-4);
        let q = stage.axes[0].u * stage.p.gain_m_per_v() - stage.axes[0].h * stage.p.gain_m_per_v();
        let mut worst: f64 = 0.0;
        for k in 1..=200 {
            let t = k as f64 * 1e-4;
            let env = (-zeta * omega * t).exp();
            let exact = q
                * (1.0
                    - env
                        * ((omega_d * t).cos()
                            + zeta / (1.0 - zeta * zeta).sqrt() * (omega_d * t).sin()));
            worst = worst.max((stage.axes[0].x - exact).abs());
            stage.advance(&[1.0, 0.0], 1e-4);
        }
        assert!(worst < 1e-9 * q.abs(), "worst {worst:e} of q = {q:e}");
    }

    #[test]
    fn creep_drifts_after_a_step_only_when_switched_on() {
        let mut p = PiezoStageParams::seed1();
        let mut plain = PiezoStage::new(p.clone()).unwrap();
        p.effects.creep = Some(CreepParams::default());
        let mut creeping = PiezoStage::new(p).unwrap();
        let a0 = settle(&mut plain, [80.0, 0.0], 0.05)[0];
        let a1 = settle(&mut plain, [80.0, 0.0], 0.5)[0];
        assert!((a1 - a0).abs() < 1e-9);
        let b0 = settle(&mut creeping, [80.0, 0.0], 0.05)[0];
        let b1 = settle(&mut creeping, [80.0, 0.0], 0.5)[0];
        // About one decade of creep between 0.05 s and 0.55 s: ~1.5 % of the displacement.
        let drift = (b1 - b0) / b0;
        assert!(drift > 0.008 && drift < 0.03, "drift {drift}");
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut p = PiezoStageParams::seed1();
        p.resonance_hz = -1.0;
        assert_eq!(PiezoStage::new(p).unwrap_err().field, "resonance_hz");
        let mut p = PiezoStageParams::seed1();
        p.effects.creep = Some(CreepParams {
            per_decade: 0.01,
            tau_s: vec![1.0, 0.0],
        });
        assert_eq!(PiezoStage::new(p).unwrap_err().field, "effects.creep.tau_s");
    }
}
