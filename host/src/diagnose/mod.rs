//! Sim-to-real gap diagnosis: where the nominal's held-out error lies, which named effect explains
//! it, and how far it shrinks once that effect is added — judged on held-out data, in free run.
//!
//! - [`calibration`]: the verdict's confidence mapped to the suite's observed hit rates.
//! - [`data`]: records, checks, the train/held-out split.
//! - [`nominal`]: the nominal (transfer-function TOML discretised exactly, or a fitted `linear`).
//! - [`model`]: the model family, its least-squares fit and free-run simulation.
//! - [`effects`]: the candidate augmentations and their parameter search.
//! - [`localise`]: the gap by time segment, frequency band and operating region; residual tests.
//! - [`report`]: Markdown and SVG plots.
//! - [`seed`]: a seed plant's TOML as the nominal, augmented with the simulator's effects.
//! - [`suite`]: the blind validation suite over the simulator's plants and effects.
//!
//! [`diagnose`] is the library entry point (the CLI and a validation suite call it alike).

pub mod calibration;
pub mod data;
pub mod effects;
pub mod independent;
pub mod localise;
pub mod model;
pub mod nominal;
pub mod report;
pub mod seed;
pub mod suite;

use data::{DataError, Record};
use effects::{fit_effect, fit_flexible, fit_recalibrated, Context, ALL_EFFECTS};
use localise::{Localisation, ResidualTests};
use model::{rms_diff, Fitted, Model, Scales};
use nominal::{
    fit_linear, intersample_candidates, tf_model, ContinuousTf, DiscreteTf, Intersample,
    NominalError,
};
use serde::Serialize;
use std::collections::BTreeMap;

/// The nominal model the diagnosis starts from.
#[derive(Debug, Clone)]
pub enum NominalSpec {
    /// A discrete transfer function (from a TOML model that states its `dt`, or discretised by
    /// the caller): used as given.
    TransferFunction(DiscreteTf),
    /// A continuous transfer function (from a TOML model): discretised for the input's
    /// intersample behaviour, which is chosen on the training part unless given
    /// ([`Options::intersample`]).
    Continuous(ContinuousTf),
    /// A linear model the tool fits on the training part, order chosen on validation error.
    Linear,
    /// A model of the diagnosis' family the user already has, e.g. identified on the machine
    /// before it changed (its coefficients are in the data's units; its scales are replaced by the
    /// training part's).
    Identified {
        /// The model.
        model: Box<Model>,
        /// What it is, in words (for the report).
        description: String,
    },
    /// A seed plant's TOML with its parameters: the simulator's plant, augmented with the
    /// simulator's effects.
    SeedPlant(Box<seed::SeedNominal>),
}

/// Why a diagnosis could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DiagnoseError {
    /// Bad data.
    #[error(transparent)]
    Data(#[from] DataError),
    /// Bad or unusable nominal.
    #[error(transparent)]
    Nominal(#[from] NominalError),
    /// The nominal as given is unstable: its free run grows without bound while a record is
    /// bounded, so no gap can be judged against it.
    #[error(
        "the nominal is unstable: a pole at |z| = {pole_magnitude:.6} (sampled every {dt_s} s; \
         stable needs |z| < 1); correct the model, diagnose against the closed loop it runs in, \
         or use `--nominal linear`"
    )]
    UnstableNominal {
        /// Largest pole magnitude of the discrete nominal.
        pole_magnitude: f64,
        /// The record's sample period, s.
        dt_s: f64,
    },
    /// A validation-suite case that cannot be set up (unknown case, machine or effect).
    #[error("validation suite: {0}")]
    Suite(String),
}

/// The schema name of the JSON.
pub const SCHEMA: &str = "plantlab.diagnosis/1";

/// How each model's free run on the held-out part starts. Every model a diagnosis compares (the
/// nominal, each effect, the recalibration, the flexible bound) starts the same way, and no
/// model is credited for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// The output's state at the held-out start fitted by least squares to the held-out record
    /// (as MATLAB's `compare` does by default); a time split's run goes through the training
    /// part first, so the effects' own states carry over.
    #[default]
    Estimate,
    /// From rest at the first held-out input.
    Rest,
    /// Continuing from the end of the training record (a time split, or a held-out record that
    /// was recorded right after the training one).
    Continue,
}

impl InitialState {
    /// Every treatment.
    pub const ALL: [InitialState; 3] = [
        InitialState::Estimate,
        InitialState::Rest,
        InitialState::Continue,
    ];

    /// The contract's name.
    pub fn name(self) -> &'static str {
        match self {
            InitialState::Estimate => "estimate",
            InitialState::Rest => "rest",
            InitialState::Continue => "continue",
        }
    }
}

impl std::str::FromStr for InitialState {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        InitialState::ALL
            .into_iter()
            .find(|i| i.name() == s)
            .ok_or_else(|| {
                format!("`{s}` is not an initial-state treatment: use estimate, rest or continue")
            })
    }
}

/// The choices a diagnosis can be given (the defaults are what a user gets without flags).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// How the held-out free runs start.
    pub initial: InitialState,
    /// The input's intersample behaviour a continuous nominal is discretised for (`None`:
    /// chosen on the training part).
    pub intersample: Option<Intersample>,
    /// Share of a single record that trains when it is split in time
    /// ([`data::TRAIN_FRACTIONS`]).
    pub train_fraction: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            initial: InitialState::default(),
            intersample: None,
            train_fraction: data::TRAIN_FRACTION,
        }
    }
}

/// The nominal's held-out gap.
#[derive(Debug, Clone, Serialize)]
pub struct Gap {
    /// Free-run RMS error on the held-out part (unit of y).
    pub rms: f64,
    /// RMS error over the standard deviation of the held-out output.
    pub nrmse: f64,
    /// Samples judged.
    pub samples: usize,
}

/// One candidate effect, fitted and judged.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Contract effect name.
    pub effect: String,
    /// Where it sits (input, output, …), empty when it has one place.
    pub variant: String,
    /// Physical parameters (`…_std`: one standard deviation).
    pub params: BTreeMap<String, f64>,
    /// Free-run held-out RMS of the augmented model (unit of y).
    pub holdout_rms_after: f64,
    /// 1 − after/before on the held-out part.
    pub reduction: f64,
    /// BIC(augmented) − BIC(nominal) on the training part (negative favours the effect).
    pub delta_bic: f64,
    /// Parameters fitted.
    pub n_params: usize,
    /// Whether the nominal's own coefficients were kept as given (only the effect's parameters
    /// and an offset fitted): the simpler explanation, chosen when it does within
    /// [`KEPT_TOLERANCE`] as well as the effect with the nominal refitted (and the verdict when
    /// it does so against every refit with fewer parameters than the recalibration).
    pub nominal_kept: bool,
    /// Confidence that this is the effect (0–1, heuristic, not yet calibrated on a suite).
    pub confidence: f64,
    /// Localisation findings that agree with this effect.
    pub evidence: Vec<String>,
    /// Its held-out error, measured minus free run (empty when it cannot run; not in the
    /// JSON): what the significance tests compare.
    #[serde(skip)]
    pub holdout_error: Vec<f64>,
}

/// A candidate that was fitted but cannot be the verdict: the record does not identify it.
#[derive(Debug, Clone, Serialize)]
pub struct SetAside {
    /// Contract effect name.
    pub effect: String,
    /// Where it sits, empty when it has one place.
    pub variant: String,
    /// Why, in words (a searched parameter at its search bound, a limit never reached, a
    /// feature outside the excited band).
    pub reason: String,
}

