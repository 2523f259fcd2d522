//! Continuous-time transfer functions in the TOML form of the design's data files
//! (`kind = "transfer_function"`, `num`/`den` in descending powers of s): frequency response and
//! zero-order-hold simulation.

use super::metrics::DataError;
use nalgebra::DMatrix;
use rustfft::num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// `G(s) = num(s)/den(s)`, coefficients in descending powers of s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename = "transfer_function")]
pub struct TransferFunction {
    /// Numerator coefficients, descending powers of s.
    pub num: Vec<f64>,
    /// Denominator coefficients, descending powers of s.
    pub den: Vec<f64>,
}

impl TransferFunction {
    /// `K·ωn²/(s² + 2ζωn·s + ωn²)`, with `ωn` in rad/s.
    pub fn second_order(gain: f64, wn_rad_s: f64, zeta: f64) -> TransferFunction {
        TransferFunction {
            num: vec![gain * wn_rad_s * wn_rad_s],
            den: vec![1.0, 2.0 * zeta * wn_rad_s, wn_rad_s * wn_rad_s],
        }
    }

    /// `G(jω)` at `omega_rad_s`.
    pub fn response(&self, omega_rad_s: f64) -> Complex64 {
        let s = Complex64::new(0.0, omega_rad_s);
        let horner = |c: &[f64]| {
            c.iter()
                .fold(Complex64::new(0.0, 0.0), |acc, &v| acc * s + v)
        };
        horner(&self.num) / horner(&self.den)
    }

    /// Natural frequency `ωn = √(den[2]/den[0])`, rad/s, of a 2nd-order denominator.
    pub fn natural_frequency_rad_s(&self) -> Option<f64> {
        (self.den.len() == 3).then(|| (self.den[2] / self.den[0]).sqrt())
    }

    /// Damping ratio `ζ = den[1]/(2·ωn·den[0])` of a 2nd-order denominator.
    pub fn damping_ratio(&self) -> Option<f64> {
        self.natural_frequency_rad_s()
            .map(|wn| self.den[1] / (2.0 * wn * self.den[0]))
    }

    /// Check that the coefficients are finite, `den[0] ≠ 0`, and the model is strictly proper.
    pub fn validate(&self) -> Result<(), DataError> {
        let bad = |reason: String| DataError::Setting {
            field: "den",
            reason,
        };
        if self.num.iter().chain(&self.den).any(|v| !v.is_finite()) {
            return Err(bad("a coefficient is not finite".into()));
        }
        if self.den.first().is_none_or(|&d| d == 0.0) {
            return Err(bad("leading coefficient is zero or missing".into()));
        }
        if self.num.is_empty() || self.num.len() >= self.den.len() {
            return Err(bad(format!(
                "numerator of {} coefficients: need 1..{} for a strictly proper model",
                self.num.len(),
                self.den.len() - 1
            )));
        }
        Ok(())
    }

    /// Output for input `u` held constant over each period `dt_s` (exact zero-order-hold
    /// discretisation of the controllable canonical form), from rest.
    pub fn simulate(&self, u: &[f64], dt_s: f64) -> Result<Vec<f64>, DataError> {
        self.validate()?;
        let n = self.den.len() - 1;
        let lead = self.den[0];
        // Augmented exponential exp([[A, B], [0, 0]]·dt) gives Φ and Γ at once.
        let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
        for i in 0..n - 1 {
            m[(i, i + 1)] = 1.0;
        }
        for k in 0..n {
            m[(n - 1, k)] = -self.den[n - k] / lead;
        }
        m[(n - 1, n)] = 1.0;
        let e = (m * dt_s).exp();
        let c: Vec<f64> = (0..n)
            .map(|k| {
                let idx = self.num.len() as isize - 1 - k as isize;
                if idx >= 0 {
                    self.num[idx as usize] / lead
                } else {
                    0.0
                }
            })
            .collect();
        let mut x = vec![0.0; n];
        let mut next = vec![0.0; n];
        Ok(u.iter()
            .map(|&uk| {
                let y = c.iter().zip(&x).map(|(a, b)| a * b).sum();
                for (i, ni) in next.iter_mut().enumerate() {
                    *ni = (0..n).map(|j| e[(i, j)] * x[j]).sum::<f64>() + e[(i, n)] * uk;
                }
                std::mem::swap(&mut x, &mut next);
                y
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_form_of_the_design() {
        let g = TransferFunction {
            num: vec![50000.0],
            den: vec![1.0, 5.0, 25000.0],
        };
        let text = toml::to_string(&g).unwrap();
        assert!(text.contains("kind = \"transfer_function\""), "{text}");
        assert_eq!(toml::from_str::<TransferFunction>(&text).unwrap(), g);
    }

    #[test]
    fn step_settles_at_dc_gain_and_matches_second_order_form() {
        let g = TransferFunction::second_order(2.0, 50.0, 0.3);
        assert!((g.natural_frequency_rad_s().unwrap() - 50.0).abs() < 1e-12);
        assert!((g.damping_ratio().unwrap() - 0.3).abs() < 1e-12);
        let y = g.simulate(&[1.0; 2000], 1e-3).unwrap();
        assert!((y[1999] - 2.0).abs() < 1e-6);
        // Peak overshoot of a 2nd-order step: exp(−ζπ/√(1−ζ²)).
        let peak = y.iter().copied().fold(0.0, f64::max);
        let want = 2.0 * (1.0 + (-0.3 * std::f64::consts::PI / (1.0f64 - 0.09).sqrt()).exp());
        assert!((peak - want).abs() < 2e-3, "{peak} vs {want}");
        assert!((g.response(0.0).re - 2.0).abs() < 1e-12);
        assert!((g.response(50.0).arg() + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn improper_models_are_refused() {
        let g = TransferFunction {
            num: vec![1.0, 0.0, 0.0],
            den: vec![1.0, 1.0, 1.0],
        };
        assert!(g.simulate(&[1.0], 1e-3).is_err());
    }
}
