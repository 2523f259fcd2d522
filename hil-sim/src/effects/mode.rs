//! A lightly damped second-order mode driven by a quasi-static target: the mechanics of the
//! piezo plants and the `resonance` effect.

use crate::plant::integrate::rk4_step;

/// `x'' = ω²·(q − x − c·x³/s²) − 2ζω·x'`: unit static gain, optional cubic stiffening of
/// relative size `c` at the displacement `s` (0 for a linear spring).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    omega2: f64,
    two_zeta_omega: f64,
    /// `c/s²`, in 1/(unit²).
    cubic: f64,
    /// Displacement now.
    pub x: f64,
    /// Velocity now, per s.
    pub v: f64,
}

impl Mode {
    /// A mode at `frequency_hz` with damping ratio `zeta`, at rest at 0.
    pub fn new(frequency_hz: f64, zeta: f64) -> Self {
        let omega = 2.0 * core::f64::consts::PI * frequency_hz;
        Self::from_omega(omega * omega, 2.0 * zeta * omega)
    }

    /// A mode from `ω²` (1/s²) and `2ζω` (1/s), at rest at 0.
    pub fn from_omega(omega2: f64, two_zeta_omega: f64) -> Self {
        Self {
            omega2,
            two_zeta_omega,
            cubic: 0.0,
            x: 0.0,
            v: 0.0,
        }
    }

    /// Stiffen the spring by the fraction `coefficient` at the displacement `scale` (≠ 0).
    pub fn with_cubic_stiffness(mut self, coefficient: f64, scale: f64) -> Self {
        self.cubic = coefficient / (scale * scale);
        self
    }

    /// Hold the target `q` for `dt_s`, in `substeps` fixed RK4 steps.
    pub fn advance(&mut self, q: f64, dt_s: f64, substeps: u32) {
        let h = dt_s / substeps as f64;
        let (w2, tzw, c) = (self.omega2, self.two_zeta_omega, self.cubic);
        let mut s = [self.x, self.v];
        for _ in 0..substeps {
            rk4_step(&mut s, h, |&[x, v]| {
                [v, w2 * (q - x - c * x * x * x) - tzw * v]
            });
        }
        [self.x, self.v] = s;
    }
}
