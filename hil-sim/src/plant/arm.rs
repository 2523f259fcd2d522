//! Two-link planar manipulator with LuGre joint friction (seed 2, Naghibi, Pirmohamadi &
//! Moosavian 2018).
//!
//! ```text
//! H(θ)·θ'' + C(θ, θ')·θ' + G(θ) = τ − τ_f
//! H11 = a1 + a2 + 2·a3·cos θ2 + J1,  H12 = a2 + a3·cos θ2,  H22 = a2 + J2
//! C·θ' = a3·sin θ2·(−θ2'·(2θ1' + θ2'), θ1'²)
//! G    = (b1·cos θ1 + b2·cos(θ1 + θ2), b2·cos(θ1 + θ2))
//! a1 = m1·lc1² + I1 + (m2 + mp)·l1²,  a2 = m2·lc2² + I2 + mp·l2²,  a3 = (m2·lc2 + mp·l2)·l1
//! b1 = (m1·lc1 + (m2 + mp)·l1)·g,     b2 = (m2·lc2 + mp·l2)·g
//! ```
//! with `mp` a point payload at the tip, `J` the motor rotor inertia through the gearbox and
//! `τ_f` the seed's LuGre friction on each joint ([`LuGreParams::SEED2`]). The seed's link
//! data are not legible: a small lab arm is chosen, two 0.2 m aluminium links of 0.3 and
//! 0.2 kg (centres of mass at mid-length, `I = m·l²/12`), Faulhaber-class DC motors (rotor
//! 5.8 g·cm², 66:1 gearbox → J = 2.5e-3 kg·m²), ±1 N·m at the joint, motor-side encoders of
//! 1024 lines × 4 × 66 = 270 336 counts per joint revolution, in the horizontal plane (g = 0;
//! set `gravity_m_per_s2` for a vertical arm). RK4 with `substeps` steps per period on
//! (θ1, θ2, θ1', θ2', z1, z2).

use super::integrate::rk4_step;
use super::{check_non_negative, check_positive, check_substeps, extra_friction, held_input};
use super::{InvalidPlant, Plant};
use crate::effects::friction::{LuGreParams, Stribeck};
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use serde::{Deserialize, Serialize};

/// Parameters of the two-link arm (TOML `kind = "arm"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// Link lengths l1, l2, in m.
    pub link_length_m: [f64; 2],
    /// Link masses m1, m2, in kg.
    pub link_mass_kg: [f64; 2],
    /// Distance of each link's centre of mass from its joint, lc1, lc2, in m.
    pub com_m: [f64; 2],
    /// Each link's inertia about its centre of mass, I1, I2, in kg·m².
    pub link_inertia_kg_m2: [f64; 2],
    /// Motor rotor inertia seen at each joint (through the gearbox), J1, J2, in kg·m².
    pub rotor_inertia_kg_m2: [f64; 2],
    /// Point payload at the tip, in kg.
    pub payload_kg: f64,
    /// Gravity along −y of the arm's plane, in m/s² (0: horizontal arm).
    pub gravity_m_per_s2: f64,
    /// LuGre friction of each joint (none when absent).
    pub friction: Option<LuGreParams>,
    /// Largest joint torque, in N·m (symmetric).
    pub torque_limit_n_m: f64,
    /// One DAC count, in N·m.
    pub dac_lsb_n_m: f64,
    /// Joint encoders.
    pub sensor: SensorModel,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Switchable truth effects (the arm models `coulomb_friction`, `stribeck_friction` and
    /// `parameter_mismatch` itself; the others are applied around it).
    #[serde(default)]
    pub effects: EffectSet,
}

impl ArmParams {
    /// The lab arm described in the module docs, with the seed's LuGre friction, 2 RK4
    /// sub-steps at the 1 kHz control rate (the bristle dynamics, the stiffest part, stay
    /// well inside RK4's stability region below 20 rad/s).
    pub fn seed2() -> Self {
        Self {
            link_length_m: [0.2, 0.2],
            link_mass_kg: [0.3, 0.2],
            com_m: [0.1, 0.1],
            link_inertia_kg_m2: [0.3 * 0.04 / 12.0, 0.2 * 0.04 / 12.0],
            rotor_inertia_kg_m2: [5.8e-7 * 66.0 * 66.0; 2],
            payload_kg: 0.0,
            gravity_m_per_s2: 0.0,
            friction: Some(LuGreParams::SEED2),
            torque_limit_n_m: 1.0,
            dac_lsb_n_m: 2.0 / 65535.0,
            sensor: SensorModel {
                lsb: core::f64::consts::TAU / 270_336.0,
                noise_rms: 0.0,
            },
            substeps: 2,
            effects: EffectSet::default(),
        }
    }