/// The answer.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// Contract effect name, or `none`, `parameter_mismatch`, `unknown`.
    pub effect: String,
    /// Confidence (0–1): the hit rate the validation suite observed for verdicts of this kind
    /// at this raw confidence ([`calibration::SUITE`]).
    pub confidence: f64,
    /// The confidence before calibration (0–1: separation from the runner-up, share of the
    /// flexible bound, distance from the noise floor).
    pub raw_confidence: f64,
    /// Held-out gap reduction of the verdict's model (0 for `none` and `unknown`).
    pub reduction: f64,
    /// Why, in one sentence.
    pub reason: String,
    /// Effects that explain the record as well as the verdict's (within the held-out error's
    /// sampling uncertainty): the record cannot tell them apart.
    pub equivalent: Vec<Equivalent>,
}

/// An effect the record cannot tell from the verdict's.
#[derive(Debug, Clone, Serialize)]
pub struct Equivalent {
    /// Contract effect name.
    pub effect: String,
    /// Its held-out gap reduction.
    pub reduction: f64,
    /// An experiment that would tell the two apart.
    pub experiment: String,
}

/// A second effect on top of the verdict's, when the two together explain the held-out gap
/// clearly better than the verdict's alone.
#[derive(Debug, Clone, Serialize)]
pub struct Pair {
    /// The verdict's effect and the second one, contract names.
    pub effects: [String; 2],
    /// Where the second sits (input, output, …), empty when it has one place.
    pub variant: String,
    /// The second effect's physical parameters (`…_std`: one standard deviation).
    pub params: BTreeMap<String, f64>,
    /// Free-run held-out RMS of the nominal with both effects (unit of y).
    pub holdout_rms_after: f64,
    /// 1 − after/before on the held-out part, both effects.
    pub reduction: f64,
    /// Share of the verdict's remaining held-out gap the second effect closes.
    pub gain_over_single: f64,
}

/// Reference points the verdict is measured against.
#[derive(Debug, Clone, Serialize)]
pub struct Bounds {
    /// Held-out RMS after recalibrating the nominal's own parameters.
    pub recalibrated_rms: f64,
    /// Held-out RMS of the flexible polynomial NARX (an upper bound on what is explainable).
    pub flexible_rms: f64,
}

/// A complete diagnosis (`plantlab.diagnosis/1`).
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// How the data were split.
    pub split: String,
    /// How the held-out free runs started (the same for every model).
    pub initial: InitialState,
    /// The input's intersample behaviour the nominal was discretised for (`null` for a nominal
    /// given in discrete time).
    pub intersample: Option<Intersample>,
    /// Why that intersample behaviour, in words.
    pub intersample_basis: String,
    /// The nominal, in words.
    pub nominal: String,
    /// The nominal's held-out gap.
    pub gap: Gap,
    /// Where the gap lies.
    #[serde(rename = "where")]
    pub location: Localisation,
    /// Residual tests of the nominal on the held-out part.
    pub residual_tests: ResidualTests,
    /// Candidates, best first.
    pub candidates: Vec<Candidate>,
    /// Effects fitted but not identifiable from the record, with why (never the verdict).
    pub set_aside: Vec<SetAside>,
    /// Recalibration and flexible-model reference points.
    pub bounds: Bounds,
    /// The answer.
    pub verdict: Verdict,
    /// A second effect that matters beside the verdict's (both on at once), if any.
    pub pair: Option<Pair>,
}

/// Everything the report needs besides the JSON: the signals.
#[derive(Debug, Clone)]
pub struct Traces {
    /// The held-out record.
    pub holdout: Record,
    /// Nominal free run on it.
    pub nominal: Vec<f64>,
    /// The verdict's (or the best candidate's) free run on it.
    pub augmented: Vec<f64>,
}

/// Reduction below which no model is said to close anything (the gap is at the noise floor).
pub const NOISE_FLOOR_REDUCTION: f64 = 0.10;
/// How far above the white-noise bound the residual's largest autocorrelation (lags 1–20) may
/// be for the gap to count as noise (the largest of 20 is above 1.96/√N most of the time).
const WHITE_MARGIN: f64 = 3.0;
/// How far above a quantizing sensor's rounding error (step/√12 RMS) the nominal's held-out
/// error may be for the gap to count as noise.
const RESOLUTION_MARGIN: f64 = 1.5;
/// Share of the flexible model's reduction a named effect must reach not to be `unknown`.
const EXPLAINED_SHARE: f64 = 0.5;
/// Relative held-out RMS within which the simpler candidate is preferred.
const PARSIMONY_TOLERANCE: f64 = 0.02;
/// Share of the simpler effect's remaining gap an extension of it (Stribeck of Coulomb,
/// rate-dependent of rate-independent hysteresis) must close to be named instead.
const EXTENSION_GAIN: f64 = 0.35;
/// Share of the verdict's remaining held-out gap a second effect on top of it must close for
/// the pair to be reported.
pub(crate) const PAIR_GAIN: f64 = 0.6;

/// Relative held-out RMS within which the nominal as given with an effect is preferred to the
/// effect with the nominal refitted, and within which it beats every refit (the recalibration
/// included) as the verdict.
pub const KEPT_TOLERANCE: f64 = 0.1;

/// Effects that extend another: (extension, the effect it contains).
const EXTENSIONS: [(&str, &str); 2] = [
    ("stribeck_friction", "coulomb_friction"),
    ("rate_dependent_hysteresis", "hysteresis"),
];

pub(crate) fn bic(rms: f64, n: usize, k: usize) -> f64 {
    let n = n as f64;
    n * (rms * rms).max(1e-300).ln() + k as f64 * n.ln()
}

pub(crate) fn reduction(before: f64, after: f64) -> f64 {
    if after.is_finite() {
        1.0 - after / before
    } else {
        f64::NEG_INFINITY
    }
}

/// Diagnose `real` (with an optional separate `holdout`) against `nominal`, with the default
/// [`Options`].
pub fn diagnose(
    real: Record,
    holdout: Option<Record>,
    nominal: &NominalSpec,
) -> Result<(Diagnosis, Traces), DiagnoseError> {
    diagnose_with_progress(real, holdout, nominal, &Options::default(), &|_| {})
}

/// Relative training error within which the simpler intersample behaviour (held, then linear,
/// then band-limited) is kept.
const INTERSAMPLE_TOLERANCE: f64 = 0.02;

