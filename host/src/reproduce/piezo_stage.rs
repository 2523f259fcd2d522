//! Seed 1: the XY piezo nano-positioning stage — Bouc–Wen identified by PSO, the inverse
//! feedforward, a PI tuned by Ziegler–Nichols, and the step, ramp, sinusoid and XY contour
//! trajectories with feedforward alone and feedforward + PI.
//!
//! The study, on the "real" stage (the seed stage with creep and extra sensor noise, the effects
//! the seed's rig shows; its controller's model has neither):
//!
//! 1. Open-loop excitation through the firmware (the stage law with zero PI gains and a
//!    hysteresis-free model, so the drive is the reference divided by the gain): the seed's 2 Hz
//!    cycles of falling amplitude, then small voltage steps that ring the flexure mode. Per axis,
//!    PSO (then Nelder–Mead) fits gain, α, β, γ, resonance and damping by simulating the stage
//!    model on the applied drive (cost: mean squared displacement error).
//! 2. The ultimate gain and period of the sampled proportional loop on the identified linear
//!    part (`g·ω²/(s² + 2ζωs + ω²)`, exact ZOH at the control period), and the PI by the
//!    Ziegler–Nichols rules. The stage's incremental gain is at most `g` (where the hysteresis
//!    saturates), so this is the loop's most demanding operating point.
//! 3. The four trajectories with the identified model in the firmware's inverse, once with the
//!    PI gains zero (feedforward alone) and once with the ZN gains (feedforward + PI), judged by
//!    the ratio of their RMS errors over the same run; then again on the stage without creep,
//!    where feedforward alone has no drift to leave uncorrected.
//! 4. Sim-to-real: a voltage staircase on the "real" stage, its drive passed through the
//!    identified Bouc–Wen model (so the hysteresis the design model knows is taken out), judged
//!    against the identified linear part as the nominal transfer function.

use super::{Length, Study};
use crate::demo::axis_errors;
use crate::diagnose::data::Record;
use crate::diagnose::nominal::{zoh_discretise, DiscreteTf};
use crate::diagnose::NominalSpec;
use crate::identify::pso::Pso;
use crate::identify::refine::NelderMeadRefine;
use crate::identify::search_space::{Bounds, Optimum};
use crate::plot::{Curve, Panel, PALETTE};
use crate::tuning::{ultimate_point, UltimatePoint, ZieglerNichols, ZieglerNicholsKind};
use anyhow::Context as _;
use plantlab_hil::effects::{CreepParams, EffectKind, SensorNoise};
use plantlab_hil::plant::piezo_stage::{PiezoStage, PiezoStageParams as StageModel};
use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::record::RunMeta;
use plantlab_hil::runner::{RunStats, Sample};
use plantlab_hil::session::Session;
use plantlab_shared::params::{
    BoucWenParams, PiezoAxisParams, PiezoStageParams, SEED1_AMPLIFICATION,
};
use plantlab_shared::ControllerConfig;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

/// Control period of the trajectories, in s (10 kHz, as the demo).
pub const CONTROL_DT_S: f64 = 1e-4;
/// Sample period of the identification run, in s (5 kHz: six samples a period of the mode).
pub const IDENTIFY_DT_S: f64 = 2e-4;
/// Sample period of the sim-to-real staircase, in s (creep is slow; 1 kHz).
pub const STAIRCASE_DT_S: f64 = 1e-3;
/// Frequency of the identification cycles, in Hz (the seed's excitation).
pub const EXCITATION_HZ: f64 = 2.0;
/// Extra sensor noise of the "real" stage, in m RMS (on top of the sensor's own 1 nm).
pub const REAL_EXTRA_NOISE_M: f64 = 5e-9;
/// The file the study's key numbers are written to (read back by [`read_findings`]).
pub const FINDINGS_FILE: &str = "findings.json";

/// Angular frequency of the sinusoid and the circle, in rad/s (the seed's `40·t`).
const TRAJECTORY_RAD_S: f64 = 40.0;
/// The circle's centre and radius, in m.
const CIRCLE_CENTRE_M: f64 = 50e-6;
const CIRCLE_RADIUS_M: f64 = 40e-6;
/// The contour's approach from rest to the circle's start, in s.
const CONTOUR_APPROACH_S: f64 = 0.05;
/// Voltage steps after the cycles (V, each held [`STEP_HOLD_S`]) that ring the flexure mode.
const RINGING_STEPS_V: [f64; 3] = [20.0, 40.0, 20.0];
const STEP_HOLD_S: f64 = 0.02;
/// Staircase levels of the sim-to-real run, in V, each held [`STAIR_HOLD_S`].
const STAIRCASE_V: [f64; 15] = [
    60.0, 100.0, 40.0, 120.0, 20.0, 80.0, 140.0, 50.0, 90.0, 10.0, 110.0, 70.0, 130.0, 30.0, 0.0,
];
const STAIR_HOLD_S: f64 = 0.4;

/// The trajectories of the seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trajectory {
    /// 80 µm step on X and Y at t = 0.
    Step,
    /// 0 → 100 µm over the run on X and Y.
    Ramp,
    /// `40·sin(40t − π/2) + 40` µm on X and Y.
    Sinusoid,
    /// A smooth approach to (90, 50) µm, then the circle of radius 40 µm about (50, 50) µm at
    /// 40 rad/s.
    Contour,
}

impl Trajectory {
    /// All four, in run order.
    pub const ALL: [Trajectory; 4] = [
        Trajectory::Step,
        Trajectory::Ramp,
        Trajectory::Sinusoid,
        Trajectory::Contour,
    ];

    /// Name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Trajectory::Step => "step",
            Trajectory::Ramp => "ramp",
            Trajectory::Sinusoid => "sinusoid",
            Trajectory::Contour => "contour",
        }
    }

    /// Duration, in s: the seed's runs (two periods of 40 rad/s, two revolutions), or half of
    /// them in the shortened study; the step lasts 0.1 s in both (ten integral time constants
    /// of the PI, to reach its steady state).
    pub fn duration_s(self, length: Length) -> f64 {
        let periods = match length {
            Length::Full => 2.0,
            Length::Short => 1.0,
        };
        let period = 2.0 * PI / TRAJECTORY_RAD_S;
        match self {
            Trajectory::Step => 0.1,
            Trajectory::Ramp | Trajectory::Sinusoid => 0.16 * periods,
            Trajectory::Contour => CONTOUR_APPROACH_S + period * periods,
        }
    }

    /// References of X and Y at `t` (s) of a run lasting `duration_s`, in m.
    pub fn reference(self, t: f64, duration_s: f64, r: &mut [f64]) {
        let (x, y) = match self {
            Trajectory::Step => (80e-6, 80e-6),
            Trajectory::Ramp => {
                let v = 100e-6 * (t / duration_s).min(1.0);
                (v, v)
            }
            Trajectory::Sinusoid => {
                let v = 40e-6 * (TRAJECTORY_RAD_S * t - FRAC_PI_2).sin() + 40e-6;
                (v, v)
            }
            Trajectory::Contour if t < CONTOUR_APPROACH_S => {
                let s = 0.5 * (1.0 - (PI * t / CONTOUR_APPROACH_S).cos());
                (s * (CIRCLE_CENTRE_M + CIRCLE_RADIUS_M), s * CIRCLE_CENTRE_M)
            }
            Trajectory::Contour => {
                let a = TRAJECTORY_RAD_S * (t - CONTOUR_APPROACH_S);
                (
                    CIRCLE_CENTRE_M + CIRCLE_RADIUS_M * a.cos(),
                    CIRCLE_CENTRE_M + CIRCLE_RADIUS_M * a.sin(),
                )
            }
        };
        if let [r0, r1, ..] = r {
            *r0 = x;
            *r1 = y;
        }
    }
}

