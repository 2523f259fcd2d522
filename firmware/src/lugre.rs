//! LuGre model-based joint friction compensator (seed 2), in `f32`.
//!
//! `g(ω) = Fc + (Fs − Fc)·exp(−(ω/ωs)²)`, `ż = ω − σ0·|ω|·z/g(ω)`, `τ_f = σ0·z + σ1·ż + σ2·ω`.
//! The bristle state is advanced by implicit Euler, `z ← (z + ω·dt)/(1 + σ0·|ω|·dt/g)`: stable for
//! any step (the explicit form diverges once `σ0·|ω|·dt/g > 2`, at a few rad/s for the seed's set),
//! and `|z| ≤ Fs/σ0` is kept (the steady-state deflection is `g/σ0 ≤ Fs/σ0`).

use crate::fastmath::exp;
use crate::loop_io::clamp_nan_low;
use plantlab_shared::params::LuGreParams;

/// Immutable coefficients of the compensator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LuGreConfig {
    fc: f32,
    fs_minus_fc: f32,
    /// `1/ωs²`.
    inv_stribeck2: f32,
    sigma0: f32,
    sigma1: f32,
    sigma2: f32,
    dt: f32,
    /// `Fs/σ0`, in rad.
    z_limit: f32,
}

impl LuGreConfig {
    /// From a validated model and the period `dt_s`.
    pub fn new(p: &LuGreParams, dt_s: f32) -> Self {
        Self {
            fc: p.fc_nm,
            fs_minus_fc: p.fs_nm - p.fc_nm,
            inv_stribeck2: 1.0 / (p.stribeck_rad_s * p.stribeck_rad_s),
            sigma0: p.sigma0_nm_per_rad,
            sigma1: p.sigma1_nm_s_per_rad,
            sigma2: p.sigma2_nm_s_per_rad,
            dt: dt_s,
            z_limit: p.fs_nm / p.sigma0_nm_per_rad,
        }
    }
}

/// Bristle state of one joint.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LuGre {
    /// Mean bristle deflection z, in rad.
    z: f32,
}

impl LuGre {
    /// Advance with the joint rate `omega` (rad/s) and return the modelled friction torque, N·m.
    #[inline]
    pub fn torque(&mut self, cfg: &LuGreConfig, omega: f32) -> f32 {
        let g = cfg.fc + cfg.fs_minus_fc * exp(-omega * omega * cfg.inv_stribeck2);
        let rate = cfg.sigma0 * omega.abs() / g;
        let z = (self.z + omega * cfg.dt) / (1.0 + rate * cfg.dt);
        self.z = clamp_nan_low(z, -cfg.z_limit, cfg.z_limit).0;
        let z_dot = omega - rate * self.z;
        cfg.sigma0 * self.z + cfg.sigma1 * z_dot + cfg.sigma2 * omega
    }

    /// Bristle deflection z, in rad.
    pub fn z(&self) -> f32 {
        self.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At constant speed the model settles on the Stribeck curve
    /// `τ_ss = g(ω)·sign(ω) + σ2·ω` (seed 2), computed here in f64.
    #[test]
    fn settles_on_the_stribeck_curve() {
        let p = LuGreParams::SEED2_CFA;
        // 10 ms steps (the implicit update is exact in steady state) for 200 s: the slowest
        // bristle time constant g/(σ0·|ω|) here is 12.6 s.
        let cfg = LuGreConfig::new(&p, 1e-2);
        for omega in [-2.0f64, -0.01, -0.004, 0.002, 0.005, 0.05, 1.0, 3.0] {
            let mut lugre = LuGre::default();
            let mut tau = 0.0;
            for _ in 0..20_000 {
                tau = lugre.torque(&cfg, omega as f32) as f64;
            }
            let (fc, fs, ws) = (p.fc_nm as f64, p.fs_nm as f64, p.stribeck_rad_s as f64);
            let g = fc + (fs - fc) * (-(omega / ws).powi(2)).exp();
            let want = g * omega.signum() + p.sigma2_nm_s_per_rad as f64 * omega;
            assert!((tau - want).abs() < 1e-4, "ω {omega}: {tau} vs {want}");
        }
    }

    /// Pre-sliding: a small back-and-forth motion deflects the bristles without sliding, a
    /// spring of stiffness σ0 (|z| stays below Fs/σ0).
    #[test]
    fn presliding_is_a_stiff_spring_and_z_stays_bounded() {
        let p = LuGreParams::SEED2_CFA;
        let cfg = LuGreConfig::new(&p, 1e-3);
        let mut lugre = LuGre::default();
        for k in 0..2000 {
            let omega = 1e-3 * (k as f32 * 0.01).cos();
            lugre.torque(&cfg, omega);
            assert!(lugre.z().abs() <= p.fs_nm / p.sigma0_nm_per_rad);
        }
        for omega in [1e6f32, -1e6, 0.0, 1e-30] {
            let tau = lugre.torque(&cfg, omega);
            assert!(tau.is_finite() && lugre.z().abs() <= p.fs_nm / p.sigma0_nm_per_rad);
        }
    }
}
