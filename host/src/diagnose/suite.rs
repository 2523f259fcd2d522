//! The blind validation suite (`plantlab diagnose-suite`): the simulator plays the real machine
//! with one withheld effect switched on — several levels, two excitations, seeded sensor noise —
//! while the diagnosis gets only the nominal, a linear model identified on a clean run of the
//! same machine. Clean cases (no effect) and parameter-only cases are mixed in, and a few cases
//! carry two effects at once. The summary is the confusion matrix, top-1/top-3 accuracy, the
//! false-attribution rate on clean cases, the median held-out gap reduction, the parameter
//! recovery error and the confidence calibration.
//!
//! The machines are the stable seed plants with a linear core: the XY stage (axis X, Bouc–Wen
//! switched off), the amplified actuator (its Prandtl–Ishlinskii bank and asymmetry switched off)
//! and the ship (interceptor → pitch, straight-line trim and sinkage tables). The arm, the
//! pendulum and the multirotor are integrating or unstable in open loop: their records must be
//! diagnosed in the loop they were recorded in, which the suite does not cover.

use super::calibration::{bin, Table, BINS};
use super::data::{split, Record};
use super::model::{rms_diff, Scales};
use super::nominal::fit_linear_of_order;
use super::seed::SeedNominal;
use super::{diagnose, DiagnoseError, Diagnosis, NominalSpec, NOISE_FLOOR_REDUCTION};
use plantlab_hil::effects::{EffectKind, EffectSet};
use plantlab_hil::plant::PlantSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;

/// The schema name of the suite's JSON.
pub const SCHEMA: &str = "plantlab.diagnose_suite/1";

/// The suite ship's servo rate limit, %/s (far above what a 100 % step over one period needs).
const SHIP_SERVO_RATE_PCT_PER_S: f64 = 1e6;

/// The effects that make physical sense on both piezo machines.
const PIEZO_EFFECTS: [EffectKind; 10] = [
    EffectKind::Delay,
    EffectKind::ActuatorLag,
    EffectKind::Saturation,
    EffectKind::Hysteresis,
    EffectKind::RateDependentHysteresis,
    EffectKind::Creep,
    EffectKind::Resonance,
    EffectKind::CubicStiffness,
    EffectKind::Quantization,
    EffectKind::Drift,
];

/// How many cases the suite runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SuiteSize {
    /// Every plant, three levels per effect, two excitations, clean and parameter-only cases,
    /// effect pairs.
    Full,
    /// One plant, the default level, one excitation (for tests).
    Reduced,
}

/// The nominal every case is diagnosed against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SuiteNominal {
    /// A linear model of the machine's order identified on a clean run (the user's model
    /// identified before the effect appeared).
    #[default]
    Identified,
    /// The machine's own seed-plant description with no effect (the user's simulator).
    SeedPlant,
}

/// The input signal of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Excitation {
    /// Random levels over the drive range, held for random times of the order of the settling.
    RandomSteps,
    /// Eight sines, log-spaced over the band of the plant, random phases, over a mid-range offset.
    Multisine,
}

/// A machine of the suite: a seed plant with a linear core and how to excite it.
struct Machine {
    name: &'static str,
    spec: PlantSpec,
    /// Sample period, s.
    dt_s: f64,
    /// The output diagnosed.
    output: usize,
    /// Order of the machine's linear dynamics from drive to that output (the nominal's order).
    order: usize,
    /// The shortest and longest hold of a random step, s.
    hold_s: (f64, f64),
    /// The multisine's band, Hz.
    band_hz: (f64, f64),
    /// The effects that make physical sense on this machine.
    effects: &'static [EffectKind],
    /// Effect pairs (both on at once).
    pairs: &'static [(EffectKind, EffectKind)],
}

fn machines() -> Vec<Machine> {
    use EffectKind as E;
    let mut stage = PlantSpec::by_name("piezo_stage").expect("seed plant");
    if let PlantSpec::PiezoStage(p) = &mut stage {
        p.bouc_wen.alpha = 0.0;
        p.bouc_wen.beta_per_v = 0.0;
        p.bouc_wen.gamma_per_v = 0.0;
        p.crosstalk = 0.0;
    }
    let mut actuator = PlantSpec::by_name("piezo_actuator").expect("seed plant");
    if let PlantSpec::PiezoActuator(p) = &mut actuator {
        p.hysteresis_width_v = 0.0;
        p.hysteresis_operators = 1;
        p.asymmetry = 0.0;
    }
    let mut ship = PlantSpec::by_name("ship").expect("seed plant");
    if let PlantSpec::Ship(p) = &mut ship {
        let ends = |t: &[f64]| vec![t[0], t[t.len() - 1]];
        p.table_trim_deg = ends(&p.table_trim_deg);
        p.table_sinkage_mm = ends(&p.table_sinkage_mm);
        p.table_interceptor_pct = vec![0.0, 100.0];
        // A servo whose rate limit never binds: the clean machine is then the linear nominal's
        // kind (a 500 %/s limit is itself a nonlinearity the order-4 fit misses).
        p.servo_rate_pct_per_s = SHIP_SERVO_RATE_PCT_PER_S;
    }
    vec![
        Machine {
            name: "piezo_stage",
            spec: stage,
            dt_s: 1e-4,
            output: 0,
            order: 2,
            hold_s: (2e-3, 1e-2),
            band_hz: (20.0, 1500.0),
            effects: &PIEZO_EFFECTS,
            pairs: &[(E::Hysteresis, E::Creep), (E::Delay, E::Saturation)],
        },
        Machine {
            name: "piezo_actuator",
            spec: actuator,
            dt_s: 1e-3,
            output: 0,
            order: 2,
            hold_s: (0.15, 0.6),
            band_hz: (0.5, 30.0),
            effects: &PIEZO_EFFECTS,
            pairs: &[(E::Hysteresis, E::Resonance), (E::Delay, E::Drift)],
        },
        Machine {
            name: "ship",
            spec: ship,
            dt_s: 1e-2,
            output: 1,
            order: 4,
            hold_s: (1.0, 4.0),
            band_hz: (0.05, 2.0),
            effects: &[
                E::Delay,
                E::ActuatorLag,
                E::Saturation,
                E::DeadZone,
                E::Backlash,
                E::Quantization,
                E::Drift,
            ],
            pairs: &[(E::Backlash, E::Delay)],
        },
    ]
}

