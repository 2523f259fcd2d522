//! Sliding-mode control with a boundary layer (seed 4; any second-order plant), in `f32`.
//!
//! Tracking error `x̃ = y − r`, surface `s = x̃̇ + λ·x̃ + λi·∫x̃ dt`, drive
//! `u = u_eq − K·sign(b)·sat(s/φ)` with the equivalent control of the model
//! `ÿ = −a0·y − a1·ẏ + b·u + c`: `u_eq = (a0·y + a1·ẏ − c + r̈ − λ·x̃̇ − λi·x̃)/b`, so that on the
//! model `ṡ = −|b|·K·sat(s/φ)`. `ẏ`, `ṙ` and `r̈` are filtered backward differences of the
//! measurement and the reference (zero until two and three samples have arrived). The integral of `x̃` is frozen while the drive is at a limit (anti-windup).

use crate::controller::{Controller, StepFlags};
use crate::loop_io::LoopScale;
use crate::pid::{bad_config, RateFilter, RateFilterConfig};
use plantlab_shared::params::SlidingModeParams;
use plantlab_shared::{Channels, ErrorReport};

/// Immutable coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SlidingModeConfig {
    lambda: f32,
    lambda_i: f32,
    /// `K·sign(b)`.
    k_signed: f32,
    inv_phi: f32,
    a0: f32,
    a1: f32,
    c: f32,
    inv_b: f32,
    inv_dt: f32,
    /// One count per period, output unit/s.
    count_rate: f32,
    /// `dt/(tf + dt)` of the derivative filter.
    filter_weight: f32,
}

/// Filtered backward differences of the reference: `ṙ` from the second sample on, `r̈` from
/// the third, each through the same first-order filter as `ẏ` (a reference in counts has
/// rounding steps that a raw second difference amplifies by `1/dt²`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct ReferenceDerivatives {
    previous: i32,
    rate: f32,
    accel: f32,
    samples: u8,
}

impl ReferenceDerivatives {
    /// Take the next reference sample (counts); returns `(ṙ, r̈)` in output unit/s and /s².
    #[inline]
    fn update(&mut self, r: i32, cfg: &SlidingModeConfig) -> (f32, f32) {
        if self.samples >= 1 {
            let raw_rate = r.saturating_sub(self.previous) as f32 * cfg.count_rate;
            let previous_rate = self.rate;
            self.rate += cfg.filter_weight * (raw_rate - self.rate);
            if self.samples >= 2 {
                let raw_accel = (self.rate - previous_rate) * cfg.inv_dt;
                self.accel += cfg.filter_weight * (raw_accel - self.accel);
            }
        }
        self.previous = r;
        self.samples = self.samples.saturating_add(1).min(2);
        (self.rate, self.accel)
    }
}

/// State of the law.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SlidingModeState {
    y_rate: RateFilter,
    reference: ReferenceDerivatives,
    error_integral: f32,
    saturated: bool,
}

/// The configured sliding-mode law on channel 0, with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct SlidingMode {
    io: LoopScale,
    cfg: SlidingModeConfig,
    y_filter: RateFilterConfig,
    state: SlidingModeState,
    /// Surface value of the last step, output unit/s.
    surface: f32,
}

impl SlidingMode {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &SlidingModeParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        let m = &p.model;
        Ok(Self {
            io: LoopScale::new(&p.io),
            cfg: SlidingModeConfig {
                lambda: p.lambda_per_s,
                lambda_i: p.lambda_i_per_s2,
                k_signed: if m.b > 0.0 { p.k } else { -p.k },
                inv_phi: 1.0 / p.boundary_layer,
                a0: m.a0_per_s2,
                a1: m.a1_per_s,
                c: m.c,
                inv_b: 1.0 / m.b,
                inv_dt: 1.0 / p.io.dt_s,
                count_rate: p.io.sensor_lsb / p.io.dt_s,
                filter_weight: p.io.dt_s / (p.io.dt_s + p.derivative_filter_s),
            },
            y_filter: RateFilterConfig::new(p.io.dt_s, p.derivative_filter_s, p.io.sensor_lsb),
            state: SlidingModeState::default(),
            surface: 0.0,
        })
    }

    /// Surface value s of the last step, in output unit/s.
    pub fn surface(&self) -> f32 {
        self.surface
    }
}

