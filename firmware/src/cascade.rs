//! Inner–outer cascade (seed 3), in `f32`: an inner PD stabilises the (unstable) plant and an
//! outer PI, designed on the identified inner loop, sets the inner loop's reference.
//!
//! `e = r − θ`; outer `v = kp_out·e + ki_out·∫e dt` within `±v_max` (conditional-integration
//! anti-windup, [`PidCore`]); inner `τ = kp_in·(v − θ) − kd_in·θ̇_f` within the torque limits,
//! with `θ̇_f` the outer core's filtered rate of θ. With the outer loop off, `v = r` within
//! `±v_max` (the inner loop alone, as the seed identifies it). Output: the torque, or for the multirotor rig
//! the two rotor PWM pulses of the thrust map `T = slope·PWM + offset` (g, µs):
//! `PWM_0,1 = (T_hover ∓ τ/(2·arm·g₀) − offset)/slope`, each within its PWM limits: the seed's
//! rig turns by `U = l·(T2 − T1)`, so motor 2 (channel 1) adds thrust for a positive torque.

use crate::controller::{Controller, StepFlags};
use crate::loop_io::{clamp_nan_low, to_counts, LoopScale};
use crate::pid::{bad_config, PidCore, PidGains, RateFilterConfig};
use plantlab_shared::params::{CascadeOutput, CascadeParams, LoopIo};
use plantlab_shared::{Channels, ErrorReport};

/// Standard gravity, m/s², for thrust in grams-force.
const STANDARD_GRAVITY: f32 = 9.806_65;

/// The rotor PWM map, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RotorPwm {
    /// PWM at zero torque, in µs.
    hover_us: f32,
    /// PWM change per N·m of torque, in µs.
    us_per_nm: f32,
    min_us: f32,
    max_us: f32,
    /// DAC counts per µs.
    counts_per_us: f32,
}

/// The configured cascade, with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct Cascade {
    io: LoopScale,
    outer_limits: LoopScale,
    outer: PidGains,
    outer_loop: bool,
    inner_kp: f32,
    inner_kd_s: f32,
    filter: RateFilterConfig,
    rotors: Option<RotorPwm>,
    outer_state: PidCore,
}

impl Cascade {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &CascadeParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        let limit = p.inner_reference_limit;
        let outer_limits = LoopScale::new(&LoopIo {
            u_min: -limit,
            u_max: limit,
            u_safe: 0.0,
            ..p.io
        });
        let rotors = match p.output {
            CascadeOutput::Torque => None,
            CascadeOutput::DifferentialThrust(m) => Some(RotorPwm {
                hover_us: (m.hover_thrust_g - m.offset_g) / m.slope_g_per_us,
                us_per_nm: 1000.0 / (2.0 * m.arm_m * STANDARD_GRAVITY * m.slope_g_per_us),
                min_us: m.pwm_min_us,
                max_us: m.pwm_max_us,
                counts_per_us: 1.0 / p.io.dac_lsb,
            }),
        };
        Ok(Self {
            io: LoopScale::new(&p.io),
            outer_limits,
            // Off, a unit proportional gain on `e = r` passes v = r within ±v_max.
            outer: if p.outer_loop {
                PidGains {
                    kp: p.outer_kp,
                    ki_dt: p.outer_ki_per_s * p.io.dt_s,
                    kd_s: 0.0,
                }
            } else {
                PidGains {
                    kp: 1.0,
                    ki_dt: 0.0,
                    kd_s: 0.0,
                }
            },
            outer_loop: p.outer_loop,
            inner_kp: p.inner_kp,
            inner_kd_s: p.inner_kd_s,
            filter: RateFilterConfig::new(p.io.dt_s, p.derivative_filter_s, p.io.sensor_lsb),
            rotors,
            outer_state: PidCore::default(),
        })
    }

    /// Write the torque `tau` (within its limits) as the configured output; true when a PWM
    /// pulse was clamped.
    #[inline]
    fn write(&self, tau: f32, u: &mut Channels) -> bool {
        match &self.rotors {
            None => {
                self.io.write(tau, u);
                false
            }
            Some(m) => {
                let delta = m.us_per_nm * tau;
                u.clear();
                let mut clamped = false;
                for pwm in [m.hover_us - delta, m.hover_us + delta] {
                    let (within, moved) = clamp_nan_low(pwm, m.min_us, m.max_us);
                    clamped |= moved;
                    let _ = u.push(to_counts(within * m.counts_per_us));
                }
                clamped
            }
        }
    }
}

