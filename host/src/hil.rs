//! `plantlab hil`: one closed-loop hardware-in-the-loop run of a plant (a seed plant by name or
//! a plant TOML file, with effects switched on) against a controller (a TOML file) on a
//! firmware, recorded as CSV.
//!
//! The controller file is the TOML form of `plantlab_shared::ControllerConfig`, an externally
//! tagged enum: a table named after the law holds its parameters, e.g. `[PiezoStage]` with
//! `dt_s`, `feedforward`, … and `[[PiezoStage.axes]]`; no law is `Off = {}`. See
//! `hil-sim/controllers/` for examples.

use plantlab_hil::effects::{EffectError, EffectSet};
use plantlab_hil::plant::{line_column, BuildError, Plant, PlantFileError, PlantSpec};
use plantlab_hil::record::{RunCsvFile, RunMeta};
use plantlab_hil::runner::{fault_recovery_frames_by, Pacing, RunOptions, RunStats};
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_hil::transport::{FaultLog, FaultRates};
use plantlab_shared::ControllerConfig;
use std::path::{Path, PathBuf};

/// Most control periods of one run (`--duration` / `--dt`): 10⁸, a day at 1 kHz. The CSV
/// grows by about 40 bytes a period; memory does not grow with the run.
pub const MAX_PERIODS: u64 = 100_000_000;

/// Input the user must fix (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum HilInputError {
    /// The plant file or name.
    #[error(transparent)]
    Plant(#[from] PlantFileError),
    /// The plant with its effects.
    #[error("plant `{plant}`: {error}")]
    Build {
        /// Plant name.
        plant: &'static str,
        /// What is wrong (in the message, not chained, so that it is said once).
        error: BuildError,
    },
    /// An `--effect` argument.
    #[error(transparent)]
    Effect(#[from] EffectError),
    /// The controller file does not parse.
    #[error("{path}:{line}:{column}: {message}")]
    Controller {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The controller file parses, but a parameter is outside what the firmware accepts
    /// (`ControllerConfig::validate`, the firmware's own check), found before any link opens.
    #[error("{path}: controller {error}")]
    ControllerParameter {
        /// The file.
        path: String,
        /// The parameter's path within the law and its value.
        error: plantlab_shared::params::InvalidParam,
    },
    /// A file that cannot be read.
    #[error("cannot read {path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// Cause (in the message, not chained).
        error: std::io::Error,
    },
    /// The output file cannot be written (a folder, a place without write access); found
    /// before the run starts.
    #[error("--out: {error}")]
    Output {
        /// The operating system's error, with the path (in the message, not chained).
        error: std::io::Error,
    },
    /// Any other bad option: which, and what is wrong.
    #[error("{option}: {message}")]
    Option {
        /// The option, e.g. `--reference`.
        option: &'static str,
        /// What is wrong.
        message: String,
    },
}

fn bad(option: &'static str, message: impl Into<String>) -> HilInputError {
    HilInputError::Option {
        option,
        message: message.into(),
    }
}

/// The reference the firmware tracks, on every output channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reference {
    /// Zero.
    None,
    /// `offset + amplitude` from t = 0.
    Step {
        /// Step height, in the output's unit; default a quarter of the output span.
        amplitude: Option<f64>,
        /// Level before and under the step; default a quarter of the output span.
        offset: Option<f64>,
    },
    /// `offset + slope·t` (the seed-1 Y ramp).
    Ramp {
        /// Slope, in the output's unit per s; default a quarter of the output span per s.
        slope_per_s: Option<f64>,
        /// Start; default 0.
        offset: Option<f64>,
    },
    /// `offset + amplitude·sin(2π·f·t − i·π/2)` on channel `i` (two channels trace a circle).
    Sine {
        /// Amplitude; default a quarter of the output span.
        amplitude: Option<f64>,
        /// Centre; default a quarter of the output span.
        offset: Option<f64>,
        /// Frequency, in Hz; default 1 Hz.
        frequency_hz: Option<f64>,
    },
}

