//! PID with the derivative on the measurement through a first-order filter, conditional
//! integration anti-windup and output limits, in `f32` (the Cortex-M4F has a single-precision
//! FPU).
//!
//! `u = kp·e + I − kd·ẏ_f`, `e = r − y`, clamped to `[u_min, u_max]`;
//! `I ← I + ki·dt·e` unless the output is at a limit and `e` pushes it further. The integral is
//! stored as drive (ki already applied) and the filtered rate as output unit/s (kd not applied),
//! so gains may change at every step without a jump of the output (bumpless): the fuzzy PID does.
//! The filter `ẏ_f = ẏ/(1 + tf·s)` is discretised backward: `ẏ_f ← ẏ_f + dt/(tf + dt)·(Δy/dt − ẏ_f)`,
//! with `Δy` taken in sensor counts (exact) before scaling, so that fine sensors at fast rates keep
//! their resolution in `f32`.

use crate::controller::{Controller, StepFlags};
use crate::loop_io::{clamp_nan_low, LoopScale};
use plantlab_shared::params::PidParams;
use plantlab_shared::{Channels, ErrorCode, ErrorReport};

/// Coefficients of a filtered backward difference of a signal in counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateFilterConfig {
    /// `dt/(tf + dt)`.
    weight: f32,
    /// `lsb/dt`: a count per period in output unit/s.
    count_rate: f32,
}

impl RateFilterConfig {
    /// For period `dt_s`, filter time constant `tf_s` (both validated, `dt_s > 0`) and one count
    /// `lsb` in the output unit.
    pub fn new(dt_s: f32, tf_s: f32, lsb: f32) -> Self {
        Self {
            weight: dt_s / (tf_s + dt_s),
            count_rate: lsb / dt_s,
        }
    }
}

/// State of a filtered backward difference: the rate of a sampled signal.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RateFilter {
    previous: i32,
    rate: f32,
    primed: bool,
}

impl RateFilter {
    /// Take the next sample `x` (counts); returns the filtered rate, in output unit/s (0 at the
    /// first sample, so a start far from zero gives no derivative kick).
    #[inline]
    pub fn update(&mut self, cfg: &RateFilterConfig, x: i32) -> f32 {
        if self.primed {
            // Exact below 2^24 counts a period; a jump beyond 2^31 counts saturates (the rate of
            // a broken sensor only needs to be large, not exact), and no i64 → f32 conversion
            // (a library call on the M4) is needed.
            let raw = x.saturating_sub(self.previous) as f32 * cfg.count_rate;
            self.rate += cfg.weight * (raw - self.rate);
        }
        self.previous = x;
        self.primed = true;
        self.rate
    }
}

/// PID gains for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Proportional gain, drive unit per output unit.
    pub kp: f32,
    /// Integral gain times the period, drive unit per output unit.
    pub ki_dt: f32,
    /// Derivative gain, drive unit·s per output unit.
    pub kd_s: f32,
}

/// Integrator and derivative state of a PID.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PidCore {
    /// Integral term, in the drive unit.
    integral: f32,
    rate: RateFilter,
}

/// Output of one PID step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidOutput {
    /// Drive within the limits (non-finite when a gain times the input overflowed).
    pub u: f32,
    /// The unclamped drive was outside the limits.
    pub saturated: bool,
}

impl PidCore {
    /// One step with error `e` (output unit) and measurement `y` (counts), gains `g`, limits
    /// of `io`.
    #[inline]
    pub fn step(
        &mut self,
        g: &PidGains,
        filter: &RateFilterConfig,
        io: &LoopScale,
        e: f32,
        y: i32,
    ) -> PidOutput {
        let rate = self.rate.update(filter, y);
        let unclamped = g.kp * e + self.integral - g.kd_s * rate;
        if !unclamped.is_finite() {
            return PidOutput {
                u: unclamped,
                saturated: false,
            };
        }
        let (u, saturated) = io.clamp(unclamped);
        let increment = g.ki_dt * e;
        let winding_up = (unclamped >= io.u_max && increment > 0.0)
            || (unclamped <= io.u_min && increment < 0.0);
        if !winding_up {
            let bound = io.integral_bound;
            self.integral = clamp_nan_low(self.integral + increment, -bound, bound).0;
        }
        PidOutput { u, saturated }
    }

    /// Integral term, in the drive unit.
    pub fn integral(&self) -> f32 {
        self.integral
    }

    /// Filtered rate of the measurement at the last step, output unit/s.
    pub fn rate(&self) -> f32 {
        self.rate.rate
    }
}

/// The configured PID law on channel 0, with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    io: LoopScale,
    gains: PidGains,
    filter: RateFilterConfig,
    state: PidCore,
}