/// The two controllers compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Control {
    /// Bouc–Wen inverse feedforward alone (PI gains zero).
    Feedforward,
    /// Feedforward plus the Ziegler–Nichols PI.
    FeedforwardPi,
}

impl Control {
    /// `ff` or `ff+pi`.
    pub fn name(self) -> &'static str {
        match self {
            Control::Feedforward => "ff",
            Control::FeedforwardPi => "ff+pi",
        }
    }
}

/// One axis of the identified stage model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IdentifiedAxis {
    /// Static gain `g` (stack d × amplification), in m/V.
    pub gain_m_per_v: f64,
    /// Bouc–Wen α, dimensionless.
    pub alpha: f64,
    /// Bouc–Wen β, in 1/V.
    pub beta_per_v: f64,
    /// Bouc–Wen γ, in 1/V.
    pub gamma_per_v: f64,
    /// Flexure mode, in Hz.
    pub resonance_hz: f64,
    /// Damping ratio of the mode.
    pub damping_ratio: f64,
    /// RMS displacement error of the model on the identification record, in m.
    pub fit_rms_m: f64,
    /// Cost evaluations of PSO and Nelder–Mead together.
    pub evaluations: usize,
}

impl IdentifiedAxis {
    /// The fitted vector `[g, α, β, γ, resonance, damping]`, in the units of the fields.
    pub fn parameters(&self) -> [f64; 6] {
        [
            self.gain_m_per_v,
            self.alpha,
            self.beta_per_v,
            self.gamma_per_v,
            self.resonance_hz,
            self.damping_ratio,
        ]
    }

    fn bouc_wen(&self) -> BoucWenParams {
        BoucWenParams {
            alpha: self.alpha as f32,
            beta_per_v: self.beta_per_v as f32,
            gamma_per_v: self.gamma_per_v as f32,
        }
    }

    /// The linear part `g·ω²/(s² + 2ζωs + ω²)` discretised exactly (ZOH) at `dt_s`.
    pub fn linear_part(&self, dt_s: f64) -> anyhow::Result<DiscreteTf> {
        let wn = 2.0 * PI * self.resonance_hz;
        zoh_discretise(
            &[self.gain_m_per_v * wn * wn],
            &[1.0, 2.0 * self.damping_ratio * wn, wn * wn],
            dt_s,
        )
        .map_err(|e| anyhow::anyhow!("identified linear part: {e}"))
    }
}

/// Hysteresis slopes `c = dh/du` scanned for the loop's ultimate point.
const SLOPE_GRID: usize = 48;

/// The ultimate point of the proportional loop as the firmware closes it around the identified
/// model, at control period `dt_s`, and the hysteresis slope where it is reached.
///
/// With the inverse feedforward on, the law's model advances `h` with the drive one period late:
/// `Δu_k = ΔPI_k + c·Δu_{k−1}` for the local slope `c = dh/du`, while the stage moves by
/// `g·(1 − c)·Δu`. So the PI sees `G(z)·(1 − c)/(1 − c·z⁻¹)`: unity at DC, but a phase lag near
/// the mode. The ultimate gain is the smallest over the slopes the identified Bouc–Wen model takes,
/// from 0 (a saturated branch) to `2αβ/(β + |γ|)` (just after a reversal from saturation).
pub fn loop_ultimate_point(a: &IdentifiedAxis, dt_s: f64) -> anyhow::Result<(UltimatePoint, f64)> {
    let tf = a.linear_part(dt_s)?;
    let c_max = (2.0 * a.alpha * a.beta_per_v / (a.beta_per_v + a.gamma_per_v.abs())).min(0.99);
    let mut best: Option<(UltimatePoint, f64)> = None;
    for k in 0..=SLOPE_GRID {
        let c = c_max * k as f64 / SLOPE_GRID as f64;
        let looped = DiscreteTf {
            num: tf.num.iter().map(|b| b * (1.0 - c)).collect(),
            den: tf
                .den
                .iter()
                .chain([&0.0])
                .zip([&0.0].into_iter().chain(&tf.den))
                .map(|(d, shifted)| d - c * shifted)
                .collect(),
        };
        if let Some(u) = ultimate_point(&looped, dt_s) {
            if best.is_none_or(|(b, _)| u.gain < b.gain) {
                best = Some((u, c));
            }
        }
    }
    best.context("the identified loop has no ultimate point")
}

/// Ziegler–Nichols tuning of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisTuning {
    /// Ultimate gain (V/m) and period (s) of the proportional loop.
    pub ultimate: UltimatePoint,
    /// Hysteresis slope `dh/du` at which the loop is closest to instability.
    pub critical_slope: f64,
    /// Proportional gain, in V/m.
    pub kp_v_per_m: f64,
    /// Integral gain, in V/(m·s).
    pub ki_v_per_m_s: f64,
}

/// Tracking errors of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingResult {
    /// The trajectory.
    pub trajectory: Trajectory,
    /// The controller.
    pub control: Control,
    /// RMS of r − y over the run, X and Y, in m.
    pub rms_m: [f64; 2],
    /// Largest |r − y|, X and Y, in m.
    pub max_m: [f64; 2],
    /// Mean |r − y| over the last 10 % of the run, X and Y, in m.
    pub final_m: [f64; 2],
    /// RMS distance from the reference point on the circle (contour only), in m.
    pub contour_rms_m: Option<f64>,
}

/// The study's key numbers (also written as [`FINDINGS_FILE`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Findings {
    /// The identified model of X and Y.
    pub axes: Vec<IdentifiedAxis>,
    /// The PI tuning of X and Y.
    pub tuning: Vec<AxisTuning>,
    /// Every trajectory with either controller, on the "real" stage (with creep).
    pub tracking: Vec<TrackingResult>,
    /// The same runs on the stage without creep (the same laws): feedforward alone then has no
    /// drift to leave uncorrected.
    pub tracking_no_creep: Vec<TrackingResult>,
    /// The sim-to-real verdict (an effect name).
    pub sim_to_real_verdict: String,
    /// Held-out gap reduction of the verdict, 0..1.
    pub sim_to_real_reduction: f64,
    /// Every candidate effect of the diagnosis, best first, with its held-out gap reduction
    /// (0..1).
    pub sim_to_real_candidates: Vec<(String, f64)>,
}

impl Findings {
    /// The result of `trajectory` with `control`.
    pub fn tracking(&self, trajectory: Trajectory, control: Control) -> Option<&TrackingResult> {
        find_run(&self.tracking, trajectory, control)
    }
}

/// The result of `trajectory` with `control` in `tracking`.
fn find_run(
    tracking: &[TrackingResult],
    trajectory: Trajectory,
    control: Control,
) -> Option<&TrackingResult> {
    tracking
        .iter()
        .find(|t| t.trajectory == trajectory && t.control == control)
}

/// The results of `trajectory` with feedforward alone and with feedforward + PI.
fn both_runs(
    tracking: &[TrackingResult],
    trajectory: Trajectory,
) -> Option<(&TrackingResult, &TrackingResult)> {
    Some((
        find_run(tracking, trajectory, Control::Feedforward)?,
        find_run(tracking, trajectory, Control::FeedforwardPi)?,
    ))
}

