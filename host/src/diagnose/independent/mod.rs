//! The independent validation tier (`plantlab diagnose-suite --tier independent`): records the
//! diagnosis has never seen the like of. Its own continuous-time simulator ([`sim`]) plays two
//! machines that are not seed plants — a 10 Hz mass–spring–damper and a third-order voice-coil
//! stage — each with one textbook effect built physically in continuous time, driven by inputs
//! with their own behaviour between samples (held, linear, smooth), held out as separate
//! experiments (from rest with a new excitation, in motion after an unseen preamble) or split in
//! time, under white or coloured sensor noise. The nominal is the continuous transfer function
//! a user would write from the machine's data sheet: exact for clean and effect cases, one of
//! m, c, k off by 15–30 % for parameter-only cases. Nothing here shares the diagnosis's models:
//! the truth is the physics, and the diagnosis is scored against it.

pub mod sim;
pub mod tiers;

use super::data::{split, Record};
use super::nominal::transfer_function_nominal;
use super::suite::unexercised_trace_share;
use super::{diagnose, DiagnoseError, Diagnosis, NominalSpec, Traces};
use serde::Serialize;
use sim::{
    stream_seed, BoucWen, Effect, ExcitationKind, Intersample, Machine, Mechanics, Noise, Signal,
    SUBSTEPS,
};
use std::f64::consts::TAU;
use std::path::Path;

/// How many cases the tier runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TierSize {
    /// Both machines, every effect three times (levels, excitations, held-out kinds and noise
    /// rotated), clean and parameter-only cases for every machine × excitation.
    Full,
    /// The first case of each kind (for tests).
    Reduced,
}

/// How the held-out part is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldoutKind {
    /// A separate experiment from rest with a new excitation seed.
    FromRest,
    /// A separate experiment recorded after an unseen preamble (the machine in motion).
    InMotion,
    /// One record, split in time by the diagnosis (no `--holdout`).
    TimeSplit,
}

/// Samples of a training record (with a separate held-out record).
pub const TRAIN_SAMPLES: usize = 4000;
/// Samples of a separate held-out record.
pub const HOLDOUT_SAMPLES: usize = 2000;
/// Samples of the unseen preamble before an in-motion held-out record.
pub const PREAMBLE_SAMPLES: usize = 1000;
/// Peak of every excitation, share of the drive range.
pub const EXCITATION_PEAK_SHARE: f64 = 0.9;

/// A machine of the tier.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    /// Name.
    pub name: &'static str,
    /// Its mechanics (the truth).
    pub mechanics: Mechanics,
    /// Drive range ± this, input units.
    pub input_limit: f64,
    /// Unit of the input.
    pub input_unit: &'static str,
    /// Sample period, s.
    pub dt_s: f64,
    /// The excitations' band, Hz.
    pub band_hz: (f64, f64),
    /// Shortest and longest hold of a random step, s.
    pub hold_s: (f64, f64),
}

impl Plant {
    /// Peak-to-peak static position over the drive range, m.
    pub fn stroke_m(&self) -> f64 {
        2.0 * self.input_limit * self.mechanics.static_gain_m()
    }
}

/// The two machines: a 10 Hz mass–spring–damper (0.5 kg, ζ = 0.07, force in N, ±20 N) sampled
/// at 1 kHz, and a voice-coil stage (2 kg on a 5 Hz flexure, ζ = 0.1, 4 N/V through a 4 ms
/// current build-up, ±5 V) sampled at 500 Hz.
pub fn plants() -> [Plant; 2] {
    let msd = Mechanics::oscillator(0.5, 10.0, 0.07, 1.0, None);
    let coil = Mechanics::oscillator(2.0, 5.0, 0.1, 4.0, Some(4e-3));
    [
        Plant {
            name: "mass_spring_damper",
            mechanics: msd,
            input_limit: 20.0,
            input_unit: "N",
            dt_s: 1e-3,
            band_hz: (0.5, 30.0),
            hold_s: (0.02, 0.15),
        },
        Plant {
            name: "voice_coil_stage",
            mechanics: coil,
            input_limit: 5.0,
            input_unit: "V",
            dt_s: 2e-3,
            band_hz: (0.25, 15.0),
            hold_s: (0.04, 0.3),
        },
    ]
}

