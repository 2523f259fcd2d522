//! A seed plant's TOML as the nominal (`kind = "piezo_stage"`, `"ship"`, … with its parameters):
//! the simulator's own plant is run on the record's input, and each candidate effect is the
//! simulator's effect switched on in it (the effect library of `plantlab hil`, placed where it
//! makes physical sense on that plant), its parameters fitted on the training part with the
//! plant's own parameters kept as given. `parameter_mismatch` is the recalibration: the plant's
//! mass, stiffness and damping factors fitted with no effect. Judged on held-out data in free run,
//! like the linear family's diagnosis.

use super::data::Record;
use super::effects::{nelder_mead, Context};
use super::model::{gauss_newton_covariance, rms_diff, Scales};
use super::nominal::{fit_linear, Intersample, NominalError};
use super::{bic, reduction, Candidate, Pair, PAIR_GAIN};
use plantlab_hil::effects::{EffectKind, EffectSet};
use plantlab_hil::plant::{Plant, PlantSpec};
use std::collections::BTreeMap;

/// A seed plant as the nominal, and which of its channels the record holds.
#[derive(Debug, Clone)]
pub struct SeedNominal {
    /// The plant with its parameters (and any effects the file already switches on).
    pub spec: PlantSpec,
    /// The plant input the record's `u` drives (the others are held at 0).
    pub input: usize,
    /// The plant output the record's `y` is.
    pub output: usize,
}

/// How far beyond the record's own output span a free run may go before it counts as diverged.
const DIVERGED_SPANS: f64 = 1e3;
/// Simplex evaluations a fitted dimension.
const EVALS_PER_DIMENSION: usize = 30;
/// Points of the coarse scan of each of an effect's parameters that seeds the simplex.
const SCAN_POINTS: usize = 7;
/// Longest delay searched, in samples.
const MAX_DELAY_SAMPLES: usize = 40;
/// How much coarser than the plant's sensor count a reading's lattice must be to be a
/// quantizing stage of the machine's.
const COARSER_READING: f64 = 1.5;
/// Decades of creep time constant from the shortest (the simulator's creep law).
const CREEP_DECADES: i32 = 4;

impl SeedNominal {
    /// The seed plant `spec` diagnosed on `channel` (output `channel`, driven on input
    /// `channel`, or on its only input).
    pub fn new(spec: PlantSpec, channel: Option<usize>, path: &str) -> Result<Self, NominalError> {
        let plant = spec
            .build()
            .map_err(|e| NominalError::Plant(format!("{path}: {e}")))?;
        let output = channel.unwrap_or(0);
        let (inputs, outputs) = (plant.inputs(), plant.outputs());
        if output >= outputs {
            return Err(NominalError::Plant(format!(
                "{path}: --channel {output}, but the {} has outputs 0..{outputs}",
                spec.name()
            )));
        }
        let input = if inputs == 1 {
            0
        } else {
            output.min(inputs - 1)
        };
        Ok(Self {
            spec,
            input,
            output,
        })
    }

    /// One count of the plant's sensor on the output diagnosed (0 when it cannot be built).
    pub fn sensor_lsb(&self) -> f64 {
        self.spec.build().map_or(0.0, |p| p.sensor(self.output).lsb)
    }

    /// The nominal in words, for the report.
    pub fn describe(&self) -> String {
        let effects = self.spec.effects().describe();
        format!(
            "seed plant `{}` as given (its TOML; effects in it: {effects}), input {} → output {}",
            self.spec.name(),
            self.input,
            self.output
        )
    }

    /// The free run of `spec` on `rec` from rest: the output before each input is applied
    /// (the lockstep's order); `None` when it cannot be built or diverges past `limit`.
    pub fn free_run(&self, spec: &PlantSpec, rec: &Record, limit: f64) -> Option<Vec<f64>> {
        let mut plant = spec.build().ok()?;
        let within = |v: f64| (v.is_finite() && v.abs() <= limit).then_some(v);
        outputs_along(plant.as_mut(), [self.input, self.output], rec, within)
    }
}

/// Output `channels[1]` of `plant` before each sample of `rec.u` is applied on input
/// `channels[0]` (held `rec.dt_s`, the other inputs at 0; NaN for an output it lacks), each
/// passed through `read`; `None` at the first it refuses, or for an input it lacks.
fn outputs_along(
    plant: &mut (dyn Plant + Send),
    channels: [usize; 2],
    rec: &Record,
    mut read: impl FnMut(f64) -> Option<f64>,
) -> Option<Vec<f64>> {
    let [input, output] = channels;
    let mut drive = vec![0.0; plant.inputs()];
    let mut out = vec![0.0; plant.outputs()];
    let mut y = Vec::with_capacity(rec.len());
    for &u in &rec.u {
        plant.outputs_si(&mut out);
        y.push(read(out.get(output).copied().unwrap_or(f64::NAN))?);
        *drive.get_mut(input)? = u;
        plant.advance(&drive, rec.dt_s);
    }
    Some(y)
}

