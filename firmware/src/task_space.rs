//! Task-space control of a planar two-link arm (seed 2), in `f32`: transpose Jacobian (TJ),
//! modified transpose Jacobian (MTJ) and computed torque (CT), each with an optional LuGre or
//! adaptive-RBF joint friction compensator.
//!
//! Kinematics: `x = l1·c1 + l2·c12`, `y = l1·s1 + l2·s12`, the Jacobian
//! `J = [[−l1·s1 − l2·s12, −l2·s12], [l1·c1 + l2·c12, l2·c12]]`, `ẋ = J·θ̇` with `θ̇` the filtered
//! rate of the joint angles; `e = xd − x`, `ė = ẋd − ẋ` with `ẋd`, `ẍd` filtered differences of
//! the reference. Dynamics (CT): `H = [[a1 + 2·a2·c2, a3 + a2·c2], [a3 + a2·c2, a3]]`,
//! `a1 = m1·lc1² + I1 + m2·(l1² + lc2²) + I2`, `a2 = m2·l1·lc2`, `a3 = m2·lc2² + I2`;
//! `C·θ̇ = a2·s2·[−(2·θ̇1·θ̇2 + θ̇2²), θ̇1²]`; `G = g·[(m1·lc1 + m2·l1)·c1 + m2·lc2·c12, m2·lc2·c12]`.
//! Computed torque reads Kp, Kd as acceleration gains (1/s², 1/s) and inverts J with its
//! determinant `l1·l2·s2` kept at least 1 % of `l1·l2` (a damped inverse near the stretched and
//! folded singularities). MTJ's delayed term is the previous step's task-space torque, without
//! the friction compensation (which would otherwise be accumulated step after step).
//! Torques are clamped to `±torque_limit`; the failsafe torque is zero.

use crate::controller::{Controller, StepFlags};
use crate::fastmath::{exp, sin_cos};
use crate::loop_io::{clamp_nan_low, to_counts};
use crate::lugre::{LuGre, LuGreConfig};
use crate::pid::{bad_config, RateFilter, RateFilterConfig};
use crate::rbf::{Rbf, RbfConfig};
use plantlab_shared::params::{FrictionCompensation, TaskSpaceLaw, TaskSpaceParams};
use plantlab_shared::{Channels, ErrorReport};

/// The law, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Law {
    TransposeJacobian,
    ModifiedTransposeJacobian {
        inv_e_max: [f32; 2],
        inv_e_dot_max: [f32; 2],
        k_max: f32,
    },
    ComputedTorque,
}

/// The friction compensator, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Friction {
    None,
    LuGre(LuGreConfig),
    Rbf { net: RbfConfig, lambda: f32 },
}

/// Immutable coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Config {
    joint_lsb: f32,
    task_lsb: f32,
    counts_per_nm: f32,
    limit: f32,
    kp: [f32; 2],
    kd: [f32; 2],
    l1: f32,
    l2: f32,
    a1: f32,
    a2: f32,
    a3: f32,
    g1: f32,
    g2: f32,
    det_min: f32,
    inv_dt: f32,
    filter_weight: f32,
    law: Law,
    friction: Friction,
}

/// State of the law.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct State {
    joint_rate: [RateFilter; 2],
    reference_rate: [RateFilter; 2],
    reference_accel: [f32; 2],
    previous_reference_rate: [f32; 2],
    samples: u8,
    /// Previous task-space torque (MTJ), N·m.
    delayed: [f32; 2],
    lugre: [LuGre; 2],
    rbf: [Rbf; 2],
}

/// The configured task-space law with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpace {
    cfg: Config,
    joint_filter: RateFilterConfig,
    task_filter: RateFilterConfig,
    state: State,
}