/// Which mechanical parameter a parameter-only case's nominal has wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MechanicalParameter {
    /// The mass.
    Mass,
    /// The damping.
    Damping,
    /// The stiffness.
    Stiffness,
}

/// What a case's machine has that its nominal does not say.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "truth_kind")]
pub enum Truth {
    /// The machine as modelled (`none`).
    Clean,
    /// The nominal has one parameter wrong by `scale` (`parameter_mismatch`).
    ParameterOnly {
        /// The parameter.
        parameter: MechanicalParameter,
        /// The nominal's value over the machine's.
        scale: f64,
    },
    /// One effect.
    Effect(Effect),
}

impl Truth {
    /// The contract name of the truth.
    pub fn contract_name(&self) -> &'static str {
        match self {
            Truth::Clean => "none",
            Truth::ParameterOnly { .. } => "parameter_mismatch",
            Truth::Effect(e) => e.contract_name(),
        }
    }

    /// The localisation region the effect's gap should lie in (the contract's region kinds).
    pub fn expected_region(&self) -> Option<&'static str> {
        match self {
            Truth::Effect(e) => match e {
                Effect::Saturation { .. } => Some("input_near_limits"),
                Effect::DeadZone { .. } => Some("input_near_zero"),
                Effect::InputBacklash { .. }
                | Effect::OutputBacklash { .. }
                | Effect::Hysteresis(_) => Some("input_reversal"),
                Effect::Coulomb { .. } => Some("velocity_reversal"),
                Effect::Stribeck { .. } => Some("low_velocity"),
                Effect::Drift { .. } => Some("late"),
                Effect::Creep { .. } => Some("low_frequency"),
                _ => None,
            },
            _ => None,
        }
    }
}

/// A case's description (everything but its records).
#[derive(Debug, Clone, Serialize)]
pub struct CaseInfo {
    /// Index in the tier.
    pub index: usize,
    /// Name: plant, truth, excitation, held-out kind.
    pub name: String,
    /// The machine.
    pub plant: &'static str,
    /// What the machine has.
    pub truth: Truth,
    /// The truth's contract name.
    pub truth_name: &'static str,
    /// The verdict the case is scored against: the truth, or `none` when the truth leaves no
    /// trace on the held-out output above the noise ([`unexercised_trace_share`]).
    pub expected: &'static str,
    /// The localisation region kind the gap should lie in.
    pub expected_region: Option<&'static str>,
    /// The input signal.
    pub excitation: ExcitationKind,
    /// Its behaviour between samples.
    pub intersample: Intersample,
    /// How the held-out part is obtained.
    pub holdout: HoldoutKind,
    /// The sensor noise.
    pub noise: Noise,
    /// The noise's RMS over the stroke (dimensionless).
    pub noise_share_of_stroke: f64,
    /// The effect's level over its middle one (dimensionless).
    pub level: f64,
    /// The case's seed.
    pub seed: u64,
    /// RMS of what the truth changes in the held-out output, m: the record against the same
    /// input and noise played into the machine the nominal describes.
    pub held_out_trace_m: f64,
}

/// One case: its description, its records and the nominal the user would write.
#[derive(Debug, Clone)]
pub struct IndependentCase {
    /// The description.
    pub info: CaseInfo,
    /// The training record (the whole record for a time split).
    pub train: Record,
    /// The separate held-out record, if any.
    pub holdout: Option<Record>,
    /// The nominal TOML (a continuous transfer function).
    pub nominal_toml: String,
}