/// What the simulated machine `spec` records on `output` when driven on input 0 by `u` (held
/// `dt_s` each, its other inputs at 0): the readings of its sensor, noise from stream
/// `noise_seed`, each taken before the sample's drive is applied (the lockstep's order).
pub fn simulated_record(
    spec: &PlantSpec,
    output: usize,
    u: &[f64],
    dt_s: f64,
    noise_seed: u64,
) -> Result<Record, plantlab_hil::plant::BuildError> {
    let mut plant = spec.build()?;
    let sensor = plant.sensor(output);
    let mut noisy = plantlab_hil::sensor::NoisySensor::new(sensor, noise_seed);
    let mut rec = Record::new(spec.name(), dt_s, u.to_vec(), Vec::new());
    let read = |v: f64| Some(f64::from(noisy.sample(v)) * sensor.lsb);
    rec.y = outputs_along(plant.as_mut(), [0, output], &rec, read).unwrap_or_default();
    Ok(rec)
}

/// One fitted axis of an effect: its TOML key and its range (searched on a log scale when
/// `log`), with the start of the search.
#[derive(Debug, Clone, Copy)]
struct Axis {
    key: &'static str,
    lo: f64,
    hi: f64,
    log: bool,
    start: f64,
}

impl Axis {
    fn lin(key: &'static str, lo: f64, hi: f64, start: f64) -> Self {
        Self {
            key,
            lo,
            hi,
            log: false,
            start,
        }
    }

    fn log(key: &'static str, lo: f64, hi: f64, start: f64) -> Self {
        Self {
            key,
            lo,
            hi,
            log: true,
            start,
        }
    }

    /// The value at `x` ∈ [0, 1].
    fn value(&self, x: f64) -> f64 {
        if self.log {
            self.lo * (self.hi / self.lo).powf(x)
        } else {
            self.lo + x * (self.hi - self.lo)
        }
    }

    /// Where `v` lies in [0, 1].
    fn unit(&self, v: f64) -> f64 {
        let x = if self.log {
            (v / self.lo).ln() / (self.hi / self.lo).ln()
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        x.clamp(0.0, 1.0)
    }
}

/// What the training record says about sizes: input range, output span, period, duration.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sizes {
    /// Lowest and highest input (its unit).
    u: (f64, f64),
    /// Output span, max − min (its unit).
    y_span: f64,
    /// RMS output rate (its unit per s).
    y_rate: f64,
    /// Sample period, s.
    dt_s: f64,
    /// Record length, s.
    duration_s: f64,
    /// The step of a quantizing stage found in the readings (coarser than the sensor's), if any.
    quantum: Option<f64>,
}

impl Sizes {
    /// The sizes of `rec`.
    pub(super) fn of(rec: &Record) -> Self {
        let range = |x: &[f64]| {
            x.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                })
        };
        let u = range(&rec.u);
        let (y0, y1) = range(&rec.y);
        let n = rec.len().max(2);
        let y_rate =
            (rec.y.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
                / rec.dt_s;
        Self {
            u,
            y_span: (y1 - y0).max(1e-12),
            y_rate: y_rate.max(1e-12),
            dt_s: rec.dt_s,
            duration_s: n as f64 * rec.dt_s,
            quantum: None,
        }
    }

    /// These sizes with the quantizing stage `ctx` found in the readings: a stage coarser than
    /// the reading, or a reading coarser than the plant's own sensor of count `sensor_lsb`.
    pub(super) fn with_stage_of(self, ctx: &Context, sensor_lsb: f64) -> Self {
        let coarser_reading = ctx
            .y_lattice
            .filter(|&(step, _)| step > COARSER_READING * sensor_lsb);
        Self {
            quantum: ctx.y_coarse.or(coarser_reading).map(|(step, _)| step),
            ..self
        }
    }

    /// How large a free run's output may grow before it counts as diverged.
    pub(super) fn divergence_limit(&self, rec: &Record) -> f64 {
        DIVERGED_SPANS * self.y_span + rec.y.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// The input's range (never empty).
    fn u_range(&self) -> f64 {
        (self.u.1 - self.u.0).max(1e-12)
    }
}

