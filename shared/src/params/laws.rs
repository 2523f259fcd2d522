//! Parameters of the control laws beyond the seed-1 stage: PID, fuzzy self-tuning PID, sliding
//! mode, the Prandtl–Ishlinskii inverse feedforward, the inner–outer cascade and the two-link
//! arm's task-space laws with their friction compensators. SI units throughout; a field's unit is in its name or doc comment.
//!
//! The single-loop laws read channel 0 of a Sensor frame (`y`, `r`) and drive channel 0 of the
//! Actuate frame; their measured quantity may be anything (metres, degrees, radians), called
//! "the output unit" below, and their drive anything (volts, percent of stroke), "the drive unit".

use super::limits::{
    MAX_DRIVE_COUNTS, MAX_FIXED_POINT_DRIVE_V, MAX_PI_KI_DT_V_PER_COUNT, MAX_PI_KP_V_PER_COUNT,
    MAX_PI_SPAN_V, MAX_PLAY_INVERSE_THRESHOLD_COUNTS, MAX_PLAY_INVERSE_V_PER_COUNT,
    MIN_FIXED_POINT_DAC_LSB_V, MIN_FIXED_POINT_SPAN_V,
};
use super::InvalidParam;
use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

/// Most play operators of a Prandtl–Ishlinskii model carried by a Configure frame.
pub const MAX_PLAY_OPERATORS: usize = 12;

/// Check one field: `ok` and a finite `value`, or the field's name and value. Not inlined:
/// configuration is no hot path, and the MCU flash is small.
#[inline(never)]
pub(crate) fn check(ok: bool, field: &'static str, value: f32) -> Result<(), InvalidParam> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(InvalidParam { field, value })
    }
}