/// The discretisation of `tf` for the input of `train`: the `given` behaviour, a held input's
/// zero-order hold, or the kind whose nominal follows the training record best (initial state
/// estimated), the simpler within [`INTERSAMPLE_TOLERANCE`]. With why, in words.
fn read_continuous(
    tf: &ContinuousTf,
    train: &Record,
    scales: &Scales,
    given: Option<Intersample>,
) -> Result<(DiscreteTf, Intersample, String), DiagnoseError> {
    let kinds = intersample_candidates(train, given);
    let field = |message: String| NominalError::Field {
        path: train.name.clone().into(),
        field: "den".into(),
        message,
    };
    let mut tried = Vec::new();
    for kind in &kinds {
        let d = tf.discretise(train.dt_s, *kind).map_err(field)?;
        let rms = tf_model(&d, scales)
            .simulate_estimating_state(train, 0)
            .map_or(f64::INFINITY, |sim| rms_diff(&sim, &train.y));
        tried.push((*kind, d, rms));
    }
    let best = tried.iter().map(|t| t.2).fold(f64::INFINITY, f64::min);
    let pick = tried
        .iter()
        .position(|t| t.2 <= best * (1.0 + INTERSAMPLE_TOLERANCE))
        .unwrap_or(0);
    let tried_line = tried
        .iter()
        .map(|(k, _, rms)| format!("{} {rms:.3e}", k.name()))
        .collect::<Vec<_>>()
        .join(", ");
    let (kind, d, _) = tried.swap_remove(pick);
    let basis = match (given, kinds.len()) {
        (Some(_), _) => "as given (--intersample)".to_owned(),
        (None, 1) => "the training input is held between its changes".to_owned(),
        (None, _) => format!(
            "the nominal follows the training record best read so ({tried_line}; the simpler within {:.0} %)",
            INTERSAMPLE_TOLERANCE * 100.0
        ),
    };
    Ok((d, kind, basis))
}

/// [`diagnose`] with `options`, telling `stage` what it is doing as each stage of the work
/// starts.
pub fn diagnose_with_progress(
    real: Record,
    holdout: Option<Record>,
    nominal: &NominalSpec,
    options: &Options,
    stage: &dyn Fn(&str),
) -> Result<(Diagnosis, Traces), DiagnoseError> {
    let parts = data::split_at_fraction(real, holdout, options.train_fraction)?;
    let (train, hold) = (&parts.train, &parts.holdout);
    let lead = HeldOutRun::of(&parts, options.initial);
    let simulate_hold = |m: &Model| lead.run_model(m);
    let hold_rms = |m: &Model| {
        lead.run_model(m)
            .map_or(f64::INFINITY, |sim| rms_diff(&sim, &hold.y))
    };
    let scales = Scales::of(train);
    let unstable = |tf: &DiscreteTf| -> Result<(), DiagnoseError> {
        let pole = tf.largest_pole_magnitude().unwrap_or(f64::INFINITY);
        if pole > 1.0 + 1e-9 {
            return Err(DiagnoseError::UnstableNominal {
                pole_magnitude: pole,
                dt_s: train.dt_s,
            });
        }
        Ok(())
    };
    let described = |tf: &DiscreteTf| {
        format!(
            "transfer function, discrete num {:?} den {:?}",
            tf.num, tf.den
        )
    };
    let given_discrete = "the nominal is given in discrete time".to_owned();
    let (nominal_model, nominal_text, user_nominal, intersample, intersample_basis) = match nominal
    {
        NominalSpec::TransferFunction(tf) => {
            unstable(tf)?;
            (
                tf_model(tf, &scales),
                described(tf),
                true,
                None,
                given_discrete,
            )
        }
        NominalSpec::Continuous(c) => {
            let (tf, kind, basis) = read_continuous(c, train, &scales, options.intersample)?;
            unstable(&tf)?;
            let text = format!(
                "transfer function num {:?} den {:?} (s), discretised for a {} input: {}",
                c.num,
                c.den,
                kind.name(),
                described(&tf)
            );
            (tf_model(&tf, &scales), text, true, Some(kind), basis)
        }
        NominalSpec::Identified { model, description } => {
            let mut m = (**model).clone();
            m.scales = scales;
            (
                m,
                description.clone(),
                true,
                None,
                "the nominal is given in discrete time".into(),
            )
        }
        NominalSpec::SeedPlant(seed) => return diagnose_seed_plant(&parts, seed),
        NominalSpec::Linear => {
            let kinds = intersample_candidates(train, options.intersample);
            let (m, order, kind) = fit_linear(train, &scales, &kinds)?;
            let basis = if kinds.len() == 1 {
                "the training input is held between its changes, or as given".to_owned()
            } else {
                "the structure (input one sample late, or at once with a tap more) chosen with the order on validation error".to_owned()
            };
            (
                m,
                format!("linear, order {order} (fitted, chosen on validation error)"),
                false,
                Some(kind),
                basis,
            )
        }
    };
    let nominal_hold =
        simulate_hold(&nominal_model).ok_or_else(|| NominalError::Diverges(hold.name.clone()))?;
    let nominal_train_rms = nominal_model.rms_error(train);
    let before = rms_diff(&nominal_hold, &hold.y).max(1e-300);
    let ctx =
        Context::new(nominal_model.structure.clone(), train, scales).starting_from(&nominal_model);
    let nominal_bic = bic(nominal_train_rms, train.len(), nominal_model.theta.len());

    stage(&format!(
        "fitting {} effects on {} training samples",
        ALL_EFFECTS.len(),
        train.len()
    ));
    let mut fits = fit_in_parallel(&ALL_EFFECTS, &ctx, train);
    let within_resolution = within_resolution(&ctx, before);
    // A user's nominal may need only the effect: each one fitted again with the nominal kept
    // (not within the reading's resolution: rounding the nominal's run to the reading would
    // pass for the fix of a gap that is only the reading's).
    let kept = ctx.clone().keeping(&nominal_model);
    if user_nominal && !within_resolution {
        stage("fitting each effect on the nominal as given");
        fits.extend(fit_in_parallel(&ALL_EFFECTS, &kept, train));
    }
    stage("recalibrating the nominal and fitting the flexible bound");
    let recalibrated = {
        let refitted: Vec<&Fitted> = fits
            .iter()
            .filter(|f| !f.nominal_kept)
            .map(|f| &f.fitted)
            .collect();
        fit_recalibrated(&ctx, train, &refitted)
    };
    fits.retain_mut(|f| {
        f.effect != effects::Effect::Resonance
            || recalibrated
                .as_ref()
                .is_some_and(|r| effects::confirm_resonance(f, r, &ctx))
    });
    // Only what the record identifies may be the verdict; the rest is listed with why.
    let mut set_aside = Vec::new();
    fits.retain(|f| {
        let context = if f.nominal_kept { &kept } else { &ctx };
        match effects::unidentifiable(f, context, train) {
            Some(reason) => {
                set_aside.push(SetAside {
                    effect: f.effect.name().into(),
                    variant: f.variant.clone(),
                    reason,
                });
                false
            }
            None => true,
        }
    });
    let flexible = fit_flexible(&ctx, train);
    let held_rms = |m: Option<&Model>| m.map_or(f64::INFINITY, hold_rms);
    let recal_rms = held_rms(recalibrated.as_ref().map(|f| &f.model));
    let flex_rms = held_rms(flexible.as_ref().map(|f| &f.model));

    let location_before = localise::Localiser::new(hold, &nominal_hold, &ctx);
    // A fit's held-out RMS, its reduction of the gap and its ΔBIC against the nominal.
    let judged = |fitted: &Fitted, n_params: usize| {
        let error = held_out_error(simulate_hold(&fitted.model).as_deref(), &hold.y);
        let after = rms_of(&error);
        let delta_bic = bic(fitted.train_rms, train.len(), n_params) - nominal_bic;
        (after, reduction(before, after), delta_bic, error)
    };
    let mut scored: Vec<(Candidate, Scored)> = Vec::new();
    for f in fits {
        let (holdout_rms_after, gap_reduction, delta_bic, holdout_error) =
            judged(&f.fitted, f.n_params);
        let cand = Candidate {
            effect: f.effect.name().into(),
            variant: f.variant,
            params: f.params,
            holdout_rms_after,
            reduction: gap_reduction,
            delta_bic,
            n_params: f.n_params,
            nominal_kept: f.nominal_kept,
            confidence: 0.0,
            evidence: location_before.evidence(f.effect),
            holdout_error,
        };
        let fit = Scored {
            search: Some(f.search),
            fitted: f.fitted,
        };
        // One candidate per effect.
        match scored.iter_mut().find(|(c, _)| c.effect == cand.effect) {
            Some(slot) => {
                if preferred(&cand, &slot.0) {
                    *slot = (cand, fit);
                }
            }
            None => scored.push((cand, fit)),
        }
    }
    if user_nominal {
        if let Some(r) = &recalibrated {
            scored.push((
                Candidate {
                    effect: "parameter_mismatch".into(),
                    variant: String::new(),
                    params: BTreeMap::new(),
                    holdout_rms_after: recal_rms,
                    reduction: reduction(before, recal_rms),
                    delta_bic: bic(r.train_rms, train.len(), r.model.theta.len()) - nominal_bic,
                    n_params: r.model.theta.len(),
                    nominal_kept: false,
                    confidence: 0.0,
                    evidence: Vec::new(),
                    holdout_error: held_out_error(simulate_hold(&r.model).as_deref(), &hold.y),
                },
                Scored {
                    fitted: r.clone(),
                    search: None,
                },
            ));
        }
    }
    let residual_tests = location_before.tests();
    let white = is_white(&residual_tests, within_resolution);
    let reading_step = ctx.y_lattice.map_or(0.0, |(step, _)| step);
    let references = References::new(
        hold,
        before,
        [recal_rms, flex_rms],
        (user_nominal, white),
        reading_step,
    )
    .with_nominal_error(held_out_error(Some(&nominal_hold), &hold.y));
    stage("polishing the finalists and looking for a second effect");
    // The finalists' searched parameters polished on their final fits, with their spreads;
    // then judged again.
    rank(&mut scored);
    for (c, fit) in scored.iter_mut().take(FINALISTS) {
        let Some(search) = &mut fit.search else {
            continue;
        };
        let context = if c.nominal_kept { &kept } else { &ctx };
        c.params = search.polish(context, train, &mut fit.fitted);
        (
            c.holdout_rms_after,
            c.reduction,
            c.delta_bic,
            c.holdout_error,
        ) = judged(&fit.fitted, c.n_params);
    }
    let verdict = judge(&mut scored, &references);
    let verdicts_fit = scored.iter().find(|(c, _)| c.effect == verdict.effect);
    let chosen = verdicts_fit
        .or(scored.first())
        .map(|(_, m)| m.fitted.model.clone())
        .unwrap_or_else(|| nominal_model.clone());
    let pair = verdicts_fit.and_then(|(first, fit)| {
        let model = &fit.fitted.model;
        let runners_up: Vec<effects::Effect> = scored
            .iter()
            .filter(|(c, _)| c.effect != first.effect && c.reduction > 0.0)
            .filter_map(|(c, _)| ALL_EFFECTS.iter().copied().find(|e| e.name() == c.effect))
            .collect();
        second_effect(first, model, &runners_up, &ctx, train, &hold_rms, before)
    });
    let augmented = simulate_hold(&chosen).unwrap_or_else(|| nominal_hold.clone());
    let location = location_before.localise(&augmented);
    let candidates = scored.into_iter().map(|(c, _)| c).collect();
    let about = [parts.description, nominal_text];
    let reading = Reading {
        initial: options.initial,
        intersample,
        intersample_basis,
    };
    let d = references.diagnosis(
        about,
        reading,
        location,
        residual_tests,
        (candidates, set_aside),
        (verdict, pair),
    );
    let runs = Traces {
        holdout: parts.holdout,
        nominal: nominal_hold,
        augmented,
    };
    Ok((d, runs))
}

