//! The `plantlab identify` methods of seeds 3, 4 and 5 as commands: arguments, reading the data
//! files, running the fit, writing the model and the plots.

use super::hysteresis::Study;
use super::metrics::DataError;
use super::progress;
use super::search_space::{check_range, OptimiseError};
use super::{arx, frf, ship};
use crate::output::{check_file, Outputs};
use crate::plot::{render_svg, Curve, Panel, PALETTE};
use crate::table::{Table, TableError};
use crate::CheckFailed;
use anyhow::Context;
use rustfft::num_complex::Complex64;
use std::path::PathBuf;

/// Default of `--min-fit-percent`: the held-out NRMSE fit below which a linear fit fails its
/// check.
pub const DEFAULT_MIN_FIT_PERCENT: f64 = 70.0;

/// True when `e` is the user's to fix by changing the data or the command (exit code 2).
pub fn is_bad_input(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<DataError>().is_some()
            || c.downcast_ref::<TableError>().is_some()
            || c.downcast_ref::<super::search_space::BoundsError>()
                .is_some()
            || c.downcast_ref::<super::excitation::ExcitationError>()
                .is_some()
    })
}

/// A model file: the model's TOML `model`, then its `[fit]` table (how it was made and how well
/// it fits; readers of the model ignore the table).
fn model_file(model: &str, fit: &impl serde::Serialize) -> anyhow::Result<String> {
    #[derive(serde::Serialize)]
    struct FitTable<'a, T> {
        fit: &'a T,
    }
    Ok(format!("{model}\n{}", toml::to_string(&FitTable { fit })?))
}

/// Check, before the work, every output file given.
fn check_files<'a>(paths: impl IntoIterator<Item = &'a Option<PathBuf>>) -> anyhow::Result<()> {
    for path in paths.into_iter().flatten() {
        check_file(path)?;
    }
    Ok(())
}

/// Where a linear fit writes its model and plot, and the fit's check.
#[derive(Debug, clap::Args)]
pub struct LinearModelOutput {
    /// Where to write the continuous model (TOML, `kind = "transfer_function"`, with a `[fit]`
    /// table of the fit's source and held-out figures).
    #[arg(long)]
    pub out: PathBuf,
    /// Also plot measured vs model (Bode for `frf`, held-out time response for `arx`) as SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Held-out fit, %, below which the fit fails its check (exit 3, nothing written): the
    /// NRMSE fit `100·(1 − ‖y − ŷ‖/‖y − ȳ‖)` of the free run for `arx`, `100 − RE %` of the
    /// response for `frf`. An unstable model always fails.
    #[arg(long, default_value_t = DEFAULT_MIN_FIT_PERCENT)]
    pub min_fit_percent: f64,
}

impl LinearModelOutput {
    /// Check the output paths and the threshold before the work.
    fn check(&self) -> anyhow::Result<()> {
        check_file(&self.out)?;
        check_files([&self.plot])?;
        check_min_fit_percent(self.min_fit_percent)?;
        Ok(())
    }

    /// The `--out` and `--plot` part of the command line.
    fn command_part(&self) -> String {
        let mut text = format!(
            " --out {} --min-fit-percent {}",
            self.out.display(),
            self.min_fit_percent
        );
        if let Some(plot) = &self.plot {
            text.push_str(&format!(" --plot {}", plot.display()));
        }
        text
    }
}

/// The `[fit]` table of `identify frf`.
#[derive(serde::Serialize)]
struct FrfFitToml {
    command: String,
    data: String,
    units: &'static str,
    check: String,
    fitted_points: usize,
    holdout_points: usize,
    holdout_nrmse_fit_percent: f64,
    holdout_relative_error_percent: f64,
    holdout_magnitude_rms_db: f64,
    holdout_phase_rms_deg: f64,
}

/// The `[fit]` table of `identify arx`.
#[derive(serde::Serialize)]
struct ArxFitToml {
    command: String,
    data: String,
    units: &'static str,
    model: &'static str,
    check: String,
    sample_period_s: f64,
    train_samples: usize,
    holdout_samples: usize,
    holdout_nrmse_fit_percent: f64,
    holdout_relative_error_percent: f64,
    holdout_rmse_in_y_unit: f64,
    discrete_holdout_nrmse_fit_percent: f64,
    discrete_holdout_rmse_in_y_unit: f64,
    discrete_num: [f64; 3],
    discrete_den: [f64; 3],
}

