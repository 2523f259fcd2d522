//! Prandtl–Ishlinskii hysteresis (seed 5) in fixed point: play operators, the model and its
//! analytical inverse, and the inverse-feedforward + PI law.
//!
//! A play operator of threshold `r ≥ 0` holds `p ← max(x − r, min(x + r, p))` = `clamp(p, x − r,
//! x + r)`; the model is `y = Σ w_i·p_i`. For thresholds `0 = r_0 < r_1 < …` and partial sums
//! `S_i = w_0 + … + w_i > 0`, the inverse is again a Prandtl–Ishlinskii model (Kuhnen's
//! analytical inverse) with thresholds `r'_i = Σ_{j≤i} w_j·(r_i − r_j)` and weights
//! `w'_0 = 1/w_0`, `w'_i = −w_i/(S_i·S_{i−1})`; it is computed once, at configuration.
//!
//! Fixed point: operator inputs, thresholds and states are `i32` in the input's LSB (sensor
//! counts for the inverse, Q15.16 volts for the forward model), so the operators are exact
//! (saturating adds, no rounding); the weights onto the output's LSB share one binary point
//! (the largest has 26 significant bits), the products are accumulated exactly in `i64`, and the
//! sum is rounded once (½ output LSB) and saturated. The weights' rounding adds at most
//! `|p|·2^-(shift+1)` output LSB a term.

use crate::controller::{Controller, StepFlags};
use crate::fixed::{saturate_i32, volts_to_q16, VoltsToDac, ONE_VOLT};
use crate::pi::{Pi, PiConfig, PiRangeError};
use crate::pid::bad_config;
use plantlab_shared::params::{PlayOperatorsSi, PrandtlIshlinskiiParams, MAX_PLAY_OPERATORS};
use plantlab_shared::{Channels, ErrorCode, ErrorReport};

/// Immutable operators of a Prandtl–Ishlinskii model in fixed point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayOperators {
    /// Thresholds, input LSB (≥ 0).
    thresholds: [i32; MAX_PLAY_OPERATORS],
    /// Weights `mant·2^-shift`, input LSB → output LSB, sharing one shift so that the sum is
    /// one multiply-accumulate a term and one rounding shift.
    weights: [i32; MAX_PLAY_OPERATORS],
    shift: u32,
    /// Half an output LSB before the shift.
    half: i64,
    len: usize,
}

/// Largest weight mantissa, exclusive: with |p| < 2^31 and at most 12 terms the sum stays
/// below 2^61.
const WEIGHT_LIMIT: f32 = (1u32 << 26) as f32;

/// Operator states of a [`PlayOperators`] model, input LSB.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlayState {
    p: [i32; MAX_PLAY_OPERATORS],
}

impl PlayOperators {
    /// Fixed-point operators from SI ones: `input_lsb` one input LSB and `output_lsb` one output
    /// LSB, in the SI units of the thresholds and of the weights × thresholds. The shared shift
    /// gives the largest weight 26 significant bits. `None` when a threshold or weight is out of
    /// range.
    pub fn new((r, w, len): &PlayOperatorsSi, input_lsb: f32, output_lsb: f32) -> Option<Self> {
        let len = (*len).min(MAX_PLAY_OPERATORS);
        let scaled = |i: usize| w.get(i).map(|w| w * input_lsb / output_lsb);
        let largest = (0..len)
            .filter_map(scaled)
            .fold(0.0f32, |m, v| m.max(v.abs()));
        if !largest.is_finite() || largest >= WEIGHT_LIMIT {
            return None;
        }
        let mut shift = 0;
        let mut unit = 1.0f32;
        while shift < 62 && largest > 0.0 && largest * unit * 2.0 < WEIGHT_LIMIT {
            unit *= 2.0;
            shift += 1;
        }
        let mut out = Self {
            thresholds: [0; MAX_PLAY_OPERATORS],
            weights: [0; MAX_PLAY_OPERATORS],
            shift,
            half: if shift == 0 { 0 } else { 1i64 << (shift - 1) },
            len,
        };
        for i in 0..len {
            let threshold = r.get(i)? / input_lsb;
            if !(0.0..2.0e9).contains(&threshold) {
                return None;
            }
            *out.thresholds.get_mut(i)? = (threshold + 0.5) as i32;
            let mant = scaled(i)? * unit;
            *out.weights.get_mut(i)? = if mant >= 0.0 { mant + 0.5 } else { mant - 0.5 } as i32;
        }
        Some(out)
    }