/// FF + PI must have less than this fraction of the RMS error of feedforward alone on the ramp,
/// the sinusoid and the contour, both over the same run: 1, FF + PI better at all (the seed's
/// own ratio on X, 0.0764/0.139 = 0.55, is its measured improvement, not a margin).
pub const PAPER_RESULT_RATIO: f64 = 1.0;
/// The seed's FF + PI / FF RMS ratio on its X sinusoid (0.0764 µm / 0.139 µm).
pub const PAPER_X_RATIO: f64 = 0.0764 / 0.139;
/// FF + PI must end the step within this mean |error|, in m (the seed: zero steady-state error;
/// here the PI trails the creep's drift by its rate over the integral gain, some 0.05 µm).
pub const STEP_SETTLED_M: f64 = 0.1e-6;

impl Findings {
    /// See [`paper_result_failures`].
    pub fn paper_result_failures(&self) -> Vec<String> {
        paper_result_failures(&self.tracking)
    }
}

/// Where the seed's qualitative result fails in `tracking`: feedforward + PI tracks the ramp,
/// the sinusoid and the contour with at most [`PAPER_RESULT_RATIO`] of the RMS error of
/// feedforward alone, on each axis, and ends the step within [`STEP_SETTLED_M`]. Empty when it
/// holds.
pub fn paper_result_failures(tracking: &[TrackingResult]) -> Vec<String> {
    let mut failures = Vec::new();
    for trajectory in Trajectory::ALL {
        let Some((ff, pi)) = both_runs(tracking, trajectory) else {
            failures.push(format!("{}: a run is missing", trajectory.name()));
            continue;
        };
        for (axis, name) in ["X", "Y"].iter().enumerate() {
            let (ff_rms, pi_rms) = (ff.rms_m[axis], pi.rms_m[axis]);
            let failure = match trajectory {
                Trajectory::Step => (pi.final_m[axis] >= STEP_SETTLED_M).then(|| {
                    format!(
                        "FF + PI final |e| {:.4} µm is not below {:.4} µm",
                        pi.final_m[axis] * 1e6,
                        STEP_SETTLED_M * 1e6
                    )
                }),
                _ => (pi_rms >= PAPER_RESULT_RATIO * ff_rms).then(|| {
                    format!(
                        "FF + PI RMS {:.4} µm is not below FF alone's {:.4} µm (ratio {:.3})",
                        pi_rms * 1e6,
                        ff_rms * 1e6,
                        pi_rms / ff_rms
                    )
                }),
            };
            if let Some(f) = failure {
                failures.push(format!("{} axis {name}: {f}", trajectory.name()));
            }
        }
    }
    failures
}

/// The seed's result judged on `tracking` (on the stage `stage` names), in words: the ratio test
/// of [`paper_result_failures`], the step decided on its final error (the seed's steady-state
/// figure) with its RMS told beside.
fn tracking_verdict(tracking: &[TrackingResult], stage: &str) -> String {
    let failures = paper_result_failures(tracking);
    if failures.is_empty() {
        format!(
            "**The seed's result holds {stage}**: feedforward + PI tracks the ramp, the sinusoid \
             and the contour with a lower RMS error than feedforward alone over the same run, on \
             both axes (the ratios above; the seed's on its X sinusoid is {PAPER_X_RATIO:.2}), \
             and ends the step within {:.2} µm (the seed: zero steady-state error).{}",
            STEP_SETTLED_M * 1e6,
            step_rms_note(tracking)
        )
    } else {
        format!(
            "**The seed's result does not hold {stage}**: {}.{}",
            failures.join("; "),
            step_rms_note(tracking)
        )
    }
}

/// What the step's RMS says of the PI (its overshoot against what it corrects), per axis.
fn step_rms_note(tracking: &[TrackingResult]) -> String {
    let Some((ff, pi)) = both_runs(tracking, Trajectory::Step) else {
        return String::new();
    };
    let worse: Vec<&str> = ["X", "Y"]
        .iter()
        .enumerate()
        .filter(|(axis, _)| pi.rms_m[*axis] > ff.rms_m[*axis])
        .map(|(_, name)| *name)
        .collect();
    if worse.is_empty() {
        " On the step's RMS as well FF + PI is the lower.".into()
    } else {
        format!(
            " On the step's RMS (axis {}) FF + PI is the higher: the PI's overshoot weighs more \
             than what it corrects; the verdict takes the final error, the seed's figure.",
            worse.join(", ")
        )
    }
}

/// Whether the diagnosis named the creep the "real" stage has (`verdict`, and `candidates` best
/// first with their held-out gap reductions, 0..1), in words for the report.
fn creep_verdict_text(verdict: &str, candidates: &[(String, f64)]) -> String {
    let creep = EffectKind::Creep.name();
    if verdict == creep {
        return format!(
            "The diagnosis names `{creep}`, the effect the \"real\" stage has and the design \
             model lacks (the extra sensor noise is no augmentation of the model)."
        );
    }
    let rank = candidates.iter().position(|(e, _)| e == creep);
    let lead = candidates.first().map_or(0.0, |c| c.1);
    format!(
        "**Not reproduced: the diagnosis names `{verdict}`, not the `{creep}` the \"real\" stage \
         has.** {}",
        match rank {
            Some(k) => format!(
                "`{creep}` ranks {} of {} candidates and closes {:.1} % of the held-out gap \
                 against {:.1} % for the first.{}",
                k + 1,
                candidates.len(),
                100.0 * candidates[k].1,
                100.0 * lead,
                if verdict == EffectKind::Resonance.name() {
                    " The creep's slow settling after each level fits a single slow pole (the \
                     creep candidate) or two extra poles and zeros (the resonance candidate); \
                     the extra order follows the creep's several time constants a little \
                     better."
                } else {
                    ""
                }
            ),
            None => format!("`{creep}` is not among the candidates."),
        }
    )
}

/// Read the findings a study wrote into `dir`.
pub fn read_findings(dir: &Path) -> anyhow::Result<Findings> {
    let path = dir.join(FINDINGS_FILE);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not the study's findings", path.display()))
}

/// The "real" stage: the seed stage with creep and extra sensor noise.
pub fn real_stage() -> StageModel {
    let mut p = StageModel::seed1();
    p.effects.creep = Some(CreepParams::default());
    p.effects.sensor_noise = Some(SensorNoise {
        rms: Some(REAL_EXTRA_NOISE_M),
    });
    p
}

fn effects_text(p: &StageModel) -> String {
    let creep = p
        .effects
        .creep
        .as_ref()
        .map(|c| format!("creep(per_decade={}, tau_s={:?})", c.per_decade, c.tau_s));
    let noise = format!(
        "sensor_noise(rms={REAL_EXTRA_NOISE_M:e} m on top of the sensor's {:e} m)",
        p.sensor.noise_rms
    );
    creep
        .into_iter()
        .chain([noise])
        .collect::<Vec<_>>()
        .join(", ")
}

/// The firmware law with the given model and gains on both axes.
fn stage_law(dt_s: f64, axes: [(f64, BoucWenParams, f64, f64); 2]) -> ControllerConfig {
    let seed = PiezoStageParams::seed1(true);
    let axis = |(gain, bouc_wen, kp, ki): (f64, BoucWenParams, f64, f64)| PiezoAxisParams {
        kp_v_per_m: kp as f32,
        ki_v_per_m_s: ki as f32,
        gain_m_per_v: gain as f32,
        bouc_wen,
        ..seed.axes[0]
    };
    ControllerConfig::PiezoStage(PiezoStageParams {
        dt_s: dt_s as f32,
        feedforward: true,
        axes: axes.map(axis),
        ..seed
    })
}

