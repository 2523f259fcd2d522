//! Seed 2 study (Naghibi, Pirmohamadi & Moosavian 2018): a two-link planar arm with LuGre joint
//! friction. (1) The friction is identified by the Cuttlefish algorithm and by Glowworm swarm
//! optimisation (PSO for reference) from the seed's two experiments; (2) the identified friction
//! goes into the model-based compensators, and four task-space laws — MTJ + MB, TJ + MB,
//! TJ + RBF network, computed torque + MB — track a circle on the simulated arm in HIL;
//! (3) each law's step cost on the MCU; (4) sim-to-real: a joint-space run on the "real" arm
//! (extra Stribeck stiction in the joints, encoder noise) diagnosed against the joint's linear
//! design model.

use super::Study;
use crate::diagnose::data::Record;
use crate::diagnose::nominal::zoh_discretise;
use crate::diagnose::NominalSpec;
use crate::identify::lugre::{self, LuGre, Optimiser, Seed2Run};
use crate::plot::{Curve, Panel};
use plantlab_hil::effects::{SensorNoise, StribeckFriction};
use plantlab_hil::plant::arm::{forward_kinematics, Arm, ArmParams};
use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::qemu;
use plantlab_hil::record::RunMeta;
use plantlab_hil::runner::{RunOptions, RunStats, Sample};
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_shared::params::{
    FrictionCompensation, LoopIo, LuGreParams, PidParams, RbfParams, TaskSpaceLaw, TaskSpaceParams,
    TwoLinkArm,
};
use plantlab_shared::ControllerConfig;
use plotters::style::RGBColor;
use serde::Serialize;
use std::f64::consts::PI;

/// Control period of every run, in s (the arm plant's 1 kHz).
pub const DT_S: f64 = 1e-3;
/// Centre of the task-space circle, in m.
pub const CIRCLE_CENTRE_M: [f64; 2] = [0.2, 0.15];
/// Radius of the circle, in m.
pub const CIRCLE_RADIUS_M: f64 = 0.05;
/// Period of one lap, in s.
pub const CIRCLE_PERIOD_S: f64 = 4.0;
/// One count of the task-space reference the laws receive, in m.
pub const TASK_LSB_M: f64 = 1e-6;

/// Cost evaluations per identification stage (full study: as `plantlab identify lugre`).
const EVALUATIONS_FULL: usize = 4000;
const EVALUATIONS_SHORT: usize = 2000;
/// Laps of the circle.
const LAPS_FULL: f64 = 2.0;
const LAPS_SHORT: f64 = 0.5;
/// Periods of each law measured under QEMU when the study itself runs in-process.
const COST_STEPS: usize = 1000;
/// Sim-to-real: record length, in s, and the block over which velocity and torque are averaged.
const JOINT_RUN_FULL_S: f64 = 20.0;
const JOINT_RUN_SHORT_S: f64 = 6.0;
const BLOCK: usize = 5;

/// MTJ's weight on the previous step's torque at zero error, as the seed writes it (Eq. 27):
/// `k_i = exp(−(|e_i|/e_max,i + |ė_i|/ė_max,i))`, so at rest on the path the delayed torque
/// is carried whole and the law integrates `Jᵀ(Kp·e + Kd·ė)`.
pub const MTJ_K_MAX: f32 = 1.0;
/// A leaky MTJ shown beside it (not the seed's): the weight scaled by 0.9, a first-order lag
/// of about 10 steps whose low-frequency gain is 1/(1 − 0.9) = 10 times TJ's.
pub const MTJ_K_MAX_LEAKY: f32 = 0.9;

/// The four laws of the seed's comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskLaw {
    /// Modified transpose Jacobian + LuGre model-based compensator.
    MtjModelBased,
    /// Transpose Jacobian + LuGre model-based compensator.
    TjModelBased,
    /// Transpose Jacobian + adaptive RBF-network compensator.
    TjRbf,
    /// Computed torque + LuGre model-based compensator.
    ComputedTorqueModelBased,
}

impl TaskLaw {
    /// In the seed's order (Fig. 6 A–D).
    pub const ALL: [TaskLaw; 4] = [
        TaskLaw::MtjModelBased,
        TaskLaw::TjModelBased,
        TaskLaw::TjRbf,
        TaskLaw::ComputedTorqueModelBased,
    ];

    /// Label, e.g. `MTJ + MB`.
    pub fn label(self) -> &'static str {
        match self {
            TaskLaw::MtjModelBased => "MTJ + MB",
            TaskLaw::TjModelBased => "TJ + MB",
            TaskLaw::TjRbf => "TJ + RBF",
            TaskLaw::ComputedTorqueModelBased => "CT + MB",
        }
    }

    /// File stem, e.g. `mtj_mb`.
    pub fn file_stem(self) -> &'static str {
        match self {
            TaskLaw::MtjModelBased => "mtj_mb",
            TaskLaw::TjModelBased => "tj_mb",
            TaskLaw::TjRbf => "tj_rbf",
            TaskLaw::ComputedTorqueModelBased => "ct_mb",
        }
    }

    /// The firmware configuration of this law on the seed arm plant, with `friction` in the
    /// model-based compensator: joint counts and torque counts of the plant
    /// ([`ArmParams::seed2`]), 1 µm reference counts, Kp 400 N/m and Kd 8 N·s/m for the
    /// Jacobian laws; computed torque with acceleration gains 400 /s² and 40 /s (critically
    /// damped at 20 rad/s) on the link model with the rotor inertias folded in. MTJ weights
    /// the delayed torque as the seed writes it ([`MTJ_K_MAX`]).
    pub fn config(self, friction: LuGreParams) -> ControllerConfig {
        self.config_with_mtj_k_max(friction, MTJ_K_MAX)
    }

    /// [`TaskLaw::config`] with MTJ's delayed-torque weight scaled by `mtj_k_max` (0..=1;
    /// the other laws have none).
    pub fn config_with_mtj_k_max(self, friction: LuGreParams, mtj_k_max: f32) -> ControllerConfig {
        let model_based = FrictionCompensation::LuGre(friction);
        let (law, compensation) = match self {
            TaskLaw::MtjModelBased => (
                TaskSpaceLaw::ModifiedTransposeJacobian {
                    e_max_m: [2e-3, 2e-3],
                    e_dot_max_m_s: [2e-2, 2e-2],
                    k_max: mtj_k_max,
                },
                model_based,
            ),
            TaskLaw::TjModelBased => (TaskSpaceLaw::TransposeJacobian, model_based),
            TaskLaw::TjRbf => (
                TaskSpaceLaw::TransposeJacobian,
                FrictionCompensation::Rbf(RbfParams::LAB_ARM),
            ),
            TaskLaw::ComputedTorqueModelBased => (TaskSpaceLaw::ComputedTorque, model_based),
        };
        let plant = ArmParams::seed2();
        let mut p = TaskSpaceParams::lab_arm(law, compensation);
        p.dt_s = DT_S as f32;
        p.joint_lsb_rad = plant.sensor.lsb as f32;
        p.task_lsb_m = TASK_LSB_M as f32;
        p.torque_lsb_nm = plant.dac_lsb_n_m as f32;
        p.torque_limit_nm = plant.torque_limit_n_m as f32;
        p.arm = design_arm(&plant);
        if self == TaskLaw::ComputedTorqueModelBased {
            p.kp_n_per_m = [400.0, 400.0];
            p.kd_n_s_per_m = [40.0, 40.0];
        }
        ControllerConfig::TaskSpace(p)
    }
}