impl Reference {
    /// Parse `none`, `step[:amplitude=A,offset=O]`, `ramp[:slope_per_s=S,offset=O]`,
    /// `sine[:amplitude=A,offset=O,frequency_hz=F]`.
    pub fn parse(text: &str) -> Result<Self, HilInputError> {
        let (kind, params) = text.split_once(':').unwrap_or((text, ""));
        let mut values = std::collections::BTreeMap::new();
        for pair in params.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = pair
                .split_once('=')
                .ok_or_else(|| bad("--reference", format!("`{pair}` is not key=value")))?;
            let v: f64 = v
                .trim()
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| bad("--reference", format!("`{k}`: `{v}` is not a number")))?;
            values.insert(k.trim().to_string(), v);
        }
        let allowed: &[&str] = match kind {
            "none" => &[],
            "step" => &["amplitude", "offset"],
            "ramp" => &["slope_per_s", "offset"],
            "sine" => &["amplitude", "offset", "frequency_hz"],
            other => {
                return Err(bad(
                    "--reference",
                    format!("unknown reference `{other}`: use none, step, ramp or sine"),
                ))
            }
        };
        if let Some(k) = values.keys().find(|k| !allowed.contains(&k.as_str())) {
            return Err(bad(
                "--reference",
                format!(
                    "`{kind}` has no parameter `{k}` (it has {})",
                    allowed.join(", ")
                ),
            ));
        }
        let get = |k: &str| values.get(k).copied();
        Ok(match kind {
            "none" => Reference::None,
            "step" => Reference::Step {
                amplitude: get("amplitude"),
                offset: get("offset"),
            },
            "ramp" => Reference::Ramp {
                slope_per_s: get("slope_per_s"),
                offset: get("offset"),
            },
            _ => Reference::Sine {
                amplitude: get("amplitude"),
                offset: get("offset"),
                frequency_hz: get("frequency_hz"),
            },
        })
    }

    /// Reference of channel `i` at time `t`, for an output of span `span`.
    pub fn at(&self, t: f64, i: usize, span: f64) -> f64 {
        let quarter = 0.25 * span;
        match *self {
            Reference::None => 0.0,
            Reference::Step { amplitude, offset } => {
                offset.unwrap_or(quarter) + amplitude.unwrap_or(quarter)
            }
            Reference::Ramp {
                slope_per_s,
                offset,
            } => offset.unwrap_or(0.0) + slope_per_s.unwrap_or(quarter) * t,
            Reference::Sine {
                amplitude,
                offset,
                frequency_hz,
            } => {
                let phase = 2.0 * std::f64::consts::PI * frequency_hz.unwrap_or(1.0) * t
                    - i as f64 * std::f64::consts::FRAC_PI_2;
                offset.unwrap_or(quarter) + amplitude.unwrap_or(quarter) * phase.sin()
            }
        }
    }
}

impl std::fmt::Display for Reference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let opt = |v: Option<f64>| v.map_or("default".to_string(), |v| v.to_string());
        match *self {
            Reference::None => write!(f, "none"),
            Reference::Step { amplitude, offset } => {
                write!(
                    f,
                    "step(amplitude={}, offset={})",
                    opt(amplitude),
                    opt(offset)
                )
            }
            Reference::Ramp {
                slope_per_s,
                offset,
            } => write!(
                f,
                "ramp(slope_per_s={}, offset={})",
                opt(slope_per_s),
                opt(offset)
            ),
            Reference::Sine {
                amplitude,
                offset,
                frequency_hz,
            } => write!(
                f,
                "sine(amplitude={}, offset={}, frequency_hz={})",
                opt(amplitude),
                opt(offset),
                opt(frequency_hz)
            ),
        }
    }
}

