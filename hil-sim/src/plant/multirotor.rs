//! The 1-DOF multirotor testbed of seed 3: a beam on a pivot through its centre of mass with a
//! T-motor 2213 at each end, `Iyy·θ'' = l·(T2 − T1)` (the seed's `θ/U = 1/(Iyy·s²)`,
//! `U = l·(T2 − T1)`), Iyy = 1.27e-2 kg·m². Each motor's thrust follows the seed's static map
//! `T = 1.361·PWM − 257.58` grams (PWM in µs, clamped at 0) through a first-order motor lag.
//! Chosen here (not legible in the seed): arm length l = 0.225 m (a 450-size frame), motor
//! time constant 40 ms, ESC range 1000–2000 µs (the map as given yields 1.1–2.5 kg over it:
//! only the difference of the two thrusts acts), a 16 384-count pivot encoder, 1 kHz control.

use super::integrate::rk4_step;
use super::{check_non_negative, check_positive, check_substeps, extra_friction, held_input};
use super::{InvalidPlant, Plant};
use crate::effects::friction::Stribeck;
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use serde::{Deserialize, Serialize};

/// Grams-force to newtons.
const GRAM_FORCE_N: f64 = 9.806_65e-3;

/// Parameters of the 1-DOF multirotor (TOML `kind = "multirotor"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultirotorParams {
    /// Beam inertia about the pivot, Iyy, in kg·m².
    pub inertia_kg_m2: f64,
    /// Distance from the pivot to each motor, in m.
    pub arm_m: f64,
    /// Thrust map slope, in grams per µs of PWM.
    pub thrust_g_per_us: f64,
    /// Thrust map offset, in grams (thrust = slope·PWM + offset, clamped at 0).
    pub thrust_offset_g: f64,
    /// Motor (thrust) time constant, in s.
    pub motor_tau_s: f64,
    /// Viscous pivot damping, in N·m·s/rad.
    pub damping_n_m_s: f64,
    /// Lowest PWM pulse, in µs.
    pub pwm_min_us: f64,
    /// Highest PWM pulse, in µs.
    pub pwm_max_us: f64,
    /// One PWM count, in µs.
    pub pwm_lsb_us: f64,
    /// Pivot encoder.
    pub sensor: SensorModel,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Switchable truth effects (the rig models `coulomb_friction`, `stribeck_friction` and
    /// `parameter_mismatch` itself).
    #[serde(default)]
    pub effects: EffectSet,
}

impl MultirotorParams {
    /// The seed-3 rig with the choices of the module docs.
    pub fn seed3() -> Self {
        Self {
            inertia_kg_m2: 1.27e-2,
            arm_m: 0.225,
            thrust_g_per_us: 1.361,
            thrust_offset_g: -257.58,
            motor_tau_s: 0.04,
            damping_n_m_s: 0.0,
            pwm_min_us: 1000.0,
            pwm_max_us: 2000.0,
            pwm_lsb_us: 1.0,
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
        check_positive(&[
            ("inertia_kg_m2", self.inertia_kg_m2),
            ("arm_m", self.arm_m),
            ("thrust_g_per_us", self.thrust_g_per_us),
            ("motor_tau_s", self.motor_tau_s),
            ("pwm_lsb_us", self.pwm_lsb_us),
            ("sensor.lsb", self.sensor.lsb),
        ])?;
        check_non_negative(&[
            ("damping_n_m_s", self.damping_n_m_s),
            ("pwm_min_us", self.pwm_min_us),
            ("sensor.noise_rms", self.sensor.noise_rms),
        ])?;
        if !(self.thrust_offset_g.is_finite()) {
            let v = self.thrust_offset_g;
            return Err(InvalidPlant::new("thrust_offset_g", v, "must be finite"));
        }
        if !(self.pwm_max_us.is_finite() && self.pwm_max_us > self.pwm_min_us) {
            let v = self.pwm_max_us;
            return Err(InvalidPlant::new("pwm_max_us", v, "must exceed pwm_min_us"));
        }
        check_substeps(self.substeps)
    }

    /// Static thrust of one motor at `pwm_us`, in N.
    pub fn thrust_n(&self, pwm_us: f64) -> f64 {
        (self.thrust_g_per_us * pwm_us + self.thrust_offset_g).max(0.0) * GRAM_FORCE_N
    }

    /// The rig as the machine is: inertia scaled (a payload at the pivot adds nothing),
    /// damping scaled.
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mut p = self.clone();
        p.inertia_kg_m2 *= m.mass_scale;
        p.damping_n_m_s *= m.damping_scale;
        p
    }
}

