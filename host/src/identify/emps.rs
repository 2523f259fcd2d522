//! The EMPS benchmark (Janot, Gautier, Brunot 2019): a prismatic joint driven by a DC motor,
//! measured in closed loop. Closed-loop simulation from the reference `qg`, IDIM least-squares
//! identification of `M·q'' + Fv·q' + Fc·sign(q') + offset = force`, and an output-error LuGre
//! extension fitted on the simulation.
//!
//! Closed loop as the benchmark describes it: `vir = kp·kv·(qg − q) − kv·q̇f + pulse`, saturated
//! at ±10 V, force = gτ·vir, held over the 1 ms period; `q̇f = (qf(k) − qf(k−1))/dt` with
//! `qf(k) = (q(k) + q(k−1))/2`. The pulses of `DATA_EMPS_PULSES.csv` enter as a voltage: the
//! recorded `vir` minus the control law on the recorded `qm` is `pulses_N` to 1.4 %, so the
//! column is added to `vir` before saturation.

use super::lugre::LuGre;
use crate::table::{Table, TableError};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Position-loop gain, 1/s.
pub const KP: f64 = 160.18;
/// Velocity-loop gain, V·s/m.
pub const KV: f64 = 243.45;
/// Drive gain, N/V.
pub const G_TAU: f64 = 35.15065;
/// Control voltage limit, V.
pub const VIR_LIMIT_V: f64 = 10.0;
/// Controller period, s.
pub const DT_S: f64 = 1e-3;
/// Plant integration substeps per controller period.
pub const SUBSTEPS: usize = 10;
/// Fewest samples a record must have.
pub const MIN_SAMPLES: usize = 500;
/// Half-width of the Savitzky–Golay window for the IDIM derivatives, samples. On the training
/// file the IDIM mass grows with the window (95.2 kg at 3, 95.5 at 5, 98.0 at 15, 108 at 50):
/// a wide quadratic window blurs the sharp accelerations at the motion's reversals. 5 (11 ms)
/// keeps every parameter within 0.7 % of the benchmark's own IDIM estimate.
pub const IDIM_HALF_WINDOW: usize = 5;

/// The benchmark's reference parameters (IDIM-LS, its estimation file).
pub const REFERENCE: Emps = Emps {
    m: 95.1089,
    fv: 203.5034,
    fc: 20.3935,
    offset: -3.1648,
};

/// Rigid-body model with Coulomb + viscous friction and a constant offset force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Emps {
    /// Moving mass, kg.
    #[serde(rename = "M")]
    pub m: f64,
    /// Viscous friction, N·s/m.
    #[serde(rename = "Fv")]
    pub fv: f64,
    /// Coulomb friction, N.
    #[serde(rename = "Fc")]
    pub fc: f64,
    /// Offset force, N.
    pub offset: f64,
}

/// The friction the simulated plant feels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Friction {
    /// `Fv·q' + Fc·sign(q')` (the reference model).
    CoulombViscous,
    /// LuGre with `σ2 = Fv` and the Coulomb level `Fc` from the rigid-body model.
    LuGre(LuGre),
}

/// One EMPS record.
#[derive(Debug, Clone)]
pub struct Record {
    /// Where it was read from.
    pub path: PathBuf,
    /// Measured position, m.
    pub qm: Vec<f64>,
    /// Reference position, m.
    pub qg: Vec<f64>,
    /// Measured drive force gτ·vir, N.
    pub force: Vec<f64>,
    /// Disturbance pulses, V (zeros when the file has none).
    pub pulses: Vec<f64>,
}

impl Record {
    /// Read a benchmark CSV (columns `t`, `qm`, `qg`, `force_N(gtau*vir)`, optional `pulses_N`):
    /// at least [`MIN_SAMPLES`] rows, `t` increasing, `qg` varying.
    pub fn read(path: &Path) -> Result<Record, TableError> {
        let t = Table::read(path)?;
        t.require_rows(MIN_SAMPLES)?;
        t.increasing_column("t")?;
        let pulses = match t.column("pulses_N") {
            Ok(p) => p.to_vec(),
            Err(_) => vec![0.0; t.len()],
        };
        Ok(Record {
            path: path.to_owned(),
            qm: t.column("qm")?.to_vec(),
            qg: t.varying_column("qg")?.to_vec(),
            force: t.column("force_N(gtau*vir)")?.to_vec(),
            pulses,
        })
    }
}

/// A closed-loop simulation's outputs.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Position at each sample, m.
    pub q: Vec<f64>,
    /// Drive force at each sample, N.
    pub force: Vec<f64>,
}