/// The drive limits of a fixed-point law: within [`MAX_FIXED_POINT_DRIVE_V`], their span from
/// [`MIN_FIXED_POINT_SPAN_V`] to [`MAX_PI_SPAN_V`] (reported as the upper limit), and a DAC count
/// of more than [`MIN_FIXED_POINT_DAC_LSB_V`]. Fields are `(value, path)`.
pub(crate) fn check_fixed_point_drive(
    (u_min, u_min_field): (f32, &'static str),
    (u_max, u_max_field): (f32, &'static str),
    (dac_lsb, dac_lsb_field): (f32, &'static str),
) -> Result<(), InvalidParam> {
    check(dac_lsb > MIN_FIXED_POINT_DAC_LSB_V, dac_lsb_field, dac_lsb)?;
    check(u_min.abs() <= MAX_FIXED_POINT_DRIVE_V, u_min_field, u_min)?;
    let span = f64::from(u_max) - f64::from(u_min);
    check(
        u_max.abs() <= MAX_FIXED_POINT_DRIVE_V
            && span >= f64::from(MIN_FIXED_POINT_SPAN_V)
            && span <= f64::from(MAX_PI_SPAN_V),
        u_max_field,
        u_max,
    )
}

/// The gains of a fixed-point PI per sensor count: `kp·sensor_lsb` below
/// [`MAX_PI_KP_V_PER_COUNT`] and `ki·dt·sensor_lsb` below [`MAX_PI_KI_DT_V_PER_COUNT`], both not
/// negative. Fields are `(value, path)`.
pub(crate) fn check_fixed_point_pi(
    (kp, kp_field): (f32, &'static str),
    (ki, ki_field): (f32, &'static str),
    dt_s: f32,
    sensor_lsb: f32,
) -> Result<(), InvalidParam> {
    let lsb = f64::from(sensor_lsb);
    check(
        kp >= 0.0 && f64::from(kp) * lsb < MAX_PI_KP_V_PER_COUNT,
        kp_field,
        kp,
    )?;
    check(
        ki >= 0.0 && f64::from(ki) * f64::from(dt_s) * lsb < MAX_PI_KI_DT_V_PER_COUNT,
        ki_field,
        ki,
    )
}

/// Check that `value` is finite and not negative.
fn non_negative(field: &'static str, value: f32) -> Result<(), InvalidParam> {
    check(value >= 0.0, field, value)
}

/// Sample period, scales and drive limits of a single-input single-output loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct LoopIo {
    /// Control period, in s.
    pub dt_s: f32,
    /// One sensor count, in the output unit.
    pub sensor_lsb: f32,
    /// One DAC count, in the drive unit.
    pub dac_lsb: f32,
    /// Lowest drive, in the drive unit.
    pub u_min: f32,
    /// Highest drive, in the drive unit.
    pub u_max: f32,
    /// Drive in failsafe, in the drive unit (within the limits).
    pub u_safe: f32,
}

impl LoopIo {
    /// A lab loop: 1 kHz, 1 µm counts, a 1 mV DAC, −5…10 V, 0 V in failsafe.
    pub const LAB_1KHZ: LoopIo = LoopIo {
        dt_s: 1e-3,
        sensor_lsb: 1e-6,
        dac_lsb: 1e-3,
        u_min: -5.0,
        u_max: 10.0,
        u_safe: 0.0,
    };

    /// The seed-5 actuator's loop: 10 kHz, 0.1 µm counts, a semi-bipolar −30…150 V drive in
    /// 16-bit counts (as the seed-1 stage: the valleys after a cycle need a negative drive).
    pub const PIEZO_10KHZ: LoopIo = LoopIo {
        dt_s: 1e-4,
        sensor_lsb: 1e-7,
        dac_lsb: 180.0 / 65_535.0,
        u_min: -30.0,
        u_max: 150.0,
        u_safe: 0.0,
    };

    /// Check every field (reported as `io.FIELD`).
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check(self.dt_s > 0.0 && self.dt_s <= 1.0, "io.dt_s", self.dt_s)?;
        check(self.sensor_lsb > 0.0, "io.sensor_lsb", self.sensor_lsb)?;
        check(self.dac_lsb > 0.0, "io.dac_lsb", self.dac_lsb)?;
        // Drive limits in DAC counts must fit an i32 (the Actuate channel).
        let counts = |v: f32| (v / self.dac_lsb).abs() < MAX_DRIVE_COUNTS;
        check(counts(self.u_min), "io.u_min", self.u_min)?;
        check(
            self.u_max > self.u_min && counts(self.u_max),
            "io.u_max",
            self.u_max,
        )?;
        check(
            self.u_safe >= self.u_min && self.u_safe <= self.u_max,
            "io.u_safe",
            self.u_safe,
        )
    }
}

/// PID on one loop: `u = kp·e + ki·∫e dt − kd·ẏ_f`, with `e = r − y`, the derivative taken on
/// the measurement through a first-order filter `ẏ_f = ẏ/(1 + tf·s)`, conditional-integration
/// anti-windup and output limits. The gains share one sign: all ≥ 0 (direct acting), or all ≤ 0
/// (reverse acting, for a plant whose output falls as the drive rises, such as the seed-4 trim
/// under a stern interceptor).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct PidParams {
    /// Period, scales and limits.
    pub io: LoopIo,
    /// Proportional gain, drive unit per output unit.
    pub kp: f32,
    /// Integral gain, drive unit per (output unit·s).
    pub ki_per_s: f32,
    /// Derivative gain, drive unit·s per output unit.
    pub kd_s: f32,
    /// Time constant of the derivative filter, in s (0: no filter).
    pub derivative_filter_s: f32,
}

impl PidParams {
    /// Check every field; the first offending one is reported.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        self.io.validate()?;
        check(true, "kp", self.kp)?;
        // The sign of kp (or of the first non-zero gain) sets the action; the others follow it.
        let reverse = self.kp < 0.0 || (self.kp == 0.0 && self.ki_per_s < 0.0);
        for (field, gain) in [("ki_per_s", self.ki_per_s), ("kd_s", self.kd_s)] {
            let same_sign = if reverse { gain <= 0.0 } else { gain >= 0.0 };
            check(same_sign, field, gain)?;
        }
        non_negative("derivative_filter_s", self.derivative_filter_s)
    }
}

/// Fuzzy self-tuning PID (seed 5): the PID `u = Kp·(e + (1/Ti)·∫e dt − Td·ẏ_f)` whose gains are
/// `Kp = kp0 + dkp·ΔKp`, `Ti = ti0 + dti·ΔTi`, `Td = td0 + dtd·ΔTd`, where ΔKp, ΔTi, ΔTd ∈ [−3, 3]
/// come from the seed's three 7×7 rule tables with inputs `e·e_scale` and `ė·ec_scale`, both
/// clamped to [−3, 3].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct FuzzyPidParams {
    /// Period, scales and limits.
    pub io: LoopIo,
    /// Base proportional gain Kp, drive unit per output unit.
    pub kp0: f32,
    /// Base integral time Ti, in s.
    pub ti0_s: f32,
    /// Base derivative time Td, in s.
    pub td0_s: f32,
    /// Error → fuzzy domain, per output unit.
    pub e_scale: f32,
    /// Error rate → fuzzy domain, s per output unit.
    pub ec_scale: f32,
    /// Kp change per unit of ΔKp, drive unit per output unit.
    pub dkp: f32,
    /// Ti change per unit of ΔTi, in s.
    pub dti_s: f32,
    /// Td change per unit of ΔTd, in s.
    pub dtd_s: f32,
    /// Time constant of the derivative filter, in s (0: no filter).
    pub derivative_filter_s: f32,
}

impl FuzzyPidParams {
    /// The seed-5 base gains Kp = 0.2, Ti = 80 s, Td = 0.055 s on `io`, with inputs scaled so
    /// that a unit error and a unit-per-30-ms rate fill the domain's ±3, and each gain moving at
    /// most ±30 % of its base over the domain.
    pub fn seed5(io: LoopIo) -> Self {
        Self {
            io,
            kp0: 0.2,
            ti0_s: 80.0,
            td0_s: 0.055,
            e_scale: 3.0,
            ec_scale: 0.09,
            dkp: 0.02,
            dti_s: 8.0,
            dtd_s: 0.0055,
            derivative_filter_s: 0.0,
        }
    }

    /// Check every field; the gains must stay positive over the whole fuzzy domain.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        self.io.validate()?;
        check(self.kp0 - 3.0 * self.dkp.abs() >= 0.0, "kp0", self.kp0)?;
        check(self.dkp.is_finite(), "dkp", self.dkp)?;
        check(
            self.ti0_s - 3.0 * self.dti_s.abs() > 0.0,
            "ti0_s",
            self.ti0_s,
        )?;
        check(self.dti_s.is_finite(), "dti_s", self.dti_s)?;
        check(
            self.td0_s - 3.0 * self.dtd_s.abs() >= 0.0,
            "td0_s",
            self.td0_s,
        )?;
        check(self.dtd_s.is_finite(), "dtd_s", self.dtd_s)?;
        non_negative("e_scale", self.e_scale)?;
        non_negative("ec_scale", self.ec_scale)?;
        non_negative("derivative_filter_s", self.derivative_filter_s)
    }
}

