//! `plantlab reproduce SEED`: each seed paper's whole study — identify, design, run in HIL,
//! compare — as `report.md` with tables, SVG plots, the CSV runs and the identified TOML, ending in
//! a sim-to-real section (the run on the "real" plant diagnosed against the nominal design model).
//!
//! - [`piezo_stage`]: seed 1, the XY piezo stage (PSO Bouc–Wen, inverse feedforward, ZN-tuned PI).
//! - [`arm_lugre`]: seed 2, the arm with LuGre friction (CFA/GSO identification, task-space laws).
//! - [`inner_outer`]: seed 3, pendulum and 1-DOF multirotor (inner PD, ARX of the inner loop, outer PI).
//! - [`ship_interceptor`]: seed 4, the ship's trim under a stern interceptor (GA vs LS, PID vs SMC).
//! - [`piezo_actuator`]: seed 5, the amplified piezo actuator (FRF, PI/BP/GA-BP hysteresis, fuzzy PID).
//!
//! `--out` is checked before the study starts; the study's files are held until it is complete
//! and then written into `--out` all or none, each atomically (see [`crate::output`]): a failed
//! study writes nothing, and files in `--out` that the study does not write are left alone.

pub mod arm_lugre;
pub mod inner_outer;
pub mod piezo_actuator;
pub mod piezo_stage;
pub mod ship_interceptor;

use crate::diagnose::{self, data::Record, Diagnosis, NominalSpec};
use crate::output::{self, Outputs};
use crate::plot::{render_svg, Panel};
use plantlab_hil::plant::Plant;
use plantlab_hil::record::{run_csv, RunMeta};
use plantlab_hil::runner::{RunOptions, RunStats, Sample};
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_hil::transport::LinkError;
use plantlab_shared::ControllerConfig;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// The seed studies `plantlab reproduce` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Seed {
    /// Seed 1: XY piezo stage — PSO Bouc–Wen identification, inverse feedforward + ZN-tuned PI.
    PiezoStage,
    /// Seed 2: robot arm with LuGre friction — CFA/GSO identification, task-space laws.
    ArmLugre,
    /// Seed 3: inner–outer loops — inverted pendulum and 1-DOF multirotor.
    InnerOuter,
    /// Seed 4: ship trim under a stern interceptor — GA vs LS identification, PID vs SMC.
    ShipInterceptor,
    /// Seed 5: amplified linear piezo actuator — FRF, PI/BP/GA-BP hysteresis, GA-BP fuzzy PID.
    PiezoActuator,
}

impl Seed {
    /// All studies, in seed order.
    pub const ALL: [Seed; 5] = [
        Seed::PiezoStage,
        Seed::ArmLugre,
        Seed::InnerOuter,
        Seed::ShipInterceptor,
        Seed::PiezoActuator,
    ];

    /// The command-line name, e.g. `piezo-stage`.
    pub fn name(self) -> &'static str {
        match self {
            Seed::PiezoStage => "piezo-stage",
            Seed::ArmLugre => "arm-lugre",
            Seed::InnerOuter => "inner-outer",
            Seed::ShipInterceptor => "ship-interceptor",
            Seed::PiezoActuator => "piezo-actuator",
        }
    }

    /// The report's title.
    pub fn title(self) -> &'static str {
        match self {
            Seed::PiezoStage => "Seed 1 — XY piezo nano-positioning stage",
            Seed::ArmLugre => "Seed 2 — robot arm with LuGre friction, task-space control",
            Seed::InnerOuter => {
                "Seed 3 — inner–outer loops: inverted pendulum and 1-DOF multirotor"
            }
            Seed::ShipInterceptor => "Seed 4 — ship trim under a stern interceptor",
            Seed::PiezoActuator => "Seed 5 — linear piezo actuator with an amplifying mechanism",
        }
    }

    fn run(self, study: &mut Study) -> anyhow::Result<()> {
        match self {
            Seed::PiezoStage => piezo_stage::reproduce(study),
            Seed::ArmLugre => arm_lugre::reproduce(study),
            Seed::InnerOuter => inner_outer::reproduce(study),
            Seed::ShipInterceptor => ship_interceptor::reproduce(study),
            Seed::PiezoActuator => piezo_actuator::reproduce(study),
        }
    }
}

