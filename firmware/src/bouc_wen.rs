//! Fixed-point Bouc–Wen inverse feedforward (rate-independent, n = 1), seeds 1 and 5.
//!
//! Model, in volts (see [`BoucWenParams`]): displacement `x = g·(u − h)` with
//! `dh = α·du − |du|·(β·h + γ·sgn(du)·|h|)`. The inverse gives the drive for a desired `x_d`
//! from the modelled state: `u = x_d/g + h`; after the output is applied, [`BoucWenInverse::observe`]
//! advances `h` with the voltage increment actually applied (explicit Euler in the voltage domain,
//! sub-stepped so that no sub-step exceeds [`MAX_SUBSTEP_V`]: exact for `du = 0`, stable and
//! within the bound `α/(β − |γ|)` for any jump). Requires β > |γ| (validated at configuration).
//!
//! Fixed point (all formats compile-time constants, so each product is one multiply and a
//! constant shift on the Cortex-M4):
//! - `u`, `du` in Q15.16 volts; an Euler sub-step's `du` is at most 0.5 V (17 bits).
//! - `h` in Q8.23 volts ([`H_FRAC`]): range ±256 V, resolution 1.2·10⁻⁷ V. Configuration refuses
//!   a parameter set whose bound `α/(β − |γ|)` reaches 255 V.
//! - The restoring term is one product: `β·h + γ·sgn(du)·|h| = (β ± γ)·h`, with `+` when `du`
//!   and `h` have the same sign; `β ± γ` in Q0.32 per volt (so `β + |γ| < 0.5 /V`).
//! - `α` as a [`Gain`] from Q15.16 to Q8.23 (`α < 2`, resolution 10⁻⁹); `sensor_lsb/g` as a
//!   [`ShiftedGain`] from counts to Q15.16.
//!
//! The rounding of each sub-step is at most 1.5·2⁻²³ V and the model's own contraction (rate
//! β per volt of travel) keeps it from accumulating over a cycle.

use crate::fixed::{mantissa, saturate_bits, Gain, ShiftedGain, ONE_VOLT, VOLT_FRAC};
use plantlab_shared::params::limits::{
    MAX_BOUC_WEN_ALPHA, MAX_BOUC_WEN_H_V, MAX_BOUC_WEN_RESTORING_PER_V, MAX_BOUC_WEN_SPAN_V,
};
use plantlab_shared::params::BoucWenParams;

/// Largest voltage increment of one Euler sub-step, in V (β·0.5 V ≈ 0.005 for the seed set).
pub const MAX_SUBSTEP_V: f32 = 0.5;

/// Fractional bits of the hysteretic voltage `h` (Q8.23).
pub const H_FRAC: u32 = 23;

/// Sub-step size in Q15.16.
const SUBSTEP_Q16: i32 = ONE_VOLT / 2;

/// Most sub-steps in one call: a full-stroke jump of [`MAX_BOUC_WEN_SPAN_V`]. Drives with a
/// wider span are refused at configuration, so no sub-step exceeds 0.5 V (plus rounding: 17
/// bits).
pub const MAX_SUBSTEPS: i32 = 600;

// The limits shared's validation states are the ones these formats hold.
const _: () = {
    assert!(MAX_SUBSTEPS as f32 * MAX_SUBSTEP_V == MAX_BOUC_WEN_SPAN_V);
    assert!(MAX_BOUC_WEN_H_V < (1u32 << (31 - H_FRAC)) as f32);
    // β ± γ in Q0.32 per volt below 2^31.
    assert!(MAX_BOUC_WEN_RESTORING_PER_V <= 0.5);
};

/// Why a parameter set does not fit the fixed-point formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoucWenRangeError {
    /// `α ≥ 2`, or not finite.
    Alpha,
    /// `β + |γ| ≥ 0.5 /V`, `β ≤ |γ|`, or the bound `α/(β − |γ|)` reaches 255 V.
    Beta,
    /// `sensor_lsb/g` does not fit Q15.16 per count.
    Gain,
}

/// Immutable coefficients of the inverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoucWenInverseConfig {
    /// Sensor counts → Q15.16 volts: `sensor_lsb / g`.
    counts_to_q16: ShiftedGain,
    /// α, from a Q15.16 increment to a Q8.23 one.
    alpha: Gain<23, 17>,
    /// `β + γ` in Q0.32 per volt: restoring coefficient when `du` and `h` have the same sign.
    c_same: i32,
    /// `β − γ` in Q0.32 per volt: when they have opposite signs.
    c_opposite: i32,
    /// `|h|` bound in Q8.23: the model's own bound `α/(β − |γ|)`.
    h_limit: i32,
}

