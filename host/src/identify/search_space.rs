//! The search space of a parameter fit and the result every optimiser returns.

/// A box `lo[i] ≤ x[i] ≤ hi[i]` with a name per parameter (for errors and reports).
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    /// Parameter names, in the order of `x`.
    pub names: Vec<String>,
    /// Lower bounds.
    pub lo: Vec<f64>,
    /// Upper bounds.
    pub hi: Vec<f64>,
}

/// A bound that cannot describe a search space.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundsError {
    /// `lo ≥ hi`, or a bound is not finite.
    #[error("bounds of `{name}`: lo = {lo}, hi = {hi}; need finite lo < hi")]
    Empty {
        /// The parameter.
        name: String,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
    /// Names and bounds of different lengths.
    #[error("{names} parameter names but {lo} lower and {hi} upper bounds")]
    Lengths {
        /// Number of names.
        names: usize,
        /// Number of lower bounds.
        lo: usize,
        /// Number of upper bounds.
        hi: usize,
    },
}

impl Bounds {
    /// Build from `(name, lo, hi)` triples, checking each.
    pub fn new<S: Into<String>>(
        params: impl IntoIterator<Item = (S, f64, f64)>,
    ) -> Result<Bounds, BoundsError> {
        let mut b = Bounds {
            names: Vec::new(),
            lo: Vec::new(),
            hi: Vec::new(),
        };
        for (name, lo, hi) in params {
            b.names.push(name.into());
            b.lo.push(lo);
            b.hi.push(hi);
        }
        b.validate()?;
        Ok(b)
    }

    /// Check lengths and that every interval is finite and non-empty.
    pub fn validate(&self) -> Result<(), BoundsError> {
        if self.names.len() != self.lo.len() || self.lo.len() != self.hi.len() {
            return Err(BoundsError::Lengths {
                names: self.names.len(),
                lo: self.lo.len(),
                hi: self.hi.len(),
            });
        }
        for ((name, &lo), &hi) in self.names.iter().zip(&self.lo).zip(&self.hi) {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(BoundsError::Empty {
                    name: name.clone(),
                    lo,
                    hi,
                });
            }
        }
        Ok(())
    }

    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.lo.len()
    }

    /// The point at unit-cube coordinates `t` (`0` is `lo`, `1` is `hi`), clamped into the box.
    pub fn from_unit(&self, t: &[f64]) -> Vec<f64> {
        t.iter()
            .zip(self.lo.iter().zip(&self.hi))
            .map(|(&ti, (&lo, &hi))| lo + ti.clamp(0.0, 1.0) * (hi - lo))
            .collect()
    }

    /// Clamp `x` into the box, in place.
    pub fn clamp(&self, x: &mut [f64]) {
        for ((xi, &lo), &hi) in x.iter_mut().zip(&self.lo).zip(&self.hi) {
            *xi = xi.clamp(lo, hi);
        }
    }
}

/// A unit-cube coordinate folded back into `0..=1` by reflection at the faces (`−0.2 → 0.2`,
/// `1.3 → 0.7`, `2.4 → 0.4`): keeps a search inside the box without piling points on its faces.
pub fn reflect_into_unit(t: f64) -> f64 {
    if !t.is_finite() {
        return 0.5;
    }
    let r = t.rem_euclid(2.0);
    if r > 1.0 {
        2.0 - r
    } else {
        r
    }
}

/// The best point an optimiser found, how it got there, and whether it met its stopping rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// Best parameters, in the order of [`Bounds::names`].
    pub x: Vec<f64>,
    /// Cost at `x`.
    pub cost: f64,
    /// Cost evaluations spent.
    pub evaluations: usize,
    /// `(evaluations so far, best cost so far)` after each iteration, for cost-vs-evaluations plots.
    pub trace: Vec<(usize, f64)>,
    /// True when the stopping rule (tolerance) was met; false when the budget ran out first.
    pub converged: bool,
}

impl Optimum {
    /// One line for the user: the best cost, the evaluations spent, and whether the optimiser met
    /// its stopping rule or ran out of budget first.
    pub fn summary(&self) -> String {
        if self.converged {
            format!(
                "converged: best cost {:.6e} after {} evaluations",
                self.cost, self.evaluations
            )
        } else {
            format!(
                "did not converge within {} evaluations; best cost {:.6e}",
                self.evaluations, self.cost
            )
        }
    }
}

/// Why an optimiser could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimiseError {
    /// The search space is not a valid box.
    #[error(transparent)]
    Bounds(#[from] BoundsError),
    /// A setting outside its range.
    #[error("setting `{name}` = {value}: {need}")]
    Setting {
        /// The setting's name.
        name: &'static str,
        /// Its value, as given.
        value: String,
        /// What it must be.
        need: std::borrow::Cow<'static, str>,
    },
    /// The starting point has a different dimension than the bounds.
    #[error("start point has {found} parameters, the bounds {expected}")]
    StartDimension {
        /// Parameters in the start point.
        found: usize,
        /// Parameters in the bounds.
        expected: usize,
    },
}

/// Check a setting, naming it in the error.
pub fn check_setting<T: std::fmt::Display>(
    name: &'static str,
    value: T,
    ok: bool,
    need: impl Into<std::borrow::Cow<'static, str>>,
) -> Result<(), OptimiseError> {
    if ok {
        Ok(())
    } else {
        Err(OptimiseError::Setting {
            name,
            value: value.to_string(),
            need: need.into(),
        })
    }
}

/// Check a size or budget setting: `value` in `lo..=hi` (memory or time grows with it), else
/// an error naming it with its range.
pub fn check_range<T: PartialOrd + std::fmt::Display>(
    name: &'static str,
    value: T,
    lo: T,
    hi: T,
) -> Result<(), OptimiseError> {
    let ok = lo <= value && value <= hi;
    let need = format!("{lo}..={hi}");
    check_setting(name, value, ok, need)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_and_mismatched_bounds_name_the_parameter() {
        let e = Bounds::new([("alpha", 1.0, 1.0)]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "bounds of `alpha`: lo = 1, hi = 1; need finite lo < hi"
        );
        assert!(Bounds::new([("k", 0.0, f64::INFINITY)]).is_err());
        let b = Bounds {
            names: vec!["a".into()],
            lo: vec![0.0, 1.0],
            hi: vec![1.0],
        };
        assert!(matches!(b.validate(), Err(BoundsError::Lengths { .. })));
    }

    #[test]
    fn reflection_folds_into_the_unit_interval() {
        for (t, want) in [
            (0.3, 0.3),
            (-0.2, 0.2),
            (1.3, 0.7),
            (2.4, 0.4),
            (-1.5, 0.5),
            (1.0, 1.0),
        ] {
            assert!((reflect_into_unit(t) - want).abs() < 1e-12, "{t}");
        }
        assert_eq!(reflect_into_unit(f64::NAN), 0.5);
    }

    #[test]
    fn clamp_keeps_points_inside() {
        let b = Bounds::new([("a", -1.0, 1.0), ("b", 0.0, 2.0)]).unwrap();
        let mut x = [5.0, -3.0];
        b.clamp(&mut x);
        assert_eq!(x, [1.0, 0.0]);
        assert_eq!(b.dim(), 2);
    }
}
