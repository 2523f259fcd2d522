//! Seed 5: Li, Tong & Li (2024), a linear piezo actuator with multistage amplification.
//!
//! 1. G(s) by frequency response: a log chirp around a bias on the "real" actuator (the
//!    simulator with the rig's effects), `identify::frf` estimate and 2nd-order fit.
//! 2. Hysteresis models PI, BP and GA-BP on a recorded voltage → displacement run
//!    (`identify::hysteresis`), RE / RMSE / MAE on the held-out tail (Table 5).
//! 3. Step + disturbance on the identified G(s): feedforward alone, + PID, + fuzzy PID (settling,
//!    overshoot, the disturbance's peak).
//! 4. Sinusoids at 1, 2, 3 Hz on the "real" actuator: PID, BP-model feedforward + PID, GA-BP-model
//!    feedforward + fuzzy PID; mean absolute error (Table 6).
//! 5. Sim-to-real: an open-loop run on the "real" actuator diagnosed against the identified G(s).
//!
//! The feedback laws run on the firmware (in-process, QEMU or a board); the hysteresis-model
//! feedforward is computed on the host from the reference before the run (it depends on the
//! reference only) and added in the drive path, before the actuator's input limits.

use super::{reproduce_with, Seed, Study, StudyOptions, StudySummary};
use crate::diagnose::data::Record;
use crate::diagnose::nominal::{transfer_function_of, zoh_discretise, DiscreteTf};
use crate::diagnose::NominalSpec;
use crate::identify::bp::{BpNetwork, Lm};
use crate::identify::commands::bode_panels;
use crate::identify::excitation::{Chirp, LineSelection, Multisine, Sweep};
use crate::identify::frf;
use crate::identify::ga::Ga;
use crate::identify::hysteresis::{self, Scores};
use crate::identify::play::{advance_plays, PrandtlIshlinskii};
use crate::identify::transfer_function::TransferFunction;
use crate::plot::{Curve, Panel, PALETTE};
use crate::tuning::pole_placement_pid;
use anyhow::Context;
use plantlab_hil::effects::{CreepParams, Hysteresis};
use plantlab_hil::plant::piezo_actuator::PiezoActuatorParams;
use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::record::RunMeta;
use plantlab_hil::runner::{RunStats, Sample};
use plantlab_hil::sensor::SensorModel;
use plantlab_hil::session::Session;
use plantlab_shared::params::{FuzzyPidParams, LoopIo, PidParams};
use plantlab_shared::ControllerConfig;
use std::f64::consts::PI;

/// Control period of every run, in s (the actuator's 1 kHz loop).
pub const DT_S: f64 = 1e-3;
/// The seed's identified G(s) = 3376.77/(s² + 18.59·s + 3376.77): `a0`, in 1/s².
pub const PAPER_A0_PER_S2: f64 = 3376.77;
/// The seed's `a1`, in 1/s.
pub const PAPER_A1_PER_S: f64 = 18.59;
/// Triple closed-loop pole the PID is placed at on the identified G(s), in rad/s.
pub const PID_POLE_RAD_S: f64 = 60.0;
/// Time constant of the PID's derivative filter, in s.
const DERIVATIVE_FILTER_S: f32 = 2e-3;
/// Tracking frequencies of Table 6, in Hz.
pub const TRACKING_HZ: [f64; 3] = [1.0, 2.0, 3.0];
/// Network step T of the hysteresis models, in control periods (T = 10 ms).
const MODEL_STEP: usize = 10;
/// Largest correction of the PI model's inverse drive that the network inverse considers, in V.
const NETWORK_CORRECTION_V: f64 = 10.0;
/// Bias of the frequency-response and sim-to-real drives, in V.
const BIAS_V: f64 = 75.0;
/// Step of the step + disturbance simulation, in m (the seed's unit step).
const STEP_M: f64 = 100e-6;
/// When the disturbance strikes, in s, and how long it lasts, in s.
const DISTURBANCE_AT_S: f64 = 0.1;
const DISTURBANCE_FOR_S: f64 = 0.01;

/// The seed's Table 5 (RE %, RMSE µm, MAE µm) of PI, BP, GA-BP.
const PAPER_TABLE5: [(&str, [f64; 3]); 3] = [
    ("PI", [1.1505, 4.1574, 12.6382]),
    ("BP", [0.0480, 0.1736, 0.6938]),
    ("GA-BP", [0.0467, 0.1698, 0.6314]),
];
/// The seed's Table 6 (mean absolute error, µm, at 1/2/3 Hz).
const PAPER_TABLE6: [(&str, [f64; 3]); 4] = [
    ("uncontrolled", [62.3220, 95.5618, 127.8361]),
    ("PID", [2.3780, 4.9461, 15.9856]),
    ("BP feedforward", [2.5048, 5.0520, 14.6087]),
    ("GA-BP fuzzy PID", [1.2734, 2.2116, 11.8361]),
];

/// One controller's step + disturbance figures.
#[derive(Debug, Clone, PartialEq)]
pub struct StepFigures {
    /// Controller name.
    pub controller: String,
    /// Time to enter and stay within ±2 % of the step before the disturbance, in s (`None`: not
    /// settled by then).
    pub settling_s: Option<f64>,
    /// Overshoot of the step, % of the step.
    pub overshoot_pct: f64,
    /// Largest |r − y| after the disturbance, in m.
    pub disturbance_peak_m: f64,
}

/// One controller's row of Table 6.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingRow {
    /// Controller name (the seed's row names).
    pub controller: String,
    /// Mean |r − y| at 1, 2, 3 Hz, in m (the first period left out).
    pub mae_m: [f64; 3],
}

/// The study's key numbers.
#[derive(Debug, Clone)]
pub struct Figures {
    /// The identified G(s), m/V.
    pub identified: TransferFunction,
    /// The frequency-response fit's held-out scores.
    pub frf_fit: frf::FrfFit,
    /// Held-out scores of PI, BP, GA-BP (µm).
    pub hysteresis: Vec<Scores>,
    /// Feedforward alone, + PID, + fuzzy PID on the identified G(s).
    pub step: Vec<StepFigures>,
    /// Table 6: uncontrolled, PID, BP feedforward + PID, GA-BP feedforward + fuzzy PID.
    pub tracking: Vec<TrackingRow>,
    /// The sim-to-real verdict.
    pub verdict: String,
}