/// `--min-fit-percent` must be a finite percentage of at most 100.
fn check_min_fit_percent(value: f64) -> Result<(), DataError> {
    if value.is_finite() && value <= 100.0 {
        Ok(())
    } else {
        Err(DataError::Setting {
            field: "min-fit-percent",
            reason: format!("{value}; need a finite value ≤ 100"),
        })
    }
}

/// What `[fit].check` says of a model that passed.
fn passed(min_fit_percent: f64) -> String {
    format!("passed: stable, held-out fit ≥ {min_fit_percent} %")
}

/// `plantlab identify frf`: a 2nd-order transfer function from frequency-response data.
#[derive(Debug, clap::Args)]
pub struct FrfArgs {
    /// CSV with either `f_hz,magnitude,phase_deg` (Bode points, gain and degrees) or `t,u,y`
    /// (a sine sweep or stepped sines, uniformly sampled).
    #[arg(long)]
    pub data: PathBuf,
    /// Welch segment length in samples, for stationary or periodic excitation; without it the
    /// whole record is one DFT (a sweep or stepped sines from rest, ringing down at the end).
    #[arg(long)]
    pub segment: Option<usize>,
    /// Where the model and its plot go.
    #[command(flatten)]
    pub output: LinearModelOutput,
}

/// Run `identify frf`; returns the summary to print.
pub fn run_frf(args: &FrfArgs) -> anyhow::Result<String> {
    args.output.check()?;
    let table = Table::read(&args.data)?;
    let points = if table.names.iter().any(|n| n == "f_hz") {
        frf::from_bode(
            table.column("f_hz")?,
            table.column("magnitude")?,
            table.column("phase_deg")?,
        )
    } else {
        let (_, dt) = table.uniform_time_column("t")?;
        let (u, y) = (table.column("u")?, table.column("y")?);
        frf::estimate(u, y, dt, args.segment)
    }
    .with_context(|| table.path.display().to_string())?;
    let fit = frf::fit_second_order(&points).with_context(|| table.path.display().to_string())?;
    fit.check(args.output.min_fit_percent)
        .with_context(|| table.path.display().to_string())?;
    let mut command = format!("plantlab identify frf --data {}", args.data.display());
    if let Some(n) = args.segment {
        command.push_str(&format!(" --segment {n}"));
    }
    command.push_str(&args.output.command_part());
    let record = FrfFitToml {
        command,
        data: args.data.display().to_string(),
        units: "G(s) in the output's unit per the input's, s in rad/s",
        check: passed(args.output.min_fit_percent),
        fitted_points: fit.points.0,
        holdout_points: fit.points.1,
        holdout_nrmse_fit_percent: fit.holdout_fit_pct,
        holdout_relative_error_percent: fit.holdout_re_pct,
        holdout_magnitude_rms_db: fit.holdout_mag_db_rms,
        holdout_phase_rms_deg: fit.holdout_phase_deg_rms,
    };
    let mut outputs = Outputs::new();
    outputs.add(
        &args.output.out,
        model_file(&toml::to_string(&fit.model)?, &record)?,
    );
    if let Some(svg) = &args.output.plot {
        outputs.add(
            svg,
            render_svg(
                "frequency response, measured vs model",
                &bode_panels(&points, &[("model", &fit.model)]),
            )?,
        );
    }
    outputs.commit()?;
    Ok(format!(
        "G(s) = {:.6} / (s^2 + {:.6} s + {:.6})  (wn {:.4} rad/s, zeta {:.5})\n\
         held-out points {} of {}: fit {:.2} %, magnitude {:.4} dB RMS, phase {:.4} deg RMS, RE {:.4} %\n\
         wrote {}\n",
        fit.model.num[0],
        fit.model.den[1],
        fit.model.den[2],
        fit.model.natural_frequency_rad_s().unwrap_or(f64::NAN),
        fit.model.damping_ratio().unwrap_or(f64::NAN),
        fit.points.1,
        fit.points.0 + fit.points.1,
        fit.holdout_fit_pct,
        fit.holdout_mag_db_rms,
        fit.holdout_phase_deg_rms,
        fit.holdout_re_pct,
        args.output.out.display()
    ))
}