/// Second-order model of a plant, `ÿ = −a0·y − a1·ẏ + b·u + c`, for a sliding-mode law's
/// equivalent control.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct SecondOrderModel {
    /// Stiffness term a0, in 1/s².
    pub a0_per_s2: f32,
    /// Damping term a1, in 1/s.
    pub a1_per_s: f32,
    /// Input gain b, output unit/s² per drive unit (nonzero).
    pub b: f32,
    /// Constant acceleration c, output unit/s².
    pub c: f32,
}

/// Sliding mode (seed 4, any second-order plant): with the tracking error `x̃ = y − r`, the
/// surface `s = x̃̇ + λ·x̃ + λi·∫x̃ dt` and `u = u_eq − K·sat(s/φ)`, where
/// `u_eq = (a0·y + a1·ẏ − c + r̈ − λ·x̃̇ − λi·x̃)/b` makes `ṡ = 0` on the model and `sat` is the
/// unit saturation (boundary layer φ). Drive clamped to the limits (0–100 % for the seed's
/// interceptor).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct SlidingModeParams {
    /// Period, scales and limits.
    pub io: LoopIo,
    /// Surface slope λ, in 1/s.
    pub lambda_per_s: f32,
    /// Integral term λi of the surface, in 1/s² (0: none).
    pub lambda_i_per_s2: f32,
    /// Switching gain K, in the drive unit, multiplied by `sign(b)` so that it always opposes s.
    pub k: f32,
    /// Boundary layer φ, output unit/s.
    pub boundary_layer: f32,
    /// Model used by the equivalent control.
    pub model: SecondOrderModel,
    /// Time constant of the filter on ẏ, ṙ and r̈, in s (0: no filter).
    pub derivative_filter_s: f32,
}

impl SlidingModeParams {
    /// Check every field; the first offending one is reported.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        self.io.validate()?;
        non_negative("lambda_per_s", self.lambda_per_s)?;
        non_negative("lambda_i_per_s2", self.lambda_i_per_s2)?;
        non_negative("k", self.k)?;
        check(
            self.boundary_layer > 0.0,
            "boundary_layer",
            self.boundary_layer,
        )?;
        let m = &self.model;
        check(m.a0_per_s2.is_finite(), "model.a0_per_s2", m.a0_per_s2)?;
        check(m.a1_per_s.is_finite(), "model.a1_per_s", m.a1_per_s)?;
        check(m.b != 0.0, "model.b", m.b)?;
        check(m.c.is_finite(), "model.c", m.c)?;
        non_negative("derivative_filter_s", self.derivative_filter_s)
    }
}

/// A Prandtl–Ishlinskii hysteresis model (seed 5), voltage → displacement:
/// `x = Σ w_i·p_i`, each play operator `p_i = max(u − r_i, min(u + r_i, p_i(t − T)))`.
/// Thresholds ascending from `r_0 = 0` (the linear part); every partial sum `w_0 + … + w_i`
/// positive (a monotone loop, hence an exact inverse).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct PrandtlIshlinskiiModel {
    /// Thresholds r_i, in V.
    pub thresholds_v: heapless::Vec<f32, MAX_PLAY_OPERATORS>,
    /// Weights w_i, in m/V.
    pub weights_m_per_v: heapless::Vec<f32, MAX_PLAY_OPERATORS>,
}

/// Thresholds, weights and count of a Prandtl–Ishlinskii model in SI units (V, m/V) or of its
/// inverse (m, V/m), in `f32` as the MCU's FPU computes them.
pub type PlayOperatorsSi = ([f32; MAX_PLAY_OPERATORS], [f32; MAX_PLAY_OPERATORS], usize);

impl PrandtlIshlinskiiModel {
    /// The model's thresholds and weights.
    pub fn operators(&self) -> PlayOperatorsSi {
        let mut r = [0.0; MAX_PLAY_OPERATORS];
        let mut w = [0.0; MAX_PLAY_OPERATORS];
        let len = self.thresholds_v.len().min(self.weights_m_per_v.len());
        for ((rs, ws), (&ri, &wi)) in r
            .iter_mut()
            .zip(w.iter_mut())
            .zip(self.thresholds_v.iter().zip(self.weights_m_per_v.iter()))
        {
            (*rs, *ws) = (ri, wi);
        }
        (r, w, len)
    }

    /// Kuhnen's analytical inverse (of a validated model: `r_0 = 0`, partial sums > 0), again a
    /// Prandtl–Ishlinskii model, displacement → voltage: thresholds `r'_i = Σ_{j≤i} w_j·(r_i −
    /// r_j)` in m and weights `w'_0 = 1/w_0`, `w'_i = −w_i/(S_i·S_{i−1})` in V/m, with the partial
    /// sums `S_i = w_0 + … + w_i`.
    pub fn inverse_operators(&self) -> PlayOperatorsSi {
        let (r, w, len) = self.operators();
        let mut r_inv = [0.0; MAX_PLAY_OPERATORS];
        let mut w_inv = [0.0; MAX_PLAY_OPERATORS];
        let mut sum_prev = 0.0;
        for i in 0..len {
            let (ri, wi) = (
                r.get(i).copied().unwrap_or(0.0),
                w.get(i).copied().unwrap_or(0.0),
            );
            let shifted: f32 = (0..=i)
                .map(|j| w.get(j).copied().unwrap_or(0.0) * (ri - r.get(j).copied().unwrap_or(0.0)))
                .sum();
            let sum = sum_prev + wi;
            if let (Some(rs), Some(ws)) = (r_inv.get_mut(i), w_inv.get_mut(i)) {
                *rs = shifted;
                *ws = if i == 0 {
                    1.0 / wi
                } else {
                    -wi / (sum * sum_prev)
                };
            }
            sum_prev = sum;
        }
        (r_inv, w_inv, len)
    }

