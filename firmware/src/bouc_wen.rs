//! Fixed-point Bouc–Wen inverse feedforward (rate-independent, n = 1), seeds 1 and 5.
//!
//! Model, in volts (see [`BoucWenParams`]): displacement `x = g·(u − h)` with
//! `dh = α·du − |du|·(β·h + γ·sgn(du)·|h|)`. The inverse gives the drive for a desired `x_d`
//! from the modelled state: `u = x_d/g + h`; after the output is applied, [`BoucWenInverse::observe`]
//! advances `h` with the voltage increment actually applied (explicit Euler in the voltage domain,
//! sub-stepped so that no sub-step exceeds [`MAX_SUBSTEP_V`]: exact for `du = 0`, stable and
//! within the bound `α/(β − |γ|)` for any jump). Requires β > |γ| (validated at configuration).
//!
//! Fixed point: `u` in Q15.16 volts; `h` in Q31.32 volts (an `i64`), so that the rounding of
//! many small increments does not accumulate; `α, β, γ` and `sensor_lsb/g` as [`Scale`]s. The
//! restoring term `β·h + γ·|h|` is formed from `h` rounded to Q15.16 and multiplied by `|du|`
//! straight into Q31.32: its rounding error is proportional to `|du|` and the model's own
//! contraction (rate β per volt) bounds the accumulated error (about 2⁻¹⁶/β ≈ 0.15 mV).

use crate::fixed::{saturate_i32, Scale, ONE_VOLT, VOLT_FRAC};
use plantlab_shared::params::BoucWenParams;

/// Largest voltage increment of one Euler sub-step, in V (β·0.5 V ≈ 0.05 for the seed set).
pub const MAX_SUBSTEP_V: f32 = 0.5;

/// Sub-step size in Q15.16.
const SUBSTEP_Q16: i32 = ONE_VOLT / 2;

/// Most sub-steps in one call: a full-stroke jump of ±300 V; larger jumps take bigger sub-steps.
const MAX_SUBSTEPS: i32 = 600;

/// Immutable coefficients of the inverse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoucWenInverseConfig {
    counts_to_q16: Scale,
    /// α scaled so that a Q15.16 increment gives a Q31.32 one.
    alpha_q32: Scale,
    beta: Scale,
    gamma: Scale,
    /// |h| ≤ α/(β − |γ|): the model's own bound, enforced so that jumps beyond
    /// `MAX_SUBSTEPS` sub-steps (> 300 V, outside any stage's stroke) stay bounded too.
    h_limit: i64,
}

impl BoucWenInverseConfig {
    /// Coefficients from the model and the sensor scale: `gain_m_per_v` the stage's static gain,
    /// `sensor_lsb_m` one sensor count. `None` when a coefficient is out of the fixed-point range.
    pub fn new(params: &BoucWenParams, gain_m_per_v: f32, sensor_lsb_m: f32) -> Option<Self> {
        let counts_to_volts = sensor_lsb_m as f64 / gain_m_per_v as f64;
        Some(Self {
            counts_to_q16: Scale::new(counts_to_volts * ONE_VOLT as f64)?,
            alpha_q32: Scale::new(params.alpha as f64 * ONE_VOLT as f64)?,
            beta: Scale::new(params.beta_per_v as f64)?,
            gamma: Scale::new(params.gamma_per_v as f64)?,
            h_limit: (crate::fixed::volts_to_q16(params.h_bound_v()) as i64) << VOLT_FRAC,
        })
    }
}

/// Hysteresis state of the inverse.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BoucWenInverse {
    /// Hysteretic voltage h, Q31.32.
    h: i64,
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
        let du = saturate_i32(u as i64 - self.u_prev as i64);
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
        saturate_i32((self.h + (1 << (VOLT_FRAC - 1))) >> VOLT_FRAC)
    }
}

/// One explicit Euler step of `dh = α·du − |du|·(β·h + γ·sgn(du)·|h|)`.
#[inline(always)]
fn euler(cfg: &BoucWenInverseConfig, h: i64, du: i32) -> i64 {
    let h = h.clamp(-cfg.h_limit, cfg.h_limit);
    // |h| ≤ h_limit < 2^47 (Q31.32 of < 2^15 V): the rounded Q15.16 value fits i32.
    let h16 = ((h + (1 << (VOLT_FRAC - 1))) >> VOLT_FRAC) as i32;
    let gamma_term = cfg.gamma.mul(h16.saturating_abs());
    let restoring = if du > 0 {
        cfg.beta.mul(h16).saturating_add(gamma_term)
    } else {
        cfg.beta.mul(h16).saturating_sub(gamma_term)
    };
    // Q15.16 × Q15.16 = Q31.32: no shift, no rounding.
    let dh = cfg
        .alpha_q32
        .mul_wide(du)
        .saturating_sub(du.unsigned_abs() as i64 * restoring as i64);
    h.saturating_add(dh).clamp(-cfg.h_limit, cfg.h_limit)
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
        // Saturates instead of wrapping.
        assert!(bw.feedforward(&cfg, i32::MAX) >= i32::MAX - bound);
        assert!(bw.feedforward(&cfg, i32::MIN) <= i32::MIN + bound);
    }
}