/// The simulated rig.
#[derive(Debug, Clone)]
pub struct Multirotor {
    p: MultirotorParams,
    /// θ (rad), θ' (rad/s), T1, T2 (N).
    x: [f64; 4],
    friction: Vec<Stribeck>,
}

impl Multirotor {
    /// The rig level and at rest, both motors at the thrust of `pwm_min_us`, parameters `p`
    /// (validated).
    pub fn new(p: MultirotorParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let idle = p.thrust_n(p.pwm_min_us);
        let friction = extra_friction(&p.effects, 0.01, 0.05);
        Ok(Self {
            x: [0.0, 0.0, idle, idle],
            friction,
            p,
        })
    }

    /// Thrusts of motors 1 and 2 now, in N.
    pub fn thrusts_n(&self) -> [f64; 2] {
        [self.x[2], self.x[3]]
    }

    /// Angular rate now, in rad/s.
    pub fn rate_rad_s(&self) -> f64 {
        self.x[1]
    }
}

impl Plant for Multirotor {
    fn inputs(&self) -> usize {
        2
    }

    fn outputs(&self) -> usize {
        1
    }

    fn input_limits(&self) -> (f64, f64) {
        (self.p.pwm_min_us, self.p.pwm_max_us)
    }

    fn dac_lsb(&self) -> f64 {
        self.p.pwm_lsb_us
    }

    fn sensor(&self, _output: usize) -> SensorModel {
        self.p.sensor
    }

    fn output_span(&self, _output: usize) -> f64 {
        core::f64::consts::TAU
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let (lo, hi) = self.input_limits();
        let pwm = |i: usize| held_input(u, i, lo, hi, lo);
        let target = [self.p.thrust_n(pwm(0)), self.p.thrust_n(pwm(1))];
        let (j, l, tau, b) = (
            self.p.inertia_kg_m2,
            self.p.arm_m,
            self.p.motor_tau_s,
            self.p.damping_n_m_s,
        );
        let friction = &self.friction;
        let h = dt_s / self.p.substeps as f64;
        for _ in 0..self.p.substeps {
            rk4_step(&mut self.x, h, |&[_, w, t1, t2]| {
                let f: f64 = friction.iter().map(|s| s.force(w)).sum();
                [
                    w,
                    (l * (t2 - t1) - b * w - f) / j,
                    (target[0] - t1) / tau,
                    (target[1] - t2) / tau,
                ]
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
    fn equal_thrusts_hold_level_and_a_difference_accelerates_as_l_dt_over_iyy() {
        let p = MultirotorParams::seed3();
        let mut rig = Multirotor::new(p.clone()).unwrap();
        for _ in 0..500 {
            rig.advance(&[1500.0, 1500.0], 1e-3);
        }
        let mut y = [0.0];
        rig.outputs_si(&mut y);
        assert!(y[0].abs() < 1e-12);
        // Motor lag: after one τ the thrust has made 63 % of its step.
        let t0 = rig.thrusts_n()[1];
        let t_inf = p.thrust_n(1600.0);
        for _ in 0..40 {
            rig.advance(&[1500.0, 1600.0], 1e-3);
        }
        let frac = (rig.thrusts_n()[1] - t0) / (t_inf - t0);
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-3, "{frac}");
        // Once settled, the rate grows at l·ΔT/Iyy (ΔT = 1.361 g/µs × 100 µs).
        for _ in 0..500 {
            rig.advance(&[1500.0, 1600.0], 1e-3);
        }
        let w0 = rig.rate_rad_s();
        for _ in 0..100 {
            rig.advance(&[1500.0, 1600.0], 1e-3);
        }
        let accel = (rig.rate_rad_s() - w0) / 0.1;
        let want = 0.225 * 136.1 * GRAM_FORCE_N / 1.27e-2;
        assert!((accel - want).abs() < 1e-3 * want, "{accel} vs {want}");
    }

    #[test]
    fn thrust_map_is_the_seeds() {
        let p = MultirotorParams::seed3();
        assert!((p.thrust_n(1500.0) / GRAM_FORCE_N - (1.361 * 1500.0 - 257.58)).abs() < 1e-9);
        assert_eq!(p.thrust_n(100.0), 0.0);
    }
}