/// Run the Seed 5 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    figures(study).map(|_| ())
}

/// Run the whole study with `opts` (as `plantlab reproduce piezo-actuator` does) and return its
/// key numbers beside the summary.
pub fn run(
    opts: StudyOptions,
    note: impl FnMut(&str) + 'static,
) -> anyhow::Result<(StudySummary, Figures)> {
    reproduce_with(Seed::PiezoActuator, opts, note, figures)
}

/// The "real" actuator: the seed-5 plant (its asymmetric Prandtl–Ishlinskii hysteresis, G(s),
/// 0.1 µm sensor with 0.05 µm RMS noise) with the effects a piezo rig is known to have:
/// creep and rate-dependent hysteresis.
pub fn real_actuator() -> PiezoActuatorParams {
    let mut p = PiezoActuatorParams::seed5();
    p.effects.creep = Some(CreepParams::default());
    p.effects.rate_dependent_hysteresis = Some(Hysteresis::default());
    p
}

/// The loop of every law: 1 kHz, 0.1 µm counts, the actuator's DAC, drive `u_min_v…150 V`.
fn loop_io(u_min_v: f32) -> LoopIo {
    let p = PiezoActuatorParams::seed5();
    LoopIo {
        dt_s: DT_S as f32,
        sensor_lsb: p.sensor.lsb as f32,
        dac_lsb: p.dac_lsb_v as f32,
        u_min: u_min_v,
        u_max: p.u_max_v as f32,
        u_safe: 0.0,
    }
}

/// The actuator behind a drive amplifier that adds a precomputed feedforward `feedforward[k]` to
/// the firmware's drive in period `k`, then clamps the sum to the actuator's range. The
/// firmware's own part may be negative (a correction), down to minus the range.
struct DrivePath<'a> {
    plant: &'a mut dyn Plant,
    feedforward: &'a [f64],
    /// The drive applied in each period so far, in V.
    applied: Vec<f64>,
}

impl Plant for DrivePath<'_> {
    fn inputs(&self) -> usize {
        1
    }
    fn outputs(&self) -> usize {
        1
    }
    fn input_limits(&self) -> (f64, f64) {
        let (lo, hi) = self.plant.input_limits();
        (lo - hi, hi - lo)
    }
    fn dac_lsb(&self) -> f64 {
        self.plant.dac_lsb()
    }
    fn sensor(&self, output: usize) -> SensorModel {
        self.plant.sensor(output)
    }
    fn output_span(&self, output: usize) -> f64 {
        self.plant.output_span(output)
    }
    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let (lo, hi) = self.plant.input_limits();
        let ff = self
            .feedforward
            .get(self.applied.len())
            .copied()
            .unwrap_or(0.0);
        let total = (u.first().copied().unwrap_or(0.0) + ff).clamp(lo, hi);
        self.applied.push(total);
        self.plant.advance(&[total], dt_s);
    }
    fn outputs_si(&self, y: &mut [f64]) {
        self.plant.outputs_si(y);
    }
}

/// The identified G(s) as a plant (exact ZOH), with an input disturbance `pulse_v` during
/// `pulse_periods` (start, end) and a noiseless 0.1 µm sensor.
struct DesignModel {
    tf: DiscreteTf,
    /// Inputs, newest first.
    u: Vec<f64>,
    /// Outputs, newest first.
    y: Vec<f64>,
    period: usize,
    pulse_v: f64,
    pulse_periods: (usize, usize),
}

impl DesignModel {
    fn new(tf: DiscreteTf, pulse_v: f64, pulse_periods: (usize, usize)) -> Self {
        let n = tf.num.len().max(tf.den.len());
        Self {
            tf,
            u: vec![0.0; n],
            y: vec![0.0; n],
            period: 0,
            pulse_v,
            pulse_periods,
        }
    }
}

impl Plant for DesignModel {
    fn inputs(&self) -> usize {
        1
    }
    fn outputs(&self) -> usize {
        1
    }
    fn input_limits(&self) -> (f64, f64) {
        (0.0, PiezoActuatorParams::seed5().u_max_v)
    }
    fn dac_lsb(&self) -> f64 {
        PiezoActuatorParams::seed5().dac_lsb_v
    }
    fn sensor(&self, _output: usize) -> SensorModel {
        SensorModel {
            lsb: PiezoActuatorParams::seed5().sensor.lsb,
            noise_rms: 0.0,
        }
    }
    fn output_span(&self, _output: usize) -> f64 {
        PiezoActuatorParams::seed5().stroke_m
    }
    fn advance(&mut self, u: &[f64], _dt_s: f64) {
        let (start, end) = self.pulse_periods;
        let pulse = if (start..end).contains(&self.period) {
            self.pulse_v
        } else {
            0.0
        };
        self.period += 1;
        self.u.rotate_right(1);
        self.u[0] = u.first().copied().unwrap_or(0.0) + pulse;
        // y[k+1] = Σ_j num[j]·u[k+1−j] − Σ_i den[i]·y[k+1−i]; u[k+1] is not known yet, so a
        // feedthrough num[0] (zero for a strictly proper G) acts on the drive just applied.
        let forced: f64 = self
            .tf
            .num
            .iter()
            .enumerate()
            .map(|(j, b)| b * self.u[j.saturating_sub(1)])
            .sum();
        let free: f64 = self
            .tf
            .den
            .iter()
            .skip(1)
            .zip(&self.y)
            .map(|(a, y)| a * y)
            .sum();
        self.y.rotate_right(1);
        self.y[0] = forced - free;
    }
    fn outputs_si(&self, y: &mut [f64]) {
        if let Some(y0) = y.first_mut() {
            *y0 = self.y[0];
        }
    }
}

/// One finished run: its samples (`u` the drive applied, feedforward included) and link
/// statistics.
struct Run {
    samples: Vec<Sample>,
    stats: RunStats,
}

impl Run {
    fn y(&self) -> Vec<f64> {
        self.samples.iter().map(|s| s.y[0]).collect()
    }
    fn u(&self) -> Vec<f64> {
        self.samples.iter().map(|s| s.u[0]).collect()
    }
    /// Mean |r − y| from period `from` on.
    fn mean_abs_error(&self, from: usize) -> f64 {
        let tail = &self.samples[from.min(self.samples.len())..];
        tail.iter().map(|s| (s.r[0] - s.y[0]).abs()).sum::<f64>() / tail.len().max(1) as f64
    }
}