/// The effect of kind `i` at `level` (1 the middle) on `plant`, in its physical terms.
fn effect(i: usize, level: f64, plant: &Plant) -> Effect {
    let p = &plant.mechanics;
    let u = plant.input_limit;
    let stroke = plant.stroke_m();
    let period_s = 1.0 / p.natural_frequency_hz();
    let force = u * p.force_per_input;
    let duration_s = TRAIN_SAMPLES as f64 * plant.dt_s;
    // Velocity scale: the static half-stroke at the natural frequency.
    let speed = 0.5 * stroke * TAU * p.natural_frequency_hz();
    match i {
        0 => Effect::Delay {
            delay_s: (1.5 + level) * plant.dt_s,
        },
        1 => Effect::ActuatorLag {
            tau_s: 0.1 * level * period_s,
        },
        2 => Effect::Saturation {
            limit: (0.75 - 0.15 * level) * u,
        },
        3 => Effect::DeadZone {
            half_width: 0.08 * level * u,
        },
        4 => Effect::InputBacklash {
            half_width: 0.05 * level * u,
        },
        5 => Effect::OutputBacklash {
            half_width_m: 0.02 * level * stroke,
        },
        6 => Effect::Coulomb {
            force_n: 0.04 * level * force,
            smoothing_m_per_s: 1e-3 * speed,
        },
        7 => Effect::Stribeck {
            coulomb_n: 0.03 * level * force,
            static_n: 0.08 * level * force,
            stribeck_m_per_s: 0.05 * speed,
            smoothing_m_per_s: 1e-3 * speed,
        },
        8 => {
            // The hysteretic part stays within ±6 % of the drive range.
            let a = 0.3;
            let bound = 0.06 * level * u;
            Effect::Hysteresis(BoucWen {
                a,
                beta_per_unit: 0.5 * a / bound,
                gamma_per_unit: 0.5 * a / bound,
            })
        }
        9 => Effect::Creep {
            tau_s: vec![0.005 * duration_s, 0.05 * duration_s, 0.5 * duration_s],
            share_each: 0.05 * level,
        },
        10 => Effect::Resonance {
            frequency_hz: 2.7 * p.natural_frequency_hz(),
            damping_ratio: 0.03,
            share: 0.04 * level,
        },
        11 => {
            // The cubic term is 30 % of the linear one at the static deflection of full drive.
            let x = 0.5 * stroke;
            Effect::CubicStiffness {
                k3_n_per_m3: 0.3 * level * p.stiffness_n_per_m / (x * x),
            }
        }
        12 => Effect::Quantization {
            lsb_m: stroke / (64.0 / level),
        },
        _ => Effect::Drift {
            rate_m_per_s: 0.04 * level * stroke / duration_s,
            walk_m: 0.005 * level * stroke / (TRAIN_SAMPLES as f64).sqrt(),
        },
    }
}

/// Effect kinds (the arms of [`effect`]).
const EFFECT_KINDS: usize = 14;
/// Levels of each effect, over the middle one: each effect runs once at each, on each machine.
const LEVELS: [f64; 3] = [1.0, 0.6, 1.6];
/// Noise RMS over the stroke, rotated across cases.
const NOISE_SHARES: [f64; 4] = [0.001, 0.003, 0.01, 0.02];
/// AR(1) coefficient of the coloured noise.
const COLOURED_AR1: f64 = 0.9;
const EXCITATIONS: [ExcitationKind; 4] = [
    ExcitationKind::Multisine,
    ExcitationKind::RandomSteps,
    ExcitationKind::BandLimitedNoise,
    ExcitationKind::LinearProfile,
];
const HOLDOUTS: [HoldoutKind; 3] = [
    HoldoutKind::FromRest,
    HoldoutKind::InMotion,
    HoldoutKind::TimeSplit,
];
/// Parameter-only mismatches, rotated: (parameter, nominal over truth).
const MISMATCHES: [(MechanicalParameter, f64); 4] = [
    (MechanicalParameter::Stiffness, 1.25),
    (MechanicalParameter::Mass, 0.8),
    (MechanicalParameter::Damping, 1.28),
    (MechanicalParameter::Stiffness, 0.82),
];