/// The open-loop pass-through: zero PI gains and a hysteresis-free model (α = 0), so the drive
/// is `r/g` with `g` the seed's nominal gain; a reference `g·u(t)` applies the voltage `u(t)`.
fn pass_through(dt_s: f64) -> (ControllerConfig, f64) {
    let g = PiezoStageParams::seed1(true).axes[0].gain_m_per_v as f64;
    let linear = BoucWenParams {
        alpha: 0.0,
        ..BoucWenParams::SEED1
    };
    (stage_law(dt_s, [(g, linear, 0.0, 0.0); 2]), g)
}

/// The identification voltage at `t`: 2 Hz raised-cosine cycles of falling amplitude, then the
/// ringing steps.
fn excitation_v(t: f64, amplitudes: &[f64]) -> f64 {
    let cycles_s = amplitudes.len() as f64 / EXCITATION_HZ;
    if t < cycles_s {
        let a = amplitudes[((t * EXCITATION_HZ) as usize).min(amplitudes.len() - 1)];
        return 0.5 * a * (1.0 - (2.0 * PI * EXCITATION_HZ * t).cos());
    }
    let k = ((t - cycles_s) / STEP_HOLD_S) as usize;
    RINGING_STEPS_V.get(k).copied().unwrap_or(0.0)
}

fn staircase_v(t: f64, levels: usize) -> f64 {
    STAIRCASE_V[((t / STAIR_HOLD_S) as usize).min(levels - 1)]
}

/// One HIL run through `session` for `duration_s`; every period must be answered, none in
/// failsafe.
fn hil_run(
    study: &Study,
    session: &mut Session,
    controller: &ControllerConfig,
    plant: &mut dyn Plant,
    reference: &dyn Fn(f64, &mut [f64]),
    dt_s: f64,
    duration_s: f64,
) -> anyhow::Result<(Vec<Sample>, RunStats)> {
    let steps = (duration_s / dt_s).round() as usize;
    let (samples, stats) = study.hil_run(session, controller, plant, reference, dt_s, steps)?;
    anyhow::ensure!(
        stats.timeouts == 0 && stats.failsafe_steps == 0,
        "HIL run lost periods: {}",
        stats.summary()
    );
    Ok((samples, stats))
}

/// The stage model with one axis's candidate parameters `[g, α, β, γ, f, ζ]`, noiseless, no
/// crosstalk or effects.
fn candidate_stage(x: &[f64]) -> Option<PiezoStage> {
    let mut p = StageModel::seed1();
    p.stack_d_m_per_v = x[0] / SEED1_AMPLIFICATION;
    p.amplification = SEED1_AMPLIFICATION;
    p.bouc_wen = BoucWenParams {
        alpha: x[1] as f32,
        beta_per_v: x[2] as f32,
        gamma_per_v: x[3] as f32,
    };
    p.resonance_hz = x[4];
    p.damping_ratio = x[5];
    p.crosstalk = 0.0;
    p.sensor.noise_rms = 0.0;
    PiezoStage::new(p).ok()
}

/// The model's displacement (m) at each sample of drive `u` (V, held over `dt_s`), from rest;
/// `on_step` sees the stage after each period.
fn simulate_axis(
    stage: &mut PiezoStage,
    u: &[f64],
    dt_s: f64,
    mut on_step: impl FnMut(&PiezoStage),
) -> Vec<f64> {
    let mut y = [0.0; 2];
    u.iter()
        .map(|&v| {
            stage.outputs_si(&mut y);
            let now = y[0];
            stage.advance(&[v, 0.0], dt_s);
            on_step(stage);
            now
        })
        .collect()
}

fn mean_square(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum::<f64>() / a.len().max(1) as f64
}

/// Stand-in mode for the quasi-static fit (its dynamics are negligible at 2 Hz): Hz, ζ.
const QUASI_STATIC_MODE: (f64, f64) = (1000.0, 0.1);

/// Budget of one search: particles, PSO iterations, Nelder–Mead iterations.
type Budget = (usize, usize, u64);

/// Budgets of the two searches (Bouc–Wen, mode) of each length.
fn budgets(length: Length) -> [Budget; 2] {
    match length {
        Length::Full => [(40, 100, 600), (16, 30, 150)],
        Length::Short => [(20, 30, 200), (10, 15, 60)],
    }
}

/// PSO bounds of α (dimensionless): the whole range of a hysteretic share, so that the seed's
/// identified α = 0.92 lies inside.
pub const ALPHA_BOUNDS: (f64, f64) = (0.0, 1.0);
/// PSO bounds of β, in 1/V: up to 0.2 /V (a loop that saturates within 5 V), twice the seed's
/// identified β = 0.102 /V.
pub const BETA_BOUNDS_PER_V: (f64, f64) = (1e-3, 0.2);

/// PSO, then Nelder–Mead, of `cost` over `bounds` with `budget`.
fn search(
    bounds: &Bounds,
    cost: &(dyn Fn(&[f64]) -> f64 + Sync),
    (particles, iterations, polish): Budget,
    seed: u64,
) -> anyhow::Result<Optimum> {
    let pso = Pso {
        particles,
        iterations,
        seed,
        ..Pso::default()
    };
    let global = pso.minimise(bounds, &cost)?;
    let refine = NelderMeadRefine {
        max_iterations: polish,
        restarts: 2,
        ..NelderMeadRefine::default()
    };
    Ok(refine.polish(bounds, &cost, &global)?)
}

/// One axis's model from the drive `u` and displacement `y` of the identification record, whose
/// first `cycles` samples are the 2 Hz cycles and the rest the ringing steps, `window` samples
/// each. Two searches: gain and Bouc–Wen on the cycles (mean squared displacement error, the
/// seed's cost), then the mode on the steps (the error's variance within each step, so that the
/// slow creep and a gain error do not weigh on the ringing). Returns the model and both optima.
fn identify_axis(
    u: &[f64],
    y: &[f64],
    (cycles, window): (usize, usize),
    length: Length,
    seed: u64,
) -> anyhow::Result<(IdentifiedAxis, [Optimum; 2])> {
    let hysteresis = Bounds::new([
        ("gain_m_per_v", 0.5e-6, 1.5e-6),
        ("alpha", ALPHA_BOUNDS.0, ALPHA_BOUNDS.1),
        ("beta_per_v", BETA_BOUNDS_PER_V.0, BETA_BOUNDS_PER_V.1),
        ("gamma_per_v", -0.01, 0.01),
    ])?;
    let simulate = |x: &[f64], n: usize| -> Option<Vec<f64>> {
        // The firmware's inverse needs β > |γ| (a monotone loop).
        if x[2] <= x[3].abs() {
            return None;
        }
        candidate_stage(x).map(|mut s| simulate_axis(&mut s, &u[..n], IDENTIFY_DT_S, |_| {}))
    };
    let (f0, z0) = QUASI_STATIC_MODE;
    let quasi_static = |x: &[f64]| {
        simulate(&[x[0], x[1], x[2], x[3], f0, z0], cycles)
            .map_or(f64::INFINITY, |m| mean_square(&m, &y[..cycles]))
    };
    let [budget_hysteresis, budget_mode] = budgets(length);
    let first = search(&hysteresis, &quasi_static, budget_hysteresis, seed)?;
    let h = first.x.clone();
    let mode = Bounds::new([
        ("resonance_hz", 300.0, 2000.0),
        ("damping_ratio", 0.005, 0.3),
    ])?;
    let ringing = |x: &[f64]| {
        simulate(&[h[0], h[1], h[2], h[3], x[0], x[1]], u.len()).map_or(f64::INFINITY, |m| {
            let e: Vec<f64> = y.iter().zip(&m).map(|(a, b)| a - b).collect();
            e[cycles..]
                .chunks(window.max(1))
                .map(|w| {
                    let mean = w.iter().sum::<f64>() / w.len() as f64;
                    w.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>()
                })
                .sum::<f64>()
                / (e.len() - cycles).max(1) as f64
        })
    };
    let second = search(&mode, &ringing, budget_mode, seed.wrapping_add(1))?;
    let x = [h[0], h[1], h[2], h[3], second.x[0], second.x[1]];
    let fit = simulate(&x, u.len()).context("identified model out of range")?;
    Ok((
        IdentifiedAxis {
            gain_m_per_v: x[0],
            alpha: x[1],
            beta_per_v: x[2],
            gamma_per_v: x[3],
            resonance_hz: x[4],
            damping_ratio: x[5],
            fit_rms_m: mean_square(&fit, y).sqrt(),
            evaluations: first.evaluations + second.evaluations,
        },
        [first, second],
    ))
}

