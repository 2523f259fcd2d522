//! Seed 4 study: the planing hull's trim under a stern interceptor (JSNAK 55(5), 2018).
//!
//! 1. The seed's 15 identification tests (steps of 20–100 %, sinusoids of 40 % and 50 % at
//!    10.41–6.00 rad/s) run open loop on the simulated hull (`hil-sim/plants/ship.toml`, the
//!    tank's gauges with one count of noise), through the firmware: its PID with `kp = 1` and
//!    the feedback channel left unconnected passes the planned stroke to the servo.
//! 2. The heave–pitch matrices are identified by least squares and by the GA on the seed's split
//!    ([`crate::identify::ship`]), the GA from random populations over physical ranges in
//!    [`GA_RUNS`] runs of their own seeds; the objective table (mean ± spread over the runs)
//!    stands beside the seed's.
//! 3. PID and sliding mode are designed on the identified pitch channel for the same dominant
//!    closed-loop poles, and hold trim at 3, 4 and 5 ° in still water (the seed's Table 10) and,
//!    as an extra, in regular head waves (the waves of `hil-sim/plants/ship_waves.toml`); a set
//!    point below the full-stroke trim is marked unreachable and not counted.
//! 4. Sim-to-real: an open-loop multisine on the hull with waves, rack play (backlash) and gauge
//!    noise, diagnosed against the identified pitch transfer function as nominal.
//!
//! Model structures. The hull simulator settles on the seed's static trim/sinkage map through
//! `x'' = −K·(x − x_s(δ)) − D·x'` with a rate-limited servo; linearised about a stroke it is the
//! identified structure of [`HeavePitch`] with a3 = a6 = 0 (no cross-rate terms) and
//! `b = K·∂x_s/∂δ`. The identification keeps the seed's ten free entries and fits them to the
//! simulator's runs; the servo's rate limit and the kinks of the static map are what the linear
//! model cannot hold.

use super::Study;
use crate::diagnose::data::Record;
use crate::diagnose::nominal::zoh_discretise;
use crate::diagnose::NominalSpec;
use crate::identify::excitation::{LineSelection, Multisine};
use crate::identify::ga::Ga;
use crate::identify::ship::{self, Experiment, GaStart, HeavePitch, ShipFit, ShipSearch};
use crate::plot::{Curve, Panel, PALETTE};
use anyhow::Context as _;
use indicatif::ProgressBar;
use plantlab_hil::plant::ship::ShipParams;
use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::record::RunMeta;
use plantlab_hil::runner::Sample;
use plantlab_hil::sensor::SensorModel;
use plantlab_hil::session::Session;
use plantlab_shared::params::{LoopIo, PidParams, SecondOrderModel, SlidingModeParams};
use plantlab_shared::ControllerConfig;

/// Control period of every run, in s (the seed's 100 Hz).
pub const DT_S: f64 = 0.01;

/// The calm-water hull.
const CALM_TOML: &str = include_str!("../../../hil-sim/plants/ship.toml");
/// The hull in regular head waves with play in the interceptor's rack and pinion.
const WAVES_TOML: &str = include_str!("../../../hil-sim/plants/ship_waves.toml");

/// Gauge noise of the tank runs: heave, in m (one 0.1 mm count).
const HEAVE_NOISE_M: f64 = 5e-4;
/// Gauge noise of the tank runs: pitch, in degrees (one 0.01° count).
const PITCH_NOISE_DEG: f64 = 0.05;

/// Operating stroke of the sinusoid tests, in %.
const SINE_CENTRE_PCT: f64 = 50.0;
/// One count of the unconnected feedback channel of an open-loop run, in %.
const OPEN_CHANNEL_LSB_PCT: f64 = 0.01;

/// The seed's objective table: (row, GA, least squares).
const PAPER_OBJECTIVE: [(&str, f64, f64); 3] = [
    ("training total", 0.2199, 0.8057),
    ("validation test 8", 0.0207, 0.0615),
    ("validation test 13", 0.0188, 0.0978),
];

/// The seed's steady-state trim table: (desired °, PID °, PID error %, SMC °, SMC error %).
const PAPER_TRIM: [(f64, f64, f64, f64, f64); 3] = [
    (3.0, 3.34, 11.3, 3.06, 2.0),
    (4.0, 4.49, 12.3, 4.13, 3.3),
    (5.0, 5.56, 11.2, 5.17, 3.4),
];

/// Closed-loop design on the identified pitch channel: the dominant pair both laws share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimDesign {
    /// Natural frequency of the dominant pair, as a multiple of the model's pitch frequency.
    pub frequency_ratio: f64,
    /// Damping ratio of the dominant pair.
    pub damping_ratio: f64,
    /// PID: the integral pole, as a multiple of the dominant frequency.
    pub integral_pole_ratio: f64,
    /// Sliding mode: the reaching pole |b|·K/φ inside the boundary layer, as a multiple of the
    /// dominant frequency.
    pub reaching_pole_ratio: f64,
    /// Sliding mode: switching gain K, in % of stroke.
    pub switching_gain_pct: f64,
    /// Time constant of both laws' derivative filters, in s.
    pub derivative_filter_s: f64,
}

impl TrimDesign {
    /// The design of this study.
    pub const STUDY: TrimDesign = TrimDesign {
        frequency_ratio: 1.0,
        damping_ratio: 0.9,
        integral_pole_ratio: 0.5,
        reaching_pole_ratio: 2.0,
        switching_gain_pct: 20.0,
        derivative_filter_s: 0.05,
    };
}

/// Steady state of one trim run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimMetrics {
    /// Mean trim over the steady-state window, in degrees.
    pub mean_deg: f64,
    /// |mean − desired| / desired, in %.
    pub error_pct: f64,
    /// Mean |trim − desired| over the window, in degrees.
    pub mean_abs_error_deg: f64,
    /// Share of the window the drive spends at full stroke (0–1).
    pub full_stroke_share: f64,
}

/// PID against sliding mode at one desired trim.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimRow {
    /// Desired trim, in degrees.
    pub desired_deg: f64,
    /// The PID run.
    pub pid: TrimMetrics,
    /// The sliding-mode run.
    pub smc: TrimMetrics,
    /// Whether the desired trim is within the interceptor's reach (at or above the hull's
    /// static trim at full stroke); an unreachable one is reported, not counted in the verdict.
    pub reachable: bool,
}

/// The study's key numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct ShipResults {
    /// GA vs least squares.
    pub identification: Identification,
    /// The simulated hull's static trim at full stroke, in degrees: the lowest trim the
    /// interceptor reaches.
    pub full_stroke_deg: f64,
    /// The trim table in still water (the seed's Table 10).
    pub trim_still: Vec<TrimRow>,
    /// The trim table in regular head waves (an extra).
    pub trim_waves: Vec<TrimRow>,
    /// The sim-to-real verdict.
    pub verdict: String,
}

/// Run the Seed 4 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    run_study(study).map(|_| ())
}