/// The conditions of a case before its records are made.
struct Plan {
    /// Whether the reduced tier has it.
    reduced: bool,
    plant: Plant,
    truth: Truth,
    excitation: ExcitationKind,
    holdout: HoldoutKind,
    noise_share: f64,
    ar1: f64,
    level: f64,
}

/// The plans of the full tier, in order: per machine × excitation two clean cases (white and
/// coloured noise) and a parameter-only one, then every effect at each level on each machine.
/// The held-out kind, noise level and colour rotate on their own counters, so every effect sees
/// several of each.
fn plans() -> Vec<Plan> {
    let mut out = Vec::new();
    let mut j = 0usize;
    let mut push = |reduced, plant: Plant, truth, excitation, level| {
        out.push(Plan {
            reduced,
            plant,
            truth,
            excitation,
            holdout: HOLDOUTS[(j + j / 3) % HOLDOUTS.len()],
            noise_share: NOISE_SHARES[(j / 2) % NOISE_SHARES.len()],
            ar1: if (j + j / 3 + j / 12) % 2 == 1 {
                COLOURED_AR1
            } else {
                0.0
            },
            level,
        });
        j += 1;
    };
    for (p, plant) in plants().into_iter().enumerate() {
        for (e, &excitation) in EXCITATIONS.iter().enumerate() {
            let first = e == 0;
            push(first, plant, Truth::Clean, excitation, 1.0);
            push(false, plant, Truth::Clean, excitation, 1.0);
            let (parameter, scale) = MISMATCHES[(e + p) % MISMATCHES.len()];
            let mismatch = Truth::ParameterOnly { parameter, scale };
            push(first, plant, mismatch, excitation, 1.0);
        }
    }
    for kind in 0..EFFECT_KINDS {
        for (r, &level) in LEVELS.iter().enumerate() {
            for (p, plant) in plants().into_iter().enumerate() {
                let excitation = EXCITATIONS[(kind + 2 * r + p) % EXCITATIONS.len()];
                // The reduced tier: each effect once on the first machine, its level (and so
                // its held-out kind) rotating with the effect.
                let reduced = p == 0 && r == kind % LEVELS.len();
                let truth = Truth::Effect(effect(kind, level, &plant));
                push(reduced, plant, truth, excitation, level);
            }
        }
    }
    out
}

/// The tier's cases; the full tier has 108 (24 clean and parameter-only, 84 effect cases), the
/// reduced one 18 (a clean and a parameter-only case of each machine, and each effect once on
/// the mass–spring–damper).
pub fn cases(size: TierSize) -> Vec<IndependentCase> {
    let all = plans();
    let picked: Vec<(usize, Plan)> = match size {
        TierSize::Full => all.into_iter().enumerate().collect(),
        TierSize::Reduced => all
            .into_iter()
            .enumerate()
            .filter(|(_, plan)| plan.reduced)
            .collect(),
    };
    picked
        .into_iter()
        .map(|(index, plan)| make_case(index, plan))
        .collect()
}

/// The nominal mechanics of a truth (the machine's, or with one parameter off).
fn nominal_mechanics(plant: &Plant, truth: &Truth) -> Mechanics {
    let mut m = plant.mechanics;
    if let Truth::ParameterOnly { parameter, scale } = truth {
        match parameter {
            MechanicalParameter::Mass => m.mass_kg *= scale,
            MechanicalParameter::Damping => m.damping_n_s_per_m *= scale,
            MechanicalParameter::Stiffness => m.stiffness_n_per_m *= scale,
        }
    }
    m
}