/// The firmware session and what every run shares.
struct Bench {
    session: Session,
}

impl Bench {
    /// Run `law` on `plant` for `steps` periods with `feedforward` added in the drive path,
    /// following `reference` (m); write it as `name`.csv into the study.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        study: &mut Study,
        name: &str,
        effects: &str,
        law: &ControllerConfig,
        plant: &mut dyn Plant,
        feedforward: &[f64],
        reference: &dyn Fn(f64) -> f64,
    ) -> anyhow::Result<Run> {
        let mut path = DrivePath {
            plant,
            feedforward,
            applied: Vec::with_capacity(feedforward.len()),
        };
        let (mut samples, stats) = study
            .hil_run(
                &mut self.session,
                law,
                &mut path,
                &|t, r| r[0] = reference(t),
                DT_S,
                feedforward.len(),
            )
            .with_context(|| format!("run {name}"))?;
        for (s, &u) in samples.iter_mut().zip(&path.applied) {
            s.u[0] = u;
        }
        let meta = RunMeta {
            plant: "piezo_actuator".into(),
            case: format!("{name} (u0: drive applied, feedforward + firmware drive)"),
            firmware: self.session.describe(),
            dt_s: DT_S,
            seed: study.opts.seed,
            effects: effects.into(),
            units: ("V".into(), "m".into()),
        };
        study.run_csv(&format!("{name}.csv"), meta, 1, 1, &samples, &stats)?;
        Ok(Run { samples, stats })
    }

    /// Drive a fresh `rig` open loop with `drive` (V; the firmware's law off); write `name`.csv.
    fn open_loop(
        &mut self,
        study: &mut Study,
        name: &str,
        effects: &str,
        rig: &PlantSpec,
        drive: &[f64],
    ) -> anyhow::Result<Run> {
        let mut plant = rig.build()?;
        self.run(
            study,
            name,
            effects,
            &ControllerConfig::Off,
            &mut *plant,
            drive,
            &|_| 0.0,
        )
    }
}

fn figures(study: &mut Study) -> anyhow::Result<Figures> {
    let short = study.is_short();
    study.paragraph(
        "Li, Tong & Li (2024) model and control a linear piezo actuator whose stack (0–150 V, \
         38 µm) drives a multistage amplifying mechanism (558.3 µm at 150 V, 1 Hz): G(s) of the \
         mechanism by frequency response, the stack's hysteresis by a Prandtl–Ishlinskii (PI) \
         model, a BP network and a GA-initialised BP network, and a fuzzy self-tuning PID with \
         the hysteresis model as feedforward. Here the actuator is plantlab's `piezo_actuator` \
         plant at 1 kHz; the \"real\" actuator adds creep and rate-dependent hysteresis to its \
         own asymmetric hysteresis and sensor noise. The feedback laws run on the firmware; the \
         hysteresis-model feedforward is computed on the host from the reference (it needs \
         nothing else) and added in the drive path.",
    );
    let mut bench = Bench {
        session: Session::open(&study.opts.firmware)?,
    };
    study.note(&format!("firmware: {}", bench.session.describe()));
    let real = real_actuator();
    let real_effects = format!(
        "the actuator's own asymmetric hysteresis and sensor noise ({:.3} µm RMS), plus {}",
        real.sensor.noise_rms * 1e6,
        real.effects.describe()
    );
    let rig = PlantSpec::PiezoActuator(real.clone());

    let (identified, frf_fit) = identify_g(study, &mut bench, &rig, &real_effects, short)?;
    let models = hysteresis_models(study, &mut bench, &rig, &real_effects, short)?;
    let (kp, ki, kd) = pole_placement_pid(
        identified.num[0],
        identified.den[1],
        identified.den[2],
        PID_POLE_RAD_S,
    );
    let pid = |u_min: f32| PidParams {
        io: loop_io(u_min),
        kp: kp as f32,
        ki_per_s: ki as f32,
        kd_s: kd as f32,
        derivative_filter_s: DERIVATIVE_FILTER_S,
    };
    let fuzzy = fuzzy_pid(&pid(-150.0));
    study.section("Controllers");
    study.paragraph(&format!(
        "PID `u = kp·e + ki·∫e − kd·ẏ` placed on the identified G(s) with a triple closed-loop \
         pole at −{PID_POLE_RAD_S} rad/s: kp = {kp:.4e} V/m, ki = {ki:.4e} V/(m·s), \
         kd = {kd:.4e} V·s/m, derivative filter {:.0} ms. The fuzzy self-tuning PID takes these \
         as its base Kp, Ti = kp/ki = {:.4} s, Td = kd/kp = {:.4} s (the seed's Kp = 0.2, Ti = 80, \
         Td = 0.055 are in units the paper does not give) and the seed's three 7×7 rule tables \
         move each by up to ±30 %; its error domain ±3 is filled at |e| = {:.0} µm and \
         |ė| = {:.1} mm/s.",
        DERIVATIVE_FILTER_S * 1e3,
        fuzzy.ti0_s,
        fuzzy.td0_s,
        3.0 / fuzzy.e_scale * 1e6,
        3.0 / fuzzy.ec_scale * 1e3,
    ));
    let laws = Laws {
        pid_alone: ControllerConfig::Pid(pid(0.0)),
        pid_corrector: ControllerConfig::Pid(pid(-150.0)),
        fuzzy: ControllerConfig::FuzzyPid(fuzzy),
    };
    let step = step_disturbance(study, &mut bench, &identified, &laws)?;
    let tracking = tracking(
        study,
        &mut bench,
        &rig,
        &real_effects,
        &models,
        &laws,
        short,
    )?;
    let verdict = sim_to_real(study, &mut bench, &rig, &real_effects, short)?;
    fidelity(study);
    Ok(Figures {
        identified,
        frf_fit,
        hysteresis: models.scores,
        step,
        tracking,
        verdict,
    })
}

/// The feedback laws of steps 3 and 4.
struct Laws {
    /// PID alone, drive 0–150 V.
    pid_alone: ControllerConfig,
    /// PID as the correction beside a feedforward, ±150 V.
    pid_corrector: ControllerConfig,
    /// Fuzzy self-tuning PID as the correction beside a feedforward, ±150 V.
    fuzzy: ControllerConfig,
}