    /// Check the model: as many weights as thresholds (at least one), `r_0 = 0`, thresholds
    /// ascending up to [`MAX_FIXED_POINT_DRIVE_V`], partial weight sums positive.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let n = self.thresholds_v.len();
        check(
            n > 0 && self.weights_m_per_v.len() == n,
            "model.weights_m_per_v",
            self.weights_m_per_v.len() as f32,
        )?;
        let mut previous = 0.0f32;
        let mut sum = 0.0f32;
        for (i, (&r, &w)) in self
            .thresholds_v
            .iter()
            .zip(self.weights_m_per_v.iter())
            .enumerate()
        {
            let ordered = if i == 0 { r == 0.0 } else { r > previous };
            check(
                ordered && r <= MAX_FIXED_POINT_DRIVE_V,
                "model.thresholds_v",
                r,
            )?;
            sum += w;
            check(sum > 0.0 && w.is_finite(), "model.weights_m_per_v", w)?;
            previous = r;
        }
        Ok(())
    }
}

/// Prandtl–Ishlinskii inverse feedforward plus PI feedback (seed 5), in fixed point on one axis:
/// `u = Γ⁻¹[x_d] + kp·e + ki·∫e dt`, the analytical inverse `Γ⁻¹` of the model, in volts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct PrandtlIshlinskiiParams {
    /// Period, scales (output unit m, drive unit V) and limits (within the fixed-point ones of
    /// [`crate::params::limits`]).
    pub io: LoopIo,
    /// Proportional gain, V/m.
    pub kp_v_per_m: f32,
    /// Integral gain, V/(m·s).
    pub ki_v_per_m_s: f32,
    /// The hysteresis model whose inverse gives the feedforward.
    pub model: PrandtlIshlinskiiModel,
}

impl PrandtlIshlinskiiParams {
    /// Check every field, with the limits of the firmware's fixed point
    /// ([`crate::params::limits`]); the first offending one is reported.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let io = &self.io;
        io.validate()?;
        check_fixed_point_drive(
            (io.u_min, "io.u_min"),
            (io.u_max, "io.u_max"),
            (io.dac_lsb, "io.dac_lsb"),
        )?;
        check_fixed_point_pi(
            (self.kp_v_per_m, "kp_v_per_m"),
            (self.ki_v_per_m_s, "ki_v_per_m_s"),
            io.dt_s,
            io.sensor_lsb,
        )?;
        self.model.validate()?;
        // The inverse, in sensor counts in and Q15.16 volts out, as the firmware builds it.
        let (r_inv, w_inv, len) = self.model.inverse_operators();
        let first = self.model.weights_m_per_v.first().copied().unwrap_or(0.0);
        for (&r, &w) in r_inv.iter().zip(&w_inv).take(len) {
            let threshold = r / io.sensor_lsb;
            check(
                (w * io.sensor_lsb).abs() < MAX_PLAY_INVERSE_V_PER_COUNT
                    && (0.0..MAX_PLAY_INVERSE_THRESHOLD_COUNTS).contains(&threshold),
                "model.weights_m_per_v",
                first,
            )?;
        }
        Ok(())
    }
}

/// Rotor thrust map `thrust = slope·pulse + offset` of a 1-DOF multirotor rig (seed 3: T-motor
/// 2213, `thrust = 1.361·PWM − 257.58` g), two rotors at ±`arm_m` from the pivot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct ThrustMap {
    /// Distance of each rotor from the pivot, in m.
    pub arm_m: f32,
    /// Thrust of each rotor at zero torque, in g.
    pub hover_thrust_g: f32,
    /// Thrust slope, g per µs of PWM.
    pub slope_g_per_us: f32,
    /// Thrust at PWM = 0 µs (the map's intercept), in g.
    pub offset_g: f32,
    /// Lowest PWM pulse (motors idle, also the failsafe pulse), in µs.
    pub pwm_min_us: f32,
    /// Highest PWM pulse, in µs.
    pub pwm_max_us: f32,
}

impl ThrustMap {
    /// The seed-3 rig: T-motor 2213 map, 0.25 m arms, 300 g hover thrust, 1000–2000 µs ESCs.
    /// The seed's PWM is read as µs above the 1000 µs idle pulse (read as the absolute pulse,
    /// the map would give 1.1 kg at idle), so the intercept at a 0 µs pulse is
    /// −257.58 − 1.361·1000 = −1618.58 g.
    pub const SEED3: Self = Self {
        arm_m: 0.25,
        hover_thrust_g: 300.0,
        slope_g_per_us: 1.361,
        offset_g: -1618.58,
        pwm_min_us: 1000.0,
        pwm_max_us: 2000.0,
    };
}

/// What the cascade drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum CascadeOutput {
    /// Channel 0: the torque, in DAC counts of `io.dac_lsb` N·m.
    Torque,
    /// Channels 0 and 1: the PWM pulses of motors 1 and 2, in DAC counts of `io.dac_lsb` µs;
    /// the rig turns by `l·(T2 − T1)`, so motor 2 adds thrust for positive torque and motor 1
    /// removes it.
    DifferentialThrust(ThrustMap),
}