/// Run the Seed 4 study into `study` and return its key numbers.
pub fn run_study(study: &mut Study) -> anyhow::Result<ShipResults> {
    study.paragraph(
        "The seed tows a 1.5 m planing-hull model (19.78 kg, full scale 8 m) with a stern \
         interceptor (56.3 mm wide, 9.4 mm stroke, a servo on rack and pinion): it identifies a \
         linear heave–pitch model from 15 open-loop tests with a genetic algorithm and compares \
         it with least squares, then holds trim with PID and with sliding mode. Here the hull is \
         plantlab's simulator (`hil-sim/plants/ship.toml`: it settles on the seed's static \
         trim and sinkage map, with a servo covering the stroke in 0.2 s), sampled at 100 Hz; \
         every run goes through the firmware.",
    );
    let mut session = Session::open(&study.opts.firmware)?;
    let firmware = session.describe();
    study.note(&format!("firmware: {firmware}"));
    let mut rig = Rig {
        session: &mut session,
        firmware,
    };
    let (experiments, operating_pitch_rad) = identification_tests(study, &mut rig)?;
    let (identification, ga_models) = identify(study, &experiments)?;
    let design_model = design_on_best(study, &ga_models, operating_pitch_rad)?;
    let full_stroke_deg = Water::Calm.params()?.static_map(100.0)[1].to_degrees();
    let trim_still = trim_study(study, &mut rig, &design_model, Water::Calm)?;
    let trim_waves = trim_study(study, &mut rig, &design_model, Water::Waves)?;
    let verdict = sim_to_real(study, &mut rig, &design_model)?;
    fidelity(study);
    Ok(ShipResults {
        identification,
        full_stroke_deg,
        trim_still,
        trim_waves,
        verdict,
    })
}

/// The design model from the first of `models` (best first) whose pitch equation is a damped
/// oscillator; the report names it and the ones passed over.
fn design_on_best(
    study: &mut Study,
    models: &[(String, HeavePitch)],
    operating_pitch_rad: f64,
) -> anyhow::Result<SecondOrderModel> {
    let mut passed = Vec::new();
    for (name, model) in models {
        match pitch_design_model(model, operating_pitch_rad) {
            Ok(design) => {
                study.paragraph(&format!(
                    "The trim laws are designed on the GA model of lowest training total whose \
                     own pitch equation is a damped oscillator: {name}{}.",
                    if passed.is_empty() {
                        String::new()
                    } else {
                        format!(" (passed over: {})", passed.join("; "))
                    }
                ));
                return Ok(design);
            }
            Err(e) => passed.push(format!("{name}, {e}")),
        }
    }
    anyhow::bail!("no GA model gives a pitch design: {}", passed.join("; "))
}

/// The report's Fidelity table.
fn fidelity(study: &mut Study) {
    use super::Fidelity::{AsWritten, Missing, Substituted};
    study.fidelity(&[
        (
            "towing-tank hull (1.5 m model, interceptor on a servo)",
            Substituted,
            "plantlab's simulated hull on the seed's static trim/sinkage map (Tables 4–5)",
        ),
        (
            "15 identification tests (Table 3), split 8 training / 2 validation",
            AsWritten,
            "",
        ),
        (
            "model equation placing a1..a8, b1, b2",
            Substituted,
            "not legible: a coupled heave–pitch structure in which Table 7 gives a stable hull",
        ),
        (
            "GA operators (selection, crossover, mutation) from a random population",
            AsWritten,
            "over physical ranges of the entries",
        ),
        (
            "GA population and generations",
            Substituted,
            "not legible: seed 5's (200, 80)",
        ),
        (
            "least squares (Tables 8–9)",
            AsWritten,
            "equation error after a moving average",
        ),
        (
            "PID and SMC gains",
            Substituted,
            "not given: both designed for the same dominant closed-loop poles",
        ),
        ("trim at 3/4/5° in still water (Table 10)", AsWritten, ""),
        (
            "disturbance rejection in the tank (Figs. 16–21)",
            Substituted,
            "regular head waves on the simulated hull (an extra trim table)",
        ),
        (
            "trim and sinkage figures of the runs (Figs. 10–21)",
            Missing,
            "the steady-state table is compared, not the traces",
        ),
    ]);
}

/// The firmware session and its description, for the runs' metadata.
struct Rig<'a> {
    session: &'a mut Session,
    firmware: String,
}

impl Rig<'_> {
    /// Run `controller` on `plant` for `steps` periods following `reference`; write the CSV
    /// `name` with the run's `effects` named.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        study: &mut Study,
        name: &str,
        effects: &str,
        controller: &ControllerConfig,
        plant: &mut Wired,
        reference: &dyn Fn(f64, &mut [f64]),
        steps: usize,
    ) -> anyhow::Result<Vec<Sample>> {
        let (samples, stats) =
            study.hil_run(self.session, controller, plant, reference, DT_S, steps)?;
        anyhow::ensure!(
            stats.timeouts == 0,
            "{name}: the firmware missed {} of {} periods",
            stats.timeouts,
            stats.steps
        );
        let meta = RunMeta {
            plant: "ship".into(),
            case: format!("{name}: outputs {}", plant.channel_names()),
            firmware: self.firmware.clone(),
            dt_s: DT_S,
            seed: study.opts.seed,
            effects: effects.into(),
            units: ("%".into(), "rad, m".into()),
        };
        let ny = plant.outputs();
        study.run_csv(&format!("runs/{name}.csv"), meta, 1, ny, &samples, &stats)?;
        Ok(samples)
    }
}

/// The hull as the firmware sees it. Closed loop: channel 0 is pitch (what the laws hold),
/// channel 1 heave. Open loop: channel 0 is an unconnected feedback input that reads 0 (in %),
/// then pitch and heave.
struct Wired {
    hull: Box<dyn Plant + Send>,
    open_loop: bool,
}

impl Wired {
    /// The hull's output (0 heave, 1 pitch) behind channel `i`; `None` for the open input.
    fn source(&self, i: usize) -> Option<usize> {
        match (self.open_loop, i) {
            (true, 0) => None,
            (true, 1) | (false, 0) => Some(1),
            _ => Some(0),
        }
    }

    fn channel_names(&self) -> &'static str {
        if self.open_loop {
            "y0 unconnected feedback (0), y1 pitch, y2 heave"
        } else {
            "y0 pitch, y1 heave"
        }
    }
}

impl Plant for Wired {
    fn inputs(&self) -> usize {
        1
    }

    fn outputs(&self) -> usize {
        if self.open_loop {
            3
        } else {
            2
        }
    }

    fn input_limits(&self) -> (f64, f64) {
        self.hull.input_limits()
    }

    fn dac_lsb(&self) -> f64 {
        self.hull.dac_lsb()
    }

    fn sensor(&self, output: usize) -> SensorModel {
        match self.source(output) {
            Some(o) => self.hull.sensor(o),
            None => SensorModel {
                lsb: OPEN_CHANNEL_LSB_PCT,
                noise_rms: 0.0,
            },
        }
    }

    fn output_span(&self, output: usize) -> f64 {
        self.source(output)
            .map_or(100.0, |o| self.hull.output_span(o))
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        self.hull.advance(u, dt_s);
    }

    fn outputs_si(&self, y: &mut [f64]) {
        let mut hull = [0.0; 2];
        self.hull.outputs_si(&mut hull);
        for (i, slot) in y.iter_mut().enumerate().take(self.outputs()) {
            *slot = self.source(i).map_or(0.0, |o| hull[o]);
        }
    }
}