impl Controller for Cascade {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let Some((theta_counts, r_counts)) = self.io.inputs(y, r) else {
            return self.refuse(u);
        };
        // Off, the outer core's error is the reference itself (the rate of θ is filtered alike).
        let measured = if self.outer_loop { theta_counts } else { 0 };
        let e = self.io.to_si(r_counts.saturating_sub(measured));
        let outer = self.outer_state.step(
            &self.outer,
            &self.filter,
            &self.outer_limits,
            e,
            theta_counts,
        );
        let theta = self.io.to_si(theta_counts);
        let tau = self.inner_kp * (outer.u - theta) - self.inner_kd_s * self.outer_state.rate();
        if !tau.is_finite() {
            self.reset();
            return self.refuse(u);
        }
        let (tau, saturated) = self.io.clamp(tau);
        let pwm_clamped = self.write(tau, u);
        StepFlags {
            saturated: saturated || pwm_clamped,
            bad_input: false,
        }
    }

    fn safe_output(&self, u: &mut Channels) {
        match &self.rotors {
            None => self.io.safe_output(u),
            Some(m) => {
                u.clear();
                for _ in 0..2 {
                    let _ = u.push(to_counts(m.min_us * m.counts_per_us));
                }
            }
        }
    }

    fn reset(&mut self) {
        self.outer_state = PidCore::default();
    }
}