/// Bode panels (magnitude in dB, phase in degrees, over log10 f) of the measured `points` and of
/// each named model at the same frequencies.
pub fn bode_panels(
    points: &[frf::BodePoint],
    models: &[(&str, &super::transfer_function::TransferFunction)],
) -> Vec<Panel> {
    let x = |p: &frf::BodePoint| p.f_hz.log10();
    let curves = |f: &dyn Fn(Complex64) -> f64| -> Vec<Curve> {
        let measured = Curve {
            label: "measured".into(),
            color: PALETTE[0],
            points: points.iter().map(|p| (x(p), f(p.g))).collect(),
        };
        let fitted = models.iter().enumerate().map(|(k, (label, model))| Curve {
            label: (*label).into(),
            color: PALETTE[(k + 1) % PALETTE.len()],
            points: points
                .iter()
                .map(|p| (x(p), f(model.response(2.0 * std::f64::consts::PI * p.f_hz))))
                .collect(),
        });
        std::iter::once(measured).chain(fitted).collect()
    };
    vec![
        Panel {
            title: "magnitude".into(),
            x_label: "log10 f (Hz)".into(),
            y_label: "|G| (dB)".into(),
            curves: curves(&|g| 20.0 * g.norm().log10()),
        },
        Panel {
            title: "phase".into(),
            x_label: "log10 f (Hz)".into(),
            y_label: "phase (deg)".into(),
            curves: curves(&|g| g.arg().to_degrees())
                .into_iter()
                .map(unwrap_phase)
                .collect(),
        },
    ]
}

/// A phase curve (degrees) without its ±360° jumps.
fn unwrap_phase(mut curve: Curve) -> Curve {
    let mut shift = 0.0;
    let mut last: Option<f64> = None;
    for (_, phase) in curve.points.iter_mut() {
        let raw = *phase;
        if let Some(previous) = last {
            shift -= 360.0 * ((raw - previous) / 360.0).round();
        }
        last = Some(raw);
        *phase = raw + shift;
    }
    curve
}

/// `plantlab identify arx`: the stabilised inner loop by closed-loop least-squares ARX (seed 3).
#[derive(Debug, clap::Args)]
pub struct ArxArgs {
    /// CSV with `t,u,y`: the inner loop's reference (the excitation, e.g. a chirp) and output,
    /// uniformly sampled.
    #[arg(long)]
    pub data: PathBuf,
    /// Fraction of the record, at its end, held out to judge the model.
    #[arg(long, default_value_t = 0.3)]
    pub holdout: f64,
    /// Where the model and its plot go.
    #[command(flatten)]
    pub output: LinearModelOutput,
}

/// Run `identify arx`; returns the summary to print.
pub fn run_arx(args: &ArxArgs) -> anyhow::Result<String> {
    args.output.check()?;
    let table = Table::read(&args.data)?;
    let (t, dt) = table.uniform_time_column("t")?;
    let (u, y) = (table.column("u")?, table.column("y")?);
    let fit =
        arx::identify(u, y, dt, args.holdout).with_context(|| table.path.display().to_string())?;
    fit.check(args.output.min_fit_percent)
        .with_context(|| table.path.display().to_string())?;
    let (g, m, mc) = (&fit.continuous, fit.holdout, fit.holdout_continuous);
    let record = ArxFitToml {
        command: format!(
            "plantlab identify arx --data {} --holdout {}{}",
            args.data.display(),
            args.holdout,
            args.output.command_part()
        ),
        data: args.data.display().to_string(),
        units: "G(s) in y's unit per u's, s in rad/s; RMSE in y's unit",
        model: "continuous: the exact zero-order-hold equivalent of the discrete ARX model \
                discrete_num/discrete_den (powers of z^-1, period sample_period_s)",
        check: passed(args.output.min_fit_percent),
        sample_period_s: fit.arx.dt_s,
        train_samples: fit.train_samples,
        holdout_samples: m.samples,
        holdout_nrmse_fit_percent: fit.holdout_fit_continuous_pct,
        holdout_relative_error_percent: mc.re_pct,
        holdout_rmse_in_y_unit: mc.rmse,
        discrete_holdout_nrmse_fit_percent: fit.holdout_fit_pct,
        discrete_holdout_rmse_in_y_unit: m.rmse,
        discrete_num: [0.0, fit.arx.a, fit.arx.b],
        discrete_den: [1.0, fit.arx.c, fit.arx.d],
    };
    let mut outputs = Outputs::new();
    outputs.add(&args.output.out, model_file(&toml::to_string(g)?, &record)?);
    if let Some(svg) = &args.output.plot {
        let model = g.simulate(u, fit.arx.dt_s)?;
        let held = fit.train_samples..u.len();
        let panel = comparison_panel(
            "measured vs model",
            ("t (s)", &t[held.clone()]),
            "output",
            &y[held.clone()],
            &[("model", &model[held])],
        );
        outputs.add(
            svg,
            render_svg("closed inner loop, held-out part", &[panel])?,
        );
    }
    outputs.commit()?;
    Ok(format!(
        "ARX: A {:.6e}  B {:.6e}  C {:.6}  D {:.6}  (T = {} s)\n\
         G(s) = ({:.6} s + {:.6}) / (s^2 + {:.6} s + {:.6})  (zero-order-hold equivalent)\n\
         held-out {} samples, free run: ARX fit {:.2} % RE {:.4} % RMSE {:.4e}; \
         continuous fit {:.2} % RE {:.4} % RMSE {:.4e}\n\
         wrote {}\n",
        fit.arx.a,
        fit.arx.b,
        fit.arx.c,
        fit.arx.d,
        fit.arx.dt_s,
        g.num[0],
        g.num[1],
        g.den[1],
        g.den[2],
        m.samples,
        fit.holdout_fit_pct,
        m.re_pct,
        m.rmse,
        fit.holdout_fit_continuous_pct,
        mc.re_pct,
        mc.rmse,
        args.output.out.display()
    ))
}

