//! Controller parameters, in SI units, as `identify` writes them and `Configure` carries them.

use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

mod laws;
pub mod limits;
pub use laws::*;

use laws::{check, check_fixed_point_drive, check_fixed_point_pi};
use limits::{
    MAX_BOUC_WEN_ALPHA, MAX_BOUC_WEN_H_V, MAX_BOUC_WEN_RESTORING_PER_V, MAX_BOUC_WEN_SPAN_V,
    MAX_BOUC_WEN_V_PER_COUNT,
};

/// Rate-independent Bouc–Wen hysteresis (n = 1) of a piezo stack, written in volts:
/// `h' = α·u' − β·|u'|·h − γ·u'·|h|`, where `h` is the hysteretic voltage and the stack
/// displacement is `d·(u − h)`. (The seed's `h_m = d·h` form, divided through by `d`.)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct BoucWenParams {
    /// α, dimensionless.
    pub alpha: f32,
    /// β, in 1/V.
    pub beta_per_v: f32,
    /// γ, in 1/V.
    pub gamma_per_v: f32,
}

impl BoucWenParams {
    /// The seed-1 set as plantlab reads it: α = 0.42, β = 0.0102 /V, γ = 0.0014 /V.
    ///
    /// The seed's legible cells say α = 0.92, β = 0.102, γ = 0.0014, but with those the loop is
    /// not monotone: at a reversal from the top the slope is `d·(1 − 2αβ/(β+γ)) = −0.82·d`, a
    /// loop no piezo shows, and the explicit inverse diverges there. Reading β as 0.0102 (a lost
    /// digit, as in the partly illegible table) and fitting α to the seed's measured loop
    /// (0–18 µm at 140 V with d = 1.62e-7 m/V) gives this set: 18.0 µm at 140 V, a hysteresis of
    /// 14 % of the stroke, and a monotone loop (reversal slope 0.16·d).
    pub const SEED1: Self = Self {
        alpha: 0.42,
        beta_per_v: 0.0102,
        gamma_per_v: 0.0014,
    };

    /// Bound of |h| reached on a long monotone sweep: `α / (β − |γ|)` volts (≥ 0 always when
    /// β > |γ|, which [`PiezoStageParams::validate`] requires).
    pub fn h_bound_v(&self) -> f32 {
        self.alpha / (self.beta_per_v - self.gamma_per_v.abs())
    }
}

/// One axis of the piezo-stage controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct PiezoAxisParams {
    /// Proportional gain, in V/m.
    pub kp_v_per_m: f32,
    /// Integral gain, in V/(m·s).
    pub ki_v_per_m_s: f32,
    /// Lowest drive voltage, in V.
    pub u_min_v: f32,
    /// Highest drive voltage, in V.
    pub u_max_v: f32,
    /// Drive voltage in failsafe, in V (within the limits).
    pub u_safe_v: f32,
    /// Static gain of the stage, displacement per volt with the hysteresis removed, in m/V
    /// (stack `d` times the flexure amplification).
    pub gain_m_per_v: f32,
    /// Hysteresis model used by the inverse feedforward.
    pub bouc_wen: BoucWenParams,
}

/// XY piezo stage controller: per-axis PI with anti-windup plus Bouc–Wen inverse feedforward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct PiezoStageParams {
    /// Control period, in s.
    pub dt_s: f32,
    /// Add the Bouc–Wen inverse feedforward to the PI output.
    pub feedforward: bool,
    /// Displacement of one sensor count, in m.
    pub sensor_lsb_m: f32,
    /// Voltage of one DAC count, in V.
    pub dac_lsb_v: f32,
    /// X and Y axes.
    pub axes: [PiezoAxisParams; 2],
}

/// A parameter that failed validation: its path and value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InvalidParam {
    /// Field path, e.g. `axes[1].kp_v_per_m`.
    pub field: &'static str,
    /// The offending value.
    pub value: f32,
}

impl core::fmt::Display for InvalidParam {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "parameter `{}` = {} is out of range",
            self.field, self.value
        )
    }
}

#[cfg(feature = "std")]
impl std::error::Error for InvalidParam {}

/// Seed-1 stack coefficient d, in m/V (the simulated stage's exact value; the firmware's
/// models take it rounded to `f32`).
pub const SEED1_D_M_PER_V: f64 = 1.62e-7;
/// Flexure amplification chosen for the seed-1 stage: 5.6, so that the stage spans 109 µm
/// ≥ 100 µm at 150 V on the first ascent (the stack alone: 0–18 µm at 140 V, 19.4 µm at 150 V).
pub const SEED1_AMPLIFICATION: f64 = 5.6;

impl PiezoStageParams {
    /// Seed-1 defaults: 10 kHz control, 1 nm sensor, a semi-bipolar −30…150 V amplifier with a
    /// 16-bit DAC (180 V / 65 535 per count), the identified
    /// Bouc–Wen set, and PI gains for the nominal 800 Hz / ζ = 0.05 stage (integral crossover
    /// `ki·gain` = 150 rad/s, a gain margin of 3.4 against the resonance).
    ///
    /// Why −30 V: after one cycle the Bouc–Wen stage keeps a remanent displacement (≈ 18 µm at
    /// 0 V for this set), so the seed trajectory's 0 µm valleys need a negative drive, as on
    /// semi-bipolar piezo amplifiers (−30…+130/150 V are the usual ranges).
    pub fn seed1(feedforward: bool) -> Self {
        let gain = SEED1_D_M_PER_V as f32 * SEED1_AMPLIFICATION as f32;
        let axis = PiezoAxisParams {
            kp_v_per_m: 0.1 / gain,
            ki_v_per_m_s: 150.0 / gain,
            u_min_v: -30.0,
            u_max_v: 150.0,
            u_safe_v: 0.0,
            gain_m_per_v: gain,
            bouc_wen: BoucWenParams::SEED1,
        };
        Self {
            dt_s: 1e-4,
            feedforward,
            sensor_lsb_m: 1e-9,
            dac_lsb_v: 180.0 / 65535.0,
            axes: [axis, axis],
        }
    }

