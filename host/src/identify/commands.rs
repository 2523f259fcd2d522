//! The `plantlab identify` methods of seeds 3, 4 and 5 as commands: arguments, reading the data
//! files, running the fit, writing the model and the plots.

use super::hysteresis::Study;
use super::metrics::DataError;
use super::progress;
use super::{arx, frf, ship};
use crate::plot::{write_svg, Curve, Panel, PALETTE};
use crate::table::{Table, TableError};
use anyhow::Context;
use rustfft::num_complex::Complex64;
use std::path::{Path, PathBuf};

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

/// The sample period of the `t` column of `table`: uniform and strictly increasing, else an
/// error naming the line.
pub fn sample_period_s(table: &Table, t: &[f64]) -> Result<f64, DataError> {
    if t.len() < 2 {
        return Err(DataError::TooFewSamples {
            place: "column t".into(),
            found: t.len(),
            need: 2,
        });
    }
    if let Some(i) = (1..t.len()).find(|&i| t[i] <= t[i - 1]) {
        return Err(DataError::Setting {
            field: "t",
            reason: format!("line {}: {} s does not increase", table.lines[i], t[i]),
        });
    }
    let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    for i in 1..t.len() {
        let step = t[i] - t[i - 1];
        if (step - dt).abs() > 0.01 * dt {
            return Err(DataError::Setting {
                field: "t",
                reason: format!(
                    "line {}: step {step} s; need uniform steps of {dt} s",
                    table.lines[i]
                ),
            });
        }
    }
    Ok(dt)
}

/// Write `text` to `path` atomically, creating its folder.
fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    plantlab_hil::record::write_atomically(path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Where a linear fit writes its model and plot.
#[derive(Debug, clap::Args)]
pub struct LinearModelOutput {
    /// Where to write the continuous model (TOML, `kind = "transfer_function"`).
    #[arg(long)]
    pub out: PathBuf,
    /// Also plot measured vs model (Bode for `frf`, held-out time response for `arx`) as SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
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
    let table = Table::read(&args.data)?;
    let points = if table.names.iter().any(|n| n == "f_hz") {
        frf::from_bode(
            table.column("f_hz")?,
            table.column("magnitude")?,
            table.column("phase_deg")?,
        )
    } else {
        let (t, u, y) = (table.column("t")?, table.column("u")?, table.column("y")?);
        sample_period_s(&table, t).and_then(|dt| frf::estimate(u, y, dt, args.segment))
    }
    .with_context(|| table.path.display().to_string())?;
    let fit = frf::fit_second_order(&points).with_context(|| table.path.display().to_string())?;
    write_text(&args.output.out, &toml::to_string(&fit.model)?)?;
    if let Some(svg) = &args.output.plot {
        write_svg(
            svg,
            "frequency response, measured vs model",
            &bode_panels(&points, &[("model", &fit.model)]),
        )?;
    }
    Ok(format!(
        "G(s) = {:.6} / (s^2 + {:.6} s + {:.6})  (wn {:.4} rad/s, zeta {:.5})\n\
         held-out points {} of {}: magnitude {:.4} dB RMS, phase {:.4} deg RMS, RE {:.4} %\n\
         wrote {}\n",
        fit.model.num[0],
        fit.model.den[1],
        fit.model.den[2],
        fit.model.natural_frequency_rad_s().unwrap_or(f64::NAN),
        fit.model.damping_ratio().unwrap_or(f64::NAN),
        fit.points.1,
        fit.points.0 + fit.points.1,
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
    let table = Table::read(&args.data)?;
    let (t, u, y) = (table.column("t")?, table.column("u")?, table.column("y")?);
    let fit = sample_period_s(&table, t)
        .and_then(|dt| arx::identify(u, y, dt, args.holdout))
        .with_context(|| table.path.display().to_string())?;
    write_text(&args.output.out, &toml::to_string(&fit.continuous)?)?;
    if let Some(svg) = &args.output.plot {
        let model = fit.continuous.simulate(u, fit.arx.dt_s)?;
        let held = fit.train_samples..u.len();
        let panel = comparison_panel(
            "measured vs model",
            ("t (s)", &t[held.clone()]),
            "output",
            &y[held.clone()],
            &[("model", &model[held])],
        );
        write_svg(svg, "closed inner loop, held-out part", &[panel])?;
    }
    let (g, m, mc) = (&fit.continuous, fit.holdout, fit.holdout_continuous);
    Ok(format!(
        "ARX: A {:.6e}  B {:.6e}  C {:.6}  D {:.6}  (T = {} s)\n\
         G(s) = ({:.6} s + {:.6}) / (s^2 + {:.6} s + {:.6})\n\
         held-out {} samples, free run: ARX RE {:.4} % RMSE {:.4e}; continuous RE {:.4} % RMSE {:.4e}\n\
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
        m.re_pct,
        m.rmse,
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
    /// GA population (the seed's 200).
    #[arg(long, default_value_t = 200)]
    pub ga_population: usize,
    /// GA generations (the seed's 80).
    #[arg(long, default_value_t = 80)]
    pub ga_generations: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl GaArgs {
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
    /// Write the PI model as TOML (`kind = "prandtl_ishlinskii"`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the scores as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Plot measured vs models (free run) into this SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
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

/// Run `identify hysteresis`; returns the metrics table.
pub fn run_hysteresis(args: &HysteresisArgs) -> anyhow::Result<String> {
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
    if let Some(path) = &args.out {
        write_text(path, &toml::to_string(&PiToml { model: &result.pi })?)?;
    }
    if let Some(path) = &args.json {
        write_text(path, &serde_json::to_string_pretty(&result.scores)?)?;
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
        write_svg(path, "hysteresis models, held-out part, free run", &panels)?;
    }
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
    /// Half-width of the GA's box per entry, as a multiple of |least squares| + 1.
    #[arg(long, default_value_t = 0.2)]
    pub spread: f64,
    /// Moving-average width of the least-squares prefilter, samples.
    #[arg(long, default_value_t = 5)]
    pub smoothing: usize,
    /// Write the GA model as TOML (`kind = "heave_pitch"`).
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

/// Run `identify ship`; returns the GA vs least-squares table.
pub fn run_ship(args: &ShipArgs) -> anyhow::Result<String> {
    let table = Table::read(&args.data)?;
    let (training, validation, dt) =
        ship_experiments(&table).with_context(|| table.path.display().to_string())?;
    let search = ship::ShipSearch {
        ga: args.ga.ga(),
        spread: args.spread,
        smoothing: args.smoothing,
    };
    let bar = progress::bar(0, "GA");
    let fit = ship::identify(&training, &validation, dt, &search, &bar)
        .with_context(|| table.path.display().to_string())?;
    if let Some(path) = &args.out {
        write_text(path, &fit.ga.to_toml()?)?;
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