impl Gap {
    /// The gap of a free run `before` RMS off the held-out record `hold`.
    fn of(before: f64, hold: &Record) -> Gap {
        let n = hold.len() as f64;
        let m = hold.y.iter().sum::<f64>() / n;
        let y_std = (hold.y.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt();
        Gap {
            rms: before,
            nrmse: before / y_std.max(1e-300),
            samples: hold.len(),
        }
    }
}

/// Candidates (the first ranked) whose searched parameters are polished and get their spreads.
const FINALISTS: usize = 3;

/// A candidate's fit, and where its searched parameters sit (none for the recalibration).
struct Scored {
    fitted: Fitted,
    search: Option<effects::Search>,
}

/// How a model's free run on the held-out part is made ([`InitialState`]): from the state
/// estimated on the held-out record (a time split's run goes through the training part first),
/// from rest, or continuing from the training record (joined once, scored after).
struct HeldOutRun<'a> {
    hold: &'a Record,
    joined: Option<(Record, usize)>,
    initial: InitialState,
}

impl<'a> HeldOutRun<'a> {
    fn of(parts: &'a data::Split, initial: InitialState) -> Self {
        let hold = &parts.holdout;
        let before = match (initial, &parts.lead) {
            (InitialState::Rest, _) => None,
            (_, Some(lead)) => Some(lead),
            (InitialState::Continue, None) => Some(&parts.train),
            (InitialState::Estimate, None) => None,
        };
        Self {
            hold,
            joined: before.map(|l| (l.followed_by(hold), l.len())),
            initial,
        }
    }

    /// The treatment a simulator's own free run gets (it starts at rest, or goes through the
    /// training part of a time split): its state cannot be estimated.
    fn simulator_initial(&self) -> InitialState {
        if self.joined.is_some() {
            InitialState::Continue
        } else {
            InitialState::Rest
        }
    }

    /// The held-out samples of `m`'s free run.
    fn run_model(&self, m: &Model) -> Option<Vec<f64>> {
        let tail = |(y, from): (Vec<f64>, usize)| {
            let mut y = y;
            y.split_off(from)
        };
        match (self.initial, &self.joined) {
            (InitialState::Rest, _) => m.simulate_from_rest(self.hold),
            (InitialState::Estimate, Some((record, from))) => m
                .simulate_estimating_state(record, *from)
                .map(|y| tail((y, *from))),
            (InitialState::Estimate, None) => m.simulate_estimating_state(self.hold, 0),
            (InitialState::Continue, Some((record, from))) => {
                m.simulate(record).map(|y| tail((y, *from)))
            }
            (InitialState::Continue, None) => m.simulate(self.hold),
        }
    }

    /// The held-out samples of a simulator's free run `simulate` (see
    /// [`HeldOutRun::simulator_initial`]).
    fn run(&self, simulate: impl Fn(&Record) -> Option<Vec<f64>>) -> Option<Vec<f64>> {
        match &self.joined {
            Some((record, from)) => simulate(record).map(|mut y| y.split_off(*from)),
            None => simulate(self.hold),
        }
    }

    /// The held-out RMS error of a simulator's free run `simulate` (∞ when it cannot run).
    fn rms(&self, simulate: impl Fn(&Record) -> Option<Vec<f64>>) -> f64 {
        self.run(simulate)
            .map_or(f64::INFINITY, |sim| rms_diff(&sim, &self.hold.y))
    }
}

