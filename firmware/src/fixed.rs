//! Saturating fixed-point arithmetic of the control laws.
//!
//! - Voltages are Q15.16 in an `i32` ([`VOLT_FRAC`] fractional bits): range ±32 768 V,
//!   resolution 2⁻¹⁶ V = 15.3 µV.
//! - Positions are raw sensor counts (`i32`), their SI size the configured `sensor_lsb_m`.
//! - Integrator states are Q31.32 volts in an `i64`, so that `ki·dt·e` increments of 10⁻⁷ V per
//!   step still accumulate (resolution 2.3·10⁻¹⁰ V).
//! - A real coefficient is a [`Gain`] (or a [`WideGain`] when the product stays 64-bit): a
//!   mantissa with `FRAC` fractional bits fixed at compile time, applied to an input saturated to
//!   `IN_BITS` bits. With both formats constants, a product is one `ssat`, one 32×32→64 multiply,
//!   a rounding add and a constant shift on the Cortex-M4 — no 64-bit variable shift, no 64-bit
//!   clamp. The constructor refuses a value whose mantissa or product would not fit, so no
//!   product can wrap for any input.

/// Fractional bits of a Q15.16 voltage.
pub const VOLT_FRAC: u32 = 16;

/// One volt in Q15.16.
pub const ONE_VOLT: i32 = 1 << VOLT_FRAC;

/// The mantissa `round(value·2^FRAC)` when it fits an `i32`.
fn mantissa<const FRAC: u32>(value: f64) -> Option<i32> {
    let scaled = value * (1u64 << FRAC) as f64;
    (scaled.is_finite() && scaled.abs() < i32::MAX as f64).then(|| round_to_i64(scaled) as i32)
}

/// Saturate `x` to a signed `BITS`-bit range (one `ssat` on the Cortex-M4).
#[inline(always)]
pub fn saturate_bits<const BITS: u32>(x: i32) -> i32 {
    if BITS >= 32 {
        x
    } else {
        x.clamp(-(1 << (BITS - 1)), (1 << (BITS - 1)) - 1)
    }
}

/// `(x·mant) >> FRAC`, rounded to nearest; exact in `i64` for any `i32` operands.
#[inline(always)]
fn product<const FRAC: u32>(x: i32, mant: i32) -> i64 {
    let half = if FRAC == 0 { 0 } else { 1i64 << (FRAC - 1) };
    (x as i64 * mant as i64 + half) >> FRAC
}

/// A real coefficient `mant·2^−FRAC` applied to inputs saturated to `IN_BITS` bits, whose product
/// always fits an `i32`: `|value|·2^(IN_BITS−1) < 2^31` is checked at construction.
///
/// `IN_BITS ≤ FRAC ≤ 32` (checked at compile time): the input shifted left by `32 − FRAC` still
/// fits an `i32`, so the product is the high word of one 32×32 multiply with rounding (`smmulr`
/// on the Cortex-M4) — three instructions with the saturation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gain<const FRAC: u32, const IN_BITS: u32> {
    mant: i32,
}

impl<const FRAC: u32, const IN_BITS: u32> Gain<FRAC, IN_BITS> {
    /// The coefficient nearest to `value`, or `None` when it is not finite, its mantissa does not
    /// fit (`|value| ≥ 2^(31−FRAC)`), or a product with an `IN_BITS`-bit input could leave `i32`.
    pub fn new(value: f64) -> Option<Self> {
        let mant = mantissa::<FRAC>(value)?;
        let largest = mant.unsigned_abs() as f64 * (1u64 << (IN_BITS - 1)) as f64;
        (largest / (1u64 << FRAC) as f64 + 1.0 < i32::MAX as f64).then_some(Self { mant })
    }

    /// The value this coefficient holds.
    pub fn value(self) -> f64 {
        self.mant as f64 / (1u64 << FRAC) as f64
    }

    /// `sat(x)·value`, rounded to nearest, where `sat` saturates `x` to `IN_BITS` bits.
    // Not `ops::Mul`: a coefficient times a sample, saturating its input, is no operator.
    #[allow(clippy::should_implement_trait)]
    #[inline(always)]
    pub fn mul(self, x: i32) -> i32 {
        const { assert!(IN_BITS <= FRAC && FRAC <= 32) };
        // |sat(x)| < 2^(IN_BITS−1): shifted by 32 − FRAC it stays below 2^31.
        let aligned = saturate_bits::<IN_BITS>(x) << (32 - FRAC);
        // round(aligned·mant / 2^32) = round(sat(x)·mant / 2^FRAC), in range by construction.
        ((aligned as i64 * self.mant as i64 + (1 << 31)) >> 32) as i32
    }
}