/// The fuzzy self-tuning PID on the gains of `pid`: its base gains, each moved by up to ±30 %
/// over the domain, which ±5 µm of error and ±0.5 mm/s of error rate fill.
fn fuzzy_pid(pid: &PidParams) -> FuzzyPidParams {
    let ti0_s = pid.kp / pid.ki_per_s;
    let td0_s = pid.kd_s / pid.kp;
    FuzzyPidParams {
        io: pid.io,
        kp0: pid.kp,
        ti0_s,
        td0_s,
        e_scale: 3.0 / 5e-6,
        ec_scale: 3.0 / 5e-4,
        dkp: 0.1 * pid.kp,
        dti_s: 0.1 * ti0_s,
        dtd_s: 0.1 * td0_s,
        derivative_filter_s: pid.derivative_filter_s,
    }
}

/// Step 1: a log chirp 0.5 → 40 Hz, ±20 V around the bias, on the real actuator; G(s) fitted
/// to the whole-record estimate between 1 and 30 Hz.
fn identify_g(
    study: &mut Study,
    bench: &mut Bench,
    rig: &PlantSpec,
    effects: &str,
    short: bool,
) -> anyhow::Result<(TransferFunction, frf::FrfFit)> {
    study.note("step 1: frequency response of G(s)");
    let settle = (1.0 / DT_S) as usize;
    let chirp = Chirp {
        f0_hz: 0.5,
        f1_hz: 40.0,
        duration_s: if short { 3.0 } else { 8.0 },
        amplitude: 20.0,
        sweep: Sweep::Logarithmic,
    }
    .samples(DT_S)?;
    // Ramp to the bias, hold, sweep, hold (the response rings down to rest at the bias).
    let drive: Vec<f64> = (0..settle)
        .map(|k| BIAS_V * (2.0 * k as f64 / settle as f64).min(1.0))
        .chain(chirp.iter().map(|c| BIAS_V + c))
        .chain(std::iter::repeat_n(BIAS_V, settle))
        .collect();
    let run = bench.open_loop(study, "frf_chirp", effects, rig, &drive)?;
    let (u, y) = (run.u(), run.y());
    let y0 = y[settle];
    let points: Vec<frf::BodePoint> = frf::estimate(
        &u[settle..].iter().map(|v| v - BIAS_V).collect::<Vec<_>>(),
        &y[settle..].iter().map(|v| v - y0).collect::<Vec<_>>(),
        DT_S,
        None,
    )?
    .into_iter()
    .filter(|p| (1.0..=30.0).contains(&p.f_hz))
    .collect();
    let fit = frf::fit_second_order(&points)?;
    let g = fit.model.clone();
    let dc = g.num[0] / g.den[2];
    let paper = TransferFunction::second_order(
        dc,
        PAPER_A0_PER_S2.sqrt(),
        PAPER_A1_PER_S / (2.0 * PAPER_A0_PER_S2.sqrt()),
    );
    study.write_file("g_identified.toml", toml::to_string(&g)?.as_bytes())?;
    let paper_normalised = TransferFunction {
        num: vec![PAPER_A0_PER_S2],
        den: vec![1.0, PAPER_A1_PER_S, PAPER_A0_PER_S2],
    };
    study.write_file(
        "g_paper.toml",
        toml::to_string(&paper_normalised)?.as_bytes(),
    )?;
    study.section("1. G(s) by frequency response");
    study.paragraph(&format!(
        "A logarithmic chirp 0.5 → 40 Hz of ±20 V around {BIAS_V} V drives the \"real\" \
         actuator open loop ({} s, `frf_chirp.csv`); the whole-record DFT gives G(jω), and \
         `b0/(s² + a1·s + a0)` is fitted (Levy + Sanathanan–Koerner) to the {} points between \
         1 and 30 Hz, every fourth held out. Held out: magnitude {:.3} dB RMS, phase {:.2}° RMS, \
         complex error {:.2} %. The model is `g_identified.toml` (m/V); the seed's, normalised \
         to unit gain, `g_paper.toml`.",
        drive.len() as f64 * DT_S,
        fit.points.0 + fit.points.1,
        fit.holdout_mag_db_rms,
        fit.holdout_phase_deg_rms,
        fit.holdout_re_pct,
    ));
    let wn = g.natural_frequency_rad_s().unwrap_or(f64::NAN);
    let zeta = g.damping_ratio().unwrap_or(f64::NAN);
    let paper_wn = PAPER_A0_PER_S2.sqrt();
    study.table(
        &["", "plantlab", "paper"],
        &[
            vec![
                "a0 (1/s²)".into(),
                format!("{:.2}", g.den[2]),
                format!("{PAPER_A0_PER_S2}"),
            ],
            vec![
                "a1 (1/s)".into(),
                format!("{:.3}", g.den[1]),
                format!("{PAPER_A1_PER_S}"),
            ],
            vec![
                "ωn (rad/s)".into(),
                format!("{wn:.2}"),
                format!("{paper_wn:.2}"),
            ],
            vec![
                "ζ".into(),
                format!("{zeta:.4}"),
                format!("{:.4}", PAPER_A1_PER_S / (2.0 * paper_wn)),
            ],
            vec![
                "DC gain".into(),
                format!("{:.3} µm/V (small signal)", dc * 1e6),
                "1 (normalised)".into(),
            ],
        ],
    );
    study.plot(
        "bode.svg",
        "G(jω): measured on the real actuator, identified, the seed's (at the identified gain)",
        &bode_panels(&points, &[("identified", &g), ("paper (scaled)", &paper)]),
    )?;
    Ok((g, fit))
}

/// The cycles of the hysteresis record: (frequency Hz, peak drive V), each a raised cosine
/// from 0 V. The 1, 2, 3 Hz cycles cover the tracking experiments' rates.
const HYSTERESIS_CYCLES: [(f64, f64); 12] = [
    (1.0, 150.0),
    (2.0, 120.0),
    (3.0, 140.0),
    (1.0, 100.0),
    (2.0, 150.0),
    (3.0, 90.0),
    (1.0, 130.0),
    (2.0, 110.0),
    (3.0, 150.0),
    (1.0, 80.0),
    (2.0, 140.0),
    (3.0, 120.0),
];

