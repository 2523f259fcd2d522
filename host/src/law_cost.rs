//! The control laws' step cost on the MCU: each law is configured in turn on one firmware and
//! driven by a scripted sequence of Sensor frames (no plant: the measurement trails a smooth
//! reference, as in tracking), and the cost of every step is read from its Actuate frame.
//!
//! The same scripts run in-process and under QEMU give the Actuate sequences that the end-to-end
//! tests compare bit for bit.

use plantlab_hil::link::Link;
use plantlab_hil::qemu;
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_hil::transport::{LinkError, Transport};
use plantlab_shared::params::{
    CascadeOutput, CascadeParams, FrictionCompensation, FuzzyPidParams, LoopIo, LuGreParams,
    MlpParams, PidParams, PiezoStageParams, PrandtlIshlinskiiModel, PrandtlIshlinskiiParams,
    RbfParams, SecondOrderModel, SlidingModeParams, TaskSpaceLaw, TaskSpaceParams, ThrustMap,
    TwoLinkArm,
};
use plantlab_shared::{Actuate, Channels, Configure, ControllerConfig, Frame, Sensor};
use std::f64::consts::PI;
use std::path::PathBuf;
use std::time::Duration;

/// A law, its configuration and the Sensor frames that drive it.
#[derive(Debug, Clone)]
pub struct LawScript {
    /// Name in the bench lines, `mcu_<name>_instructions`.
    pub name: &'static str,
    /// What it runs, e.g. `fuzzy PID, one loop`.
    pub what: &'static str,
    /// The configuration sent.
    pub controller: ControllerConfig,
    /// The Sensor frames, in order.
    pub sensors: Vec<Sensor>,
}

/// Sensor frames of `steps` periods of `dt_s` on `channels` channels: a raised-cosine
/// reference of `amplitude` counts with a period of 400 steps, the measurement trailing it by
/// 5 steps at 98 % of its value (both start at 0).
pub fn tracking_script(steps: usize, dt_s: f64, channels: usize, amplitude: f64) -> Vec<Sensor> {
    let reference = |k: f64| amplitude * (1.0 - (2.0 * PI * k / 400.0).cos()) / 2.0;
    (0..steps)
        .map(|k| {
            let r = reference(k as f64).round() as i32;
            let y = (0.98 * reference((k as f64 - 5.0).max(0.0))).round() as i32;
            let ch = |v: i32| Channels::from_slice(&vec![v; channels]).unwrap_or_default();
            Sensor {
                seq: k as u32 + 1,
                t_us: (k as f64 * dt_s * 1e6).round() as u32,
                y: ch(y),
                r: ch(r),
            }
        })
        .collect()
}

/// Sensor frames of `steps` periods of 1 ms for the two-link arm ([`TwoLinkArm::LAB`]): the
/// reference a 0.05 m circle in 4 s (1 µm counts), the joint angles (1e-5 rad counts) those of the
/// circle 5 steps earlier, by elbow-up inverse kinematics.
pub fn arm_script(steps: usize) -> Vec<Sensor> {
    let [l1, l2] = TwoLinkArm::LAB.length_m.map(f64::from);
    let target = |k: f64| {
        let a = 2.0 * PI * k.max(0.0) * 1e-3 / 4.0;
        [0.2 + 0.05 * a.cos(), 0.15 + 0.05 * a.sin()]
    };
    let inverse = |[x, y]: [f64; 2]| {
        let c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        let q2 = c2.clamp(-1.0, 1.0).acos();
        [y.atan2(x) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos()), q2]
    };
    (0..steps)
        .map(|k| {
            let q = inverse(target(k as f64 - 5.0)).map(|v| (v / 1e-5).round() as i32);
            let r = target(k as f64).map(|v| (v / 1e-6).round() as i32);
            Sensor {
                seq: k as u32 + 1,
                t_us: k as u32 * 1000,
                y: Channels::from_slice(&q).unwrap_or_default(),
                r: Channels::from_slice(&r).unwrap_or_default(),
            }
        })
        .collect()
}

/// A seed-5-like actuator for the Prandtl–Ishlinskii inverse: 10 play operators 15 V apart,
/// 3.6 µm/V in all.
pub fn seed5_play_model() -> PrandtlIshlinskiiModel {
    let weight = |i: usize| {
        if i == 0 {
            2.6e-6
        } else {
            0.2e-6 * (-0.2 * i as f32).exp()
        }
    };
    PrandtlIshlinskiiModel {
        thresholds_v: (0..10).map(|i| 15.0 * i as f32).collect(),
        weights_m_per_v: (0..10).map(weight).collect(),
    }
}