impl TaskSpace {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &TaskSpaceParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        let a = &p.arm;
        let [l1, l2] = a.length_m;
        let [m1, m2] = a.mass_kg;
        let [lc1, lc2] = a.com_m;
        let [i1, i2] = a.inertia_kg_m2;
        let law = match p.law {
            TaskSpaceLaw::TransposeJacobian => Law::TransposeJacobian,
            TaskSpaceLaw::ModifiedTransposeJacobian {
                e_max_m,
                e_dot_max_m_s,
                k_max,
            } => Law::ModifiedTransposeJacobian {
                inv_e_max: e_max_m.map(|v| 1.0 / v),
                inv_e_dot_max: e_dot_max_m_s.map(|v| 1.0 / v),
                k_max,
            },
            TaskSpaceLaw::ComputedTorque => Law::ComputedTorque,
        };
        let friction = match &p.friction {
            FrictionCompensation::None => Friction::None,
            FrictionCompensation::LuGre(l) => Friction::LuGre(LuGreConfig::new(l, p.dt_s)),
            FrictionCompensation::Rbf(r) => Friction::Rbf {
                net: RbfConfig::new(r, p.dt_s),
                lambda: r.lambda_per_s,
            },
        };
        Ok(Self {
            cfg: Config {
                joint_lsb: p.joint_lsb_rad,
                task_lsb: p.task_lsb_m,
                counts_per_nm: 1.0 / p.torque_lsb_nm,
                limit: p.torque_limit_nm,
                kp: p.kp_n_per_m,
                kd: p.kd_n_s_per_m,
                l1,
                l2,
                a1: m1 * lc1 * lc1 + i1 + m2 * (l1 * l1 + lc2 * lc2) + i2,
                a2: m2 * l1 * lc2,
                a3: m2 * lc2 * lc2 + i2,
                g1: a.gravity_m_s2 * (m1 * lc1 + m2 * l1),
                g2: a.gravity_m_s2 * m2 * lc2,
                det_min: 0.01 * l1 * l2,
                inv_dt: 1.0 / p.dt_s,
                filter_weight: p.dt_s / (p.dt_s + p.derivative_filter_s),
                law,
                friction,
            },
            joint_filter: RateFilterConfig::new(p.dt_s, p.derivative_filter_s, p.joint_lsb_rad),
            task_filter: RateFilterConfig::new(p.dt_s, p.derivative_filter_s, p.task_lsb_m),
            state: State::default(),
        })
    }

    /// One step in SI units: joint angles `theta` (rad) from counts `y`, reference counts `r`;
    /// returns the unclamped joint torques, N·m.
    #[inline]
    fn torques(&mut self, y: [i32; 2], r: [i32; 2]) -> [f32; 2] {
        let c = &self.cfg;
        let st = &mut self.state;
        let theta = y.map(|v| v as f32 * c.joint_lsb);
        let (s1, c1) = sin_cos(theta[0]);
        let (s2, c2) = sin_cos(theta[1]);
        let (s12, c12) = (s1 * c2 + c1 * s2, c1 * c2 - s1 * s2);
        let x = [c.l1 * c1 + c.l2 * c12, c.l1 * s1 + c.l2 * s12];
        let jac = [[-c.l1 * s1 - c.l2 * s12, -c.l2 * s12], [x[0], c.l2 * c12]];
        let [w1, w2] = [
            st.joint_rate[0].update(&self.joint_filter, y[0]),
            st.joint_rate[1].update(&self.joint_filter, y[1]),
        ];
        let x_dot = [
            jac[0][0] * w1 + jac[0][1] * w2,
            jac[1][0] * w1 + jac[1][1] * w2,
        ];
        let xd = r.map(|v| v as f32 * c.task_lsb);
        let xd_dot = [
            st.reference_rate[0].update(&self.task_filter, r[0]),
            st.reference_rate[1].update(&self.task_filter, r[1]),
        ];
        if st.samples >= 2 {
            for ((accel, &rate), &previous) in st
                .reference_accel
                .iter_mut()
                .zip(&xd_dot)
                .zip(&st.previous_reference_rate)
            {
                let raw = (rate - previous) * c.inv_dt;
                *accel += c.filter_weight * (raw - *accel);
            }
        }
        st.previous_reference_rate = xd_dot;
        st.samples = st.samples.saturating_add(1).min(2);
        let e = [xd[0] - x[0], xd[1] - x[1]];
        let e_dot = [xd_dot[0] - x_dot[0], xd_dot[1] - x_dot[1]];
        let force = [
            c.kp[0] * e[0] + c.kd[0] * e_dot[0],
            c.kp[1] * e[1] + c.kd[1] * e_dot[1],
        ];
        let transpose = |f: [f32; 2]| {
            [
                jac[0][0] * f[0] + jac[1][0] * f[1],
                jac[0][1] * f[0] + jac[1][1] * f[1],
            ]
        };
        let mut tau = match c.law {
            Law::TransposeJacobian => transpose(force),
            Law::ModifiedTransposeJacobian {
                inv_e_max,
                inv_e_dot_max,
                k_max,
            } => {
                let base = transpose(force);
                let mut tau = [0.0; 2];
                let terms = tau.iter_mut().zip(base).zip(st.delayed);
                let scales = e
                    .iter()
                    .zip(&e_dot)
                    .zip(inv_e_max.iter().zip(&inv_e_dot_max));
                for (((t, base), delayed), ((e, e_dot), (inv_e, inv_e_dot))) in terms.zip(scales) {
                    let weight = k_max * exp(-(e.abs() * inv_e + e_dot.abs() * inv_e_dot));
                    *t = clamp_nan_low(base + weight * delayed, -c.limit, c.limit).0;
                }
                st.delayed = tau;
                tau
            }
            Law::ComputedTorque => {
                let sum_rate = w1 + w2;
                let jdot_w = [
                    -c.l1 * c1 * w1 * w1 - c.l2 * c12 * sum_rate * sum_rate,
                    -c.l1 * s1 * w1 * w1 - c.l2 * s12 * sum_rate * sum_rate,
                ];
                let b = [
                    st.reference_accel[0] + force[0] - jdot_w[0],
                    st.reference_accel[1] + force[1] - jdot_w[1],
                ];
                let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
                let det = if det.abs() >= c.det_min {
                    det
                } else if det >= 0.0 {
                    c.det_min
                } else {
                    -c.det_min
                };
                let inv_det = 1.0 / det;
                let q_ddot = [
                    (jac[1][1] * b[0] - jac[0][1] * b[1]) * inv_det,
                    (-jac[1][0] * b[0] + jac[0][0] * b[1]) * inv_det,
                ];
                let h11 = c.a1 + 2.0 * c.a2 * c2;
                let h12 = c.a3 + c.a2 * c2;
                let coriolis = c.a2 * s2;
                [
                    h11 * q_ddot[0] + h12 * q_ddot[1] - coriolis * (2.0 * w1 * w2 + w2 * w2)
                        + c.g1 * c1
                        + c.g2 * c12,
                    h12 * q_ddot[0] + c.a3 * q_ddot[1] + coriolis * w1 * w1 + c.g2 * c12,
                ]
            }
        };
        match &c.friction {
            Friction::None => {}
            Friction::LuGre(model) => {
                tau[0] += st.lugre[0].torque(model, w1);
                tau[1] += st.lugre[1].torque(model, w2);
            }
            Friction::Rbf { net, lambda } => {
                let s = transpose([e_dot[0] + lambda * e[0], e_dot[1] + lambda * e[1]]);
                tau[0] += st.rbf[0].torque(net, w1, s[0]);
                tau[1] += st.rbf[1].torque(net, w2, s[1]);
            }
        }
        tau
    }
}

