//! Inverted pendulum of seed 3 (Bajelani & Tayefi): `m·L²·θ'' − m·g·L·sin θ = τ − b·θ'`,
//! θ from upright. The seed gives m = 0.1 kg, L = 0.2 m (a point mass on a light rod) and the
//! linearised `θ/τ = 1/(m·L²·s² − m·g·L)`. Chosen here: a ±0.5 N·m direct-drive motor (2.5×
//! the largest gravity torque m·g·L = 0.196 N·m), a 4096-line encoder (×4: 16 384 counts per
//! revolution), no pivot damping (set `damping_n_m_s`), 1 kHz control, RK4 with `substeps`
//! steps per period. A payload adds to the point mass.

use super::integrate::rk4_step;
use super::{check_non_negative, check_positive, check_substeps, extra_friction, held_input};
use super::{InvalidPlant, Plant};
use crate::effects::friction::Stribeck;
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use serde::{Deserialize, Serialize};

/// Parameters of the inverted pendulum (TOML `kind = "pendulum"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendulumParams {
    /// Point mass m, in kg.
    pub mass_kg: f64,
    /// Rod length L, in m.
    pub length_m: f64,
    /// Gravity, in m/s².
    pub gravity_m_per_s2: f64,
    /// Viscous pivot damping b, in N·m·s/rad.
    pub damping_n_m_s: f64,
    /// Largest motor torque, in N·m (symmetric).
    pub torque_limit_n_m: f64,
    /// One DAC count, in N·m.
    pub dac_lsb_n_m: f64,
    /// Angle encoder.
    pub sensor: SensorModel,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Switchable truth effects (the pendulum models `coulomb_friction`,
    /// `stribeck_friction` and `parameter_mismatch` itself).
    #[serde(default)]
    pub effects: EffectSet,
}

impl PendulumParams {
    /// The seed-3 pendulum with the choices of the module docs.
    pub fn seed3() -> Self {
        Self {
            mass_kg: 0.1,
            length_m: 0.2,
            gravity_m_per_s2: 9.81,
            damping_n_m_s: 0.0,
            torque_limit_n_m: 0.5,
            dac_lsb_n_m: 1.0 / 65535.0,
            sensor: SensorModel {
                lsb: core::f64::consts::TAU / 16_384.0,
                noise_rms: 0.0,
            },
            substeps: 2,
            effects: EffectSet::default(),
        }
    }

    /// Check ranges; the first offending field is named.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("length_m", self.length_m),
            ("torque_limit_n_m", self.torque_limit_n_m),
            ("dac_lsb_n_m", self.dac_lsb_n_m),
            ("sensor.lsb", self.sensor.lsb),
        ];
        check_positive(&positive)?;
        let non_negative = [
            ("gravity_m_per_s2", self.gravity_m_per_s2),
            ("damping_n_m_s", self.damping_n_m_s),
            ("sensor.noise_rms", self.sensor.noise_rms),
        ];
        check_non_negative(&non_negative)?;
        check_substeps(self.substeps)
    }

    /// The pendulum as the machine is: mass scaled, the payload added to the point mass,
    /// damping scaled.
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mut p = self.clone();
        p.mass_kg = p.mass_kg * m.mass_scale + m.payload_kg;
        p.damping_n_m_s *= m.damping_scale;
        p
    }
}

/// The simulated pendulum.
#[derive(Debug, Clone)]
pub struct Pendulum {
    p: PendulumParams,
    /// θ (rad), θ' (rad/s).
    x: [f64; 2],
    friction: Vec<Stribeck>,
}

impl Pendulum {
    /// A pendulum at rest upright with parameters `p` (validated).
    pub fn new(p: PendulumParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let friction = extra_friction(&p.effects, 0.02 * p.torque_limit_n_m, 0.05);
        Ok(Self {
            p,
            x: [0.0; 2],
            friction,
        })
    }

    /// Set the angle (rad from upright) and rate (rad/s).
    pub fn set_state(&mut self, theta: f64, omega: f64) {
        self.x = [theta, omega];
    }

    /// Mechanical energy `½·m·L²·θ'² + m·g·L·cos θ`, in J.
    pub fn energy_j(&self) -> f64 {
        let (m, l, g) = (self.p.mass_kg, self.p.length_m, self.p.gravity_m_per_s2);
        0.5 * m * l * l * self.x[1] * self.x[1] + m * g * l * self.x[0].cos()
    }
}

impl Plant for Pendulum {
    fn inputs(&self) -> usize {
        1
    }

    fn outputs(&self) -> usize {
        1
    }

    fn input_limits(&self) -> (f64, f64) {
        (-self.p.torque_limit_n_m, self.p.torque_limit_n_m)
    }

    fn dac_lsb(&self) -> f64 {
        self.p.dac_lsb_n_m
    }

    fn sensor(&self, _output: usize) -> SensorModel {
        self.p.sensor
    }

    fn output_span(&self, _output: usize) -> f64 {
        core::f64::consts::TAU
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let lim = self.p.torque_limit_n_m;
        let tau = held_input(u, 0, -lim, lim, 0.0);
        let (m, l, g, b) = (
            self.p.mass_kg,
            self.p.length_m,
            self.p.gravity_m_per_s2,
            self.p.damping_n_m_s,
        );
        let inertia = m * l * l;
        let friction = &self.friction;
        let h = dt_s / self.p.substeps as f64;
        for _ in 0..self.p.substeps {
            rk4_step(&mut self.x, h, |&[t, w]| {
                let f: f64 = friction.iter().map(|s| s.force(w)).sum();
                [w, (m * g * l * t.sin() + tau - b * w - f) / inertia]
            });
        }
    }

    fn outputs_si(&self, y: &mut [f64]) {
        if let Some(y0) = y.first_mut() {
            *y0 = self.x[0];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_swing_conserves_energy() {
        let mut p = Pendulum::new(PendulumParams::seed3()).unwrap();
        p.set_state(0.5, 1.0);
        let e0 = p.energy_j();
        for _ in 0..3000 {
            p.advance(&[0.0], 1e-3);
        }
        assert!(
            (p.energy_j() - e0).abs() < 1e-7 * e0.abs(),
            "{} vs {e0}",
            p.energy_j()
        );
    }

    #[test]
    fn small_angles_leave_upright_at_the_linearised_unstable_pole() {
        // θ/τ = 1/(m·L²·s² − m·g·L): from θ0 at rest, θ(t) = θ0·cosh(√(g/L)·t).
        let mut p = Pendulum::new(PendulumParams::seed3()).unwrap();
        p.set_state(1e-5, 0.0);
        let a = (9.81f64 / 0.2).sqrt();
        let mut y = [0.0];
        for k in 1..=500 {
            p.advance(&[0.0], 1e-3);
            p.outputs_si(&mut y);
            let want = 1e-5 * (a * k as f64 * 1e-3).cosh();
            assert!(
                (y[0] - want).abs() < 1e-3 * want,
                "k {k}: {} vs {want}",
                y[0]
            );
        }
    }

    #[test]
    fn holding_torque_balances_gravity() {
        let mut p = Pendulum::new(PendulumParams::seed3()).unwrap();
        p.set_state(0.6, 0.0);
        for _ in 0..1000 {
            p.advance(&[-0.1 * 9.81 * 0.2 * 0.6f64.sin()], 1e-3);
        }
        let mut y = [0.0];
        p.outputs_si(&mut y);
        assert!((y[0] - 0.6).abs() < 1e-9, "{}", y[0]);
    }
}