impl Emps {
    /// Simulate the closed loop over `rec`'s reference and pulses, starting at rest at `qm[0]`.
    pub fn simulate(&self, rec: &Record, friction: Friction) -> Simulation {
        let n = rec.qg.len();
        let h = DT_S / SUBSTEPS as f64;
        let (mut q, mut v) = (rec.qm.first().copied().unwrap_or(0.0), 0.0);
        let mut z = 0.0;
        let (mut q_prev, mut qf_prev) = (q, q);
        let mut out = Simulation {
            q: Vec::with_capacity(n),
            force: Vec::with_capacity(n),
        };
        for k in 0..n {
            let qf = 0.5 * (q + q_prev);
            let velocity = (qf - qf_prev) / DT_S;
            let vir = (KP * KV * (rec.qg[k] - q) - KV * velocity + rec.pulses[k])
                .clamp(-VIR_LIMIT_V, VIR_LIMIT_V);
            let f = G_TAU * vir;
            out.q.push(q);
            out.force.push(f);
            (q_prev, qf_prev) = (q, qf);
            for _ in 0..SUBSTEPS {
                let friction_force = match friction {
                    Friction::CoulombViscous => self.fv * v + self.fc * sign(v),
                    Friction::LuGre(l) => {
                        let (force, z_next) = l.step(z, v, h);
                        z = z_next;
                        force
                    }
                };
                v += h * (f - friction_force - self.offset) / self.m;
                q += h * v;
            }
        }
        out
    }

    /// The benchmark's relative errors (%) of this model's simulation on `rec`.
    pub fn relative_errors(&self, rec: &Record, friction: Friction) -> RelativeErrors {
        let sim = self.simulate(rec, friction);
        RelativeErrors {
            position_pct: relative_error_pct(&rec.qm, &sim.q),
            force_pct: relative_error_pct(&rec.force, &sim.force),
        }
    }
}