/// The arm as the laws know it: the plant's links, with the rotor inertias J1, J2 folded into
/// the link inertias as `I1 + J1 − J2`, `I2 + J2` (the firmware's model has no rotor term): H11
/// and H22 exact, H12 too large by J2.
pub fn design_arm(p: &ArmParams) -> TwoLinkArm {
    let [j1, j2] = p.rotor_inertia_kg_m2;
    let [i1, i2] = p.link_inertia_kg_m2;
    TwoLinkArm {
        length_m: p.link_length_m.map(|v| v as f32),
        mass_kg: p.link_mass_kg.map(|v| v as f32),
        com_m: p.com_m.map(|v| v as f32),
        inertia_kg_m2: [(i1 + j1 - j2) as f32, (i2 + j2) as f32],
        gravity_m_s2: p.gravity_m_per_s2 as f32,
    }
}

/// The desired tip position at `t`, in m: a circle of [`CIRCLE_RADIUS_M`] about
/// [`CIRCLE_CENTRE_M`], counter-clockwise from its rightmost point, one lap in
/// [`CIRCLE_PERIOD_S`].
pub fn circle(t: f64) -> [f64; 2] {
    let a = 2.0 * PI * t / CIRCLE_PERIOD_S;
    [
        CIRCLE_CENTRE_M[0] + CIRCLE_RADIUS_M * a.cos(),
        CIRCLE_CENTRE_M[1] + CIRCLE_RADIUS_M * a.sin(),
    ]
}

/// Elbow-up inverse kinematics of a two-link arm with link lengths `l`: the joint angles that put
/// the tip at `p` (clamped to the reachable annulus), in rad.
pub fn inverse_kinematics(l: [f64; 2], p: [f64; 2]) -> [f64; 2] {
    let [l1, l2] = l;
    let c2 = (p[0] * p[0] + p[1] * p[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    let q2 = c2.clamp(-1.0, 1.0).acos();
    let q1 = p[1].atan2(p[0]) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
    [q1, q2]
}

/// Task-space tracking errors of one run, in m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TaskErrors {
    /// RMS of `xd − x` and `yd − y`.
    pub rms_m: [f64; 2],
    /// Largest `|xd − x|`, `|yd − y|`.
    pub max_m: [f64; 2],
    /// RMS of the distance `‖xd − x‖`.
    pub rms_distance_m: f64,
}

/// Tip positions (from the measured joint angles) and references of `samples`, in m.
fn tip_paths(samples: &[Sample], links: [f64; 2]) -> Vec<([f64; 2], [f64; 2])> {
    samples
        .iter()
        .map(|s| {
            (
                forward_kinematics(links, [s.y[0], s.y[1]]),
                [s.r[0], s.r[1]],
            )
        })
        .collect()
}

/// The errors of tip paths `(x, xd)`.
pub fn task_errors(paths: &[([f64; 2], [f64; 2])]) -> TaskErrors {
    let n = paths.len().max(1) as f64;
    let mut sq = [0.0; 2];
    let mut max_m = [0.0f64; 2];
    for (x, xd) in paths {
        for i in 0..2 {
            let e = xd[i] - x[i];
            sq[i] += e * e;
            max_m[i] = max_m[i].max(e.abs());
        }
    }
    TaskErrors {
        rms_m: sq.map(|s| (s / n).sqrt()),
        max_m,
        rms_distance_m: ((sq[0] + sq[1]) / n).sqrt(),
    }
}

/// One law's tracking run.
#[derive(Debug, Clone)]
pub struct TrackingRun {
    /// Which law.
    pub law: TaskLaw,
    /// Its errors.
    pub errors: TaskErrors,
    /// The recorded periods (references in m, joint angles in rad).
    pub samples: Vec<Sample>,
    /// Link statistics.
    pub stats: RunStats,
}

/// Run `law` configured as `config` (e.g. [`TaskLaw::config`]) for `steps` periods on the
/// seed arm, starting at rest on the circle's first point. The reference goes to the firmware
/// in [`TASK_LSB_M`] counts; the returned samples hold it in m.
pub fn track(
    session: &mut Session,
    firmware: &FirmwareChoice,
    law: TaskLaw,
    config: &ControllerConfig,
    steps: usize,
    seed: u64,
) -> anyhow::Result<TrackingRun> {
    let params = ArmParams::seed2();
    let links = params.link_length_m;
    let mut arm = Arm::new(params)?;
    arm.set_state(inverse_kinematics(links, circle(0.0)), [0.0; 2]);
    // The runner quantises references with the plant's encoder LSB; scaling them by
    // encoder LSB / TASK_LSB_M makes the counts the firmware receives 1 µm each.
    let scale = arm.sensor(0).lsb / TASK_LSB_M;
    let reference = |t: f64, r: &mut [f64]| {
        for (ri, p) in r.iter_mut().zip(circle(t)) {
            *ri = p * scale;
        }
    };
    let opts = RunOptions {
        dt_s: DT_S,
        steps,
        seed,
        response_timeout: firmware.response_timeout(),
    };
    let mut samples = Vec::with_capacity(steps);
    let stats = session.run(config, &mut arm, &reference, &opts, |s| {
        let mut s = *s;
        s.r[0] /= scale;
        s.r[1] /= scale;
        samples.push(s);
    })?;
    let errors = task_errors(&tip_paths(&samples, links));
    Ok(TrackingRun {
        law,
        errors,
        samples,
        stats,
    })
}

/// Instructions of one control step on the MCU (under QEMU `-icount`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct McuCost {
    /// Most instructions of one step.
    pub max: f64,
    /// Mean instructions per step.
    pub mean: f64,
}