/// The axes of `kind` sized by the record; `None` for an effect not fitted as a candidate.
fn axes(kind: EffectKind, s: &Sizes, on_input: bool) -> Option<Vec<Axis>> {
    use EffectKind as E;
    let r = s.u_range();
    let drive = s.u.0.abs().max(s.u.1.abs()).max(1e-12);
    let (dt, t) = (s.dt_s, s.duration_s);
    let width_span = if on_input { r } else { s.y_span };
    Some(match kind {
        E::Delay => vec![Axis::lin(
            "delay_s",
            dt,
            MAX_DELAY_SAMPLES as f64 * dt,
            2.0 * dt,
        )],
        E::ActuatorLag => vec![Axis::log("tau_s", dt / 2.0, t / 10.0, 5.0 * dt)],
        E::Saturation => {
            let mid = 0.5 * (s.u.0 + s.u.1);
            vec![
                Axis::lin("min", s.u.0 - 0.05 * r, mid, s.u.0 + 0.15 * r),
                Axis::lin("max", mid, s.u.1 + 0.05 * r, s.u.1 - 0.15 * r),
            ]
        }
        E::DeadZone => vec![
            Axis::log("width", 1e-4 * r, 0.5 * r, 0.02 * r),
            Axis::lin(
                "center",
                s.u.0,
                s.u.1,
                0.0f64.clamp(s.u.0, s.u.1.max(s.u.0)),
            ),
        ],
        E::Backlash => vec![Axis::log(
            "width",
            1e-5 * width_span,
            0.3 * width_span,
            5e-3 * width_span,
        )],
        E::CoulombFriction => vec![Axis::log("level", 1e-4 * drive, drive, 0.03 * drive)],
        E::StribeckFriction => vec![
            Axis::log("coulomb", 1e-4 * drive, drive, 0.03 * drive),
            Axis::log("static_level", 1e-4 * drive, 2.0 * drive, 0.045 * drive),
            Axis::log(
                "stribeck_velocity",
                1e-4 * s.y_rate,
                10.0 * s.y_rate,
                0.1 * s.y_rate,
            ),
        ],
        E::Hysteresis => vec![Axis::log("width", 1e-4 * r, r, 0.1 * r)],
        E::RateDependentHysteresis => vec![
            Axis::log("width", 1e-4 * r, r, 0.1 * r),
            Axis::log("rate_s", 1e-4, 10.0, 0.02),
        ],
        E::Creep => vec![
            Axis::lin("per_decade", 0.0, 0.2, 0.015),
            Axis::log("tau_s", 2.0 * dt, t / 10.0, (20.0 * dt).min(t / 10.0)),
        ],
        E::Resonance => vec![
            Axis::log("frequency_hz", 2.0 / t, 0.45 / dt, 0.1 / dt),
            Axis::log("damping_ratio", 1e-3, 0.7, 0.02),
        ],
        E::CubicStiffness => vec![Axis::lin("coefficient", 0.0, 5.0, 0.2)],
        // A rounding's cost is rugged in its step: searched about the stage found in the
        // readings when there is one.
        E::Quantization => vec![match s.quantum {
            Some(q) => Axis::log("lsb", 0.97 * q, 1.03 * q, q),
            None => Axis::log("lsb", 1e-5 * s.y_span, 0.2 * s.y_span, s.y_span / 1024.0),
        }],
        E::Drift => {
            let most = s.y_span / t;
            vec![Axis::lin("rate_per_s", -most, most, 0.0)]
        }
        E::ParameterMismatch => vec![
            Axis::log("mass_scale", 0.3, 3.0, 1.0),
            Axis::log("stiffness_scale", 0.3, 3.0, 1.0),
            Axis::log("damping_scale", 0.1, 10.0, 1.0),
        ],
        E::SensorNoise => return None,
    })
}

/// The `--effect` argument of `kind` at `values` (one per axis).
fn effect_arg(kind: EffectKind, axes: &[Axis], values: &[f64]) -> String {
    let pairs: Vec<String> = axes
        .iter()
        .zip(values)
        .map(|(a, &v)| {
            if kind == EffectKind::Creep && a.key == "tau_s" {
                // One element a decade from the shortest, as the simulator's creep has it.
                let taus: Vec<String> = (0..CREEP_DECADES)
                    .map(|d| format!("{:e}", v * 10f64.powi(d)))
                    .collect();
                format!("tau_s={}", taus.join(";"))
            } else {
                format!("{}={v:e}", a.key)
            }
        })
        .collect();
    format!("{}:{}", kind.name(), pairs.join(","))
}