    /// Advance the operators with input `x` and return the model output, output LSB.
    #[inline]
    pub fn output(&self, state: &mut PlayState, x: i32) -> i32 {
        let mut sum = 0i64;
        let thresholds = self.thresholds.get(..self.len).unwrap_or(&[]);
        for ((p, &r), &w) in state.p.iter_mut().zip(thresholds).zip(&self.weights) {
            // max(x − r, min(x + r, p)): r ≥ 0, so this is a clamp without its bounds check.
            *p = (*p).min(x.saturating_add(r)).max(x.saturating_sub(r));
            // |p·w| < 2^57 and at most 12 terms: no overflow.
            sum += *p as i64 * w as i64;
        }
        saturate_i32((sum + self.half) >> self.shift)
    }
}

/// Prandtl–Ishlinskii inverse feedforward plus fixed-point PI on channel 0 (seed 5).
#[derive(Debug, Clone, PartialEq)]
pub struct PrandtlIshlinskii {
    inverse: PlayOperators,
    pi: PiConfig,
    q16_to_dac: VoltsToDac,
    dac_min: i32,
    dac_max: i32,
    dac_safe: i32,
    operators: PlayState,
    integral: Pi,
}

fn bad(field: &'static str, value: f32) -> ErrorReport {
    ErrorReport::new(ErrorCode::BadConfiguration, field, value)
}

impl PrandtlIshlinskii {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &PrandtlIshlinskiiParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        let io = &p.io;
        let inverse = PlayOperators::new(
            &p.model.inverse_operators(),
            io.sensor_lsb,
            1.0 / ONE_VOLT as f32,
        )
        .ok_or(bad(
            "model.weights_m_per_v",
            p.model.weights_m_per_v.first().copied().unwrap_or(0.0),
        ))?;
        let q16_to_dac = VoltsToDac::new(1.0 / (io.dac_lsb as f64 * ONE_VOLT as f64))
            .ok_or(bad("io.dac_lsb", io.dac_lsb))?;
        let (u_min, u_max) = (volts_to_q16(io.u_min), volts_to_q16(io.u_max));
        let pi = PiConfig::new(
            p.kp_v_per_m,
            p.ki_v_per_m_s,
            io.dt_s,
            io.sensor_lsb,
            u_min,
            u_max,
        )
        .map_err(|e| match e {
            PiRangeError::Kp => bad("kp_v_per_m", p.kp_v_per_m),
            PiRangeError::Ki => bad("ki_v_per_m_s", p.ki_v_per_m_s),
            PiRangeError::Span => bad("io.u_max", io.u_max),
        })?;
        Ok(Self {
            inverse,
            pi,
            q16_to_dac,
            dac_min: q16_to_dac.mul(u_min),
            dac_max: q16_to_dac.mul(u_max),
            dac_safe: q16_to_dac.mul(volts_to_q16(io.u_safe)),
            operators: PlayState::default(),
            integral: Pi::default(),
        })
    }
}