/// One case: what the machine has, what it is fed.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// Machine (seed plant) name.
    pub plant: &'static str,
    /// The truth: an effect name, `none` (clean) or `parameter_mismatch`.
    pub truth: String,
    /// A second effect switched on at once (pair cases).
    pub second: Option<String>,
    /// The effects as `--effect` arguments.
    pub effects: Vec<String>,
    /// Level 0 (mild) … 2 (strong) of the effect's main parameter.
    pub level: usize,
    /// The input signal.
    pub excitation: Excitation,
    /// Seed of the excitation and the sensor noise.
    pub seed: u64,
}

/// The effect's `--effect` argument at `level`, sized by the machine's ranges.
fn effect_arg(
    kind: EffectKind,
    level: usize,
    m: &Machine,
    span_u: (f64, f64),
    span_y: f64,
) -> String {
    let range = span_u.1 - span_u.0;
    let pick = |v: [f64; 3]| v[level.min(2)];
    let name = kind.name();
    let dt = m.dt_s;
    match kind {
        EffectKind::Delay => format!("{name}:delay_s={}", pick([2.0, 4.0, 8.0]) * dt),
        EffectKind::ActuatorLag => {
            // Lag relative to the plant's own time scale (the shortest hold).
            format!("{name}:tau_s={}", pick([0.05, 0.1, 0.2]) * m.hold_s.0)
        }
        EffectKind::Saturation => {
            let f = pick([0.1, 0.2, 0.3]);
            format!(
                "{name}:min={},max={}",
                span_u.0 + f * range,
                span_u.1 - f * range
            )
        }
        EffectKind::DeadZone => format!(
            "{name}:width={},center={}",
            pick([0.02, 0.05, 0.1]) * range,
            span_u.0 + 0.5 * range
        ),
        EffectKind::Backlash => format!("{name}:width={}", pick([0.01, 0.02, 0.04]) * range),
        EffectKind::Hysteresis => format!("{name}:width={}", pick([0.05, 0.1, 0.2]) * range),
        EffectKind::RateDependentHysteresis => format!(
            "{name}:width={},rate_s={}",
            pick([0.05, 0.1, 0.2]) * range,
            pick([5.0, 10.0, 20.0]) * m.hold_s.0
        ),
        EffectKind::Resonance => format!(
            "{name}:frequency_hz={},damping_ratio=0.05",
            pick([0.05, 0.1, 0.2]) / dt
        ),
        EffectKind::CubicStiffness => format!("{name}:coefficient={}", pick([0.2, 0.4, 0.8])),
        EffectKind::Quantization => format!("{name}:lsb={}", span_y / pick([256.0, 128.0, 64.0])),
        EffectKind::Drift => {
            let duration = RECORD_SAMPLES as f64 * dt;
            format!(
                "{name}:rate_per_s={}",
                pick([0.02, 0.05, 0.1]) * span_y / duration
            )
        }
        EffectKind::ParameterMismatch => match level.min(2) {
            0 => format!("{name}:mass_scale=1.3"),
            1 => format!("{name}:stiffness_scale=0.75"),
            _ => format!("{name}:damping_scale=2.0"),
        },
        _ => name.to_string(),
    }
}

/// Samples of every case's record.
pub const RECORD_SAMPLES: usize = 4000;

/// The machine's drive limits (the excitations keep 5 % in from each end).
fn drive_range(m: &Machine) -> Result<(f64, f64), DiagnoseError> {
    let plant = m.spec.build().map_err(|e| suite_error(m, &e.to_string()))?;
    Ok(plant.input_limits())
}

fn suite_error(m: &Machine, what: &str) -> DiagnoseError {
    DiagnoseError::Suite(format!("machine {}: {what}", m.name))
}