/// Mean and sample standard deviation of `values` (the deviation 0 for fewer than two).
pub fn mean_and_spread(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let spread = if values.len() < 2 {
        0.0
    } else {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    (mean, spread)
}

/// How a paper's item stands in its reproduction (the report's "Fidelity" table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fidelity {
    /// Reproduced as the paper writes it.
    AsWritten,
    /// Replaced by something else, for the reason given beside it.
    Substituted,
    /// Not reproduced at all.
    Missing,
}

impl Fidelity {
    fn label(self) -> &'static str {
        match self {
            Fidelity::AsWritten => "reproduced as written",
            Fidelity::Substituted => "substituted",
            Fidelity::Missing => "missing",
        }
    }
}

/// How long a study runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Length {
    /// The paper's study at the paper's sizes (iterations, durations, test counts).
    Full,
    /// A shortened study with the same steps, for tests (smaller searches, shorter runs).
    Short,
}

/// Settings of one `reproduce` run.
#[derive(Debug, Clone)]
pub struct StudyOptions {
    /// Where the firmware runs.
    pub firmware: FirmwareChoice,
    /// The report folder (its files of the study are replaced when the study completes; other
    /// files in it are left alone).
    pub out: PathBuf,
    /// Full or shortened study.
    pub length: Length,
    /// Seed of the sensor noise and the stochastic searches.
    pub seed: u64,
}

impl StudyOptions {
    /// The shortened study on `firmware`, written into `out`, with `seed`.
    pub fn short(firmware: FirmwareChoice, out: PathBuf, seed: u64) -> Self {
        Self {
            firmware,
            out,
            length: Length::Short,
            seed,
        }
    }

    /// Lockstep options of a run of `steps` periods of `dt_s` (s) in this study: its seed and its
    /// firmware's response timeout.
    pub fn run_options(&self, dt_s: f64, steps: usize) -> RunOptions {
        RunOptions {
            dt_s,
            steps,
            seed: self.seed,
            response_timeout: self.firmware.response_timeout(),
        }
    }
}

/// What a finished study gives back to the caller.
#[derive(Debug, Clone)]
pub struct StudySummary {
    /// The report (`OUT/report.md`).
    pub report: PathBuf,
    /// Wall time of the whole study, in s.
    pub wall_s: f64,
    /// The files written beside the report, relative to OUT.
    pub files: Vec<String>,
    /// The sim-to-real verdict (effect name), when the study diagnosed one.
    pub verdict: Option<String>,
}

/// A study in progress: its options, the report text and the files made so far (held until
/// [`Study::finish`] writes them).
pub struct Study {
    /// The options the study runs with.
    pub opts: StudyOptions,
    seed: Seed,
    outputs: Outputs,
    markdown: String,
    files: Vec<String>,
    verdict: Option<String>,
    started: Instant,
    note: Box<dyn FnMut(&str)>,
}

/// A Markdown table: `header`, then one row per entry of `rows`.
pub fn markdown_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!("| {} |\n|", header.join(" | "));
    s.push_str(&"---|".repeat(header.len()));
    s.push('\n');
    for row in rows {
        let _ = writeln!(s, "| {} |", row.join(" | "));
    }
    s
}

impl Study {
    fn new(seed: Seed, opts: StudyOptions, note: Box<dyn FnMut(&str)>) -> anyhow::Result<Study> {
        output::check_dir(&opts.out)?;
        let mut markdown = format!("# {}\n\n", seed.title());
        let _ = writeln!(
            markdown,
            "`plantlab reproduce {}` — firmware: {}, study: {}.\n",
            seed.name(),
            firmware_name(&opts.firmware),
            match opts.length {
                Length::Full => "full",
                Length::Short => "shortened",
            }
        );
        Ok(Study {
            opts,
            seed,
            outputs: Outputs::new(),
            markdown,
            files: Vec::new(),
            verdict: None,
            started: Instant::now(),
            note,
        })
    }