/// The identified stage as a plant file (`kind = "piezo_stage"`): the fitted axis X (the
/// plant's axes share one parameter set), the amplifier and sensor as built, no effects.
fn identified_stage_toml(x: &IdentifiedAxis, y: &IdentifiedAxis) -> anyhow::Result<String> {
    let mut p = real_stage();
    p.effects = Default::default();
    p.stack_d_m_per_v = x.gain_m_per_v / SEED1_AMPLIFICATION;
    p.bouc_wen = x.bouc_wen();
    p.resonance_hz = x.resonance_hz;
    p.damping_ratio = x.damping_ratio;
    p.crosstalk = 0.0;
    let body = toml::to_string(&p)?;
    Ok(format!(
        "# The seed-1 stage identified by PSO + Nelder-Mead from the 2 Hz excitation (axis X;\n\
         # axis Y: gain {:.6e} m/V, alpha {:.5}, beta {:.6} /V, gamma {:.6} /V, {:.1} Hz, zeta {:.4}).\n\
         # `plantlab hil --plant` reads it.\nkind = \"piezo_stage\"\n{body}",
        y.gain_m_per_v, y.alpha, y.beta_per_v, y.gamma_per_v, y.resonance_hz, y.damping_ratio
    ))
}

fn um(v: f64) -> String {
    format!("{:.4}", v * 1e6)
}

fn sci(v: f64) -> String {
    format!("{v:.4e}")
}

/// The report's Fidelity table.
fn fidelity(study: &mut Study) {
    use super::Fidelity::{AsWritten, Missing, Substituted};
    study.fidelity(&[
        (
            "AFM XY stage (two flexure amplifiers on piezo stacks)",
            Substituted,
            "plantlab's seed-1 stage, with creep and extra sensor noise as the \"real\" rig",
        ),
        (
            "Bouc–Wen model (n = 1) identified by PSO on 2 Hz cycles",
            AsWritten,
            "",
        ),
        (
            "the identified set d = 1.62e-7, α = 0.92, β = 0.102, γ = 0.0014",
            Substituted,
            "inside the PSO bounds, but the record is of the simulated stage (α 0.42, β 0.0102)",
        ),
        ("inverse Bouc–Wen feedforward + ZN-tuned PI", AsWritten, ""),
        (
            "Ku, Tu of the rig",
            Substituted,
            "not legible: the sampled loop's own ultimate point",
        ),
        (
            "step, ramp, sinusoid, contour; RMS error FF vs FF + PI",
            AsWritten,
            "plus the same runs on the stage without creep (an extra)",
        ),
        (
            "125 kHz acquisition",
            Substituted,
            "5 kHz identification, 10 kHz control",
        ),
        (
            "the paper's Y cells (FF 0.00125 µm below FF + PI 0.0265 µm)",
            Missing,
            "against its own text; shown, not judged",
        ),
    ]);
}

/// Run the Seed 1 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    run_study(study).map(|_| ())
}