impl BoucWenInverseConfig {
    /// Coefficients for `params`, stage gain `g` (m/V) and sensor resolution (m per count), or
    /// which parameter does not fit the fixed-point formats.
    pub fn new(
        params: &BoucWenParams,
        gain_m_per_v: f32,
        sensor_lsb_m: f32,
    ) -> Result<Self, BoucWenRangeError> {
        let per_volt_q32 = mantissa::<32>;
        let (beta, gamma) = (params.beta_per_v as f64, params.gamma_per_v as f64);
        let bound_v = params.h_bound_v();
        let fits_bound = beta > gamma.abs() && bound_v.is_finite() && bound_v < MAX_BOUC_WEN_H_V;
        let (Some(c_same), Some(c_opposite), true) = (
            per_volt_q32(beta + gamma),
            per_volt_q32(beta - gamma),
            fits_bound && beta + gamma.abs() < MAX_BOUC_WEN_RESTORING_PER_V,
        ) else {
            return Err(BoucWenRangeError::Beta);
        };
        let alpha = Gain::new(params.alpha as f64 * (1 << (H_FRAC - VOLT_FRAC)) as f64)
            .filter(|_| params.alpha < MAX_BOUC_WEN_ALPHA)
            .ok_or(BoucWenRangeError::Alpha)?;
        let counts_to_q16 =
            ShiftedGain::new(sensor_lsb_m as f64 / gain_m_per_v as f64 * ONE_VOLT as f64)
                .ok_or(BoucWenRangeError::Gain)?;
        Ok(Self {
            counts_to_q16,
            alpha,
            c_same,
            c_opposite,
            h_limit: (bound_v as f64 * (1u32 << H_FRAC) as f64) as i32,
        })
    }
}

/// The inverse's state: the modelled hysteretic voltage and the last applied drive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoucWenInverse {
    /// Hysteretic voltage h, Q8.23.
    h: i32,
    /// Last applied drive, Q15.16.
    u_prev: i32,
}

impl BoucWenInverse {
    /// Feedforward drive for the desired displacement `x_d` (sensor counts), Q15.16 volts.
    #[inline]
    pub fn feedforward(&self, cfg: &BoucWenInverseConfig, x_d: i32) -> i32 {
        cfg.counts_to_q16.mul(x_d).saturating_add(self.h_q16())
    }

    /// Advance the model with the drive `u` (Q15.16) that was applied this step.
    #[inline]
    pub fn observe(&mut self, cfg: &BoucWenInverseConfig, u: i32) {
        let du = u.saturating_sub(self.u_prev);
        self.u_prev = u;
        if du == 0 {
            return;
        }
        let magnitude = du.unsigned_abs();
        if magnitude <= SUBSTEP_Q16 as u32 {
            self.h = euler(cfg, self.h, du);
            return;
        }
        let n = ((magnitude / SUBSTEP_Q16 as u32) as i32 + 1).min(MAX_SUBSTEPS);
        let part = du / n;
        let last = du - part * (n - 1);
        for _ in 1..n {
            self.h = euler(cfg, self.h, part);
        }
        self.h = euler(cfg, self.h, last);
    }

    /// Hysteretic voltage h, rounded to Q15.16.
    #[inline]
    pub fn h_q16(&self) -> i32 {
        (self.h + (1 << (H_FRAC - VOLT_FRAC - 1))) >> (H_FRAC - VOLT_FRAC)
    }
}