/// `base` with `kind` at `values` switched on (or its parameters replaced).
fn with_effect(
    base: &PlantSpec,
    kind: EffectKind,
    axes: &[Axis],
    values: &[f64],
) -> Option<PlantSpec> {
    let set = EffectSet::parse_arg(&effect_arg(kind, axes, values)).ok()?;
    let mut spec = base.clone();
    spec.effects_mut().merge(set);
    spec.check_effects().ok()?;
    Some(spec)
}

/// An effect fitted on the seed plant.
#[derive(Debug, Clone)]
pub(super) struct SeedFit {
    /// The effect.
    pub kind: EffectKind,
    /// The plant with the effect switched on at its fitted parameters.
    pub spec: PlantSpec,
    /// Fitted parameters by key.
    pub params: BTreeMap<String, f64>,
    /// Training RMS.
    pub train_rms: f64,
    /// Parameters fitted.
    pub n_params: usize,
}

/// Fit `kind` on top of `base` to `train`: a scan of each axis, then a simplex over all.
pub(super) fn fit_effect(
    nominal: &SeedNominal,
    base: &PlantSpec,
    kind: EffectKind,
    train: &Record,
    sizes: &Sizes,
) -> Option<SeedFit> {
    let on_input = base.placement(kind) == Some(plantlab_hil::effects::Placement::Input);
    let axes = axes(kind, sizes, on_input)?;
    let limit = sizes.divergence_limit(train);
    let run = |values: &[f64]| {
        with_effect(base, kind, &axes, values)
            .and_then(|spec| nominal.free_run(&spec, train, limit))
    };
    let cost = |values: &[f64]| run(values).map_or(f64::INFINITY, |sim| rms_diff(&sim, &train.y));
    let to_values =
        |x: &[f64]| -> Vec<f64> { axes.iter().zip(x).map(|(a, &v)| a.value(v)).collect() };
    let (best_x, best_cost) = if kind == EffectKind::Delay {
        // Whole periods: a scan, no simplex (the cost is flat between them).
        (1..=MAX_DELAY_SAMPLES)
            .map(|k| {
                let x = vec![axes[0].unit(k as f64 * sizes.dt_s)];
                let c = cost(&to_values(&x));
                (x, c)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))?
    } else {
        // A scan of each axis in turn from the start (the others held), then the simplex,
        // restarted once from where it ended with a finer step.
        let mut best: Vec<f64> = axes.iter().map(|a| a.unit(a.start)).collect();
        let mut best_cost = cost(&to_values(&best));
        for axis in 0..axes.len() {
            for i in 0..SCAN_POINTS {
                let mut x = best.clone();
                x[axis] = (i as f64 + 0.5) / SCAN_POINTS as f64;
                let c = cost(&to_values(&x));
                if c < best_cost {
                    (best, best_cost) = (x, c);
                }
            }
        }
        let mut f = |x: &[f64]| cost(&to_values(x));
        for step in [0.1, 0.02] {
            let (x, c) = nelder_mead(&mut f, &best, step, EVALS_PER_DIMENSION * axes.len());
            if c < best_cost {
                (best, best_cost) = (x, c);
            }
        }
        (best, best_cost)
    };
    if !best_cost.is_finite() {
        return None;
    }
    let values = to_values(&best_x);
    let spec = with_effect(base, kind, &axes, &values)?;
    let mut params: BTreeMap<String, f64> = axes
        .iter()
        .zip(&values)
        .map(|(a, &v)| (a.key.to_string(), v))
        .collect();
    if kind == EffectKind::Creep {
        params.insert(
            "longest_tau_s".into(),
            values[1] * 10f64.powi(CREEP_DECADES - 1),
        );
    }
    // Whole periods and a rounding step have no local slope to measure a spread by.
    if !matches!(kind, EffectKind::Delay | EffectKind::Quantization) {
        for (a, std) in axes
            .iter()
            .zip(standard_deviations(&run, &values, &axes, train).unwrap_or_default())
        {
            if std.is_finite() {
                params.insert(format!("{}_std", a.key), std);
            }
        }
    }
    Some(SeedFit {
        kind,
        spec,
        params,
        train_rms: best_cost,
        n_params: axes.len(),
    })
}