fn excitation(m: &Machine, kind: Excitation, range: (f64, f64), n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = (
        range.0 + 0.05 * (range.1 - range.0),
        range.1 - 0.05 * (range.1 - range.0),
    );
    match kind {
        Excitation::RandomSteps => {
            let mut u = Vec::with_capacity(n);
            while u.len() < n {
                let level = rng.gen_range(lo..hi);
                let hold = rng.gen_range(m.hold_s.0..m.hold_s.1) / m.dt_s;
                let k = (hold.round() as usize).max(1);
                u.extend(std::iter::repeat_n(level, k.min(n - u.len())));
            }
            u
        }
        Excitation::Multisine => {
            let (f0, f1) = m.band_hz;
            let tones: Vec<(f64, f64)> = (0..8)
                .map(|i| {
                    let f = f0 * (f1 / f0).powf(i as f64 / 7.0);
                    (f, rng.gen_range(0.0..std::f64::consts::TAU))
                })
                .collect();
            let raw: Vec<f64> = (0..n)
                .map(|k| {
                    let t = k as f64 * m.dt_s;
                    tones
                        .iter()
                        .map(|(f, ph)| (std::f64::consts::TAU * f * t + ph).sin())
                        .sum::<f64>()
                })
                .collect();
            let peak = raw.iter().fold(1e-12_f64, |a, v| a.max(v.abs()));
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            raw.iter().map(|v| mid + half * v / peak).collect()
        }
    }
}

/// Play `u` into the machine with `effects` on; the output is read through the plant's sensor
/// with noise stream `seed`.
fn play(m: &Machine, effects: &[String], u: &[f64], seed: u64) -> Result<Record, DiagnoseError> {
    let mut spec = m.spec.clone();
    for arg in effects {
        let set = EffectSet::parse_arg(arg).map_err(|e| suite_error(m, &e.to_string()))?;
        spec.effects_mut().merge(set);
    }
    let mut rec = super::seed::simulated_record(&spec, m.output, u, m.dt_s, seed)
        .map_err(|e| suite_error(m, &e.to_string()))?;
    rec.name = format!("{} [{}]", m.name, effects.join(" "));
    Ok(rec)
}

/// The suite's cases.
pub fn cases(size: SuiteSize) -> Vec<Case> {
    let mut out = Vec::new();
    let all = machines();
    let (machines, levels, excitations, seeds): (&[Machine], &[usize], &[Excitation], u64) =
        match size {
            SuiteSize::Full => (
                &all,
                &[0, 1, 2],
                &[Excitation::RandomSteps, Excitation::Multisine],
                3,
            ),
            SuiteSize::Reduced => (&all[1..2], &[1], &[Excitation::RandomSteps], 1),
        };
    let mut seed = 100;
    for m in machines {
        let range = drive_range(m).unwrap_or((0.0, 1.0));
        let span_y = m.spec.build().map_or(1.0, |p| p.output_span(m.output));
        let mut push = |truth: String, second: Option<String>, effects: Vec<String>, level, exc| {
            seed += 1;
            out.push(Case {
                plant: m.name,
                truth,
                second,
                effects,
                level,
                excitation: exc,
                seed,
            });
        };
        for &exc in excitations {
            for s in 0..seeds {
                push("none".into(), None, Vec::new(), s as usize, exc);
            }
            for &level in levels {
                let mismatch = effect_arg(EffectKind::ParameterMismatch, level, m, range, span_y);
                push(
                    "parameter_mismatch".into(),
                    None,
                    vec![mismatch],
                    level,
                    exc,
                );
                for &kind in m.effects {
                    let arg = effect_arg(kind, level, m, range, span_y);
                    push(kind.name().into(), None, vec![arg], level, exc);
                }
            }
            if size == SuiteSize::Full {
                for &(a, b) in m.pairs {
                    let args = vec![
                        effect_arg(a, 1, m, range, span_y),
                        effect_arg(b, 1, m, range, span_y),
                    ];
                    push(a.name().into(), Some(b.name().into()), args, 1, exc);
                }
            }
        }
    }
    out
}

/// What the diagnosis said on one case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case.
    pub case: Case,
    /// The verdict's effect name.
    pub verdict: String,
    /// The verdict's confidence (0–1).
    pub confidence: f64,
    /// The verdict's confidence before calibration (0–1).
    pub raw_confidence: f64,
    /// The verdict's held-out gap reduction.
    pub reduction: f64,
    /// The first three candidates, best first.
    pub top3: Vec<String>,
    /// The two effects reported together, when the diagnosis found a pair.
    pub pair: Option<[String; 2]>,
    /// Relative error of the recovered main parameter (when the effect has one to compare).
    pub parameter_error: Option<f64>,
    /// Its error in its reported standard deviations (when it has one).
    pub parameter_z: Option<f64>,
    /// The verdict's reason, in one sentence.
    pub reason: String,
    /// Why the case could not be diagnosed (the diagnosis refused it).
    pub error: Option<String>,
    /// RMS of what the case's effects change in the held-out output, in the output's unit: the
    /// record against the same machine, input and noise with no effect (`None` for a clean case).
    pub held_out_trace: Option<f64>,
    /// The verdict the case is scored against: the truth, or `none` when the effects leave no
    /// trace on the held-out output (see [`unexercised_trace_share`]).
    pub expected: String,
}