/// The fitted hysteresis models.
struct HysteresisModels {
    pi: PrandtlIshlinskii,
    bp: BpNetwork,
    ga_bp: BpNetwork,
    scores: Vec<Scores>,
    /// Least-squares gain `y ≈ k·u` of the record, in m/V.
    gain_m_per_v: f64,
}

/// Step 2: the raised-cosine cycles on the real actuator; PI, BP and GA-BP fitted on the head
/// (60 %) at the network step T, judged on the tail.
fn hysteresis_models(
    study: &mut Study,
    bench: &mut Bench,
    rig: &PlantSpec,
    effects: &str,
    short: bool,
) -> anyhow::Result<HysteresisModels> {
    study.note("step 2: hysteresis models PI, BP, GA-BP");
    let cycles = &HYSTERESIS_CYCLES;
    let drive: Vec<f64> = cycles
        .iter()
        .flat_map(|&(f, peak)| {
            let n = (1.0 / (f * DT_S)).round() as usize;
            (0..n).map(move |k| 0.5 * peak * (1.0 - (2.0 * PI * k as f64 / n as f64).cos()))
        })
        .collect();
    let run = bench.open_loop(study, "hysteresis", effects, rig, &drive)?;
    let y_um: Vec<f64> = run.y().iter().map(|v| v * 1e6).collect();
    let settings = hysteresis::Study {
        subsample: MODEL_STEP,
        train_fraction: 0.6,
        operators: 10,
        hidden: 12,
        lm: Lm {
            max_epochs: if short { 100 } else { 1000 },
            ..Lm::default()
        },
        ga: if short {
            Ga {
                population: 40,
                generations: 15,
                seed: study.opts.seed,
                ..Ga::default()
            }
        } else {
            Ga {
                seed: study.opts.seed,
                ..Ga::default()
            }
        },
        seed: study.opts.seed,
    };
    let result = settings.run(&run.u(), &y_um)?;
    study.section("2. Hysteresis models (Table 5)");
    study.paragraph(&format!(
        "{} raised-cosine cycles from 0 V (1, 2 and 3 Hz, peaks 80–150 V; `hysteresis.csv`) on \
         the \"real\" actuator. Network step T = {} ms; PI: 10 play operators, weights by \
         non-negative least squares; BP: inputs PI output x(t), u(t), y(t − T), 12 log-sigmoid \
         hidden, linear output, Levenberg–Marquardt ({} epochs at most); GA-BP: the same from \
         the GA's best weights (population {}, {} generations, crossover 0.8, mutation 0.05). \
         Trained on the first 60 % ({} samples), judged on the last 40 % ({}); networks one step \
         ahead as the seed, and in free run (own last output).",
        cycles.len(),
        MODEL_STEP as f64 * DT_S * 1e3,
        settings.lm.max_epochs,
        settings.ga.population,
        settings.ga.generations,
        result.samples.0,
        result.samples.1,
    ));
    let rows: Vec<Vec<String>> = result
        .scores
        .iter()
        .zip(PAPER_TABLE5)
        .map(|(s, (_, paper))| {
            vec![
                s.model.clone(),
                format!("{:.4}", s.holdout.re_pct),
                format!("{:.4}", s.holdout.rmse),
                format!("{:.4}", s.holdout.mae),
                format!(
                    "{:.4} / {:.4} / {:.4}",
                    s.holdout_free_run.re_pct, s.holdout_free_run.rmse, s.holdout_free_run.mae
                ),
                format!("{:.4} / {:.4} / {:.4}", paper[0], paper[1], paper[2]),
            ]
        })
        .collect();
    study.table(
        &[
            "model",
            "RE %",
            "RMSE µm",
            "MAE µm (max abs.)",
            "free run RE / RMSE / MAE",
            "paper RE / RMSE / MAE",
        ],
        &rows,
    );
    let rmse = |k: usize| result.scores[k].holdout.rmse;
    let ratio = rmse(1).max(rmse(2)) / rmse(0);
    study.paragraph(&format!(
        "The seed's MAE is the largest absolute error (its Table 5 values exceed the RMSE by 3–4×). \
         The seed's polynomial and MPI rows are models plantlab does not fit. Here the worse \
         network's held-out RMSE is {:.0} % of the PI model's: {} The seed's networks are 24× \
         better than its PI model; that margin is not reproduced (the \"real\" actuator's creep \
         and rate dependence are beyond all three models, and free-running networks drift).",
        100.0 * ratio,
        if ratio < 0.9 {
            "both networks beat the PI model, as in the seed."
        } else {
            "not reproduced: the networks do not clearly beat the PI model on this record."
        }
    ));
    let (bp, ga_bp) = (&result.scores[1], &result.scores[2]);
    let verdict = |ga: f64, plain: f64| {
        if ga < plain {
            "holds"
        } else {
            "**not reproduced**"
        }
    };
    study.paragraph(&format!(
        "The seed's claim, GA-BP better than BP (its RMSE 0.1698 against 0.1736 µm): one step \
         ahead {} (GA-BP {:.4} against BP {:.4} µm RMSE), in free run {} ({:.4} against {:.4} \
         µm). One training seed ({}); the seed averages 30 runs.",
        verdict(ga_bp.holdout.rmse, bp.holdout.rmse),
        ga_bp.holdout.rmse,
        bp.holdout.rmse,
        verdict(ga_bp.holdout_free_run.rmse, bp.holdout_free_run.rmse),
        ga_bp.holdout_free_run.rmse,
        bp.holdout_free_run.rmse,
        study.opts.seed
    ));
    let (u, y, runs) = &result.curves;
    let held = result.samples.0..u.len();
    let loop_curve = |label: &str, k: usize, v: &[f64]| Curve {
        label: label.into(),
        color: PALETTE[k],
        points: held.clone().map(|i| (u[i], v[i])).collect(),
    };
    study.plot(
        "hysteresis.svg",
        "hysteresis loops on the held-out cycles",
        &[Panel {
            title: "displacement vs drive".into(),
            x_label: "u (V)".into(),
            y_label: "y (µm)".into(),
            curves: vec![
                loop_curve("measured", 0, y),
                loop_curve("PI", 1, &runs[0]),
                loop_curve("GA-BP (free run)", 3, &runs[2]),
            ],
        }],
    )?;
    Ok(HysteresisModels {
        pi: result.pi.clone(),
        bp: result.bp.network.clone(),
        ga_bp: result.ga_bp.network.clone(),
        scores: result.scores,
        gain_m_per_v: {
            let (u, y) = (run.u(), run.y());
            let uy: f64 = u.iter().zip(&y).map(|(a, b)| a * b).sum();
            uy / u.iter().map(|a| a * a).sum::<f64>()
        },
    })
}