    /// Whether this is the shortened study.
    pub fn is_short(&self) -> bool {
        self.opts.length == Length::Short
    }

    /// Report a progress line (to stderr on the command line).
    pub fn note(&mut self, line: &str) {
        (self.note)(line);
    }

    /// Start a section `## heading`.
    pub fn section(&mut self, heading: &str) {
        let _ = writeln!(self.markdown, "## {heading}\n");
    }

    /// A paragraph of Markdown text.
    pub fn paragraph(&mut self, text: &str) {
        let _ = writeln!(self.markdown, "{}\n", text.trim_end());
    }

    /// A Markdown table (see [`markdown_table`]).
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        let table = markdown_table(header, rows);
        let _ = writeln!(self.markdown, "{table}");
    }

    /// The report's "Fidelity" section: each of the paper's items, how it stands here and why.
    pub fn fidelity(&mut self, rows: &[(&str, Fidelity, &str)]) {
        self.section("Fidelity");
        let rows: Vec<Vec<String>> = rows
            .iter()
            .map(|(item, f, why)| vec![item.to_string(), f.label().to_string(), why.to_string()])
            .collect();
        self.table(&["paper item", "here", "why"], &rows);
    }

    /// Add the file `name` (relative to the report folder) with its contents.
    fn add(&mut self, name: &str, bytes: impl Into<Vec<u8>>) {
        if !self.files.iter().any(|f| f == name) {
            self.files.push(name.to_string());
        }
        self.outputs.add(self.opts.out.join(name), bytes);
    }

    /// The contents of the file `name` made so far in this study.
    pub fn file(&self, name: &str) -> Option<&[u8]> {
        self.outputs.get(&self.opts.out.join(name))
    }

    /// Write a file `name` (e.g. the identified TOML) into the study's folder.
    pub fn write_file(&mut self, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
        self.add(name, bytes);
        Ok(())
    }

    /// Draw `panels` into `name` (an `.svg`) and show it in the report.
    pub fn plot(&mut self, name: &str, title: &str, panels: &[Panel]) -> anyhow::Result<()> {
        self.add(name, render_svg(title, panels)?);
        let _ = writeln!(self.markdown, "![{title}]({name})\n");
        Ok(())
    }

    /// Run `controller` over `session` on `plant` for `steps` periods of `dt_s` (s), following
    /// `reference`: every period's sample, and the run's statistics.
    pub fn hil_run(
        &self,
        session: &mut Session,
        controller: &ControllerConfig,
        plant: &mut dyn Plant,
        reference: &dyn Fn(f64, &mut [f64]),
        dt_s: f64,
        steps: usize,
    ) -> Result<(Vec<Sample>, RunStats), LinkError> {
        let opts = self.opts.run_options(dt_s, steps);
        let mut samples = Vec::with_capacity(steps);
        let stats = session.run(controller, plant, reference, &opts, |s| samples.push(*s))?;
        Ok((samples, stats))
    }

    /// Write one HIL run as CSV `name` (`nu` inputs, `ny` outputs), with this study's firmware
    /// and seed in its metadata.
    pub fn run_csv(
        &mut self,
        name: &str,
        meta: RunMeta,
        nu: usize,
        ny: usize,
        samples: &[Sample],
        stats: &RunStats,
    ) -> anyhow::Result<()> {
        self.add(name, run_csv(&meta, nu, ny, samples, stats));
        Ok(())
    }

    /// The sim-to-real section: diagnose `real` (the run on the simulator with `effects`, the
    /// effects the seed's rig is known to have) against `nominal`, the design model. Writes
    /// `sim_to_real/diagnosis.json` and `sim_to_real/report.md` with its plots.
    pub fn sim_to_real(
        &mut self,
        effects: &str,
        real: Record,
        holdout: Option<Record>,
        nominal: &NominalSpec,
    ) -> anyhow::Result<Diagnosis> {
        self.note("sim-to-real: diagnosing the run on the \"real\" plant");
        let (d, traces) = diagnose::diagnose(real, holdout, nominal)?;
        let dir = self.opts.out.join("sim_to_real");
        diagnose::report::add_report(&mut self.outputs, &dir, &d, &traces)?;
        self.add(
            "sim_to_real/diagnosis.json",
            serde_json::to_string_pretty(&d)?,
        );
        self.files.push("sim_to_real/report.md".into());
        self.section("Sim-to-real: the \"real\" plant against the design model");
        self.paragraph(&format!(
            "The \"real\" plant is the simulator with the effects the seed's rig is known to \
             have: {effects}. The design model is the nominal: {}. The diagnosis ({}) judges \
             every candidate on held-out data, in free run.",
            d.nominal, d.split
        ));
        let rows: Vec<Vec<String>> = d
            .candidates
            .iter()
            .take(5)
            .map(|c| {
                vec![
                    c.effect.clone(),
                    format!("{:.1} %", 100.0 * c.reduction),
                    format!("{:.3e}", c.holdout_rms_after),
                    format!("{:.1}", c.delta_bic),
                    format!("{:.2}", c.confidence),
                ]
            })
            .collect();
        self.table(
            &[
                "candidate effect",
                "held-out gap reduction",
                "held-out RMS after",
                "ΔBIC",
                "confidence",
            ],
            &rows,
        );
        self.paragraph(&format!(
            "Nominal held-out RMS {:.3e} (NRMSE {:.3}). **Verdict: `{}`** (confidence {:.2}, \
             gap reduction {:.1} %): {} Full diagnosis: [sim_to_real/report.md](sim_to_real/report.md), \
             JSON: `sim_to_real/diagnosis.json`.",
            d.gap.rms,
            d.gap.nrmse,
            d.verdict.effect,
            d.verdict.confidence,
            100.0 * d.verdict.reduction,
            d.verdict.reason
        ));
        self.verdict = Some(d.verdict.effect.clone());
        Ok(d)
    }

    fn finish(mut self) -> anyhow::Result<StudySummary> {
        let wall_s = self.started.elapsed().as_secs_f64();
        self.section("Files and wall time");
        let listing: String = self.files.iter().map(|f| format!("- `{f}`\n")).collect();
        self.paragraph(&listing);
        self.paragraph(&format!(
            "Wall time of the study: {wall_s:.1} s (`plantlab reproduce {}`, firmware {}).",
            self.seed.name(),
            firmware_name(&self.opts.firmware)
        ));
        let out = self.opts.out.clone();
        self.outputs
            .add(out.join("report.md"), std::mem::take(&mut self.markdown));
        std::mem::take(&mut self.outputs).commit()?;
        Ok(StudySummary {
            report: out.join("report.md"),
            wall_s,
            files: std::mem::take(&mut self.files),
            verdict: self.verdict.take(),
        })
    }
}