/// A configuration error naming `field`.
pub(crate) fn bad_config(e: plantlab_shared::params::InvalidParam) -> ErrorReport {
    ErrorReport::new(ErrorCode::BadConfiguration, e.field, e.value)
}

impl Pid {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &PidParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        Ok(Self {
            io: LoopScale::new(&p.io),
            gains: PidGains {
                kp: p.kp,
                ki_dt: p.ki_per_s * p.io.dt_s,
                kd_s: p.kd_s,
            },
            filter: RateFilterConfig::new(p.io.dt_s, p.derivative_filter_s, p.io.sensor_lsb),
            state: PidCore::default(),
        })
    }
}

impl Controller for Pid {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let Some((y, r)) = self.io.inputs(y, r) else {
            return self.io.refuse(u);
        };
        let e = self.io.to_si(r.saturating_sub(y));
        let out = self.state.step(&self.gains, &self.filter, &self.io, e, y);
        let state = &mut self.state;
        self.io
            .finish(out.u, out.saturated, u, || *state = Default::default())
    }

    fn safe_output(&self, u: &mut Channels) {
        self.io.safe_output(u);
    }

    fn reset(&mut self) {
        self.state = PidCore::default();
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use plantlab_shared::params::LoopIo;
    use proptest::prelude::*;

    pub(crate) fn params() -> PidParams {
        PidParams {
            io: LoopIo::LAB_1KHZ,
            kp: 2.0,
            ki_per_s: 40.0,
            kd_s: 0.05,
            derivative_filter_s: 5e-3,
        }
    }

    /// The same law in f64, written from the equations.
    pub(crate) struct Reference {
        pub integral: f64,
        pub y_prev: Option<f64>,
        pub rate: f64,
    }

    impl Reference {
        pub(crate) fn new() -> Self {
            Self {
                integral: 0.0,
                y_prev: None,
                rate: 0.0,
            }
        }

        /// Drive for error `e`, measurement `y`, gains (kp, ki, kd), filter tf, period dt.
        #[allow(clippy::too_many_arguments)]
        pub(crate) fn step(
            &mut self,
            (kp, ki, kd): (f64, f64, f64),
            tf: f64,
            dt: f64,
            (u_min, u_max): (f64, f64),
            e: f64,
            y: f64,
        ) -> f64 {
            if let Some(prev) = self.y_prev {
                self.rate += dt / (tf + dt) * ((y - prev) / dt - self.rate);
            }
            self.y_prev = Some(y);
            let unclamped = kp * e + self.integral - kd * self.rate;
            let inc = ki * dt * e;
            if !((unclamped >= u_max && inc > 0.0) || (unclamped <= u_min && inc < 0.0)) {
                let bound = u_max.abs().max(u_min.abs()) + (u_max - u_min);
                self.integral = (self.integral + inc).clamp(-bound, bound);
            }
            unclamped.clamp(u_min, u_max)
        }
    }

    fn counts(u: &Channels) -> i32 {
        u[0]
    }

    /// A closed loop on a first-order plant (time constant 20 ms, gain 1 per drive unit):
    /// f32 law vs f64 reference, drive within one DAC count (1e-3) at every step.
    #[test]
    fn tracks_f64_reference_in_closed_loop() {
        let p = params();
        let mut law = Pid::new(&p).unwrap();
        let mut reference = Reference::new();
        let mut u = Channels::new();
        let (mut x, mut worst) = (0.0f64, 0.0f64);
        for k in 0..3000 {
            let r = if k < 1500 { 1.0 } else { -0.3 };
            let (yc, rc) = ((x / 1e-6).round() as i32, (r / 1e-6f64).round() as i32);
            let flags = law.step(&[yc], &[rc], &mut u);
            assert!(!flags.bad_input);
            let (y, rr) = (yc as f64 * 1e-6, rc as f64 * 1e-6);
            let u_ref = reference.step((2.0, 40.0, 0.05), 5e-3, 1e-3, (-5.0, 10.0), rr - y, y);
            let u_law = counts(&u) as f64 * 1e-3;
            worst = worst.max((u_law - u_ref).abs());
            x += 1e-3 / 0.02 * (u_law - x);
        }
        assert!(worst <= 1.0e-3, "worst drive difference {worst}");
        assert!((x + 0.3).abs() < 1e-3, "integral action settles: {x}");
    }

    /// Reverse acting on a plant whose output falls as the drive rises (gain −1): the same law
    /// with every gain negated settles, and its integral does not wind up at the lower limit.
    #[test]
    fn reverse_acting_gains_settle_a_falling_plant() {
        let mut p = params();
        (p.kp, p.ki_per_s, p.kd_s) = (-2.0, -40.0, -0.05);
        let mut law = Pid::new(&p).unwrap();
        let mut reference = Reference::new();
        let mut u = Channels::new();
        let (mut x, mut worst) = (0.0f64, 0.0f64);
        for k in 0..3000 {
            // −20 is beyond the drive's reach (+10 at most): the law saturates, then recovers.
            let r = if k < 1000 {
                -8.0
            } else if k < 2000 {
                -20.0
            } else {
                -3.0
            };
            let (yc, rc) = ((x / 1e-6).round() as i32, (r / 1e-6f64).round() as i32);
            law.step(&[yc], &[rc], &mut u);
            let (y, rr) = (yc as f64 * 1e-6, rc as f64 * 1e-6);
            let u_ref = reference.step((-2.0, -40.0, -0.05), 5e-3, 1e-3, (-5.0, 10.0), rr - y, y);
            let u_law = counts(&u) as f64 * 1e-3;
            worst = worst.max((u_law - u_ref).abs());
            x += 1e-3 / 0.02 * (-u_law - x);
        }
        assert!(worst <= 1.0e-3, "worst drive difference {worst}");
        assert!((x + 3.0).abs() < 1e-3, "integral action settles: {x}");
    }

    #[test]
    fn gain_change_does_not_jump_the_output() {
        let p = params();
        let io = LoopScale::new(&p.io);
        let filter = RateFilterConfig::new(p.io.dt_s, p.derivative_filter_s, 1e-6);
        let mut core = PidCore::default();
        let g = PidGains {
            kp: 0.0,
            ki_dt: 40.0 * 1e-3,
            kd_s: 0.0,
        };
        for _ in 0..100 {
            core.step(&g, &filter, &io, 0.5, 0);
        }
        let before = core.step(&g, &filter, &io, 0.0, 0).u;
        let doubled = PidGains {
            ki_dt: 2.0 * g.ki_dt,
            ..g
        };
        let after = core.step(&doubled, &filter, &io, 0.0, 0).u;
        assert_eq!(before, after);
        assert!((before - 2.0).abs() < 1e-4, "{before}");
    }

    #[test]
    fn anti_windup_leaves_the_limit_at_once() {
        let mut law = Pid::new(&params()).unwrap();
        let mut u = Channels::new();
        for _ in 0..10_000 {
            assert!(law.step(&[0], &[10_000_000], &mut u).saturated);
        }
        assert_eq!(counts(&u), 10_000);
        // The error reverses: the output leaves the limit at the next step.
        law.step(&[0], &[-1], &mut u);
        assert!(counts(&u) < 10_000, "{u:?}");
        assert!(law.step(&[], &[1], &mut u).bad_input);
        assert_eq!(u.as_slice(), &[0]);
    }

    #[test]
    fn overflowing_gains_give_the_safe_output_and_a_flag() {
        let mut p = params();
        p.kp = 3.0e38;
        let mut law = Pid::new(&p).unwrap();
        let mut u = Channels::new();
        let f = law.step(&[i32::MIN], &[i32::MAX], &mut u);
        assert!(f.bad_input);
        assert_eq!(u.as_slice(), &[0]);
    }

    proptest! {
        #[test]
        fn any_config_and_input_stays_within_limits(
            kp in 0.0f32..1e6, ki in 0.0f32..1e6, kd in 0.0f32..1e3, tf in 0.0f32..1.0,
            lo in -1e3f32..0.0, span in 1e-3f32..1e3, reverse in any::<bool>(),
            inputs in prop::collection::vec((any::<i32>(), any::<i32>()), 1..100),
        ) {
            let mut p = params();
            let sign = if reverse { -1.0 } else { 1.0 };
            (p.kp, p.ki_per_s, p.kd_s, p.derivative_filter_s) = (sign * kp, sign * ki, sign * kd, tf);
            (p.io.u_min, p.io.u_max, p.io.u_safe) = (lo, lo + span, lo);
            let mut law = Pid::new(&p).unwrap();
            let mut u = Channels::new();
            let (cmin, cmax) = ((lo / 1e-3).round() as i32 - 1, ((lo + span) / 1e-3).round() as i32 + 1);
            for (y, r) in inputs {
                law.step(&[y], &[r], &mut u);
                prop_assert_eq!(u.len(), 1);
                prop_assert!(u[0] >= cmin && u[0] <= cmax, "{} not in {}..{}", u[0], cmin, cmax);
            }
        }

        #[test]
        fn non_finite_parameters_are_refused_with_their_field(v in prop_oneof![
            Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), Just(-1.0f32)]) {
            let mut p = params();
            p.kd_s = v;
            let e = Pid::new(&p).unwrap_err();
            prop_assert_eq!(e.field.as_str(), "kd_s");
        }
    }
}