    /// Check ranges; the first offending field is named.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        check_positive(&[
            ("link_length_m[0]", self.link_length_m[0]),
            ("link_length_m[1]", self.link_length_m[1]),
            ("link_mass_kg[0]", self.link_mass_kg[0]),
            ("link_mass_kg[1]", self.link_mass_kg[1]),
            ("torque_limit_n_m", self.torque_limit_n_m),
            ("dac_lsb_n_m", self.dac_lsb_n_m),
            ("sensor.lsb", self.sensor.lsb),
        ])?;
        check_non_negative(&[
            ("com_m[0]", self.com_m[0]),
            ("com_m[1]", self.com_m[1]),
            ("link_inertia_kg_m2[0]", self.link_inertia_kg_m2[0]),
            ("link_inertia_kg_m2[1]", self.link_inertia_kg_m2[1]),
            ("rotor_inertia_kg_m2[0]", self.rotor_inertia_kg_m2[0]),
            ("rotor_inertia_kg_m2[1]", self.rotor_inertia_kg_m2[1]),
            ("payload_kg", self.payload_kg),
            ("sensor.noise_rms", self.sensor.noise_rms),
        ])?;
        if !self.gravity_m_per_s2.is_finite() {
            let v = self.gravity_m_per_s2;
            return Err(InvalidPlant::new("gravity_m_per_s2", v, "must be finite"));
        }
        if let Some(f) = &self.friction {
            let s = &f.stribeck;
            let checks = [
                ("friction.stribeck.coulomb", s.coulomb, s.coulomb > 0.0),
                (
                    "friction.stribeck.static_level",
                    s.static_level,
                    s.static_level >= s.coulomb,
                ),
                (
                    "friction.stribeck.stribeck_velocity",
                    s.stribeck_velocity,
                    s.stribeck_velocity > 0.0,
                ),
                ("friction.stribeck.viscous", s.viscous, s.viscous >= 0.0),
                ("friction.sigma0", f.sigma0, f.sigma0 > 0.0),
                ("friction.sigma1", f.sigma1, f.sigma1 >= 0.0),
            ];
            if let Some((field, v, _)) = checks.iter().find(|(_, v, ok)| !(v.is_finite() && *ok)) {
                return Err(InvalidPlant::new(
                    field,
                    *v,
                    "out of range (Fs ≥ Fc > 0, ωs, σ0 > 0)",
                ));
            }
        }
        check_substeps(self.substeps)
    }

    /// The arm as the machine is when `m` says how it differs: masses and inertias scaled,
    /// bristle stiffness scaled by `stiffness_scale`, damping and viscous friction by
    /// `damping_scale`, the payload added.
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mut p = self.clone();
        for i in 0..2 {
            p.link_mass_kg[i] *= m.mass_scale;
            p.link_inertia_kg_m2[i] *= m.mass_scale;
            p.rotor_inertia_kg_m2[i] *= m.mass_scale;
        }
        p.payload_kg = p.payload_kg * m.mass_scale + m.payload_kg;
        if let Some(f) = &mut p.friction {
            f.sigma0 *= m.stiffness_scale;
            f.sigma1 *= m.damping_scale;
            f.stribeck.viscous *= m.damping_scale;
        }
        p
    }
}

/// Lumped inertia and gravity coefficients (see the module docs).
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    a1: f64,
    a2: f64,
    a3: f64,
    b1: f64,
    b2: f64,
    j: [f64; 2],
}

/// State: angles (rad), rates (rad/s), LuGre bristles (rad).
type State = [f64; 6];

/// The simulated arm.
#[derive(Debug, Clone)]
pub struct Arm {
    p: ArmParams,
    k: Coefficients,
    x: State,
    /// Extra friction of the `coulomb_friction`/`stribeck_friction` effects, per joint.
    extra_friction: Vec<Stribeck>,
}