/// Inner–outer cascade (seed 3): an inner PD stabilises the plant,
/// `τ = kp_in·(v − θ) − kd_in·θ̇_f`, and an outer PI designed on the identified inner loop sets
/// its reference, `v = kp_out·e + ki_out·∫e dt` with `e = r − θ`, `|v| ≤ v_max`. With the outer
/// loop off the inner loop runs alone on `v = r` (within `±v_max`): the seed's configuration for
/// identifying the inner loop in the loop and its "inner controller alone". Channel 0 of a
/// Sensor frame carries θ and its reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct CascadeParams {
    /// Period, scales (output unit rad, drive unit N·m) and torque limits.
    pub io: LoopIo,
    /// Inner proportional gain, N·m/rad.
    pub inner_kp: f32,
    /// Inner derivative gain, N·m·s/rad.
    pub inner_kd_s: f32,
    /// Outer proportional gain (rad of inner reference per rad of error).
    pub outer_kp: f32,
    /// Outer integral gain, 1/s.
    pub outer_ki_per_s: f32,
    /// The outer PI sets the inner reference; `false`: the inner loop alone on `v = r` (the
    /// outer gains are then not used).
    pub outer_loop: bool,
    /// Bound of the inner loop's reference v, in rad.
    pub inner_reference_limit: f32,
    /// Time constant of the filter on θ̇, in s (0: no filter).
    pub derivative_filter_s: f32,
    /// Torque output or rotor PWM pulses.
    pub output: CascadeOutput,
}

impl CascadeParams {
    /// Check every field; the first offending one is reported.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        self.io.validate()?;
        non_negative("inner_kp", self.inner_kp)?;
        non_negative("inner_kd_s", self.inner_kd_s)?;
        non_negative("outer_kp", self.outer_kp)?;
        non_negative("outer_ki_per_s", self.outer_ki_per_s)?;
        check(
            self.inner_reference_limit > 0.0,
            "inner_reference_limit",
            self.inner_reference_limit,
        )?;
        non_negative("derivative_filter_s", self.derivative_filter_s)?;
        if let CascadeOutput::DifferentialThrust(m) = &self.output {
            check(m.arm_m > 0.0, "output.arm_m", m.arm_m)?;
            non_negative("output.hover_thrust_g", m.hover_thrust_g)?;
            check(
                m.slope_g_per_us > 0.0,
                "output.slope_g_per_us",
                m.slope_g_per_us,
            )?;
            check(m.offset_g.is_finite(), "output.offset_g", m.offset_g)?;
            let counts = |v: f32| (v / self.io.dac_lsb).abs() < MAX_DRIVE_COUNTS;
            check(counts(m.pwm_min_us), "output.pwm_min_us", m.pwm_min_us)?;
            check(
                m.pwm_max_us > m.pwm_min_us && counts(m.pwm_max_us),
                "output.pwm_max_us",
                m.pwm_max_us,
            )?;
        }
        Ok(())
    }
}

/// Most Gaussian centres of an RBF friction compensator, per joint.
pub const MAX_RBF_CENTRES: usize = 25;

/// A planar two-link arm: link lengths, masses, centres of mass and inertias (seed 2; the seed's
/// own values are not legible, [`TwoLinkArm::LAB`] is a small lab arm).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct TwoLinkArm {
    /// Link lengths l1, l2, in m.
    pub length_m: [f32; 2],
    /// Link masses, in kg.
    pub mass_kg: [f32; 2],
    /// Distance of each link's centre of mass from its joint, in m.
    pub com_m: [f32; 2],
    /// Inertia of each link about its centre of mass, in kg·m².
    pub inertia_kg_m2: [f32; 2],
    /// Gravity along −y of the arm's plane, in m/s² (0: a horizontal arm).
    pub gravity_m_s2: f32,
}

impl TwoLinkArm {
    /// A small lab arm: 0.2 m aluminium links of 0.3 / 0.2 kg, horizontal.
    pub const LAB: Self = Self {
        length_m: [0.2, 0.2],
        mass_kg: [0.3, 0.2],
        com_m: [0.1, 0.1],
        inertia_kg_m2: [1.0e-3, 6.7e-4],
        gravity_m_s2: 0.0,
    };
}

/// LuGre joint friction (seed 2): `g(ω) = Fc + (Fs − Fc)·exp(−(ω/ωs)²)`,
/// `ż = ω − σ0·|ω|·z/g(ω)`, `τ_f = σ0·z + σ1·ż + σ2·ω`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct LuGreParams {
    /// Coulomb level Fc, in N·m.
    pub fc_nm: f32,
    /// Static (stiction) level Fs, in N·m.
    pub fs_nm: f32,
    /// Stribeck velocity ωs, in rad/s.
    pub stribeck_rad_s: f32,
    /// Bristle stiffness σ0, in N·m/rad.
    pub sigma0_nm_per_rad: f32,
    /// Bristle damping σ1, in N·m·s/rad.
    pub sigma1_nm_s_per_rad: f32,
    /// Viscous coefficient σ2, in N·m·s/rad.
    pub sigma2_nm_s_per_rad: f32,
}

impl LuGreParams {
    /// The seed-2 set identified by the Cuttlefish algorithm: Fc 0.073, Fs 0.08, ωs 0.005,
    /// σ2 0.22, σ0 3.13, σ1 0.651.
    pub const SEED2_CFA: Self = Self {
        fc_nm: 0.073,
        fs_nm: 0.08,
        stribeck_rad_s: 0.005,
        sigma0_nm_per_rad: 3.13,
        sigma1_nm_s_per_rad: 0.651,
        sigma2_nm_s_per_rad: 0.22,
    };