/// The nominal TOML a user writes for `mechanics`: its transfer function, with the parameters
/// it comes from in a comment.
pub fn nominal_toml(plant: &Plant, mechanics: &Mechanics) -> String {
    let (num, den) = mechanics.transfer_function();
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let actuator = mechanics
        .actuator_tau_s
        .map_or(String::new(), |tau| format!(", actuator τ = {tau} s"));
    format!(
        "# {}: m = {} kg, c = {} N·s/m, k = {} N/m, {} N per {} of input{actuator}\n\
         # input {} (±{}), output position in m\n\
         kind = \"transfer_function\"\nnum = [{}]\nden = [{}]\n",
        plant.name,
        mechanics.mass_kg,
        mechanics.damping_n_s_per_m,
        mechanics.stiffness_n_per_m,
        mechanics.force_per_input,
        plant.input_unit,
        plant.input_unit,
        plant.input_limit,
        list(&num),
        list(&den)
    )
}

/// The nominal the diagnosis gets for `case`: its TOML, read as `plantlab diagnose --nominal`
/// reads it (a continuous transfer function, discretised once the input's intersample behaviour
/// is read from the training part).
pub fn nominal_spec(case: &IndependentCase) -> Result<NominalSpec, DiagnoseError> {
    let path = Path::new("nominal.toml");
    transfer_function_nominal(&case.nominal_toml, path, case.train.dt_s)
        .map_err(DiagnoseError::from)
}

/// One experiment: its input (and the samples of it the record starts at) and noise seed.
struct Experiment {
    signal: Signal,
    /// Samples simulated.
    samples: usize,
    /// Samples recorded (the last ones).
    recorded: usize,
    noise_seed: u64,
}

impl Experiment {
    fn new(plan: &Plan, samples: usize, recorded: usize, seed: u64, stream: u64) -> Experiment {
        let p = &plan.plant;
        let mut signal = Signal::new(
            plan.excitation,
            p.band_hz,
            p.hold_s,
            EXCITATION_PEAK_SHARE * p.input_limit,
            p.dt_s,
            samples,
            stream_seed(seed, stream),
        );
        // The integrator's stages fall on half substeps.
        signal.tabulate(p.dt_s / (2 * SUBSTEPS) as f64, samples as f64 * p.dt_s);
        Experiment {
            signal,
            samples,
            recorded,
            noise_seed: stream_seed(seed, stream + 100),
        }
    }

    /// The record of `machine` in this experiment under `noise`.
    fn record(&self, machine: &Machine, dt_s: f64, noise: Noise, name: &str) -> Record {
        let clean = machine.run(&self.signal, dt_s, self.samples, SUBSTEPS);
        let y = machine.sense(&clean, dt_s, noise, self.noise_seed);
        let start = self.samples - self.recorded;
        let u = (start..self.samples)
            .map(|k| self.signal.at(k as f64 * dt_s))
            .collect();
        Record::new(name, dt_s, u, y[start..].to_vec())
    }
}

/// The experiments of a case: training and, for a separate holdout, the held-out one.
fn experiments(plan: &Plan, seed: u64) -> (Experiment, Option<Experiment>) {
    match plan.holdout {
        HoldoutKind::TimeSplit => {
            let n = TRAIN_SAMPLES + HOLDOUT_SAMPLES;
            (Experiment::new(plan, n, n, seed, 1), None)
        }
        HoldoutKind::FromRest => (
            Experiment::new(plan, TRAIN_SAMPLES, TRAIN_SAMPLES, seed, 1),
            Some(Experiment::new(
                plan,
                HOLDOUT_SAMPLES,
                HOLDOUT_SAMPLES,
                seed,
                2,
            )),
        ),
        HoldoutKind::InMotion => (
            Experiment::new(plan, TRAIN_SAMPLES, TRAIN_SAMPLES, seed, 1),
            Some(Experiment::new(
                plan,
                PREAMBLE_SAMPLES + HOLDOUT_SAMPLES,
                HOLDOUT_SAMPLES,
                seed,
                2,
            )),
        ),
    }
}

