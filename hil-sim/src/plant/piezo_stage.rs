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
//! domain by RK4 in sub-steps of at most 0.1 V; the mechanics, when linear (no cubic stiffness),
//! by their exact zero-order-hold transition `exp(A·dt)` computed once per period length, and
//! otherwise by RK4 with `substeps` fixed steps per control period; creep by its exact
//! first-order step.

use super::{InvalidPlant, Plant};
use crate::effects::creep::CreepElements;
pub use crate::effects::CreepParams;
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use plantlab_shared::params::{BoucWenParams, SEED1_AMPLIFICATION, SEED1_D_M_PER_V};
use serde::{Deserialize, Serialize};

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
    /// RK4 steps of the mechanics per control period when the flexure is nonlinear (cubic
    /// stiffness); the linear flexure is stepped exactly.
    pub substeps: u32,
    /// Switchable truth effects (the stage itself models `creep`, `cubic_stiffness` and
    /// `parameter_mismatch`; the signal-level ones are applied by
    /// [`crate::plant::PlantSpec::build`]).
    #[serde(default)]
    pub effects: EffectSet,
}

impl PiezoStageParams {
    /// The seed-1 stage: 800 Hz, ζ = 0.05, d = 1.62e-7 m/V, A = 5.6, 1 % crosstalk, the seed's
    /// Bouc–Wen set, a semi-bipolar −30…150 V amplifier with a 16-bit DAC (see
    /// `plantlab_shared::params::PiezoStageParams::seed1` for why −30 V), a 1 nm sensor with 1 nm RMS noise,
    /// 4 RK4 sub-steps (40 kHz at a 10 kHz control rate), no effects.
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
                lsb: 1e-9,
                noise_rms: 1e-9,
            },
            substeps: 4,
            effects: EffectSet::default(),
        }
    }

    /// The stage as the machine is when `m` says how it differs from the nominal: the mode
    /// frequency scales with `√(k/m)` (the payload adds to the platform's moving mass
    /// [`MOVING_MASS_KG`]) and the damping ratio with `c/√(k·m)`.
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mass = m.mass_scale * (1.0 + m.payload_kg / MOVING_MASS_KG);
        let mut p = self.clone();
        p.resonance_hz *= (m.stiffness_scale / mass).sqrt();
        p.damping_ratio *= m.damping_scale / (m.stiffness_scale * mass).sqrt();
        p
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
            ("sensor.lsb", self.sensor.lsb),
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
            ("sensor.noise_rms", self.sensor.noise_rms),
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
        if self.sensor.noise_rms < 0.0 {
            let v = self.sensor.noise_rms;
            return Err(InvalidPlant::new("sensor.noise_rms", v, "must be ≥ 0"));
        }
        if self.substeps == 0 || self.substeps > 10_000 {
            let v = self.substeps as f64;
            return Err(InvalidPlant::new("substeps", v, "must be 1..=10000"));
        }
        Ok(())
    }
}

/// Moving mass of one axis's platform, in kg: a small AFM flexure stage (the seed gives none).
pub const MOVING_MASS_KG: f64 = 0.05;

/// State of one axis.
#[derive(Debug, Clone)]
struct Axis {
    x: f64,
    v: f64,
    h: f64,
    u: f64,
    creep: Option<CreepElements>,
}

/// The simulated stage.
#[derive(Debug, Clone)]
pub struct PiezoStage {
    p: PiezoStageParams,
    axes: [Axis; 2],
    omega2: f64,
    two_zeta_omega: f64,
    /// Cubic stiffening `c/x_fs²` (0: linear flexure), in 1/m².
    cubic_per_m2: f64,
    /// Zero-order-hold transition of `(x, v)` over `transition_dt` for the linear flexure:
    /// `exp(A·dt)` with `A = [[0, 1], [−ω², −2ζω]]`; the held target `q` enters as
    /// `(I − Φ)·(q, 0)`.
    transition: [[f64; 2]; 2],
    /// Period the transition was computed for, in s (NaN: not yet).
    transition_dt: f64,
}