    fn validate(&self) -> Result<(), InvalidParam> {
        check(self.fc_nm > 0.0, "friction.fc_nm", self.fc_nm)?;
        check(self.fs_nm >= self.fc_nm, "friction.fs_nm", self.fs_nm)?;
        check(
            self.stribeck_rad_s > 0.0,
            "friction.stribeck_rad_s",
            self.stribeck_rad_s,
        )?;
        check(
            self.sigma0_nm_per_rad > 0.0,
            "friction.sigma0_nm_per_rad",
            self.sigma0_nm_per_rad,
        )?;
        non_negative("friction.sigma1_nm_s_per_rad", self.sigma1_nm_s_per_rad)?;
        non_negative("friction.sigma2_nm_s_per_rad", self.sigma2_nm_s_per_rad)
    }
}

/// Adaptive RBF-network friction compensator (seed 2), per joint: `f = Wᵀφ(ω)`, Gaussian
/// `φ_j = exp(−(ω − μ_j)²/σ²)` with the centres μ_j spread evenly over `±omega_max`, weights
/// adapted online `Ẇ = Γ·(φ·s − κ·W)` with the joint's tracking signal `s = Jᵀ(ė + λ·e)` and kept
/// within `±weight_limit`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct RbfParams {
    /// Centres per joint (2 … 25).
    pub centres: u8,
    /// Outermost centre, in rad/s.
    pub omega_max_rad_s: f32,
    /// Width σ of every Gaussian, in rad/s.
    pub width_rad_s: f32,
    /// Adaptation gain Γ, N·m per (N·s) of tracking signal, per s.
    pub gain: f32,
    /// Leakage κ (σ-modification), in N (0: none).
    pub leakage: f32,
    /// Bound of every weight, in N·m.
    pub weight_limit_nm: f32,
    /// λ of the tracking signal, in 1/s.
    pub lambda_per_s: f32,
}

impl RbfParams {
    /// The lab arm's compensator: 25 centres per joint over ±3 rad/s, σ = 0.25 rad/s, Γ = 2, no
    /// leakage, weights within ±0.2 N·m, λ = 20 /s.
    pub const LAB_ARM: RbfParams = RbfParams {
        centres: 25,
        omega_max_rad_s: 3.0,
        width_rad_s: 0.25,
        gain: 2.0,
        leakage: 0.0,
        weight_limit_nm: 0.2,
        lambda_per_s: 20.0,
    };

    fn validate(&self) -> Result<(), InvalidParam> {
        let n = self.centres as usize;
        check(
            (2..=MAX_RBF_CENTRES).contains(&n),
            "friction.centres",
            n as f32,
        )?;
        check(
            self.omega_max_rad_s > 0.0,
            "friction.omega_max_rad_s",
            self.omega_max_rad_s,
        )?;
        check(
            self.width_rad_s > 0.0,
            "friction.width_rad_s",
            self.width_rad_s,
        )?;
        non_negative("friction.gain", self.gain)?;
        non_negative("friction.leakage", self.leakage)?;
        check(
            self.weight_limit_nm > 0.0,
            "friction.weight_limit_nm",
            self.weight_limit_nm,
        )?;
        non_negative("friction.lambda_per_s", self.lambda_per_s)
    }
}

/// The task-space law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum TaskSpaceLaw {
    /// Transpose Jacobian: `τ = Jᵀ(Kp·e + Kd·ė)`.
    TransposeJacobian,
    /// Modified transpose Jacobian: `τ = Jᵀ(Kp·e + Kd·ė) + k∘τ(t − Δt)`, with
    /// `k_i = k_max·exp(−(|e_i|/e_max,i + |ė_i|/ė_max,i))` and `τ(t − Δt)` the previous step's
    /// task-space torque.
    ModifiedTransposeJacobian {
        /// Error scale e_max per task coordinate, in m.
        e_max_m: [f32; 2],
        /// Error-rate scale ė_max per task coordinate, in m/s.
        e_dot_max_m_s: [f32; 2],
        /// Largest weight of the delayed torque (≤ 1; 1 is the seed's form).
        k_max: f32,
    },
    /// Computed torque: `τ = H(θ)·J⁻¹(ẍd + Kd·ė + Kp·e − J̇θ̇) + C(θ, θ̇)·θ̇ + G(θ)`.
    ComputedTorque,
}

/// Joint friction compensation added to the task-space torque.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
pub enum FrictionCompensation {
    /// None.
    None,
    /// LuGre model-based, the same model on both joints.
    LuGre(LuGreParams),
    /// Adaptive RBF network.
    Rbf(RbfParams),
}

/// Task-space control of a two-link arm (seed 2). Sensor channels 0 and 1: joint angles θ1, θ2
/// (`y`) and the desired end-effector position xd, yd (`r`); Actuate channels 0 and 1: the joint
/// torques. Errors `e = xd − x(θ)` in task space; rates by filtered backward differences.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct TaskSpaceParams {
    /// Control period, in s.
    pub dt_s: f32,
    /// One joint-angle count, in rad.
    pub joint_lsb_rad: f32,
    /// One task-space reference count, in m.
    pub task_lsb_m: f32,
    /// One torque count, in N·m.
    pub torque_lsb_nm: f32,
    /// Torque limit of each joint (symmetric), in N·m; the failsafe torque is 0.
    pub torque_limit_nm: f32,
    /// Task-space stiffness Kp per coordinate, in N/m (computed torque: an acceleration gain,
    /// in 1/s²).
    pub kp_n_per_m: [f32; 2],
    /// Task-space damping Kd per coordinate, in N·s/m (computed torque: in 1/s).
    pub kd_n_s_per_m: [f32; 2],
    /// Time constant of the rate filters, in s (0: none).
    pub derivative_filter_s: f32,
    /// The arm (computed torque's model; kinematics of all laws).
    pub arm: TwoLinkArm,
    /// Which law.
    pub law: TaskSpaceLaw,
    /// Which friction compensator.
    pub friction: FrictionCompensation,
}