/// Which hull a run is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Water {
    /// Calm towing tank.
    Calm,
    /// Calm hull in the regular waves of `ship_waves.toml` (no rack play): the extra trim
    /// table's disturbance.
    Waves,
    /// `ship_waves.toml` as it is: waves and rack play.
    WavesAndPlay,
}

impl Water {
    fn params(self) -> anyhow::Result<ShipParams> {
        let parse = |text: &str, path: &str| -> anyhow::Result<ShipParams> {
            match PlantSpec::from_toml(text, path)? {
                PlantSpec::Ship(p) => Ok(p),
                other => anyhow::bail!("{path}: a `{}` plant, not a ship", other.name()),
            }
        };
        let mut p = match self {
            Water::Calm => parse(CALM_TOML, "hil-sim/plants/ship.toml")?,
            Water::WavesAndPlay => parse(WAVES_TOML, "hil-sim/plants/ship_waves.toml")?,
            Water::Waves => {
                let mut p = parse(CALM_TOML, "hil-sim/plants/ship.toml")?;
                p.waves = parse(WAVES_TOML, "hil-sim/plants/ship_waves.toml")?.waves;
                p
            }
        };
        p.heave_sensor.noise_rms = HEAVE_NOISE_M;
        p.pitch_sensor.noise_rms = PITCH_NOISE_DEG.to_radians();
        Ok(p)
    }

    /// The run's effects, for the CSV metadata and the report.
    fn describe(self) -> anyhow::Result<String> {
        let p = self.params()?;
        let mut parts = vec![format!(
            "gauge noise (heave {:.1} mm, pitch {:.2}° RMS)",
            HEAVE_NOISE_M * 1e3,
            PITCH_NOISE_DEG
        )];
        if let Some(w) = p.waves {
            parts.push(format!(
                "regular waves (heave {:.1} mm, pitch {:.2}° at {:.1} rad/s)",
                w.heave_amplitude_m * 1e3,
                w.pitch_amplitude_rad.to_degrees(),
                w.frequency_rad_s
            ));
        }
        if !p.effects.is_empty() {
            parts.push(p.effects.describe());
        }
        Ok(parts.join(", "))
    }

    fn hull(self, open_loop: bool) -> anyhow::Result<Wired> {
        let hull = PlantSpec::Ship(self.params()?).build()?;
        Ok(Wired { hull, open_loop })
    }
}

/// The firmware's PID as a pass-through: with its feedback channel unconnected (reading 0),
/// `u = 1·(r − 0)` is the planned stroke.
fn pass_through(dac_lsb_pct: f64) -> ControllerConfig {
    ControllerConfig::Pid(PidParams {
        io: interceptor_io(OPEN_CHANNEL_LSB_PCT, dac_lsb_pct),
        kp: 1.0,
        ki_per_s: 0.0,
        kd_s: 0.0,
        derivative_filter_s: 0.0,
    })
}

/// The interceptor's loop: 100 Hz, 0–100 % of stroke, retracted in failsafe.
fn interceptor_io(sensor_lsb: f64, dac_lsb_pct: f64) -> LoopIo {
    LoopIo {
        dt_s: DT_S as f32,
        sensor_lsb: sensor_lsb as f32,
        dac_lsb: dac_lsb_pct as f32,
        u_min: 0.0,
        u_max: 100.0,
        u_safe: 0.0,
    }
}

/// Lengths of the study's runs, in s.
struct Durations {
    /// Settling at the operating stroke before a sinusoid (or at 0 % before a step).
    settle_s: f64,
    /// A step test after the step.
    step_s: f64,
    /// A sinusoid test.
    sine_s: f64,
    /// A trim run.
    trim_s: f64,
    /// The steady-state window at the end of a trim run.
    steady_s: f64,
    /// One multisine period of the sim-to-real run (samples) and the periods recorded.
    multisine: (usize, usize),
}

impl Durations {
    fn of(study: &Study) -> Durations {
        if study.is_short() {
            Durations {
                settle_s: 3.0,
                step_s: 3.0,
                sine_s: 4.0,
                trim_s: 8.0,
                steady_s: 3.0,
                multisine: (1024, 2),
            }
        } else {
            Durations {
                settle_s: 4.0,
                step_s: 6.0,
                sine_s: 10.0,
                trim_s: 20.0,
                steady_s: 5.0,
                multisine: (2048, 3),
            }
        }
    }
}

fn steps_of(seconds: f64) -> usize {
    (seconds / DT_S).round() as usize
}

/// Samples at the end of the settling that give the operating point.
const BASE_SAMPLES: usize = 50;

/// The 15 tests on the calm hull, as experiments about their operating points (stroke as a
/// fraction, heave m, pitch rad), and the mean pitch at the sinusoids' operating stroke (rad).
fn identification_tests(
    study: &mut Study,
    rig: &mut Rig,
) -> anyhow::Result<(Vec<Experiment>, f64)> {
    let d = Durations::of(study);
    let water = Water::Calm;
    let effects = water.describe()?;
    study.section("Identification tests on the hull");
    study.paragraph(&format!(
        "The seed's plan: tests 1–5 step the interceptor from 0 to 20, 40, 60, 80 and 100 % \
         ({:.0} s at 0 %, then {:.0} s); tests 6–15 are sinusoids of 40 % (6–10) and 50 % \
         (11–15) at 10.41, 9.18, 8.25, 6.91 and 6.00 rad/s about {SINE_CENTRE_PCT:.0} % \
         ({:.0} s of settling, then {:.0} s). Open loop: the firmware's PID with `kp = 1` and \
         its feedback channel unconnected passes the planned stroke to the servo. The hull is \
         in calm water with {effects}. The 50 % sinusoid at 10.41 rad/s asks 520 %/s of a \
         500 %/s servo. CSV: `runs/test_NN.csv`.",
        d.settle_s, d.step_s, d.settle_s, d.sine_s
    ));
    let mut experiments = Vec::new();
    let mut operating_pitch = Vec::new();
    for test in 1..=15 {
        let (lead, length) = if test <= 5 {
            (steps_of(d.settle_s), steps_of(d.step_s))
        } else {
            (steps_of(d.settle_s), steps_of(d.sine_s))
        };
        let plan = ship::plan_input(test, length as f64 * DT_S, DT_S)
            .with_context(|| format!("test {test} is not in the seed's plan"))?;
        let (before, centre) = if test <= 5 {
            (0.0, 0.0)
        } else {
            (SINE_CENTRE_PCT, SINE_CENTRE_PCT)
        };
        let reference = |t: f64, r: &mut [f64]| {
            let k = (t / DT_S).round() as usize;
            r[0] = match k.checked_sub(lead) {
                Some(i) => centre + 100.0 * plan.get(i).copied().unwrap_or(0.0),
                None => before,
            };
        };
        let mut hull = water.hull(true)?;
        let controller = pass_through(hull.dac_lsb());
        let name = format!("test_{test:02}");
        let samples = rig.run(
            study,
            &name,
            &effects,
            &controller,
            &mut hull,
            &reference,
            lead + length,
        )?;
        let base = &samples[lead - BASE_SAMPLES..lead];
        let mean = |f: &dyn Fn(&Sample) -> f64| base.iter().map(f).sum::<f64>() / base.len() as f64;
        let (u0, pitch0, heave0) = (mean(&|s| s.u[0]), mean(&|s| s.y[1]), mean(&|s| s.y[2]));
        if test > 5 {
            operating_pitch.push(pitch0);
        }
        let run = &samples[lead..];
        experiments.push(Experiment {
            test,
            u: run.iter().map(|s| (s.u[0] - u0) / 100.0).collect(),
            heave: run.iter().map(|s| s.y[2] - heave0).collect(),
            pitch: run.iter().map(|s| s.y[1] - pitch0).collect(),
        });
    }
    study.note("15 identification tests recorded");
    let pitch0 = operating_pitch.iter().sum::<f64>() / operating_pitch.len() as f64;
    Ok((experiments, pitch0))
}