impl Controller for SlidingMode {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let Some((y_counts, r_counts)) = self.io.inputs(y, r) else {
            return self.io.refuse(u);
        };
        let c = &self.cfg;
        let st = &mut self.state;
        let y_dot = st.y_rate.update(&self.y_filter, y_counts);
        let (r_dot, r_ddot) = st.reference.update(r_counts, c);
        let y = self.io.to_si(y_counts);
        let error = self.io.to_si(y_counts.saturating_sub(r_counts));
        let error_dot = y_dot - r_dot;
        if !st.saturated {
            st.error_integral += error * self.io.dt_s;
        }
        let s = error_dot + c.lambda * error + c.lambda_i * st.error_integral;
        let u_eq =
            (c.a0 * y + c.a1 * y_dot - c.c + r_ddot - c.lambda * error_dot - c.lambda_i * error)
                * c.inv_b;
        let switching = (s * c.inv_phi).clamp(-1.0, 1.0);
        let drive = u_eq - c.k_signed * switching;
        if !drive.is_finite() {
            self.reset();
            return self.io.refuse(u);
        }
        let (drive, saturated) = self.io.clamp(drive);
        self.state.saturated = saturated;
        self.surface = s;
        self.io.write(drive, u);
        StepFlags {
            saturated,
            bad_input: false,
        }
    }

    fn safe_output(&self, u: &mut Channels) {
        self.io.safe_output(u);
    }

    fn reset(&mut self) {
        self.state = SlidingModeState::default();
        self.surface = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plantlab_shared::params::{LoopIo, SecondOrderModel};
    use proptest::prelude::*;

    /// An interceptor-like loop: drive 0–100 %, output in degrees, one count 1e-4 °.
    fn params() -> SlidingModeParams {
        let mut io = LoopIo::LAB_1KHZ;
        (io.sensor_lsb, io.dac_lsb, io.u_min, io.u_max, io.u_safe) = (1e-4, 1e-3, 0.0, 100.0, 0.0);
        SlidingModeParams {
            io,
            lambda_per_s: 8.0,
            lambda_i_per_s2: 16.0,
            k: 20.0,
            boundary_layer: 0.5,
            model: SecondOrderModel {
                a0_per_s2: 30.0,
                a1_per_s: 9.0,
                b: -1.8,
                c: 180.0,
            },
            derivative_filter_s: 2e-3,
        }
    }

    /// The law in f64, from the equations.
    struct Reference {
        y_prev: Option<f64>,
        y_rate: f64,
        r_prev: Option<f64>,
        r_rate: Option<f64>,
        r_filtered: (f64, f64),
        integral: f64,
        saturated: bool,
    }

    impl Reference {
        fn step(&mut self, p: &SlidingModeParams, y: f64, r: f64) -> f64 {
            let dt = p.io.dt_s as f64;
            let tf = p.derivative_filter_s as f64;
            if let Some(prev) = self.y_prev {
                self.y_rate += dt / (tf + dt) * ((y - prev) / dt - self.y_rate);
            }
            self.y_prev = Some(y);
            let w = dt / (tf + dt);
            if let Some(prev) = self.r_prev {
                let previous_rate = self.r_filtered.0;
                self.r_filtered.0 += w * ((r - prev) / dt - self.r_filtered.0);
                if self.r_rate.is_some() {
                    let raw = (self.r_filtered.0 - previous_rate) / dt;
                    self.r_filtered.1 += w * (raw - self.r_filtered.1);
                }
                self.r_rate = Some(self.r_filtered.0);
            }
            self.r_prev = Some(r);
            let (r_dot, r_ddot) = self.r_filtered;
            let m = &p.model;
            let (lam, lam_i) = (p.lambda_per_s as f64, p.lambda_i_per_s2 as f64);
            let (e, e_dot) = (y - r, self.y_rate - r_dot);
            if !self.saturated {
                self.integral += e * dt;
            }
            let s = e_dot + lam * e + lam_i * self.integral;
            let u_eq = (m.a0_per_s2 as f64 * y + m.a1_per_s as f64 * self.y_rate - m.c as f64
                + r_ddot
                - lam * e_dot
                - lam_i * e)
                / m.b as f64;
            let u = u_eq
                - p.k as f64
                    * (m.b as f64).signum()
                    * (s / p.boundary_layer as f64).clamp(-1.0, 1.0);
            let clamped = u.clamp(p.io.u_min as f64, p.io.u_max as f64);
            self.saturated = clamped != u;
            clamped
        }
    }

    /// Closed loop on the model plant with 20 % gain error and a step disturbance: the law
    /// agrees with the f64 reference within 2 DAC counts (0.002 %), and the trim settles on the
    /// 4 ° target within 0.01 °.
    #[test]
    fn tracks_f64_reference_and_rejects_a_disturbance() {
        let p = params();
        let mut law = SlidingMode::new(&p).unwrap();
        let mut reference = Reference {
            y_prev: None,
            y_rate: 0.0,
            r_prev: None,
            r_rate: None,
            r_filtered: (0.0, 0.0),
            integral: 0.0,
            saturated: false,
        };
        let (mut y, mut v) = (6.05f64, 0.0f64);
        let mut u = Channels::new();
        let mut worst = 0.0f64;
        let dt = 1e-3;
        for k in 0..6000 {
            let r = if k < 500 { 6.05 } else { 4.0 };
            let (yc, rc) = ((y / 1e-4).round() as i32, (r / 1e-4f64).round() as i32);
            assert!(!law.step(&[yc], &[rc], &mut u).bad_input);
            let drive = u[0] as f64 * 1e-3;
            let want = reference.step(&p, yc as f64 * 1e-4, rc as f64 * 1e-4);
            worst = worst.max((drive - want).abs());
            let disturbance = if k > 3000 { 5.0 } else { 0.0 };
            let accel = -30.0 * y - 9.0 * v + 1.2 * -1.8 * drive + 180.0 + disturbance;
            v += accel * dt;
            y += v * dt;
        }
        assert!(worst <= 2e-3, "worst drive difference {worst}");
        assert!((y - 4.0).abs() < 0.01, "final trim {y}");
    }

    #[test]
    fn reference_derivatives_start_without_a_kick() {
        let mut p = params();
        p.derivative_filter_s = 0.0;
        let law = SlidingMode::new(&p).unwrap();
        let mut d = ReferenceDerivatives::default();
        // 1 count = 1e-4 ° per ms: 0.1 °/s.
        assert_eq!(d.update(5000, &law.cfg), (0.0, 0.0));
        assert_eq!(d.update(5001, &law.cfg).1, 0.0);
        let (rate, accel) = d.update(5002, &law.cfg);
        assert!(
            (rate - 0.1).abs() < 1e-4 && accel.abs() < 1e-2,
            "{rate} {accel}"
        );
    }

    proptest! {
        #[test]
        fn any_config_and_input_stays_within_limits(
            lambda in 0.0f32..1e4, k in 0.0f32..1e6, phi in 1e-6f32..1e3, b in -1e3f32..1e3,
            a0 in -1e6f32..1e6, a1 in -1e4f32..1e4,
            inputs in prop::collection::vec((any::<i32>(), any::<i32>()), 1..100),
        ) {
            let mut p = params();
            (p.lambda_per_s, p.k, p.boundary_layer) = (lambda, k, phi);
            p.model.b = if b.abs() < 1e-3 { 1e-3 } else { b };
            (p.model.a0_per_s2, p.model.a1_per_s) = (a0, a1);
            let mut law = SlidingMode::new(&p).unwrap();
            let mut u = Channels::new();
            for (y, r) in inputs {
                let f = law.step(&[y], &[r], &mut u);
                prop_assert!(u[0] >= 0 && u[0] <= 100_000, "{}", u[0]);
                if f.bad_input {
                    prop_assert_eq!(u[0], 0);
                }
            }
        }
    }
}