/// How the held-out runs started and how the input was read, for the JSON.
struct Reading {
    initial: InitialState,
    intersample: Option<Intersample>,
    intersample_basis: String,
}

/// The held-out error `y − run` (empty when there is no run).
fn held_out_error(run: Option<&[f64]>, y: &[f64]) -> Vec<f64> {
    run.map_or_else(Vec::new, |r| y.iter().zip(r).map(|(y, s)| y - s).collect())
}

/// RMS of an error (∞ when empty: the model could not run).
fn rms_of(error: &[f64]) -> f64 {
    if error.is_empty() {
        f64::INFINITY
    } else {
        (error.iter().map(|e| e * e).sum::<f64>() / error.len() as f64).sqrt()
    }
}

/// Batches a comparison of held-out errors is made over, at least.
const MIN_BATCHES: usize = 20;

/// How much smaller `better`'s held-out squared errors are than `worse`'s, in standard errors:
/// the held-out record cut into batches, in each the log of the ratio of the two mean squared
/// errors, and the t statistic of their mean. A batch is twice the lag at which the loss
/// difference's autocorrelation first falls below 0.05 (a free run's errors are correlated over
/// the plant's time constants), so batches are close to independent; there are at least
/// [`MIN_BATCHES`]. The log ratio weighs each batch by its relative improvement, so a few
/// bursts of a large error do not drown a consistent one. Positive when `better` is better; ∞
/// when only `better` runs, −∞ when only `worse` does.
pub fn improvement_z(worse: &[f64], better: &[f64]) -> f64 {
    match (worse.is_empty(), better.is_empty()) {
        (_, true) => return f64::NEG_INFINITY,
        (true, false) => return f64::INFINITY,
        _ => {}
    }
    let n = worse.len().min(better.len());
    if n < 2 * MIN_BATCHES {
        return 0.0;
    }
    let d: Vec<f64> = worse
        .iter()
        .zip(better)
        .map(|(a, b)| a * a - b * b)
        .collect();
    let mean = d.iter().sum::<f64>() / n as f64;
    let centred: Vec<f64> = d.iter().map(|v| v - mean).collect();
    let var0 = centred.iter().map(|v| v * v).sum::<f64>();
    let max_batch = n / MIN_BATCHES;
    let mut decorrelated = max_batch;
    if var0 > 0.0 {
        for lag in 1..max_batch {
            let c: f64 = centred[lag..]
                .iter()
                .zip(&centred)
                .map(|(a, b)| a * b)
                .sum::<f64>()
                / var0;
            if c < 0.05 {
                decorrelated = lag;
                break;
            }
        }
    }
    let batch = (2 * decorrelated).clamp(1, max_batch);
    let energy = |e: &[f64]| e.iter().map(|v| v * v).sum::<f64>().max(1e-300);
    let ratios: Vec<f64> = worse[..n]
        .chunks_exact(batch)
        .zip(better[..n].chunks_exact(batch))
        .map(|(a, b)| (energy(a) / energy(b)).ln())
        .collect();
    let m = ratios.len() as f64;
    let rm = ratios.iter().sum::<f64>() / m;
    let var = ratios.iter().map(|r| (r - rm) * (r - rm)).sum::<f64>() / (m - 1.0).max(1.0);
    let se = (var / m).sqrt();
    if se > 1e-12 * rm.abs().max(1e-300) {
        rm / se
    } else if rm > 0.0 {
        f64::INFINITY
    } else if rm < 0.0 {
        f64::NEG_INFINITY
    } else {
        0.0
    }
}

/// A coarse sensor's rounding error is not white (it is constant over a hold) but it is the
/// floor all the same: the nominal's error `before` within the reading's resolution counts as
/// noise. A coarser stage before the reading is an effect, not the reading's floor.
fn within_resolution(ctx: &Context, before: f64) -> bool {
    ctx.y_coarse.is_none()
        && ctx
            .y_lattice
            .is_some_and(|(step, _)| within_reading(before, step))
}

/// Whether an error of `rms` is within the rounding error of a reading of `step`.
fn within_reading(rms: f64, step: f64) -> bool {
    rms <= reading_floor(step)
}

/// The RMS error within which a model's free run matches a reading of `step` (its rounding
/// error, with a margin): differences below it are the reading's, not evidence.
fn reading_floor(step: f64) -> f64 {
    RESOLUTION_MARGIN * step / 12f64.sqrt()
}

/// Whether the nominal's held-out residual counts as noise.
fn is_white(tests: &ResidualTests, within_resolution: bool) -> bool {
    within_resolution || tests.whiteness_max_autocorrelation <= WHITE_MARGIN * tests.white_bound
}

/// What the candidates are judged against.
struct References {
    /// The nominal's held-out gap.
    gap: Gap,
    /// Held-out RMS of the recalibrated nominal.
    recal_rms: f64,
    /// Held-out RMS of the flexible bound.
    flex_rms: f64,
    /// Whether the nominal is the user's (not fitted by the tool).
    user_nominal: bool,
    /// Whether the nominal's residual counts as noise.
    white: bool,
    /// Held-out RMS within which a model matches the reading (its rounding error; 0 when the
    /// reading's step is unknown): a fit that gets there is as good as any other.
    reading_floor: f64,
    /// The nominal's held-out error (empty: unknown, the held-out RMS alone decides).
    nominal_error: Vec<f64>,
}

impl References {
    /// The references of a nominal `before` RMS off `hold`, with the recalibrated and flexible
    /// held-out RMS `bounds`, read in steps of `reading_step` (0: unknown).
    fn new(
        hold: &Record,
        before: f64,
        bounds: [f64; 2],
        (user_nominal, white): (bool, bool),
        reading_step: f64,
    ) -> Self {
        let [recal_rms, flex_rms] = bounds;
        Self {
            gap: Gap::of(before, hold),
            recal_rms,
            flex_rms,
            user_nominal,
            white,
            reading_floor: reading_floor(reading_step),
            nominal_error: Vec::new(),
        }
    }

    /// The same references with the nominal's held-out error `error`, for the significance
    /// tests.
    fn with_nominal_error(mut self, error: Vec<f64>) -> Self {
        self.nominal_error = error;
        self
    }

    /// The diagnosis `about` a split and a nominal (both in words), the gap's `location` and
    /// residual `tests`, the ranked `candidates` and the `answer` (verdict and pair).
    fn diagnosis(
        &self,
        about: [String; 2],
        reading: Reading,
        location: Localisation,
        tests: ResidualTests,
        (candidates, set_aside): (Vec<Candidate>, Vec<SetAside>),
        answer: (Verdict, Option<Pair>),
    ) -> Diagnosis {
        let [split, nominal] = about;
        Diagnosis {
            schema: SCHEMA.into(),
            split,
            initial: reading.initial,
            intersample: reading.intersample,
            intersample_basis: reading.intersample_basis,
            nominal,
            gap: self.gap.clone(),
            location,
            residual_tests: tests,
            candidates,
            set_aside,
            bounds: Bounds {
                recalibrated_rms: self.recal_rms,
                flexible_rms: self.flex_rms,
            },
            verdict: answer.0,
            pair: answer.1,
        }
    }
}

/// Rank the candidates and decide.
fn judge<M>(scored: &mut [(Candidate, M)], r: &References) -> Verdict {
    rank(scored);
    decide(scored, r)
}