/// The plant's own linearisation at the sinusoids' operating stroke, in the identified
/// structure (a3 = a6 = 0; b from the static map's slope between its table points).
fn hull_linearisation(p: &ShipParams) -> HeavePitch {
    let (wh, wp) = (p.heave_frequency_rad_s, p.pitch_frequency_rad_s);
    let (k0, k1, k2) = (wh * wh, p.coupling * wh * wp, wp * wp);
    let [z_lo, t_lo] = p.static_map(SINE_CENTRE_PCT - 1.0);
    let [z_hi, t_hi] = p.static_map(SINE_CENTRE_PCT + 1.0);
    // Per unit stroke (fraction): the 2 % span is 0.02.
    let (gz, gt) = ((z_hi - z_lo) / 0.02, (t_hi - t_lo) / 0.02);
    HeavePitch {
        a: [
            -k0,
            -2.0 * p.heave_damping_ratio * wh,
            0.0,
            -k1,
            -k1,
            0.0,
            -2.0 * p.pitch_damping_ratio * wp,
            -k2,
        ],
        b: [k0 * gz + k1 * gt, k1 * gz + k2 * gt],
    }
}

/// GA runs from a random population, each with its own seed, in the full study (the short one
/// makes 3): the spread over seeds is what the comparison with least squares must beat.
pub const GA_RUNS: usize = 5;

/// GA runs of `study`.
fn ga_runs(study: &Study) -> usize {
    if study.is_short() {
        3
    } else {
        GA_RUNS
    }
}

/// The objectives of one model on the seed's split.
#[derive(Debug, Clone, PartialEq)]
pub struct Objectives {
    /// Total over the training tests 6, 7, 9, 10, 11, 12, 14, 15.
    pub training_total: f64,
    /// Per validation test: (test, objective).
    pub validation: Vec<(usize, f64)>,
    /// Total over the step tests 1–5, used in no fit.
    pub steps_total: f64,
}

/// One GA run from a random population over the physical bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct GaRun {
    /// The run's seed.
    pub seed: u64,
    /// Cost evaluations spent.
    pub evaluations: usize,
    /// Its model's objectives.
    pub objectives: Objectives,
}

/// Every identification of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// Least squares (the same for every run: it has no random choice).
    pub least_squares: Objectives,
    /// The GA from random populations over the physical bounds, one per seed.
    pub ga_random: Vec<GaRun>,
    /// The GA refining least squares (its box ±20 % about it, started from it): an extra.
    pub ga_refined: Objectives,
}

/// The objectives of `model` on `experiments`, split as the seed does.
fn objectives(model: &HeavePitch, experiments: &[Experiment]) -> Objectives {
    let total = |tests: &[usize]| -> f64 {
        experiments
            .iter()
            .filter(|e| tests.contains(&e.test))
            .map(|e| model.objective(e, DT_S))
            .sum()
    };
    Objectives {
        training_total: total(&ship::TRAINING),
        validation: ship::VALIDATION.iter().map(|&t| (t, total(&[t]))).collect(),
        steps_total: total(&[1, 2, 3, 4, 5]),
    }
}

/// `mean ± spread (min–max)` of `values`, four decimals.
fn spread_cell(values: &[f64]) -> String {
    let (mean, spread) = super::mean_and_spread(values);
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    format!("{mean:.4} ± {spread:.4} ({lo:.4}–{hi:.4})")
}

