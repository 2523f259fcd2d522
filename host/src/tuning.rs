//! Controller tuning rules.
//!
//! Ziegler–Nichols' closed-loop (ultimate-sensitivity) rules: from the gain `Ku` at which a
//! proportional loop oscillates steadily and the period `Tu` of that oscillation,
//!
//! | controller | Kp       | Ti       | Td        |
//! |------------|----------|----------|-----------|
//! | P          | 0.5·Ku   | —        | —         |
//! | PI         | 0.45·Ku  | Tu/1.2   | —         |
//! | PID        | 0.6·Ku   | 0.5·Tu   | 0.125·Tu  |
//!
//! in the ideal form `u = Kp·(e + (1/Ti)·∫e dt + Td·ė)`; [`ZieglerNichols::parallel`] gives the
//! parallel gains `kp, ki = Kp/Ti, kd = Kp·Td` that [`PidParams`] takes.
//!
//! Pole placement on a second-order model `b0/(s² + a1·s + a0)`: [`pole_placement_pid`].

use plantlab_shared::params::{LoopIo, PidParams};

/// Which controller the rules are for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ZieglerNicholsKind {
    /// Proportional only.
    P,
    /// Proportional–integral.
    Pi,
    /// Proportional–integral–derivative.
    Pid,
}

/// Gains from the Ziegler–Nichols rules, ideal form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZieglerNichols {
    /// Proportional gain Kp, in the units of Ku (drive unit per output unit).
    pub kp: f64,
    /// Integral time Ti, in s (infinite: no integral action).
    pub ti_s: f64,
    /// Derivative time Td, in s.
    pub td_s: f64,
}

/// Ultimate gain or period that the rules cannot use.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TuningError {
    /// Ku must be positive and finite.
    #[error("ultimate gain Ku = {0} must be positive and finite")]
    UltimateGain(f64),
    /// Tu must be positive and finite.
    #[error("ultimate period Tu = {0} s must be positive and finite")]
    UltimatePeriod(f64),
}

impl ZieglerNichols {
    /// The rules for `kind` from the ultimate gain `ku` and period `tu_s` (s).
    pub fn from_ultimate(
        kind: ZieglerNicholsKind,
        ku: f64,
        tu_s: f64,
    ) -> Result<Self, TuningError> {
        if !(ku.is_finite() && ku > 0.0) {
            return Err(TuningError::UltimateGain(ku));
        }
        if !(tu_s.is_finite() && tu_s > 0.0) {
            return Err(TuningError::UltimatePeriod(tu_s));
        }
        Ok(match kind {
            ZieglerNicholsKind::P => Self {
                kp: 0.5 * ku,
                ti_s: f64::INFINITY,
                td_s: 0.0,
            },
            ZieglerNicholsKind::Pi => Self {
                kp: 0.45 * ku,
                ti_s: tu_s / 1.2,
                td_s: 0.0,
            },
            ZieglerNicholsKind::Pid => Self {
                kp: 0.6 * ku,
                ti_s: 0.5 * tu_s,
                td_s: 0.125 * tu_s,
            },
        })
    }

    /// Parallel gains `(kp, ki per s, kd s)`.
    pub fn parallel(&self) -> (f64, f64, f64) {
        (self.kp, self.kp / self.ti_s, self.kp * self.td_s)
    }

    /// A PID configuration with these gains on `io`, the derivative filtered with
    /// `derivative_filter_s`.
    pub fn pid_params(&self, io: LoopIo, derivative_filter_s: f32) -> PidParams {
        let (kp, ki, kd) = self.parallel();
        PidParams {
            io,
            kp: kp as f32,
            ki_per_s: ki as f32,
            kd_s: kd as f32,
            derivative_filter_s,
        }
    }
}