/// The step cost of the answered periods of `samples`, from the session's cost clock.
fn mcu_cost(samples: &[Sample], session: &Session) -> McuCost {
    let clock = session.hello().cost_clock_hz;
    let shift = session.icount_shift().unwrap_or(qemu::ICOUNT_SHIFT);
    let costs: Vec<f64> = samples
        .iter()
        .filter(|s| s.answered)
        .map(|s| qemu::ticks_to_instructions(s.cost, clock, shift))
        .collect();
    McuCost {
        max: costs.iter().copied().fold(0.0, f64::max),
        mean: costs.iter().sum::<f64>() / costs.len().max(1) as f64,
    }
}

/// One optimiser's identified friction and final costs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IdentifiedFriction {
    /// The optimiser.
    pub optimiser: Optimiser,
    /// The identified parameters.
    pub params: LuGre,
    /// Static stage cost, N²·m².
    pub static_cost: f64,
    /// Dynamic stage cost, rad².
    pub dynamic_cost: f64,
    /// Cost evaluations spent, static and dynamic stage.
    pub evaluations: [usize; 2],
}

/// The study's key numbers.
#[derive(Debug, Clone)]
pub struct Seed2Outcome {
    /// CFA, GSO and PSO identifications.
    pub identified: Vec<IdentifiedFriction>,
    /// Task-space errors of each law, in [`TaskLaw::ALL`] order.
    pub tracking: Vec<(TaskLaw, TaskErrors)>,
    /// Task-space errors of MTJ + MB with the leaky weight [`MTJ_K_MAX_LEAKY`] (not ranked).
    pub leaky_mtj: TaskErrors,
    /// Step cost of each law on the MCU, when measured.
    pub mcu_cost: Option<Vec<(TaskLaw, McuCost)>>,
    /// The sim-to-real verdict (effect name).
    pub verdict: String,
}

impl Seed2Outcome {
    /// The identification by `o`.
    pub fn by(&self, o: Optimiser) -> Option<&IdentifiedFriction> {
        self.identified.iter().find(|i| i.optimiser == o)
    }

    /// The errors of `law`.
    pub fn errors(&self, law: TaskLaw) -> Option<&TaskErrors> {
        self.tracking
            .iter()
            .find(|(l, _)| *l == law)
            .map(|(_, e)| e)
    }
}

/// The identified friction in the firmware's form.
fn firmware_friction(l: &LuGre) -> LuGreParams {
    LuGreParams {
        fc_nm: l.fc as f32,
        fs_nm: l.fs as f32,
        stribeck_rad_s: l.ws as f32,
        sigma0_nm_per_rad: l.sigma0 as f32,
        sigma1_nm_s_per_rad: l.sigma1 as f32,
        sigma2_nm_s_per_rad: l.sigma2 as f32,
    }
}

/// Run the Seed 2 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    run_study(study).map(|_| ())
}

/// Run the Seed 2 study into `study` and return its key numbers.
pub fn run_study(study: &mut Study) -> anyhow::Result<Seed2Outcome> {
    study.paragraph(
        "The seed (Naghibi, Pirmohamadi & Moosavian, Modares Mech. Eng. 18(1), 2018) controls a \
         planar two-link arm in task space with the modified transpose effective Jacobian \
         (MTJ) and a model-based (MB) LuGre friction compensator, whose parameters it \
         identifies with the Cuttlefish algorithm (CFA) and Glowworm swarm optimisation (GSO), \
         and compares MTJ + MB with TJ + MB, TJ + an adaptive RBF network and computed torque \
         (CT) + MB. Its link data are not legible: the arm here is the plant `arm` \
         (`hil-sim/plants/arm.toml`: two 0.2 m links of 0.3 and 0.2 kg, Faulhaber-class motors \
         with 66:1 gearboxes, rotor inertia 2.5e-3 kg·m² at each joint, ±1 N·m, encoders of \
         270 336 counts per revolution, horizontal), with the seed's CFA LuGre friction on both \
         joints.",
    );
    let identified = identification(study)?;
    let cfa = identified
        .iter()
        .find(|r| r.optimiser == Optimiser::Cfa)
        .map(|r| r.params)
        .ok_or_else(|| anyhow::anyhow!("no CFA identification"))?;
    let friction = firmware_friction(&cfa);
    let mut session = Session::open(&study.opts.firmware)?;
    let firmware = session.describe();
    study.note(&format!("firmware: {firmware}"));
    let runs = tracking(study, &mut session, friction, &firmware)?;
    let leaky_mtj = leaky_mtj(study, &mut session, friction, &firmware, &runs)?;
    let mcu_cost = step_costs(study, &session, &runs, friction)?;
    let verdict = sim_to_real(study, &mut session, &firmware)?;
    fidelity(study);
    Ok(Seed2Outcome {
        identified: identified
            .iter()
            .map(|r| IdentifiedFriction {
                optimiser: r.optimiser,
                params: r.params,
                static_cost: r.static_stage.cost,
                dynamic_cost: r.dynamic_stage.cost,
                evaluations: [r.static_stage.evaluations, r.dynamic_stage.evaluations],
            })
            .collect(),
        tracking: runs.iter().map(|r| (r.law, r.errors)).collect(),
        leaky_mtj,
        mcu_cost,
        verdict,
    })
}

/// The identified friction of every optimiser as TOML (`[cfa]`, `[gso]`, `[pso]` tables in the
/// firmware's `LuGreParams` form, each with its final costs).
#[derive(Serialize)]
struct IdentifiedToml {
    kind: &'static str,
    evaluations_per_stage: usize,
    cfa: OptimiserToml,
    gso: OptimiserToml,
    pso: OptimiserToml,
}

#[derive(Serialize)]
struct OptimiserToml {
    static_cost_n2m2: f64,
    dynamic_cost_rad2: f64,
    friction: LuGreParams,
}

/// One LuGre parameter: name, unit and accessor.
type LuGreParameter = (&'static str, &'static str, fn(&LuGre) -> f64);

/// The six LuGre parameters in the seed's table order (Table 6: static, Table 7: dynamic).
const LUGRE_PARAMETERS: [LuGreParameter; 6] = [
    ("Fc", "N·m", |l| l.fc),
    ("Fs", "N·m", |l| l.fs),
    ("ωs", "rad/s", |l| l.ws),
    ("σ2", "N·m·s/rad", |l| l.sigma2),
    ("σ0", "N·m/rad", |l| l.sigma0),
    ("σ1", "N·m·s/rad", |l| l.sigma1),
];

/// The largest relative deviation `|got − reference| / |reference|` over the six parameters,
/// with the parameter's name.
fn largest_deviation(got: &LuGre, reference: &LuGre) -> (f64, &'static str) {
    LUGRE_PARAMETERS
        .iter()
        .map(|(name, _, get)| {
            (
                (get(got) - get(reference)).abs() / get(reference).abs(),
                *name,
            )
        })
        .fold((0.0, "none"), |a, b| if b.0 > a.0 { b } else { a })
}