/// GA vs least squares on the seed's split; tables, the identified TOML and the validation plot.
/// Returns every identification and the GA models (random-start runs and the refinement, each
/// named), lowest training total first: the seed designs its trim laws on its GA model.
fn identify(
    study: &mut Study,
    experiments: &[Experiment],
) -> anyhow::Result<(Identification, Vec<(String, HeavePitch)>)> {
    let pick = |tests: &[usize]| -> Vec<Experiment> {
        experiments
            .iter()
            .filter(|e| tests.contains(&e.test))
            .cloned()
            .collect()
    };
    let (training, validation) = (pick(&ship::TRAINING), pick(&ship::VALIDATION));
    // Seed 5's GA sizes and operators (seed 4 names the operators; its sizes are not legible),
    // the same in both studies (the short one has shorter records).
    let ga = Ga {
        seed: study.opts.seed,
        ..Ga::default()
    };
    let smoothing = 5;
    let runs = ga_runs(study);
    study.note(&format!(
        "identifying: least squares, then {runs} GA runs from random populations"
    ));
    let mut fits: Vec<(GaRun, ShipFit)> = Vec::new();
    for run in 0..runs as u64 {
        let search = ShipSearch {
            ga: Ga {
                seed: ga.seed + run,
                ..ga.clone()
            },
            start: GaStart::Physical,
            smoothing,
        };
        let fit = ship::identify(
            &training,
            &validation,
            DT_S,
            &search,
            &ProgressBar::hidden(),
        )?;
        let run = GaRun {
            seed: search.ga.seed,
            evaluations: fit.optimum.evaluations,
            objectives: objectives(&fit.ga, experiments),
        };
        fits.push((run, fit));
    }
    // The extra: the GA as a refinement of least squares, mutations of 2 % of its smaller box.
    let refined = ship::identify(
        &training,
        &validation,
        DT_S,
        &ShipSearch {
            ga: Ga {
                mutation_sigma: 0.02,
                ..ga.clone()
            },
            start: GaStart::AroundLeastSquares { spread: 0.2 },
            smoothing,
        },
        &ProgressBar::hidden(),
    )?;
    let least_squares = refined.least_squares;
    let best = fits
        .iter()
        .min_by(|a, b| {
            a.0.objectives
                .training_total
                .total_cmp(&b.0.objectives.training_total)
        })
        .map(|(_, fit)| fit.clone())
        .context("no GA run")?;
    let result = Identification {
        least_squares: objectives(&least_squares, experiments),
        ga_random: fits.iter().map(|(run, _)| run.clone()).collect(),
        ga_refined: objectives(&refined.ga, experiments),
    };

    study.section("GA vs least squares (the seed's objective table)");
    let bounds = ship::physical_bounds();
    let half: Vec<String> = ship::NAMES
        .iter()
        .zip(&bounds.hi)
        .map(|(n, h)| format!("{n} ±{h:.0}"))
        .collect();
    study.paragraph(&format!(
        "Objective per test: the heave and pitch mean squared simulation errors, each divided by \
         the measured signal's mean square, summed (the seed's). Least squares is the equation \
         error of central differences after a 5-sample moving average twice. The GA minimises the \
         training total from a random initial population over physical ranges, nothing taken \
         from least squares: natural frequencies up to {:.0} rad/s, a lever arm of {} m between \
         heave and pitch, static shifts up to {} m or rad per full stroke ({}; the seed's Table 7 \
         lies inside). Its sizes: population {}, {} generations, pc {}, pm {}, Gaussian mutation \
         of {} of the box, {} elite — seed 5's, since seed 4 names its operators (selection, \
         crossover, mutation) but its population and generations are not legible. {} runs, \
         seeds {}–{}, {} evaluations each; the table gives mean ± standard deviation (min–max) \
         over the runs. Extra, not the seed's method: the GA refining least squares (box ±20 % of \
         (|least squares| + 1) about it, least squares among its first individuals, mutations of \
         2 % of the box): with elitism it cannot end worse than least squares on training.",
        ship::MAX_FREQUENCY_RAD_S,
        ship::LEVER_ARM_M,
        ship::MAX_STATIC_SHIFT,
        half.join(", "),
        ga.population,
        ga.generations,
        ga.crossover_prob,
        ga.mutation_prob,
        ga.mutation_sigma,
        ga.elite,
        runs,
        ga.seed,
        ga.seed + runs as u64 - 1,
        fits[0].0.evaluations,
    ));
    let runs = &result.ga_random;
    let column = |f: &dyn Fn(&Objectives) -> f64| -> Vec<f64> {
        runs.iter().map(|r| f(&r.objectives)).collect()
    };
    let ls = &result.least_squares;
    let mut rows = vec![vec![
        "training total (tests 6, 7, 9, 10, 11, 12, 14, 15)".to_string(),
        spread_cell(&column(&|o| o.training_total)),
        format!("{:.4}", ls.training_total),
        format!("{:.4}", result.ga_refined.training_total),
        format!("{:.4}", PAPER_OBJECTIVE[0].1),
        format!("{:.4}", PAPER_OBJECTIVE[0].2),
    ]];
    for (i, &(test, l)) in ls.validation.iter().enumerate() {
        let paper = PAPER_OBJECTIVE[1 + i];
        rows.push(vec![
            format!("validation test {test}"),
            spread_cell(&column(&|o| o.validation[i].1)),
            format!("{l:.4}"),
            format!("{:.4}", result.ga_refined.validation[i].1),
            format!("{:.4}", paper.1),
            format!("{:.4}", paper.2),
        ]);
    }
    rows.push(vec![
        "step tests 1–5 (in no fit)".into(),
        spread_cell(&column(&|o| o.steps_total)),
        format!("{:.4}", ls.steps_total),
        format!("{:.4}", result.ga_refined.steps_total),
        "—".into(),
        "—".into(),
    ]);
    study.table(
        &[
            "objective",
            "GA from random (the seed's method)",
            "least squares",
            "GA refining least squares (extra)",
            "paper GA",
            "paper least squares",
        ],
        &rows,
    );
    study.paragraph(
        "The seed's numbers are on its towing-tank records; plantlab's on the simulated hull, \
         so the order and the ratio compare, not the values. The step tests start from the \
         retracted interceptor, far from the sinusoids' operating stroke: the static map's \
         slope differs there, which a linear model about 50 % cannot follow.",
    );
    let beats = |o: &Objectives| {
        o.validation
            .iter()
            .zip(&ls.validation)
            .all(|(g, l)| g.1 < l.1)
    };
    let winners = runs.iter().filter(|r| beats(&r.objectives)).count();
    let (ratio, ratio_spread) =
        super::mean_and_spread(&column(&|o| o.training_total / ls.training_total));
    study.paragraph(&format!(
        "The seed's claim, the GA model better than least squares on both validation tests: {} \
         (the GA from random lower on both in {winners} of {} runs; training total GA/LS {:.3} ± \
         {:.3}, the seed's {:.3}). The GA refining least squares is lower on both validation \
         tests: {}.",
        match winners {
            0 => "not reproduced",
            n if n == runs.len() => "holds",
            _ => "holds in some runs only",
        },
        runs.len(),
        ratio,
        ratio_spread,
        PAPER_OBJECTIVE[0].1 / PAPER_OBJECTIVE[0].2,
        if beats(&result.ga_refined) {
            "yes"
        } else {
            "no"
        },
    ));
    let fit = best;

    let calm = Water::Calm.params()?;
    let linear = hull_linearisation(&calm);
    let entry =
        |m: &HeavePitch| -> Vec<String> { m.to_vec().iter().map(|v| format!("{v:.3}")).collect() };
    let mut rows = Vec::new();
    for (name, values) in [
        (
            "GA (the random-start run of lowest training total)",
            entry(&fit.ga),
        ),
        ("least squares", entry(&fit.least_squares)),
        ("hull simulator linearised at 50 %", entry(&linear)),
        ("paper, Table 7", entry(&HeavePitch::seed4())),
    ] {
        let mut row = vec![name.to_string()];
        row.extend(values);
        rows.push(row);
    }
    study.paragraph(
        "The identified entries, in the structure `z'' = a1·z + a2·z' + a3·θ' + a4·θ + b1·u`, \
         `θ'' = a5·z + a6·z' + a7·θ' + a8·θ + b2·u` (z heave m, θ pitch rad, u stroke as a \
         fraction, deviations from the operating point). The simulator, linearised, is this \
         structure with a3 = a6 = 0; the seed's Table 7 places its entries by an equation that \
         is not legible, so its row is shown, not compared.",
    );
    let mut header = vec!["model"];
    header.extend(ship::NAMES);
    study.table(&header, &rows);

    let mut toml = fit.ga.to_toml()?;
    toml.insert_str(
        0,
        &format!(
            "# Seed-4 heave–pitch model identified by the GA from the simulated hull's tests 6, 7,\n\
             # 9, 10, 11, 12, 14, 15 (deviations from {SINE_CENTRE_PCT} % stroke; u fraction, z m, θ rad).\n"
        ),
    );
    study.write_file("identified_heave_pitch.toml", toml.as_bytes())?;
    let (num, den) = fit.ga.transfer_function(1);
    let tf = format!(
        "# Pitch (rad) per unit stroke (fraction) of the GA model, about {SINE_CENTRE_PCT} % stroke.\n\
         kind = \"transfer_function\"\nnum = {num:?}\nden = {den:?}\n"
    );
    study.write_file("identified_pitch_tf.toml", tf.as_bytes())?;
    study.paragraph(
        "Identified model: `identified_heave_pitch.toml` (the GA's entries) and \
         `identified_pitch_tf.toml` (its pitch channel as a continuous transfer function, the \
         design's `transfer_function` kind).",
    );

    if let Some(test8) = validation.iter().find(|e| e.test == 8) {
        let t = |k: usize| k as f64 * DT_S;
        let (ga, ls) = (
            fit.ga.simulate(&test8.u, DT_S),
            fit.least_squares.simulate(&test8.u, DT_S),
        );
        // `output`: 0 heave, 1 pitch (the order of `simulate`'s pair).
        let curves = |output: usize, measured: &[f64], scale: f64| {
            let pick = |m: &(Vec<f64>, Vec<f64>)| {
                if output == 0 {
                    m.0.clone()
                } else {
                    m.1.clone()
                }
            };
            let line = |label: &str, color, v: &[f64]| Curve {
                label: label.into(),
                color,
                points: v
                    .iter()
                    .enumerate()
                    .map(|(k, x)| (t(k), scale * x))
                    .collect(),
            };
            vec![
                line("measured", PALETTE[0], measured),
                line("GA", PALETTE[2], &pick(&ga)),
                line("least squares", PALETTE[1], &pick(&ls)),
            ]
        };
        study.plot(
            "validation_test_8.svg",
            "Validation test 8 (40 % at 8.25 rad/s): measured vs both models",
            &[
                Panel {
                    title: "pitch about the operating trim".into(),
                    x_label: "t (s)".into(),
                    y_label: "pitch (°)".into(),
                    curves: curves(1, &test8.pitch, 1f64.to_degrees()),
                },
                Panel {
                    title: "heave about the operating sinkage".into(),
                    x_label: "t (s)".into(),
                    y_label: "heave (mm)".into(),
                    curves: curves(0, &test8.heave, 1e3),
                },
            ],
        )?;
    }
    let mut models: Vec<(f64, String, HeavePitch)> = fits
        .iter()
        .map(|(run, fit)| {
            (
                run.objectives.training_total,
                format!("the GA run from random of seed {}", run.seed),
                fit.ga,
            )
        })
        .chain(std::iter::once((
            result.ga_refined.training_total,
            "the GA refining least squares".to_string(),
            refined.ga,
        )))
        .collect();
    models.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok((
        result,
        models.into_iter().map(|(_, name, m)| (name, m)).collect(),
    ))
}