/// Every law of this build with a representative configuration and `steps` scripted periods.
pub fn law_scripts(steps: usize) -> Vec<LawScript> {
    let piezo = PiezoStageParams::seed1(true);
    let pid = PidParams {
        io: LoopIo::LAB_1KHZ,
        kp: 2.0,
        ki_per_s: 40.0,
        kd_s: 0.05,
        derivative_filter_s: 5e-3,
    };
    let mut fuzzy = FuzzyPidParams::seed5(LoopIo::LAB_1KHZ);
    fuzzy.e_scale = 3.0e4;
    fuzzy.ec_scale = 3.0e3;
    let sliding = SlidingModeParams {
        io: LoopIo {
            dt_s: 1e-2,
            sensor_lsb: 1e-4,
            u_min: 0.0,
            u_max: 100.0,
            ..LoopIo::LAB_1KHZ
        },
        lambda_per_s: 8.0,
        lambda_i_per_s2: 16.0,
        k: 20.0,
        boundary_layer: 0.5,
        model: SecondOrderModel {
            a0_per_s2: 30.0,
            a1_per_s: 9.0,
            b: 1.8,
            c: 0.0,
        },
        derivative_filter_s: 10e-3,
    };
    let play = PrandtlIshlinskiiParams {
        io: LoopIo::PIEZO_10KHZ,
        kp_v_per_m: 1e4,
        ki_v_per_m_s: 2e7,
        model: seed5_play_model(),
    };
    let cascade = CascadeParams {
        io: LoopIo {
            sensor_lsb: 1e-5,
            dac_lsb: 1.0,
            ..LoopIo::LAB_1KHZ
        },
        inner_kp: 8.0,
        inner_kd_s: 2.62,
        outer_kp: 0.8,
        outer_ki_per_s: 3.5,
        outer_loop: true,
        inner_reference_limit: 0.5,
        derivative_filter_s: 2e-3,
        output: CascadeOutput::DifferentialThrust(ThrustMap::SEED3),
    };
    vec![
        LawScript {
            name: "bw_inverse_pi",
            what: "Bouc–Wen inverse + PI, one axis",
            controller: ControllerConfig::PiezoStage(piezo),
            sensors: tracking_script(steps, 1e-4, 1, 80_000.0),
        },
        LawScript {
            name: "bw_inverse_pi_xy",
            what: "Bouc–Wen inverse + PI, both axes of the XY stage",
            controller: ControllerConfig::PiezoStage(piezo),
            sensors: tracking_script(steps, 1e-4, 2, 80_000.0),
        },
        LawScript {
            name: "pid",
            what: "PID, one loop",
            controller: ControllerConfig::Pid(pid),
            sensors: tracking_script(steps, 1e-3, 1, 5_000.0),
        },
        LawScript {
            name: "fuzzy_pid",
            what: "fuzzy self-tuning PID, one loop",
            controller: ControllerConfig::FuzzyPid(fuzzy),
            sensors: tracking_script(steps, 1e-3, 1, 1_000.0),
        },
        LawScript {
            name: "sliding_mode",
            what: "sliding mode, one loop",
            controller: ControllerConfig::SlidingMode(sliding),
            sensors: tracking_script(steps, 1e-2, 1, 20_000.0),
        },
        LawScript {
            name: "pi_inverse",
            what: "Prandtl–Ishlinskii inverse (10 operators) + PI, one axis",
            controller: ControllerConfig::PrandtlIshlinskii(play),
            sensors: tracking_script(steps, 1e-4, 1, 3_000.0),
        },
        LawScript {
            name: "mtj_lugre",
            what: "modified transpose Jacobian + LuGre compensator, 2 joints",
            controller: ControllerConfig::TaskSpace(TaskSpaceParams::lab_arm(
                TaskSpaceLaw::ModifiedTransposeJacobian {
                    e_max_m: [2e-3, 2e-3],
                    e_dot_max_m_s: [2e-2, 2e-2],
                    k_max: 0.9,
                },
                FrictionCompensation::LuGre(LuGreParams::SEED2_CFA),
            )),
            sensors: arm_script(steps),
        },
        LawScript {
            name: "rbf",
            what: "transpose Jacobian + adaptive RBF compensator (25 centres), 2 joints",
            controller: ControllerConfig::TaskSpace(TaskSpaceParams::lab_arm(
                TaskSpaceLaw::TransposeJacobian,
                FrictionCompensation::Rbf(RbfParams::LAB_ARM),
            )),
            sensors: arm_script(steps),
        },
        LawScript {
            name: "mlp",
            what: "3-12-1 MLP inverse-model feedforward, one axis",
            controller: ControllerConfig::Mlp(MlpParams::untrained(
                LoopIo::PIEZO_10KHZ,
                0x9e37_79b9,
            )),
            sensors: tracking_script(steps, 1e-4, 1, 5_000.0),
        },
        LawScript {
            name: "cascade",
            what: "inner PD + outer PI cascade, 1-DOF multirotor with its PWM map",
            controller: ControllerConfig::Cascade(cascade),
            sensors: tracking_script(steps, 1e-3, 1, 10_000.0),
        },
    ]
}

