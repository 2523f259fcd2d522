//! Heave–pitch matrices of the planing hull with a stern interceptor (seed 4), identified by the
//! real-coded GA on simulation error and compared with equation-error least squares, on the
//! seed's experiment plan: steps of 20–100 % (tests 1–5) and sinusoids of 40 % and 50 % at
//! 10.41, 9.18, 8.25, 6.91 and 6.00 rad/s (tests 6–15); training on tests 6, 7, 9, 10, 11, 12,
//! 14, 15, validation on 8 and 13.
//!
//! Model structure (the seed's equation is not legible; this places its ten entries as a coupled
//! 2-DOF linear model, in the order in which the seed's Table 7 values give a stable hull):
//!
//! ```text
//! z'' = a1·z + a2·z' + a3·θ' + a4·θ + b1·u
//! θ'' = a5·z + a6·z' + a7·θ' + a8·θ + b2·u
//! ```
//!
//! z heave (rise of the centre of gravity, m), θ pitch (trim, rad), u interceptor stroke as a
//! fraction of the maximum (0–1), all as deviations from the running trim point.

use super::ga::Ga;
use super::metrics::DataError;
use super::search_space::{Bounds, Optimum};
use crate::diagnose::nominal::state_space_tf;
use indicatif::ProgressBar;
use nalgebra::{DMatrix, DVector, Matrix4, Matrix5};

/// Parameter names, in the order of [`HeavePitch::to_vec`].
pub const NAMES: [&str; 10] = ["a1", "a2", "a3", "a4", "a5", "a6", "a7", "a8", "b1", "b2"];

/// The heave–pitch model's ten entries.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeavePitch {
    /// a1..a8 (1/s² on positions, 1/s on rates).
    pub a: [f64; 8],
    /// b1 (m/s² per unit stroke), b2 (rad/s² per unit stroke).
    pub b: [f64; 2],
}

/// One experiment: the stroke applied and the measured heave and pitch.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// Test number (1–15 in the seed's plan).
    pub test: usize,
    /// Stroke, fraction of the maximum, per sample.
    pub u: Vec<f64>,
    /// Heave, m.
    pub heave: Vec<f64>,
    /// Pitch, rad.
    pub pitch: Vec<f64>,
}

impl HeavePitch {
    /// Table 7 of the seed.
    pub fn seed4() -> HeavePitch {
        HeavePitch {
            a: [
                57.318, -12.088, 85.186, 133.987, -4.002, -1.406, -5.946, -0.333,
            ],
            b: [11.393, -0.795],
        }
    }

    /// `[a1..a8, b1, b2]`.
    pub fn to_vec(&self) -> Vec<f64> {
        self.a.iter().chain(&self.b).copied().collect()
    }

    /// From `[a1..a8, b1, b2]`.
    pub fn from_slice(x: &[f64]) -> HeavePitch {
        let mut m = HeavePitch {
            a: [0.0; 8],
            b: [0.0; 2],
        };
        m.a.copy_from_slice(&x[..8]);
        m.b.copy_from_slice(&x[8..10]);
        m
    }

    /// State matrix for x = [z, z', θ, θ'].
    fn state_matrix(&self) -> Matrix4<f64> {
        let a = &self.a;
        Matrix4::new(
            0.0, 1.0, 0.0, 0.0, //
            a[0], a[1], a[3], a[2], //
            0.0, 0.0, 0.0, 1.0, //
            a[4], a[5], a[7], a[6],
        )
    }