impl Arm {
    /// An arm at rest at θ = 0 with parameters `p` (validated).
    pub fn new(p: ArmParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let [l1, l2] = p.link_length_m;
        let [m1, m2] = p.link_mass_kg;
        let [c1, c2] = p.com_m;
        let [i1, i2] = p.link_inertia_kg_m2;
        let mp = p.payload_kg;
        let g = p.gravity_m_per_s2;
        let k = Coefficients {
            a1: m1 * c1 * c1 + i1 + (m2 + mp) * l1 * l1,
            a2: m2 * c2 * c2 + i2 + mp * l2 * l2,
            a3: (m2 * c2 + mp * l2) * l1,
            b1: (m1 * c1 + (m2 + mp) * l1) * g,
            b2: (m2 * c2 + mp * l2) * g,
            j: p.rotor_inertia_kg_m2,
        };
        let extra_friction = extra_friction(&p.effects, 0.05 * p.torque_limit_n_m, 0.05);
        Ok(Self {
            p,
            k,
            x: [0.0; 6],
            extra_friction,
        })
    }

    /// Set the joint angles (rad) and rates (rad/s); the bristles relax to zero.
    pub fn set_state(&mut self, theta: [f64; 2], omega: [f64; 2]) {
        self.x = [theta[0], theta[1], omega[0], omega[1], 0.0, 0.0];
    }

    /// Joint rates now, in rad/s.
    pub fn joint_rates(&self) -> [f64; 2] {
        [self.x[2], self.x[3]]
    }

    /// Tip position in the arm's plane, in m (forward kinematics of the true angles).
    pub fn tip_position_m(&self) -> [f64; 2] {
        forward_kinematics(self.p.link_length_m, [self.x[0], self.x[1]])
    }

    /// Mechanical energy (kinetic + gravitational, zero at θ1 = θ1 + θ2 = 0 height), in J.
    pub fn energy_j(&self) -> f64 {
        let [_, t2, w1, w2, _, _] = self.x;
        let h = self.inertia(t2);
        let kinetic = 0.5 * (h[0] * w1 * w1 + 2.0 * h[1] * w1 * w2 + h[2] * w2 * w2);
        let potential = self.k.b1 * self.x[0].sin() + self.k.b2 * (self.x[0] + t2).sin();
        kinetic + potential
    }

    /// Gravity torques at the angles `theta`, in N·m.
    pub fn gravity_torque(&self, theta: [f64; 2]) -> [f64; 2] {
        let c12 = (theta[0] + theta[1]).cos();
        [
            self.k.b1 * theta[0].cos() + self.k.b2 * c12,
            self.k.b2 * c12,
        ]
    }

    /// (H11, H12, H22) at the elbow angle `t2`.
    fn inertia(&self, t2: f64) -> [f64; 3] {
        let k = &self.k;
        let c2 = t2.cos();
        [
            k.a1 + k.a2 + 2.0 * k.a3 * c2 + k.j[0],
            k.a2 + k.a3 * c2,
            k.a2 + k.j[1],
        ]
    }

    fn derivative(&self, x: &State, tau: [f64; 2]) -> State {
        let [t1, t2, w1, w2, z1, z2] = *x;
        let (sin2, cos2) = t2.sin_cos();
        let k = &self.k;
        let h = [
            k.a1 + k.a2 + 2.0 * k.a3 * cos2 + k.j[0],
            k.a2 + k.a3 * cos2,
            k.a2 + k.j[1],
        ];
        let s2 = k.a3 * sin2;
        let coriolis = [-s2 * w2 * (2.0 * w1 + w2), s2 * w1 * w1];
        let gravity = if k.b1 == 0.0 && k.b2 == 0.0 {
            [0.0; 2]
        } else {
            self.gravity_torque([t1, t2])
        };
        let mut dz = [0.0; 2];
        let mut rhs = [0.0; 2];
        for (i, (w, z)) in [(w1, z1), (w2, z2)].into_iter().enumerate() {
            let mut friction = 0.0;
            if let Some(f) = &self.p.friction {
                dz[i] = f.z_rate(z, w);
                friction = f.sigma0 * z + f.sigma1 * dz[i] + f.stribeck.viscous * w;
            }
            friction += self.extra_friction.iter().map(|s| s.force(w)).sum::<f64>();
            rhs[i] = tau[i] - coriolis[i] - gravity[i] - friction;
        }
        let det = h[0] * h[2] - h[1] * h[1];
        let a1 = (h[2] * rhs[0] - h[1] * rhs[1]) / det;
        let a2 = (h[0] * rhs[1] - h[1] * rhs[0]) / det;
        [w1, w2, a1, a2, dz[0], dz[1]]
    }
}