/// Configure `script`'s law on `link` and send its Sensor frames one at a time, collecting the
/// Actuate answering each (an error when one does not arrive within `timeout`).
pub fn run_script<T: Transport>(
    link: &mut Link<T>,
    choice: &FirmwareChoice,
    script: &LawScript,
    timeout: Duration,
) -> Result<Vec<Actuate>, LinkError> {
    let cfg = Configure {
        link: choice.link_config(),
        controller: script.controller.clone(),
    };
    link.configure(&cfg, Duration::from_secs(5))?;
    let mut answers = Vec::with_capacity(script.sensors.len());
    for sensor in &script.sensors {
        let seq = sensor.seq;
        let answer = link.exchange(&Frame::Sensor(sensor.clone()), timeout, |f| match f {
            Frame::Actuate(a) if a.seq == seq => Some(a),
            _ => None,
        })?;
        answers.push(answer.ok_or(LinkError::Timeout {
            what: "Actuate",
            waited: timeout,
            transport: link.describe(),
        })?);
    }
    Ok(answers)
}

/// Instructions per step of a law under QEMU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCost {
    /// Most instructions of one step.
    pub max: f64,
    /// Mean instructions per step.
    pub mean: f64,
}

/// The cost of the steps `answers` report, in instructions of a `cost_clock_hz` counter under
/// `-icount shift`.
pub fn step_cost(answers: &[Actuate], cost_clock_hz: u32, icount_shift: u32) -> StepCost {
    let instructions =
        |a: &Actuate| qemu::ticks_to_instructions(a.cost, cost_clock_hz, icount_shift);
    let max = answers.iter().map(instructions).fold(0.0, f64::max);
    let mean = answers.iter().map(instructions).sum::<f64>() / answers.len().max(1) as f64;
    StepCost { max, mean }
}

/// Run every law of [`law_scripts`] for `steps` periods on the MCU image `elf` under QEMU and
/// return each one's script and step cost.
pub fn measure_law_costs(elf: PathBuf, steps: usize) -> anyhow::Result<Vec<(LawScript, StepCost)>> {
    let choice = FirmwareChoice::Qemu { elf: Some(elf) };
    let mut session = Session::open(&choice)?;
    let clock = session.hello().cost_clock_hz;
    let shift = session.icount_shift().unwrap_or(qemu::ICOUNT_SHIFT);
    let timeout = choice.response_timeout();
    law_scripts(steps)
        .into_iter()
        .map(|script| {
            let answers = run_script(session.link_mut(), &choice, &script, timeout)?;
            let cost = step_cost(&answers, clock, shift);
            Ok((script, cost))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_law_runs_in_process_without_flags() {
        let choice = FirmwareChoice::InProcess;
        let mut session = Session::open(&choice).unwrap();
        for script in law_scripts(400) {
            let answers =
                run_script(session.link_mut(), &choice, &script, Duration::from_secs(1)).unwrap();
            assert_eq!(answers.len(), 400, "{}", script.name);
            let flagged = answers.iter().filter(|a| a.flags.0 != 0).count();
            assert_eq!(flagged, 0, "{}: {flagged} steps flagged", script.name);
        }
    }

    #[test]
    fn cost_is_converted_from_ticks() {
        let a = |cost| Actuate {
            seq: 1,
            u: Channels::new(),
            cost,
            flags: Default::default(),
        };
        let c = step_cost(&[a(160), a(480)], 25_000_000, 6);
        assert!(
            (c.max - 300.0).abs() < 1e-9 && (c.mean - 200.0).abs() < 1e-9,
            "{c:?}"
        );
    }
}