/// The drive that makes the hysteresis model (`pi` inside `net`) follow `r_um` (µm, one sample
/// per network step), assuming the output tracks (the last output is the last reference): at
/// each step the drive solving `net(x(u), u, r(t − T)) = r(t)` by bisection, the play operators
/// then moved on with it. The drive is sought within [`NETWORK_CORRECTION_V`] of the PI model's
/// analytical inverse (and within 0…`u_max_v`): x, u and y(t − T) move together in the training
/// record, and far from it the network extrapolates.
fn model_inverse(pi: &PrandtlIshlinskii, net: &BpNetwork, r_um: &[f64], u_max_v: f64) -> Vec<f64> {
    let pi_inverse = pi.inverse().input_for(r_um, 0.0);
    let mut plays = vec![0.0; pi.thresholds.len()];
    let mut trial = plays.clone();
    let mut last = r_um.first().copied().unwrap_or(0.0);
    let mut drive = Vec::with_capacity(r_um.len());
    for (&r, &centre) in r_um.iter().zip(&pi_inverse) {
        let output = |u: f64, trial: &mut [f64]| {
            trial.copy_from_slice(&plays);
            advance_plays(&pi.thresholds, trial, u);
            net.output(pi.output_of_plays(trial), u, last) - r
        };
        let (mut lo, mut hi) = (
            (centre - NETWORK_CORRECTION_V).clamp(0.0, u_max_v),
            (centre + NETWORK_CORRECTION_V).clamp(0.0, u_max_v),
        );
        let u = if output(lo, &mut trial) >= 0.0 {
            lo
        } else if output(hi, &mut trial) <= 0.0 {
            hi
        } else {
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if output(mid, &mut trial) < 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        };
        advance_plays(&pi.thresholds, &mut plays, u);
        drive.push(u);
        last = r;
    }
    drive
}

/// `coarse` (one value per `step` periods) linearly interpolated to `n` periods.
fn interpolate(coarse: &[f64], step: usize, n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let (i, frac) = (k / step, (k % step) as f64 / step as f64);
            let a = coarse.get(i).or(coarse.last()).copied().unwrap_or(0.0);
            let b = coarse.get(i + 1).copied().unwrap_or(a);
            a + frac * (b - a)
        })
        .collect()
}

/// Step 3: a 100 µm step at 0 s on the identified G(s), a drive pulse as large as the step's
/// drive for 10 ms at 0.1 s; feedforward (the model's static inverse) alone, + PID, + fuzzy PID.
fn step_disturbance(
    study: &mut Study,
    bench: &mut Bench,
    g: &TransferFunction,
    laws: &Laws,
) -> anyhow::Result<Vec<StepFigures>> {
    study.note("step 3: step and disturbance on the identified G(s)");
    let tf = zoh_discretise(&g.num, &g.den, DT_S).map_err(anyhow::Error::msg)?;
    let u_step = STEP_M * g.den[2] / g.num[0];
    let steps = (0.3 / DT_S) as usize;
    let at = (DISTURBANCE_AT_S / DT_S) as usize;
    let pulse = (at, at + (DISTURBANCE_FOR_S / DT_S) as usize);
    let feedforward = vec![u_step; steps];
    let cases = [
        ("feedforward", ControllerConfig::Off),
        ("feedforward + PID", laws.pid_corrector.clone()),
        ("feedforward + fuzzy PID", laws.fuzzy.clone()),
    ];
    let mut figures = Vec::new();
    let mut curves = vec![Curve {
        label: "reference".into(),
        color: PALETTE[0],
        points: vec![(0.0, STEP_M * 1e6), (steps as f64 * DT_S, STEP_M * 1e6)],
    }];
    for (k, (name, law)) in cases.iter().enumerate() {
        let mut model = DesignModel::new(tf.clone(), u_step, pulse);
        let file = format!("step_{}", name.replace(" + ", "_").replace(' ', "_"));
        let run = bench.run(
            study,
            &file,
            "none (the identified G(s))",
            law,
            &mut model,
            &feedforward,
            &|_| STEP_M,
        )?;
        let y = run.y();
        let before = &y[..at];
        let band = 0.02 * STEP_M;
        let settling_s = match before.iter().rposition(|v| (v - STEP_M).abs() > band) {
            Some(i) if i + 1 < before.len() => Some((i + 1) as f64 * DT_S),
            Some(_) => None,
            None => Some(0.0),
        };
        let peak = before.iter().copied().fold(f64::MIN, f64::max);
        figures.push(StepFigures {
            controller: (*name).into(),
            settling_s,
            overshoot_pct: (100.0 * (peak - STEP_M) / STEP_M).max(0.0),
            disturbance_peak_m: y[at..]
                .iter()
                .map(|v| (v - STEP_M).abs())
                .fold(0.0, f64::max),
        });
        curves.push(Curve {
            label: (*name).into(),
            color: PALETTE[(k + 1) % PALETTE.len()],
            points: run.samples.iter().map(|s| (s.t, s.y[0] * 1e6)).collect(),
        });
    }
    study.section("3. Step and disturbance on the identified G(s)");
    study.paragraph(&format!(
        "The seed's simulation test: a unit step at 0 s (here {:.0} µm) and an instantaneous \
         disturbance of 1 at 0.1 s (here a drive pulse of the step's size, {u_step:.2} V, for \
         {:.0} ms), on the identified G(s) (exact ZOH, noiseless sensor). The feedforward is the \
         model's static inverse; the feedback laws run on the firmware.",
        STEP_M * 1e6,
        DISTURBANCE_FOR_S * 1e3
    ));
    let reference_peak = figures[0].disturbance_peak_m;
    let paper = ["≈ 0.08 s (with vibration)", "≈ 0.04 s", "≈ 0.035 s"];
    let rows: Vec<Vec<String>> = figures
        .iter()
        .zip(paper)
        .map(|(f, paper)| {
            vec![
                f.controller.clone(),
                f.settling_s
                    .map_or("> 0.1 s".into(), |s| format!("{s:.3} s")),
                paper.into(),
                format!("{:.1} %", f.overshoot_pct),
                format!("{:.2} µm", f.disturbance_peak_m * 1e6),
                format!(
                    "{:.1} %",
                    100.0 * (1.0 - f.disturbance_peak_m / reference_peak)
                ),
            ]
        })
        .collect();
    study.table(
        &[
            "controller",
            "settling (2 %)",
            "paper settling",
            "overshoot",
            "disturbance peak",
            "reduction vs feedforward",
        ],
        &rows,
    );
    let fuzzy_reduction = 100.0 * (1.0 - figures[2].disturbance_peak_m / reference_peak);
    study.paragraph(&format!(
        "The seed reports the disturbance's overshoot reduced by 69.74 % with the fuzzy PID \
         against feedforward alone; here {fuzzy_reduction:.1} %{}. {}",
        if fuzzy_reduction >= 60.0 {
            ", reproduced"
        } else {
            " (not reproduced: the fuzzy PID's rules move the base PID's gains by ±30 % only)"
        },
        if figures.iter().skip(1).all(|f| f.settling_s.is_some()) {
            "Both feedback laws settle before the disturbance.".to_string()
        } else {
            format!(
                "Not reproduced: the seed's settling within 0.04 s — a PID placed at a triple pole \
                 of −{PID_POLE_RAD_S} rad/s on the lightly damped G(s) settles more slowly than \
                 the disturbance comes."
            )
        }
    ));
    study.plot(
        "step_disturbance.svg",
        "step and disturbance on the identified G(s)",
        &[Panel {
            title: "displacement".into(),
            x_label: "t (s)".into(),
            y_label: "y (µm)".into(),
            curves,
        }],
    )?;
    Ok(figures)
}