/// One explicit Euler step of `dh = α·du − |du|·(β ± γ)·h` for a sub-step `du` (Q15.16, at most
/// 17 bits); `h` in Q8.23, kept within its bound.
#[inline(always)]
fn euler(cfg: &BoucWenInverseConfig, h: i32, du: i32) -> i32 {
    let du = saturate_bits::<17>(du);
    let c = if (du ^ h) >= 0 {
        cfg.c_same
    } else {
        cfg.c_opposite
    };
    // Q8.23 × Q0.32 → Q8.23: |restoring| < 2^30 for any h.
    let restoring = ((h as i64 * c as i64 + (1 << 31)) >> 32) as i32;
    // |du| < 2^16 and |restoring| < 2^30: the Q8.23 product stays below 2^30.
    let loss = ((du.unsigned_abs() as i64 * restoring as i64 + (1 << 15)) >> 16) as i32;
    // |α·du| < 2^24 (α < 2): the difference fits.
    // max/min rather than clamp: no ordering check at run time (h_limit ≥ 0 by construction).
    h.saturating_add(cfg.alpha.mul(du) - loss)
        .max(-cfg.h_limit)
        .min(cfg.h_limit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixed::{q16_to_volts, volts_to_q16};

    /// The same scheme in f64: isolates the fixed-point error.
    struct Reference {
        h: f64,
        u_prev: f64,
    }

    impl Reference {
        fn feedforward(&self, x_d_m: f64, gain: f64) -> f64 {
            x_d_m / gain + self.h
        }
        fn observe(&mut self, p: &BoucWenParams, u: f64) {
            let du = u - self.u_prev;
            self.u_prev = u;
            let n = ((du.abs() / MAX_SUBSTEP_V as f64) as i32 + 1).min(MAX_SUBSTEPS);
            for _ in 0..n {
                let d = du / n as f64;
                let (a, b, g) = (p.alpha as f64, p.beta_per_v as f64, p.gamma_per_v as f64);
                self.h += a * d - d.abs() * (b * self.h + g * d.signum() * self.h.abs());
            }
        }
    }

    /// Over the stage's whole stroke (0–150 V): random-amplitude cycles, slow and fast,
    /// including full-stroke jumps. Bound: |Δu| ≤ 1 mV and |Δh| ≤ 1 mV, i.e. under half a
    /// 16-bit DAC count over 150 V (2.3 mV) and under 1 nm of stage displacement.
    #[test]
    fn fixed_point_inverse_tracks_f64_reference_over_full_stroke() {
        let p = BoucWenParams::SEED1;
        let gain = 9.072e-7_f64;
        let lsb = 1e-9_f64;
        let cfg = BoucWenInverseConfig::new(&p, gain as f32, lsb as f32).unwrap();
        let mut fx = BoucWenInverse::default();
        let mut rf = Reference {
            h: 0.0,
            u_prev: 0.0,
        };
        let mut worst_u = 0.0f64;
        let mut worst_h = 0.0f64;
        let mut seed = 0x1234_5678u32;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f64 / u32::MAX as f64
        };
        let stroke_counts = gain * 140.0 / lsb;
        let mut t = 0.0;
        for cycle in 0..60 {
            let amp = rnd() * stroke_counts / 2.0;
            let freq = [1.0, 10.0, 40.0, 200.0][cycle % 4];
            let steps = (1.0 / freq / 1e-4) as usize;
            for _ in 0..steps {
                t += 1e-4;
                let x = amp - amp * (2.0 * core::f64::consts::PI * freq * t).cos();
                let x_counts = x.round() as i32;
                let u_fx = fx.feedforward(&cfg, x_counts).clamp(0, volts_to_q16(150.0));
                let u_rf = rf
                    .feedforward(x_counts as f64 * lsb, gain)
                    .clamp(0.0, 150.0);
                worst_u = worst_u.max((q16_to_volts(u_fx) - u_rf).abs());
                fx.observe(&cfg, u_fx);
                rf.observe(&p, u_rf);
                worst_h = worst_h.max((q16_to_volts(fx.h_q16()) - rf.h).abs());
            }
            // A full-stroke jump and back.
            for target in [stroke_counts as i32, 0] {
                let u_fx = fx.feedforward(&cfg, target).clamp(0, volts_to_q16(150.0));
                let u_rf = rf.feedforward(target as f64 * lsb, gain).clamp(0.0, 150.0);
                worst_u = worst_u.max((q16_to_volts(u_fx) - u_rf).abs());
                fx.observe(&cfg, u_fx);
                rf.observe(&p, u_rf);
            }
        }
        std::eprintln!(
            "fixed vs f64 Bouc–Wen inverse: worst |Δu| = {worst_u:.3e} V, |Δh| = {worst_h:.3e} V"
        );
        assert!(worst_u <= 1e-3, "worst |Δu| = {worst_u} V");
        assert!(worst_h <= 1e-3, "worst |Δh| = {worst_h} V");
        assert!(rf.h.abs() <= p.h_bound_v() as f64);
    }

    #[test]
    fn hysteresis_stays_bounded_under_extreme_jumps() {
        let p = BoucWenParams::SEED1;
        let cfg = BoucWenInverseConfig::new(&p, 9.072e-7, 1e-9).unwrap();
        let mut bw = BoucWenInverse::default();
        let bound = volts_to_q16(p.h_bound_v() * 1.01);
        for u in [i32::MAX, i32::MIN, 0, i32::MAX, 5, -5, i32::MIN] {
            bw.observe(&cfg, u);
            assert!(bw.h_q16().abs() <= bound, "{}", bw.h_q16());
        }
        // Saturates instead of wrapping: beyond its input limit a desired position acts as the
        // largest.
        let largest = bw.feedforward(&cfg, cfg.counts_to_q16.input_limit());
        assert!(largest > 0);
        assert_eq!(bw.feedforward(&cfg, i32::MAX), largest);
        assert!(bw.feedforward(&cfg, i32::MIN) < 0);
    }
}
