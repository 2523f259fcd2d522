//! Saturating fixed-point arithmetic of the control laws.
//!
//! - Voltages are Q15.16 in an `i32` ([`VOLT_FRAC`] fractional bits): range ±32 768 V,
//!   resolution 2⁻¹⁶ V = 15.3 µV.
//! - Positions are raw sensor counts (`i32`), their SI size the configured `sensor_lsb_m`.
//! - Integrator states are Q31.32 volts in an `i64`, so that `ki·dt·e` increments of 10⁻⁷ V per
//!   step still accumulate (resolution 2.3·10⁻¹⁰ V).
//! - A real coefficient is a [`Gain`] when its range is known in advance: a mantissa with `FRAC`
//!   fractional bits fixed at compile time, applied to an input saturated to `IN_BITS` bits — one
//!   `ssat`, one shift and one `smmulr` on the Cortex-M4. A coefficient whose range depends on
//!   the configuration (gains per sensor count) is a [`ShiftedGain`], its shift chosen at
//!   configuration: one clamp more. The constructors refuse a value whose mantissa or product
//!   would not fit, so no product can wrap for any input.

/// Fractional bits of a Q15.16 voltage.
pub const VOLT_FRAC: u32 = 16;

/// One volt in Q15.16.
pub const ONE_VOLT: i32 = 1 << VOLT_FRAC;

/// Bits of a Q15.16 drive of a fixed-point law: limits within ±1024 V.
pub const DRIVE_BITS: u32 = 27;

// The drive limits shared's validation accepts fit the drive format.
const _: () = assert!(
    plantlab_shared::params::limits::MAX_FIXED_POINT_DRIVE_V * (ONE_VOLT as f32)
        < (1u32 << (DRIVE_BITS - 1)) as f32
);

/// Q15.16 volts (27 bits) → DAC counts: below 2 counts per Q15.16 step, monotone, so a drive
/// within the limits maps within the DAC limits.
pub type VoltsToDac = Gain<30, DRIVE_BITS>;

/// The mantissa `round(value·2^FRAC)` (a coefficient with `FRAC` fractional bits) when
/// `|value| < 2^(31−FRAC)`; the rounding saturates at the `i32` range.
pub fn mantissa<const FRAC: u32>(value: f64) -> Option<i32> {
    let scaled = value * (1u64 << FRAC) as f64;
    (scaled.is_finite() && scaled.abs() < 2_147_483_648.0)
        .then(|| saturate_mantissa(round_to_i64(scaled)))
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

/// A real coefficient with its shift chosen at configuration: `value = mant·2^(shift−32)`, with
/// `2^30 ≤ |mant| < 2^31` (31-bit precision) for any `|value|` from 1/4 up to 2³⁰ and an absolute
/// resolution of 2⁻³² below 1/4. The input is
/// clamped to `±(2^(31−shift) − 1)` so that `x << shift` fits an `i32`, and the product is the
/// rounded high word of one 32×32 multiply (`smmulr`): clamp, shift and multiply, five
/// instructions on the Cortex-M4. The clamp never bites before the product reaches `2^29`, so
/// where the result is a drive in Q15.16 it only ever cuts far beyond any drive limit
/// (8192 V); the product itself stays below `2^30`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ShiftedGain {
    mant: i32,
    shift: u32,
    /// Largest input magnitude, `2^(31−shift) − 1`.
    limit: i32,
}

impl ShiftedGain {
    /// The coefficient nearest to `value`, or `None` when it is not finite or `|value| ≥ 2^30`.
    pub fn new(value: f64) -> Option<Self> {
        if !value.is_finite() || value.abs() >= (1u32 << 30) as f64 {
            return None;
        }
        // Smallest shift with |value|·2^(32−shift) < 2^31, i.e. |value| < 2^(shift−1) = bound.
        let (mut shift, mut bound) = (0u32, 0.5f64);
        while shift < 31 && value.abs() >= bound {
            shift += 1;
            bound *= 2.0;
        }
        // 2^(32−shift) = 2^31 / bound; a value within half a unit below the bound rounds to the
        // bound itself, whose mantissa saturates (an error of one unit in 2^31).
        let mant = saturate_mantissa(round_to_i64(value * (2_147_483_648.0 / bound)));
        Some(Self {
            mant,
            shift,
            limit: ((1u64 << (31 - shift)) - 1) as i32,
        })
    }

    /// The value this coefficient holds.
    pub fn value(self) -> f64 {
        self.mant as f64 * (1u64 << self.shift) as f64 / (1u64 << 32) as f64
    }

    /// Largest input magnitude the product takes as is.
    pub fn input_limit(self) -> i32 {
        self.limit
    }

    /// `clamp(x)·value`, rounded to nearest; `|result| < 2^30`.
    // Not `ops::Mul`: a coefficient times a sample, clamping its input, is no operator.
    #[allow(clippy::should_implement_trait)]
    #[inline(always)]
    pub fn mul(self, x: i32) -> i32 {
        // max/min rather than clamp: limit ≥ 0 by construction, no check at run time.
        let aligned = x.max(-self.limit).min(self.limit) << self.shift;
        ((aligned as i64 * self.mant as i64 + (1 << 31)) >> 32) as i32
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

/// A rounded mantissa narrowed to `±i32::MAX` (symmetric, so that its magnitude fits too).
fn saturate_mantissa(x: i64) -> i32 {
    x.clamp(-(i32::MAX as i64), i32::MAX as i64) as i32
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
        assert_eq!(mantissa::<12>(f64::INFINITY), None);
        assert_eq!(mantissa::<12>(70_866.0), Some(290_267_136));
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

    #[test]
    fn shifted_gain_keeps_full_precision_across_magnitudes() {
        for v in [
            3.0e-9, 1.1e-4, 0.102, 0.92, 7.2, 72.2, 3900.0, -4.2e4, 1.0e8,
        ] {
            let g = ShiftedGain::new(v).unwrap();
            let resolution = 2f64.powi(-33) + v.abs() * 2f64.powi(-30);
            assert!((g.value() - v).abs() <= resolution, "{v}: {}", g.value());
        }
        assert_eq!(ShiftedGain::new(f64::NAN), None);
        assert_eq!(ShiftedGain::new(2.0e9), None);
        assert_eq!(ShiftedGain::new(0.0).unwrap().mul(i32::MAX), 0);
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
        fn shifted_gain_is_the_rounded_product_of_the_clamped_input(
            x in any::<i32>(), v in -1.0e9f64..1.0e9, scale in -40i32..0) {
            let v = v * 2f64.powi(scale);
            let g = ShiftedGain::new(v).unwrap();
            let lim = g.input_limit() as f64;
            let xs = (x as f64).clamp(-lim, lim);
            let exact = xs * g.value();
            prop_assert!((g.mul(x) as f64 - exact).abs() <= 0.5 + exact.abs() * 1e-15);
            prop_assert!((g.mul(x) as f64).abs() < (1u32 << 30) as f64);
            // The clamp only bites beyond a product of 2^29.
            if (x as f64 * g.value()).abs() < (1u32 << 29) as f64 {
                prop_assert!((x as f64).abs() <= lim);
            }
        }

    }
}