/// Tip position of a two-link arm with link lengths `l` at joint angles `theta`, in m.
pub fn forward_kinematics(l: [f64; 2], theta: [f64; 2]) -> [f64; 2] {
    let t12 = theta[0] + theta[1];
    [
        l[0] * theta[0].cos() + l[1] * t12.cos(),
        l[0] * theta[0].sin() + l[1] * t12.sin(),
    ]
}

impl Plant for Arm {
    fn inputs(&self) -> usize {
        2
    }

    fn outputs(&self) -> usize {
        2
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
        let tau = [
            held_input(u, 0, -lim, lim, 0.0),
            held_input(u, 1, -lim, lim, 0.0),
        ];
        let h = dt_s / self.p.substeps as f64;
        let mut x = self.x;
        for _ in 0..self.p.substeps {
            rk4_step(&mut x, h, |x| self.derivative(x, tau));
        }
        self.x = x;
    }

    fn outputs_si(&self, y: &mut [f64]) {
        for (yi, x) in y.iter_mut().zip(&self.x[..2]) {
            *yi = *x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frictionless(gravity: f64) -> Arm {
        let mut p = ArmParams::seed2();
        p.friction = None;
        p.gravity_m_per_s2 = gravity;
        Arm::new(p).unwrap()
    }

    #[test]
    fn free_motion_conserves_energy() {
        for g in [0.0, 9.81] {
            let mut arm = frictionless(g);
            arm.set_state([0.3, -0.4], [2.0, -3.0]);
            let e0 = arm.energy_j();
            for _ in 0..2000 {
                arm.advance(&[0.0, 0.0], 1e-3);
            }
            let drift = (arm.energy_j() - e0).abs() / e0.abs().max(1e-3);
            assert!(drift < 1e-6, "g {g}: relative energy drift {drift:e}");
        }
    }

    #[test]
    fn gravity_torque_holds_the_arm_still() {
        let mut arm = frictionless(9.81);
        let theta = [0.4, 0.7];
        arm.set_state(theta, [0.0, 0.0]);
        // Independent: the torques of the link and payload weights about each joint.
        let p = ArmParams::seed2();
        let (l1, [m1, m2], [c1, c2]) = (p.link_length_m[0], p.link_mass_kg, p.com_m);
        let t12 = theta[0] + theta[1];
        let tau2 = m2 * 9.81 * c2 * t12.cos();
        let tau1 =
            m1 * 9.81 * c1 * theta[0].cos() + m2 * 9.81 * (l1 * theta[0].cos() + c2 * t12.cos());
        for _ in 0..1000 {
            arm.advance(&[tau1, tau2], 1e-3);
        }
        let mut y = [0.0; 2];
        arm.outputs_si(&mut y);
        assert!(
            (y[0] - theta[0]).abs() < 1e-9 && (y[1] - theta[1]).abs() < 1e-9,
            "{y:?}"
        );
    }

    #[test]
    fn lugre_holds_below_breakaway_and_slides_above() {
        let mut arm = Arm::new(ArmParams::seed2()).unwrap();
        for _ in 0..2000 {
            arm.advance(&[0.0, 0.05], 1e-3);
        }
        let mut y = [0.0; 2];
        arm.outputs_si(&mut y);
        // Pre-sliding: the bristles deflect by about τ/σ0 and the joint stops.
        assert!(
            y[1].abs() < 0.03 && arm.joint_rates()[1].abs() < 1e-3,
            "{y:?}"
        );
        for _ in 0..2000 {
            arm.advance(&[0.0, 0.3], 1e-3);
        }
        arm.outputs_si(&mut y);
        assert!(y[1] > 0.5, "slides above Fs: θ2 = {}", y[1]);
    }

    #[test]
    fn payload_slows_the_response_and_tip_kinematics_reach_full_length() {
        let run = |payload: f64| {
            let mut p = ArmParams::seed2();
            p.payload_kg = payload;
            let mut arm = Arm::new(p).unwrap();
            for _ in 0..200 {
                arm.advance(&[0.5, 0.0], 1e-3);
            }
            arm.joint_rates()[0]
        };
        assert!(run(0.5) < 0.8 * run(0.0));
        let arm = Arm::new(ArmParams::seed2()).unwrap();
        assert_eq!(arm.tip_position_m(), [0.4, 0.0]);
    }
}