/// A panel of the measured output and each model's against `(label, x)`.
fn comparison_panel(
    title: &str,
    (x_label, x): (&str, &[f64]),
    y_label: &str,
    measured: &[f64],
    models: &[(&str, &[f64])],
) -> Panel {
    let series = |label: &str, k: usize, v: &[f64]| Curve {
        label: label.into(),
        color: PALETTE[k % PALETTE.len()],
        points: x.iter().copied().zip(v.iter().copied()).collect(),
    };
    let mut curves = vec![series("measured", 0, measured)];
    curves.extend(
        models
            .iter()
            .enumerate()
            .map(|(k, (label, v))| series(label, k + 1, v)),
    );
    Panel {
        title: title.into(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        curves,
    }
}

/// The GA's settings on the command line; the rest are the seeds' defaults.
#[derive(Debug, clap::Args)]
pub struct GaArgs {
    /// GA population (seed 5's 200; seed 4's is not legible).
    #[arg(long, default_value_t = 200)]
    pub ga_population: usize,
    /// GA generations (seed 5's 80; seed 4's is not legible).
    #[arg(long, default_value_t = 80)]
    pub ga_generations: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl GaArgs {
    /// Check the population and generations before the work.
    fn check(&self) -> Result<(), OptimiseError> {
        check_range("ga-population", self.ga_population, 2, 100_000)?;
        check_range("ga-generations", self.ga_generations, 1, 1_000_000)
    }

    /// The GA these settings describe.
    pub fn ga(&self) -> super::ga::Ga {
        super::ga::Ga {
            population: self.ga_population,
            generations: self.ga_generations,
            seed: self.seed,
            ..super::ga::Ga::default()
        }
    }
}

/// One line on how a GA run ended: its evaluations, best cost and stopping reason.
fn ga_summary(o: &super::search_space::Optimum) -> String {
    format!(
        "GA: {} evaluations, best cost {:.4e}, {}\n",
        o.evaluations,
        o.cost,
        if o.converged {
            "stalled (converged)"
        } else {
            "generation budget spent before it stalled"
        }
    )
}

/// `plantlab identify hysteresis`: PI vs BP vs GA-BP on a voltage → displacement record (seed 5).
#[derive(Debug, clap::Args)]
pub struct HysteresisArgs {
    /// The record (CSV, or tab/whitespace-separated with or without a header).
    #[arg(long)]
    pub data: PathBuf,
    /// Drive column: a header name or a 1-based number (counting non-empty columns).
    #[arg(long)]
    pub input: String,
    /// Displacement column: a header name or a 1-based number.
    #[arg(long)]
    pub output: String,
    /// Unit of the displacement column, for the table.
    #[arg(long, default_value = "µm")]
    pub unit: String,
    /// Keep every N-th sample (the network's step T is N samples).
    #[arg(long, default_value_t = 10)]
    pub subsample: usize,
    /// Fraction of the record, from its start, to train on; the rest is held out.
    #[arg(long, default_value_t = 0.6)]
    pub train_fraction: f64,
    /// Play operators of the PI model.
    #[arg(long, default_value_t = 10)]
    pub operators: usize,
    /// Levenberg–Marquardt epochs at most.
    #[arg(long, default_value_t = 300)]
    pub epochs: usize,
    /// GA settings (the network's random initial weights share the seed).
    #[command(flatten)]
    pub ga: GaArgs,
    /// Write the PI model as TOML (`kind = "prandtl_ishlinskii"`, with a `[fit]` table of the
    /// fit's source and held-out figures).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the scores as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plot measured vs models (free run) into this SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Held-out NRMSE fit `100·(1 − ‖y − ŷ‖/‖y − ȳ‖)`, %, of the Prandtl–Ishlinskii model's
    /// free run (the model `--out` writes) below which the fit fails its check (exit 3,
    /// nothing written).
    #[arg(long, default_value_t = DEFAULT_MIN_FIT_PERCENT)]
    pub min_fit_percent: f64,
}

/// A column by header name or 1-based number.
fn column<'t>(table: &'t Table, spec: &str) -> Result<&'t [f64], TableError> {
    match spec.parse::<usize>() {
        Ok(k) if k >= 1 => table.column_at(k - 1),
        _ => table.column(spec),
    }
}