/// Diagnose against a seed plant's TOML (see [`seed`]).
fn diagnose_seed_plant(
    parts: &data::Split,
    nominal: &seed::SeedNominal,
) -> Result<(Diagnosis, Traces), DiagnoseError> {
    use plantlab_hil::effects::EffectKind;
    use plantlab_hil::plant::PlantSpec;
    let (train, hold) = (&parts.train, &parts.holdout);
    let lead = HeldOutRun::of(parts, InitialState::Continue);
    let ctx = seed::linear_context(train)?;
    let sensor_lsb = nominal.sensor_lsb();
    let sizes = seed::Sizes::of(train).with_stage_of(&ctx, sensor_lsb);
    let limit = sizes.divergence_limit(train);
    let run_hold = |spec: &PlantSpec| lead.run(|r| nominal.free_run(spec, r, limit));
    let hold_rms = |spec: &PlantSpec| lead.rms(|r| nominal.free_run(spec, r, limit));
    let diverges = |r: &Record| NominalError::Diverges(r.name.clone());
    let nominal_hold = run_hold(&nominal.spec).ok_or_else(|| diverges(hold))?;
    let nominal_train = nominal
        .free_run(&nominal.spec, train, limit)
        .ok_or_else(|| diverges(train))?;
    let before = rms_diff(&nominal_hold, &hold.y).max(1e-300);
    let nominal_bic = bic(rms_diff(&nominal_train, &train.y), train.len(), 0);
    let kinds = seed::candidate_effects(&nominal.spec);
    let fits = seed::fit_all(nominal, &nominal.spec, &kinds, train, &sizes);
    let recalibrated = seed::fit_effect(
        nominal,
        &nominal.spec,
        EffectKind::ParameterMismatch,
        train,
        &sizes,
    );
    let flex_rms =
        fit_flexible(&ctx, train).map_or(f64::INFINITY, |f| lead.rms(|r| f.model.simulate(r)));
    let location_before = localise::Localiser::new(hold, &nominal_hold, &ctx);
    let judged = |f: &seed::SeedFit| {
        let evidence = ALL_EFFECTS
            .iter()
            .find(|e| e.name() == f.kind.name())
            .map(|&e| location_before.evidence(e))
            .unwrap_or_default();
        let error = held_out_error(run_hold(&f.spec).as_deref(), &hold.y);
        let after = (rms_of(&error), error);
        let c = seed::candidate(f, after, before, nominal_bic, train.len(), evidence);
        (c, f.spec.clone())
    };
    let mut scored: Vec<(Candidate, PlantSpec)> = fits.iter().map(judged).collect();
    let recal = recalibrated.as_ref().map(judged);
    let recal_rms = recal
        .as_ref()
        .map_or(f64::INFINITY, |r| r.0.holdout_rms_after);
    scored.extend(recal);
    let residual_tests = location_before.tests();
    // The reading's floor is the plant's own sensor's count.
    let white = is_white(&residual_tests, within_reading(before, sensor_lsb));
    let references = References::new(
        hold,
        before,
        [recal_rms, flex_rms],
        (true, white),
        sensor_lsb,
    )
    .with_nominal_error(held_out_error(Some(&nominal_hold), &hold.y));
    let verdict = judge(&mut scored, &references);
    let verdicts_fit = scored.iter().find(|(c, _)| c.effect == verdict.effect);
    let pair = verdicts_fit
        .filter(|(c, _)| c.effect != EffectKind::ParameterMismatch.name())
        .and_then(|(first, spec)| {
            let runners_up: Vec<EffectKind> = scored
                .iter()
                .filter(|(c, _)| c.effect != first.effect && c.reduction > 0.0)
                .filter_map(|(c, _)| kinds.iter().copied().find(|k| k.name() == c.effect))
                .collect();
            let context = seed::PairContext {
                nominal,
                train,
                sizes: &sizes,
                hold_rms: &hold_rms,
                before,
            };
            seed::second_effect(&context, first, spec, &runners_up)
        });
    let chosen = verdicts_fit
        .or(scored.first())
        .map_or(&nominal.spec, |(_, spec)| spec);
    let augmented = run_hold(chosen).unwrap_or_else(|| nominal_hold.clone());
    let location = location_before.localise(&augmented);
    let candidates = scored.into_iter().map(|(c, _)| c).collect();
    let about = [parts.description.clone(), nominal.describe()];
    let reading = Reading {
        initial: lead.simulator_initial(),
        intersample: Some(Intersample::Zoh),
        intersample_basis: "the simulator holds its input over each period".into(),
    };
    let d = references.diagnosis(
        about,
        reading,
        location,
        residual_tests,
        (candidates, Vec::new()),
        (verdict, pair),
    );
    let runs = Traces {
        holdout: hold.clone(),
        nominal: nominal_hold,
        augmented,
    };
    Ok((d, runs))
}