fn firmware_name(f: &FirmwareChoice) -> String {
    match f {
        FirmwareChoice::InProcess => "inproc".into(),
        FirmwareChoice::Qemu { .. } => "qemu".into(),
        FirmwareChoice::Tcp { addr } => format!("tcp:{addr}"),
        FirmwareChoice::Serial { port, baud } => format!("{port} at {baud} Bd"),
    }
}

/// Run the study of `seed` with `opts`; `note` receives progress lines.
pub fn reproduce(
    seed: Seed,
    opts: StudyOptions,
    note: impl FnMut(&str) + 'static,
) -> anyhow::Result<StudySummary> {
    reproduce_with(seed, opts, note, |study| seed.run(study)).map(|(summary, ())| summary)
}

/// Run `body` as the study of `seed` (a seed module's function that also returns the study's
/// key numbers, for tests to assert on), then finish the report; returns both.
pub fn reproduce_with<T>(
    seed: Seed,
    opts: StudyOptions,
    note: impl FnMut(&str) + 'static,
    body: impl FnOnce(&mut Study) -> anyhow::Result<T>,
) -> anyhow::Result<(StudySummary, T)> {
    let mut study = Study::new(seed, opts, Box::new(note))?;
    let numbers = body(&mut study)?;
    Ok((study.finish()?, numbers))
}