    /// The model as TOML (`kind = "heave_pitch"`, then `a` = a1..a8 and `b` = b1, b2).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        /// The heave–pitch model as written to TOML.
        #[derive(serde::Serialize)]
        #[serde(tag = "kind", rename = "heave_pitch")]
        struct HeavePitchToml<'a> {
            #[serde(flatten)]
            model: &'a HeavePitch,
        }
        toml::to_string(&HeavePitchToml { model: self })
    }

    /// Continuous transfer function from stroke (fraction of the maximum) to heave
    /// (`output` 0, m) or pitch (`output` 1, rad): `(num, den)` in descending powers of s.
    pub fn transfer_function(&self, output: usize) -> (Vec<f64>, Vec<f64>) {
        let a = DMatrix::from_fn(4, 4, |i, j| self.state_matrix()[(i, j)]);
        let mut c = [0.0; 4];
        c[if output == 0 { 0 } else { 2 }] = 1.0;
        state_space_tf(&a, &[0.0, self.b[0], 0.0, self.b[1]], &c)
    }

    /// Steady heave (m) and pitch (rad) per unit stroke; `None` when the state matrix is
    /// singular.
    pub fn static_gains(&self) -> Option<[f64; 2]> {
        let x = self
            .state_matrix()
            .lu()
            .solve(&nalgebra::Vector4::new(0.0, -self.b[0], 0.0, -self.b[1]))?;
        Some([x[0], x[2]])
    }

    /// True when every eigenvalue of the state matrix has a negative real part (false when the
    /// eigenvalues do not converge within [`super::lsq::SVD_MAX_ITERATIONS`] iterations).
    pub fn is_stable(&self) -> bool {
        nalgebra::Schur::try_new(
            self.state_matrix(),
            f64::EPSILON,
            super::lsq::SVD_MAX_ITERATIONS,
        )
        .is_some_and(|s| s.complex_eigenvalues().iter().all(|l| l.re < 0.0))
    }

    /// Heave and pitch for stroke `u` held over each period `dt_s`, from rest (exact
    /// zero-order-hold discretisation).
    pub fn simulate(&self, u: &[f64], dt_s: f64) -> (Vec<f64>, Vec<f64>) {
        let mut m = Matrix5::<f64>::zeros();
        m.fixed_view_mut::<4, 4>(0, 0)
            .copy_from(&self.state_matrix());
        m[(1, 4)] = self.b[0];
        m[(3, 4)] = self.b[1];
        let e = (m * dt_s).exp();
        // Plain arrays: this loop is the GA's inner loop.
        let phi: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| e[(i, j)]));
        let gamma: [f64; 4] = std::array::from_fn(|i| e[(i, 4)]);
        let mut x = [0.0; 4];
        let (mut z, mut th) = (Vec::with_capacity(u.len()), Vec::with_capacity(u.len()));
        for &uk in u {
            z.push(x[0]);
            th.push(x[2]);
            x = std::array::from_fn(|i| {
                phi[i][0] * x[0]
                    + phi[i][1] * x[1]
                    + phi[i][2] * x[2]
                    + phi[i][3] * x[3]
                    + gamma[i] * uk
            });
        }
        (z, th)
    }

    /// The seed's objective for one experiment: heave and pitch mean squared simulation errors,
    /// each divided by the measured signal's mean square, summed.
    pub fn objective(&self, e: &Experiment, dt_s: f64) -> f64 {
        let (z, th) = self.simulate(&e.u, dt_s);
        let nmse = |model: &[f64], measured: &[f64]| {
            let err: f64 = model
                .iter()
                .zip(measured)
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            let power: f64 = measured.iter().map(|v| v * v).sum();
            err / power.max(1e-300)
        };
        nmse(&z, &e.heave) + nmse(&th, &e.pitch)
    }
}

/// The seed's experiment plan: stroke for test `test` (1–15), `duration_s` long at `dt_s`.
pub fn plan_input(test: usize, duration_s: f64, dt_s: f64) -> Option<Vec<f64>> {
    const FREQS: [f64; 5] = [10.41, 9.18, 8.25, 6.91, 6.00];
    let n = (duration_s / dt_s).round() as usize;
    let t = |i: usize| i as f64 * dt_s;
    match test {
        1..=5 => Some(vec![0.2 * test as f64; n]),
        6..=15 => {
            let amp = if test <= 10 { 0.4 } else { 0.5 };
            let w = FREQS[(test - 6) % 5];
            Some((0..n).map(|i| amp * (w * t(i)).sin()).collect())
        }
        _ => None,
    }
}

/// The seed's split: training tests.
pub const TRAINING: [usize; 8] = [6, 7, 9, 10, 11, 12, 14, 15];
/// The seed's split: validation tests.
pub const VALIDATION: [usize; 2] = [8, 13];