/// `sign` with `sign(0) = 0`.
fn sign(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Simulation relative errors, %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RelativeErrors {
    /// `100·‖q − q̂‖/‖q‖`.
    pub position_pct: f64,
    /// `100·‖F − F̂‖/‖F‖`.
    pub force_pct: f64,
}

/// The benchmark's relative error `100·‖y − ŷ‖₂/‖y‖₂`, %.
pub fn relative_error_pct(y: &[f64], y_hat: &[f64]) -> f64 {
    let num: f64 = y.iter().zip(y_hat).map(|(a, b)| (a - b) * (a - b)).sum();
    let den: f64 = y.iter().map(|a| a * a).sum();
    100.0 * (num / den).sqrt()
}

/// Savitzky–Golay (quadratic, half-window `m`) first and second derivatives of `x` sampled at
/// `dt`; the `m` samples at each end are left out (returned range: `m..len−m`).
pub fn savitzky_golay_derivatives(x: &[f64], m: usize, dt: f64) -> (Vec<f64>, Vec<f64>) {
    let n = 2 * m + 1;
    let ks: Vec<f64> = (0..n).map(|i| i as f64 - m as f64).collect();
    let s2: f64 = ks.iter().map(|k| k * k).sum();
    let mean2 = s2 / n as f64;
    let s4c: f64 = ks.iter().map(|k| (k * k - mean2).powi(2)).sum();
    let mut d1 = Vec::new();
    let mut d2 = Vec::new();
    for i in m..x.len().saturating_sub(m) {
        let w = &x[i - m..=i + m];
        let b: f64 = ks.iter().zip(w).map(|(k, y)| k * y).sum::<f64>() / s2;
        let c: f64 = ks
            .iter()
            .zip(w)
            .map(|(k, y)| (k * k - mean2) * y)
            .sum::<f64>()
            / s4c;
        d1.push(b / dt);
        d2.push(2.0 * c / (dt * dt));
    }
    (d1, d2)
}

/// Solve the least-squares problem `min ‖A·θ − b‖` from its normal equations `AᵀA·θ = Aᵀb`
/// (Gaussian elimination with partial pivoting); `None` when `AᵀA` is singular.
pub fn least_squares<const P: usize>(rows: &[[f64; P]], b: &[f64]) -> Option<[f64; P]> {
    let mut a = [[0.0; P]; P];
    let mut r = [0.0; P];
    for (row, &y) in rows.iter().zip(b) {
        for i in 0..P {
            r[i] += row[i] * y;
            for j in 0..P {
                a[i][j] += row[i] * row[j];
            }
        }
    }
    for col in 0..P {
        let pivot = (col..P).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() < 1e-12 * a[col][col].abs().max(1e-300) || a[pivot][col] == 0.0 {
            return None;
        }
        a.swap(col, pivot);
        r.swap(col, pivot);
        let pivot_row = a[col];
        for i in col + 1..P {
            let f = a[i][col] / pivot_row[col];
            for (x, p) in a[i][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            r[i] -= f * r[col];
        }
    }
    let mut x = [0.0; P];
    for i in (0..P).rev() {
        let s: f64 = (i + 1..P).map(|j| a[i][j] * x[j]).sum();
        x[i] = (r[i] - s) / a[i][i];
    }
    Some(x)
}

/// An identification that cannot proceed on this record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmpsError {
    /// The regressors are collinear (the record does not excite every parameter).
    #[error("{path}: the record does not excite M, Fv, Fc and offset independently")]
    NotExciting {
        /// The record.
        path: PathBuf,
    },
}

/// Inverse dynamic identification (IDIM-LS): velocity and acceleration of the measured position
/// by a Savitzky–Golay filter of `half_window` ([`IDIM_HALF_WINDOW`]), then least squares of the measured force on
/// `[q'', q', sign(q'), 1]`.
pub fn idim_ls(rec: &Record, half_window: usize) -> Result<Emps, EmpsError> {
    let m = half_window;
    let (v, a) = savitzky_golay_derivatives(&rec.qm, m, DT_S);
    let rows: Vec<[f64; 4]> = v
        .iter()
        .zip(&a)
        .map(|(&v, &a)| [a, v, sign(v), 1.0])
        .collect();
    let theta = least_squares(&rows, &rec.force[m..m + rows.len()]).ok_or_else(|| {
        EmpsError::NotExciting {
            path: rec.path.clone(),
        }
    })?;
    Ok(Emps {
        m: theta[0],
        fv: theta[1],
        fc: theta[2],
        offset: theta[3],
    })
}

/// One test file's figures.
#[derive(Debug, Clone, Serialize)]
pub struct TestResult {
    /// The test file.
    pub file: String,
    /// Position relative error of the closed-loop simulation, %.
    pub position_relerr_pct: f64,
    /// Force relative error, %.
    pub force_relerr_pct: f64,
    /// The same with the benchmark's reference parameters, for comparison.
    pub reference_position_relerr_pct: f64,
    /// Force relative error with the reference parameters, %.
    pub reference_force_relerr_pct: f64,
}

/// What `plantlab identify emps` writes as JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Always `plantlab.identify.emps/1`.
    pub schema: &'static str,
    /// IDIM-LS parameters from the training file.
    pub params: Emps,
    /// The benchmark's reference parameters.
    pub reference: Emps,
    /// Relative deviation of each identified parameter from the reference, %.
    pub deviation_pct: Emps,
    /// The training file.
    pub train_file: String,
    /// Training-file simulation errors, identified parameters.
    pub train: RelativeErrors,
    /// One entry per test file.
    pub tests: Vec<TestResult>,
    /// The output-error fits by CFA (absent when skipped).
    pub output_error: Option<OutputErrorFits>,
}

/// Identify on `train` by IDIM-LS and score the closed-loop simulation on `tests`.
pub fn identify(train: &Record, tests: &[Record]) -> Result<Report, EmpsError> {
    let params = idim_ls(train, IDIM_HALF_WINDOW)?;
    let dev = |a: f64, b: f64| 100.0 * (a - b) / b.abs();
    let friction = Friction::CoulombViscous;
    let tests = tests
        .iter()
        .map(|t| {
            let ours = params.relative_errors(t, friction);
            let reference = REFERENCE.relative_errors(t, friction);
            TestResult {
                file: t.path.display().to_string(),
                position_relerr_pct: ours.position_pct,
                force_relerr_pct: ours.force_pct,
                reference_position_relerr_pct: reference.position_pct,
                reference_force_relerr_pct: reference.force_pct,
            }
        })
        .collect();
    Ok(Report {
        schema: "plantlab.identify.emps/1",
        params,
        reference: REFERENCE,
        deviation_pct: Emps {
            m: dev(params.m, REFERENCE.m),
            fv: dev(params.fv, REFERENCE.fv),
            fc: dev(params.fc, REFERENCE.fc),
            offset: dev(params.offset, REFERENCE.offset),
        },
        train_file: train.path.display().to_string(),
        train: params.relative_errors(train, friction),
        tests,
        output_error: None,
    })
}

