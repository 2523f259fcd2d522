//! PI law with conditional-integration anti-windup, in fixed point.
//!
//! `u = u_ff + kp·e + I`, clamped to `[u_min, u_max]`; `I ← I + ki·dt·e` unless the output is at
//! a limit and `e` would push it further (conditional integration), and `I` is kept within
//! `±(u_max − u_min)`. The integral is stored as volts (ki·e already applied), so a gain change
//! does not jump the output.
//!
//! Fixed point: the error in sensor counts; `kp` and `ki·dt` as [`ShiftedGain`]s (any value, full
//! precision; the error is clamped only where the product passes 8192 V); the integral
//! in Q9.22 volts ([`INTEGRAL_FRAC`]: ±512 V, resolution 2.4·10⁻⁷ V), so that increments of a
//! few 10⁻⁶ V per step still accumulate. The configuration's limits (gains per count, a span of
//! at most [`MAX_PI_SPAN_V`]) are `plantlab_shared::params::limits`, checked there first.

use crate::fixed::{ShiftedGain, ONE_VOLT, VOLT_FRAC};
use plantlab_shared::params::limits::MAX_PI_SPAN_V;

/// Fractional bits of the integral (Q9.22 volts in an `i32`).
pub const INTEGRAL_FRAC: u32 = 22;

/// Largest output span in Q15.16 whose integral bound fits Q9.22.
const MAX_SPAN_Q16: i64 = (i32::MAX >> (INTEGRAL_FRAC - VOLT_FRAC)) as i64;

// The span shared's validation accepts, rounded to Q15.16 limits (one step more at most), fits.
const _: () = assert!((MAX_PI_SPAN_V as i64 * ONE_VOLT as i64) < MAX_SPAN_Q16);

/// Which PI setting does not fit the fixed-point formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PiRangeError {
    /// `kp·sensor_lsb` is not finite or reaches 2¹⁴ V per count.
    Kp,
    /// `ki·dt·sensor_lsb` is not finite or reaches 256 V per count and step.
    Ki,
    /// The output span does not fit the integral's Q9.22 bound, or the limits are not ordered.
    Span,
}

/// Immutable PI coefficients, in sensor counts and Q15.16 volts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiConfig {
    /// Proportional gain: Q15.16 volts per count.
    kp: ShiftedGain,
    /// Integral increment per step: Q9.22 volts per count.
    ki_dt: ShiftedGain,
    /// Output limits, Q15.16.
    u_min: i32,
    u_max: i32,
    /// |integral| bound: the output span, Q9.22.
    i_limit: i32,
}

impl PiConfig {
    /// Coefficients from SI gains, the sample period and the sensor resolution, with output
    /// limits in Q15.16; or which setting does not fit the fixed-point formats.
    pub fn new(
        kp_v_per_m: f32,
        ki_v_per_m_s: f32,
        dt_s: f32,
        sensor_lsb_m: f32,
        u_min: i32,
        u_max: i32,
    ) -> Result<Self, PiRangeError> {
        let lsb = sensor_lsb_m as f64;
        let kp = ShiftedGain::new(kp_v_per_m as f64 * lsb * (1u64 << VOLT_FRAC) as f64)
            .ok_or(PiRangeError::Kp)?;
        let ki_dt = ShiftedGain::new(
            ki_v_per_m_s as f64 * dt_s as f64 * lsb * (1u64 << INTEGRAL_FRAC) as f64,
        )
        .ok_or(PiRangeError::Ki)?;
        let span = u_max as i64 - u_min as i64;
        if span <= 0 || span > MAX_SPAN_Q16 {
            return Err(PiRangeError::Span);
        }
        Ok(Self {
            kp,
            ki_dt,
            u_min,
            u_max,
            // span < 512 V: fits Q9.22.
            i_limit: (span << (INTEGRAL_FRAC - VOLT_FRAC)) as i32,
        })
    }
}

/// PI state: the integral, in Q9.22 volts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pi {
    integral: i32,
}

/// One PI step's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PiOutput {
    /// Drive, Q15.16 volts, within the limits.
    pub u: i32,
    /// The limits cut the output this step.
    pub saturated: bool,
}

impl Pi {
    /// One step with error `e` (counts) and feedforward `u_ff` (Q15.16).
    #[inline]
    pub fn step(&mut self, cfg: &PiConfig, e: i32, u_ff: i32) -> PiOutput {
        let i_q16 = self.integral >> (INTEGRAL_FRAC - VOLT_FRAC);
        let unclamped = u_ff.saturating_add(cfg.kp.mul(e)).saturating_add(i_q16);
        // max/min rather than clamp: u_min < u_max by construction, no check at run time.
        let u = unclamped.max(cfg.u_min).min(cfg.u_max);
        let increment = cfg.ki_dt.mul(e);
        let winding_up =
            (unclamped >= cfg.u_max && increment > 0) || (unclamped <= cfg.u_min && increment < 0);
        if !winding_up {
            self.integral = self
                .integral
                .saturating_add(increment)
                .max(-cfg.i_limit)
                .min(cfg.i_limit);
        }
        PiOutput {
            u,
            saturated: u != unclamped,
        }
    }

    /// The integral, in V.
    pub fn integral_v(&self) -> f64 {
        self.integral as f64 / (1u32 << INTEGRAL_FRAC) as f64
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
        let volts = pi.integral_v();
        assert!((volts - 1.65).abs() < 1e-5, "{volts}");
    }

    #[test]
    fn anti_windup_stops_integration_at_the_limit() {
        let c = cfg();
        let mut pi = Pi::default();
        for _ in 0..100_000 {
            let out = pi.step(&c, 10_000_000, 0);
            assert!(out.u <= volts_to_q16(150.0));
        }
        assert!(pi.integral_v() <= 150.0);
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
