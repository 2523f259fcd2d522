//! `plantlab`: identify, control, HIL-test and diagnose precision machines.
//!
//! Exit codes: 0 success, 1 an I/O or link failure, 2 bad input (what is wrong and where, nothing
//! written), 3 a fit or diagnosis that failed its own check (reported with its figures).

use clap::{Parser, Subcommand};
use plantlab_hil::session::FirmwareChoice;
use plantlab_hil::transport::LinkError;
use plantlab_host::diagnose::{self, DiagnoseError};
use plantlab_host::output::{self, Outputs};
use plantlab_host::{bench, demo, hil, identify, reproduce};
use std::path::PathBuf;
use std::process::ExitCode;

/// The exit codes, the same for every command (shown by `--help`).
const EXIT_CODES: &str = "Exit codes (every command): 0 success; 1 an I/O or link failure; \
2 bad input (what is wrong and where; nothing written); 3 a fit or diagnosis that failed its own \
check (its figures are printed).\n\
Outputs: every output path is checked before the work starts; an output folder is written into, \
never emptied; a command's files are written at the end, each atomically, all or none.";

#[derive(Parser)]
#[command(
    name = "plantlab",
    version,
    about = "identify, control, HIL-test and diagnose precision machines",
    after_help = EXIT_CODES
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The seed-1 XY piezo stage, closed loop: step and sinusoid, PI vs feedforward + PI.
    #[command(after_help = EXIT_CODES)]
    Demo {
        /// Where the controller runs: `inproc` (the firmware library in this process), `qemu`
        /// (the MCU binary under QEMU mps2-an386), or `tcp:HOST:PORT` (a listening QEMU).
        #[arg(long, default_value = "inproc")]
        firmware: String,
        /// A real board's serial port (overrides --firmware), e.g. /dev/ttyACM0.
        #[arg(long)]
        port: Option<String>,
        /// Baud rate of --port.
        #[arg(long, default_value_t = 115_200)]
        baud: u32,
        /// Output folder for the CSV runs and SVG plots.
        #[arg(long, default_value_os_t = demo::default_out())]
        out: PathBuf,
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Switch the plant's creep off.
        #[arg(long)]
        no_creep: bool,
    },
    /// One HIL run of a plant (with effects) against a controller, recorded as CSV.
    #[command(after_help = EXIT_CODES)]
    Hil {
        /// A plant TOML file, or a seed plant: piezo_stage, piezo_actuator, arm, pendulum,
        /// multirotor, ship.
        #[arg(long)]
        plant: String,
        /// The controller: a TOML file of `ControllerConfig` (e.g. a `[PiezoStage]` table, or
        /// `Off = {}`).
        #[arg(long)]
        controller: PathBuf,
        /// Where the controller runs: `inproc`, `qemu`, `tcp:HOST:PORT`, or a serial device.
        #[arg(long, default_value = "inproc")]
        firmware: String,
        /// Baud rate of a serial device.
        #[arg(long, default_value_t = 115_200)]
        baud: u32,
        /// Switch an effect on: NAME or NAME:key=value,… (repeatable). Names: delay,
        /// actuator_lag, saturation, dead_zone, backlash, coulomb_friction, stribeck_friction,
        /// hysteresis, rate_dependent_hysteresis, creep, resonance, cubic_stiffness,
        /// quantization, drift, sensor_noise, parameter_mismatch.
        #[arg(long = "effect")]
        effects: Vec<String>,
        /// Length of the run, in s.
        #[arg(long)]
        duration: f64,
        /// Control period, in s (default: the controller's, else the plant's seed rate).
        #[arg(long)]
        dt: Option<f64>,
        /// Reference on every output: none, step[:amplitude=A,offset=O],
        /// ramp[:slope_per_s=S,offset=O] or sine[:amplitude=A,offset=O,frequency_hz=F]
        /// (channel i lags i·90°: two channels trace a circle).
        #[arg(long, default_value = "step")]
        reference: String,
        /// Seed of the sensor noise and the injected faults.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Pace the periods in wall time (for real boards); reports rate and jitter.
        #[arg(long)]
        realtime: bool,
        /// Inject faults in both directions: drop=P,corrupt=P,duplicate=P,delay=P.
        #[arg(long)]
        faults: Option<String>,
        /// The CSV to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Identify model parameters from data files.
    #[command(after_help = EXIT_CODES)]
    Identify {
        #[command(subcommand)]
        method: identify::cli::Method,
    },
    /// Benchmarks: one `name: value unit` line per figure.
    #[command(after_help = EXIT_CODES)]
    Bench {
        /// Also write the figures as JSON to FILE.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Skip the figures that need QEMU.
        #[arg(long)]
        no_qemu: bool,
        /// Lockstep periods of the in-process throughput runs (five runs share them; the fastest
        /// counts), and periods of each plant-cost measurement.
        #[arg(long, default_value_t = 1_000_000)]
        inproc_steps: usize,
        /// Lockstep periods of the QEMU run and round trips of the echo run.
        #[arg(long, default_value_t = 1_000)]
        qemu_steps: usize,
        /// PSO iterations of the Bouc–Wen identification figure (40 particles, 8192 samples);
        /// 0 skips the identification figures.
        #[arg(long, default_value_t = 200)]
        identify_iterations: usize,
        /// Iterations of the same search run in Rust and in the numpy peer for the speed-up
        /// (0: not measured).
        #[arg(long, default_value_t = 1)]
        numpy_iterations: usize,
    },
    /// Sim-to-real gap diagnosis: where the nominal's error lies and which effect explains it.
    #[command(after_help = EXIT_CODES)]
    Diagnose(DiagnoseArgs),
    /// The diagnosis checked blind: simulated machines with withheld effects, a confusion matrix,
    /// accuracy, false attributions, gap reduction, parameter recovery and calibration.
    #[command(after_help = EXIT_CODES)]
    DiagnoseSuite(SuiteOptions),
    /// Re-run a seed paper's whole study (identify, design, HIL runs, comparison with the
    /// paper, sim-to-real diagnosis) into OUT/report.md with plots, CSV runs and TOML models.
    #[command(after_help = EXIT_CODES)]
    Reproduce {
        /// The study: piezo-stage (seed 1), arm-lugre (2), inner-outer (3), ship-interceptor (4),
        /// piezo-actuator (5).
        #[arg(value_enum, value_name = "SEED")]
        study: reproduce::Seed,
        /// Report folder (replaced when the study completes).
        #[arg(long)]
        out: PathBuf,
        /// Where the controllers run: `inproc`, `qemu`, `tcp:HOST:PORT`, or a serial device.
        #[arg(long, default_value = "inproc")]
        firmware: String,
        /// Baud rate of a serial device.
        #[arg(long, default_value_t = 115_200)]
        baud: u32,
        /// The shortened study (smaller searches, shorter runs; the same steps).
        #[arg(long)]
        short: bool,
        /// Seed of the sensor noise and the stochastic searches.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

#[derive(clap::Args)]
struct DiagnoseArgs {
    /// The measured record (CSV: t, u, y).
    #[arg(long)]
    real: PathBuf,
    /// A separate held-out record (else REAL is split in time).
    #[arg(long)]
    holdout: Option<PathBuf>,
    /// The nominal: a model TOML (`kind = "transfer_function"`, or a seed plant's kind with its
    /// parameters, e.g. `kind = "piezo_actuator"`), or `linear` (fitted by the tool).
    #[arg(long)]
    nominal: String,
    /// Write the diagnosis JSON (plantlab.diagnosis/1) to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write report.md and SVG plots into this folder.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Channel of a multi-channel record (columns u{N}, y{N}); each channel is diagnosed alone.
    #[arg(long)]
    channel: Option<usize>,
    /// How every model's held-out free run starts: `estimate` (its state fitted by least
    /// squares on the held-out record, as MATLAB's `compare`), `rest`, or `continue` from the
    /// training record (a held-out record recorded right after it).
    #[arg(long, default_value = "estimate", value_parser = clap::value_parser!(diagnose::InitialState))]
    initial: diagnose::InitialState,
    /// How the input moves between samples, which a continuous nominal is discretised for:
    /// `zoh` (held), `foh` (linear) or `bandlimited` (smooth); default: chosen on the training
    /// part (a held input is read as held).
    #[arg(long, value_parser = clap::value_parser!(diagnose::nominal::Intersample))]
    intersample: Option<diagnose::nominal::Intersample>,
    /// Share of REAL that trains when there is no --holdout (the rest is held out), 0.2–0.8.
    #[arg(long, default_value_t = diagnose::data::TRAIN_FRACTION)]
    train_fraction: f64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.chain().any(|c| c.is::<plantlab_host::CheckFailed>()) {
                ExitCode::from(3)
            } else if is_bad_input(&e) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// Errors the user fixes by changing the command: a port that does not open, a configuration
/// the firmware refuses, a plant, controller or option that is wrong, a data file a fit cannot
/// use, a search space or setting out of range.
fn is_bad_input(e: &anyhow::Error) -> bool {
    identify::commands::is_bad_input(e)
        || e.chain().any(|c| {
            c.is::<hil::HilInputError>()
                || c.is::<identify::search_space::OptimiseError>()
                || c.is::<identify::emps::EmpsError>()
                || c.is::<DiagnoseError>()
                || c.downcast_ref::<plantlab_host::output::OutputError>()
                    .is_some_and(|o| o.is_bad_input())
                || matches!(
                    c.downcast_ref::<LinkError>(),
                    Some(LinkError::SerialOpen { .. } | LinkError::Configuration { .. })
                )
        })
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Demo {
            firmware,
            port,
            baud,
            out,
            seed,
            no_creep,
        } => {
            let firmware = match port {
                Some(p) => FirmwareChoice::Serial { port: p, baud },
                None => FirmwareChoice::parse(&firmware, baud),
            };
            let opts = demo::DemoOptions {
                firmware,
                out: out.clone(),
                seed,
                no_creep,
            };
            let results = demo::run_demo(&opts, |line| eprintln!("{line}"))?;
            plantlab_host::stdout!("{}", demo::summary_table(&results));
            plantlab_host::stdoutln!("wrote CSV runs and SVG plots to {}", out.display());
            Ok(())
        }
        Command::Hil {
            plant,
            controller,
            firmware,
            baud,
            effects,
            duration,
            dt,
            reference,
            seed,
            realtime,
            faults,
            out,
        } => {
            let opts = hil::HilOptions {
                plant,
                controller,
                firmware: FirmwareChoice::parse(&firmware, baud),
                effects,
                duration_s: duration,
                dt_s: dt,
                reference: hil::Reference::parse(&reference)?,
                seed,
                realtime,
                faults: faults.as_deref().map(hil::parse_faults).transpose()?,
                out: out.clone(),
            };
            let r = hil::run_hil(&opts, |line| eprintln!("{line}"))?;
            plantlab_host::stdoutln!("plant: {} (effects: {})", r.plant, r.effects);
            plantlab_host::stdoutln!("{}", r.stats.summary());
            if let Some(f) = &r.faults {
                let fw = r.stats.firmware.map(|s| s.counters).unwrap_or_default();
                plantlab_host::stdoutln!(
                    "faults to firmware: {}; detected there: {} bad frames",
                    f.to_firmware,
                    fw.bad_frames()
                );
                plantlab_host::stdoutln!(
                    "faults from firmware: {}; detected here: {} bad frames",
                    f.from_firmware,
                    r.stats.host_rx.bad_frames()
                );
                plantlab_host::stdoutln!("fault recovery: {} frame(s)", r.recovery_frames);
            }
            plantlab_host::stdoutln!("wrote {}", out.display());
            Ok(())
        }
        Command::Identify { method } => identify::cli::run(method),
        Command::Bench {
            json,
            no_qemu,
            inproc_steps,
            qemu_steps,
            identify_iterations,
            numpy_iterations,
        } => {
            let opts = bench::BenchOptions {
                identify_iterations,
                numpy_iterations,
                inproc_steps,
                qemu_steps,
                no_qemu,
            };
            if let Some(path) = &json {
                output::check_file(path)?;
            }
            let figures = bench::run_bench(&opts, |line| eprintln!("{line}"))?;
            for f in &figures {
                plantlab_host::stdoutln!("{}", f.line());
            }
            if let Some(path) = json {
                let mut out = Outputs::new();
                out.add(path, serde_json::to_string_pretty(&figures)?);
                out.commit()?;
            }
            Ok(())
        }
        Command::Diagnose(args) => run_diagnose(args),
        Command::DiagnoseSuite(options) => run_diagnose_suite(options),
        Command::Reproduce {
            study,
            out,
            firmware,
            baud,
            short,
            seed,
        } => {
            let opts = reproduce::StudyOptions {
                firmware: FirmwareChoice::parse(&firmware, baud),
                out,
                length: if short {
                    reproduce::Length::Short
                } else {
                    reproduce::Length::Full
                },
                seed,
            };
            let summary = reproduce::reproduce(study, opts, |line| eprintln!("{line}"))?;
            plantlab_host::stdoutln!(
                "wrote {} ({} files) in {:.1} s",
                summary.report.display(),
                summary.files.len(),
                summary.wall_s
            );
            if let Some(v) = &summary.verdict {
                plantlab_host::stdoutln!("sim-to-real verdict: {v}");
            }
            Ok(())
        }
    }
}

/// Which validation tiers `diagnose-suite` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
enum TierChoice {
    /// The seed-plant suite.
    Seed,
    /// The independent tier.
    Independent,
    /// Both.
    #[default]
    All,
}

/// The arguments of `diagnose-suite`.
#[derive(Debug, clap::Args)]
struct SuiteOptions {
    /// The tiers: `seed` (the seed plants with withheld effects, played by hil-sim), or
    /// `independent` (the tier's own continuous-time machines, effects and experiments).
    #[arg(long, value_enum, default_value_t)]
    tier: TierChoice,
    /// The reduced suite (seed: one machine, one level, one excitation, about 14 cases;
    /// independent: one case of each kind, 18 cases).
    #[arg(long)]
    reduced: bool,
    /// Also print one line per case (truth, verdict, reduction, reason).
    #[arg(long)]
    cases: bool,
    /// Write every case and the figures as JSON (plantlab.diagnose_tiers/1: each tier's
    /// figures, the seed suite's plantlab.diagnose_suite/1 and the independent results) to
    /// FILE.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Diagnose case N of one tier alone (its index in the `--cases` listing) and write into
    /// --report DIR its records (seed: `case.csv`; independent: `train.csv`, `holdout.csv`
    /// when it has one, and `nominal.toml`, to re-run `plantlab diagnose` by hand) and its
    /// diagnosis report.
    #[arg(long, requires = "report")]
    case: Option<usize>,
    /// The folder of `--case`'s records and report; without `--case`, of the reliability
    /// diagram (`reliability.svg`).
    #[arg(long)]
    report: Option<PathBuf>,
    /// The nominal of every case: a linear model identified on a clean run, or the
    /// machine's seed plant without the effect.
    #[arg(long, value_enum, default_value_t)]
    nominal: diagnose::suite::SuiteNominal,
}

/// What `diagnose-suite --json` writes.
#[derive(serde::Serialize)]
struct SuiteJson<'a> {
    schema: &'static str,
    tiers: &'a [diagnose::independent::tiers::TierSummary],
    seed: Option<&'a diagnose::suite::SuiteSummary>,
    independent: Option<&'a [diagnose::independent::IndependentResult]>,
}

fn run_diagnose_suite(o: SuiteOptions) -> anyhow::Result<()> {
    use diagnose::independent::{self, tiers, TierSize};
    use diagnose::suite;
    let size = if o.reduced {
        suite::SuiteSize::Reduced
    } else {
        suite::SuiteSize::Full
    };
    let tier_size = if o.reduced {
        TierSize::Reduced
    } else {
        TierSize::Full
    };
    if let (Some(index), Some(dir)) = (o.case, &o.report) {
        return match o.tier {
            TierChoice::Seed => run_suite_case(size, o.nominal, index, dir),
            TierChoice::Independent => run_independent_case(tier_size, index, dir),
            TierChoice::All => Err(DiagnoseError::Suite(format!(
                "--case {index}: a case belongs to one tier; add --tier seed or --tier independent"
            ))
            .into()),
        };
    }
    if let Some(path) = &o.json {
        output::check_file(path)?;
    }
    if let Some(dir) = &o.report {
        output::check_dir(dir)?;
    }
    let mut summaries = Vec::new();
    let mut seed = None;
    if o.tier != TierChoice::Independent {
        let bar = identify::progress::bar(suite::cases(size).len() as u64, "diagnose-suite seed");
        let summary = suite::run_suite(size, o.nominal, &|done, _| bar.set_position(done as u64))?;
        bar.finish_and_clear();
        if o.cases {
            plantlab_host::stdout!("{}", suite::case_lines(&summary));
        }
        plantlab_host::stdout!("{}", suite::confusion_table(&summary));
        plantlab_host::stdout!("{}", suite::summary_lines(&summary));
        summaries.push(tiers::summarise_tier(
            "seed",
            &tiers::seed_rows(&summary),
            summary.wall_s,
        ));
        seed = Some(summary);
    }
    let mut results = None;
    if o.tier != TierChoice::Seed {
        let cases = independent::cases(tier_size);
        let bar = identify::progress::bar(cases.len() as u64, "diagnose-suite independent");
        let (r, wall_s) = independent::run_tier(&cases, &|done, _| bar.set_position(done as u64));
        bar.finish_and_clear();
        if o.cases {
            plantlab_host::stdout!("{}", independent::case_lines(&r));
        }
        summaries.push(tiers::summarise_tier(
            "independent",
            &tiers::independent_rows(&r),
            wall_s,
        ));
        results = Some(r);
    }
    for s in &summaries {
        plantlab_host::stdout!("{}", tiers::tier_lines(s));
    }
    let mut out = Outputs::new();
    if let Some(path) = &o.json {
        let doc = SuiteJson {
            schema: tiers::SCHEMA,
            tiers: &summaries,
            seed: seed.as_ref(),
            independent: results.as_deref(),
        };
        out.add(path, serde_json::to_string_pretty(&doc)?);
    }
    if let Some(dir) = &o.report {
        out.add(
            dir.join("reliability.svg"),
            tiers::reliability_svg(&summaries)?,
        );
    }
    out.commit()?;
    Ok(())
}

/// `diagnose-suite --tier independent --case N --report DIR`: the case's records and nominal
/// (to re-run `plantlab diagnose` on by hand), its report and its verdict.
fn run_independent_case(
    size: diagnose::independent::TierSize,
    index: usize,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    use diagnose::independent;
    output::check_dir(dir)?;
    let all = independent::cases(size);
    let case = all.get(index).ok_or_else(|| {
        DiagnoseError::Suite(format!(
            "--case {index}: the independent tier has cases 0..{}",
            all.len()
        ))
    })?;
    let (d, traces) = independent::diagnose_independent(case)?;
    let mut out = Outputs::new();
    diagnose::report::add_report(&mut out, dir, &d, &traces)?;
    out.add(dir.join("train.csv"), independent::record_csv(&case.train));
    if let Some(h) = &case.holdout {
        out.add(dir.join("holdout.csv"), independent::record_csv(h));
    }
    out.add(dir.join("nominal.toml"), case.nominal_toml.clone());
    out.commit()?;
    let i = &case.info;
    plantlab_host::stdoutln!(
        "case {index}: {} (expected {}, noise {:.1} % of the stroke, AR(1) {}) -> verdict {} (confidence {:.2}, {:.1} %): {}",
        i.name,
        i.expected,
        100.0 * i.noise_share_of_stroke,
        i.noise.ar1,
        d.verdict.effect,
        d.verdict.confidence,
        100.0 * d.verdict.reduction,
        d.verdict.reason
    );
    let holdout = if case.holdout.is_some() {
        format!(" --holdout {}", dir.join("holdout.csv").display())
    } else {
        String::new()
    };
    plantlab_host::stdoutln!(
        "wrote {}; by hand: plantlab diagnose --real {}{holdout} --nominal {}",
        dir.display(),
        dir.join("train.csv").display(),
        dir.join("nominal.toml").display()
    );
    Ok(())
}

/// `diagnose-suite --case N --report DIR`: one case's record, report and verdict.
fn run_suite_case(
    size: diagnose::suite::SuiteSize,
    nominal: diagnose::suite::SuiteNominal,
    index: usize,
    dir: &std::path::Path,
) -> anyhow::Result<()> {
    output::check_dir(dir)?;
    let (case, rec, d, traces) = diagnose::suite::diagnose_case(size, nominal, index)?;
    let mut out = Outputs::new();
    diagnose::report::add_report(&mut out, dir, &d, &traces)?;
    out.add(
        dir.join("case.csv"),
        diagnose::independent::record_csv(&rec),
    );
    out.commit()?;
    plantlab_host::stdoutln!(
        "case {index}: {} with {:?} ({:?}, seed {}) -> verdict {} ({:.1} %): {}",
        case.plant,
        case.effects,
        case.excitation,
        case.seed,
        d.verdict.effect,
        100.0 * d.verdict.reduction,
        d.verdict.reason
    );
    plantlab_host::stdoutln!("wrote {}", dir.display());
    Ok(())
}

/// Records longer than this (samples) get a note that the diagnosis will take a while.
const LONG_DIAGNOSIS_SAMPLES: usize = 200_000;

fn run_diagnose(args: DiagnoseArgs) -> anyhow::Result<()> {
    use diagnose::{data::Record, nominal, NominalSpec};
    if let Some(dir) = &args.report {
        output::check_dir(dir)?;
    }
    if let Some(path) = &args.json {
        output::check_file(path)?;
    }
    let real = Record::read(&args.real, args.channel).map_err(DiagnoseError::from)?;
    let holdout = match &args.holdout {
        Some(p) => Some(Record::read(p, args.channel).map_err(DiagnoseError::from)?),
        None => None,
    };
    let spec = if args.nominal == "linear" {
        NominalSpec::Linear
    } else {
        nominal::read_nominal(args.nominal.as_ref(), real.dt_s, args.channel)
            .map_err(DiagnoseError::from)?
    };
    let samples = real.len() + holdout.as_ref().map_or(0, |h| h.len());
    if samples > LONG_DIAGNOSIS_SAMPLES {
        eprintln!(
            "note: {samples} samples: every candidate effect is fitted on all of them (no \
             decimation), which takes minutes; block-average the record first if its bandwidth \
             allows"
        );
    }
    let spinner = identify::progress::spinner("diagnose");
    if !diagnose::data::TRAIN_FRACTIONS.contains(&args.train_fraction) {
        let bad = diagnose::data::DataError::TrainFraction(args.train_fraction);
        return Err(DiagnoseError::from(bad).into());
    }
    let options = diagnose::Options {
        initial: args.initial,
        intersample: args.intersample,
        train_fraction: args.train_fraction,
    };
    let result = diagnose::diagnose_with_progress(real, holdout, &spec, &options, &|s| {
        spinner.set_message(s.to_owned())
    });
    spinner.finish_and_clear();
    let (d, traces) = result?;
    let mut out = Outputs::new();
    if let Some(dir) = &args.report {
        diagnose::report::add_report(&mut out, dir, &d, &traces)?;
    }
    if let Some(path) = &args.json {
        out.add(path, serde_json::to_string_pretty(&d)?);
    }
    out.commit()?;
    let v = &d.verdict;
    plantlab_host::stdoutln!(
        "gap: held-out RMS {:.6e} (NRMSE {:.4}); initial state: {}; intersample: {} ({})",
        d.gap.rms,
        d.gap.nrmse,
        d.initial.name(),
        d.intersample.map_or("as given", |i| i.name()),
        d.intersample_basis
    );
    for c in d.candidates.iter().take(5) {
        plantlab_host::stdoutln!(
            "candidate {:<26} reduction {:>6.1} %  dBIC {:>10.1}  raw confidence {:.2}",
            c.effect,
            c.reduction * 100.0,
            c.delta_bic,
            c.confidence
        );
    }
    plantlab_host::stdoutln!(
        "verdict: {} (calibrated confidence {:.2}, raw {:.2}, reduction {:.1} %): {}",
        v.effect,
        v.confidence,
        v.raw_confidence,
        v.reduction * 100.0,
        v.reason
    );
    Ok(())
}