/// `run` of every item, one worker per core with the items dealt out in turn, `done(k)` called
/// with the count so far after each; the results in item order, the items it cannot run left
/// out.
pub(crate) fn dealt_out<T: Sync, R: Send>(
    items: &[T],
    run: impl Fn(&T) -> Option<R> + Sync,
    done: &(dyn Fn(usize) + Sync),
) -> Vec<R> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (run, count) = (&run, &std::sync::atomic::AtomicUsize::new(0));
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    let mut out = Vec::new();
                    for (i, item) in items.iter().enumerate().skip(w).step_by(workers) {
                        if let Some(r) = run(item) {
                            out.push((i, r));
                        }
                        done(count.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// `effects` fitted on `train` around `ctx` (they are independent: see [`dealt_out`]).
fn fit_in_parallel(
    effects: &[effects::Effect],
    ctx: &Context,
    train: &data::Record,
) -> Vec<effects::EffectFit> {
    dealt_out(effects, |&e| fit_effect(e, ctx, train), &|_| {})
}

/// The second effect of a pair: each of `runners_up` fitted on top of the verdict's model
/// `first_model` (its structure kept, its coefficients a start), judged on held-out data; the
/// best one that closes [`PAIR_GAIN`] of the verdict's remaining gap, if any. An effect that
/// would take the place the first one already holds (two input maps, two output-history
/// features) is no pair.
fn second_effect(
    first: &Candidate,
    first_model: &Model,
    runners_up: &[effects::Effect],
    ctx: &Context,
    train: &data::Record,
    hold_rms: &dyn Fn(&Model) -> f64,
    before: f64,
) -> Option<Pair> {
    let on_top = Context {
        base: first_model.structure.clone(),
        kept: Vec::new(),
        ..ctx.clone()
    };
    let on_top = if first.nominal_kept {
        on_top.keeping(first_model)
    } else {
        on_top.starting_from(first_model)
    };
    let seconds: Vec<effects::Effect> = runners_up
        .iter()
        .copied()
        .filter(|&e| {
            let nested = EXTENSIONS.iter().any(|&(x, y)| {
                (x, y) == (e.name(), first.effect.as_str())
                    || (y, x) == (e.name(), first.effect.as_str())
            });
            !nested && effects::composes(e, &on_top)
        })
        .collect();
    fit_in_parallel(&seconds, &on_top, train)
        .into_iter()
        .map(|f| (hold_rms(&f.fitted.model), f))
        .filter(|(after, _)| *after < (1.0 - PAIR_GAIN) * first.holdout_rms_after)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(after, f)| Pair {
            effects: [first.effect.clone(), f.effect.name().into()],
            variant: f.variant,
            params: f.params,
            holdout_rms_after: after,
            reduction: reduction(before, after),
            gain_over_single: 1.0 - after / first.holdout_rms_after.max(1e-300),
        })
}

/// Whether candidate `a` of an effect is preferred to its other fit `b`: the one on the nominal
/// as given when it does within [`KEPT_TOLERANCE`] as well, else the lower held-out RMS.
fn preferred(a: &Candidate, b: &Candidate) -> bool {
    let within = |x: &Candidate, y: &Candidate| {
        x.nominal_kept
            && !y.nominal_kept
            && x.holdout_rms_after <= (1.0 + KEPT_TOLERANCE) * y.holdout_rms_after
    };
    within(a, b) || (!within(b, a) && a.holdout_rms_after < b.holdout_rms_after)
}

/// Best first by held-out RMS; a simpler candidate within [`PARSIMONY_TOLERANCE`] of a more
/// complex one ahead of it moves up (nested effects: Coulomb in Stribeck, hysteresis in its
/// rate-dependent form).
fn rank<M>(scored: &mut [(Candidate, M)]) {
    scored.sort_by(|a, b| a.0.holdout_rms_after.total_cmp(&b.0.holdout_rms_after));
    let Some(best) = scored.first().map(|c| c.0.holdout_rms_after) else {
        return;
    };
    let near = scored
        .iter()
        .take_while(|c| c.0.holdout_rms_after <= best * (1.0 + PARSIMONY_TOLERANCE))
        .count();
    scored[..near].sort_by_key(|c| c.0.n_params);
    for (extension, base) in EXTENSIONS {
        let at = |name: &str| scored.iter().position(|c| c.0.effect == name);
        if let (Some(e), Some(b)) = (at(extension), at(base)) {
            let (re, rb) = (scored[e].0.holdout_rms_after, scored[b].0.holdout_rms_after);
            if e < b && re > (1.0 - EXTENSION_GAIN) * rb {
                scored[e..=b].rotate_right(1);
            }
        }
    }
}

/// A verdict whose confidence is `raw_confidence` calibrated on the validation suite.
fn verdict(effect: &str, raw_confidence: f64, reduction: f64, reason: String) -> Verdict {
    Verdict {
        effect: effect.into(),
        confidence: calibration::SUITE.confidence(effect, raw_confidence),
        raw_confidence,
        reduction,
        reason,
        equivalent: Vec::new(),
    }
}

/// Standard errors by which a candidate's held-out squared error must be below another's to
/// count as better ([`improvement_z`]): the larger of the several comparisons a verdict makes
/// stays rare on equal models.
const Z_SIGNIFICANT: f64 = 3.0;
/// Standard errors below which two candidates are equivalent on the record.
const Z_EQUIVALENT: f64 = 1.0;

/// How much better `better` does than a model with held-out error `worse` (RMS `worse_rms`),
/// in standard errors ([`improvement_z`]); without the errors, ±∞ by the RMS alone.
fn z_over(better: &Candidate, worse: &[f64], worse_rms: f64) -> f64 {
    if better.holdout_error.is_empty() || worse.is_empty() {
        return if better.holdout_rms_after < worse_rms {
            f64::INFINITY
        } else {
            f64::NEG_INFINITY
        };
    }
    improvement_z(worse, &better.holdout_error)
}

/// The separation `z` (standard errors) as a share of certainty, 0 at z ≤ 0 and near 1 past
/// about 6.
fn separation(z: f64) -> f64 {
    if z.is_nan() || z <= 0.0 {
        0.0
    } else if z.is_infinite() {
        1.0
    } else {
        z * z / (z * z + 4.0)
    }
}

/// What experiment tells `a` from `b` when a record cannot.
fn telling_apart(a: &str, b: &str) -> &'static str {
    let pair = |x: &str, y: &str| (a == x && b == y) || (a == y && b == x);
    let friction = |x: &str| x == "coulomb_friction" || x == "stribeck_friction";
    let play = |x: &str| x == "hysteresis" || x == "backlash" || x == "rate_dependent_hysteresis";
    if (friction(a) && play(b)) || (friction(b) && play(a)) {
        "a velocity reversal held at rest, and the same loop at several rates: friction acts on the output's velocity, a play on the input's path"
    } else if pair("delay", "actuator_lag") {
        "a step: a delay shifts it, a lag rounds it"
    } else if pair("creep", "drift") || pair("creep", "actuator_lag") {
        "a long hold after a step: creep settles logarithmically with the drive, drift goes on without it"
    } else if pair("saturation", "cubic_stiffness") {
        "steps of several sizes: saturation caps the drive, a stiffening spring bends the static curve"
    } else {
        "an input that excites where the two differ: steps of several sizes, a rate sweep, a reversal at rest"
    }
}