/// Equation-error least squares: accelerations and rates by central differences of the measured
/// heave and pitch, regressed on positions, rates and stroke. Stroke, heave and pitch first pass
/// through the same centred moving average of `smoothing` samples, twice (`smoothing = 1`: none):
/// one linear filter on every signal leaves the linear model's equations intact while it takes
/// out the noise that differencing would amplify.
pub fn least_squares(
    experiments: &[Experiment],
    dt_s: f64,
    smoothing: usize,
) -> Result<HeavePitch, DataError> {
    let mut rows: Vec<([f64; 5], [f64; 2])> = Vec::new();
    for e in experiments {
        if e.u.len() != e.heave.len() || e.u.len() != e.pitch.len() || e.u.len() < 3 {
            return Err(DataError::Lengths {
                place: format!("test {}: stroke/heave/pitch", e.test),
                left: e.u.len(),
                right: e.heave.len().min(e.pitch.len()),
            });
        }
        let smooth = |x: &[f64]| moving_average(&moving_average(x, smoothing), smoothing);
        let (u, heave, pitch) = (smooth(&e.u), smooth(&e.heave), smooth(&e.pitch));
        let edge = smoothing.max(1);
        for k in edge..e.u.len().saturating_sub(edge) {
            let d = |x: &[f64]| (x[k + 1] - x[k - 1]) / (2.0 * dt_s);
            let dd = |x: &[f64]| (x[k + 1] - 2.0 * x[k] + x[k - 1]) / (dt_s * dt_s);
            // The second difference spans two hold periods, u[k − 1] and u[k].
            let stroke = 0.5 * (u[k - 1] + u[k]);
            rows.push((
                [heave[k], d(&heave), d(&pitch), pitch[k], stroke],
                [dd(&heave), dd(&pitch)],
            ));
        }
    }
    let phi = DMatrix::from_fn(rows.len(), 5, |i, j| rows[i].0[j]);
    let mut model = HeavePitch {
        a: [0.0; 8],
        b: [0.0; 2],
    };
    for out in 0..2 {
        let target = DVector::from_fn(rows.len(), |i, _| rows[i].1[out]);
        let theta = super::lsq::solve("heave-pitch regressors", &phi, &target)?;
        model.a[4 * out..4 * out + 4].copy_from_slice(&theta.as_slice()[..4]);
        model.b[out] = theta[4];
    }
    Ok(model)
}