/// Parallel PID gains `(kp, ki per s, kd s)` that place the three closed-loop poles of
/// `u = kp·e + ki·∫e dt − kd·ẏ` on the model `b0/(s² + a1·s + a0)` at `s = −pole_rad_s`:
/// `s³ + (a1 + b0·kd)·s² + (a0 + b0·kp)·s + b0·ki = (s + p)³`. A gain that would have to be
/// negative (a model already faster than `p`) is 0.
pub fn pole_placement_pid(b0: f64, a1: f64, a0: f64, pole_rad_s: f64) -> (f64, f64, f64) {
    let p = pole_rad_s;
    (
        ((3.0 * p * p - a0) / b0).max(0.0),
        p * p * p / b0,
        ((3.0 * p - a1) / b0).max(0.0),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The characteristic polynomial of the loop has the wanted triple root.
        #[test]
        fn pole_placement_gives_a_triple_pole(b0 in 0.01f64..1e4, a1 in 0.1f64..50.0,
                                              a0 in 1.0f64..1e4, scale in 1.5f64..10.0) {
            let p = scale * a0.sqrt().max(a1);
            let (kp, ki, kd) = pole_placement_pid(b0, a1, a0, p);
            let c = [a1 + b0 * kd, a0 + b0 * kp, b0 * ki];
            let want = [3.0 * p, 3.0 * p * p, p * p * p];
            for (got, want) in c.iter().zip(want) {
                prop_assert!((got - want).abs() <= 1e-9 * want, "{} vs {}", got, want);
            }
        }
    }

    #[test]
    fn rules_give_the_classic_table() {
        let zn = ZieglerNichols::from_ultimate(ZieglerNicholsKind::Pid, 10.0, 2.0).unwrap();
        assert_eq!((zn.kp, zn.ti_s, zn.td_s), (6.0, 1.0, 0.25));
        assert_eq!(zn.parallel(), (6.0, 6.0, 1.5));
        let pi = ZieglerNichols::from_ultimate(ZieglerNicholsKind::Pi, 10.0, 2.4).unwrap();
        assert!((pi.kp - 4.5).abs() < 1e-12 && (pi.ti_s - 2.0).abs() < 1e-12);
        let p = ZieglerNichols::from_ultimate(ZieglerNicholsKind::P, 10.0, 2.0).unwrap();
        assert_eq!(p.parallel(), (5.0, 0.0, 0.0));
    }

    #[test]
    fn bad_ultimate_values_are_named() {
        let e = ZieglerNichols::from_ultimate(ZieglerNicholsKind::Pi, -1.0, 1.0).unwrap_err();
        assert_eq!(e, TuningError::UltimateGain(-1.0));
        assert!(e.to_string().contains("Ku = -1"));
        let e = ZieglerNichols::from_ultimate(ZieglerNicholsKind::Pi, 1.0, f64::NAN).unwrap_err();
        assert!(matches!(e, TuningError::UltimatePeriod(v) if v.is_nan()));
    }

    /// On `1/(s + 1)³` (Ku = 8, Tu = 2π/√3 s) the ZN PID gives a stable loop with the rules'
    /// typical quarter-decay-like overshoot (between 20 % and 70 %) and no steady-state error.
    #[test]
    fn zn_pid_stabilises_a_third_order_lag() {
        let tu = 2.0 * std::f64::consts::PI / 3f64.sqrt();
        let zn = ZieglerNichols::from_ultimate(ZieglerNicholsKind::Pid, 8.0, tu).unwrap();
        let (kp, ki, kd) = zn.parallel();
        let dt = 1e-3;
        let (mut x, mut integral, mut y_prev, mut peak) = ([0.0f64; 3], 0.0, 0.0, 0.0f64);
        for _ in 0..40_000 {
            let y = x[2];
            let e = 1.0 - y;
            integral += ki * e * dt;
            let u = kp * e + integral - kd * (y - y_prev) / dt;
            y_prev = y;
            x[0] += dt * (u - x[0]);
            x[1] += dt * (x[0] - x[1]);
            x[2] += dt * (x[1] - x[2]);
            peak = peak.max(x[2]);
        }
        assert!((x[2] - 1.0).abs() < 1e-3, "final {}", x[2]);
        assert!(peak > 1.2 && peak < 1.7, "peak {peak}");
    }
}