/// Share of the sensor's floor (RMS of its noise and rounding) below which a case's held-out
/// trace is not exercised: on top of that floor it raises the held-out error by less than
/// 1/(1 − 10 %), so even a perfect model of the effect would not reach the
/// [`NOISE_FLOOR_REDUCTION`] the diagnosis asks before it names anything (e.g. a saturation whose
/// held-out input stays inside its limits). Such a case expects `none`.
pub fn unexercised_trace_share() -> f64 {
    ((1.0 - NOISE_FLOOR_REDUCTION).powi(-2) - 1.0).sqrt()
}

impl CaseResult {
    /// The verdict is the expected one.
    pub fn hit(&self) -> bool {
        self.verdict == self.expected
    }

    /// The expected verdict is among the verdict and the first three candidates.
    pub fn in_top3(&self) -> bool {
        self.hit() || self.top3.contains(&self.expected)
    }

    /// Whether the case's effects leave no trace on the held-out output.
    pub fn unexercised(&self) -> bool {
        self.expected != self.case.truth
    }

    /// The truth in words: `a+b` for a pair, marked when it leaves no held-out trace.
    pub fn truth_label(&self) -> String {
        match &self.case.second {
            Some(b) => format!("{}+{b}", self.case.truth),
            None if self.unexercised() => format!("{} (no held-out trace)", self.case.truth),
            None => self.case.truth.clone(),
        }
    }
}

/// The main parameter's relative recovery error, for effects whose simulator parameter the
/// diagnosis reports in the same terms.
fn parameter_error(case: &Case, d: &Diagnosis) -> Option<(f64, Option<f64>)> {
    let arg = case.effects.first()?;
    let given: BTreeMap<&str, f64> = arg
        .split_once(':')?
        .1
        .split(',')
        .filter_map(|kv| {
            let (k, v) = kv.split_once('=')?;
            Some((k, v.parse().ok()?))
        })
        .collect();
    let cand = d.candidates.iter().find(|c| c.effect == case.truth)?;
    let (truth, key) = match case.truth.as_str() {
        "delay" => (given.get("delay_s").copied()?, "delay_s"),
        "actuator_lag" => (given.get("tau_s").copied()?, "tau_s"),
        "saturation" => (given.get("max").copied()?, "upper"),
        "dead_zone" => (0.5 * given.get("width").copied()?, "half_width"),
        "backlash" => (0.5 * given.get("width").copied()?, "half_width"),
        "drift" => (given.get("rate_per_s").copied()?, "trend_per_s"),
        "quantization" => (given.get("lsb").copied()?, "coarse_step"),
        _ => return None,
    };
    let estimate = cand.params.get(key).copied()?;
    let z = cand
        .params
        .get(&format!("{key}_std"))
        .filter(|std| **std > 0.0)
        .map(|std| (estimate - truth).abs() / std);
    Some((((estimate - truth) / truth).abs(), z))
}

/// One calibration bin: cases whose confidence falls in `[from, to)`.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationBin {
    /// Lower edge.
    pub from: f64,
    /// Upper edge.
    pub to: f64,
    /// Cases in the bin.
    pub cases: usize,
    /// Mean reported confidence.
    pub mean_confidence: f64,
    /// Observed hit rate.
    pub hit_rate: f64,
}

/// The suite's figures.
#[derive(Debug, Clone, Serialize)]
pub struct SuiteSummary {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// Single-effect, clean and parameter-only cases judged.
    pub cases: usize,
    /// Share of those whose verdict is the expected one (the truth, or `none` for a case whose
    /// effects leave no trace on the held-out output).
    pub top1: f64,
    /// Share whose verdict is the truth, also for the cases whose effects leave no trace on the
    /// held-out output (a stricter score than any held-out judgement can reach).
    pub top1_against_truth: f64,
    /// Single-effect and parameter-only cases whose effects leave no trace on the held-out
    /// output (see [`unexercised_trace_share`]).
    pub unexercised_cases: usize,
    /// Share whose expected verdict is among the verdict and the first three candidates.
    pub top3: f64,
    /// Share of clean cases whose verdict names an effect (not `none`, `unknown` or
    /// `parameter_mismatch`).
    pub false_attribution_clean: f64,
    /// Median held-out gap reduction over the correctly attributed effect cases.
    pub median_reduction_attributed: f64,
    /// Share of the cases whose recovered main parameter has a standard deviation in which the
    /// truth lies within three of them (`None`: no such case).
    pub parameter_within_3_std: Option<f64>,
    /// Cases whose recovered main parameter has a standard deviation.
    pub parameter_with_std_cases: usize,
    /// Median relative error of the recovered main parameter (delay, lag, saturation level,
    /// dead-zone and backlash width, drift rate), where the truth was named.
    pub median_parameter_error: Option<f64>,
    /// Expected calibration error, Σ bins |hit rate − mean confidence| · share, of the
    /// calibrated confidence cross-validated across excitations (the map fitted on the
    /// random-step cases judges the multisine ones and the other way round).
    pub calibration_error: f64,
    /// The same of the raw (uncalibrated) confidence.
    pub calibration_error_raw: f64,
    /// The calibration map fitted on all single-effect cases (what [`super::calibration::SUITE`]
    /// holds).
    pub calibration_table: Table,
    /// Confidence bins of the cross-validated calibrated confidence.
    pub calibration: Vec<CalibrationBin>,
    /// Pair cases run.
    pub pair_cases: usize,
    /// Share of pair cases whose verdict is one of the two effects and whose other effect is
    /// the reported pair's second or among the first three candidates.
    pub pair_both_reported: f64,
    /// Share of pair cases whose reported pair is exactly the two effects.
    pub pair_found: f64,
    /// Share of single-effect cases (clean and parameter-only included) with a pair reported.
    pub pair_on_single_cases: f64,
    /// Share of pair cases whose verdict is one of the two.
    pub pair_one_named: f64,
    /// `confusion[truth][verdict]` = cases.
    pub confusion: BTreeMap<String, BTreeMap<String, usize>>,
    /// Wall time of the suite, s.
    pub wall_s: f64,
    /// Every case and its result.
    pub results: Vec<CaseResult>,
}