/// The held-out output of `train`/`holdout` as the diagnosis scores it.
fn held_out_output(train: &Record, holdout: Option<&Record>) -> Result<Vec<f64>, DiagnoseError> {
    Ok(split(train.clone(), holdout.cloned())?.holdout.y)
}

/// RMS of `a − b` over their common length.
pub fn rms_difference(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    (a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / n as f64).sqrt()
}

fn make_case(index: usize, plan: Plan) -> IndependentCase {
    let seed = 1000 + index as u64;
    let plant = plan.plant;
    let truth_name = plan.truth.contract_name();
    let noise = Noise {
        rms_m: plan.noise_share * plant.stroke_m(),
        ar1: plan.ar1,
    };
    let machine = Machine {
        mechanics: plant.mechanics,
        effect: match &plan.truth {
            Truth::Effect(e) => e.clone(),
            _ => Effect::None,
        },
    };
    let described = nominal_mechanics(&plant, &plan.truth);
    // The machine the nominal describes, played the same input with the same noise.
    let as_described = Machine {
        mechanics: described,
        effect: Effect::None,
    };
    let name = format!(
        "{index}: {} {truth_name} ({:?}, {:?})",
        plant.name, plan.excitation, plan.holdout
    );
    let (train_x, hold_x) = experiments(&plan, seed);
    let record = |m: &Machine, x: &Experiment, part: &str| {
        x.record(m, plant.dt_s, noise, &format!("{} {part}", plant.name))
    };
    let train = record(&machine, &train_x, "train");
    let holdout = hold_x.as_ref().map(|x| record(&machine, x, "holdout"));
    let trace = {
        let ref_train = record(&as_described, &train_x, "train");
        let ref_hold = hold_x.as_ref().map(|x| record(&as_described, x, "holdout"));
        match (
            held_out_output(&train, holdout.as_ref()),
            held_out_output(&ref_train, ref_hold.as_ref()),
        ) {
            (Ok(a), Ok(b)) => rms_difference(&a, &b),
            _ => f64::NAN,
        }
    };
    let expected = match plan.truth {
        Truth::Clean => "none",
        _ if trace < unexercised_trace_share() * noise.rms_m => "none",
        _ => truth_name,
    };
    IndependentCase {
        info: CaseInfo {
            index,
            name: name.clone(),
            plant: plant.name,
            expected_region: plan.truth.expected_region(),
            truth: plan.truth,
            truth_name,
            expected,
            excitation: plan.excitation,
            intersample: plan.excitation.intersample(),
            holdout: plan.holdout,
            noise,
            noise_share_of_stroke: plan.noise_share,
            level: plan.level,
            seed,
            held_out_trace_m: trace,
        },
        train: Record { name, ..train },
        holdout,
        nominal_toml: nominal_toml(&plant, &described),
    }
}

/// The clean response the nominal TOML of `case` predicts for its training record, from its
/// transfer function (not from the machine's states): what a clean case's record must match to
/// its noise. `None` when the TOML has no `num`/`den` lists.
pub fn nominal_prediction(case: &IndependentCase) -> Option<Vec<f64>> {
    let value: toml::Value = toml::from_str(&case.nominal_toml).ok()?;
    let list = |key: &str| -> Option<Vec<f64>> {
        value
            .get(key)?
            .as_array()?
            .iter()
            .map(|v| v.as_float())
            .collect()
    };
    let (num, den) = (list("num")?, list("den")?);
    let plant = plants().into_iter().find(|p| p.name == case.info.plant)?;
    let plan = Plan {
        reduced: false,
        plant,
        truth: case.info.truth.clone(),
        excitation: case.info.excitation,
        holdout: case.info.holdout,
        noise_share: case.info.noise_share_of_stroke,
        ar1: case.info.noise.ar1,
        level: case.info.level,
    };
    let (train_x, _) = experiments(&plan, case.info.seed);
    Some(sim::transfer_function_response(
        &num,
        &den,
        &train_x.signal,
        plant.dt_s,
        train_x.samples,
        SUBSTEPS,
    ))
}