/// The second-order pitch model both laws are designed on: `θ'' = −a0·θ − a1·θ' + b·u + c`
/// (u in %, θ in rad), from the identified model's own pitch terms, with b set so that the
/// static gain is the full model's (the heave coupling folded in), and c so that the model
/// rests at the measured operating trim at the operating stroke.
fn pitch_design_model(
    model: &HeavePitch,
    operating_pitch_rad: f64,
) -> anyhow::Result<SecondOrderModel> {
    let (a0, a1) = (-model.a[7], -model.a[6]);
    anyhow::ensure!(
        a0 > 0.0 && a1 > 0.0,
        "the identified pitch equation is not a damped oscillator (a8 = {}, a7 = {}): no design",
        model.a[7],
        model.a[6]
    );
    let gains = model
        .static_gains()
        .context("the identified model has no static gain")?;
    let b = a0 * gains[1] / 100.0;
    anyhow::ensure!(
        b != 0.0 && b.is_finite(),
        "the identified stroke has no effect on pitch"
    );
    Ok(SecondOrderModel {
        a0_per_s2: a0 as f32,
        a1_per_s: a1 as f32,
        b: b as f32,
        c: (a0 * operating_pitch_rad - b * SINE_CENTRE_PCT) as f32,
    })
}

/// The design model's pitch per unit stroke (fraction) as continuous `(num, den)`.
fn design_transfer_function(m: &SecondOrderModel) -> (Vec<f64>, Vec<f64>) {
    (
        vec![100.0 * m.b as f64],
        vec![1.0, m.a1_per_s as f64, m.a0_per_s2 as f64],
    )
}

/// PID and sliding mode on `model` for the dominant pair of `design`.
fn design_laws(
    model: &SecondOrderModel,
    design: &TrimDesign,
    sensor_lsb_rad: f64,
    dac_lsb_pct: f64,
) -> anyhow::Result<(PidParams, SlidingModeParams)> {
    let (a0, a1, b) = (
        model.a0_per_s2 as f64,
        model.a1_per_s as f64,
        model.b as f64,
    );
    let w = design.frequency_ratio * a0.sqrt();
    let zeta = design.damping_ratio;
    let p = design.integral_pole_ratio * w;
    // (s + p)(s² + 2ζω s + ω²) = s³ + (a1 + b·kd) s² + (a0 + b·kp) s + b·ki.
    let kd = (p + 2.0 * zeta * w - a1) / b;
    let kp = (w * w + 2.0 * zeta * w * p - a0) / b;
    let ki = p * w * w / b;
    let io = interceptor_io(sensor_lsb_rad, dac_lsb_pct);
    let pid = PidParams {
        io,
        kp: kp as f32,
        ki_per_s: ki as f32,
        kd_s: kd as f32,
        derivative_filter_s: design.derivative_filter_s as f32,
    };
    pid.validate().map_err(|e| {
        anyhow::anyhow!(
            "the PID for ω = {w:.2} rad/s, ζ = {zeta} needs gains of mixed sign ({e}): raise the \
             frequency ratio"
        )
    })?;
    let k = design.switching_gain_pct;
    let smc = SlidingModeParams {
        io,
        lambda_per_s: (2.0 * zeta * w) as f32,
        lambda_i_per_s2: (w * w) as f32,
        k: k as f32,
        boundary_layer: (b.abs() * k / (design.reaching_pole_ratio * w)) as f32,
        model: *model,
        derivative_filter_s: design.derivative_filter_s as f32,
    };
    smc.validate()
        .map_err(|e| anyhow::anyhow!("sliding-mode design: {e}"))?;
    Ok((pid, smc))
}

/// Samples of the steady-state window: `seconds` rounded up to whole wave periods (so that the
/// waves leave the mean alone).
fn steady_window(water: &Water, seconds: f64) -> anyhow::Result<usize> {
    let period_s = match water.params()?.waves {
        Some(w) if w.frequency_rad_s > 0.0 => std::f64::consts::TAU / w.frequency_rad_s,
        _ => return Ok(steps_of(seconds)),
    };
    Ok(steps_of((seconds / period_s).ceil() * period_s))
}

/// Steady state of a trim run (channel 0 pitch, rad; drive in %) over its last `window`
/// samples; the drive counts as at full stroke within one DAC count `dac_lsb_pct` of 100 %.
fn steady_state(run: &[Sample], window: usize, desired_deg: f64, dac_lsb_pct: f64) -> TrimMetrics {
    let tail = &run[run.len().saturating_sub(window)..];
    let n = tail.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Sample) -> f64| tail.iter().map(f).sum::<f64>() / n;
    let mean_deg = mean(&|s| s.y[0].to_degrees());
    TrimMetrics {
        mean_deg,
        error_pct: 100.0 * (mean_deg - desired_deg).abs() / desired_deg,
        mean_abs_error_deg: mean(&|s| (s.y[0].to_degrees() - desired_deg).abs()),
        full_stroke_share: mean(&|s| f64::from(u8::from(s.u[0] >= 100.0 - dac_lsb_pct))),
    }
}