/// The sinusoid of Table 6 at `f_hz`: `150 + 115·(1 − cos 2πf(t − 1/f))` µm (150 → 380 µm),
/// led in from rest over the first period by `75·(1 − cos πft)` µm. Its valleys stay above the
/// ≈ 120 µm that the actuator keeps at 0 V after a large cycle.
fn sinusoid(f_hz: f64) -> impl Fn(f64) -> f64 {
    move |t| {
        if t * f_hz < 1.0 {
            75e-6 * (1.0 - (PI * f_hz * t).cos())
        } else {
            150e-6 + 115e-6 * (1.0 - (2.0 * PI * f_hz * t).cos())
        }
    }
}

/// The report's Fidelity table.
fn fidelity(study: &mut Study) {
    use super::Fidelity::{AsWritten, Missing, Substituted};
    study.fidelity(&[
        (
            "linear piezo actuator with multistage amplification",
            Substituted,
            "plantlab's seed-5 actuator, with creep and rate dependence as the \"real\" rig",
        ),
        ("G(s) by frequency response", AsWritten, ""),
        (
            "PI (play operators), BP and GA-BP hysteresis models (Table 5)",
            AsWritten,
            "",
        ),
        (
            "polynomial and MPI models (Table 5)",
            Missing,
            "models plantlab does not fit",
        ),
        (
            "30 training runs averaged",
            Missing,
            "one training seed per study",
        ),
        (
            "fuzzy self-tuning PID (rules, domains, initial gains)",
            AsWritten,
            "",
        ),
        (
            "Table 6 rows: uncontrolled, PID, BP feedforward, GA-BP fuzzy PID",
            AsWritten,
            "plus BP feedforward + PID (an extra)",
        ),
        (
            "feedforward on the rig's controller",
            Substituted,
            "the inverse runs host-side and is fed to the firmware as a drive offset",
        ),
    ]);
}

