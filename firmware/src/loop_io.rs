//! Scaling and limits of a single-loop floating-point law: sensor counts of channel 0 in, DAC
//! counts of channel 0 out, the drive clamped to its limits, a non-finite result replaced by the
//! safe drive.

use crate::controller::StepFlags;
use plantlab_shared::params::LoopIo;
use plantlab_shared::Channels;

/// Immutable scales and limits of one loop (from a validated [`LoopIo`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopScale {
    /// Control period, in s.
    pub dt_s: f32,
    /// Lowest drive, in the drive unit.
    pub u_min: f32,
    /// Highest drive, in the drive unit.
    pub u_max: f32,
    /// Bound of an integral term, in the drive unit: the whole drive range away from zero,
    /// `max(|u_min|, |u_max|) + (u_max − u_min)`.
    pub integral_bound: f32,
    sensor_lsb: f32,
    counts_per_drive: f32,
    dac_safe: i32,
}

impl LoopScale {
    /// Scales and limits of `io` (validated by the caller).
    pub fn new(io: &LoopIo) -> Self {
        let counts_per_drive = 1.0 / io.dac_lsb;
        Self {
            dt_s: io.dt_s,
            u_min: io.u_min,
            u_max: io.u_max,
            integral_bound: io.u_max.abs().max(io.u_min.abs()) + (io.u_max - io.u_min),
            sensor_lsb: io.sensor_lsb,
            counts_per_drive,
            dac_safe: to_counts(io.u_safe * counts_per_drive),
        }
    }

    /// Measurement and reference of channel 0, in sensor counts; `None` when a frame has no
    /// channel.
    #[inline]
    pub fn inputs(&self, y: &[i32], r: &[i32]) -> Option<(i32, i32)> {
        match (y.first(), r.first()) {
            (Some(&y), Some(&r)) => Some((y, r)),
            _ => None,
        }
    }

    /// Sensor counts in the output unit.
    #[inline]
    pub fn to_si(&self, counts: i32) -> f32 {
        counts as f32 * self.sensor_lsb
    }

    /// One sensor count, in the output unit.
    pub fn sensor_lsb(&self) -> f32 {
        self.sensor_lsb
    }

    /// `u` clamped to the limits, and whether it was clamped (a NaN gives the lower limit and
    /// counts as clamped).
    #[inline]
    pub fn clamp(&self, u: f32) -> (f32, bool) {
        clamp_nan_low(u, self.u_min, self.u_max)
    }

    /// Write the drive `u` (already within the limits) as DAC counts to channel 0.
    #[inline]
    pub fn write(&self, u: f32, out: &mut Channels) {
        out.clear();
        // Capacity is MAX_CHANNELS ≥ 1, so the push cannot fail.
        let _ = out.push(to_counts(u * self.counts_per_drive));
    }

    /// Write the safe drive.
    pub fn safe_output(&self, out: &mut Channels) {
        out.clear();
        let _ = out.push(self.dac_safe);
    }

    /// Finish a step whose drive is `u` (within the limits unless non-finite): write it and
    /// return its flags, or, when it is not finite, write the safe drive and flag the step
    /// (`None`: the caller restarts its state).
    #[inline]
    pub fn emit(&self, u: f32, saturated: bool, out: &mut Channels) -> Option<StepFlags> {
        if !u.is_finite() {
            self.safe_output(out);
            return None;
        }
        self.write(u, out);
        Some(StepFlags {
            saturated,
            bad_input: false,
        })
    }

    /// Finish a step with [`LoopScale::emit`]: its flags, or, when it refused a non-finite
    /// drive, `reset` run and the bad-input flags.
    #[inline]
    pub fn finish(
        &self,
        u: f32,
        saturated: bool,
        out: &mut Channels,
        reset: impl FnOnce(),
    ) -> StepFlags {
        self.emit(u, saturated, out).unwrap_or_else(|| {
            reset();
            StepFlags::BAD_INPUT
        })
    }

    /// Write the safe drive and flag the step's inputs as unusable.
    pub fn refuse(&self, out: &mut Channels) -> StepFlags {
        self.safe_output(out);
        StepFlags::BAD_INPUT
    }
}

/// Round to the nearest count; `as` saturates at the `i32` range (and the limits are validated
/// to lie inside it).
#[inline]
pub(crate) fn to_counts(v: f32) -> i32 {
    if v >= 0.0 {
        (v + 0.5) as i32
    } else {
        (v - 0.5) as i32
    }
}

/// `x` within `[lo, hi]` and whether it was moved; NaN gives `lo`. Comparisons rather than
/// `f32::max`/`min`, which are library calls on the Cortex-M4, or `f32::clamp`, whose check of
/// its bounds links the float formatting code (tens of KiB of flash).
#[inline]
pub fn clamp_nan_low(x: f32, lo: f32, hi: f32) -> (f32, bool) {
    if x >= lo {
        if x > hi {
            (hi, true)
        } else {
            (x, false)
        }
    } else {
        (lo, true)
    }
}
