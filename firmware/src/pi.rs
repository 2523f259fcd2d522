//! PI law with conditional-integration anti-windup, in fixed point.
//!
//! `u = u_ff + kp·e + I`, clamped to `[u_min, u_max]`; `I ← I + ki·dt·e` unless the output is at
//! a limit and `e` would push it further (conditional integration), and `I` is kept within
//! `±(u_max − u_min)`. The integral is stored as volts (ki·e already applied), so a gain change
//! does not jump the output.

use crate::fixed::{saturate_i32, Scale, VOLT_FRAC};

/// Immutable coefficients of a PI axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiConfig {
    /// Error counts → Q15.16 volts.
    kp: Scale,
    /// Error counts → Q31.32 volts per step (`ki·dt·lsb`).
    ki_dt: Scale,
    /// Output limits, Q15.16 volts.
    u_min: i32,
    u_max: i32,
    /// Integrator bound, Q31.32 volts.
    i_limit: i64,
}

impl PiConfig {
    /// From SI gains: `kp_v_per_m`, `ki_v_per_m_s`, the period `dt_s`, one sensor count
    /// `sensor_lsb_m`, and the output limits (Q15.16). `None` when out of fixed-point range.
    pub fn new(
        kp_v_per_m: f32,
        ki_v_per_m_s: f32,
        dt_s: f32,
        sensor_lsb_m: f32,
        u_min: i32,
        u_max: i32,
    ) -> Option<Self> {
        let lsb = sensor_lsb_m as f64;
        let kp = Scale::new(kp_v_per_m as f64 * lsb * (1u64 << VOLT_FRAC) as f64)?;
        let ki_dt = Scale::new(ki_v_per_m_s as f64 * dt_s as f64 * lsb * (1u64 << 32) as f64)?;
        let span = u_max as i64 - u_min as i64;
        Some(Self {
            kp,
            ki_dt,
            u_min,
            u_max,
            i_limit: span << (32 - VOLT_FRAC),
        })
    }
}

/// Integrator state of a PI axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pi {
    /// Integral, Q31.32 volts.
    integral: i64,
}

/// Output of one PI step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PiOutput {
    /// Drive, Q15.16 volts, within the limits.
    pub u: i32,
    /// The unclamped drive was outside the limits.
    pub saturated: bool,
}

impl Pi {
    /// One step with error `e` (sensor counts) and feedforward `u_ff` (Q15.16 volts).
    #[inline]
    pub fn step(&mut self, cfg: &PiConfig, e: i32, u_ff: i32) -> PiOutput {
        let i_q16 = saturate_i32(self.integral >> (32 - VOLT_FRAC));
        let unclamped = u_ff.saturating_add(cfg.kp.mul(e)).saturating_add(i_q16);
        let u = unclamped.clamp(cfg.u_min, cfg.u_max);
        let increment = cfg.ki_dt.mul_wide(e);
        let winding_up =
            (unclamped >= cfg.u_max && increment > 0) || (unclamped <= cfg.u_min && increment < 0);
        if !winding_up {
            self.integral = self
                .integral
                .saturating_add(increment)
                .clamp(-cfg.i_limit, cfg.i_limit);
        }
        PiOutput {
            u,
            saturated: u != unclamped,
        }
    }

    /// Integral term, Q31.32 volts.
    pub fn integral(&self) -> i64 {
        self.integral
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixed::volts_to_q16;
    use proptest::prelude::*;

    fn cfg() -> PiConfig {
        PiConfig::new(1.1e5, 1.65e8, 1e-4, 1e-9, 0, volts_to_q16(150.0)).unwrap()
    }

    #[test]
    fn integrates_a_constant_error_at_ki() {
        let c = cfg();
        let mut pi = Pi::default();
        for _ in 0..100 {
            pi.step(&c, 1000, 0);
        }
        // 100 steps of ki·dt·e = 1.65e8·1e-4·1e-6 m = 1.65e-2 V each.
        let volts = pi.integral() as f64 / 2f64.powi(32);
        assert!((volts - 1.65).abs() < 1e-6, "{volts}");
    }

    #[test]
    fn anti_windup_stops_integration_at_the_limit() {
        let c = cfg();
        let mut pi = Pi::default();
        for _ in 0..100_000 {
            let out = pi.step(&c, 10_000_000, 0);
            assert!(out.u <= volts_to_q16(150.0));
        }
        let held = pi.integral();
        assert!(held <= (volts_to_q16(150.0) as i64) << 16);
        // The error reverses: the output leaves the limit at once, without unwinding a surplus.
        let out = pi.step(&c, -10, 0);
        assert!(out.u < volts_to_q16(150.0));
    }

    proptest! {
        #[test]
        fn output_always_within_limits(es in prop::collection::vec(any::<i32>(), 1..200),
                                       ff in any::<i32>()) {
            let c = cfg();
            let mut pi = Pi::default();
            for e in es {
                let out = pi.step(&c, e, ff);
                prop_assert!(out.u >= 0 && out.u <= volts_to_q16(150.0));
            }
        }
    }
}
