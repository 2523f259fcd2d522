//! XY piezo stage law (seed 1): per axis, Bouc–Wen inverse feedforward plus PI with
//! anti-windup, all in fixed point; outputs in DAC counts.

use crate::bouc_wen::{BoucWenInverse, BoucWenInverseConfig};
use crate::controller::{Controller, StepFlags};
use crate::fixed::{volts_to_q16, Scale, ONE_VOLT};
use crate::pi::{Pi, PiConfig};
use plantlab_shared::params::PiezoStageParams;
use plantlab_shared::{Channels, ErrorCode, ErrorReport};

/// Axes of the stage.
pub const AXES: usize = 2;

/// Immutable coefficients of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisConfig {
    pi: PiConfig,
    bouc_wen: BoucWenInverseConfig,
    /// Safe drive, DAC counts.
    dac_safe: i32,
    /// Drive limits, DAC counts.
    dac_min: i32,
    dac_max: i32,
}

/// State of one axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct AxisState {
    pi: Pi,
    bouc_wen: BoucWenInverse,
}

/// The configured two-axis law with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct PiezoStage {
    axes: [AxisConfig; AXES],
    state: [AxisState; AXES],
    feedforward: bool,
    /// Q15.16 volts → DAC counts.
    q16_to_dac: Scale,
}

fn bad(field: &'static str, value: f32) -> ErrorReport {
    ErrorReport::new(ErrorCode::BadConfiguration, field, value)
}

impl PiezoStage {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &PiezoStageParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(|e| bad(e.field, e.value))?;
        let q16_to_dac = Scale::new(1.0 / (p.dac_lsb_v as f64 * ONE_VOLT as f64))
            .ok_or(bad("dac_lsb_v", p.dac_lsb_v))?;
        let mut axes = [None; AXES];
        for (slot, a) in axes.iter_mut().zip(p.axes.iter()) {
            let (u_min, u_max) = (volts_to_q16(a.u_min_v), volts_to_q16(a.u_max_v));
            let pi = PiConfig::new(
                a.kp_v_per_m,
                a.ki_v_per_m_s,
                p.dt_s,
                p.sensor_lsb_m,
                u_min,
                u_max,
            )
            .ok_or(bad("kp_v_per_m", a.kp_v_per_m))?;
            let bouc_wen = BoucWenInverseConfig::new(&a.bouc_wen, a.gain_m_per_v, p.sensor_lsb_m)
                .ok_or(bad("gain_m_per_v", a.gain_m_per_v))?;
            *slot = Some(AxisConfig {
                pi,
                bouc_wen,
                dac_safe: q16_to_dac.mul(volts_to_q16(a.u_safe_v)),
                dac_min: q16_to_dac.mul(u_min),
                dac_max: q16_to_dac.mul(u_max),
            });
        }
        let [Some(x), Some(y)] = axes else {
            return Err(bad("axes", f32::NAN));
        };
        Ok(Self {
            axes: [x, y],
            state: [AxisState::default(); AXES],
            feedforward: p.feedforward,
            q16_to_dac,
        })
    }
}

impl Controller for PiezoStage {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        if y.len() < AXES || r.len() < AXES {
            self.safe_output(u);
            return StepFlags {
                saturated: false,
                bad_input: true,
            };
        }
        u.clear();
        let mut flags = StepFlags::default();
        for (((cfg, st), &y), &r) in self.axes.iter().zip(self.state.iter_mut()).zip(y).zip(r) {
            let u_ff = if self.feedforward {
                st.bouc_wen.feedforward(&cfg.bouc_wen, r)
            } else {
                0
            };
            let out = st.pi.step(&cfg.pi, r.saturating_sub(y), u_ff);
            if self.feedforward {
                st.bouc_wen.observe(&cfg.bouc_wen, out.u);
            }
            flags.saturated |= out.saturated;
            let dac = self.q16_to_dac.mul(out.u).clamp(cfg.dac_min, cfg.dac_max);
            // Capacity is MAX_CHANNELS ≥ AXES, so the push cannot fail.
            let _ = u.push(dac);
        }
        flags
    }

    fn safe_output(&self, u: &mut Channels) {
        u.clear();
        for cfg in &self.axes {
            let _ = u.push(cfg.dac_safe);
        }
    }

    fn reset(&mut self) {
        self.state = [AxisState::default(); AXES];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_stay_within_dac_limits_for_any_input() {
        let mut law = PiezoStage::new(&PiezoStageParams::seed1(true)).unwrap();
        let mut u = Channels::new();
        for (y, r) in [
            (i32::MIN, i32::MAX),
            (i32::MAX, i32::MIN),
            (0, 80_000),
            (0, 0),
        ] {
            for _ in 0..50 {
                let f = law.step(&[y, y], &[r, r], &mut u);
                assert!(!f.bad_input);
                // −30 V … 150 V at 180 V / 65 535 per count.
                assert!(u.iter().all(|&c| (-10_923..=54_613).contains(&c)), "{u:?}");
            }
        }
        let f = law.step(&[1], &[1], &mut u);
        assert!(f.bad_input);
        assert_eq!(u.as_slice(), &[0, 0]);
    }

    #[test]
    fn bad_configuration_names_the_field() {
        let mut p = PiezoStageParams::seed1(true);
        p.axes[1].bouc_wen.beta_per_v = 0.0;
        let e = PiezoStage::new(&p).unwrap_err();
        assert_eq!(e.code, ErrorCode::BadConfiguration);
        assert_eq!(e.field.as_str(), "axes[1].bouc_wen.beta_per_v");
    }
}