fn identification(study: &mut Study) -> anyhow::Result<Vec<Seed2Run>> {
    let evaluations = if study.is_short() {
        EVALUATIONS_SHORT
    } else {
        EVALUATIONS_FULL
    };
    study.note(&format!(
        "identifying the LuGre friction: CFA, GSO, PSO, {evaluations} evaluations a stage"
    ));
    let runs = lugre::identify_seed2(evaluations, study.opts.seed)?;
    study.section("LuGre identification by CFA and GSO (the seed's Tables 6 and 7)");
    study.paragraph(&format!(
        "The seed gives no measured records, only its identified values. Its two experiments \
         are repeated on a joint whose friction is the seed's CFA column: the Stribeck curve \
         from constant-velocity torques at 40 velocities, {:.0e} to {} rad/s both ways (the \
         seed's Fig. 5 axis; noise {:.0e} N·m), \
         then σ0, σ1 from the angle under a constant {} N·m torque below breakaway (inertia \
         {:.0e} kg·m², noise {:.0e} rad). Each optimiser gets {evaluations} cost evaluations \
         a stage (the seed's own budget is not legible); cost `Σ(τ_measured − τ_model)²` \
         (static) and `Σ(θ_measured − θ_model)²` (dynamic). GSO with the seed's legible \
         settings (50 agents, ρ 0.4, γ 0.3, nt 4, β 0.05, s 0.03). PSO is shown for reference.",
        lugre::STATIC_SPEED_RAD_S.0,
        lugre::STATIC_SPEED_RAD_S.1,
        lugre::STATIC_NOISE_NM,
        lugre::PRESLIDING_TORQUE_NM,
        lugre::PRESLIDING_INERTIA,
        lugre::PRESLIDING_NOISE_RAD
    ));
    let axes = |b: &crate::identify::search_space::Bounds| -> String {
        b.names
            .iter()
            .zip(b.lo.iter().zip(&b.hi))
            .map(|(n, (lo, hi))| format!("`{n}` {lo:.3}..{hi:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    study.paragraph(&format!(
        "Every optimiser searches the same box on the same axes, static: {}; dynamic: {}. \
         ωs is searched on a log axis because it spans three decades (on a linear axis nine \
         tenths of the range lie above the seed's 0.22 rad/s). Near both ends of that range \
         the cost is flat in ωs (the bump vanishes, or becomes an offset), and a search whose \
         points stick to the faces of the box stops there with σ2 on its face too: CFA \
         reflects a coordinate that leaves the box back into it (clamped, `R·P` and \
         `best + V·(best − P)` keep it on the face).",
        axes(&lugre::static_bounds()),
        axes(&lugre::dynamic_bounds()),
    ));
    let seed_gso = LuGre::SEED2_GSO;
    let seed_cfa = LuGre::SEED2_CFA;
    let run = |o: Optimiser| runs.iter().find(|r| r.optimiser == o);
    let (Some(cfa), Some(gso), Some(pso)) = (
        run(Optimiser::Cfa),
        run(Optimiser::Gso),
        run(Optimiser::Pso),
    ) else {
        anyhow::bail!("the identification did not return all three optimisers");
    };
    let rows = |params: &[LuGreParameter]| -> Vec<Vec<String>> {
        params
            .iter()
            .map(|(name, unit, get)| {
                vec![
                    format!("{name} ({unit})"),
                    format!("{}", get(&seed_cfa)),
                    format!("{}", get(&seed_gso)),
                    format!("{:.4}", get(&cfa.params)),
                    format!("{:.4}", get(&gso.params)),
                    format!("{:.4}", get(&pso.params)),
                ]
            })
            .collect()
    };
    let header = [
        "parameter",
        "seed CFA",
        "seed GSO",
        "plantlab CFA",
        "plantlab GSO",
        "plantlab PSO",
    ];
    study.paragraph("**Table 6 — static parameters** (the true values are the seed's CFA column).");
    study.table(&header, &rows(&LUGRE_PARAMETERS[..4]));
    study.paragraph("**Table 7 — dynamic parameters.**");
    study.table(&header, &rows(&LUGRE_PARAMETERS[4..]));
    let (seed_gap, seed_gap_at) = largest_deviation(&seed_gso, &seed_cfa);
    let (gap, gap_at) = largest_deviation(&gso.params, &cfa.params);
    let recovered: Vec<String> = [cfa, gso, pso]
        .iter()
        .map(|r| {
            let (d, at) = largest_deviation(&r.params, &seed_cfa);
            format!("{} to {:.1} % (worst: {at})", r.optimiser.name(), 100.0 * d)
        })
        .collect();
    let agreement = if gap <= seed_gap {
        format!(
            "reproduced: here GSO's parameters are within {:.1} % of CFA's (worst: {gap_at})",
            100.0 * gap
        )
    } else {
        format!(
            "**not reproduced** at this budget: here GSO's parameters are {:.0} % off CFA's \
             at worst ({gap_at}; the budget table below shows where GSO gets with more)",
            100.0 * gap
        )
    };
    let cheaper = |a: f64, b: f64| if a <= b { "lower" } else { "**higher**" };
    study.paragraph(&format!(
        "Largest relative error against the true friction: {}. The seed's two columns agree \
         to within {:.0} % (worst: {seed_gap_at}), i.e. CFA and GSO identify the same \
         friction — {agreement}. CFA's final cost is {} than GSO's in the static stage and \
         {} in the dynamic stage.",
        recovered.join("; "),
        100.0 * seed_gap,
        cheaper(cfa.static_stage.cost, gso.static_stage.cost),
        cheaper(cfa.dynamic_stage.cost, gso.dynamic_stage.cost),
    ));
    let mut cost_rows = Vec::new();
    for n in lugre::checkpoints(evaluations) {
        let mut r = vec![n.to_string()];
        for run in [cfa, gso, pso] {
            r.push(format!(
                "{:.3e}",
                lugre::cost_at(&run.static_stage.trace, n)
            ));
            r.push(format!(
                "{:.3e}",
                lugre::cost_at(&run.dynamic_stage.trace, n)
            ));
        }
        cost_rows.push(r);
    }
    study.paragraph(
        "Best cost after N evaluations (static in N²·m², dynamic in rad²; the seed compares \
         the optimisers by their final parameters only).",
    );
    study.table(
        &[
            "N",
            "CFA static",
            "CFA dynamic",
            "GSO static",
            "GSO dynamic",
            "PSO static",
            "PSO dynamic",
        ],
        &cost_rows,
    );
    gso_budget_check(study, evaluations, &cfa.params)?;
    study.plot(
        "lugre_comparison.svg",
        "LuGre identification (seed 2): best cost against evaluations",
        &lugre::comparison_panels(&runs),
    )?;
    let entry = |r: &Seed2Run| OptimiserToml {
        static_cost_n2m2: r.static_stage.cost,
        dynamic_cost_rad2: r.dynamic_stage.cost,
        friction: firmware_friction(&r.params),
    };
    let toml_text = toml::to_string(&IdentifiedToml {
        kind: "lugre_identification",
        evaluations_per_stage: evaluations,
        cfa: entry(cfa),
        gso: entry(gso),
        pso: entry(pso),
    })?;
    study.write_file("lugre_identified.toml", toml_text.as_bytes())?;
    study.paragraph(
        "Identified parameters: `lugre_identified.toml` (`[cfa.friction]` is the firmware's \
         `LuGreParams`, the form the model-based compensators below are configured with).",
    );
    Ok(runs)
}

/// The GSO static stage again with these multiples of the study's budget (the seed's Table 5
/// reads 1 000 000 iterations, as legible).
const GSO_BUDGET_FACTORS_FULL: [usize; 2] = [10, 100];
const GSO_BUDGET_FACTORS_SHORT: [usize; 1] = [10];

/// Is GSO's shortfall its budget? Its static stage on the same samples with larger budgets,
/// against CFA's parameters `cfa` at the study's budget of `evaluations`.
fn gso_budget_check(study: &mut Study, evaluations: usize, cfa: &LuGre) -> anyhow::Result<()> {
    let factors: &[usize] = if study.is_short() {
        &GSO_BUDGET_FACTORS_SHORT
    } else {
        &GSO_BUDGET_FACTORS_FULL
    };
    let seed = study.opts.seed;
    // The static samples `identify_seed2` draws with the same seed.
    let samples = lugre::static_samples(&LuGre::SEED2_CFA, lugre::STATIC_NOISE_NM, seed);
    let cost = |x: &[f64]| lugre::static_cost(x, &samples);
    let mut rows = Vec::new();
    let mut closed_at = None;
    for &factor in factors {
        let budget = evaluations * factor;
        study.note(&format!("GSO static stage with {budget} evaluations"));
        let o = Optimiser::Gso.minimise(&lugre::static_bounds(), &cost, budget, seed)?;
        let params = lugre::static_params(&o.x, cfa);
        let LuGre {
            fc, fs, ws, sigma2, ..
        } = params;
        let (gap, gap_at) = largest_deviation(&params, cfa);
        if gap <= 0.2 && closed_at.is_none() {
            closed_at = Some(budget);
        }
        rows.push(vec![
            budget.to_string(),
            format!("{:.3e}", o.cost),
            format!("{fc:.4}"),
            format!("{fs:.4}"),
            format!("{ws:.4}"),
            format!("{sigma2:.4}"),
            format!("{:.1} % ({gap_at})", 100.0 * gap),
        ]);
    }
    study.paragraph(
        "GSO's budget: its static stage again on the same samples with larger budgets (the \
         seed's Table 5 reads 1 000 000 iterations, as legible).",
    );
    study.table(
        &[
            "GSO evaluations",
            "static cost N²·m²",
            "Fc",
            "Fs",
            "ωs",
            "σ2",
            "largest deviation from CFA",
        ],
        &rows,
    );
    study.paragraph(&match closed_at {
        Some(budget) => format!(
            "With {budget} evaluations GSO's static parameters come within 20 % of CFA's (the \
             seed's own spread): GSO's shortfall above is its budget."
        ),
        None => format!(
            "**Not reproduced** even with {}× the budget: GSO's static parameters stay more \
             than 20 % off CFA's: with the seed's legible settings GSO does not reach CFA's \
             friction at any budget tried.",
            factors.last().copied().unwrap_or(1)
        ),
    });
    Ok(())
}

/// Colours of the reference and the four laws.
const COLOURS: [RGBColor; 5] = [
    RGBColor(0, 0, 0),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

fn tracking(
    study: &mut Study,
    session: &mut Session,
    friction: LuGreParams,
    firmware: &str,
) -> anyhow::Result<Vec<TrackingRun>> {
    let (laps, steps) = tracking_length(study);
    let links = ArmParams::seed2().link_length_m;
    let mut runs = Vec::new();
    for law in TaskLaw::ALL {
        study.note(&format!("tracking: {}", law.label()));
        let run = track(
            session,
            &study.opts.firmware,
            law,
            &law.config(friction),
            steps,
            study.opts.seed,
        )?;
        let meta = circle_meta(study, &format!("circle_{}", law.file_stem()), firmware);
        let name = format!("circle_{}.csv", law.file_stem());
        study.run_csv(&name, meta, 2, 2, &run.samples, &run.stats)?;
        runs.push(run);
    }
    tracking_report(study, &runs, friction, laps, links)?;
    Ok(runs)
}

/// Laps of the circle and control periods of each tracking run.
fn tracking_length(study: &Study) -> (f64, usize) {
    let laps = if study.is_short() {
        LAPS_SHORT
    } else {
        LAPS_FULL
    };
    (laps, (laps * CIRCLE_PERIOD_S / DT_S).round() as usize)
}

/// The run header of a circle run called `case`.
fn circle_meta(study: &Study, case: &str, firmware: &str) -> RunMeta {
    RunMeta {
        plant: "arm".into(),
        case: case.into(),
        firmware: firmware.into(),
        dt_s: DT_S,
        seed: study.opts.seed,
        effects: "none".into(),
        units: (
            "N·m".into(),
            "rad (y0, y1: joint angles; r0, r1: tip reference x, y in m)".into(),
        ),
    }
}

/// The tracking section: the four laws' errors, the ranking against the seed's, the paths.
fn tracking_report(
    study: &mut Study,
    runs: &[TrackingRun],
    friction: LuGreParams,
    laps: f64,
    links: [f64; 2],
) -> anyhow::Result<()> {
    study.section("Task-space tracking: MTJ + MB, TJ + MB, TJ + RBF, CT + MB");
    study.paragraph(&format!(
        "The seed's trajectory is not legible; the tip follows a circle of radius {} m about \
         ({}, {}) m, one lap in {} s ({}, starting at rest on the circle), at 1 kHz. \
         The model-based compensators use the CFA-identified friction above (σ0 {:.3}, σ1 \
         {:.3}, Fc {:.4}, Fs {:.4}, ωs {:.4}, σ2 {:.4}). TJ and MTJ: Kp 400 N/m, Kd 8 N·s/m; \
         MTJ weights the previous step's torque by `exp(−(|e|/2 mm + |ė|/20 mm/s))` as the \
         seed writes it; \
         RBF: 25 Gaussians per joint over ±3 rad/s, adapted online; CT: acceleration gains \
         400 /s², 40 /s on the link model with the rotor inertias folded in (H12 too large \
         by 2.5e-3 kg·m²). Errors are `xd − x` with x from the measured joint angles (the \
         encoder's 2.3e-5 rad is 9 µm at the tip).",
        CIRCLE_RADIUS_M,
        CIRCLE_CENTRE_M[0],
        CIRCLE_CENTRE_M[1],
        CIRCLE_PERIOD_S,
        if laps == 1.0 {
            "one lap".to_string()
        } else {
            format!("{laps} laps")
        },
        friction.sigma0_nm_per_rad,
        friction.sigma1_nm_s_per_rad,
        friction.fc_nm,
        friction.fs_nm,
        friction.stribeck_rad_s,
        friction.sigma2_nm_s_per_rad
    ));
    let best = runs
        .iter()
        .min_by(|a, b| a.errors.rms_distance_m.total_cmp(&b.errors.rms_distance_m))
        .map(|r| r.law);
    let rows: Vec<Vec<String>> = runs
        .iter()
        .map(|r| {
            let e = &r.errors;
            vec![
                r.law.label().into(),
                format!("{:.4}", e.rms_m[0] * 1e3),
                format!("{:.4}", e.rms_m[1] * 1e3),
                format!("{:.4}", e.max_m[0] * 1e3),
                format!("{:.4}", e.max_m[1] * 1e3),
                format!("{:.4}", e.rms_distance_m * 1e3),
                if Some(r.law) == best {
                    "smallest".into()
                } else {
                    "larger".into()
                },
                if r.law == TaskLaw::MtjModelBased {
                    "smallest".into()
                } else {
                    "larger".into()
                },
            ]
        })
        .collect();
    study.table(
        &[
            "law",
            "RMS x mm",
            "RMS y mm",
            "max x mm",
            "max y mm",
            "RMS ‖e‖ mm",
            "plantlab rank",
            "seed (Fig. 7)",
        ],
        &rows,
    );
    let mut ranked: Vec<&TrackingRun> = runs.iter().collect();
    ranked.sort_by(|a, b| a.errors.rms_distance_m.total_cmp(&b.errors.rms_distance_m));
    let mtj = runs
        .iter()
        .find(|r| r.law == TaskLaw::MtjModelBased)
        .ok_or_else(|| anyhow::anyhow!("no MTJ + MB run"))?;
    let ranking = match ranked.as_slice() {
        [first, second, ..] if first.law == TaskLaw::MtjModelBased => format!(
            "reproduced: MTJ + MB has the smallest RMS ‖e‖, {:.4} mm, {:.0} % below the next, \
             {} ({:.4} mm)",
            first.errors.rms_distance_m * 1e3,
            100.0 * (1.0 - first.errors.rms_distance_m / second.errors.rms_distance_m),
            second.law.label(),
            second.errors.rms_distance_m * 1e3
        ),
        [first, ..] => format!(
            "**not reproduced**: {} has the smallest RMS ‖e‖, {:.4} mm, against MTJ + MB's \
             {:.4} mm",
            first.law.label(),
            first.errors.rms_distance_m * 1e3,
            mtj.errors.rms_distance_m * 1e3
        ),
        [] => "no runs".into(),
    };
    study.paragraph(&format!(
        "The seed shows its task-space errors only as plots (Fig. 7 A–D, not legible in the \
         text available); its result is the ranking — MTJ + MB tracks with the smallest \
         error — which the last column gives: {ranking}. Runs: `circle_<law>.csv`."
    ));
    let paths: Vec<Vec<([f64; 2], [f64; 2])>> =
        runs.iter().map(|r| tip_paths(&r.samples, links)).collect();
    let mut path_curves = vec![Curve {
        label: "reference".into(),
        color: COLOURS[0],
        points: paths
            .first()
            .map(|p| p.iter().map(|(_, xd)| (xd[0], xd[1])).collect())
            .unwrap_or_default(),
    }];
    for (k, (run, p)) in runs.iter().zip(&paths).enumerate() {
        path_curves.push(Curve {
            label: run.law.label().into(),
            color: COLOURS[1 + k % 4],
            points: p.iter().map(|(x, _)| (x[0], x[1])).collect(),
        });
    }
    study.plot(
        "task_paths.svg",
        "Tip paths on the circle (seed Fig. 6)",
        &[Panel {
            title: "tip path".into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            curves: path_curves,
        }],
    )?;
    let error_panel = |axis: usize, name: &str| Panel {
        title: format!("{name} error"),
        x_label: "t (s)".into(),
        y_label: format!("{name}d − {name} (mm)"),
        curves: runs
            .iter()
            .zip(&paths)
            .enumerate()
            .map(|(k, (run, p))| Curve {
                label: run.law.label().into(),
                color: COLOURS[1 + k % 4],
                points: run
                    .samples
                    .iter()
                    .zip(p)
                    .map(|(s, (x, xd))| (s.t, (xd[axis] - x[axis]) * 1e3))
                    .collect(),
            })
            .collect(),
    };
    study.plot(
        "task_errors.svg",
        "Task-space tracking errors (seed Fig. 7)",
        &[error_panel(0, "x"), error_panel(1, "y")],
    )?;
    Ok(())
}

/// MTJ + MB again with the leaky weight [`MTJ_K_MAX_LEAKY`], beside the as-written law (not
/// ranked): its task-space errors.
fn leaky_mtj(
    study: &mut Study,
    session: &mut Session,
    friction: LuGreParams,
    firmware: &str,
    runs: &[TrackingRun],
) -> anyhow::Result<TaskErrors> {
    let (_, steps) = tracking_length(study);
    study.note("tracking: MTJ + MB, leaky weight");
    let law = TaskLaw::MtjModelBased;
    let config = law.config_with_mtj_k_max(friction, MTJ_K_MAX_LEAKY);
    let run = track(
        session,
        &study.opts.firmware,
        law,
        &config,
        steps,
        study.opts.seed,
    )?;
    let case = "circle_mtj_leaky_mb";
    let meta = circle_meta(study, case, firmware);
    study.run_csv(&format!("{case}.csv"), meta, 2, 2, &run.samples, &run.stats)?;
    let rms_mm = |law: TaskLaw| {
        runs.iter()
            .find(|r| r.law == law)
            .map_or(f64::NAN, |r| r.errors.rms_distance_m * 1e3)
    };
    study.paragraph(&format!(
        "MTJ as written carries the previous torque whole at zero error (k = {MTJ_K_MAX}), an \
         integrator of `Jᵀ(Kp·e + Kd·ė)`; the clamp to the torque limit bounds it. Beside it, \
         not ranked: a leaky MTJ with k scaled by {MTJ_K_MAX_LEAKY} (about 10× TJ's \
         low-frequency gain) tracks with RMS ‖e‖ {:.4} mm, against {:.4} mm for MTJ as \
         written and {:.4} mm for TJ + MB. Run: `{case}.csv`.",
        run.errors.rms_distance_m * 1e3,
        rms_mm(TaskLaw::MtjModelBased),
        rms_mm(TaskLaw::TjModelBased),
    ));
    Ok(run.errors)
}

fn step_costs(
    study: &mut Study,
    session: &Session,
    runs: &[TrackingRun],
    friction: LuGreParams,
) -> anyhow::Result<Option<Vec<(TaskLaw, McuCost)>>> {
    study.section("Step cost of each law on the MCU");
    let measured = match &study.opts.firmware {
        FirmwareChoice::Qemu { .. } => {
            study.paragraph(
                "From the tracking runs above (every period): the Cortex-M4 binary under \
                 QEMU `-icount`, instructions = SysTick ticks × 40 ns / 64 ns.",
            );
            Some(
                runs.iter()
                    .map(|r| (r.law, mcu_cost(&r.samples, session)))
                    .collect(),
            )
        }
        FirmwareChoice::InProcess if !study.is_short() => {
            study.note("step cost: the four laws on the MCU binary under QEMU");
            match qemu_costs(study, friction) {
                Ok(costs) => {
                    study.paragraph(&format!(
                        "The study ran in-process (the cost there is host time); the step \
                         cost was measured on the Cortex-M4 binary under QEMU `-icount`: each \
                         law tracking the same circle for its first {COST_STEPS} periods, \
                         instructions = SysTick ticks × 40 ns / 64 ns."
                    ));
                    Some(costs)
                }
                Err(e) => {
                    study.paragraph(&format!(
                        "Not measured: the MCU binary under QEMU could not be run ({e:#}). \
                         `plantlab reproduce arm-lugre --firmware qemu` measures it from the \
                         tracking runs."
                    ));
                    None
                }
            }
        }
        _ => {
            study.paragraph(
                "Not measured in this run: the firmware's cost clock here is not the MCU's. \
                 `plantlab reproduce arm-lugre --firmware qemu` measures every law's step on \
                 the Cortex-M4 binary under QEMU (the full in-process study does too, when \
                 QEMU is installed); `plantlab bench` gives `mcu_mtj_lugre_instructions` and \
                 `mcu_rbf_instructions` from scripted frames.",
            );
            None
        }
    };
    if let Some(costs) = &measured {
        let rows: Vec<Vec<String>> = costs
            .iter()
            .map(|(law, c)| {
                vec![
                    law.label().into(),
                    format!("{:.0}", c.max),
                    format!("{:.0}", c.mean),
                    format!("{:.0}", 168e6 / c.max.max(1.0) / 1e3),
                ]
            })
            .collect();
        study.table(
            &[
                "law",
                "instructions / step (max)",
                "mean",
                "≤ kHz on a 168 MHz M4",
            ],
            &rows,
        );
        let cheapest = costs
            .iter()
            .min_by(|a, b| a.1.mean.total_cmp(&b.1.mean))
            .map_or("none", |(law, _)| law.label());
        let verdict = if cheapest == TaskLaw::MtjModelBased.label() {
            "MTJ + MB is the cheapest here too".to_string()
        } else {
            format!(
                "**not reproduced**: here {cheapest} is the cheapest; MTJ's delayed-torque \
                 weights cost two exponentials a step"
            )
        };
        study.paragraph(&format!(
            "The seed claims MTJ + MB needs the least computation of the four, without \
             figures: {verdict}. (kHz: 168 MHz over the most instructions of one step, an \
             upper bound.)"
        ));
    }
    Ok(measured)
}

fn qemu_costs(study: &Study, friction: LuGreParams) -> anyhow::Result<Vec<(TaskLaw, McuCost)>> {
    let choice = FirmwareChoice::Qemu { elf: None };
    let mut session = Session::open(&choice)?;
    TaskLaw::ALL
        .iter()
        .map(|&law| {
            let run = track(
                &mut session,
                &choice,
                law,
                &law.config(friction),
                COST_STEPS,
                study.opts.seed,
            )?;
            Ok((law, mcu_cost(&run.samples, &session)))
        })
        .collect()
}

/// The "real" arm's extra friction: worn joint bearings with stiction.
fn real_stiction() -> StribeckFriction {
    StribeckFriction {
        coulomb: Some(0.03),
        static_level: Some(0.06),
        stribeck_velocity: Some(0.02),
        viscous: Some(0.0),
    }
}

/// Encoder noise of the "real" arm, in rad RMS.
const REAL_NOISE_RAD: f64 = 5e-5;

/// Joint-1 reference of the sim-to-real run, in rad: two slow sines (reversals at varied
/// speeds; accelerations small enough that joint 2, unpowered, stays stuck in its friction).
fn joint_reference(t: f64) -> f64 {
    0.4 * (2.0 * PI * 0.2 * t).sin() + 0.15 * (2.0 * PI * 0.53 * t + 1.0).sin()
}

/// The report's Fidelity table.
fn fidelity(study: &mut Study) {
    use super::Fidelity::{AsWritten, Missing, Substituted};
    study.fidelity(&[
        (
            "two-link planar arm (masses and lengths not legible)",
            Substituted,
            "a small lab arm, documented in `hil-sim/plants/arm.toml`",
        ),
        ("LuGre joint friction", AsWritten, ""),
        (
            "identified Fc, Fs, σ2, ωs, σ0, σ1 (Tables 6–7)",
            AsWritten,
            "Table 6's columns read Fc, Fs, σ2, ωs, the reading Fig. 5 (±8 rad/s, ±0.15 N·m) fits",
        ),
        (
            "CFA and GSO identification, static then dynamic stage",
            AsWritten,
            "",
        ),
        (
            "MTJ τ = Jᵀ(Kp·e + Kd·ė) + k·τ(t − Δt)",
            AsWritten,
            "a leaky variant (k scaled by 0.9) is shown beside it, outside the ranking",
        ),
        (
            "TJ, computed torque, adaptive RBF compensator",
            AsWritten,
            "",
        ),
        (
            "task-space error plots (Fig. 7)",
            Missing,
            "not legible: the ranking is compared",
        ),
    ]);
}

fn sim_to_real(study: &mut Study, session: &mut Session, firmware: &str) -> anyhow::Result<String> {
    let mut params = ArmParams::seed2();
    params.effects.stribeck_friction = Some(real_stiction());
    params.effects.sensor_noise = Some(SensorNoise {
        rms: Some(REAL_NOISE_RAD),
    });
    let extra = real_stiction();
    let [extra_fc, extra_fs, extra_ws] =
        [extra.coulomb, extra.static_level, extra.stribeck_velocity].map(|v| v.unwrap_or(0.0));
    let effects = format!(
        "stribeck_friction(coulomb={extra_fc}, static_level={extra_fs}, \
         stribeck_velocity={extra_ws}) on both joints over the seed's LuGre friction, \
         sensor_noise(rms={REAL_NOISE_RAD:e} rad)"
    );
    let spec = PlantSpec::Arm(params.clone());
    let mut plant = spec.build()?;
    let duration = if study.is_short() {
        JOINT_RUN_SHORT_S
    } else {
        JOINT_RUN_FULL_S
    };
    let steps = (duration / DT_S).round() as usize;
    let controller = ControllerConfig::Pid(PidParams {
        io: LoopIo {
            dt_s: DT_S as f32,
            sensor_lsb: params.sensor.lsb as f32,
            dac_lsb: params.dac_lsb_n_m as f32,
            u_min: -params.torque_limit_n_m as f32,
            u_max: params.torque_limit_n_m as f32,
            u_safe: 0.0,
        },
        kp: 4.0,
        ki_per_s: 8.0,
        kd_s: 0.3,
        derivative_filter_s: 2e-3,
    });
    study.note("sim-to-real: joint-1 run on the \"real\" arm");
    let reference = |t: f64, r: &mut [f64]| {
        if let Some(r0) = r.first_mut() {
            *r0 = joint_reference(t);
        }
    };
    let (samples, stats) = study.hil_run(
        session,
        &controller,
        plant.as_mut(),
        &reference,
        DT_S,
        steps,
    )?;
    let meta = RunMeta {
        plant: "arm".into(),
        case: "real_joint1_pid".into(),
        firmware: firmware.into(),
        dt_s: DT_S,
        seed: study.opts.seed,
        effects: effects.clone(),
        units: ("N·m".into(), "rad".into()),
    };
    study.run_csv("real_joint1_pid.csv", meta, 2, 2, &samples, &stats)?;
    // Joint 1's torque and velocity, each a mean over BLOCK periods (the velocity from the
    // angle's change over the block: one encoder count in a period is 23 mrad/s).
    let block_dt = BLOCK as f64 * DT_S;
    let blocks: Vec<(f64, f64)> = samples
        .windows(BLOCK + 1)
        .step_by(BLOCK)
        .map(|w| {
            let u = w[..BLOCK].iter().map(|s| s.u[0]).sum::<f64>() / BLOCK as f64;
            (u, (w[BLOCK].y[0] - w[0].y[0]) / block_dt)
        })
        .collect();
    let record = Record::new(
        "real arm, joint 1: torque (N·m) → velocity (rad/s)",
        block_dt,
        blocks.iter().map(|b| b.0).collect(),
        blocks.iter().map(|b| b.1).collect(),
    );
    // The joint's design model: rigid inertia H11 (stretched arm) with the viscous σ2 only.
    let h11 = joint1_inertia(&params);
    let sigma2 = params.friction.map_or(0.0, |f| f.stribeck.viscous);
    let tf = zoh_discretise(&[1.0], &[h11, sigma2], block_dt).map_err(anyhow::Error::msg)?;
    study.section("The \"real\" arm: a joint-1 record");
    study.paragraph(&format!(
        "Record: joint 1 under a joint-space PID (kp 4 N·m/rad, ki 8 N·m/(rad·s), kd 0.3 \
         N·m·s/rad) following `0.4·sin(2π·0.2t) + 0.15·sin(2π·0.53t + 1)` rad for {duration} s, \
         joint 2 unpowered (held by its friction); torque and velocity as means over blocks \
         of {BLOCK} periods (`real_joint1_pid.csv`). Design model: the joint as a rigid \
         inertia H11 = {h11:.4} kg·m² with the viscous σ2 = {sigma2} N·m·s/rad, \
         `ω/τ = 1/(H11·s + σ2)`, discretised under a zero-order hold — the linear model a \
         joint loop is designed on; the friction beyond σ2 (the seed's LuGre and the rig's \
         extra stiction) is what the diagnosis should find."
    ));
    let d = study.sim_to_real(&effects, record, None, &NominalSpec::TransferFunction(tf))?;
    let (lugre_fc, lugre_fs) = params.friction.map_or((0.0, 0.0), |f| {
        (f.stribeck.coulomb, f.stribeck.static_level)
    });
    let reduction_of = |effect: &str| {
        d.candidates
            .iter()
            .find(|c| c.effect == effect)
            .map_or(0.0, |c| c.reduction)
    };
    let judgement = match d.verdict.effect.as_str() {
        "stribeck_friction" => "it names the rig's friction, Stribeck curve and all".to_string(),
        "coulomb_friction" => format!(
            "it names the Coulomb part of the rig's friction, the larger part of the gap \
             (the Stribeck model, which also fits the breakaway bump, closes {:.1} % against \
             {:.1} %)",
            100.0 * reduction_of("stribeck_friction"),
            100.0 * reduction_of("coulomb_friction")
        ),
        other => format!("**not found**: it names `{other}`, not a friction"),
    };
    study.paragraph(&format!(
        "What the design model leaves out: all of the joint friction beyond σ2 — the seed's \
         LuGre (Fc {lugre_fc}, Fs {lugre_fs} N·m) plus the rig's extra stiction (Fc \
         {extra_fc}, Fs {extra_fs} N·m), a Coulomb level of {:.3} N·m and a breakaway of \
         {:.3} N·m in all — and the encoder noise, which adds no structure to find. The \
         verdict is `{}`: {judgement}.",
        lugre_fc + extra_fc,
        lugre_fs + extra_fs,
        d.verdict.effect
    ));
    Ok(d.verdict.effect)
}

/// H11 of the arm stretched out (θ2 = 0), in kg·m².
fn joint1_inertia(p: &ArmParams) -> f64 {
    let [l1, l2] = p.link_length_m;
    let [m1, m2] = p.link_mass_kg;
    let [c1, c2] = p.com_m;
    let [i1, i2] = p.link_inertia_kg_m2;
    let mp = p.payload_kg;
    let a1 = m1 * c1 * c1 + i1 + (m2 + mp) * l1 * l1;
    let a2 = m2 * c2 * c2 + i2 + mp * l2 * l2;
    let a3 = (m2 * c2 + mp * l2) * l1;
    a1 + a2 + 2.0 * a3 + p.rotor_inertia_kg_m2[0]
}