/// The PI model as written to TOML.
#[derive(serde::Serialize)]
#[serde(tag = "kind", rename = "prandtl_ishlinskii")]
struct PiToml<'a> {
    #[serde(flatten)]
    model: &'a super::play::PrandtlIshlinskii,
}

/// The `[fit]` table of the PI model written by `identify hysteresis`.
#[derive(serde::Serialize)]
struct PiFitToml {
    command: String,
    data: String,
    input_column: String,
    output_column: String,
    output_unit: String,
    subsample: usize,
    train_samples: usize,
    holdout_samples: usize,
    holdout_nrmse_fit_percent: f64,
    holdout_relative_error_percent: f64,
    holdout_rmse_in_output_unit: f64,
    holdout_max_error_in_output_unit: f64,
}

/// Run `identify hysteresis`; returns the metrics table.
pub fn run_hysteresis(args: &HysteresisArgs) -> anyhow::Result<String> {
    check_files([&args.out, &args.json, &args.plot])?;
    check_min_fit_percent(args.min_fit_percent)?;
    check_range("subsample", args.subsample, 1, 1_000_000)?;
    check_range("operators", args.operators, 1, 200)?;
    check_range("epochs", args.epochs, 1, 100_000)?;
    args.ga.check()?;
    let table = Table::read(&args.data)?;
    let (u, y) = (column(&table, &args.input)?, column(&table, &args.output)?);
    let study = Study {
        subsample: args.subsample,
        train_fraction: args.train_fraction,
        operators: args.operators,
        lm: super::bp::Lm {
            max_epochs: args.epochs,
            ..super::bp::Lm::default()
        },
        ga: args.ga.ga(),
        seed: args.ga.seed,
        ..Study::default()
    };
    let result = study
        .run(u, y)
        .with_context(|| table.path.display().to_string())?;
    let pi = result
        .scores
        .iter()
        .position(|s| s.model == "PI")
        .context("the study has no PI score")?;
    let pi_fit_percent = {
        let (_, measured, runs) = &result.curves;
        let held = result.samples.0..measured.len();
        super::metrics::nrmse_fit_percent(&measured[held.clone()], &runs[pi][held])
    };
    if pi_fit_percent.is_nan() || pi_fit_percent < args.min_fit_percent {
        let free = result.scores[pi].holdout_free_run;
        return Err(CheckFailed {
            what: format!(
                "identify hysteresis: fit failed its check: the Prandtl–Ishlinskii model's \
                 held-out NRMSE fit is {pi_fit_percent:.2} %, below --min-fit-percent {} \
                 (held-out {} samples: RE {:.3} %, RMSE {:.4e} {unit}, max |e| {:.4e} {unit})",
                args.min_fit_percent,
                result.samples.1,
                free.re_pct,
                free.rmse,
                free.mae,
                unit = args.unit
            ),
        }
        .into());
    }
    let mut outputs = Outputs::new();
    if let Some(path) = &args.out {
        let (_, measured, runs) = &result.curves;
        let held = result.samples.0..measured.len();
        let free = result.scores[pi].holdout_free_run;
        let record = PiFitToml {
            command: format!(
                "plantlab identify hysteresis --data {} --input {} --output {} --unit {} \
                 --subsample {} --train-fraction {} --operators {} --out {}",
                args.data.display(),
                args.input,
                args.output,
                args.unit,
                args.subsample,
                args.train_fraction,
                args.operators,
                path.display()
            ),
            data: args.data.display().to_string(),
            input_column: args.input.clone(),
            output_column: args.output.clone(),
            output_unit: args.unit.clone(),
            subsample: args.subsample,
            train_samples: result.samples.0,
            holdout_samples: result.samples.1,
            holdout_nrmse_fit_percent: super::metrics::nrmse_fit_percent(
                &measured[held.clone()],
                &runs[pi][held],
            ),
            holdout_relative_error_percent: free.re_pct,
            holdout_rmse_in_output_unit: free.rmse,
            holdout_max_error_in_output_unit: free.mae,
        };
        outputs.add(
            path,
            model_file(&toml::to_string(&PiToml { model: &result.pi })?, &record)?,
        );
    }
    if let Some(path) = &args.json {
        outputs.add(path, serde_json::to_string_pretty(&result.scores)?);
    }
    if let Some(path) = &args.plot {
        let (drive, measured, runs) = &result.curves;
        let held = result.samples.0..measured.len();
        let k: Vec<f64> = held.clone().map(|i| i as f64).collect();
        let models: Vec<(&str, &[f64])> = result
            .scores
            .iter()
            .zip(runs)
            .map(|(s, r)| (s.model.as_str(), &r[held.clone()]))
            .collect();
        let y_label = format!("displacement ({})", args.unit);
        let panels = [
            comparison_panel(
                "loops",
                ("drive", &drive[held.clone()]),
                &y_label,
                &measured[held.clone()],
                &models,
            ),
            comparison_panel(
                "in time",
                ("sample (after subsampling)", &k),
                &y_label,
                &measured[held],
                &models,
            ),
        ];
        outputs.add(
            path,
            render_svg("hysteresis models, held-out part, free run", &panels)?,
        );
    }
    outputs.commit()?;
    let mut text = result.table(&args.unit);
    for (name, fit) in [("BP", &result.bp), ("GA-BP", &result.ga_bp)] {
        text.push_str(&format!(
            "{name}: {} LM epochs, training MSE {:.3e} (normalised){}\n",
            fit.training.epochs,
            fit.training.mse,
            if fit.training.converged {
                ", goal met"
            } else {
                ", goal 1e-7 not met"
            }
        ));
    }
    if let Some(ga) = &result.ga_bp.ga {
        text.push_str(&ga_summary(ga));
    }
    Ok(text)
}

