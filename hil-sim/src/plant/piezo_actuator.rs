//! Linear piezoelectric actuator with multistage amplification (seed 5, Li, Tong & Li 2024).
//!
//! ```text
//! P(u)  = Σ w_i·play_{r_i}(u)                                (Prandtl–Ishlinskii, volts)
//! q     = g·ρ(load)·(P + a·P²/u_max)                          (asymmetric static map, m)
//! x''   = a0·(q − x) − a1·x'                                  (G(s) = a0/(s² + a1·s + a0))
//! ```
//! `a0 = 3376.77 s⁻²`, `a1 = 18.59 s⁻¹` are the seed's identified G(s) (ωn = 58.1 rad/s,
//! ζ = 0.16). The seed's hysteresis weights are not legible: eight play operators of radii
//! 0, 15, …, 105 V with weights falling as 1/(i+1), and a quadratic output term `a = 0.15` make
//! the loop asymmetric (the ascending and descending branches bend differently). The gain `g`
//! is set so that the first ascent 0 → 150 V ends at the seed's 558.3 µm. The amplification
//! falls with the load as the seed's table (683.0/671.4/665.7/660.3/654.6 µm at 0…200 g),
//! `ρ(load)` interpolated linearly in it. Mechanics by RK4 with `substeps` steps per period.

use super::{check_non_negative, check_positive, check_substeps, held_input};
use super::{InvalidPlant, Plant};
use crate::effects::mode::Mode;
use crate::effects::play::PrandtlIshlinskii;
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use serde::{Deserialize, Serialize};

/// Parameters of the linear piezo actuator (TOML `kind = "piezo_actuator"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PiezoActuatorParams {
    /// `a0` of G(s) = a0/(s² + a1·s + a0), in 1/s² (ωn²).
    pub a0_per_s2: f64,
    /// `a1` of G(s), in 1/s (2ζωn).
    pub a1_per_s: f64,
    /// Displacement at the end of the first ascent to `u_max_v` without load, in m.
    pub stroke_m: f64,
    /// Largest play radius of the Prandtl–Ishlinskii model, in V.
    pub hysteresis_width_v: f64,
    /// Number of play operators.
    pub hysteresis_operators: u32,
    /// Quadratic (asymmetry) coefficient `a` of the static map, dimensionless.
    pub asymmetry: f64,
    /// Loads of the amplification table, in kg (ascending, first 0).
    pub load_table_kg: Vec<f64>,
    /// Displacement at each load of the table, in m (only ratios matter).
    pub load_table_displacement_m: Vec<f64>,
    /// Load carried, in kg.
    pub load_kg: f64,
    /// Highest drive, in V (the lowest is 0 V).
    pub u_max_v: f64,
    /// One DAC count, in V.
    pub dac_lsb_v: f64,
    /// Position sensor.
    pub sensor: SensorModel,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Switchable truth effects (the actuator models `cubic_stiffness` and
    /// `parameter_mismatch` itself; the others are applied around it).
    #[serde(default)]
    pub effects: EffectSet,
}

impl PiezoActuatorParams {
    /// The seed-5 actuator: G(s) of the seed, 558.3 µm at 150 V, the seed's load table, no
    /// load, a 16-bit DAC on 0–150 V, a 0.1 µm sensor (the seed's resolution) with 0.05 µm
    /// RMS noise, 2 RK4 sub-steps at the 1 kHz control rate.
    pub fn seed5() -> Self {
        Self {
            a0_per_s2: 3376.77,
            a1_per_s: 18.59,
            stroke_m: 558.3e-6,
            hysteresis_width_v: 120.0,
            hysteresis_operators: 8,
            asymmetry: 0.15,
            load_table_kg: vec![0.0, 0.05, 0.1, 0.15, 0.2],
            load_table_displacement_m: vec![683.0e-6, 671.4e-6, 665.7e-6, 660.3e-6, 654.6e-6],
            load_kg: 0.0,
            u_max_v: 150.0,
            dac_lsb_v: 150.0 / 65535.0,
            sensor: SensorModel {
                lsb: 1e-7,
                noise_rms: 0.5e-7,
            },
            substeps: 2,
            effects: EffectSet::default(),
        }
    }

