//! Adaptive RBF-network friction compensator (seed 2), in `f32`, one network a joint.
//!
//! `f = Σ_j W_j·φ_j(ω)`, `φ_j = exp(−(ω − μ_j)²/σ²)`, centres `μ_j` spread evenly over
//! `±ω_max`; after each output the weights move by `ΔW_j = Γ·dt·(φ_j·s − κ·W_j)`, where `s` is the
//! joint's tracking signal (positive when the joint lags), and stay within `±W_max`: bounded
//! weights whatever the signal (projection), and a leak κ that forgets what is no longer excited.

use crate::fastmath::exp;
use crate::loop_io::clamp_nan_low;
use plantlab_shared::params::{RbfParams, MAX_RBF_CENTRES};

/// Immutable coefficients of a network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RbfConfig {
    centres: [f32; MAX_RBF_CENTRES],
    len: usize,
    /// `1/σ²`.
    inv_width2: f32,
    gain_dt: f32,
    leakage: f32,
    limit: f32,
}

impl RbfConfig {
    /// From validated parameters and the period `dt_s`.
    pub fn new(p: &RbfParams, dt_s: f32) -> Self {
        let len = (p.centres as usize).clamp(2, MAX_RBF_CENTRES);
        let mut centres = [0.0; MAX_RBF_CENTRES];
        let spacing = 2.0 * p.omega_max_rad_s / (len - 1) as f32;
        for (j, c) in centres.iter_mut().take(len).enumerate() {
            *c = -p.omega_max_rad_s + spacing * j as f32;
        }
        Self {
            centres,
            len,
            inv_width2: 1.0 / (p.width_rad_s * p.width_rad_s),
            gain_dt: p.gain * dt_s,
            leakage: p.leakage,
            limit: p.weight_limit_nm,
        }
    }
}

/// Weights of one joint's network, in N·m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rbf {
    weights: [f32; MAX_RBF_CENTRES],
}

impl Default for Rbf {
    fn default() -> Self {
        Self {
            weights: [0.0; MAX_RBF_CENTRES],
        }
    }
}

impl Rbf {
    /// The compensation torque at joint rate `omega` (rad/s), N·m; then adapt to the tracking
    /// signal `s`.
    #[inline]
    pub fn torque(&mut self, cfg: &RbfConfig, omega: f32, s: f32) -> f32 {
        let mut f = 0.0;
        let centres = cfg.centres.get(..cfg.len).unwrap_or(&[]);
        for (w, &mu) in self.weights.iter_mut().zip(centres) {
            let d = omega - mu;
            let phi = exp(-d * d * cfg.inv_width2);
            f += *w * phi;
            let updated = *w + cfg.gain_dt * (phi * s - cfg.leakage * *w);
            // NaN (from a non-finite signal) keeps the old weight: the bound holds.
            *w = if updated.is_finite() {
                clamp_nan_low(updated, -cfg.limit, cfg.limit).0
            } else {
                *w
            };
        }
        f
    }

    /// The weights, N·m.
    pub fn weights(&self) -> &[f32; MAX_RBF_CENTRES] {
        &self.weights
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn params() -> RbfParams {
        RbfParams {
            centres: 25,
            omega_max_rad_s: 3.0,
            width_rad_s: 0.25,
            gain: 50.0,
            leakage: 0.01,
            weight_limit_nm: 0.5,
            lambda_per_s: 20.0,
        }
    }

    /// Driven by the error of its own estimate of a Coulomb-plus-viscous friction (one step
    /// late, as in the loop), the network learns the curve within 0.02 N·m over ±2.3 rad/s
    /// (outside the Coulomb step, narrower than the Gaussians). Without leakage: with Gaussians
    /// as wide as their spacing the basis is ill-conditioned, and a leak biases the directions
    /// the gradient learns slowly.
    #[test]
    fn learns_a_friction_curve() {
        let mut p = params();
        p.weight_limit_nm = 1.0;
        p.leakage = 0.0;
        let cfg = RbfConfig::new(&p, 1e-3);
        let mut rbf = Rbf::default();
        let friction = |w: f32| 0.073 * w.signum() + 0.22 * w;
        let mut signal = 0.0;
        for k in 0..400_000 {
            let omega = 3.2 * (k as f32 * 1e-3 * 1.3).sin();
            let estimate = rbf.torque(&cfg, omega, signal);
            signal = friction(omega) - estimate;
        }
        for k in -23..=23 {
            let w = k as f32 * 0.1;
            if w.abs() < 0.3 {
                continue;
            }
            let mut probe = rbf;
            let got = probe.torque(&cfg, w, 0.0);
            let want = friction(w);
            assert!((got - want).abs() < 0.02, "ω {w}: {got} vs {want}");
        }
    }

    proptest! {
        #[test]
        fn weights_stay_bounded(inputs in prop::collection::vec(
            (prop_oneof![any::<f32>(), -10.0f32..10.0], prop_oneof![any::<f32>(), -1e6f32..1e6]),
            1..200)) {
            let p = params();
            let cfg = RbfConfig::new(&p, 1e-3);
            let mut rbf = Rbf::default();
            for (omega, s) in inputs {
                let f = rbf.torque(&cfg, omega, s);
                prop_assert!(rbf.weights().iter().all(|w| w.abs() <= p.weight_limit_nm));
                if omega.is_finite() {
                    prop_assert!(f.abs() <= 25.0 * p.weight_limit_nm, "{f}");
                }
            }
        }
    }
}
