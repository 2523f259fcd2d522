//! `f32` sine, cosine and exponential for the laws that need them (arm kinematics, LuGre,
//! RBF). Written here rather than taken from micromath, whose approximations (0.002 absolute
//! for sin/cos) are too coarse for a 0.2 m arm's kinematics; these are within 1e-6 / 2e-7.

use core::f32::consts::{FRAC_PI_2, PI};

/// `(sin x, cos x)` for `|x| ≤ 10⁴` rad (absolute error < 1e-6 for |x| ≤ 2π); a non-finite
/// `x` gives NaN.
#[inline]
pub fn sin_cos(x: f32) -> (f32, f32) {
    if !x.is_finite() {
        return (f32::NAN, f32::NAN);
    }
    // Reduce to [−π, π] (two-constant Cody–Waite split of 2π keeps the reduction exact enough).
    let turns = x * (0.5 / PI);
    let k = if turns >= 0.0 {
        (turns + 0.5) as i32
    } else {
        (turns - 0.5) as i32
    } as f32;
    let r = (x - k * 6.283_185_5) + k * 1.748_455_6e-7;
    // Fold to [−π/2, π/2], flipping the cosine's sign.
    let (r, flip) = if r > FRAC_PI_2 {
        (PI - r, -1.0)
    } else if r < -FRAC_PI_2 {
        (-PI - r, -1.0)
    } else {
        (r, 1.0)
    };
    let r2 = r * r;
    // Taylor series to the 11th / 12th power: truncation < 1e-7 on [−π/2, π/2].
    let sin = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0 + r2 * (-1.0 / 39_916_800.0))))));
    let cos = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0
                + r2 * (-1.0 / 720.0
                    + r2 * (1.0 / 40_320.0
                        + r2 * (-1.0 / 3_628_800.0 + r2 * (1.0 / 479_001_600.0))))));
    (sin, flip * cos)
}

/// `e^x` with relative error < 3e-7; 0 below −87, `f32::MAX` above 88, NaN for NaN.
#[inline]
pub fn exp(x: f32) -> f32 {
    if x.is_nan() {
        return f32::NAN;
    }
    if x < -87.0 {
        return 0.0;
    }
    if x > 88.0 {
        return f32::MAX;
    }
    // e^x = 2^n · e^r with n = round(x/ln 2) and |r| ≤ ln2/2.
    let t = x * core::f32::consts::LOG2_E;
    let n = if t >= 0.0 {
        (t + 0.5) as i32
    } else {
        (t - 0.5) as i32
    };
    let r = x - n as f32 * 0.693_145_75 - n as f32 * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // 2^n by the exponent bits: n ∈ [−126, 127] here.
    f32::from_bits(((n + 127) as u32) << 23) * p
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn sin_cos_match_std_over_two_turns() {
        let mut worst = 0.0f64;
        for k in -20_000..=20_000 {
            let x = k as f32 * 6.3e-4;
            let (s, c) = sin_cos(x);
            let x64 = x as f64;
            worst = worst
                .max((s as f64 - x64.sin()).abs())
                .max((c as f64 - x64.cos()).abs());
        }
        assert!(worst < 1e-6, "worst {worst}");
        assert!(sin_cos(f32::INFINITY).0.is_nan());
    }

    #[test]
    fn exp_matches_std() {
        let mut worst = 0.0f64;
        for k in -8_700..=8_800 {
            let x = k as f32 * 0.01;
            let want = (x as f64).exp();
            worst = worst.max(((exp(x) as f64 - want) / want).abs());
        }
        assert!(worst < 3e-7, "worst relative {worst}");
        assert_eq!(exp(-1e9), 0.0);
        assert_eq!(exp(1e9), f32::MAX);
    }

    proptest! {
        #[test]
        fn sin_cos_stay_on_the_unit_circle(x in -1e4f32..1e4) {
            let (s, c) = sin_cos(x);
            prop_assert!((s * s + c * c - 1.0).abs() < 1e-5);
            prop_assert!((s as f64 - (x as f64).sin()).abs() < 2e-3);
        }
    }
}