/// One standard deviation of each parameter at `values`, from the Gauss–Newton covariance
/// σ²·(JᵀJ)⁻¹ of the training residual (`run`'s free run against `train`; J by forward
/// differences of a thousandth of each axis' scale); `None` when a run fails (the fit then
/// goes without its spreads).
fn standard_deviations(
    run: &dyn Fn(&[f64]) -> Option<Vec<f64>>,
    values: &[f64],
    axes: &[Axis],
    train: &Record,
) -> Option<Vec<f64>> {
    let at = run(values)?;
    let (n, p) = (train.len(), values.len());
    let mut jacobian = nalgebra::DMatrix::<f64>::zeros(n, p);
    for (j, a) in axes.iter().enumerate() {
        let h = if a.log {
            1e-3 * values[j].abs().max(a.lo)
        } else {
            1e-3 * (a.hi - a.lo)
        };
        let mut moved = values.to_vec();
        moved[j] += h;
        let shifted = run(&moved)?;
        for (k, (s1, s0)) in shifted.iter().zip(&at).enumerate() {
            jacobian[(k, j)] = (s1 - s0) / h;
        }
    }
    let covariance = gauss_newton_covariance(&jacobian, &at, &train.y);
    Some((0..p).map(|j| covariance[(j, j)].abs().sqrt()).collect())
}

/// The effects a seed plant is augmented with: every one of the library that makes physical
/// sense on it (sensor noise is the floor, not a gap; parameter mismatch is the recalibration).
pub(super) fn candidate_effects(spec: &PlantSpec) -> Vec<EffectKind> {
    EffectKind::ALL
        .into_iter()
        .filter(|&k| !matches!(k, EffectKind::SensorNoise | EffectKind::ParameterMismatch))
        .filter(|&k| spec.placement(k).is_some())
        .collect()
}

/// The fits of `kinds` on `base`, one worker per core; unfittable ones left out.
pub(super) fn fit_all(
    nominal: &SeedNominal,
    base: &PlantSpec,
    kinds: &[EffectKind],
    train: &Record,
    sizes: &Sizes,
) -> Vec<SeedFit> {
    super::dealt_out(
        kinds,
        |&k| fit_effect(nominal, base, k, train, sizes),
        &|_| {},
    )
}

/// A context of the linear family on `train` (for the flexible bound and the localisation's
/// input range): the tool's own linear fit.
pub(super) fn linear_context(train: &Record) -> Result<Context, NominalError> {
    let scales = Scales::of(train);
    let (m, _, _) = fit_linear(train, &scales, &[Intersample::Zoh])?;
    Ok(Context::new(m.structure.clone(), train, scales).starting_from(&m))
}

/// The candidate of fit `f` judged on the held-out part.
pub(super) fn candidate(
    f: &SeedFit,
    (after, holdout_error): (f64, Vec<f64>),
    before: f64,
    nominal_bic: f64,
    train_len: usize,
    evidence: Vec<String>,
) -> Candidate {
    Candidate {
        effect: f.kind.name().into(),
        variant: String::new(),
        params: f.params.clone(),
        holdout_rms_after: after,
        reduction: reduction(before, after),
        delta_bic: bic(f.train_rms, train_len, f.n_params) - nominal_bic,
        n_params: f.n_params,
        nominal_kept: f.kind != EffectKind::ParameterMismatch,
        confidence: 0.0,
        evidence,
        holdout_error,
    }
}

/// What a pair's second effect is fitted and judged with.
pub(super) struct PairContext<'a> {
    /// The nominal.
    pub nominal: &'a SeedNominal,
    /// The training part.
    pub train: &'a Record,
    /// Its sizes.
    pub sizes: &'a Sizes,
    /// Held-out RMS of a plant's free run.
    pub hold_rms: &'a (dyn Fn(&PlantSpec) -> f64 + Sync),
    /// The nominal's held-out RMS.
    pub before: f64,
}

/// The second effect of a pair: each runner-up fitted on top of the verdict's plant
/// `first_spec`, the best that closes [`PAIR_GAIN`] of its remaining held-out gap.
pub(super) fn second_effect(
    p: &PairContext,
    first: &Candidate,
    first_spec: &PlantSpec,
    runners_up: &[EffectKind],
) -> Option<Pair> {
    let already = first_spec.effects().kinds();
    let seconds: Vec<EffectKind> = runners_up
        .iter()
        .copied()
        .filter(|k| !already.contains(k))
        .collect();
    fit_all(p.nominal, first_spec, &seconds, p.train, p.sizes)
        .into_iter()
        .map(|f| ((p.hold_rms)(&f.spec), f))
        .filter(|(after, _)| *after < (1.0 - PAIR_GAIN) * first.holdout_rms_after)
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(after, f)| Pair {
            effects: [first.effect.clone(), f.kind.name().into()],
            variant: String::new(),
            params: f.params,
            holdout_rms_after: after,
            reduction: reduction(p.before, after),
            gain_over_single: 1.0 - after / first.holdout_rms_after.max(1e-300),
        })
}