impl TaskSpaceParams {
    /// `law` and `friction` on [`TwoLinkArm::LAB`] at 1 kHz: 1e-5 rad joint counts, 1 µm
    /// reference counts, ±1 N·m in 1e-5 N·m counts, Kp 400 N/m, Kd 8 N·s/m, 2 ms rate filters.
    pub fn lab_arm(law: TaskSpaceLaw, friction: FrictionCompensation) -> Self {
        Self {
            dt_s: 1e-3,
            joint_lsb_rad: 1e-5,
            task_lsb_m: 1e-6,
            torque_lsb_nm: 1e-5,
            torque_limit_nm: 1.0,
            kp_n_per_m: [400.0, 400.0],
            kd_n_s_per_m: [8.0, 8.0],
            derivative_filter_s: 2e-3,
            arm: TwoLinkArm::LAB,
            law,
            friction,
        }
    }

    /// Check every field; the first offending one is reported.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check(self.dt_s > 0.0 && self.dt_s <= 1.0, "dt_s", self.dt_s)?;
        check(
            self.joint_lsb_rad > 0.0,
            "joint_lsb_rad",
            self.joint_lsb_rad,
        )?;
        check(self.task_lsb_m > 0.0, "task_lsb_m", self.task_lsb_m)?;
        check(
            self.torque_lsb_nm > 0.0,
            "torque_lsb_nm",
            self.torque_lsb_nm,
        )?;
        check(
            self.torque_limit_nm > 0.0
                && self.torque_limit_nm / self.torque_lsb_nm < MAX_DRIVE_COUNTS,
            "torque_limit_nm",
            self.torque_limit_nm,
        )?;
        for (&kp, &kd) in self.kp_n_per_m.iter().zip(&self.kd_n_s_per_m) {
            non_negative("kp_n_per_m", kp)?;
            non_negative("kd_n_s_per_m", kd)?;
        }
        non_negative("derivative_filter_s", self.derivative_filter_s)?;
        let a = &self.arm;
        for i in 0..2 {
            let at = |v: &[f32; 2]| v.get(i).copied().unwrap_or(f32::NAN);
            check(at(&a.length_m) > 0.0, "arm.length_m", at(&a.length_m))?;
            check(at(&a.mass_kg) >= 0.0, "arm.mass_kg", at(&a.mass_kg))?;
            check(at(&a.com_m) >= 0.0, "arm.com_m", at(&a.com_m))?;
            check(
                at(&a.inertia_kg_m2) >= 0.0,
                "arm.inertia_kg_m2",
                at(&a.inertia_kg_m2),
            )?;
        }
        check(
            a.gravity_m_s2.is_finite(),
            "arm.gravity_m_s2",
            a.gravity_m_s2,
        )?;
        if let TaskSpaceLaw::ModifiedTransposeJacobian {
            e_max_m,
            e_dot_max_m_s,
            k_max,
        } = &self.law
        {
            for (&e, &ed) in e_max_m.iter().zip(e_dot_max_m_s) {
                check(e > 0.0, "law.e_max_m", e)?;
                check(ed > 0.0, "law.e_dot_max_m_s", ed)?;
            }
            check(*k_max >= 0.0 && *k_max <= 1.0, "law.k_max", *k_max)?;
        }
        match &self.friction {
            FrictionCompensation::None => Ok(()),
            FrictionCompensation::LuGre(p) => p.validate(),
            FrictionCompensation::Rbf(p) => p.validate(),
        }
    }
}

/// Hidden neurons of the MLP feedforward (seed 5's BP network).
pub const MLP_HIDDEN: usize = 12;
/// Inputs of the MLP feedforward.
pub const MLP_INPUTS: usize = 3;

/// MLP inverse-model feedforward (seed 5's GA-BP network, 3-12-1): inputs
/// `[r(t), r(t − T), u(t − T)]` (desired displacement now and one period before, in m, and the
/// previous drive, in V), each times its `input_scale`; a log-sigmoid hidden layer
/// `h = 1/(1 + exp(−(W·x + b)))` and a linear output `u = w_out·h + b_out`, in V, clamped to the
/// limits. The weights come from the host (trained there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, MaxSize, Schema)]
#[serde(deny_unknown_fields)]
pub struct MlpParams {
    /// Period, scales (output unit m, drive unit V) and limits.
    pub io: LoopIo,
    /// Scale of each input onto the network's (per m, per m, per V).
    pub input_scale: [f32; MLP_INPUTS],
    /// Hidden weights, row by row (neuron j: elements 3j … 3j + 2).
    pub hidden_weights: heapless::Vec<f32, { MLP_HIDDEN * MLP_INPUTS }>,
    /// Hidden biases.
    pub hidden_biases: heapless::Vec<f32, MLP_HIDDEN>,
    /// Output weights, in V.
    pub output_weights: heapless::Vec<f32, MLP_HIDDEN>,
    /// Output bias, in V.
    pub output_bias: f32,
}

