//! Fit metrics (seed 5: RE %, RMSE, MAE) and the checks every fit makes on its data first.

/// Data a fit cannot use, with the place (file and column, or field) it came from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DataError {
    /// Fewer samples than the method needs.
    #[error("{place}: {found} samples, need at least {need}")]
    TooFewSamples {
        /// File and column, or field.
        place: String,
        /// Samples given.
        found: usize,
        /// Samples needed.
        need: usize,
    },
    /// An input that never changes: nothing excites the system.
    #[error("{place}: constant at {value}, no excitation")]
    Constant {
        /// File and column, or field.
        place: String,
        /// The constant value.
        value: f64,
    },
    /// Two signals that must pair sample by sample have different lengths.
    #[error("{place}: {left} and {right} samples do not pair up")]
    Lengths {
        /// What is paired with what.
        place: String,
        /// Length of the first.
        left: usize,
        /// Length of the second.
        right: usize,
    },
    /// A NaN or infinite value.
    #[error("{place}: sample {index} is {value}, not a finite number")]
    NotFinite {
        /// File and column, or field.
        place: String,
        /// 0-based sample index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A setting out of its range.
    #[error("`{field}`: {reason}")]
    Setting {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// Check that `x` (named `place` in errors) is all finite and has at least `need` samples.
pub fn check_signal(place: &str, x: &[f64], need: usize) -> Result<(), DataError> {
    if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(DataError::NotFinite {
            place: place.to_owned(),
            index,
            value,
        });
    }
    if x.len() < need {
        return Err(DataError::TooFewSamples {
            place: place.to_owned(),
            found: x.len(),
            need,
        });
    }
    Ok(())
}

/// [`check_signal`], and that `x` varies: the input of an experiment.
pub fn check_excitation(place: &str, x: &[f64], need: usize) -> Result<(), DataError> {
    check_signal(place, x, need)?;
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1e-300) {
        return Err(DataError::Constant {
            place: place.to_owned(),
            value: lo,
        });
    }
    Ok(())
}

/// Check that two paired signals have the same length.
pub fn check_lengths(place: &str, left: usize, right: usize) -> Result<(), DataError> {
    if left == right {
        Ok(())
    } else {
        Err(DataError::Lengths {
            place: place.to_owned(),
            left,
            right,
        })
    }
}

/// How well a model output matches a measured one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FitMetrics {
    /// Relative error `100·‖y − ŷ‖₂/‖y‖₂`, %.
    pub re_pct: f64,
    /// Root-mean-square error, in the output's unit.
    pub rmse: f64,
    /// Maximum absolute error, in the output's unit (the seed's "MAE").
    pub mae: f64,
    /// Samples compared.
    pub samples: usize,
}

impl FitMetrics {
    /// Compare `model` with `measured` over their common length.
    pub fn new(measured: &[f64], model: &[f64]) -> FitMetrics {
        let n = measured.len().min(model.len());
        let (mut se, mut sy, mut max) = (0.0, 0.0, 0.0f64);
        for (y, m) in measured.iter().zip(model) {
            let e = y - m;
            se += e * e;
            sy += y * y;
            max = max.max(e.abs());
        }
        FitMetrics {
            re_pct: 100.0 * (se / sy.max(1e-300)).sqrt(),
            rmse: (se / n.max(1) as f64).sqrt(),
            mae: max,
            samples: n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_a_known_error() {
        let m = FitMetrics::new(&[3.0, 4.0], &[3.0, 2.0]);
        assert!((m.rmse - 2f64.sqrt()).abs() < 1e-12);
        assert!((m.re_pct - 40.0).abs() < 1e-12);
        assert_eq!(m.mae, 2.0);
        assert_eq!(m.samples, 2);
    }

    #[test]
    fn checks_name_the_place() {
        let e = check_excitation("u.csv:u", &[1.0; 20], 10).unwrap_err();
        assert_eq!(e.to_string(), "u.csv:u: constant at 1, no excitation");
        let e = check_signal("y", &[0.0, f64::NAN], 1).unwrap_err();
        assert_eq!(e.to_string(), "y: sample 1 is NaN, not a finite number");
        assert!(matches!(
            check_signal("y", &[0.0], 2),
            Err(DataError::TooFewSamples { .. })
        ));
        assert!(check_lengths("u/y", 3, 4).is_err());
    }
}