    /// Check ranges; the first offending field is named.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        check_positive(&[
            ("a0_per_s2", self.a0_per_s2),
            ("a1_per_s", self.a1_per_s),
            ("stroke_m", self.stroke_m),
            ("u_max_v", self.u_max_v),
            ("dac_lsb_v", self.dac_lsb_v),
            ("sensor.lsb", self.sensor.lsb),
        ])?;
        check_non_negative(&[
            ("hysteresis_width_v", self.hysteresis_width_v),
            ("asymmetry", self.asymmetry),
            ("load_kg", self.load_kg),
            ("sensor.noise_rms", self.sensor.noise_rms),
        ])?;
        let n = self.hysteresis_operators;
        if !(1..=64).contains(&n) {
            return Err(InvalidPlant::new(
                "hysteresis_operators",
                n as f64,
                "must be 1..=64",
            ));
        }
        check_substeps(self.substeps)?;
        let (loads, disp) = (&self.load_table_kg, &self.load_table_displacement_m);
        if loads.len() != disp.len() || loads.is_empty() {
            let v = disp.len() as f64;
            return Err(InvalidPlant::new(
                "load_table_displacement_m",
                v,
                "needs one entry per load_table_kg entry (at least one)",
            ));
        }
        if loads[0] != 0.0 || loads.windows(2).any(|w| w[1] <= w[0] || w[1].is_nan()) {
            return Err(InvalidPlant::new(
                "load_table_kg",
                loads[0],
                "must start at 0 and ascend",
            ));
        }
        if let Some(&d) = disp.iter().find(|d| !(d.is_finite() && **d > 0.0)) {
            return Err(InvalidPlant::new(
                "load_table_displacement_m",
                d,
                "must be > 0",
            ));
        }
        Ok(())
    }

    /// Amplification at `load_kg` relative to the unloaded one (linear in the table, held
    /// beyond its ends).
    pub fn load_factor(&self, load_kg: f64) -> f64 {
        let (l, d) = (&self.load_table_kg, &self.load_table_displacement_m);
        let at = l.partition_point(|&x| x <= load_kg);
        let v = match at {
            0 => d[0],
            i if i >= l.len() => d[l.len() - 1],
            i => {
                let s = (load_kg - l[i - 1]) / (l[i] - l[i - 1]);
                d[i - 1] + s * (d[i] - d[i - 1])
            }
        };
        v / d[0]
    }

    /// The actuator as the machine is when `m` says how it differs: `a0` scales with k/m,
    /// `a1` with c/m, and the payload adds to the load.
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mut p = self.clone();
        p.a0_per_s2 *= m.stiffness_scale / m.mass_scale;
        p.a1_per_s *= m.damping_scale / m.mass_scale;
        p.load_kg += m.payload_kg;
        p
    }
}

/// The simulated actuator.
#[derive(Debug, Clone)]
pub struct PiezoActuator {
    p: PiezoActuatorParams,
    hysteresis: PrandtlIshlinskii,
    mode: Mode,
    /// `g·ρ(load)`, in m/V.
    gain_m_per_v: f64,
    /// Static target now, in m.
    q: f64,
}

impl PiezoActuator {
    /// An actuator at rest at 0 V with parameters `p` (validated).
    pub fn new(p: PiezoActuatorParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let hysteresis =
            PrandtlIshlinskii::new(p.hysteresis_width_v, p.hysteresis_operators as usize, 0.0);
        // First ascent from rest: every play sits at max(u − r, 0).
        let top: f64 = hysteresis
            .operators()
            .map(|(r, w)| w * (p.u_max_v - r).max(0.0))
            .sum();
        let shaped = top + p.asymmetry * top * top / p.u_max_v;
        let gain_m_per_v = p.stroke_m / shaped * p.load_factor(p.load_kg);
        let mut mode = Mode::from_omega(p.a0_per_s2, p.a1_per_s);
        if let Some(c) = p.effects.cubic_stiffness {
            mode = mode.with_cubic_stiffness(c.coefficient.unwrap_or(0.2), p.stroke_m);
        }
        Ok(Self {
            hysteresis,
            mode,
            gain_m_per_v,
            q: 0.0,
            p,
        })
    }