/// Output-error fits on the closed-loop simulation with the seed-2 Cuttlefish Algorithm.
#[derive(Debug, Clone, Serialize)]
pub struct OutputErrorFits {
    /// Coulomb + viscous model fitted to the training force (the IDIM result ±20 % as the box).
    pub coulomb_viscous: Emps,
    /// Test-file errors of that model, one per test file.
    pub coulomb_viscous_tests: Vec<RelativeErrors>,
    /// LuGre on top of the fitted rigid body (Fs, vs, σ0, σ1 fitted; Fc, σ2 = Fv kept).
    pub lugre: LuGre,
    /// Test-file errors with LuGre friction.
    pub lugre_tests: Vec<RelativeErrors>,
    /// Evaluations each fit spent.
    pub evaluations_per_fit: usize,
}

/// Fit the closed-loop simulation to the training file's force with CFA (`evaluations` per
/// fit): first M, Fv, Fc, offset (Coulomb + viscous), then LuGre's Fs, vs, σ0, σ1 on top.
pub fn output_error_fits(
    train: &Record,
    tests: &[Record],
    start: &Emps,
    evaluations: usize,
    seed: u64,
) -> Result<OutputErrorFits, super::search_space::OptimiseError> {
    use super::cfa::Cfa;
    use super::search_space::Bounds;
    let cfa = Cfa {
        iterations: (evaluations / 40).max(2) - 1,
        seed,
        ..Cfa::default()
    };
    let around = |name: &'static str, v: f64| (name, v - 0.2 * v.abs(), v + 0.2 * v.abs());
    let rigid_bounds = Bounds::new([
        around("M", start.m),
        around("Fv", start.fv),
        around("Fc", start.fc),
        around("offset", start.offset),
    ])?;
    let rigid = |x: &[f64]| Emps {
        m: x[0],
        fv: x[1],
        fc: x[2],
        offset: x[3],
    };
    let force_cost = |e: &Emps, f: Friction| e.relative_errors(train, f).force_pct;
    let o = cfa.minimise(&rigid_bounds, &|x: &[f64]| {
        force_cost(&rigid(x), Friction::CoulombViscous)
    })?;
    let cv = rigid(&o.x);
    let lugre_bounds = Bounds::new([
        ("Fs", 0.5 * cv.fc, 3.0 * cv.fc),
        ("vs", 1e-4, 0.05),
        ("sigma0", 1e3, 1e7),
        ("sigma1", 0.0, 2000.0),
    ])?;
    let lugre = |x: &[f64]| LuGre {
        fc: cv.fc,
        fs: x[0],
        ws: x[1],
        sigma0: x[2],
        sigma1: x[3],
        sigma2: cv.fv,
    };
    let o = cfa.minimise(&lugre_bounds, &|x: &[f64]| {
        force_cost(&cv, Friction::LuGre(lugre(x)))
    })?;
    let l = lugre(&o.x);
    Ok(OutputErrorFits {
        coulomb_viscous: cv,
        coulomb_viscous_tests: tests
            .iter()
            .map(|t| cv.relative_errors(t, Friction::CoulombViscous))
            .collect(),
        lugre: l,
        lugre_tests: tests
            .iter()
            .map(|t| cv.relative_errors(t, Friction::LuGre(l)))
            .collect(),
        evaluations_per_fit: o.evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn savitzky_golay_is_exact_on_quadratics() {
        let x: Vec<f64> = (0..100)
            .map(|i| {
                let t = i as f64 * 0.01;
                3.0 + 2.0 * t - 4.0 * t * t
            })
            .collect();
        let (d1, d2) = savitzky_golay_derivatives(&x, 5, 0.01);
        assert_eq!(d1.len(), 90);
        let t = 5.0 * 0.01;
        assert!((d1[0] - (2.0 - 8.0 * t)).abs() < 1e-9);
        assert!(d2.iter().all(|a| (a + 8.0).abs() < 1e-7));
    }

    proptest::proptest! {
        #[test]
        fn least_squares_recovers_exact_coefficients(
            theta in proptest::array::uniform3(-100.0f64..100.0)
        ) {
            let rows: Vec<[f64; 3]> = (0..20)
                .map(|i| { let x = i as f64; [x, (x * 0.7).sin(), 1.0] })
                .collect();
            let b: Vec<f64> = rows.iter().map(|r| r.iter().zip(&theta).map(|(a, t)| a * t).sum()).collect();
            let got = least_squares(&rows, &b).unwrap();
            for (g, t) in got.iter().zip(&theta) {
                proptest::prop_assert!((g - t).abs() < 1e-7 * (1.0 + t.abs()));
            }
        }
    }

    #[test]
    fn collinear_regressors_are_refused() {
        let rows = vec![[1.0, 2.0]; 10];
        assert!(least_squares(&rows, &[1.0; 10]).is_none());
    }
}
