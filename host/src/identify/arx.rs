//! Closed-loop least-squares ARX (seed 3): identify the stabilised inner loop from data taken in
//! the loop, `y(t) = A·u(t−1) + B·u(t−2) − C·y(t−1) − D·y(t−2)`, `θ = (ΦᵀΦ)⁻¹ΦᵀY`, and map it to
//! the continuous `(a·s + b)/(s² + c·s + d)` by inverting the seed's Euler relations
//! `A = a·T`, `B = −a·T + b·T²`, `C = −2 + c·T`, `D = 1 − c·T + d·T²`.
//!
//! Least squares is biased by output noise, the more so the faster the sampling (successive
//! outputs differ little, so a little noise moves the regression a lot). [`identify`] therefore
//! solves the same equations with instrumental variables ([`Arx::fit_instrumental`]): first with
//! delayed inputs as instruments, then with the input and the model's own noise-free simulated
//! output, all uncorrelated with the noise when the input is the external excitation (the inner
//! loop's reference), as in the seed's closed-loop setting. [`Arx::fit`] is the seed's plain least
//! squares.
//!
//! The Euler map is first-order accurate: its error in `c` is about `d·T` and in `a` about
//! `(b − a·c)·T/2`, so sample fast compared with the loop's bandwidth.

use super::metrics::{check_excitation, check_lengths, check_signal, DataError, FitMetrics};
use super::transfer_function::TransferFunction;
use nalgebra::{DMatrix, DVector};

/// The discrete 2nd-order ARX model of the seed, coefficients named as there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arx {
    /// Weight of u(t−1).
    pub a: f64,
    /// Weight of u(t−2).
    pub b: f64,
    /// Weight of −y(t−1).
    pub c: f64,
    /// Weight of −y(t−2).
    pub d: f64,
    /// Sample period T, s.
    pub dt_s: f64,
}

/// An ARX fit, its continuous form, and its free-run error on the held-out tail of the record.
#[derive(Debug, Clone, PartialEq)]
pub struct ArxFit {
    /// The discrete model.
    pub arx: Arx,
    /// `(a·s + b)/(s² + c·s + d)` from the seed's formulas.
    pub continuous: TransferFunction,
    /// Samples used for the fit (the head of the record).
    pub train_samples: usize,
    /// Free-run simulation of the discrete model vs measured output on the held-out tail.
    pub holdout: FitMetrics,
    /// The same for the continuous model (zero-order-hold simulation).
    pub holdout_continuous: FitMetrics,
}

impl Arx {
    /// Least squares on `u`, `y` sampled at `dt_s`.
    pub fn fit(u: &[f64], y: &[f64], dt_s: f64) -> Result<Arx, DataError> {
        Arx::check(u, y, dt_s)?;
        Arx::solve(u, y, dt_s, |t| [u[t - 1], u[t - 2], -y[t - 1], -y[t - 2]])
    }