    /// The quasi-static displacement the mechanism is moving towards, in m.
    pub fn static_target_m(&self) -> f64 {
        self.q
    }
}

impl Plant for PiezoActuator {
    fn inputs(&self) -> usize {
        1
    }

    fn outputs(&self) -> usize {
        1
    }

    fn input_limits(&self) -> (f64, f64) {
        (0.0, self.p.u_max_v)
    }

    fn dac_lsb(&self) -> f64 {
        self.p.dac_lsb_v
    }

    fn sensor(&self, _output: usize) -> SensorModel {
        self.p.sensor
    }

    fn output_span(&self, _output: usize) -> f64 {
        self.p.stroke_m
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let u = held_input(u, 0, 0.0, self.p.u_max_v, 0.0);
        let h = self.hysteresis.update(u, 1.0);
        self.q = self.gain_m_per_v * (h + self.p.asymmetry * h * h / self.p.u_max_v);
        self.mode.advance(self.q, dt_s, self.p.substeps);
    }

    fn outputs_si(&self, y: &mut [f64]) {
        if let Some(y0) = y.first_mut() {
            *y0 = self.mode.x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hold(a: &mut PiezoActuator, u: f64, seconds: f64) -> f64 {
        for _ in 0..(seconds / 1e-3).round() as usize {
            a.advance(&[u], 1e-3);
        }
        let mut y = [0.0];
        a.outputs_si(&mut y);
        y[0]
    }

    #[test]
    fn first_ascent_reaches_the_seed_stroke_and_load_lowers_it_as_the_table() {
        for (load, ratio) in [(0.0, 1.0), (0.1, 665.7 / 683.0), (0.2, 654.6 / 683.0)] {
            let mut p = PiezoActuatorParams::seed5();
            p.load_kg = load;
            let mut a = PiezoActuator::new(p).unwrap();
            for k in 0..=1500 {
                a.advance(&[k as f64 * 0.1], 1e-3);
            }
            let x = hold(&mut a, 150.0, 1.0);
            let want = 558.3e-6 * ratio;
            assert!(
                (x - want).abs() < 0.002 * want,
                "load {load}: {x:e} vs {want:e}"
            );
        }
    }

    #[test]
    fn step_response_is_the_seed_transfer_function() {
        let mut a = PiezoActuator::new(PiezoActuatorParams::seed5()).unwrap();
        let x0 = hold(&mut a, 60.0, 2.0);
        let q1 = {
            let mut b = a.clone();
            b.advance(&[90.0], 1e-3);
            b.static_target_m()
        };
        let (wn, zeta) = (3376.77f64.sqrt(), 18.59 / (2.0 * 3376.77f64.sqrt()));
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let mut worst = 0.0f64;
        let mut y = [0.0];
        for k in 1..=400 {
            a.advance(&[90.0], 1e-3);
            a.outputs_si(&mut y);
            let t = k as f64 * 1e-3;
            let g = 1.0
                - (-zeta * wn * t).exp()
                    * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin());
            worst = worst.max(((y[0] - x0) / (q1 - x0) - g).abs());
        }
        assert!(worst < 1e-3, "largest deviation from G(s) step: {worst}");
    }

    #[test]
    fn loop_is_asymmetric_and_hysteretic() {
        let mut a = PiezoActuator::new(PiezoActuatorParams::seed5()).unwrap();
        let mut up = Vec::new();
        let mut down = Vec::new();
        for k in 0..=150 {
            up.push(hold(&mut a, k as f64, 0.3));
        }
        for k in (0..=150).rev() {
            down.push(hold(&mut a, k as f64, 0.3));
        }
        down.reverse();
        // At mid-voltage the descending branch lies well above the ascending one.
        let gap = down[75] - up[75];
        assert!(gap > 0.05 * 558.3e-6, "gap {gap:e}");
        // Asymmetric: the gap at 1/4 and 3/4 of the range differ.
        let (g1, g3) = (down[37] - up[37], down[112] - up[112]);
        assert!((g1 - g3).abs() > 0.1 * g1.max(g3), "{g1:e} {g3:e}");
    }
}