/// PID vs sliding mode holding trim at 3, 4 and 5 ° in `water` (calm: the seed's Table 10;
/// waves: an extra).
fn trim_study(
    study: &mut Study,
    rig: &mut Rig,
    second_order: &SecondOrderModel,
    water: Water,
) -> anyhow::Result<Vec<TrimRow>> {
    let d = Durations::of(study);
    let effects = water.describe()?;
    let hull = water.hull(false)?;
    let (lsb, dac) = (hull.sensor(0).lsb, hull.dac_lsb());
    let design = TrimDesign::STUDY;
    let (pid, smc) = design_laws(second_order, &design, lsb, dac)?;
    let calm = water.params()?;
    let [retracted_deg, full_stroke_deg] =
        [0.0, 100.0].map(|pct| calm.static_map(pct)[1].to_degrees());
    let operating_pitch_rad = (second_order.c as f64 + second_order.b as f64 * SINE_CENTRE_PCT)
        / second_order.a0_per_s2 as f64;
    let (title, tag) = match water {
        Water::Calm => (
            "Trim control in still water: PID vs sliding mode (the seed's Table 10)",
            "still",
        ),
        _ => (
            "Trim control in regular head waves: PID vs sliding mode (an extra)",
            "waves",
        ),
    };
    study.section(title);
    if water == Water::Calm {
        study.paragraph(&format!(
            "Both laws act on the GA model's pitch channel reduced to `θ'' = −a0·θ − a1·θ' + b·u + c` \
             (a0 = {:.2} 1/s², a1 = {:.3} 1/s from a8 and a7; b = {:.3e} rad/s² per % so that the \
             static gain is the full model's; c = {:.4} rad/s² so that it rests at the measured \
             {:.2}° at {SINE_CENTRE_PCT} %). Both are designed for the same dominant pair, ω = {:.2} \
             rad/s at ζ = {}: the PID places its third (integral) pole at {:.2} rad/s — reverse \
             acting, since more stroke lowers the trim: kp = {:.1} %/°, ki = {:.1} %/(°·s), kd = \
             {:.2} %·s/°; the sliding surface `s = ė + λe + λi∫e` has λ = {:.2} 1/s, λi = {:.2} \
             1/s², the switching gain K = {} % and the boundary layer φ = {:.4} rad/s put the \
             reaching pole at {:.1} rad/s. Derivatives filtered over {} s in both. The seed's \
             Table 10 is in still water; the same laws in regular head waves follow as an extra.",
            second_order.a0_per_s2,
            second_order.a1_per_s,
            second_order.b,
            second_order.c,
            operating_pitch_rad.to_degrees(),
            design.frequency_ratio * (second_order.a0_per_s2 as f64).sqrt(),
            design.damping_ratio,
            design.integral_pole_ratio
                * design.frequency_ratio
                * (second_order.a0_per_s2 as f64).sqrt(),
            pid.kp as f64 / 1f64.to_degrees(),
            pid.ki_per_s as f64 / 1f64.to_degrees(),
            pid.kd_s as f64 / 1f64.to_degrees(),
            smc.lambda_per_s,
            smc.lambda_i_per_s2,
            smc.k,
            smc.boundary_layer,
            design.reaching_pole_ratio
                * design.frequency_ratio
                * (second_order.a0_per_s2 as f64).sqrt(),
            design.derivative_filter_s
        ));
    }
    study.paragraph(&format!(
        "Each run starts from the retracted interceptor ({:.2}°) and asks the desired trim from \
         t = 0 for {:.0} s; the hull has {effects}. Steady state: the last {:.2} s{}. The \
         simulated hull's static trim at full stroke is {:.2}°: a desired trim below it is out \
         of the interceptor's reach, marked unreachable and left out of the verdict.",
        retracted_deg,
        d.trim_s,
        steady_window(&water, d.steady_s)? as f64 * DT_S,
        if water == Water::Calm {
            ""
        } else {
            " (whole wave periods)"
        },
        full_stroke_deg
    ));
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    for desired_deg in [3.0, 4.0, 5.0] {
        let reference = |_t: f64, r: &mut [f64]| r[0] = f64::to_radians(desired_deg);
        let mut runs = Vec::new();
        for (law, controller) in [
            ("pid", ControllerConfig::Pid(pid)),
            ("smc", ControllerConfig::SlidingMode(smc)),
        ] {
            let mut hull = water.hull(false)?;
            let name = format!("trim_{tag}_{law}_{desired_deg:.0}deg");
            let samples = rig.run(
                study,
                &name,
                &effects,
                &controller,
                &mut hull,
                &reference,
                steps_of(d.trim_s),
            )?;
            runs.push(samples);
        }
        let window = steady_window(&water, d.steady_s)?;
        let row = TrimRow {
            desired_deg,
            pid: steady_state(&runs[0], window, desired_deg, dac),
            smc: steady_state(&runs[1], window, desired_deg, dac),
            reachable: desired_deg >= full_stroke_deg,
        };
        study.note(&format!(
            "trim {desired_deg}° ({tag}): PID {:.3}° ({:.2} %), SMC {:.3}° ({:.2} %)",
            row.pid.mean_deg, row.pid.error_pct, row.smc.mean_deg, row.smc.error_pct
        ));
        rows.push(row);
        let line = |label: &str, color, s: &[Sample], f: &dyn Fn(&Sample) -> f64| Curve {
            label: label.into(),
            color,
            points: s.iter().map(|s| (s.t, f(s))).collect(),
        };
        let pitch_deg = |s: &Sample| s.y[0].to_degrees();
        panels.push(Panel {
            title: format!("trim, desired {desired_deg:.0}°"),
            x_label: "t (s)".into(),
            y_label: "trim (°)".into(),
            curves: vec![
                line("desired", PALETTE[0], &runs[0], &|s| s.r[0].to_degrees()),
                line("PID", PALETTE[1], &runs[0], &pitch_deg),
                line("SMC", PALETTE[2], &runs[1], &pitch_deg),
            ],
        });
        panels.push(Panel {
            title: format!("interceptor stroke, desired {desired_deg:.0}°"),
            x_label: "t (s)".into(),
            y_label: "stroke (%)".into(),
            curves: vec![
                line("PID", PALETTE[1], &runs[0], &|s| s.u[0]),
                line("SMC", PALETTE[2], &runs[1], &|s| s.u[0]),
            ],
        });
    }
    let table: Vec<Vec<String>> = rows
        .iter()
        .zip(PAPER_TRIM)
        .map(|(r, (_, pp, pe, sp, se))| {
            let desired = if r.reachable {
                format!("{:.0}°", r.desired_deg)
            } else {
                format!("{:.0}° (unreachable)", r.desired_deg)
            };
            let paper = |trim: f64, error: f64| match water {
                Water::Calm => format!("{trim:.2}° ({error:.1} %)"),
                _ => "—".into(),
            };
            vec![
                desired,
                format!("{:.3}° ({:.2} %)", r.pid.mean_deg, r.pid.error_pct),
                format!("{:.3}° ({:.2} %)", r.smc.mean_deg, r.smc.error_pct),
                format!("{:.3}°", r.pid.mean_abs_error_deg),
                format!("{:.3}°", r.smc.mean_abs_error_deg),
                format!(
                    "{:.0} / {:.0} %",
                    100.0 * r.pid.full_stroke_share,
                    100.0 * r.smc.full_stroke_share
                ),
                paper(pp, pe),
                paper(sp, se),
            ]
        })
        .collect();
    study.table(
        &[
            "desired",
            "PID steady trim (error)",
            "SMC steady trim (error)",
            "PID mean |error|",
            "SMC mean |error|",
            "full stroke PID / SMC",
            "paper PID",
            "paper SMC",
        ],
        &table,
    );
    study.paragraph(&format!(
        "Steady trim: the mean over the window, its error relative to the desired trim (the \
         seed's figure); mean |error|: the noise's (and waves') share included; full stroke: the \
         share of the window the drive is saturated. CSV: \
         `runs/trim_{tag}_{{pid,smc}}_{{3,4,5}}deg.csv` (y0 pitch, rad)."
    ));
    study.paragraph(&trim_verdict(&rows, full_stroke_deg));
    study.plot(
        &format!("trim_{tag}_pid_smc.svg"),
        &format!("Trim to 3, 4 and 5° ({tag}): PID vs SMC"),
        &panels,
    )?;
    Ok(rows)
}