/// `plantlab identify ship`: heave–pitch matrices by GA vs least squares (seed 4).
#[derive(Debug, clap::Args)]
pub struct ShipArgs {
    /// CSV with `test,t,u,heave,pitch` (test number 1–15 of the seed's plan; stroke as a
    /// fraction of the maximum; heave m; pitch rad), uniformly sampled within each test. Tests
    /// 6, 7, 9, 10, 11, 12, 14, 15 train, 8 and 13 validate.
    #[arg(long)]
    pub data: PathBuf,
    /// GA settings.
    #[command(flatten)]
    pub ga: GaArgs,
    /// Refine least squares instead: search `least squares ± (|least squares| + 1)·SPREAD` per
    /// entry, starting from it. Without it the GA starts from a random population over the
    /// physical ranges of `identify::ship::physical_bounds`, as the seed does.
    #[arg(long)]
    pub spread: Option<f64>,
    /// Moving-average width of the least-squares prefilter, samples.
    #[arg(long, default_value_t = 5)]
    pub smoothing: usize,
    /// Write the GA model as TOML (`kind = "heave_pitch"`, with a `[fit]` table of the fit's
    /// source and validation figures).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Split a `test,t,u,heave,pitch` table into the seed's training and validation experiments,
/// and the sample period.
fn ship_experiments(
    table: &Table,
) -> Result<(Vec<ship::Experiment>, Vec<ship::Experiment>, f64), anyhow::Error> {
    let tests = table.column("test")?;
    let cols = [
        table.column("t")?,
        table.column("u")?,
        table.column("heave")?,
        table.column("pitch")?,
    ];
    let pick = |wanted: &[usize]| -> Result<Vec<ship::Experiment>, DataError> {
        wanted
            .iter()
            .map(|&test| {
                let rows: Vec<usize> = (0..tests.len())
                    .filter(|&i| tests[i] == test as f64)
                    .collect();
                if rows.len() < 10 {
                    return Err(DataError::TooFewSamples {
                        place: format!("test {test}"),
                        found: rows.len(),
                        need: 10,
                    });
                }
                let col = |j: usize| rows.iter().map(|&i| cols[j][i]).collect::<Vec<f64>>();
                Ok(ship::Experiment {
                    test,
                    u: col(1),
                    heave: col(2),
                    pitch: col(3),
                })
            })
            .collect()
    };
    let training = pick(&ship::TRAINING)?;
    let validation = pick(&ship::VALIDATION)?;
    let first: Vec<usize> = (0..tests.len()).filter(|&i| tests[i] == 6.0).collect();
    let dt = (cols[0][first[1]] - cols[0][first[0]]).abs();
    if !(dt.is_finite() && dt > 0.0) {
        return Err(DataError::Setting {
            field: "t",
            reason: format!(
                "line {}: test 6 does not advance in time",
                table.lines[first[1]]
            ),
        }
        .into());
    }
    Ok((training, validation, dt))
}

/// The `[fit]` table of the model written by `identify ship`.
#[derive(serde::Serialize)]
struct ShipFitToml {
    command: String,
    data: String,
    units: &'static str,
    objective: &'static str,
    training_objective: f64,
    validation_tests: Vec<usize>,
    validation_objective: Vec<f64>,
}

/// Run `identify ship`; returns the GA vs least-squares table.
pub fn run_ship(args: &ShipArgs) -> anyhow::Result<String> {
    check_files([&args.out])?;
    args.ga.check()?;
    check_range("smoothing", args.smoothing, 1, 10_001)?;
    let table = Table::read(&args.data)?;
    let (training, validation, dt) =
        ship_experiments(&table).with_context(|| table.path.display().to_string())?;
    let search = ship::ShipSearch {
        ga: args.ga.ga(),
        start: args.spread.map_or(ship::GaStart::Physical, |spread| {
            ship::GaStart::AroundLeastSquares { spread }
        }),
        smoothing: args.smoothing,
    };
    let bar = progress::bar(0, "GA");
    let fit = ship::identify(&training, &validation, dt, &search, &bar)
        .with_context(|| table.path.display().to_string())?;
    if let Some(path) = &args.out {
        let record = ShipFitToml {
            command: format!(
                "plantlab identify ship --data {} --ga-population {} --ga-generations {} \
                 --seed {}{} --smoothing {} --out {}",
                args.data.display(),
                args.ga.ga_population,
                args.ga.ga_generations,
                args.ga.seed,
                args.spread
                    .map_or(String::new(), |s| format!(" --spread {s}")),
                args.smoothing,
                path.display()
            ),
            data: args.data.display().to_string(),
            units: "stroke as a fraction of the maximum, heave m, pitch rad, t s",
            objective: "normalised heave + pitch MSE (dimensionless)",
            training_objective: fit.training_total.0,
            validation_tests: fit.validation.iter().map(|v| v.0).collect(),
            validation_objective: fit.validation.iter().map(|v| v.1).collect(),
        };
        let mut outputs = Outputs::new();
        outputs.add(path, model_file(&fit.ga.to_toml()?, &record)?);
        outputs.commit()?;
    }
    let mut text = format!(
        "objective (normalised heave + pitch MSE)      GA          LS\n\
         training total (tests 6,7,9,10,11,12,14,15) {:>10.4} {:>11.4}\n",
        fit.training_total.0, fit.training_total.1
    );
    for (test, g, l) in &fit.validation {
        text.push_str(&format!("validation test {test:<29}{g:>10.4} {l:>11.4}\n"));
    }
    for (name, m) in [("GA", &fit.ga), ("LS", &fit.least_squares)] {
        let v: Vec<String> = m.to_vec().iter().map(|x| format!("{x:.3}")).collect();
        text.push_str(&format!("{name}: a1..a8, b1, b2 = {}\n", v.join(", ")));
    }
    text.push_str(&ga_summary(&fit.optimum));
    Ok(text)
}