/// A real coefficient `mant·2^−FRAC` whose products are kept in 64 bits (integrator increments).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WideGain<const FRAC: u32, const IN_BITS: u32> {
    mant: i32,
}

impl<const FRAC: u32, const IN_BITS: u32> WideGain<FRAC, IN_BITS> {
    /// The coefficient nearest to `value`, or `None` when it is not finite or its mantissa does
    /// not fit (`|value| ≥ 2^(31−FRAC)`).
    pub fn new(value: f64) -> Option<Self> {
        mantissa::<FRAC>(value).map(|mant| Self { mant })
    }

    /// The value this coefficient holds.
    pub fn value(self) -> f64 {
        self.mant as f64 / (1u64 << FRAC) as f64
    }

    /// The mantissa, `value·2^FRAC`.
    pub fn mantissa(self) -> i32 {
        self.mant
    }

    /// `sat(x)·value`, rounded to nearest, exact in `i64` (`|result| < 2^(IN_BITS+30−FRAC)`).
    #[inline(always)]
    pub fn mul_wide(self, x: i32) -> i64 {
        product::<FRAC>(saturate_bits::<IN_BITS>(x), self.mant)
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
    fn gains_refuse_values_that_do_not_fit() {
        assert_eq!(Gain::<24, 24>::new(0.0), Some(Gain::default()));
        assert!(Gain::<24, 24>::new(100.0).is_some());
        // Mantissa: 128·2^24 = 2^31 does not fit.
        assert_eq!(Gain::<24, 24>::new(128.0), None);
        // Product: 2^23 · 300 > 2^31 although the mantissa 300·2^16 fits.
        assert_eq!(Gain::<24, 24>::new(300.0), None);
        assert_eq!(Gain::<20, 20>::new(f64::NAN), None);
        assert_eq!(WideGain::<12, 24>::new(f64::INFINITY), None);
        assert!(WideGain::<12, 24>::new(70_866.0).is_some());
        let g = Gain::<32, 32>::new(0.005_56).unwrap();
        assert!((g.value() - 0.005_56).abs() < 1e-9);
    }

    #[test]
    fn saturate_bits_is_a_signed_range() {
        assert_eq!(saturate_bits::<17>(100_000), 65_535);
        assert_eq!(saturate_bits::<17>(-100_000), -65_536);
        assert_eq!(saturate_bits::<17>(-12), -12);
        assert_eq!(saturate_bits::<32>(i32::MIN), i32::MIN);
    }

    proptest! {
        #[test]
        fn gain_product_is_the_rounded_exact_product_of_the_saturated_input(
            x in any::<i32>(), v in -127.9f64..127.9) {
            if let Some(g) = Gain::<24, 24>::new(v) {
                let xs = x.clamp(-(1 << 23), (1 << 23) - 1) as f64;
                let exact = xs * g.value();
                prop_assert!((g.mul(x) as f64 - exact).abs() <= 0.5, "{} vs {exact}", g.mul(x));
            }
        }

        #[test]
        fn gain_never_wraps_at_any_accepted_value(x in any::<i32>(), v in -2.0f64..2.0) {
            // 27-bit input: accepted only for |value| < 2 (mantissa) and 2^26·|value| < 2^31.
            if let Some(g) = Gain::<30, 27>::new(v) {
                let xs = x.clamp(-(1 << 26), (1 << 26) - 1) as f64;
                prop_assert!((g.mul(x) as f64 - xs * g.value()).abs() <= 0.5);
            } else {
                prop_assert!(v.abs() >= 1.999_999);
            }
        }

        #[test]
        fn wide_gain_is_exact(x in any::<i32>(), v in -5.0e5f64..5.0e5) {
            let g = WideGain::<12, 24>::new(v).unwrap();
            let xs = x.clamp(-(1 << 23), (1 << 23) - 1) as f64;
            let exact = xs * g.value();
            prop_assert!((g.mul_wide(x) as f64 - exact).abs() <= 0.5);
        }
    }
}