    /// Check every field: finite, positive where it must be, limits ordered, and the fixed-point
    /// ranges of the firmware respected ([`limits`]). Returns the first offending field.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check(self.dt_s > 0.0 && self.dt_s <= 1.0, "dt_s", self.dt_s)?;
        check(
            self.sensor_lsb_m > 0.0 && self.sensor_lsb_m <= 1e-3,
            "sensor_lsb_m",
            self.sensor_lsb_m,
        )?;
        check(self.dac_lsb_v <= 1.0, "dac_lsb_v", self.dac_lsb_v)?;
        for (i, a) in self.axes.iter().enumerate() {
            let name = |field: &'static str| -> &'static str { axis_field(i, field) };
            check_fixed_point_pi(
                (a.kp_v_per_m, name("kp_v_per_m")),
                (a.ki_v_per_m_s, name("ki_v_per_m_s")),
                self.dt_s,
                self.sensor_lsb_m,
            )?;
            check_fixed_point_drive(
                (a.u_min_v, name("u_min_v")),
                (a.u_max_v, name("u_max_v")),
                (self.dac_lsb_v, "dac_lsb_v"),
            )?;
            // The inverse integrates a drive step in sub-steps: a wider span is refused.
            check(
                !self.feedforward || a.u_max_v - a.u_min_v <= MAX_BOUC_WEN_SPAN_V,
                name("u_max_v"),
                a.u_max_v,
            )?;
            check(
                a.u_safe_v >= a.u_min_v && a.u_safe_v <= a.u_max_v,
                name("u_safe_v"),
                a.u_safe_v,
            )?;
            check(
                a.gain_m_per_v > 0.0
                    && f64::from(self.sensor_lsb_m) / f64::from(a.gain_m_per_v)
                        < MAX_BOUC_WEN_V_PER_COUNT,
                name("gain_m_per_v"),
                a.gain_m_per_v,
            )?;
            let bw = &a.bouc_wen;
            check(
                bw.alpha >= 0.0 && bw.alpha < MAX_BOUC_WEN_ALPHA,
                name("bouc_wen.alpha"),
                bw.alpha,
            )?;
            check(
                bw.beta_per_v > bw.gamma_per_v.abs()
                    && f64::from(bw.beta_per_v) + f64::from(bw.gamma_per_v.abs())
                        < MAX_BOUC_WEN_RESTORING_PER_V
                    && bw.h_bound_v() < MAX_BOUC_WEN_H_V,
                name("bouc_wen.beta_per_v"),
                bw.beta_per_v,
            )?;
            check(true, name("bouc_wen.gamma_per_v"), bw.gamma_per_v)?;
        }
        Ok(())
    }
}

/// The static path of an axis field, for error reports: `axes[0].kp_v_per_m`. Fields not listed
/// come back unchanged.
pub fn axis_field(axis: usize, field: &'static str) -> &'static str {
    macro_rules! paths {
        ($($f:literal),*) => {
            match (axis, field) {
                $((0, $f) => concat!("axes[0].", $f), (_, $f) => concat!("axes[1].", $f),)*
                _ => field,
            }
        };
    }
    paths!(
        "kp_v_per_m",
        "ki_v_per_m_s",
        "u_min_v",
        "u_max_v",
        "u_safe_v",
        "gain_m_per_v",
        "bouc_wen.alpha",
        "bouc_wen.beta_per_v",
        "bouc_wen.gamma_per_v"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed1_is_valid_and_matches_the_seed_loop() {
        let p = PiezoStageParams::seed1(true);
        assert_eq!(p.validate(), Ok(()));
        let bw = p.axes[0].bouc_wen;
        // First ascent 0 → 150 V in 1 mV steps.
        let (mut h, mut x140) = (0.0f64, 0.0);
        for k in 1..=150_000 {
            let du = 1e-3;
            h += bw.alpha as f64 * du
                - du * (bw.beta_per_v as f64 * h + bw.gamma_per_v as f64 * h.abs());
            if k == 140_000 {
                x140 = SEED1_D_M_PER_V * (140.0 - h);
            }
        }
        assert!((x140 - 18e-6).abs() < 0.1e-6, "stack at 140 V: {x140}");
        let stage = p.axes[0].gain_m_per_v as f64 * (150.0 - h);
        assert!(stage >= 100e-6, "stage at 150 V: {stage}");
        // Monotone loop: reversal slope 1 − 2αβ/(β+γ) > 0.
        let (a, b, g) = (bw.alpha, bw.beta_per_v, bw.gamma_per_v);
        assert!(1.0 - 2.0 * a * b / (b + g) > 0.1);
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = PiezoStageParams::seed1(true);
        p.axes[1].kp_v_per_m = f32::NAN;
        let err = p.validate().unwrap_err();
        assert_eq!(err.field, "axes[1].kp_v_per_m");
        let mut p = PiezoStageParams::seed1(true);
        p.axes[0].u_max_v = -40.0;
        assert_eq!(p.validate().unwrap_err().field, "axes[0].u_max_v");
        let mut p = PiezoStageParams::seed1(false);
        p.dt_s = 0.0;
        assert_eq!(p.validate().unwrap_err().field, "dt_s");
    }
}