impl MlpParams {
    /// An untrained network on `io`: input scales 2000 /m, 2000 /m, 0.01 /V, weights and biases
    /// uniform in ±1 (output weights ±10 V) from an xorshift sequence started at `seed`
    /// (nonzero), output bias 60 V. A starting point for training, and a stand-in where only
    /// the network's shape matters (its step cost).
    pub fn untrained(io: LoopIo, seed: u32) -> Self {
        let mut state = seed.max(1);
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as f32 / u32::MAX as f32 * 2.0 - 1.0
        };
        Self {
            io,
            input_scale: [2e3, 2e3, 0.01],
            hidden_weights: (0..MLP_HIDDEN * MLP_INPUTS).map(|_| next()).collect(),
            hidden_biases: (0..MLP_HIDDEN).map(|_| next()).collect(),
            output_weights: (0..MLP_HIDDEN).map(|_| 10.0 * next()).collect(),
            output_bias: 60.0,
        }
    }

    /// Check every field: all 61 weights present and finite.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        self.io.validate()?;
        for &v in &self.input_scale {
            check(true, "input_scale", v)?;
        }
        let lengths = [
            (
                self.hidden_weights.len(),
                MLP_HIDDEN * MLP_INPUTS,
                "hidden_weights",
            ),
            (self.hidden_biases.len(), MLP_HIDDEN, "hidden_biases"),
            (self.output_weights.len(), MLP_HIDDEN, "output_weights"),
        ];
        for (len, want, field) in lengths {
            check(len == want, field, len as f32)?;
        }
        for &v in &self.hidden_weights {
            check(true, "hidden_weights", v)?;
        }
        for &v in &self.hidden_biases {
            check(true, "hidden_biases", v)?;
        }
        for &v in &self.output_weights {
            check(true, "output_weights", v)?;
        }
        check(true, "output_bias", self.output_bias)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn io() -> LoopIo {
        LoopIo {
            dt_s: 1e-3,
            sensor_lsb: 1e-6,
            dac_lsb: 1e-3,
            u_min: 0.0,
            u_max: 10.0,
            u_safe: 0.0,
        }
    }

    #[test]
    fn pid_gains_share_one_sign() {
        let direct = PidParams {
            io: io(),
            kp: 2.0,
            ki_per_s: 1.0,
            kd_s: 0.1,
            derivative_filter_s: 0.0,
        };
        assert_eq!(direct.validate(), Ok(()));
        let reverse = PidParams {
            kp: -2.0,
            ki_per_s: -1.0,
            kd_s: 0.0,
            ..direct
        };
        assert_eq!(reverse.validate(), Ok(()));
        let integral_only = PidParams {
            kp: 0.0,
            ki_per_s: -1.0,
            kd_s: -0.5,
            ..direct
        };
        assert_eq!(integral_only.validate(), Ok(()));
        let mixed = PidParams {
            kd_s: 0.1,
            ..reverse
        };
        assert_eq!(mixed.validate().unwrap_err().field, "kd_s");
        let mixed = PidParams {
            ki_per_s: -1.0,
            ..direct
        };
        assert_eq!(mixed.validate().unwrap_err().field, "ki_per_s");
        let nan = PidParams {
            kp: f32::NAN,
            ..direct
        };
        assert_eq!(nan.validate().unwrap_err().field, "kp");
    }

    #[test]
    fn seed5_fuzzy_pid_is_valid_and_bad_fields_are_named() {
        let p = FuzzyPidParams::seed5(io());
        assert_eq!(p.validate(), Ok(()));
        let mut q = p;
        q.dti_s = 30.0;
        assert_eq!(q.validate().unwrap_err().field, "ti0_s");
        let mut q = p;
        q.io.u_safe = 11.0;
        assert_eq!(q.validate().unwrap_err().field, "io.u_safe");
        let mut q = p;
        q.ec_scale = f32::NAN;
        assert_eq!(q.validate().unwrap_err().field, "ec_scale");
    }

    #[test]
    fn play_model_needs_ascending_thresholds_from_zero_and_positive_sums() {
        let vec = |v: &[f32]| heapless::Vec::from_slice(v).unwrap();
        let mut m = PrandtlIshlinskiiModel {
            thresholds_v: vec(&[0.0, 10.0, 20.0]),
            weights_m_per_v: vec(&[1e-7, 5e-8, -2e-8]),
        };
        assert_eq!(m.validate(), Ok(()));
        m.thresholds_v = vec(&[0.0, 20.0, 10.0]);
        assert_eq!(m.validate().unwrap_err().field, "model.thresholds_v");
        m.thresholds_v = vec(&[0.0, 10.0, 20.0]);
        m.weights_m_per_v = vec(&[1e-7, -2e-7, 1e-7]);
        assert_eq!(m.validate().unwrap_err().field, "model.weights_m_per_v");
        m.weights_m_per_v = vec(&[1e-7]);
        assert_eq!(m.validate().unwrap_err().field, "model.weights_m_per_v");
    }

    #[test]
    fn sliding_mode_needs_a_nonzero_input_gain() {
        let p = SlidingModeParams {
            io: io(),
            lambda_per_s: 5.0,
            lambda_i_per_s2: 0.0,
            k: 1.0,
            boundary_layer: 0.1,
            model: SecondOrderModel {
                a0_per_s2: 1.0,
                a1_per_s: 1.0,
                b: 0.0,
                c: 0.0,
            },
            derivative_filter_s: 0.0,
        };
        assert_eq!(p.validate().unwrap_err().field, "model.b");
    }
}