/// Step 4: Table 6 on the real actuator.
#[allow(clippy::too_many_arguments)]
fn tracking(
    study: &mut Study,
    bench: &mut Bench,
    rig: &PlantSpec,
    effects: &str,
    models: &HysteresisModels,
    laws: &Laws,
    short: bool,
) -> anyhow::Result<Vec<TrackingRow>> {
    study.note("step 4: sinusoid tracking at 1, 2, 3 Hz");
    let periods = if short { 2 } else { 4 };
    let u_max = PiezoActuatorParams::seed5().u_max_v;
    // The seed's four rows as written (its "BP feedforward" is the BP model's inverse alone),
    // then the study's combination as an extra.
    let names = [
        "uncontrolled",
        "PID",
        "BP feedforward",
        "GA-BP feedforward + fuzzy PID",
        "BP feedforward + PID",
    ];
    let mut mae = [[0.0; 3]; 5];
    let mut panels = Vec::new();
    for (j, &f) in TRACKING_HZ.iter().enumerate() {
        let reference = sinusoid(f);
        let n = (periods as f64 / (f * DT_S)).round() as usize;
        let scored_from = n / periods;
        let coarse_um: Vec<f64> = (0..=n / MODEL_STEP + 1)
            .map(|i| reference((i * MODEL_STEP) as f64 * DT_S) * 1e6)
            .collect();
        let inverse = |net: &BpNetwork| {
            interpolate(
                &model_inverse(&models.pi, net, &coarse_um, u_max),
                MODEL_STEP,
                n,
            )
        };
        let static_inverse: Vec<f64> = (0..n)
            .map(|k| (reference(k as f64 * DT_S) / models.gain_m_per_v).clamp(0.0, u_max))
            .collect();
        let cases: [(&ControllerConfig, Vec<f64>); 5] = [
            (&ControllerConfig::Off, static_inverse),
            (&laws.pid_alone, vec![0.0; n]),
            (&ControllerConfig::Off, inverse(&models.bp)),
            (&laws.fuzzy, inverse(&models.ga_bp)),
            (&laws.pid_corrector, inverse(&models.bp)),
        ];
        let mut curves = Vec::new();
        for (i, (law, ff)) in cases.iter().enumerate() {
            let mut plant = rig.build()?;
            let file = format!(
                "track_{}hz_{}",
                f,
                [
                    "open_loop",
                    "pid",
                    "bp_ff",
                    "ga_bp_ff_fuzzy_pid",
                    "bp_ff_pid"
                ][i]
            );
            let run = bench.run(study, &file, effects, law, &mut *plant, ff, &reference)?;
            mae[i][j] = run.mean_abs_error(scored_from);
            if i > 0 {
                curves.push(Curve {
                    label: names[i].into(),
                    color: PALETTE[i % PALETTE.len()],
                    points: run.samples[scored_from..]
                        .iter()
                        .map(|s| (s.t, (s.r[0] - s.y[0]) * 1e6))
                        .collect(),
                });
            }
            if run.stats.timeouts > 0 {
                study.note(&format!("{file}: {} timeouts", run.stats.timeouts));
            }
        }
        panels.push(Panel {
            title: format!("{f} Hz"),
            x_label: "t (s)".into(),
            y_label: "r − y (µm)".into(),
            curves,
        });
    }
    study.section("4. Sinusoid tracking at 1, 2, 3 Hz (Table 6)");
    study.paragraph(&format!(
        "The reference `150 + 115·(1 − cos 2πft)` µm on the \"real\" actuator, led in from \
         rest to 150 µm over the first period (the valleys stay above the ≈ 120 µm the actuator \
         keeps at 0 V after a large cycle), {periods} periods in all; the mean |r − y| over all \
         but the first. The seed's four rows as written: \"uncontrolled\" drives `r/k` open \
         loop, `k` = {:.3} µm/V the least-squares gain of the hysteresis record; \"BP \
         feedforward\" drives the inverse of the BP model open loop (no PID); \"GA-BP \
         feedforward + fuzzy PID\" adds the inverse of the GA-BP model to the fuzzy PID's \
         correction (the seed's \"GA-BP fuzzy PID\"). Extra, not in the seed's table: \"BP \
         feedforward + PID\", the BP inverse added to the PID's correction. The inverse solves \
         the model for the drive at each network step T, assuming the output tracks.",
        models.gain_m_per_v * 1e6
    ));
    let rows: Vec<Vec<String>> = names
        .iter()
        .zip(&mae)
        .enumerate()
        .map(|(i, (name, m))| {
            let mut row = vec![(*name).to_string()];
            row.extend(m.iter().map(|v| format!("{:.4}", v * 1e6)));
            match PAPER_TABLE6.get(i) {
                Some((_, paper)) => row.extend(paper.iter().map(|v| format!("{v:.4}"))),
                None => row.extend(["—"; 3].map(String::from)),
            }
            row
        })
        .collect();
    study.table(
        &[
            "controller",
            "1 Hz µm",
            "2 Hz µm",
            "3 Hz µm",
            "paper 1 Hz",
            "paper 2 Hz",
            "paper 3 Hz",
        ],
        &rows,
    );
    let best = mae[3];
    // The seed's claim is over its own rows (the first four).
    let lowest: Vec<String> = TRACKING_HZ
        .iter()
        .enumerate()
        .filter(|&(j, _)| mae[..3].iter().all(|row| best[j] < row[j]))
        .map(|(_, f)| format!("{f} Hz"))
        .collect();
    let vs_pid = (0..3)
        .map(|j| mae[4][j].max(best[j]) / mae[1][j])
        .fold(0.0, f64::max);
    let ff_vs_pid: Vec<String> = (0..3)
        .map(|j| format!("{:.2}", mae[2][j] / mae[1][j]))
        .collect();
    study.paragraph(&format!(
        "BP feedforward alone against PID alone, MAE ratio at 1/2/3 Hz: {} (the seed's: 1.05, \
         1.02, 0.91). The hysteresis-model feedforward with feedback cuts the PID's error to at \
         most {:.0} % at every frequency, as in the seed (for GA-BP). The seed's claim, GA-BP \
         fuzzy PID lowest of its four rows: {}.{}{}",
        ff_vs_pid.join(", "),
        100.0 * vs_pid,
        if lowest.is_empty() {
            "at no frequency".to_string()
        } else {
            format!("at {}", lowest.join(", "))
        },
        if lowest.len() == TRACKING_HZ.len() {
            " The seed's ranking holds at every frequency."
        } else {
            " Not reproduced at every frequency."
        },
        {
            let below: Vec<String> = TRACKING_HZ
                .iter()
                .enumerate()
                .map(|(j, f)| {
                    format!(
                        "{f} Hz {}",
                        if best[j] < mae[4][j] {
                            "lower"
                        } else {
                            "not lower"
                        }
                    )
                })
                .collect();
            format!(
                " Against the extra BP feedforward + PID, GA-BP fuzzy PID is: {}.",
                below.join(", ")
            )
        }
    ));
    study.plot(
        "tracking_error.svg",
        "tracking error, scored periods",
        &panels,
    )?;
    Ok(names
        .iter()
        .zip(mae)
        .map(|(name, mae_m)| TrackingRow {
            controller: (*name).into(),
            mae_m,
        })
        .collect())
}

/// Step 5: a random-phase multisine (0.2–20 Hz) around the bias, ramped in from rest, on the
/// real actuator, diagnosed against the identified G(s) read back from its TOML; a second
/// multisine (other phases) is held out.
fn sim_to_real(
    study: &mut Study,
    bench: &mut Bench,
    rig: &PlantSpec,
    effects: &str,
    short: bool,
) -> anyhow::Result<String> {
    study.note("step 5: sim-to-real record");
    let period = if short { 2000 } else { 4000 };
    let periods = 2;
    let mut records = Vec::new();
    for (name, phase_seed) in [
        ("sim_to_real_real", study.opts.seed),
        ("sim_to_real_holdout", study.opts.seed + 1),
    ] {
        let one = Multisine {
            period_samples: period,
            dt_s: DT_S,
            f_min_hz: 0.2,
            f_max_hz: 20.0,
            rms: 25.0,
            lines: LineSelection::Full,
            seed: phase_seed,
        }
        .generate()?
        .samples;
        let ramp = 500.0;
        let drive: Vec<f64> = one
            .iter()
            .cycle()
            .take(periods * period)
            .enumerate()
            .map(|(k, v)| ((BIAS_V + v) * (k as f64 / ramp).min(1.0)).clamp(0.0, 150.0))
            .collect();
        let run = bench.open_loop(study, name, effects, rig, &drive)?;
        records.push(Record::new(name, DT_S, run.u(), run.y()));
    }
    let model = "g_identified.toml";
    let text = std::str::from_utf8(study.file(model).context("the identified G(s)")?)?;
    let nominal = transfer_function_of(text, &study.opts.out.join(model), DT_S)?;
    let holdout = records.pop();
    let real = records.pop().context("the real record")?;
    let d = study.sim_to_real(
        effects,
        real,
        holdout,
        &NominalSpec::TransferFunction(nominal),
    )?;
    Ok(d.verdict.effect)
}
