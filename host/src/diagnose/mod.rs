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

use data::{split, DataError, Record};
use effects::{fit_effect, fit_flexible, fit_recalibrated, Context, ALL_EFFECTS};
use localise::{Localisation, ResidualTests};
use model::{rms_diff, Fitted, Model, Scales};
use nominal::{fit_linear, tf_model, DiscreteTf, NominalError};
use serde::Serialize;
use std::collections::BTreeMap;

/// The nominal model the diagnosis starts from.
#[derive(Debug, Clone)]
pub enum NominalSpec {
    /// A discrete transfer function (from a TOML model, already discretised).
    TransferFunction(DiscreteTf),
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
/// Remaining gap a named effect must leave below the recalibrated one to beat recalibration.
const BEYOND_RECALIBRATION: f64 = 0.8;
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

/// Diagnose `real` (with an optional separate `holdout`) against `nominal`.
pub fn diagnose(
    real: Record,
    holdout: Option<Record>,
    nominal: &NominalSpec,
) -> Result<(Diagnosis, Traces), DiagnoseError> {
    diagnose_with_progress(real, holdout, nominal, &|_| {})
}

/// [`diagnose`], telling `stage` what it is doing as each stage of the work starts.
pub fn diagnose_with_progress(
    real: Record,
    holdout: Option<Record>,
    nominal: &NominalSpec,
    stage: &dyn Fn(&str),
) -> Result<(Diagnosis, Traces), DiagnoseError> {
    let parts = split(real, holdout)?;
    let (train, hold) = (&parts.train, &parts.holdout);
    let lead = HeldOutRun::of(&parts);
    let simulate_hold = |m: &Model| lead.run(|r| m.simulate(r));
    let hold_rms = |m: &Model| lead.rms(|r| m.simulate(r));
    let scales = Scales::of(train);
    let (nominal_model, nominal_text, user_nominal) = match nominal {
        NominalSpec::TransferFunction(tf) => (
            {
                let pole = tf.largest_pole_magnitude().unwrap_or(f64::INFINITY);
                if pole > 1.0 + 1e-9 {
                    return Err(DiagnoseError::UnstableNominal {
                        pole_magnitude: pole,
                        dt_s: train.dt_s,
                    });
                }
                tf_model(tf, &scales)
            },
            format!(
                "transfer function, discrete num {:?} den {:?}",
                tf.num, tf.den
            ),
            true,
        ),
        NominalSpec::Identified { model, description } => {
            let mut m = (**model).clone();
            m.scales = scales;
            (m, description.clone(), true)
        }
        NominalSpec::SeedPlant(seed) => return diagnose_seed_plant(&parts, seed),
        NominalSpec::Linear => {
            let (m, order) = fit_linear(train, &scales)?;
            (
                m,
                format!("linear, order {order} (fitted, chosen on validation error)"),
                false,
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
    let flexible = fit_flexible(&ctx, train);
    let held_rms = |m: Option<&Model>| m.map_or(f64::INFINITY, hold_rms);
    let recal_rms = held_rms(recalibrated.as_ref().map(|f| &f.model));
    let flex_rms = held_rms(flexible.as_ref().map(|f| &f.model));

    let location_before = localise::Localiser::new(hold, &nominal_hold, &ctx);
    // A fit's held-out RMS, its reduction of the gap and its ΔBIC against the nominal.
    let judged = |fitted: &Fitted, n_params: usize| {
        let after = hold_rms(&fitted.model);
        let delta_bic = bic(fitted.train_rms, train.len(), n_params) - nominal_bic;
        (after, reduction(before, after), delta_bic)
    };
    let mut scored: Vec<(Candidate, Scored)> = Vec::new();
    for f in fits {
        let (holdout_rms_after, gap_reduction, delta_bic) = judged(&f.fitted, f.n_params);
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
    );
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
        (c.holdout_rms_after, c.reduction, c.delta_bic) = judged(&fit.fitted, c.n_params);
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
    let d = references.diagnosis(about, location, residual_tests, candidates, (verdict, pair));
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

/// How a model's free run on the held-out part is made: a time split's held-out runs start at
/// the record's beginning (joined once, scored after), a separate held-out record from rest.
struct HeldOutRun<'a> {
    hold: &'a Record,
    joined: Option<(Record, usize)>,
}

impl<'a> HeldOutRun<'a> {
    fn of(parts: &'a data::Split) -> Self {
        let hold = &parts.holdout;
        Self {
            hold,
            joined: parts.lead.as_ref().map(|l| (l.followed_by(hold), l.len())),
        }
    }

    /// The held-out samples of `simulate`'s free run.
    fn run(&self, simulate: impl Fn(&Record) -> Option<Vec<f64>>) -> Option<Vec<f64>> {
        match &self.joined {
            Some((record, from)) => simulate(record).map(|mut y| y.split_off(*from)),
            None => simulate(self.hold),
        }
    }

    /// The held-out RMS error of `simulate`'s free run (∞ when it cannot run).
    fn rms(&self, simulate: impl Fn(&Record) -> Option<Vec<f64>>) -> f64 {
        self.run(simulate)
            .map_or(f64::INFINITY, |sim| rms_diff(&sim, &self.hold.y))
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
        }
    }

    /// The diagnosis `about` a split and a nominal (both in words), the gap's `location` and
    /// residual `tests`, the ranked `candidates` and the `answer` (verdict and pair).
    fn diagnosis(
        &self,
        about: [String; 2],
        location: Localisation,
        tests: ResidualTests,
        candidates: Vec<Candidate>,
        answer: (Verdict, Option<Pair>),
    ) -> Diagnosis {
        let [split, nominal] = about;
        Diagnosis {
            schema: SCHEMA.into(),
            split,
            nominal,
            gap: self.gap.clone(),
            location,
            residual_tests: tests,
            candidates,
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
    let lead = HeldOutRun::of(parts);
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
    let judged = |f: &seed::SeedFit, after: f64| {
        let evidence = ALL_EFFECTS
            .iter()
            .find(|e| e.name() == f.kind.name())
            .map(|&e| location_before.evidence(e))
            .unwrap_or_default();
        let c = seed::candidate(f, after, before, nominal_bic, train.len(), evidence);
        (c, f.spec.clone())
    };
    let mut scored: Vec<(Candidate, PlantSpec)> =
        fits.iter().map(|f| judged(f, hold_rms(&f.spec))).collect();
    let recal_rms = recalibrated
        .as_ref()
        .map_or(f64::INFINITY, |r| hold_rms(&r.spec));
    scored.extend(recalibrated.iter().map(|r| judged(r, recal_rms)));
    let residual_tests = location_before.tests();
    // The reading's floor is the plant's own sensor's count.
    let white = is_white(&residual_tests, within_reading(before, sensor_lsb));
    let references = References::new(
        hold,
        before,
        [recal_rms, flex_rms],
        (true, white),
        sensor_lsb,
    );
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
    let d = references.diagnosis(about, location, residual_tests, candidates, (verdict, pair));
    let runs = Traces {
        holdout: hold.clone(),
        nominal: nominal_hold,
        augmented,
    };
    Ok((d, runs))
}

/// `fit` of every item, one worker per core with the items dealt out in turn (the results come
/// back worker by worker); the items it cannot fit are left out.
pub(crate) fn fit_dealt_out<T: Sync, R: Send>(
    items: &[T],
    fit: impl Fn(&T) -> Option<R> + Sync,
) -> Vec<R> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let fit = &fit;
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                scope.spawn(move || {
                    items
                        .iter()
                        .skip(w)
                        .step_by(workers)
                        .filter_map(fit)
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    })
}

/// `effects` fitted on `train` around `ctx` (they are independent: see [`fit_dealt_out`]).
fn fit_in_parallel(
    effects: &[effects::Effect],
    ctx: &Context,
    train: &data::Record,
) -> Vec<effects::EffectFit> {
    fit_dealt_out(effects, |&e| fit_effect(e, ctx, train))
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
    // Separation from the runner-up and share of the flexible bound both feed the confidence.
    let margin = ((best_red - second_red) / best_red.max(1e-12)).clamp(0.0, 1.0);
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
    if top_any < NOISE_FLOOR_REDUCTION {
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
                "no model shrinks the held-out gap by {:.0} % or more (best {:.1} %): {why}",
                NOISE_FLOOR_REDUCTION * 100.0,
                top_any * 100.0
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
        return verdict(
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
        );
    }
    if user_nominal && best.effect != "parameter_mismatch" {
        let recal_red = reduction(before, recal_rms);
        if recal_red >= NOISE_FLOOR_REDUCTION
            && best.holdout_rms_after > BEYOND_RECALIBRATION * recal_rms
        {
            return verdict(
                "parameter_mismatch",
                (recal_red / best_red.max(1e-12)).clamp(0.0, 1.0),
                recal_red,
                format!(
                    "recalibrating the nominal closes {:.1} % of the gap and {} adds too little beyond it",
                    recal_red * 100.0,
                    best.effect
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
    verdict(
        &best.effect,
        best.confidence,
        best.reduction,
        format!(
            "{} closes {:.1} % of the held-out gap (runner-up {:.1} %, flexible bound {:.1} %)",
            best.effect,
            best_red * 100.0,
            second_red * 100.0,
            flex_red * 100.0
        ),
    )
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