/// The seed's claim on the trim table — sliding mode's steady-state error below PID's — judged
/// row by row over the reachable set points; `full_stroke_deg` is the hull's static trim at full
/// stroke (the reach).
fn trim_verdict(rows: &[TrimRow], full_stroke_deg: f64) -> String {
    let list = |pick: &dyn Fn(&TrimRow) -> bool| -> String {
        let v: Vec<String> = rows
            .iter()
            .filter(|r| r.reachable && pick(r))
            .map(|r| format!("{:.0}°", r.desired_deg))
            .collect();
        v.join(", ")
    };
    let (holds, fails) = (
        list(&|r| r.smc.error_pct < r.pid.error_pct),
        list(&|r| r.smc.error_pct >= r.pid.error_pct),
    );
    let mut text = String::from(
        "The seed's claim, sliding mode's steady-state trim error below PID's (reachable set \
         points): ",
    );
    text.push_str(&match (holds.is_empty(), fails.is_empty()) {
        (true, true) => "no reachable set point.".to_string(),
        (false, true) => format!("holds at every reachable trim ({holds})."),
        (true, false) => format!("not reproduced ({fails})."),
        (false, false) => format!("holds at {holds}; not reproduced at {fails}."),
    });
    for r in rows.iter().filter(|r| !r.reachable) {
        text.push_str(&format!(
            " {:.0}° is unreachable (below the full-stroke trim of {full_stroke_deg:.2}°) and not \
             counted: sliding mode holds full stroke for {:.0} % of the window, PID for {:.0} %.",
            r.desired_deg,
            100.0 * r.smc.full_stroke_share,
            100.0 * r.pid.full_stroke_share
        ));
    }
    let within = rows
        .iter()
        .filter(|r| r.reachable)
        .fold(0.0f64, |w, r| w.max(r.pid.error_pct).max(r.smc.error_pct));
    if !fails.is_empty() {
        let paper = PAPER_TRIM.map(|row| row.2);
        let (lo, hi) = (
            paper.iter().copied().fold(f64::INFINITY, f64::min),
            paper.iter().copied().fold(0.0, f64::max),
        );
        text.push_str(&format!(
            " Within reach both laws integrate the error (the PID's ki, the surface's λi·∫e), \
             so both leave a steady error of at most {within:.2} %: the seed's PID offset of \
             {lo:.1}–{hi:.1} % is not what an integrating PID leaves on this hull."
        ));
    }
    text
}

/// An open-loop multisine on the "real" hull, diagnosed against the identified pitch channel.
fn sim_to_real(
    study: &mut Study,
    rig: &mut Rig,
    design: &SecondOrderModel,
) -> anyhow::Result<String> {
    let d = Durations::of(study);
    let water = Water::WavesAndPlay;
    let effects = water.describe()?;
    let (period, periods) = d.multisine;
    let signal = Multisine {
        period_samples: period,
        dt_s: DT_S,
        f_min_hz: 0.1,
        f_max_hz: 2.0,
        rms: 12.0,
        lines: LineSelection::Full,
        seed: study.opts.seed,
    }
    .generate()?;
    let lead = steps_of(d.settle_s);
    let reference = |t: f64, r: &mut [f64]| {
        let k = (t / DT_S).round() as usize;
        r[0] = SINE_CENTRE_PCT
            + k.checked_sub(lead)
                .map_or(0.0, |i| signal.samples[i % period]);
    };
    let mut hull = water.hull(true)?;
    let controller = pass_through(hull.dac_lsb());
    let samples = rig.run(
        study,
        "real_ship_multisine",
        &effects,
        &controller,
        &mut hull,
        &reference,
        lead + period * periods,
    )?;
    let base = &samples[lead - BASE_SAMPLES..lead];
    let pitch0 = base.iter().map(|s| s.y[1]).sum::<f64>() / base.len() as f64;
    let u0 = base.iter().map(|s| s.u[0]).sum::<f64>() / base.len() as f64;
    let run = &samples[lead..];
    let real = Record::new(
        "runs/real_ship_multisine.csv (stroke fraction → pitch rad, about the operating point)",
        DT_S,
        run.iter().map(|s| (s.u[0] - u0) / 100.0).collect(),
        run.iter().map(|s| s.y[1] - pitch0).collect(),
    );
    let (num, den) = design_transfer_function(design);
    let tf = zoh_discretise(&num, &den, DT_S).map_err(|e| anyhow::anyhow!("design model: {e}"))?;
    let text = format!(
        "# The trim laws' design model: pitch (rad) per unit stroke (fraction) about {SINE_CENTRE_PCT} %.\n\
         kind = \"transfer_function\"\nnum = {num:?}\nden = {den:?}\n"
    );
    study.write_file("design_pitch_tf.toml", text.as_bytes())?;
    study.paragraph(&format!(
        "The run on the \"real\" hull: an open-loop random-phase multisine (0.1–2 Hz, 12 % RMS \
         about {SINE_CENTRE_PCT} %, {periods} periods of {:.1} s) on `hil-sim/plants/ship_waves.toml`, \
         CSV `runs/real_ship_multisine.csv`. Nominal: the design model both trim laws were \
         designed on, `b/(s² + a1·s + a0)` per unit stroke (`design_pitch_tf.toml`, \
         `NominalSpec::TransferFunction`, discretised exactly under a zero-order hold); the \
         diagnosis splits the run in time.",
        period as f64 * DT_S
    ));
    let diagnosis = study.sim_to_real(
        &format!(
            "{effects}; besides, the hull's own servo rate limit and the kinks of its static map, \
             which the linear model lacks"
        ),
        real,
        None,
        &NominalSpec::TransferFunction(tf),
    )?;
    let known: Vec<&str> = water
        .params()?
        .effects
        .kinds()
        .iter()
        .map(|k| k.name())
        .collect();
    let verdict = &diagnosis.verdict.effect;
    let found: Vec<String> = known
        .iter()
        .map(
            |name| match diagnosis.candidates.iter().position(|c| c.effect == *name) {
                Some(i) => format!(
                    "`{name}` ranks {} of {} candidates (held-out gap reduction {:.1} %)",
                    i + 1,
                    diagnosis.candidates.len(),
                    100.0 * diagnosis.candidates[i].reduction
                ),
                None => format!("`{name}` is not among the candidates"),
            },
        )
        .collect();
    study.paragraph(&format!(
        "Does the diagnosis find the effect built into the \"real\" hull ({})? {}: the verdict \
         is `{verdict}`; {}. The nominal's held-out NRMSE is {:.2}: the regular waves add to the \
         pitch a disturbance that no function of the stroke describes, and it stays in every \
         candidate's residual.",
        known.join(", "),
        if known.contains(&verdict.as_str()) {
            "Yes"
        } else {
            "Not reproduced"
        },
        found.join("; "),
        diagnosis.gap.nrmse
    ));
    Ok(diagnosis.verdict.effect)
}