/// What the diagnosis said on one case.
#[derive(Debug, Clone, Serialize)]
pub struct IndependentResult {
    /// The case.
    pub case: CaseInfo,
    /// The verdict's effect name (`refused` when the diagnosis refused the case).
    pub verdict: String,
    /// The verdict's calibrated confidence (0–1).
    pub confidence: f64,
    /// Its raw confidence (0–1).
    pub raw_confidence: f64,
    /// The verdict's held-out gap reduction.
    pub reduction: f64,
    /// The first three candidates, best first.
    pub top3: Vec<String>,
    /// The verdict's reason.
    pub reason: String,
    /// Why the diagnosis refused the case.
    pub error: Option<String>,
}

/// Diagnose `case` against its nominal.
pub fn diagnose_independent(case: &IndependentCase) -> Result<(Diagnosis, Traces), DiagnoseError> {
    diagnose(
        case.train.clone(),
        case.holdout.clone(),
        &nominal_spec(case)?,
    )
}

fn run_case(case: &IndependentCase) -> IndependentResult {
    match diagnose_independent(case) {
        Ok((d, _)) => IndependentResult {
            case: case.info.clone(),
            verdict: d.verdict.effect.clone(),
            confidence: d.verdict.confidence,
            raw_confidence: d.verdict.raw_confidence,
            reduction: d.verdict.reduction,
            top3: d
                .candidates
                .iter()
                .take(3)
                .map(|c| c.effect.clone())
                .collect(),
            reason: d.verdict.reason,
            error: None,
        },
        Err(e) => IndependentResult {
            case: case.info.clone(),
            verdict: "refused".into(),
            confidence: 0.0,
            raw_confidence: 0.0,
            reduction: 0.0,
            top3: Vec::new(),
            reason: String::new(),
            error: Some(e.to_string()),
        },
    }
}

/// Run the tier's `cases`; `progress(done, total)` after each. The cases run on every core.
/// Returns the results in case order and the wall time, s.
pub fn run_tier(
    cases: &[IndependentCase],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> (Vec<IndependentResult>, f64) {
    let started = std::time::Instant::now();
    let total = cases.len();
    let results = super::dealt_out(cases, |case| Some(run_case(case)), &|k| progress(k, total));
    (results, started.elapsed().as_secs_f64())
}

/// A record as the CSV `plantlab diagnose --real` reads (`t`, `u`, `y`).
pub fn record_csv(rec: &Record) -> String {
    let mut csv = String::from("t,u,y\n");
    for (k, (u, y)) in rec.u.iter().zip(&rec.y).enumerate() {
        csv.push_str(&format!("{},{u},{y}\n", rec.t0_s + k as f64 * rec.dt_s));
    }
    csv
}

/// One line per result: hit mark, case, expected, verdict, confidence, reduction, reason.
pub fn case_lines(results: &[IndependentResult]) -> String {
    let mut out = String::new();
    for r in results {
        let mark = if r.verdict == r.case.expected {
            "ok  "
        } else {
            "MISS"
        };
        let expected = if r.case.expected == r.case.truth_name {
            r.case.expected.to_string()
        } else {
            format!("{} (no held-out trace)", r.case.truth_name)
        };
        out.push_str(&format!(
            "{mark} {:<62} {:<34} -> {:<26} conf {:.2} {:>7.1} %  {}\n",
            r.case.name,
            expected,
            r.verdict,
            r.confidence,
            100.0 * r.reduction,
            r.error.as_deref().unwrap_or(&r.reason)
        ));
    }
    out
}