/// Parse `--faults drop=P,corrupt=P,duplicate=P,delay=P` (probabilities per frame).
pub fn parse_faults(text: &str) -> Result<FaultRates, HilInputError> {
    let mut rates = FaultRates::default();
    for pair in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (k, v) = pair
            .split_once('=')
            .ok_or_else(|| bad("--faults", format!("`{pair}` is not key=value")))?;
        let p: f64 = v
            .trim()
            .parse()
            .ok()
            .filter(|p| (0.0..=1.0).contains(p))
            .ok_or_else(|| {
                bad(
                    "--faults",
                    format!("`{k}`: `{v}` is not a probability 0..1"),
                )
            })?;
        match k.trim() {
            "drop" => rates.drop = p,
            "corrupt" => rates.corrupt = p,
            "duplicate" => rates.duplicate = p,
            "delay" => rates.delay = p,
            other => {
                return Err(bad(
                    "--faults",
                    format!("unknown fault `{other}`: use drop, corrupt, duplicate, delay"),
                ))
            }
        }
    }
    Ok(rates)
}

/// A seed plant by name, or a plant TOML file.
pub fn load_plant(arg: &str) -> Result<PlantSpec, HilInputError> {
    let path = Path::new(arg);
    if path.extension().is_some_and(|e| e == "toml") || path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|error| HilInputError::Read {
            path: arg.to_string(),
            error,
        })?;
        Ok(PlantSpec::from_toml(&text, arg)?)
    } else {
        Ok(PlantSpec::by_name(arg)?)
    }
}

/// A controller TOML file (see the module docs), its parameters checked as the firmware checks
/// them.
pub fn load_controller(path: &Path) -> Result<ControllerConfig, HilInputError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|error| HilInputError::Read {
        path: shown.clone(),
        error,
    })?;
    let controller: ControllerConfig = toml::from_str(&text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|s| line_column(&text, s.start))
            .unwrap_or((1, 1));
        HilInputError::Controller {
            path: shown.clone(),
            line,
            column,
            message: e.message().to_string(),
        }
    })?;
    controller
        .validate()
        .map_err(|error| HilInputError::ControllerParameter { path: shown, error })?;
    Ok(controller)
}

/// Settings of one run.
#[derive(Debug, Clone)]
pub struct HilOptions {
    /// Seed plant name or plant TOML file.
    pub plant: String,
    /// Controller TOML file.
    pub controller: PathBuf,
    /// Where the controller runs.
    pub firmware: FirmwareChoice,
    /// `--effect NAME[:k=v,…]` arguments, switched on in addition to the plant file's.
    pub effects: Vec<String>,
    /// Length of the run, in s.
    pub duration_s: f64,
    /// Control period, in s (default: the controller's, else the plant's seed rate).
    pub dt_s: Option<f64>,
    /// What the firmware tracks.
    pub reference: Reference,
    /// Noise seed (sensor noise and injected faults).
    pub seed: u64,
    /// Pace the periods in wall time.
    pub realtime: bool,
    /// Faults injected in both directions.
    pub faults: Option<FaultRates>,
    /// CSV to write.
    pub out: PathBuf,
}

/// What a run gave.
#[derive(Debug, Clone)]
pub struct HilResult {
    /// Link statistics.
    pub stats: RunStats,
    /// What was injected, when faults were on.
    pub faults: Option<FaultLog>,
    /// [`plantlab_hil::runner::fault_recovery_frames`] of the run (0 without faults).
    pub recovery_frames: u64,
    /// Plant name.
    pub plant: &'static str,
    /// Effects on, as described in the CSV.
    pub effects: String,
}

/// The control period of `controller`, when it fixes one, in s.
fn controller_dt(controller: &ControllerConfig) -> Option<f64> {
    match controller {
        ControllerConfig::PiezoStage(p) => Some(f64::from(p.dt_s)),
        _ => None,
    }
}

/// Sensor channels `controller` reads, when it needs a fixed number.
fn controller_channels(controller: &ControllerConfig) -> Option<usize> {
    match controller {
        ControllerConfig::PiezoStage(p) => Some(p.axes.len()),
        _ => None,
    }
}