impl Cascade {
    /// Safe outputs and the bad-input flag.
    fn refuse(&self, u: &mut Channels) -> StepFlags {
        self.safe_output(u);
        StepFlags::BAD_INPUT
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plantlab_shared::params::ThrustMap;
    use proptest::prelude::*;

    /// Seed-3 inverted pendulum loop: 1 kHz, 1e-5 rad counts, ±2 N·m in 1e-4 N·m counts.
    fn pendulum(outer_kp: f32, outer_ki: f32) -> CascadeParams {
        CascadeParams {
            io: LoopIo {
                dt_s: 1e-3,
                sensor_lsb: 1e-5,
                dac_lsb: 1e-4,
                u_min: -2.0,
                u_max: 2.0,
                u_safe: 0.0,
            },
            inner_kp: 2.0,
            inner_kd_s: 0.05,
            outer_kp,
            outer_ki_per_s: outer_ki,
            outer_loop: true,
            inner_reference_limit: 1.0,
            derivative_filter_s: 1e-3,
            output: CascadeOutput::Torque,
        }
    }

    /// Simulate `m·L²·θ'' − m·g·L·sin θ = τ` (m = 0.1 kg, L = 0.2 m) under the law for 3 s
    /// with a 0.1 rad reference; returns the final θ and the worst difference of the drive from
    /// the f64 cascade written from the equations.
    fn run_pendulum(p: &CascadeParams) -> (f64, f64) {
        let mut law = Cascade::new(p).unwrap();
        let mut u = Channels::new();
        let (mut theta, mut omega) = (0.0f64, 0.0f64);
        let (dt, tf) = (1e-3, 1e-3);
        let (mut integral, mut rate, mut prev): (f64, f64, Option<f64>) = (0.0, 0.0, None);
        let mut worst = 0.0f64;
        for _ in 0..3000 {
            let yc = (theta / 1e-5).round() as i32;
            assert!(!law.step(&[yc], &[10_000], &mut u).bad_input);
            let tau = u[0] as f64 * 1e-4;
            // Reference.
            let y = yc as f64 * 1e-5;
            if let Some(prev) = prev {
                rate += dt / (tf + dt) * ((y - prev) / dt - rate);
            }
            prev = Some(y);
            let e = 0.1 - y;
            let v_unclamped = p.outer_kp as f64 * e + integral;
            let inc = p.outer_ki_per_s as f64 * dt * e;
            if !((v_unclamped >= 1.0 && inc > 0.0) || (v_unclamped <= -1.0 && inc < 0.0)) {
                integral = (integral + inc).clamp(-3.0, 3.0);
            }
            let v = if p.outer_loop {
                v_unclamped.clamp(-1.0, 1.0)
            } else {
                0.1
            };
            let want = (2.0 * (v - y) - 0.05 * rate).clamp(-2.0, 2.0);
            worst = worst.max((tau - want).abs());
            let accel = (tau + 0.1 * 9.81 * 0.2 * theta.sin()) / (0.1 * 0.2 * 0.2);
            omega += accel * dt;
            theta += omega * dt;
        }
        (theta, worst)
    }

    #[test]
    fn outer_pi_removes_the_inner_loops_error_on_the_pendulum() {
        let (theta, worst) = run_pendulum(&pendulum(0.3, 11.0));
        assert!((theta - 0.1).abs() < 1e-3, "cascade: θ = {theta}");
        assert!(worst <= 2e-4, "worst drive difference {worst} N·m");
        // The inner PD alone (v = r) settles at the static gain kp/(kp − m·g·L) of its loop.
        let mut alone = pendulum(0.3, 11.0);
        alone.outer_loop = false;
        let (inner_only, worst) = run_pendulum(&alone);
        let static_gain = 2.0 / (2.0 - 0.1 * 9.81 * 0.2);
        assert!(
            (inner_only - 0.1 * static_gain).abs() < 1e-3,
            "inner only: θ = {inner_only}"
        );
        assert!(
            worst <= 2e-4,
            "inner only: worst drive difference {worst} N·m"
        );
    }

    #[test]
    fn thrust_map_splits_torque_between_the_rotors() {
        let mut p = pendulum(0.8, 3.5);
        (p.inner_kp, p.inner_kd_s) = (8.0, 2.62);
        p.io.dac_lsb = 1.0;
        p.output = CascadeOutput::DifferentialThrust(ThrustMap::SEED3);
        let mut law = Cascade::new(&p).unwrap();
        let mut u = Channels::new();
        law.step(&[0], &[0], &mut u);
        // Zero torque: both rotors at the hover pulse (300 + 1618.58)/1.361 µs.
        assert_eq!(u.as_slice(), &[1410, 1410]);
        law.reset();
        law.step(&[0], &[1_000], &mut u);
        assert!(
            u[1] > 1410 && u[0] < 1410 && u[0] + u[1] - 2820 <= 1,
            "{u:?}"
        );
        law.safe_output(&mut u);
        assert_eq!(u.as_slice(), &[1000, 1000]);
    }

    /// The seed-3 rig: a beam of inertia 1.27e-2 kg·m² on a pivot, two rotors of the T-motor
    /// map 0.25 m out; the cascade takes it to a 0.2 rad attitude.
    #[test]
    fn multirotor_beam_reaches_its_attitude() {
        let mut p = pendulum(0.8, 3.5);
        (p.inner_kp, p.inner_kd_s) = (8.0, 2.62);
        (p.io.dac_lsb, p.io.u_min, p.io.u_max) = (1.0, -5.0, 5.0);
        let map = ThrustMap::SEED3;
        p.output = CascadeOutput::DifferentialThrust(map);
        let mut law = Cascade::new(&p).unwrap();
        let mut u = Channels::new();
        let (mut theta, mut omega) = (0.0f64, 0.0f64);
        for _ in 0..8000 {
            law.step(&[(theta / 1e-5).round() as i32], &[20_000], &mut u);
            let thrust =
                |pwm: i32| (map.slope_g_per_us as f64 * pwm as f64 + map.offset_g as f64).max(0.0);
            let tau = (thrust(u[1]) - thrust(u[0])) * 1e-3 * 9.80665 * 0.25;
            omega += tau / 1.27e-2 * 1e-3;
            theta += omega * 1e-3;
        }
        // One-microsecond PWM steps limit the attitude resolution.
        assert!((theta - 0.2).abs() < 5e-3, "θ = {theta}");
    }

    proptest! {
        #[test]
        fn outputs_stay_within_limits(
            gains in prop::array::uniform4(0.0f32..1e4),
            inputs in prop::collection::vec((any::<i32>(), any::<i32>()), 1..100),
            thrust in any::<bool>(),
            outer_loop in any::<bool>(),
        ) {
            let mut p = pendulum(gains[2], gains[3]);
            p.outer_loop = outer_loop;
            (p.inner_kp, p.inner_kd_s) = (gains[0], gains[1]);
            if thrust {
                p.io.dac_lsb = 1.0;
                p.output = CascadeOutput::DifferentialThrust(ThrustMap::SEED3);
            }
            let mut law = Cascade::new(&p).unwrap();
            let mut u = Channels::new();
            for (y, r) in inputs {
                law.step(&[y], &[r], &mut u);
                if thrust {
                    prop_assert!(u.iter().all(|&c| (1000..=2000).contains(&c)), "{u:?}");
                } else {
                    prop_assert!(u[0] >= -20_000 && u[0] <= 20_000, "{u:?}");
                }
            }
        }
    }
}