impl Controller for TaskSpace {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let (Some(&[y0, y1]), Some(&[r0, r1])) = (y.get(..2), r.get(..2)) else {
            self.safe_output(u);
            return StepFlags::BAD_INPUT;
        };
        let tau = self.torques([y0, y1], [r0, r1]);
        if !tau.iter().all(|t| t.is_finite()) {
            self.reset();
            self.safe_output(u);
            return StepFlags::BAD_INPUT;
        }
        u.clear();
        let mut saturated = false;
        for t in tau {
            let (clamped, moved) = clamp_nan_low(t, -self.cfg.limit, self.cfg.limit);
            saturated |= moved;
            let _ = u.push(to_counts(clamped * self.cfg.counts_per_nm));
        }
        StepFlags {
            saturated,
            bad_input: false,
        }
    }

    fn safe_output(&self, u: &mut Channels) {
        u.clear();
        let _ = u.push(0);
        let _ = u.push(0);
    }

    fn reset(&mut self) {
        self.state = State::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plantlab_shared::params::{LuGreParams, RbfParams, TwoLinkArm};
    use proptest::prelude::*;

    const JOINT_LSB: f64 = 1e-5;
    const TASK_LSB: f64 = 1e-6;
    const TORQUE_LSB: f64 = 1e-5;

    fn params(law: TaskSpaceLaw, friction: FrictionCompensation) -> TaskSpaceParams {
        TaskSpaceParams::lab_arm(law, friction)
    }

    fn mtj() -> TaskSpaceLaw {
        TaskSpaceLaw::ModifiedTransposeJacobian {
            e_max_m: [2e-3, 2e-3],
            e_dot_max_m_s: [2e-2, 2e-2],
            k_max: 0.9,
        }
    }

    /// f64 arm model: mass matrix, Coriolis and gravity terms, forward kinematics.
    struct Arm64 {
        a: [f64; 3],
        l: [f64; 2],
    }

    impl Arm64 {
        fn lab() -> Self {
            let p = TwoLinkArm::LAB;
            let (l1, l2) = (p.length_m[0] as f64, p.length_m[1] as f64);
            let (m1, m2) = (p.mass_kg[0] as f64, p.mass_kg[1] as f64);
            let (c1, c2) = (p.com_m[0] as f64, p.com_m[1] as f64);
            let (i1, i2) = (p.inertia_kg_m2[0] as f64, p.inertia_kg_m2[1] as f64);
            Self {
                a: [
                    m1 * c1 * c1 + i1 + m2 * (l1 * l1 + c2 * c2) + i2,
                    m2 * l1 * c2,
                    m2 * c2 * c2 + i2,
                ],
                l: [l1, l2],
            }
        }
        fn position(&self, q: [f64; 2]) -> [f64; 2] {
            [
                self.l[0] * q[0].cos() + self.l[1] * (q[0] + q[1]).cos(),
                self.l[0] * q[0].sin() + self.l[1] * (q[0] + q[1]).sin(),
            ]
        }
        fn jacobian(&self, q: [f64; 2]) -> [[f64; 2]; 2] {
            let (s1, c1, s12, c12) = (
                q[0].sin(),
                q[0].cos(),
                (q[0] + q[1]).sin(),
                (q[0] + q[1]).cos(),
            );
            [
                [-self.l[0] * s1 - self.l[1] * s12, -self.l[1] * s12],
                [self.l[0] * c1 + self.l[1] * c12, self.l[1] * c12],
            ]
        }
        fn mass(&self, q: [f64; 2]) -> [[f64; 2]; 2] {
            let c2 = q[1].cos();
            let h12 = self.a[2] + self.a[1] * c2;
            [[self.a[0] + 2.0 * self.a[1] * c2, h12], [h12, self.a[2]]]
        }
        /// Elbow-up inverse kinematics.
        fn inverse(&self, p: [f64; 2]) -> [f64; 2] {
            let (l1, l2) = (self.l[0], self.l[1]);
            let c2 = (p[0] * p[0] + p[1] * p[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
            let q2 = c2.clamp(-1.0, 1.0).acos();
            let q1 = p[1].atan2(p[0]) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
            [q1, q2]
        }
    }

    /// At the first step (all rates zero) the laws are their static formulas, evaluated here in
    /// f64: TJ `Jᵀ·Kp·e`, CT `H·J⁻¹·Kp·e`, both within 2e-5 N·m (f32 kinematics, 1e-5 N·m counts).
    #[test]
    fn first_step_matches_the_f64_formulas() {
        let arm = Arm64::lab();
        for (q, target) in [
            ([0.3, 1.2], [0.25, 0.12]),
            ([-0.5, 2.0], [0.1, -0.05]),
            ([1.0, 0.4], [0.0, 0.3]),
        ] {
            let y = q.map(|v: f64| (v / JOINT_LSB).round() as i32);
            let r = target.map(|v: f64| (v / TASK_LSB).round() as i32);
            let qc = y.map(|v| v as f64 * JOINT_LSB);
            let x = arm.position(qc);
            let e = [r[0] as f64 * TASK_LSB - x[0], r[1] as f64 * TASK_LSB - x[1]];
            let j = arm.jacobian(qc);
            let f = [400.0 * e[0], 400.0 * e[1]];
            let tj = [
                j[0][0] * f[0] + j[1][0] * f[1],
                j[0][1] * f[0] + j[1][1] * f[1],
            ];
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            let qdd = [
                (j[1][1] * f[0] - j[0][1] * f[1]) / det,
                (-j[1][0] * f[0] + j[0][0] * f[1]) / det,
            ];
            let h = arm.mass(qc);
            let ct = [
                h[0][0] * qdd[0] + h[0][1] * qdd[1],
                h[1][0] * qdd[0] + h[1][1] * qdd[1],
            ];
            for (law, want) in [
                (TaskSpaceLaw::TransposeJacobian, tj),
                (mtj(), tj),
                (TaskSpaceLaw::ComputedTorque, ct),
            ] {
                let mut c = TaskSpace::new(&params(law, FrictionCompensation::None)).unwrap();
                let mut u = Channels::new();
                c.step(&y, &r, &mut u);
                for k in 0..2 {
                    let want = want[k].clamp(-1.0, 1.0);
                    let got = u[k] as f64 * TORQUE_LSB;
                    assert!(
                        (got - want).abs() < 2e-5,
                        "{law:?} q {q:?}: {got} vs {want}"
                    );
                }
            }
        }
    }

    /// Task-space RMS error, in m, over a 0.05 m circle in 4 s on the lab arm with LuGre joint
    /// friction (the seed-2 set), simulated in f64 at 10 kHz.
    fn circle_rms(law: TaskSpaceLaw, friction: FrictionCompensation) -> f64 {
        let arm = Arm64::lab();
        let fr = LuGreParams::SEED2_CFA;
        let (fc, fs, ws) = (fr.fc_nm as f64, fr.fs_nm as f64, fr.stribeck_rad_s as f64);
        let (s0, s1, s2) = (
            fr.sigma0_nm_per_rad as f64,
            fr.sigma1_nm_s_per_rad as f64,
            fr.sigma2_nm_s_per_rad as f64,
        );
        let mut c = TaskSpace::new(&params(law, friction)).unwrap();
        let centre = [0.2, 0.15];
        let target = |t: f64| {
            let a = 2.0 * core::f64::consts::PI * t / 4.0;
            [centre[0] + 0.05 * a.cos(), centre[1] + 0.05 * a.sin()]
        };
        let mut q = arm.inverse(target(0.0));
        let (mut w, mut z) = ([0.0f64; 2], [0.0f64; 2]);
        let mut u = Channels::new();
        let mut sum = 0.0;
        let steps = 4000;
        for k in 0..steps {
            let t = k as f64 * 1e-3;
            let xd = target(t);
            let y = q.map(|v| (v / JOINT_LSB).round() as i32);
            let r = xd.map(|v| (v / TASK_LSB).round() as i32);
            c.step(&y, &r, &mut u);
            let tau = [u[0] as f64 * TORQUE_LSB, u[1] as f64 * TORQUE_LSB];
            let x = arm.position(q);
            sum += (xd[0] - x[0]).powi(2) + (xd[1] - x[1]).powi(2);
            for _ in 0..10 {
                let h = arm.mass(q);
                let hs = arm.a[1] * q[1].sin();
                let mut rhs = [0.0; 2];
                for i in 0..2 {
                    let g = fc + (fs - fc) * (-(w[i] / ws).powi(2)).exp();
                    let z_dot = w[i] - s0 * w[i].abs() * z[i] / g;
                    z[i] += z_dot * 1e-4;
                    let friction = s0 * z[i] + s1 * z_dot + s2 * w[i];
                    rhs[i] = tau[i] - friction;
                }
                rhs[0] += hs * (2.0 * w[0] * w[1] + w[1] * w[1]);
                rhs[1] -= hs * w[0] * w[0];
                let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
                let acc = [
                    (h[1][1] * rhs[0] - h[0][1] * rhs[1]) / det,
                    (-h[1][0] * rhs[0] + h[0][0] * rhs[1]) / det,
                ];
                for i in 0..2 {
                    w[i] += acc[i] * 1e-4;
                    q[i] += w[i] * 1e-4;
                }
            }
        }
        (sum / steps as f64).sqrt()
    }

    fn rbf() -> FrictionCompensation {
        FrictionCompensation::Rbf(RbfParams::LAB_ARM)
    }

    #[test]
    fn friction_compensation_shrinks_the_tracking_error() {
        let lugre = FrictionCompensation::LuGre(LuGreParams::SEED2_CFA);
        let none = FrictionCompensation::None;
        let tj = circle_rms(TaskSpaceLaw::TransposeJacobian, none);
        let tj_mb = circle_rms(TaskSpaceLaw::TransposeJacobian, lugre);
        let mtj_mb = circle_rms(mtj(), lugre);
        let ct_mb = circle_rms(TaskSpaceLaw::ComputedTorque, lugre);
        let tj_rbf = circle_rms(TaskSpaceLaw::TransposeJacobian, rbf());
        std::eprintln!(
            "circle RMS: TJ {tj:.2e}, TJ+MB {tj_mb:.2e}, MTJ+MB {mtj_mb:.2e}, CT+MB {ct_mb:.2e}, \
             TJ+RBF {tj_rbf:.2e} m"
        );
        assert!(
            tj_mb < 0.7 * tj,
            "model-based compensation: {tj_mb} vs {tj}"
        );
        assert!(mtj_mb < tj_mb, "MTJ + MB {mtj_mb} vs TJ + MB {tj_mb}");
        assert!(tj_rbf < tj, "RBF compensation: {tj_rbf} vs {tj}");
        assert!(ct_mb < 5e-3, "CT + MB {ct_mb}");
    }

    proptest! {
        #[test]
        fn any_input_gives_bounded_torques(
            inputs in prop::collection::vec(prop::array::uniform4(any::<i32>()), 1..60),
            law in 0..3usize, friction in 0..3usize,
        ) {
            let law = [TaskSpaceLaw::TransposeJacobian, mtj(), TaskSpaceLaw::ComputedTorque][law];
            let friction = [FrictionCompensation::None,
                FrictionCompensation::LuGre(LuGreParams::SEED2_CFA), rbf()][friction];
            let mut c = TaskSpace::new(&params(law, friction)).unwrap();
            let mut u = Channels::new();
            for [a, b, x, y] in inputs {
                let f = c.step(&[a, b], &[x, y], &mut u);
                prop_assert_eq!(u.len(), 2);
                prop_assert!(u.iter().all(|&t| t.abs() <= 100_000), "{:?}", u);
                if f.bad_input {
                    prop_assert_eq!(u.as_slice(), &[0, 0]);
                }
            }
            prop_assert!(c.step(&[1], &[1, 2], &mut u).bad_input);
        }
    }
}