impl Controller for PrandtlIshlinskii {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let (Some(&y), Some(&r)) = (y.first(), r.first()) else {
            self.safe_output(u);
            return StepFlags::BAD_INPUT;
        };
        let u_ff = self.inverse.output(&mut self.operators, r);
        let out = self.integral.step(&self.pi, r.saturating_sub(y), u_ff);
        u.clear();
        let _ = u.push(self.q16_to_dac.mul(out.u).clamp(self.dac_min, self.dac_max));
        StepFlags {
            saturated: out.saturated,
            bad_input: false,
        }
    }

    fn safe_output(&self, u: &mut Channels) {
        u.clear();
        let _ = u.push(self.dac_safe);
    }

    fn reset(&mut self) {
        self.operators = PlayState::default();
        self.integral = Pi::default();
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fixed::q16_to_volts;
    use plantlab_shared::params::{LoopIo, PrandtlIshlinskiiModel};
    use proptest::prelude::*;
    use std::vec::Vec;

    /// A seed-5-like actuator: 10 operators 15 V apart, 3.6 µm/V in all, 0.1 µm sensor counts.
    pub(crate) fn model() -> PrandtlIshlinskiiModel {
        let r: heapless::Vec<f32, MAX_PLAY_OPERATORS> = (0..10).map(|i| 15.0 * i as f32).collect();
        let w = (0..10)
            .map(|i| {
                if i == 0 {
                    2.6e-6
                } else {
                    0.2e-6 * (-0.2 * i as f32).exp()
                }
            })
            .collect();
        PrandtlIshlinskiiModel {
            thresholds_v: r,
            weights_m_per_v: w,
        }
    }

    pub(crate) fn params() -> PrandtlIshlinskiiParams {
        PrandtlIshlinskiiParams {
            io: LoopIo {
                dt_s: 1e-4,
                sensor_lsb: 1e-7,
                dac_lsb: 150.0 / 65_535.0,
                u_min: 0.0,
                u_max: 150.0,
                u_safe: 0.0,
            },
            kp_v_per_m: 1e4,
            ki_v_per_m_s: 2e7,
            model: model(),
        }
    }

    /// Thresholds and weights in f64.
    type Operators64 = (Vec<f64>, Vec<f64>);

    fn model64() -> Operators64 {
        let m = model();
        let r = m.thresholds_v.iter().map(|&v| v as f64).collect();
        let w = m.weights_m_per_v.iter().map(|&v| v as f64).collect();
        (r, w)
    }

    /// Kuhnen's inverse in f64, from the formulas.
    fn inverse64((r, w): &Operators64) -> Operators64 {
        let sums: Vec<f64> = w
            .iter()
            .scan(0.0, |s, &wi| {
                *s += wi;
                Some(*s)
            })
            .collect();
        let r_inv = (0..r.len())
            .map(|i| (0..=i).map(|j| w[j] * (r[i] - r[j])).sum())
            .collect();
        let w_inv = (0..w.len())
            .map(|i| {
                if i == 0 {
                    1.0 / w[0]
                } else {
                    -w[i] / (sums[i] * sums[i - 1])
                }
            })
            .collect();
        (r_inv, w_inv)
    }

    /// A play-operator model in f64.
    struct Reference {
        ops: Operators64,
        p: Vec<f64>,
    }

    impl Reference {
        fn new(ops: Operators64) -> Self {
            let p = std::vec![0.0; ops.0.len()];
            Self { ops, p }
        }
        fn output(&mut self, x: f64) -> f64 {
            let (r, w) = &self.ops;
            let mut y = 0.0;
            for i in 0..r.len() {
                self.p[i] = self.p[i].clamp(x - r[i], x + r[i]);
                y += w[i] * self.p[i];
            }
            y
        }
    }

    /// Random-amplitude cycles of the desired displacement, in sensor counts.
    fn trajectory() -> Vec<i32> {
        let mut seed = 0x2545_f491u32;
        let mut out = Vec::new();
        for cycle in 0..40 {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            let amp = (seed % 5_500) as f64;
            let steps = [200, 1000, 50][cycle % 3];
            for k in 0..steps {
                let phase = 2.0 * core::f64::consts::PI * k as f64 / steps as f64;
                out.push((amp * (1.0 - phase.cos()) / 2.0).round() as i32);
            }
        }
        out
    }

    #[test]
    fn analytical_inverse_undoes_the_model_in_f64() {
        let ops = model64();
        let mut inverse = Reference::new(inverse64(&ops));
        let mut forward = Reference::new(ops);
        let mut worst = 0.0f64;
        for x in trajectory() {
            let x_m = x as f64 * 1e-7;
            let u = inverse.output(x_m);
            worst = worst.max((forward.output(u) - x_m).abs());
        }
        assert!(worst < 1e-12, "Γ[Γ⁻¹[x]] − x up to {worst} m");
    }

    /// Fixed-point inverse against the f64 inverse: within the rounding of the thresholds to
    /// counts (½ count each, times |w'_i|), the weights' f32 rounding and ½ Q15.16 LSB.
    #[test]
    fn fixed_point_inverse_tracks_f64_inverse() {
        let fixed = PlayOperators::new(&model().inverse_operators(), 1e-7, 1.0 / 65_536.0).unwrap();
        let inv64 = inverse64(&model64());
        // Threshold rounding, the sum's rounding, and 2^-24 relative on each weight (f32
        // configuration) over inputs of up to 5 500 counts.
        let weight_error: f64 = inv64.1.iter().map(|w| w.abs() * 5.5e-4 * 6e-8).sum();
        let bound: f64 =
            (1..10).map(|i| inv64.1[i].abs() * 0.5e-7).sum::<f64>() + 0.5 / 65_536.0 + weight_error;
        let mut reference = Reference::new(inv64);
        let mut state = PlayState::default();
        let mut worst = 0.0f64;
        for x in trajectory() {
            let got = q16_to_volts(fixed.output(&mut state, x));
            worst = worst.max((got - reference.output(x as f64 * 1e-7)).abs());
        }
        std::eprintln!("fixed vs f64 PI inverse: worst {worst:.3e} V (bound {bound:.3e} V)");
        assert!(worst <= bound, "worst {worst} V > {bound} V");
        // And under one 16-bit DAC count over 150 V.
        assert!(worst < 150.0 / 65_535.0, "worst {worst} V");
    }

    #[test]
    fn fixed_point_model_after_its_inverse_returns_the_target() {
        let ops = model().operators();
        let inverse =
            PlayOperators::new(&model().inverse_operators(), 1e-7, 1.0 / 65_536.0).unwrap();
        let forward = PlayOperators::new(&ops, 1.0 / 65_536.0, 1e-7).unwrap();
        let (mut si, mut sf) = (PlayState::default(), PlayState::default());
        let mut worst = 0;
        for x in trajectory() {
            let u = inverse.output(&mut si, x);
            worst = worst.max((forward.output(&mut sf, u) - x).abs());
        }
        // A few 0.1 µm counts: the rounded thresholds shift each reversal slightly.
        assert!(worst <= 10, "worst {worst} counts");
    }

    #[test]
    fn saturates_instead_of_wrapping() {
        let inverse =
            PlayOperators::new(&model().inverse_operators(), 1e-7, 1.0 / 65_536.0).unwrap();
        let mut s = PlayState::default();
        assert_eq!(inverse.output(&mut s, i32::MAX), i32::MAX);
        assert_eq!(inverse.output(&mut s, i32::MIN), i32::MIN);
    }

    #[test]
    fn bad_model_is_refused_with_its_field() {
        let mut p = params();
        p.model.thresholds_v[3] = f32::NAN;
        let e = PrandtlIshlinskii::new(&p).unwrap_err();
        assert_eq!(e.field.as_str(), "model.thresholds_v");
    }

    proptest! {
        #[test]
        fn drive_stays_within_limits(
            inputs in prop::collection::vec((any::<i32>(), any::<i32>()), 1..100),
            kp in 0.0f32..1e6, ki in 0.0f32..1e9,
        ) {
            let mut p = params();
            (p.kp_v_per_m, p.ki_v_per_m_s) = (kp, ki);
            let mut law = PrandtlIshlinskii::new(&p).unwrap();
            let mut u = Channels::new();
            for (y, r) in inputs {
                law.step(&[y], &[r], &mut u);
                prop_assert!(u[0] >= 0 && u[0] <= 65_535, "{}", u[0]);
            }
            prop_assert!(law.step(&[], &[], &mut u).bad_input);
        }
    }
}