/// Centred moving average over `width` samples (odd; shrinking at the ends).
fn moving_average(x: &[f64], width: usize) -> Vec<f64> {
    let half = width / 2;
    (0..x.len())
        .map(|k| {
            let lo = k.saturating_sub(half);
            let hi = (k + half + 1).min(x.len());
            x[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

/// GA vs least squares on the seed's split.
#[derive(Debug, Clone, PartialEq)]
pub struct ShipFit {
    /// The least-squares model.
    pub least_squares: HeavePitch,
    /// The GA model.
    pub ga: HeavePitch,
    /// The GA run.
    pub optimum: Optimum,
    /// Total objective over the training tests: (GA, least squares).
    pub training_total: (f64, f64),
    /// Objective per validation test: (test, GA, least squares).
    pub validation: Vec<(usize, f64, f64)>,
}

/// Highest natural frequency the physical search box admits, in rad/s: about three times the
/// fastest test sinusoid (10.41 rad/s).
pub const MAX_FREQUENCY_RAD_S: f64 = 30.0;
/// Lever arm between heave and pitch in the physical search box, in m: the model's length
/// overall (1.5 m).
pub const LEVER_ARM_M: f64 = 1.5;
/// Largest static shift per unit stroke the physical search box admits: heave in m and pitch in
/// rad (0.1 m and 0.1 rad, several times the seed's 14 mm and 3° over the full stroke).
pub const MAX_STATIC_SHIFT: f64 = 0.1;

/// The GA's search box over physical ranges, no sign assumed (the seed's Table 7 has entries of
/// either sign). With ω the highest natural frequency [`MAX_FREQUENCY_RAD_S`], L the lever arm
/// [`LEVER_ARM_M`] and Δ the largest static shift [`MAX_STATIC_SHIFT`]: stiffness on its own
/// axis |a1|, |a8| ≤ ω², pitch into heave |a4| ≤ ω²·L, heave into pitch |a5| ≤ ω²/L; damping
/// |a2|, |a7| ≤ 2ω, |a3| ≤ 2ω·L, |a6| ≤ 2ω/L; stroke |b1|, |b2| ≤ ω²·Δ.
pub fn physical_bounds() -> Bounds {
    let (w, l) = (MAX_FREQUENCY_RAD_S, LEVER_ARM_M);
    let half = [
        w * w,
        2.0 * w,
        2.0 * w * l,
        w * w * l,
        w * w / l,
        2.0 * w / l,
        2.0 * w,
        w * w,
        w * w * MAX_STATIC_SHIFT,
        w * w * MAX_STATIC_SHIFT,
    ];
    Bounds::new(NAMES.iter().zip(half).map(|(&name, h)| (name, -h, h)))
        .expect("the physical half-widths are positive and finite")
}

/// Where the GA searches and starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GaStart {
    /// The seed's method: a random initial population over [`physical_bounds`], nothing
    /// taken from least squares.
    Physical,
    /// A refinement of least squares: the box `least squares ± (|least squares| + 1)·spread`
    /// per entry, the least-squares model among the initial individuals (with elitism the GA
    /// cannot end worse than least squares on the training tests).
    AroundLeastSquares {
        /// Half-width of the box per entry, as a multiple of `|least squares| + 1`.
        spread: f64,
    },
}

/// Settings of [`identify`].
#[derive(Debug, Clone, PartialEq)]
pub struct ShipSearch {
    /// The GA.
    pub ga: Ga,
    /// Where the GA searches and starts.
    pub start: GaStart,
    /// Moving-average width of the least-squares prefilter, samples.
    pub smoothing: usize,
}

/// Fit by least squares, then by the GA on the total training objective (searching as
/// `settings.start` says); judge both on the validation tests.
pub fn identify(
    training: &[Experiment],
    validation: &[Experiment],
    dt_s: f64,
    settings: &ShipSearch,
    progress: &ProgressBar,
) -> Result<ShipFit, DataError> {
    let ls = least_squares(training, dt_s, settings.smoothing)?;
    let centre = ls.to_vec();
    let (bounds, initial) = match settings.start {
        GaStart::Physical => (physical_bounds(), Vec::new()),
        GaStart::AroundLeastSquares { spread } => {
            let bounds = Bounds::new(centre.iter().zip(NAMES).map(|(&c, name)| {
                let half = (c.abs() + 1.0) * spread;
                (name, c - half, c + half)
            }))
            .map_err(|e| DataError::Setting {
                field: "spread",
                reason: e.to_string(),
            })?;
            (bounds, vec![centre])
        }
    };
    let total = |m: &HeavePitch| -> f64 { training.iter().map(|e| m.objective(e, dt_s)).sum() };
    let optimum = settings.ga.minimise(
        &bounds,
        |x| {
            // An unstable candidate diverges: its cost is huge or infinite, never chosen.
            total(&HeavePitch::from_slice(x))
        },
        &initial,
        progress,
    )?;
    let best = HeavePitch::from_slice(&optimum.x);
    Ok(ShipFit {
        least_squares: ls,
        ga: best,
        training_total: (total(&best), total(&ls)),
        validation: validation
            .iter()
            .map(|e| (e.test, best.objective(e, dt_s), ls.objective(e, dt_s)))
            .collect(),
        optimum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_7_values_give_a_stable_hull_that_settles() {
        let m = HeavePitch::seed4();
        assert!(m.is_stable());
        let (z, th) = m.simulate(&vec![1.0; 3000], 0.01);
        let tail = |v: &[f64]| (v[2999] - v[2900]).abs();
        assert!(tail(&z) < 1e-6 && tail(&th) < 1e-6);
        assert_eq!(HeavePitch::from_slice(&m.to_vec()), m);
    }

    #[test]
    fn least_squares_is_exact_on_clean_finely_sampled_data() {
        let m = HeavePitch::seed4();
        let dt = 1e-3;
        let e: Vec<Experiment> = TRAINING
            .iter()
            .map(|&test| {
                let u = plan_input(test, 4.0, dt).unwrap();
                let (heave, pitch) = m.simulate(&u, dt);
                Experiment {
                    test,
                    u,
                    heave,
                    pitch,
                }
            })
            .collect();
        let ls = least_squares(&e, dt, 1).unwrap();
        for (a, b) in ls.to_vec().iter().zip(m.to_vec()) {
            assert!((a - b).abs() < 0.02 * b.abs() + 0.02, "{ls:?}");
        }
    }

    #[test]
    fn transfer_functions_match_the_simulation_and_the_static_gains() {
        let m = HeavePitch::seed4();
        let dt = 0.01;
        let u = plan_input(9, 5.0, dt).unwrap();
        let (z, th) = m.simulate(&u, dt);
        let gains = m.static_gains().unwrap();
        for (output, simulated) in [(0, &z), (1, &th)] {
            let (num, den) = m.transfer_function(output);
            assert_eq!((num.len(), den.len()), (4, 5));
            let gain = num[3] / den[4];
            assert!((gain - gains[output]).abs() < 1e-9 * gain.abs().max(1.0));
            let tf = crate::diagnose::nominal::zoh_discretise(&num, &den, dt).unwrap();
            // Both are strictly proper: u[k] first shows in y[k + 1].
            let y = tf.simulate(&u);
            let worst = y
                .iter()
                .zip(simulated.iter())
                .fold(0.0f64, |w, (a, b)| w.max((a - b).abs()));
            let scale = simulated.iter().fold(0.0f64, |w, v| w.max(v.abs()));
            assert!(
                worst < 1e-9 * scale.max(1e-12) + 1e-12,
                "output {output}: {worst}"
            );
        }
        let text = m.to_toml().unwrap();
        assert!(text.starts_with("kind = \"heave_pitch\""), "{text}");
    }

    #[test]
    fn mismatched_records_name_the_test() {
        let e = Experiment {
            test: 7,
            u: vec![0.0; 10],
            heave: vec![0.0; 9],
            pitch: vec![0.0; 10],
        };
        let err = least_squares(&[e], 0.01, 1).unwrap_err().to_string();
        assert!(err.contains("test 7"), "{err}");
    }

    #[test]
    fn physical_bounds_hold_the_seeds_table_and_the_simulated_hull() {
        let b = physical_bounds();
        let inside = |m: &HeavePitch| {
            m.to_vec()
                .iter()
                .zip(b.lo.iter().zip(&b.hi))
                .all(|(v, (lo, hi))| lo < v && v < hi)
        };
        assert!(inside(&HeavePitch::seed4()));
        // A hull of natural frequencies 8 and 7 rad/s, damping ratios 0.3 and 0.35, coupling
        // 0.2, whose full stroke lifts 14 mm and trims 3° (`hil-sim/plants/ship.toml`).
        let (wh, wp, k) = (8.0f64, 7.0f64, 0.2 * 8.0 * 7.0);
        let hull = HeavePitch {
            a: [-wh * wh, -4.8, 0.0, -k, -k, 0.0, -4.9, -wp * wp],
            b: [wh * wh * -0.014 + k * -0.052, k * -0.014 + wp * wp * -0.052],
        };
        assert!(inside(&hull));
    }

    #[test]
    fn plan_has_fifteen_tests() {
        assert!(plan_input(0, 1.0, 0.1).is_none() && plan_input(16, 1.0, 0.1).is_none());
        assert_eq!(
            plan_input(3, 1.0, 0.1).unwrap(),
            vec![0.6000000000000001; 10]
        );
        let s = plan_input(13, 10.0, 0.001).unwrap();
        assert!((s.iter().copied().fold(0.0, f64::max) - 0.5).abs() < 1e-3);
    }
}
