//! XY piezo stage law (seed 1; X alone for a single-axis stage): per axis, Bouc–Wen inverse
//! feedforward plus PI with anti-windup, all in fixed point; outputs in DAC counts.

use crate::bouc_wen::{BoucWenInverse, BoucWenInverseConfig, BoucWenRangeError};
use crate::controller::{Controller, StepFlags};
use crate::fixed::{volts_to_q16, VoltsToDac, ONE_VOLT};
use crate::pi::{Pi, PiConfig, PiRangeError};
use plantlab_shared::params::{axis_field, PiezoStageParams};
use plantlab_shared::{Channels, ErrorCode, ErrorReport};

/// Number of axes of the stage.
pub const AXES: usize = 2;

/// Immutable per-axis configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisConfig {
    pi: PiConfig,
    bouc_wen: BoucWenInverseConfig,
    /// Safe output, DAC counts.
    dac_safe: i32,
}

/// Per-axis state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct AxisState {
    pi: Pi,
    bouc_wen: BoucWenInverse,
}

/// The seed-1 XY stage law.
#[derive(Debug, Clone, PartialEq)]
pub struct PiezoStage {
    axes: [AxisConfig; AXES],
    state: [AxisState; AXES],
    feedforward: bool,
    /// Q15.16 volts → DAC counts.
    q16_to_dac: VoltsToDac,
}

fn bad(field: &'static str, value: f32) -> ErrorReport {
    ErrorReport::new(ErrorCode::BadConfiguration, field, value)
}

impl PiezoStage {
    /// Build the law, or report the first parameter that is invalid or does not fit the
    /// fixed-point formats: [`PiezoStageParams::validate`] with the limits of
    /// `plantlab_shared::params::limits`, which the formats hold (see [`crate::bouc_wen`],
    /// [`crate::pi`]); a conversion that still failed would name its field too.
    pub fn new(p: &PiezoStageParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(|e| bad(e.field, e.value))?;
        let q16_to_dac = VoltsToDac::new(1.0 / (p.dac_lsb_v as f64 * ONE_VOLT as f64))
            .ok_or(bad("dac_lsb_v", p.dac_lsb_v))?;
        let mut axes = [None; AXES];
        for (i, (slot, a)) in axes.iter_mut().zip(p.axes.iter()).enumerate() {
            let field = |name| axis_field(i, name);
            let (u_min, u_max) = (volts_to_q16(a.u_min_v), volts_to_q16(a.u_max_v));
            let pi = PiConfig::new(
                a.kp_v_per_m,
                a.ki_v_per_m_s,
                p.dt_s,
                p.sensor_lsb_m,
                u_min,
                u_max,
            )
            .map_err(|e| match e {
                PiRangeError::Kp => bad(field("kp_v_per_m"), a.kp_v_per_m),
                PiRangeError::Ki => bad(field("ki_v_per_m_s"), a.ki_v_per_m_s),
                PiRangeError::Span => bad(field("u_max_v"), a.u_max_v),
            })?;
            let bw = &a.bouc_wen;
            let bouc_wen = BoucWenInverseConfig::new(bw, a.gain_m_per_v, p.sensor_lsb_m).map_err(
                |e| match e {
                    BoucWenRangeError::Alpha => bad(field("bouc_wen.alpha"), bw.alpha),
                    BoucWenRangeError::Beta => bad(field("bouc_wen.beta_per_v"), bw.beta_per_v),
                    BoucWenRangeError::Gain => bad(field("gain_m_per_v"), a.gain_m_per_v),
                },
            )?;
            *slot = Some(AxisConfig {
                pi,
                bouc_wen,
                dac_safe: q16_to_dac.mul(volts_to_q16(a.u_safe_v)),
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

/// One axis: feedforward, PI, model update; the DAC counts and whether the limits cut.
#[inline(always)]
fn axis_step(
    cfg: &AxisConfig,
    st: &mut AxisState,
    feedforward: bool,
    q16_to_dac: VoltsToDac,
    y: i32,
    r: i32,
) -> (i32, bool) {
    let u_ff = if feedforward {
        st.bouc_wen.feedforward(&cfg.bouc_wen, r)
    } else {
        0
    };
    let out = st.pi.step(&cfg.pi, r.saturating_sub(y), u_ff);
    if feedforward {
        st.bouc_wen.observe(&cfg.bouc_wen, out.u);
    }
    (q16_to_dac.mul(out.u), out.saturated)
}

impl Controller for PiezoStage {
    /// One period for the axes the Sensor frame carries: both (X, Y), or X alone for a
    /// single-axis stage (then one output). No channel, or fewer references than measurements,
    /// is a bad input.
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let axes = y.len().min(AXES);
        let (Some(y), Some(r), true) = (y.get(..axes), r.get(..axes), axes > 0) else {
            self.safe_output(u);
            return StepFlags {
                saturated: false,
                bad_input: true,
            };
        };
        u.clear();
        let mut saturated = false;
        let axes = self.axes.iter().zip(self.state.iter_mut());
        for ((cfg, st), (&y, &r)) in axes.zip(y.iter().zip(r)) {
            let (dac, sat) = axis_step(cfg, st, self.feedforward, self.q16_to_dac, y, r);
            saturated |= sat;
            // Capacity is MAX_CHANNELS ≥ AXES, so the push cannot fail.
            let _ = u.push(dac);
        }
        StepFlags {
            saturated,
            bad_input: false,
        }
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
        let f = law.step(&[], &[], &mut u);
        assert!(f.bad_input);
        assert_eq!(u.as_slice(), &[0, 0]);
        let f = law.step(&[1, 1], &[1], &mut u);
        assert!(f.bad_input);
        assert_eq!(u.as_slice(), &[0, 0]);
    }

    #[test]
    fn a_single_axis_frame_drives_x_alone_as_in_the_two_axis_run() {
        let p = PiezoStageParams::seed1(true);
        let (mut one, mut two) = (PiezoStage::new(&p).unwrap(), PiezoStage::new(&p).unwrap());
        let (mut u1, mut u2) = (Channels::new(), Channels::new());
        for k in 0..400 {
            let (y, r) = (k * 150, k * 160);
            assert!(!one.step(&[y], &[r], &mut u1).bad_input);
            two.step(&[y, 0], &[r, 0], &mut u2);
            assert_eq!(u1.len(), 1);
            assert_eq!(u1[0], u2[0], "step {k}");
        }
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