/// The expected calibration error of (confidence, hit) pairs and their bins, the calibration
/// map's ([`bin`]).
pub fn calibration_bins(cases: &[(f64, bool)]) -> (f64, Vec<CalibrationBin>) {
    let bins: Vec<CalibrationBin> = (0..BINS)
        .map(|i| {
            let inside: Vec<&(f64, bool)> = cases.iter().filter(|c| bin(c.0) == i).collect();
            let k = inside.len().max(1) as f64;
            CalibrationBin {
                from: i as f64 / BINS as f64,
                to: (i + 1) as f64 / BINS as f64,
                cases: inside.len(),
                mean_confidence: inside.iter().map(|c| c.0).sum::<f64>() / k,
                hit_rate: inside.iter().filter(|c| c.1).count() as f64 / k,
            }
        })
        .collect();
    let n = cases.len().max(1) as f64;
    let ece = bins
        .iter()
        .map(|b| (b.hit_rate - b.mean_confidence).abs() * b.cases as f64 / n)
        .sum();
    (ece, bins)
}

/// Whether `verdict` names an effect (not `none`, `unknown` or `parameter_mismatch`): on a clean
/// record, a false attribution.
pub fn names_an_effect(verdict: &str) -> bool {
    !matches!(verdict, "none" | "unknown" | "parameter_mismatch")
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Summarise `results` (run in `wall_s` seconds).
pub fn summarise(results: Vec<CaseResult>, wall_s: f64) -> SuiteSummary {
    let (pairs, singles): (Vec<&CaseResult>, Vec<&CaseResult>) =
        results.iter().partition(|r| r.case.second.is_some());
    let share = |f: &dyn Fn(&CaseResult) -> bool, set: &[&CaseResult]| {
        set.iter().filter(|r| f(r)).count() as f64 / set.len().max(1) as f64
    };
    let clean: Vec<&CaseResult> = singles
        .iter()
        .copied()
        .filter(|r| r.case.truth == "none")
        .collect();
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for r in &singles {
        *confusion
            .entry(r.truth_label())
            .or_default()
            .entry(r.verdict.clone())
            .or_default() += 1;
    }
    // The calibration map judged blind: fitted on one excitation's cases, applied to the other's.
    let fitted_on = |keep: &dyn Fn(&CaseResult) -> bool| {
        Table::fit(
            singles
                .iter()
                .filter(|r| keep(r))
                .map(|r| (r.verdict.as_str(), r.raw_confidence, r.hit())),
        )
    };
    let (on_steps, on_sines) = (
        fitted_on(&|r| r.case.excitation == Excitation::RandomSteps),
        fitted_on(&|r| r.case.excitation == Excitation::Multisine),
    );
    let cross_validated: Vec<(f64, bool)> = singles
        .iter()
        .map(|r| {
            let table = match r.case.excitation {
                Excitation::RandomSteps => &on_sines,
                Excitation::Multisine => &on_steps,
            };
            (table.confidence(&r.verdict, r.raw_confidence), r.hit())
        })
        .collect();
    let (calibration_error, calibration) = calibration_bins(&cross_validated);
    let raw: Vec<(f64, bool)> = singles
        .iter()
        .map(|r| (r.raw_confidence, r.hit()))
        .collect();
    let (calibration_error_raw, _) = calibration_bins(&raw);
    let calibration_table = fitted_on(&|_| true);
    let pair_hit = |r: &CaseResult| {
        let second = r.case.second.as_deref().unwrap_or_default();
        r.verdict == r.case.truth || r.verdict == second
    };
    let pair_both = |r: &CaseResult| {
        let second = r.case.second.as_deref().unwrap_or_default();
        let other = if r.verdict == r.case.truth {
            second
        } else {
            r.case.truth.as_str()
        };
        pair_hit(r)
            && (r.top3.iter().any(|c| c == other) || r.pair.as_ref().is_some_and(|p| p[1] == other))
    };
    let pair_found = |r: &CaseResult| {
        let second = r.case.second.as_deref().unwrap_or_default();
        r.pair.as_ref().is_some_and(|p| {
            let mut got = [p[0].as_str(), p[1].as_str()];
            let mut want = [r.case.truth.as_str(), second];
            got.sort_unstable();
            want.sort_unstable();
            got == want
        })
    };
    let with_std: Vec<f64> = singles.iter().filter_map(|r| r.parameter_z).collect();
    SuiteSummary {
        schema: SCHEMA.into(),
        cases: singles.len(),
        top1: share(&|r| r.hit(), &singles),
        top1_against_truth: share(&|r| r.verdict == r.case.truth, &singles),
        unexercised_cases: singles.iter().filter(|r| r.unexercised()).count(),
        top3: share(&|r| r.in_top3(), &singles),
        false_attribution_clean: share(&|r| names_an_effect(&r.verdict), &clean),
        median_reduction_attributed: median(
            singles
                .iter()
                .filter(|r| r.hit() && names_an_effect(&r.verdict))
                .map(|r| r.reduction)
                .collect(),
        )
        .unwrap_or(0.0),
        median_parameter_error: median(singles.iter().filter_map(|r| r.parameter_error).collect()),
        parameter_within_3_std: (!with_std.is_empty())
            .then(|| with_std.iter().filter(|z| **z <= 3.0).count() as f64 / with_std.len() as f64),
        parameter_with_std_cases: with_std.len(),
        calibration_error,
        calibration_error_raw,
        calibration,
        calibration_table,
        pair_cases: pairs.len(),
        pair_both_reported: share(&pair_both, &pairs),
        pair_found: share(&pair_found, &pairs),
        pair_on_single_cases: share(&|r| r.pair.is_some(), &singles),
        pair_one_named: share(&pair_hit, &pairs),
        confusion,
        wall_s,
        results: results.clone(),
    }
}

/// The record of `case` on machine `m`.
fn case_record(m: &Machine, case: &Case) -> Result<Record, DiagnoseError> {
    let range = drive_range(m)?;
    let u = excitation(m, case.excitation, range, RECORD_SAMPLES, case.seed);
    play(m, &case.effects, &u, case.seed)
}

/// The held-out RMS of what `case`'s effects change in the output of `rec` (its record): the
/// same input and noise played into the machine with no effect, both split as the diagnosis
/// splits them. `None` for a clean case.
fn held_out_trace(m: &Machine, case: &Case, rec: &Record) -> Result<Option<f64>, DiagnoseError> {
    if case.effects.is_empty() {
        return Ok(None);
    }
    let clean = play(m, &[], &rec.u, case.seed)?;
    let held_out = |r: Record| split(r, None).map(|s| s.holdout.y);
    Ok(Some(rms_diff(&held_out(rec.clone())?, &held_out(clean)?)))
}

/// The verdict `case` is scored against, given its held-out trace.
fn expected(m: &Machine, case: &Case, trace: Option<f64>) -> String {
    let floor = m.spec.build().map_or(0.0, |p| {
        let sensor = p.sensor(m.output);
        sensor.noise_rms.hypot(sensor.lsb / 12f64.sqrt())
    });
    match trace {
        Some(t) if t < unexercised_trace_share() * floor => "none".into(),
        _ => case.truth.clone(),
    }
}

/// Case `index` of the suite of `size` alone: the case, its record, and the diagnosis with its
/// traces (to look at one case's report).
pub fn diagnose_case(
    size: SuiteSize,
    nominal: SuiteNominal,
    index: usize,
) -> Result<(Case, Record, Diagnosis, super::Traces), DiagnoseError> {
    let all = cases(size);
    let case = all.get(index).cloned().ok_or_else(|| {
        DiagnoseError::Suite(format!(
            "--case {index}: the suite has cases 0..{}",
            all.len()
        ))
    })?;
    let machines = machines();
    let m = machines
        .iter()
        .find(|m| m.name == case.plant)
        .ok_or_else(|| DiagnoseError::Suite(format!("unknown machine {}", case.plant)))?;
    let rec = case_record(m, &case)?;
    let (d, tr) = diagnose(rec.clone(), None, &nominal_of(m, nominal)?)?;
    Ok((case, rec, d, tr))
}

/// Diagnose one case against `nominal`.
fn run_case(m: &Machine, case: &Case, nominal: &NominalSpec) -> CaseResult {
    let outcome = case_record(m, case).and_then(|rec| {
        let trace = held_out_trace(m, case, &rec)?;
        Ok((diagnose(rec, None, nominal)?.0, trace))
    });
    match outcome {
        Ok((d, trace)) => {
            let recovered = parameter_error(case, &d);
            CaseResult {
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
                pair: d.pair.as_ref().map(|p| p.effects.clone()),
                parameter_error: recovered.map(|r| r.0),
                parameter_z: recovered.and_then(|r| r.1),
                reason: d.verdict.reason.clone(),
                error: None,
                held_out_trace: trace,
                expected: expected(m, case, trace),
                case: case.clone(),
            }
        }
        Err(e) => CaseResult {
            verdict: "refused".into(),
            confidence: 0.0,
            raw_confidence: 0.0,
            reduction: 0.0,
            top3: Vec::new(),
            pair: None,
            parameter_error: None,
            parameter_z: None,
            reason: String::new(),
            error: Some(e.to_string()),
            held_out_trace: None,
            expected: case.truth.clone(),
            case: case.clone(),
        },
    }
}

/// The nominal of `m`: its clean seed plant, or the linear model of the machine's order fitted
/// on a clean record (random steps and a multisine of their own seed, back to back) — what a
/// user who identified the machine before the effect appeared would have.
fn nominal_of(m: &Machine, kind: SuiteNominal) -> Result<NominalSpec, DiagnoseError> {
    if kind == SuiteNominal::SeedPlant {
        let seed = SeedNominal::new(m.spec.clone(), Some(m.output), m.name)?;
        return Ok(NominalSpec::SeedPlant(Box::new(seed)));
    }
    let range = drive_range(m)?;
    let mut u = excitation(m, Excitation::RandomSteps, range, RECORD_SAMPLES, 7);
    u.extend(excitation(
        m,
        Excitation::Multisine,
        range,
        RECORD_SAMPLES,
        8,
    ));
    let clean = play(m, &[], &u, 9)?;
    let order = m.order;
    let model = fit_linear_of_order(&clean, &Scales::of(&clean), order)?;
    Ok(NominalSpec::Identified {
        model: Box::new(model),
        description: format!(
            "linear, order {order}, identified on a clean run of the {} (no effect)",
            m.name
        ),
    })
}

/// Run the suite; `progress(done, total)` after each case. The cases run on every core.
pub fn run_suite(
    size: SuiteSize,
    nominal: SuiteNominal,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SuiteSummary, DiagnoseError> {
    let started = std::time::Instant::now();
    let all = machines();
    let mut nominals = BTreeMap::new();
    for m in &all {
        nominals.insert(m.name, nominal_of(m, nominal)?);
    }
    let cases = cases(size);
    let total = cases.len();
    let run = |case: &Case| {
        let m = all.iter().find(|m| m.name == case.plant)?;
        let nominal = nominals.get(case.plant)?;
        Some(run_case(m, case, nominal))
    };
    let results = super::dealt_out(&cases, run, &|k| progress(k, total));
    Ok(summarise(results, started.elapsed().as_secs_f64()))
}

/// The confusion matrix as text: one row per truth, one column per verdict.
pub fn confusion_table(s: &SuiteSummary) -> String {
    confusion_text(&s.confusion)
}

/// `confusion[truth][verdict]` = cases as text: one row per truth, one column per verdict.
pub fn confusion_text(confusion: &BTreeMap<String, BTreeMap<String, usize>>) -> String {
    let mut verdicts: Vec<&String> = confusion.values().flat_map(|r| r.keys()).collect();
    verdicts.sort();
    verdicts.dedup();
    let abbreviate = |v: &str| -> String { v.chars().take(9).collect() };
    let width = confusion
        .keys()
        .map(|t| t.chars().count())
        .max()
        .unwrap_or(0)
        .max(26);
    let mut out = format!("{:<width$}", "truth \\ verdict");
    for v in &verdicts {
        out.push_str(&format!(" {:>9}", abbreviate(v)));
    }
    out.push('\n');
    for (truth, row) in confusion {
        out.push_str(&format!("{truth:<width$}"));
        for v in &verdicts {
            let n = row.get(*v).copied().unwrap_or(0);
            let cell = if n == 0 {
                ".".to_string()
            } else {
                n.to_string()
            };
            out.push_str(&format!(" {cell:>9}"));
        }
        out.push('\n');
    }
    out
}

/// The summary lines printed after the matrix.
pub fn summary_lines(s: &SuiteSummary) -> String {
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    let mut out = String::new();
    out.push_str(&format!(
        "cases: {} (+ {} pair cases), {:.1} s\n",
        s.cases, s.pair_cases, s.wall_s
    ));
    out.push_str(&format!(
        "top-1 accuracy: {} (target ≥ 95 %)\n",
        pct(s.top1)
    ));
    if s.unexercised_cases > 0 {
        out.push_str(&format!(
            "  {} case(s) leave no trace on the held-out output (their effect changes it by less than {:.2} of the sensor's noise and rounding, RMS: no model could close {:.0} % of the gap) and expect `none`; against the effect switched on, top-1 is {}\n",
            s.unexercised_cases,
            unexercised_trace_share(),
            NOISE_FLOOR_REDUCTION * 100.0,
            pct(s.top1_against_truth)
        ));
    }
    out.push_str(&format!("top-3 accuracy: {}\n", pct(s.top3)));
    out.push_str(&format!(
        "false attribution on clean cases: {} (target ≤ 5 %)\n",
        pct(s.false_attribution_clean)
    ));
    out.push_str(&format!(
        "median held-out gap reduction, attributed cases: {} (target ≥ 80 %)\n",
        pct(s.median_reduction_attributed)
    ));
    match s.median_parameter_error {
        Some(e) => out.push_str(&format!("median parameter recovery error: {}\n", pct(e))),
        None => out.push_str("median parameter recovery error: no comparable case\n"),
    }
    if let Some(share) = s.parameter_within_3_std {
        out.push_str(&format!(
            "  the truth within 3 reported standard deviations: {} of the {} cases with one\n",
            pct(share),
            s.parameter_with_std_cases
        ));
    }
    out.push_str(&format!(
        "confidence calibration error (ECE), calibrated and cross-validated across excitations: {:.3} (raw confidence: {:.3})\n",
        s.calibration_error, s.calibration_error_raw
    ));
    for b in s.calibration.iter().filter(|b| b.cases > 0) {
        out.push_str(&format!(
            "  confidence {:.1}–{:.1}: {} cases, mean confidence {:.2}, hit rate {:.2}\n",
            b.from, b.to, b.cases, b.mean_confidence, b.hit_rate
        ));
    }
    let rows: Vec<String> = s
        .calibration_table
        .0
        .iter()
        .map(|row| {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.3}")).collect();
            format!("[{}]", cells.join(", "))
        })
        .collect();
    out.push_str(&format!(
        "calibration table (rows effect/none/unknown/parameter_mismatch, raw-confidence bins of 0.2): [{}]\n",
        rows.join(", ")
    ));
    if s.pair_cases > 0 {
        out.push_str(&format!(
            "effect pairs: one named in {}, both reported (verdict + pair or top-3) in {}, the pair itself found in {}; a pair reported on {} of the single-effect cases\n",
            pct(s.pair_one_named),
            pct(s.pair_both_reported),
            pct(s.pair_found),
            pct(s.pair_on_single_cases)
        ));
    }
    out
}

/// One line per case: machine, truth, level, excitation, verdict, reduction and reason.
pub fn case_lines(s: &SuiteSummary) -> String {
    let mut out = String::new();
    for r in &s.results {
        let truth = r.truth_label();
        let mark = if r.hit() { "ok  " } else { "MISS" };
        let why = r.error.as_deref().unwrap_or(&r.reason);
        out.push_str(&format!(
            "{mark} {:<15} {:<32} L{} {:<12} -> {:<26} {:>6.1} %  {why}\n",
            r.case.plant,
            truth,
            r.case.level,
            format!("{:?}", r.case.excitation),
            r.verdict,
            100.0 * r.reduction
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trace that would raise the held-out error by exactly 1/(1 − 10 %) over the floor.
    /// By hand: √(1/0.9² − 1) = √0.234568 = 0.484322. And by measurement: a trace of that share
    /// of the floor (a sinusoid) on top of a seeded white noise, removed by a perfect model,
    /// closes 10 % of the held-out error, up to the sampling spread of 20 000 samples.
    #[test]
    fn the_unexercised_share_is_where_a_perfect_model_closes_the_noise_floor_reduction() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let t = unexercised_trace_share();
        assert!((t - 0.484322).abs() < 1e-6, "{t}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise: Vec<f64> = (0..20_000)
            .map(|_| Normal::new(0.0, 1.0).unwrap().sample(&mut rng))
            .collect();
        let rms = |v: &mut dyn Iterator<Item = f64>| {
            let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
            (s / n as f64).sqrt()
        };
        let floor = rms(&mut noise.iter().copied());
        let trace = |k: usize| t * floor * std::f64::consts::SQRT_2 * (0.0123 * k as f64).sin();
        let before = rms(&mut noise.iter().enumerate().map(|(k, n)| n + trace(k)));
        let reduction = 1.0 - floor / before;
        assert!(
            (reduction - NOISE_FLOOR_REDUCTION).abs() < 0.01,
            "a perfect model closes {reduction} of a trace at the threshold"
        );
    }

    /// A case whose effect leaves no trace on the held-out output expects `none`; one that
    /// leaves a trace above the sensor's floor, or a clean case, expects its truth.
    #[test]
    fn a_case_without_a_held_out_trace_expects_none() {
        let all = machines();
        let ship = all
            .iter()
            .find(|m| m.name == "ship")
            .expect("the suite has the ship");
        let case = cases(SuiteSize::Full)
            .into_iter()
            .find(|c| c.plant == "ship" && c.truth == "saturation")
            .expect("the ship has saturation cases");
        let sensor = ship.spec.build().expect("ship builds").sensor(ship.output);
        let floor = sensor.noise_rms.hypot(sensor.lsb / 12f64.sqrt());
        assert_eq!(expected(ship, &case, Some(0.0)), "none");
        assert_eq!(expected(ship, &case, Some(0.4 * floor)), "none");
        assert_eq!(expected(ship, &case, Some(0.6 * floor)), "saturation");
        assert_eq!(expected(ship, &case, None), "saturation");
    }
}