    fn check(u: &[f64], y: &[f64], dt_s: f64) -> Result<(), DataError> {
        check_lengths("input/output", u.len(), y.len())?;
        check_excitation("input", u, 10)?;
        check_signal("output", y, 10)?;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(DataError::Setting {
                field: "dt_s",
                reason: format!("{dt_s} s; need > 0"),
            });
        }
        Ok(())
    }

    /// Solve `Zᵀ·Φ·θ = Zᵀ·Y`, row `i` of `Z` being `instrument(t = i + 4)` (the regressors
    /// themselves for least squares).
    fn solve(
        u: &[f64],
        y: &[f64],
        dt_s: f64,
        instrument: impl Fn(usize) -> [f64; 4],
    ) -> Result<Arx, DataError> {
        let start = 4;
        let rows = u.len() - start;
        let regressor = |t: usize| [u[t - 1], u[t - 2], -y[t - 1], -y[t - 2]];
        let phi = DMatrix::from_fn(rows, 4, |i, j| regressor(i + start)[j]);
        let z = DMatrix::from_fn(rows, 4, |i, j| instrument(i + start)[j]);
        let target = DVector::from_fn(rows, |i, _| y[i + start]);
        let theta = (z.transpose() * &phi)
            .svd(true, true)
            .solve(&(z.transpose() * target), 1e-14)
            .map_err(|reason| DataError::Setting {
                field: "regressors",
                reason: reason.to_owned(),
            })?;
        Ok(Arx {
            a: theta[0],
            b: theta[1],
            c: theta[2],
            d: theta[3],
            dt_s,
        })
    }

    /// Instrumental variables: first with delayed inputs as instruments (consistent whatever the
    /// noise), then `steps` times with the previous estimate's simulated output.
    pub fn fit_instrumental(
        u: &[f64],
        y: &[f64],
        dt_s: f64,
        steps: usize,
    ) -> Result<Arx, DataError> {
        Arx::check(u, y, dt_s)?;
        let mut arx = Arx::solve(u, y, dt_s, |t| [u[t - 1], u[t - 2], u[t - 3], u[t - 4]])?;
        for _ in 0..steps {
            let x = arx.simulate(u, [y[0], y[1]]);
            if x.iter().any(|v| !v.is_finite()) {
                break;
            }
            arx = Arx::solve(u, y, dt_s, |t| [u[t - 1], u[t - 2], -x[t - 1], -x[t - 2]])?;
        }
        Ok(arx)
    }

    /// The continuous `(a·s + b)/(s² + c·s + d)` of the seed's Euler relations.
    pub fn continuous(&self) -> TransferFunction {
        let t = self.dt_s;
        TransferFunction {
            num: vec![self.a / t, (self.a + self.b) / (t * t)],
            den: vec![1.0, (self.c + 2.0) / t, (self.d + self.c + 1.0) / (t * t)],
        }
    }

    /// Free-run output for input `u`, the first two outputs given by `y0`.
    pub fn simulate(&self, u: &[f64], y0: [f64; 2]) -> Vec<f64> {
        let mut y = Vec::with_capacity(u.len());
        for t in 0..u.len() {
            let v = if t < 2 {
                y0[t]
            } else {
                self.a * u[t - 1] + self.b * u[t - 2] - self.c * y[t - 1] - self.d * y[t - 2]
            };
            y.push(v);
        }
        y
    }
}

/// Fit (instrumental variables) on the first `1 − holdout_fraction` of the
/// record and judge both models on the rest, in
/// free run from the start of the record.
pub fn identify(
    u: &[f64],
    y: &[f64],
    dt_s: f64,
    holdout_fraction: f64,
) -> Result<ArxFit, DataError> {
    if !(0.05..=0.8).contains(&holdout_fraction) {
        return Err(DataError::Setting {
            field: "holdout_fraction",
            reason: format!("{holdout_fraction}; need 0.05..=0.8"),
        });
    }
    check_lengths("input/output", u.len(), y.len())?;
    let train = ((1.0 - holdout_fraction) * u.len() as f64) as usize;
    let arx = Arx::fit_instrumental(&u[..train], &y[..train], dt_s, 5)?;
    let continuous = arx.continuous();
    let discrete_run = arx.simulate(u, [y[0], y[1.min(y.len() - 1)]]);
    let continuous_run = continuous.simulate(u, dt_s)?;
    Ok(ArxFit {
        arx,
        continuous,
        train_samples: train,
        holdout: FitMetrics::new(&y[train..], &discrete_run[train..]),
        holdout_continuous: FitMetrics::new(&y[train..], &continuous_run[train..]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #[test]
        fn euler_map_round_trips(a in -10.0f64..10.0, b in 1.0f64..1e3, c in 0.1f64..50.0,
                                 d in 1.0f64..1e3, t in 1e-4f64..1e-2) {
            // The seed's forward relations, then the inverse in `continuous`.
            let arx = Arx { a: a * t, b: -a * t + b * t * t, c: -2.0 + c * t,
                            d: 1.0 - c * t + d * t * t, dt_s: t };
            let g = arx.continuous();
            for (got, want) in [(g.num[0], a), (g.num[1], b), (g.den[1], c), (g.den[2], d)] {
                proptest::prop_assert!((got - want).abs() <= 1e-6 * want.abs().max(1.0));
            }
        }
    }

    #[test]
    fn noise_free_arx_data_gives_its_coefficients() {
        let truth = Arx {
            a: 0.02,
            b: 0.01,
            c: -1.8,
            d: 0.85,
            dt_s: 1e-3,
        };
        let u: Vec<f64> = (0..500).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
        let y = truth.simulate(&u, [0.0, 0.0]);
        let fit = Arx::fit(&u, &y, 1e-3).unwrap();
        for (g, w) in [
            (fit.a, truth.a),
            (fit.b, truth.b),
            (fit.c, truth.c),
            (fit.d, truth.d),
        ] {
            assert!((g - w).abs() < 1e-9);
        }
        assert!(Arx::fit(&[1.0; 50], &y[..50], 1e-3).is_err());
    }
}