/// The verdict from the ranked candidates and the two reference points; fills confidences.
fn decide<M>(scored: &mut [(Candidate, M)], r: &References) -> Verdict {
    let (before, recal_rms, flex_rms) = (r.gap.rms, r.recal_rms, r.flex_rms);
    let (user_nominal, white) = (r.user_nominal, r.white);
    let flex_red = reduction(before, flex_rms).max(0.0);
    // The nominal as given with one effect, as good as every candidate and the recalibration
    // (or matching the reading to its rounding): the simpler explanation.
    let refit_best = scored
        .iter()
        .map(|c| c.0.holdout_rms_after)
        .fold(recal_rms, f64::min);
    let as_good = ((1.0 + KEPT_TOLERANCE) * refit_best).max(r.reading_floor);
    // Simpler also means fewer parameters than the recalibration has.
    let recal_params = scored
        .iter()
        .find(|c| c.0.effect == "parameter_mismatch")
        .map_or(usize::MAX, |c| c.0.n_params);
    let kept_first = user_nominal
        && scored
            .iter()
            .position(|c| {
                c.0.nominal_kept
                    && c.0.n_params < recal_params
                    && c.0.holdout_rms_after <= as_good
                    && c.0.reduction >= NOISE_FLOOR_REDUCTION
                    && c.0.reduction >= EXPLAINED_SHARE * flex_red
            })
            .map(|at| scored[..=at].rotate_right(1))
            .is_some();
    let best_red = scored.first().map_or(0.0, |c| c.0.reduction.max(0.0));
    let second_red = scored.get(1).map_or(0.0, |c| c.0.reduction.max(0.0));
    let top_any = best_red.max(flex_red);
    let nominal_z = scored
        .first()
        .map_or(0.0, |c| z_over(&c.0, &r.nominal_error, before));
    // Separation from the runner-up (the first candidate that is not the winner's extension or
    // its base), in the held-out errors' own uncertainty, and share of the flexible bound both
    // feed the confidence.
    let nested = |a: &str, b: &str| {
        EXTENSIONS
            .iter()
            .any(|&(x, y)| (x, y) == (a, b) || (y, x) == (a, b))
    };
    let runner_up_z = scored.first().map_or(0.0, |(best, _)| {
        scored
            .iter()
            .skip(1)
            .find(|(c, _)| !nested(&c.effect, &best.effect))
            .map_or(f64::INFINITY, |(c, _)| {
                z_over(best, &c.holdout_error, c.holdout_rms_after)
            })
    });
    let margin = separation(runner_up_z);
    let equivalent: Vec<Equivalent> = scored.first().map_or_else(Vec::new, |(best, _)| {
        scored
            .iter()
            .skip(1)
            .filter(|(c, _)| {
                c.effect != "parameter_mismatch"
                    && !nested(&c.effect, &best.effect)
                    && c.reduction >= NOISE_FLOOR_REDUCTION
                    && z_over(best, &c.holdout_error, c.holdout_rms_after) < Z_EQUIVALENT
            })
            .map(|(c, _)| Equivalent {
                effect: c.effect.clone(),
                reduction: c.reduction,
                experiment: telling_apart(&best.effect, &c.effect).into(),
            })
            .collect()
    });
    let share = if flex_red > best_red {
        best_red / flex_red
    } else {
        1.0
    };
    for (i, (c, _)) in scored.iter_mut().enumerate() {
        let r = c.reduction.max(0.0);
        c.confidence = if i == 0 {
            (share * (0.5 + 0.5 * margin)).clamp(0.0, 1.0)
        } else {
            (share * 0.5 * r / best_red.max(1e-12)).clamp(0.0, 1.0) * (1.0 - margin)
        };
    }
    if top_any < NOISE_FLOOR_REDUCTION || nominal_z < Z_SIGNIFICANT {
        let (effect, why) = if white {
            (
                "none",
                "the nominal is at the noise floor (a white residual, or within the reading's resolution)",
            )
        } else {
            (
                "unknown",
                "yet the residual is not white: a gap remains that no candidate explains",
            )
        };
        return verdict(
            effect,
            (1.0 - top_any / NOISE_FLOOR_REDUCTION).clamp(0.0, 1.0),
            0.0,
            format!(
                "no model shrinks the held-out gap by {:.0} % or more beyond its sampling uncertainty (best {:.1} %, {:.1} standard errors): {why}",
                NOISE_FLOOR_REDUCTION * 100.0,
                top_any * 100.0,
                nominal_z
            ),
        );
    }
    let Some((best, _)) = scored.first() else {
        return verdict("unknown", 0.0, 0.0, "no candidate could be fitted".into());
    };
    if kept_first {
        let how_close = if best.holdout_rms_after <= (1.0 + KEPT_TOLERANCE) * refit_best {
            format!("within {:.0} % of every refit", KEPT_TOLERANCE * 100.0)
        } else {
            "to within the reading's rounding error, beyond which no refit is evidence".into()
        };
        return with_equivalents(
            verdict(
                &best.effect,
                best.confidence,
                best.reduction,
                format!(
                    "{} on the nominal as given closes {:.1} % of the held-out gap, {how_close} (recalibrated {:.1} %, flexible bound {:.1} %)",
                    best.effect,
                    best_red * 100.0,
                    reduction(before, recal_rms) * 100.0,
                    flex_red * 100.0
                ),
            ),
            equivalent,
        );
    }
    if user_nominal && best.effect != "parameter_mismatch" {
        let recal_red = reduction(before, recal_rms);
        let recal_error = scored
            .iter()
            .find(|c| c.0.effect == "parameter_mismatch")
            .map_or(&[][..], |c| &c.0.holdout_error[..]);
        if recal_red >= NOISE_FLOOR_REDUCTION
            && z_over(best, recal_error, recal_rms) < Z_SIGNIFICANT
        {
            return verdict(
                "parameter_mismatch",
                (recal_red / best_red.max(1e-12)).clamp(0.0, 1.0),
                recal_red,
                format!(
                    "recalibrating the nominal closes {:.1} % of the gap and {} does not do better beyond the held-out error's sampling uncertainty ({:.1} standard errors, {} needed)",
                    recal_red * 100.0,
                    best.effect,
                    z_over(best, recal_error, recal_rms),
                    Z_SIGNIFICANT
                ),
            );
        }
    }
    if best_red < EXPLAINED_SHARE * flex_red {
        return verdict(
            "unknown",
            (1.0 - best_red / flex_red).clamp(0.0, 1.0),
            0.0,
            format!(
                "a flexible model closes {:.1} % of the gap, the best named effect ({}) only {:.1} %",
                flex_red * 100.0,
                best.effect,
                best_red * 100.0
            ),
        );
    }
    with_equivalents(
        verdict(
            &best.effect,
            best.confidence,
            best.reduction,
            format!(
                "{} closes {:.1} % of the held-out gap (runner-up {:.1} %, {:.1} standard errors behind; flexible bound {:.1} %)",
                best.effect,
                best_red * 100.0,
                second_red * 100.0,
                runner_up_z,
                flex_red * 100.0
            ),
        ),
        equivalent,
    )
}

/// `v` with the effects `equivalent` to its own on the record, named in its reason with the
/// experiment that would tell them apart.
fn with_equivalents(mut v: Verdict, equivalent: Vec<Equivalent>) -> Verdict {
    for e in &equivalent {
        v.reason.push_str(&format!(
            "; {} does as well on this record ({:.1} %): {}",
            e.effect,
            e.reduction * 100.0,
            e.experiment
        ));
    }
    // The record cannot tell them apart: the confidence is shared among them.
    v.confidence /= (1 + equivalent.len()) as f64;
    v.equivalent = equivalent;
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A candidate `effect` whose held-out RMS falls from `before` to `after`.
    fn candidate(effect: &str, before: f64, after: f64, kept: bool, n_params: usize) -> Candidate {
        Candidate {
            effect: effect.into(),
            variant: String::new(),
            params: BTreeMap::new(),
            holdout_rms_after: after,
            reduction: reduction(before, after),
            delta_bic: -1.0,
            n_params,
            nominal_kept: kept,
            confidence: 0.0,
            evidence: Vec::new(),
            holdout_error: Vec::new(),
        }
    }

    /// The verdict on candidates `(effect, held-out RMS after, nominal kept)` against a nominal
    /// 1.0 off, a recalibration `recal` off and a reading of `step`.
    fn verdict_of(candidates: &[(&str, f64, bool)], recal: f64, step: f64) -> Verdict {
        let before = 1.0;
        let hold = Record::new(
            "hold",
            0.01,
            vec![0.0; 100],
            (0..100).map(f64::from).collect(),
        );
        let mut scored: Vec<(Candidate, ())> = candidates
            .iter()
            .map(|&(e, after, kept)| {
                (
                    candidate(e, before, after, kept, if kept { 2 } else { 12 }),
                    (),
                )
            })
            .chain([(
                candidate("parameter_mismatch", before, recal, false, 10),
                (),
            )])
            .collect();
        let refs = References::new(&hold, before, [recal, 0.5], (true, false), step);
        judge(&mut scored, &refs)
    }

    /// The nominal as given with one effect that matches the reading to its rounding error is
    /// the verdict, although a refit rounded to the reading goes further below that floor; with
    /// a reading too fine for that, the refit below it wins.
    #[test]
    fn the_nominal_as_given_at_the_reading_floor_is_as_good_as_any_refit() {
        let step = 0.1; // rounding error 0.029, floor 0.043
        let candidates = [
            ("actuator_lag", 0.042, true),
            ("quantization", 0.030, false),
        ];
        let v = verdict_of(&candidates, 0.035, step);
        assert_eq!(v.effect, "actuator_lag", "{}", v.reason);
        let fine = verdict_of(&candidates, 0.035, 0.01);
        assert_ne!(fine.effect, "actuator_lag", "{}", fine.reason);
    }
}
