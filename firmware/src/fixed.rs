//! Saturating fixed-point arithmetic of the control laws.
//!
//! - Voltages are Q15.16 in an `i32` ([`VOLT_FRAC`] fractional bits): range ±32 768 V,
//!   resolution 2⁻¹⁶ V = 15.3 µV.
//! - Positions are raw sensor counts (`i32`), their SI size the configured `sensor_lsb_m`.
//! - Integrator states are Q31.32 volts in an `i64`, so that `ki·dt·e` increments of 10⁻⁷ V per
//!   step still accumulate (resolution 2.3·10⁻¹⁰ V).
//! - A real coefficient is a [`Scale`]: `mant·2^-shift` with the shift chosen once at
//!   configuration so that `|mant| < 2^30` keeps full precision; a product is one 32×32→64
//!   multiply, a rounding add and a shift. Every narrowing saturates; nothing wraps.

/// Fractional bits of a Q15.16 voltage.
pub const VOLT_FRAC: u32 = 16;

/// One volt in Q15.16.
pub const ONE_VOLT: i32 = 1 << VOLT_FRAC;

/// Largest mantissa magnitude of a [`Scale`], exclusive.
const MANT_LIMIT: f64 = (1u32 << 30) as f64;

/// Largest shift of a [`Scale`]: keeps the rounding constant and the product inside `i64`.
const MAX_SHIFT: u32 = 62;

/// A real coefficient `mant·2^-shift`, fixed at configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Scale {
    mant: i32,
    shift: u32,
    /// Half an output LSB, `1 << (shift − 1)` (0 when shift = 0): precomputed, it saves a
    /// 64-bit variable shift per product on the MCU.
    half: i64,
}

impl Scale {
    /// The coefficient nearest to `value`, or `None` when `value` is not finite or
    /// `|value| ≥ 2^30`.
    pub fn new(value: f64) -> Option<Self> {
        if !value.is_finite() || value.abs() >= MANT_LIMIT {
            return None;
        }
        let mut scaled = value;
        let mut shift = 0;
        while shift < MAX_SHIFT && scaled != 0.0 && (scaled * 2.0).abs() < MANT_LIMIT {
            scaled *= 2.0;
            shift += 1;
        }
        Some(Self {
            mant: round_to_i64(scaled) as i32,
            shift,
            half: if shift == 0 { 0 } else { 1i64 << (shift - 1) },
        })
    }

    /// The value this coefficient holds.
    pub fn value(self) -> f64 {
        let mut v = self.mant as f64;
        for _ in 0..self.shift {
            v *= 0.5;
        }
        v
    }

    /// `x·self`, rounded to nearest, in full width.
    #[inline]
    pub fn mul_wide(self, x: i32) -> i64 {
        // |product| < 2^61, so adding half an LSB cannot overflow.
        (x as i64 * self.mant as i64 + self.half) >> self.shift
    }

    /// `x·self`, rounded to nearest, saturated to `i32`.
    // Not `ops::Mul`: a coefficient times a sample, rounding and saturating, is no operator.
    #[allow(clippy::should_implement_trait)]
    #[inline]
    pub fn mul(self, x: i32) -> i32 {
        saturate_i32(self.mul_wide(x))
    }
}

/// Round half away from zero, saturating at the `i64` range (no `libm` needed).
fn round_to_i64(v: f64) -> i64 {
    if v >= 0.0 {
        (v + 0.5) as i64
    } else {
        (v - 0.5) as i64
    }
}

/// Narrow with saturation.
#[inline]
pub fn saturate_i32(x: i64) -> i32 {
    x.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

/// Q15.16 product of two Q15.16 values, rounded, saturated.
#[inline]
pub fn mul_q16(a: i32, b: i32) -> i32 {
    saturate_i32((a as i64 * b as i64 + (1i64 << (VOLT_FRAC - 1))) >> VOLT_FRAC)
}

/// A voltage in Q15.16, saturated (non-finite → 0 V; callers validate first).
pub fn volts_to_q16(v: f32) -> i32 {
    if v.is_finite() {
        saturate_i32(round_to_i64(v as f64 * ONE_VOLT as f64))
    } else {
        0
    }
}

/// A Q15.16 voltage in volts.
pub fn q16_to_volts(q: i32) -> f64 {
    q as f64 / ONE_VOLT as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn scale_keeps_precision_across_magnitudes() {
        for v in [1.0e-9, 1.1e-4, 0.102, 0.92, 72.2, 65_535.0 / 150.0, 1.0e8] {
            let s = Scale::new(v).unwrap();
            assert!(((s.value() - v) / v).abs() < 2e-9, "{v}: {}", s.value());
        }
        assert_eq!(Scale::new(0.0), Some(Scale::default()));
        assert_eq!(Scale::new(f64::NAN), None);
        assert_eq!(Scale::new(2.0e9), None);
    }

    proptest! {
        #[test]
        fn mul_matches_exact_product(x in any::<i32>(), v in -1.0e6f64..1.0e6) {
            let s = Scale::new(v).unwrap();
            let exact = x as f64 * s.value();
            let got = s.mul_wide(x) as f64;
            prop_assert!((got - exact).abs() <= 0.5 + exact.abs() * 1e-15, "{got} vs {exact}");
            let sat = s.mul(x) as f64;
            prop_assert!(sat == exact.round().clamp(i32::MIN as f64, i32::MAX as f64)
                || (sat - exact).abs() <= 0.5);
        }

        #[test]
        fn mul_q16_saturates_never_wraps(a in any::<i32>(), b in any::<i32>()) {
            let exact = a as f64 * b as f64 / 65_536.0;
            let got = mul_q16(a, b) as f64;
            if exact > i32::MAX as f64 {
                prop_assert_eq!(got, i32::MAX as f64);
            } else if exact < i32::MIN as f64 {
                prop_assert_eq!(got, i32::MIN as f64);
            } else {
                prop_assert!((got - exact).abs() <= 0.5);
            }
        }
    }
}