/// Run the Seed 1 study into `study` and return its key numbers (also written as
/// [`FINDINGS_FILE`]).
pub fn run_study(study: &mut Study) -> anyhow::Result<Findings> {
    let length = study.opts.length;
    let real = real_stage();
    let effects = effects_text(&real);
    let spec = PlantSpec::PiezoStage(real.clone());
    let mut session = Session::open(&study.opts.firmware)?;
    let firmware = session.describe();
    study.note(&format!("firmware: {firmware}"));
    let seed = study.opts.seed;
    let meta = |case: &str, dt_s: f64| RunMeta {
        plant: "piezo_stage".into(),
        case: case.into(),
        firmware: firmware.clone(),
        dt_s,
        seed,
        effects: effects.clone(),
        units: ("V".into(), "m".into()),
    };

    study.paragraph(
        "The seed (\"Controller Design for a Compliant Parallel Mechanism\", Univ. of Tehran) \
         positions an AFM XY stage — two flexure amplifiers, each driven by a piezo stack — with \
         the inverse of a Bouc–Wen hysteresis model identified by PSO as feedforward, plus a PI \
         tuned by Ziegler–Nichols, and reports the RMS tracking error of feedforward alone and \
         feedforward + PI. Here the stage is plantlab's seed-1 stage (800 Hz flexure mode, \
         ζ = 0.05, g = 5.6 × 1.62e-7 m/V, 1 % crosstalk, −30…150 V amplifier, 1 nm sensor; \
         `hil-sim/src/plant/piezo_stage.rs`), run as the \"real\" machine with the effects the \
         seed's rig shows and its controller's model lacks: ",
    );
    study.paragraph(&format!("{effects}."));

    // 1. Identification.
    study.section("Identification: PSO on the 2 Hz excitation");
    let amplitudes: &[f64] = match length {
        Length::Full => &[140.0, 100.0, 60.0],
        Length::Short => &[140.0, 70.0],
    };
    let excitation_s =
        amplitudes.len() as f64 / EXCITATION_HZ + RINGING_STEPS_V.len() as f64 * STEP_HOLD_S;
    let (through, g0) = pass_through(IDENTIFY_DT_S);
    let mut plant = spec.build()?;
    let reference = |t: f64, r: &mut [f64]| {
        let v = g0 * excitation_v(t, amplitudes);
        r[..2].fill(v);
    };
    study.note("identification: open-loop excitation");
    let (samples, stats) = hil_run(
        study,
        &mut session,
        &through,
        &mut *plant,
        &reference,
        IDENTIFY_DT_S,
        excitation_s,
    )?;
    study.run_csv(
        "identification.csv",
        meta("identification", IDENTIFY_DT_S),
        2,
        2,
        &samples,
        &stats,
    )?;
    let mut axes = Vec::new();
    let mut optima = Vec::new();
    for axis in 0..2 {
        study.note(&format!("identification: PSO, axis {}", ["X", "Y"][axis]));
        let u: Vec<f64> = samples.iter().map(|s| s.u[axis]).collect();
        let y: Vec<f64> = samples.iter().map(|s| s.y[axis]).collect();
        let cycles = (amplitudes.len() as f64 / EXCITATION_HZ / IDENTIFY_DT_S).round() as usize;
        let window = (STEP_HOLD_S / IDENTIFY_DT_S).round() as usize;
        let (a, opt) = identify_axis(&u, &y, (cycles, window), length, seed + 2 * axis as u64)?;
        axes.push(a);
        optima.push(opt);
    }
    let truth = StageModel::seed1();
    let truth_row = [
        truth.gain_m_per_v(),
        truth.bouc_wen.alpha as f64,
        truth.bouc_wen.beta_per_v as f64,
        truth.bouc_wen.gamma_per_v as f64,
        truth.resonance_hz,
        truth.damping_ratio,
    ];
    let paper = [
        "1.62e-7 × amplification (d)".to_string(),
        "0.92".into(),
        "0.102".into(),
        "0.0014".into(),
        "not given".into(),
        "not given".into(),
    ];
    let names = [
        "gain g (m/V)",
        "α",
        "β (1/V)",
        "γ (1/V)",
        "resonance (Hz)",
        "damping ratio",
    ];
    let rows: Vec<Vec<String>> = (0..6)
        .map(|i| {
            let fitted = |a: &IdentifiedAxis| a.parameters()[i];
            vec![
                names[i].into(),
                sci(fitted(&axes[0])),
                sci(fitted(&axes[1])),
                sci(truth_row[i]),
                paper[i].clone(),
            ]
        })
        .chain(std::iter::once(vec![
            "fit RMS (µm)".into(),
            um(axes[0].fit_rms_m),
            um(axes[1].fit_rms_m),
            "—".into(),
            "4.2831 (one record); 5.7e-7 (another)".into(),
        ]))
        .collect();
    study.paragraph(&format!(
        "Excitation (through the firmware, open loop: the stage law with zero PI gains and a \
         hysteresis-free model passes `u = r/g`): 2 Hz raised-cosine cycles of {amplitudes:?} V, \
         then steps of {RINGING_STEPS_V:?} V held {STEP_HOLD_S} s each to ring the flexure mode; \
         sampled at {:.0} kHz (the seed acquires at 125 kHz). Both axes are driven alike, so \
         each axis's gain takes in the 1 % crosstalk. Per axis, PSO ({} evaluations in all with \
         the Nelder–Mead polish on X) fits the stage model simulated on the applied drive: first gain, α, β, γ on the \
         cycles (cost: mean squared displacement error, the seed's), then the mode on the steps \
         (cost: the error's variance within each step, so that creep does not weigh on it). The simulator's own set (the \"real\" stage without \
         creep) is given beside; the seed's legible cells (α = 0.92, β = 0.102 give a \
         non-monotone loop, see `shared/src/params.rs`) are for its own stack.",
        1e-3 / IDENTIFY_DT_S,
        axes[0].evaluations
    ));
    study.table(
        &[
            "parameter",
            "identified X",
            "identified Y",
            "simulator (no creep)",
            "paper",
        ],
        &rows,
    );
    study.paragraph(&format!(
        "PSO bounds: gain 0.5e-6–1.5e-6 m/V, α {}–{}, β {}–{} /V, γ ±0.01 /V; they hold the \
         seed's legible set (g = 5.6 × 1.62e-7 = 9.07e-7 m/V, α = 0.92, β = 0.102, γ = 0.0014), \
         so the search could land there. It lands at α = {:.3}, β = {:.4} /V (X) and α = {:.3}, \
         β = {:.4} /V (Y): the record is of the simulated stage, whose own set it finds.",
        ALPHA_BOUNDS.0,
        ALPHA_BOUNDS.1,
        BETA_BOUNDS_PER_V.0,
        BETA_BOUNDS_PER_V.1,
        axes[0].alpha,
        axes[0].beta_per_v,
        axes[1].alpha,
        axes[1].beta_per_v
    ));
    study.write_file(
        "identified_stage.toml",
        identified_stage_toml(&axes[0], &axes[1])?.as_bytes(),
    )?;
    study.paragraph(
        "Identified model: [`identified_stage.toml`](identified_stage.toml) (a plant file).",
    );
    let u0: Vec<f64> = samples.iter().map(|s| s.u[0]).collect();
    let fitted_x = axes[0].parameters();
    let mut model = candidate_stage(&fitted_x).context("identified model out of range")?;
    let model_y = simulate_axis(&mut model, &u0, IDENTIFY_DT_S, |_| {});
    let loop_curve = |label: &str, color, ys: &mut dyn Iterator<Item = f64>| Curve {
        label: label.into(),
        color,
        points: u0.iter().zip(ys).map(|(u, y)| (*u, y * 1e6)).collect(),
    };
    let time_curve = |label: &str, color, ys: &mut dyn Iterator<Item = f64>| Curve {
        label: label.into(),
        color,
        points: samples
            .iter()
            .zip(ys)
            .map(|(s, y)| (s.t, y * 1e6))
            .collect(),
    };
    study.plot(
        "identification.svg",
        "identification record, axis X: measured vs identified model",
        &[
            Panel {
                title: "hysteresis loop".into(),
                x_label: "drive (V)".into(),
                y_label: "displacement (µm)".into(),
                curves: vec![
                    loop_curve("measured", PALETTE[0], &mut samples.iter().map(|s| s.y[0])),
                    loop_curve("identified model", PALETTE[1], &mut model_y.iter().copied()),
                ],
            },
            Panel {
                title: "model error".into(),
                x_label: "t (s)".into(),
                y_label: "measured − model (µm)".into(),
                curves: vec![time_curve(
                    "error",
                    PALETTE[2],
                    &mut samples.iter().zip(&model_y).map(|(s, m)| s.y[0] - m),
                )],
            },
        ],
    )?;
    let panels: Vec<Panel> = [
        "gain and Bouc–Wen, on the 2 Hz cycles",
        "mode, on the ringing steps",
    ]
    .iter()
    .enumerate()
    .map(|(stage, title)| Panel {
        title: (*title).into(),
        x_label: "evaluations".into(),
        y_label: "log10 cost (m²)".into(),
        curves: optima
            .iter()
            .enumerate()
            .map(|(i, o): (usize, &[Optimum; 2])| Curve {
                label: ["X", "Y"][i].into(),
                color: PALETTE[1 + i],
                points: o[stage]
                    .trace
                    .iter()
                    .map(|&(n, c)| (n as f64, c.log10()))
                    .collect(),
            })
            .collect(),
    })
    .collect();
    study.plot(
        "pso_convergence.svg",
        "PSO + Nelder–Mead: best cost vs evaluations",
        &panels,
    )?;

    // 2. Ziegler–Nichols.
    study.section("PI by Ziegler–Nichols");
    let mut tuning = Vec::new();
    for a in &axes {
        let (ultimate, critical_slope) = loop_ultimate_point(a, CONTROL_DT_S)?;
        let zn = ZieglerNichols::from_ultimate(
            ZieglerNicholsKind::Pi,
            ultimate.gain,
            ultimate.period_s,
        )?;
        let (kp, ki, _) = zn.parallel();
        tuning.push(AxisTuning {
            ultimate,
            critical_slope,
            kp_v_per_m: kp,
            ki_v_per_m_s: ki,
        });
    }
    study.paragraph(&format!(
        "The ultimate point of the sampled proportional loop (drive held over the {:.0} kHz \
         period) as the firmware closes it with the feedforward on: the identified linear part \
         `g·ω²/(s² + 2ζωs + ω²)` (exact ZOH) times the inverse model's incremental path \
         `(1 − c)/(1 − c·z⁻¹)` — the law's model advances with the drive one period late, which \
         adds phase lag near the mode where the hysteresis slope `c = dh/du` is large. Ku is the \
         smallest over the slopes the identified model takes (0 to 2αβ/(β + |γ|)), at the lowest \
         frequency where the phase reaches −180°. (Without that path, the bare linear part \
         gives about twice the gain, and its ZN PI drives the stage unstable.) PI rules: \
         Kp = 0.45·Ku, Ti = Tu/1.2. The seed's Ku, Tu are not legible.",
        1e-3 / CONTROL_DT_S
    ));
    let rows: Vec<Vec<String>> = tuning
        .iter()
        .zip(&axes)
        .enumerate()
        .map(|(i, (t, a))| {
            vec![
                ["X", "Y"][i].into(),
                format!("{:.3}", t.critical_slope),
                sci(t.ultimate.gain),
                format!("{:.4}", t.ultimate.period_s * 1e3),
                sci(t.kp_v_per_m),
                sci(t.ki_v_per_m_s),
                format!("{:.3}", t.kp_v_per_m * a.gain_m_per_v),
                format!("{:.1}", t.ki_v_per_m_s * a.gain_m_per_v),
            ]
        })
        .collect();
    study.table(
        &[
            "axis",
            "critical slope c",
            "Ku (V/m)",
            "Tu (ms)",
            "Kp (V/m)",
            "Ki (V/(m·s))",
            "Kp·g",
            "Ki·g (1/s)",
        ],
        &rows,
    );

    // 3. Trajectories.
    study.section("Tracking: feedforward alone vs feedforward + PI");
    let law = |control: Control| {
        let axis = |i: usize| {
            let (kp, ki) = match control {
                Control::Feedforward => (0.0, 0.0),
                Control::FeedforwardPi => (tuning[i].kp_v_per_m, tuning[i].ki_v_per_m_s),
            };
            (axes[i].gain_m_per_v, axes[i].bouc_wen(), kp, ki)
        };
        stage_law(CONTROL_DT_S, [axis(0), axis(1)])
    };
    for (control, file) in [
        (Control::Feedforward, "controller_ff.toml"),
        (Control::FeedforwardPi, "controller_ff_pi.toml"),
    ] {
        let text = format!(
            "# The seed-1 stage law with the identified model ({}); `plantlab hil --controller` reads it.\n{}",
            control.name(),
            toml::to_string(&law(control))?
        );
        study.write_file(file, text.as_bytes())?;
    }
    let mut no_creep = real.clone();
    no_creep.effects.creep = None;
    let no_creep_effects = effects_text(&no_creep);
    let no_creep_spec = PlantSpec::PiezoStage(no_creep);
    let mut tracking = Vec::new();
    let mut tracking_no_creep = Vec::new();
    let mut runs: Vec<(Trajectory, Control, Vec<Sample>)> = Vec::new();
    for (with_creep, stage) in [(true, &spec), (false, &no_creep_spec)] {
        for trajectory in Trajectory::ALL {
            let duration = trajectory.duration_s(length);
            for control in [Control::Feedforward, Control::FeedforwardPi] {
                let name = format!(
                    "{}_{}{}",
                    trajectory.name(),
                    control.name().replace('+', "_"),
                    if with_creep { "" } else { "_no_creep" }
                );
                study.note(&format!("tracking: {name}"));
                let mut plant = stage.build()?;
                let reference = |t: f64, r: &mut [f64]| trajectory.reference(t, duration, r);
                let (samples, stats) = hil_run(
                    study,
                    &mut session,
                    &law(control),
                    &mut *plant,
                    &reference,
                    CONTROL_DT_S,
                    duration,
                )?;
                let run_meta = if with_creep {
                    meta(&name, CONTROL_DT_S)
                } else {
                    RunMeta {
                        effects: no_creep_effects.clone(),
                        ..meta(&name, CONTROL_DT_S)
                    }
                };
                study.run_csv(&format!("{name}.csv"), run_meta, 2, 2, &samples, &stats)?;
                let e = axis_errors(&samples, 2);
                let contour_rms_m = (trajectory == Trajectory::Contour).then(|| {
                    let on_circle: Vec<f64> = samples
                        .iter()
                        .filter(|s| s.t >= CONTOUR_APPROACH_S)
                        .map(|s| (s.r[0] - s.y[0]).hypot(s.r[1] - s.y[1]))
                        .collect();
                    (on_circle.iter().map(|d| d * d).sum::<f64>() / on_circle.len().max(1) as f64)
                        .sqrt()
                });
                let result = TrackingResult {
                    trajectory,
                    control,
                    rms_m: [e[0].rms_m, e[1].rms_m],
                    max_m: [e[0].max_m, e[1].max_m],
                    final_m: [e[0].final_m, e[1].final_m],
                    contour_rms_m,
                };
                if with_creep {
                    tracking.push(result);
                    runs.push((trajectory, control, samples));
                } else {
                    tracking_no_creep.push(result);
                }
            }
        }
    }
    let paper_rms = |t: Trajectory, axis: usize, c: Control| -> &'static str {
        match (t, axis, c) {
            (Trajectory::Sinusoid, 0, Control::Feedforward) => "0.139",
            (Trajectory::Sinusoid, 0, Control::FeedforwardPi) => "0.0764",
            (Trajectory::Ramp, 1, Control::Feedforward) => "0.00125",
            (Trajectory::Ramp, 1, Control::FeedforwardPi) => "0.0265",
            _ => "—",
        }
    };
    let rows_of = |tracking: &[TrackingResult], paper: bool| -> Vec<Vec<String>> {
        let mut rows = Vec::new();
        for trajectory in Trajectory::ALL {
            let Some((ff, pi)) = both_runs(tracking, trajectory) else {
                continue;
            };
            for axis in 0..2 {
                let mut row = vec![
                    trajectory.name().into(),
                    ["X", "Y"][axis].into(),
                    um(ff.rms_m[axis]),
                    um(pi.rms_m[axis]),
                    format!("{:.3}", pi.rms_m[axis] / ff.rms_m[axis]),
                ];
                if paper {
                    row.push(paper_rms(trajectory, axis, Control::Feedforward).into());
                    row.push(paper_rms(trajectory, axis, Control::FeedforwardPi).into());
                }
                row.push(um(ff.final_m[axis]));
                row.push(um(pi.final_m[axis]));
                rows.push(row);
            }
        }
        rows
    };
    let rows = rows_of(&tracking, true);
    study.paragraph(&format!(
        "Each trajectory with the identified model in the firmware's inverse (PI gains zero: \
         feedforward alone) and with the ZN PI added, at {:.0} kHz, from rest. RMS over the whole \
         run (the step's includes its first samples, where the error is the full 80 µm); final: \
         mean |e| over the last 10 %. The paper's table gives X on the sinusoid and Y on the ramp \
         (legible cells; it also lists 2.9146e-4 and 2.300e-4, whose meaning is not legible); it \
         reports zero steady-state error with FF + PI. Its stage and rig are not ours: compare \
         the ordering, not the digits. (Its legible Y cells order the other way, feedforward \
         alone 0.00125 µm below feedforward + PI 0.0265 µm, against its text; they may come \
         from different runs.)",
        1e-3 / CONTROL_DT_S
    ));
    study.table(
        &[
            "trajectory",
            "axis",
            "FF RMS (µm)",
            "FF + PI RMS (µm)",
            "FF + PI / FF",
            "paper FF (µm)",
            "paper FF + PI (µm)",
            "FF final (µm)",
            "FF + PI final (µm)",
        ],
        &rows,
    );
    let contour: Vec<String> = tracking
        .iter()
        .filter_map(|r| {
            r.contour_rms_m
                .map(|c| format!("{} {} µm", r.control.name(), um(c)))
        })
        .collect();
    study.paragraph(&format!(
        "Contour error on the circle (RMS distance from the reference point, after the approach): \
         {}. The paper gives no number for its contour.",
        contour.join(", ")
    ));
    study.paragraph(&tracking_verdict(
        &tracking,
        "on the \"real\" stage (creep)",
    ));
    study.paragraph(&format!(
        "The \"real\" stage creeps and feedforward alone has no integral action, so on it the \
         PI's win is built in. The same laws on the stage without creep ({no_creep_effects}):"
    ));
    study.table(
        &[
            "trajectory",
            "axis",
            "FF RMS (µm)",
            "FF + PI RMS (µm)",
            "FF + PI / FF",
            "FF final (µm)",
            "FF + PI final (µm)",
        ],
        &rows_of(&tracking_no_creep, false),
    );
    study.paragraph(&tracking_verdict(
        &tracking_no_creep,
        "on the stage without creep",
    ));
    let true_gain = StageModel::seed1().gain_m_per_v();
    study.paragraph(&format!(
        "Without creep feedforward alone is not the better for it: the model was identified on \
         the creeping stage, whose slow rise reads as gain (identified {:+.1} % on X, {:+.1} % \
         on Y against the stage's own), and the inverse now overshoots by that share; the PI \
         takes it out.",
        100.0 * (axes[0].gain_m_per_v / true_gain - 1.0),
        100.0 * (axes[1].gain_m_per_v / true_gain - 1.0)
    ));
    for trajectory in Trajectory::ALL {
        let cases: Vec<&(Trajectory, Control, Vec<Sample>)> =
            runs.iter().filter(|r| r.0 == trajectory).collect();
        let Some(first) = cases.first() else { continue };
        let mut panels = Vec::new();
        for axis in 0..2 {
            let mut curves = vec![Curve {
                label: "reference".into(),
                color: PALETTE[0],
                points: first
                    .2
                    .iter()
                    .map(|s| (s.t * 1e3, s.r[axis] * 1e6))
                    .collect(),
            }];
            let mut errors = Vec::new();
            for (k, (_, control, samples)) in cases.iter().enumerate() {
                curves.push(Curve {
                    label: control.name().to_uppercase(),
                    color: PALETTE[1 + k],
                    points: samples
                        .iter()
                        .map(|s| (s.t * 1e3, s.y[axis] * 1e6))
                        .collect(),
                });
                errors.push(Curve {
                    label: control.name().to_uppercase(),
                    color: PALETTE[1 + k],
                    points: samples
                        .iter()
                        .map(|s| (s.t * 1e3, (s.r[axis] - s.y[axis]) * 1e6))
                        .collect(),
                });
            }
            let name = ["X", "Y"][axis];
            panels.push(Panel {
                title: format!("axis {name}"),
                x_label: "t (ms)".into(),
                y_label: "displacement (µm)".into(),
                curves,
            });
            panels.push(Panel {
                title: format!("axis {name}: error r − y"),
                x_label: "t (ms)".into(),
                y_label: "error (µm)".into(),
                curves: errors,
            });
        }
        study.plot(
            &format!("tracking_{}.svg", trajectory.name()),
            &format!("{} tracking, FF vs FF + PI", trajectory.name()),
            &panels,
        )?;
    }
    let xy = |label: &str, color, samples: &[Sample], reference: bool| Curve {
        label: label.into(),
        color,
        points: samples
            .iter()
            .map(|s| {
                let (x, y) = if reference {
                    (s.r[0], s.r[1])
                } else {
                    (s.y[0], s.y[1])
                };
                (x * 1e6, y * 1e6)
            })
            .collect(),
    };
    let contour_runs: Vec<&(Trajectory, Control, Vec<Sample>)> =
        runs.iter().filter(|r| r.0 == Trajectory::Contour).collect();
    if let Some(first) = contour_runs.first() {
        let mut curves = vec![xy("reference", PALETTE[0], &first.2, true)];
        for (k, (_, control, samples)) in contour_runs.iter().enumerate() {
            curves.push(xy(
                &control.name().to_uppercase(),
                PALETTE[1 + k],
                samples,
                false,
            ));
        }
        study.plot(
            "contour_xy.svg",
            "XY contour: the circle of radius 40 µm",
            &[Panel {
                title: "XY plane".into(),
                x_label: "X (µm)".into(),
                y_label: "Y (µm)".into(),
                curves,
            }],
        )?;
    }

    // 4. Sim-to-real.
    let levels = match length {
        Length::Full => STAIRCASE_V.len(),
        Length::Short => 8,
    };
    study.note("sim-to-real: voltage staircase on the \"real\" stage");
    let (through, g0) = pass_through(STAIRCASE_DT_S);
    let mut plant = spec.build()?;
    let reference = |t: f64, r: &mut [f64]| r[..2].fill(g0 * staircase_v(t, levels));
    let (samples, stats) = hil_run(
        study,
        &mut session,
        &through,
        &mut *plant,
        &reference,
        STAIRCASE_DT_S,
        levels as f64 * STAIR_HOLD_S,
    )?;
    study.run_csv(
        "sim_to_real_run.csv",
        meta("sim_to_real_staircase", STAIRCASE_DT_S),
        2,
        2,
        &samples,
        &stats,
    )?;
    let drive: Vec<f64> = samples.iter().map(|s| s.u[0]).collect();
    let mut model = candidate_stage(&fitted_x).context("identified model out of range")?;
    let mut hysteresis = Vec::with_capacity(drive.len());
    simulate_axis(&mut model, &drive, STAIRCASE_DT_S, |s| {
        hysteresis.push(s.hysteresis_v()[0])
    });
    let linearised: Vec<f64> = drive.iter().zip(&hysteresis).map(|(u, h)| u - h).collect();
    let record = Record::new(
        "sim_to_real_run.csv (axis X, drive less the identified hysteresis)",
        STAIRCASE_DT_S,
        linearised,
        samples.iter().map(|s| s.y[0]).collect(),
    );
    let nominal = NominalSpec::TransferFunction(axes[0].linear_part(STAIRCASE_DT_S)?);
    let d = study.sim_to_real(
        &format!(
            "{effects}; the run: a {levels}-level voltage staircase, {STAIR_HOLD_S} s a level, \
             open loop through the firmware at {:.0} kHz, axis X. The nominal is the identified \
             model: its Bouc–Wen part is applied to the drive (`u − h`, the input column of the \
             record) and its linear part `g·ω²/(s² + 2ζωs + ω²)` (exact ZOH) is the nominal \
             transfer function",
            1e-3 / STAIRCASE_DT_S
        ),
        record,
        None,
        &nominal,
    )?;
    let candidates: Vec<(String, f64)> = d
        .candidates
        .iter()
        .map(|c| (c.effect.clone(), c.reduction))
        .collect();
    study.paragraph(&creep_verdict_text(&d.verdict.effect, &candidates));
    fidelity(study);
    let findings = Findings {
        axes,
        tuning,
        tracking,
        tracking_no_creep,
        sim_to_real_verdict: d.verdict.effect.clone(),
        sim_to_real_reduction: d.verdict.reduction,
        sim_to_real_candidates: candidates,
    };
    study.write_file(
        FINDINGS_FILE,
        serde_json::to_string_pretty(&findings)?.as_bytes(),
    )?;
    Ok(findings)
}