/// A run checked before the firmware is opened.
pub struct Prepared {
    /// The plant as described, with its effects.
    pub spec: PlantSpec,
    /// The plant built.
    pub plant: Box<dyn Plant + Send>,
    /// The law the firmware runs.
    pub controller: ControllerConfig,
    /// Control period, in s.
    pub dt_s: f64,
    /// Control periods of the run, 1 ..= [`MAX_PERIODS`].
    pub steps: usize,
}

/// Everything checked before the firmware is opened: plant with effects, controller, period,
/// and the number of periods (`round(duration / dt)`, at least 1, at most [`MAX_PERIODS`]).
pub fn prepare(opts: &HilOptions) -> Result<Prepared, HilInputError> {
    let mut spec = load_plant(&opts.plant)?;
    for arg in &opts.effects {
        spec.effects_mut().merge(EffectSet::parse_arg(arg)?);
    }
    let plant = spec.build().map_err(|error| HilInputError::Build {
        plant: spec.name(),
        error,
    })?;
    let controller = load_controller(&opts.controller)?;
    if let Some(n) = controller_channels(&controller) {
        if plant.outputs() < n || plant.inputs() < n {
            return Err(bad(
                "--controller",
                format!(
                    "{} reads {n} sensor channels and drives {n}; plant `{}` has {} output(s) \
                     and {} input(s)",
                    opts.controller.display(),
                    spec.name(),
                    plant.outputs(),
                    plant.inputs()
                ),
            ));
        }
    }
    let dt_s = match (opts.dt_s, controller_dt(&controller)) {
        (Some(given), Some(law)) if (given - law).abs() > 1e-9 * law => {
            return Err(bad(
                "--dt",
                format!("{given} s differs from the controller's dt_s = {law} s"),
            ))
        }
        (Some(dt), _) | (None, Some(dt)) => dt,
        (None, None) => spec.seed_sample_period_s(),
    };
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(bad("--dt", format!("{dt_s} s: must be finite and > 0")));
    }
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(bad(
            "--duration",
            format!("{} s: must be finite and > 0", opts.duration_s),
        ));
    }
    let periods = (opts.duration_s / dt_s).round();
    let figure = format!(
        "{} s at --dt {dt_s} s is {periods} control periods (duration / dt, rounded)",
        opts.duration_s
    );
    if periods < 1.0 {
        return Err(bad(
            "--duration",
            format!("{figure}; a run needs at least 1"),
        ));
    }
    if periods > MAX_PERIODS as f64 {
        return Err(bad(
            "--duration",
            format!("{figure}; a run has at most {MAX_PERIODS}"),
        ));
    }
    spec.effects()
        .check_period(dt_s)
        .map_err(|e| HilInputError::Build {
            plant: spec.name(),
            error: e.into(),
        })?;
    Ok(Prepared {
        spec,
        plant,
        controller,
        dt_s,
        steps: periods as usize,
    })
}

/// Whether each period was answered, one bit a period: what the fault-recovery measure needs.
struct AnsweredBits(Vec<u64>);

impl AnsweredBits {
    fn set(&mut self, k: usize) {
        if let Some(word) = self.0.get_mut(k / 64) {
            *word |= 1 << (k % 64);
        }
    }

    fn get(&self, k: usize) -> bool {
        self.0.get(k / 64).is_some_and(|w| w >> (k % 64) & 1 == 1)
    }
}