/// Largest voltage increment of one RK4 sub-step of the hysteresis, in V.
const HYSTERESIS_SUBSTEP_V: f64 = 0.1;

impl PiezoStage {
    /// A stage at rest (0 V, no hysteresis, no creep) with parameters `p` (validated); its
    /// `creep`, `cubic_stiffness` and `parameter_mismatch` effects are modelled here.
    pub fn new(p: PiezoStageParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let omega = 2.0 * core::f64::consts::PI * p.resonance_hz;
        // Creep grows from the stack's static displacement g·u (see `advance`).
        let axis = Axis {
            x: 0.0,
            v: 0.0,
            h: 0.0,
            u: 0.0,
            creep: p.effects.creep.as_ref().map(CreepElements::new),
        };
        let stroke = p.gain_m_per_v() * (p.u_max_v - p.u_min_v);
        let cubic_per_m2 = p
            .effects
            .cubic_stiffness
            .map_or(0.0, |c| c.coefficient.unwrap_or(0.2) / (stroke * stroke));
        Ok(Self {
            omega2: omega * omega,
            two_zeta_omega: 2.0 * p.damping_ratio * omega,
            axes: [axis.clone(), axis],
            cubic_per_m2,
            transition: [[1.0, 0.0], [0.0, 1.0]],
            transition_dt: f64::NAN,
            p,
        })
    }

    /// The hysteretic voltage `h` of each axis (X, Y), in V: the stack displaces `g·(u − h)`.
    pub fn hysteresis_v(&self) -> [f64; 2] {
        [self.axes[0].h, self.axes[1].h]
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

    fn sensor(&self, _output: usize) -> SensorModel {
        self.p.sensor
    }

    fn output_span(&self, _output: usize) -> f64 {
        self.p.gain_m_per_v() * (self.p.u_max_v - self.p.u_min_v)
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
        let c = self.p.crosstalk;
        let linear = self.cubic_per_m2 == 0.0;
        if linear && self.transition_dt != dt_s {
            let a = nalgebra::Matrix2::new(0.0, 1.0, -self.omega2, -self.two_zeta_omega);
            let phi = (a * dt_s).exp();
            self.transition = [[phi[(0, 0)], phi[(0, 1)]], [phi[(1, 0)], phi[(1, 1)]]];
            self.transition_dt = dt_s;
        }
        let [[p11, p12], [p21, p22]] = self.transition;
        let h = dt_s / self.p.substeps as f64;
        let (w2, tzw, k3) = (self.omega2, self.two_zeta_omega, self.cubic_per_m2);
        for i in 0..2 {
            let creep = self.axes[i].creep.as_ref().map_or(0.0, CreepElements::sum);
            let q = stack[i] + c * stack[1 - i] + creep;
            let a = &mut self.axes[i];
            if linear {
                // (x, v) ← Φ·(x, v) + (I − Φ)·(q, 0): exact for q held over the period.
                let (x, v) = (a.x, a.v);
                a.x = p11 * x + p12 * v + (1.0 - p11) * q;
                a.v = p21 * x + p22 * v - p21 * q;
                continue;
            }
            let f = |x: f64, v: f64| (v, w2 * (q - x - k3 * x * x * x) - tzw * v);
            for _ in 0..self.p.substeps {
                let (k1x, k1v) = f(a.x, a.v);
                let (k2x, k2v) = f(a.x + 0.5 * h * k1x, a.v + 0.5 * h * k1v);
                let (k3x, k3v) = f(a.x + 0.5 * h * k2x, a.v + 0.5 * h * k2v);
                let (k4x, k4v) = f(a.x + h * k3x, a.v + h * k3v);
                a.x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                a.v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
        for a in &mut self.axes {
            if let Some(creep) = &mut a.creep {
                creep.advance(g * a.u, dt_s);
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
    }
}