/// Run and record; `note` receives progress lines. The CSV is written as the run goes (see
/// [`RunCsvFile`]): its temporary file is made before the firmware is opened, so an output
/// that cannot be written is refused at once, and the output appears complete or not at all.
pub fn run_hil(opts: &HilOptions, mut note: impl FnMut(&str)) -> anyhow::Result<HilResult> {
    let Prepared {
        spec,
        mut plant,
        controller,
        dt_s,
        steps,
    } = prepare(opts)?;
    let mut csv = RunCsvFile::create(&opts.out).map_err(|error| HilInputError::Output { error })?;
    let (mut session, log) = match opts.faults {
        Some(rates) => {
            let (s, log) = Session::open_with_faults(&opts.firmware, rates, rates, opts.seed)?;
            (s, Some(log))
        }
        None => (Session::open(&opts.firmware)?, None),
    };
    note(&format!("firmware: {}", session.describe()));
    let run = RunOptions {
        dt_s,
        steps,
        seed: opts.seed,
        response_timeout: opts.firmware.response_timeout(),
    };
    let spans: Vec<f64> = (0..plant.outputs()).map(|i| plant.output_span(i)).collect();
    let reference = |t: f64, r: &mut [f64]| {
        for (i, (ri, span)) in r.iter_mut().zip(&spans).enumerate() {
            *ri = opts.reference.at(t, i, *span);
        }
    };
    let pacing = if opts.realtime {
        Pacing::Realtime
    } else {
        Pacing::AsFastAsPossible
    };
    let effects = spec.effects().describe();
    let units = spec.units();
    let case = match opts.faults {
        Some(r) => format!(
            "hil reference={} faults(drop={}, corrupt={}, duplicate={}, delay={})",
            opts.reference, r.drop, r.corrupt, r.duplicate, r.delay
        ),
        None => format!("hil reference={}", opts.reference),
    };
    let meta = RunMeta {
        plant: spec.name().into(),
        case,
        firmware: session.describe(),
        dt_s,
        seed: opts.seed,
        effects: effects.clone(),
        units: (units.0.into(), units.1.into()),
    };
    let cannot_write =
        |e: std::io::Error| anyhow::anyhow!("cannot write {}: {e}", opts.out.display());
    csv.start(&meta, plant.inputs(), plant.outputs())
        .map_err(cannot_write)?;
    let mut answered = AnsweredBits(vec![0; if log.is_some() { steps.div_ceil(64) } else { 0 }]);
    let mut period = 0;
    let mut write_error = None;
    let stats = session.run_paced(&controller, plant.as_mut(), &reference, &run, pacing, |s| {
        if s.answered {
            answered.set(period);
        }
        period += 1;
        if write_error.is_none() {
            write_error = csv.row(s).err();
        }
    })?;
    if let Some(e) = write_error {
        return Err(cannot_write(e));
    }
    csv.finish(&stats).map_err(cannot_write)?;
    let faults = log.and_then(|l| l.lock().ok().map(|l| l.clone()));
    let recovery_frames = faults.as_ref().map_or(0, |f| {
        fault_recovery_frames_by(steps, |k| answered.get(k), &f.seqs)
    });
    Ok(HilResult {
        stats,
        faults,
        recovery_frames,
        plant: spec.name(),
        effects,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn references_and_faults_parse_and_bad_ones_are_named() {
        assert_eq!(Reference::parse("none").unwrap(), Reference::None);
        let s = Reference::parse("sine:amplitude=2,frequency_hz=5").unwrap();
        assert!((s.at(0.05, 0, 8.0) - 4.0).abs() < 1e-12);
        assert!(
            (s.at(0.0, 1, 8.0) - 0.0).abs() < 1e-12,
            "second channel a quarter behind"
        );
        for (bad, says) in [
            ("zigzag", "unknown reference `zigzag`"),
            ("step:height=1", "no parameter `height`"),
            ("sine:amplitude=x", "not a number"),
        ] {
            let e = Reference::parse(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
        let f = parse_faults("drop=0.01,corrupt=0.02").unwrap();
        assert_eq!((f.drop, f.corrupt, f.duplicate), (0.01, 0.02, 0.0));
        assert!(parse_faults("drop=2").is_err());
        assert!(parse_faults("lose=0.1")
            .unwrap_err()
            .to_string()
            .contains("unknown fault"));
    }
}
