//! Seed 3 study (Bajelani & Tayefi, "An Inner-Outer Loop Approach to Identify and Control
//! Unstable Plants"): on the inverted pendulum and on the 1-DOF multirotor rig, an inner PD
//! stabilises the unstable plant; a chirp on the inner loop's reference, recorded in the loop,
//! identifies the closed inner loop by the seed's least-squares ARX (and by instrumental
//! variables against the sensor's quantization); the outer PI is checked on the identified model
//! and both controllers track a reference in HIL. The sim-to-real run is the multirotor with the
//! effects such rigs have (ESC/PWM transport delay, vibration noise on the angle), diagnosed
//! against the identified inner loop.
//!
//! Chosen here (the seed's plots are not legible beyond their shape): the references (a 0.1 rad
//! step for the pendulum over the seed's 1.4 s window; a 0.2 rad step then a sinusoid about it
//! over 18 s for the rig), the chirps' bands and amplitudes (within the torque and PWM limits),
//! the derivative filters, and the rig's effects.

use super::Study;
use crate::diagnose::nominal::{polynomial_roots, DiscreteTf};
use crate::diagnose::{data::Record, NominalSpec};
use crate::identify::arx::Arx;
use crate::identify::excitation::{Chirp, LineSelection, Multisine, Sweep};
use crate::identify::transfer_function::TransferFunction;
use crate::plot::{Curve, Panel, PALETTE};
use plantlab_hil::effects::{CoulombFriction, Delay, EffectSet, SensorNoise};
use plantlab_hil::plant::multirotor::MultirotorParams;
use plantlab_hil::plant::pendulum::PendulumParams;
use plantlab_hil::plant::PlantSpec;
use plantlab_hil::record::RunMeta;
use plantlab_hil::runner::Sample;
use plantlab_hil::session::Session;
use plantlab_shared::params::{CascadeOutput, CascadeParams, LoopIo, ThrustMap};
use plantlab_shared::ControllerConfig;
use rustfft::num_complex::Complex64;
use serde::{Deserialize, Serialize};

/// Control period of both loops, in s (1 kHz).
pub const DT_S: f64 = 1e-3;

/// File of the study's key numbers (JSON of [`InnerOuterNumbers`]) in the study folder.
pub const NUMBERS_FILE: &str = "numbers.json";

/// Transport delay of the "real" rig's ESCs and PWM frame, in s.
const REAL_DELAY_S: f64 = 0.04;
/// RMS of the "real" rig's angle noise (frame vibration), in rad.
const REAL_NOISE_RAD: f64 = 0.002;
/// Samples averaged into one for the rig's ARX (200 Hz).
const ARX_DECIMATION_RIG: usize = 5;
/// Coulomb friction of the rig's pivot bearing, in N·m.
const PIVOT_FRICTION_N_M: f64 = 0.01;
/// The seed's identified inner loop of the rig, `42.96/(s² + 8.8625·s + 33.44)`: `[c, d]`.
const SEED_RIG_INNER_LOOP: [f64; 2] = [8.8625, 33.44];
/// The numerator of the seed's identified inner loop of the rig (rad/rad·s²).
const SEED_RIG_INNER_LOOP_NUMERATOR: f64 = 42.96;

/// Key numbers of one plant's study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigNumbers {
    /// `pendulum` or `multirotor`.
    pub plant: String,
    /// The identified inner loop (instrumental variables, the seed's Euler map).
    pub identified: TransferFunction,
    /// The seed's plain least-squares ARX, mapped the same way.
    pub least_squares: TransferFunction,
    /// Static gain of the identified inner loop.
    pub identified_dc_gain: f64,
    /// Static gain of the true (linearised) inner loop.
    pub true_dc_gain: f64,
    /// RMS of (identified − HIL) over the inner loop's step response, relative to the step.
    pub step_fit_relative_rms: f64,
    /// Phase margin of the outer PI on the identified inner loop, in degrees.
    pub outer_phase_margin_deg: f64,
    /// Tracking with the inner loop alone.
    pub inner_alone: TrackingErrors,
    /// Tracking with the inner–outer cascade.
    pub inner_outer: TrackingErrors,
    /// The inner–outer tracking the identified model predicts.
    pub predicted_inner_outer: TrackingErrors,
}

/// Tracking errors of one run, in rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingErrors {
    /// RMS of r − θ over the run.
    pub rms_rad: f64,
    /// Largest |r − θ|.
    pub max_rad: f64,
    /// Mean |r − θ| over the last 0.5 s of the reference's step hold: the steady-state error.
    pub steady_rad: f64,
}

impl TrackingErrors {
    /// Errors of `y` following `r`, the steady-state error over samples `steady`.
    fn new(r: &[f64], y: &[f64], steady: std::ops::Range<usize>) -> Self {
        let e: Vec<f64> = r.iter().zip(y).map(|(r, y)| r - y).collect();
        let n = e.len().max(1) as f64;
        let hold = e.get(steady).unwrap_or(&[]);
        TrackingErrors {
            rms_rad: (e.iter().map(|v| v * v).sum::<f64>() / n).sqrt(),
            max_rad: e.iter().fold(0.0, |m: f64, v| m.max(v.abs())),
            steady_rad: hold.iter().map(|v| v.abs()).sum::<f64>() / hold.len().max(1) as f64,
        }
    }
}

/// Header of the tracking tables.
const TRACKING_HEADER: [&str; 4] = [
    "controller",
    "RMS error (rad)",
    "max |error| (rad)",
    "steady-state |error| (rad)",
];

/// One row of a tracking table: `what`, then the errors `e`.
fn tracking_row(what: &str, e: &TrackingErrors) -> Vec<String> {
    vec![
        what.to_string(),
        format!("{:.5}", e.rms_rad),
        format!("{:.5}", e.max_rad),
        format!("{:.5}", e.steady_rad),
    ]
}

/// Key numbers of the whole study (written as [`NUMBERS_FILE`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InnerOuterNumbers {
    /// Pendulum, then multirotor.
    pub rigs: Vec<RigNumbers>,
    /// The "real" multirotor, inner loop alone.
    pub real_inner_alone: TrackingErrors,
    /// The "real" multirotor, inner–outer.
    pub real_inner_outer: TrackingErrors,
    /// The sim-to-real verdict (effect name).
    pub verdict: String,
    /// Held-out gap reduction of the verdict's model (0–1).
    pub verdict_reduction: f64,
}

/// The two plants of the seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Pendulum,
    Multirotor,
}

/// One plant with its loop, excitation and reference.
struct Rig {
    kind: Kind,
    spec: PlantSpec,
    /// The cascade with the outer loop on.
    law: CascadeParams,
    chirp: Chirp,
    /// Amplitude of the inner loop's validation step, rad.
    step_rad: f64,
    step_duration_s: f64,
    tracking_duration_s: f64,
    /// Samples averaged into one for the ARX (the rig's loop is slow next to 1 kHz: its ARX
    /// at 1 kHz is ill-conditioned, `d·T²` drowning in the encoder's quantization).
    arx_decimation: usize,
    /// The seed's inner and outer gains and identified inner loop, as legible.
    paper: &'static str,
    /// The effects of the plant as studied, for the CSV metadata and the report.
    effects_text: String,
}

/// When the reference's step ends (s): the sinusoid starts there on the rig, the pendulum holds
/// its step to the end of the run.
fn hold_end_s(kind: Kind, short: bool) -> f64 {
    match (kind, short) {
        (Kind::Pendulum, true) => 2.0,
        (Kind::Pendulum, false) => 3.0,
        (Kind::Multirotor, true) => 4.0,
        (Kind::Multirotor, false) => 9.0,
    }
}

/// The samples of the last 0.5 s of the step's hold.
fn steady_window(kind: Kind, short: bool) -> std::ops::Range<usize> {
    let end = (hold_end_s(kind, short) / DT_S).round() as usize;
    end - (0.5 / DT_S).round() as usize..end
}

/// The reference each plant tracks at `t` (s), in rad.
fn reference(kind: Kind, short: bool, t: f64) -> f64 {
    match kind {
        Kind::Pendulum => {
            if t >= 0.1 {
                0.1
            } else {
                0.0
            }
        }
        Kind::Multirotor => {
            let step_at = if short { 0.5 } else { 1.0 };
            let sine_at = hold_end_s(kind, short);
            if t < step_at {
                0.0
            } else if t < sine_at {
                0.2
            } else {
                0.2 + 0.1 * (2.0 * std::f64::consts::PI * 0.25 * (t - sine_at)).sin()
            }
        }
    }
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Pendulum => "pendulum",
            Kind::Multirotor => "multirotor",
        }
    }

    fn drive_unit(self) -> &'static str {
        match self {
            Kind::Pendulum => "N·m",
            Kind::Multirotor => "µs",
        }
    }

    fn inputs(self) -> usize {
        match self {
            Kind::Pendulum => 1,
            Kind::Multirotor => 2,
        }
    }
}

/// A loop's scales for a plant with this encoder (counts must agree on both sides).
fn loop_io(sensor_lsb: f64, dac_lsb: f64, limit: f64) -> LoopIo {
    LoopIo {
        dt_s: DT_S as f32,
        sensor_lsb: sensor_lsb as f32,
        dac_lsb: dac_lsb as f32,
        u_min: -limit as f32,
        u_max: limit as f32,
        u_safe: 0.0,
    }
}

fn rigs(short: bool) -> Vec<Rig> {
    let pendulum = PendulumParams::seed3();
    let mut rotor = MultirotorParams::seed3();
    rotor.effects.coulomb_friction = Some(CoulombFriction {
        level: Some(PIVOT_FRICTION_N_M),
    });
    // The seed's rig gains (Kp = 8, Kd = 2.62) are in the units of its PWM, not legible; read
    // as N·m/rad they excite the motor lag into a PWM limit cycle. This PD gives the closed
    // inner loop the seed's identified denominator, s² + 8.8625·s + 33.44.
    let (rotor_kp, rotor_kd) = (
        SEED_RIG_INNER_LOOP[1] * rotor.inertia_kg_m2,
        SEED_RIG_INNER_LOOP[0] * rotor.inertia_kg_m2,
    );
    let pendulum_law = CascadeParams {
        io: loop_io(
            pendulum.sensor.lsb,
            pendulum.dac_lsb_n_m,
            pendulum.torque_limit_n_m,
        ),
        inner_kp: 2.0,
        inner_kd_s: 0.05,
        outer_kp: 0.3,
        outer_ki_per_s: 11.0,
        outer_loop: true,
        inner_reference_limit: 0.5,
        derivative_filter_s: 2e-3,
        output: CascadeOutput::Torque,
    };
    let rotor_law = CascadeParams {
        io: loop_io(rotor.sensor.lsb, rotor.pwm_lsb_us, 3.0),
        inner_kp: rotor_kp as f32,
        inner_kd_s: rotor_kd as f32,
        outer_kp: 0.8,
        outer_ki_per_s: 3.5,
        outer_loop: true,
        inner_reference_limit: 0.5,
        derivative_filter_s: 10e-3,
        // The controller's thrust map describes this rig: its arm and its ESC range.
        output: CascadeOutput::DifferentialThrust(ThrustMap {
            arm_m: rotor.arm_m as f32,
            ..ThrustMap::SEED3
        }),
    };
    vec![
        Rig {
            kind: Kind::Pendulum,
            spec: PlantSpec::Pendulum(pendulum),
            law: pendulum_law,
            chirp: Chirp {
                f0_hz: 0.2,
                f1_hz: 10.0,
                duration_s: if short { 6.0 } else { 20.0 },
                amplitude: 0.05,
                sweep: Sweep::Logarithmic,
            },
            step_rad: 0.05,
            step_duration_s: 1.0,
            tracking_duration_s: hold_end_s(Kind::Pendulum, short),
            arx_decimation: 1,
            paper: "inner PD Kp = 2, Kd = 0.05; outer PI Kp = 0.3, Ki = 11; identified inner \
                    loop not legible (OCR: `10995 +5953 … 12225 +5875`, perhaps \
                    (10.995·s + 595.3)/(s² + 12.225·s + 587.5))",
            effects_text: "none".into(),
        },
        Rig {
            kind: Kind::Multirotor,
            spec: PlantSpec::Multirotor(rotor),
            law: rotor_law,
            chirp: Chirp {
                f0_hz: 0.05,
                f1_hz: 5.0,
                duration_s: if short { 12.0 } else { 40.0 },
                amplitude: 0.1,
                sweep: Sweep::Logarithmic,
            },
            step_rad: 0.1,
            step_duration_s: if short { 3.0 } else { 5.0 },
            tracking_duration_s: if short { 8.0 } else { 18.0 },
            arx_decimation: ARX_DECIMATION_RIG,
            paper: "inner PD Kp = 8, Kd = 2.62 (units of the rig's PWM, not legible; here \
                    the PD that gives the seed's identified denominator, Kp = 33.44·Iyy, \
                    Kd = 8.8625·Iyy); outer PI Kp = 0.8, Ki = 3.5; identified inner loop \
                    42.96/(s² + 8.8625·s + 33.44)",
            effects_text: format!("coulomb_friction(level={PIVOT_FRICTION_N_M})"),
        },
    ]
}

impl Rig {
    fn inner_alone(&self) -> CascadeParams {
        CascadeParams {
            outer_loop: false,
            ..self.law
        }
    }

    /// The true plant linearised about rest, θ/τ at `s` (τ the commanded torque), with the
    /// zero-order hold's half-period delay.
    fn plant_response(&self, s: Complex64) -> Complex64 {
        let hold = (-s * (DT_S / 2.0)).exp();
        match &self.spec {
            PlantSpec::Pendulum(p) => {
                let (m, l) = (p.mass_kg, p.length_m);
                hold / (s * s * (m * l * l) + s * p.damping_n_m_s - m * p.gravity_m_per_s2 * l)
            }
            PlantSpec::Multirotor(p) => {
                hold / ((s * p.motor_tau_s + 1.0) * (s * s * p.inertia_kg_m2 + s * p.damping_n_m_s))
            }
            _ => Complex64::new(f64::NAN, 0.0),
        }
    }

    /// The true closed inner loop θ/v at `s`: `kp·P/(1 + P·(kp + kd·s/(tf·s + 1)))`.
    fn inner_loop_response(&self, s: Complex64) -> Complex64 {
        let p = self.plant_response(s);
        let law = &self.law;
        let (kp, kd, tf) = (
            law.inner_kp as f64,
            law.inner_kd_s as f64,
            law.derivative_filter_s as f64,
        );
        let derivative = s * kd / (s * tf + 1.0);
        p * kp / (p * (derivative + kp) + 1.0)
    }

    /// The true inner loop without filter and sampling, as a transfer function.
    fn true_inner_loop(&self) -> TransferFunction {
        let (kp, kd) = (self.law.inner_kp as f64, self.law.inner_kd_s as f64);
        match &self.spec {
            PlantSpec::Pendulum(p) => {
                let (m, l) = (p.mass_kg, p.length_m);
                TransferFunction {
                    num: vec![kp],
                    den: vec![
                        m * l * l,
                        p.damping_n_m_s + kd,
                        kp - m * p.gravity_m_per_s2 * l,
                    ],
                }
            }
            PlantSpec::Multirotor(p) => TransferFunction {
                num: vec![kp],
                den: vec![
                    p.motor_tau_s * p.inertia_kg_m2,
                    p.inertia_kg_m2 + p.motor_tau_s * p.damping_n_m_s,
                    p.damping_n_m_s + kd,
                    kp,
                ],
            },
            _ => TransferFunction {
                num: vec![0.0],
                den: vec![1.0],
            },
        }
    }
}

/// Polynomial product (descending powers).
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// Polynomial sum (descending powers, aligned at the constant term).
fn poly_add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let n = a.len().max(b.len());
    let at = |p: &[f64], k: usize| {
        (k + p.len())
            .checked_sub(n)
            .map_or(0.0, |i| p.get(i).copied().unwrap_or(0.0))
    };
    (0..n).map(|k| at(a, k) + at(b, k)).collect()
}

/// Roots of a polynomial (descending powers), largest real part first; none when they cannot
/// be computed.
fn roots(p: &[f64]) -> Vec<Complex64> {
    let mut r = polynomial_roots(p).unwrap_or_default();
    r.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    r
}

fn format_roots(p: &[f64]) -> String {
    roots(p)
        .iter()
        .map(|z| {
            if z.im.abs() < 1e-9 {
                format!("{:.2}", z.re)
            } else {
                format!("{:.2}{:+.2}j", z.re, z.im)
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn format_poly(p: &[f64]) -> String {
    let n = p.len().saturating_sub(1);
    p.iter()
        .enumerate()
        .map(|(i, c)| match n - i {
            0 => format!("{c:.4}"),
            1 => format!("{c:.4}·s"),
            k => format!("{c:.4}·s^{k}"),
        })
        .collect::<Vec<_>>()
        .join(" + ")
}

fn format_tf(g: &TransferFunction) -> String {
    // Monic denominator, as the seed writes it.
    let lead = g.den[0];
    let norm = |p: &[f64]| p.iter().map(|v| v / lead).collect::<Vec<_>>();
    format!(
        "({}) / ({})",
        format_poly(&norm(&g.num)),
        format_poly(&norm(&g.den))
    )
}

/// The outer PI `(kp·s + ki)/s` closed around `g`: `C·G/(1 + C·G)`.
fn outer_closed_loop(g: &TransferFunction, kp: f64, ki: f64) -> TransferFunction {
    let c_num = [kp, ki];
    let forward = poly_mul(&c_num, &g.num);
    let open_den = poly_mul(&[1.0, 0.0], &g.den);
    TransferFunction {
        den: poly_add(&open_den, &forward),
        num: forward,
    }
}

/// Phase margin of `loop_gain(jω)`, in degrees, at its first unity-gain crossing above
/// 1e-3 rad/s (NaN when it never crosses).
fn phase_margin_deg(loop_gain: impl Fn(f64) -> Complex64) -> f64 {
    let grid: Vec<f64> = (0..=2400)
        .map(|i| 10f64.powf(-3.0 + i as f64 / 400.0))
        .collect();
    for w in grid.windows(2) {
        let (a, b) = (loop_gain(w[0]).norm(), loop_gain(w[1]).norm());
        if a >= 1.0 && b < 1.0 {
            // Bisect in log ω.
            let (mut lo, mut hi) = (w[0].ln(), w[1].ln());
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if loop_gain(mid.exp()).norm() >= 1.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let l = loop_gain((0.5 * (lo + hi)).exp());
            return 180.0 + l.arg().to_degrees();
        }
    }
    f64::NAN
}

/// Plot points (x, y).
type Points = Vec<(f64, f64)>;

/// Magnitude (dB) and unwrapped phase (deg) of `response` over `omegas`, as plot points
/// against log10 ω.
fn bode(omegas: &[f64], response: impl Fn(f64) -> Complex64) -> (Points, Points) {
    let mut mag = Vec::with_capacity(omegas.len());
    let mut phase = Vec::with_capacity(omegas.len());
    let mut previous: Option<f64> = None;
    for &w in omegas {
        let g = response(w);
        let mut p = g.arg().to_degrees();
        if let Some(prev) = previous {
            while p - prev > 180.0 {
                p -= 360.0;
            }
            while p - prev < -180.0 {
                p += 360.0;
            }
        }
        previous = Some(p);
        mag.push((w.log10(), 20.0 * g.norm().log10()));
        phase.push((w.log10(), p));
    }
    (mag, phase)
}

/// At most about 2000 points of a trace, for the SVGs.
fn thin(t: &[f64], v: &[f64]) -> Vec<(f64, f64)> {
    let step = (t.len() / 2000).max(1);
    t.iter()
        .zip(v)
        .step_by(step)
        .map(|(&t, &v)| (t, v))
        .collect()
}

fn curve(label: &str, color: usize, points: Vec<(f64, f64)>) -> Curve {
    Curve {
        label: label.into(),
        color: PALETTE[color % PALETTE.len()],
        points,
    }
}

/// The session and the study, with the HIL runs of one plant.
struct Runner<'a> {
    study: &'a mut Study,
    session: Session,
}

/// A recorded run: time, reference and measured angle.
struct Trace {
    t: Vec<f64>,
    r: Vec<f64>,
    y: Vec<f64>,
}

impl Trace {
    fn new(samples: &[Sample]) -> Self {
        Trace {
            t: samples.iter().map(|s| s.t).collect(),
            r: samples.iter().map(|s| s.r[0]).collect(),
            y: samples.iter().map(|s| s.y[0]).collect(),
        }
    }

    fn errors(&self, steady: std::ops::Range<usize>) -> TrackingErrors {
        TrackingErrors::new(&self.r, &self.y, steady)
    }
}

/// The plant a run drives: its kind, its simulator and the effects it has (for the CSV).
struct Bench<'a> {
    kind: Kind,
    spec: &'a PlantSpec,
    effects_text: &'a str,
}

impl Runner<'_> {
    /// One HIL run of `law` on `bench` following `reference`, written as `NAME.csv`.
    fn run(
        &mut self,
        name: &str,
        bench: &Bench,
        law: &CascadeParams,
        reference: &dyn Fn(f64, &mut [f64]),
        duration_s: f64,
    ) -> anyhow::Result<Trace> {
        let Bench {
            kind,
            spec,
            effects_text,
        } = *bench;
        let mut plant = spec.build()?;
        let controller = ControllerConfig::Cascade(*law);
        let steps = (duration_s / DT_S).round() as usize;
        let (samples, stats) = self.study.hil_run(
            &mut self.session,
            &controller,
            &mut *plant,
            reference,
            DT_S,
            steps,
        )?;
        anyhow::ensure!(
            stats.timeouts == 0 && stats.failsafe_steps == 0,
            "{name}: the firmware did not answer every period ({})",
            stats.summary()
        );
        let meta = RunMeta {
            plant: kind.name().into(),
            case: name.into(),
            firmware: self.session.describe(),
            dt_s: DT_S,
            seed: self.study.opts.seed,
            effects: effects_text.into(),
            units: (kind.drive_unit().into(), "rad".into()),
        };
        self.study.run_csv(
            &format!("{name}.csv"),
            meta,
            kind.inputs(),
            1,
            &samples,
            &stats,
        )?;
        self.study.note(&format!(
            "{name}: {} steps, {:.0} steps/s",
            stats.steps,
            stats.steps_per_s()
        ));
        Ok(Trace::new(&samples))
    }
}

/// What one plant's identification and tracking gave, for the report's tables.
struct RigStudy {
    numbers: RigNumbers,
    arx: Arx,
}

/// Identify the inner loop of `rig` and compare the two controllers on it.
fn study_rig(run: &mut Runner, rig: &Rig) -> anyhow::Result<RigStudy> {
    let kind = rig.kind;
    let name = kind.name();
    let short = run.study.is_short();
    run.study.section(&format!(
        "{}: identification of the inner loop",
        title(kind)
    ));

    // (1) The inner loop alone, a chirp on its reference.
    let chirp = rig.chirp.samples(DT_S)?;
    let chirp_ref = |t: f64, r: &mut [f64]| {
        let i = (t / DT_S).round() as usize;
        r[0] = chirp.get(i).copied().unwrap_or(0.0);
    };
    let alone = rig.inner_alone();
    let bench = Bench {
        kind,
        spec: &rig.spec,
        effects_text: &rig.effects_text,
    };
    let excitation = run.run(
        &format!("{name}_chirp"),
        &bench,
        &alone,
        &chirp_ref,
        rig.chirp.duration_s,
    )?;

    // (2) ARX of the closed inner loop: the seed's least squares and instrumental variables.
    let data = Record::new(name, DT_S, excitation.r.clone(), excitation.y.clone())
        .block_means(rig.arx_decimation);
    let least_squares = Arx::fit(&data.u, &data.y, data.dt_s)?;
    let arx = Arx::fit_instrumental(&data.u, &data.y, data.dt_s, 5)?;
    let identified = arx.continuous();
    run.study.note(&format!(
        "{name}: identified inner loop {} (poles {})",
        format_tf(&identified),
        format_roots(&identified.den)
    ));
    run.study.write_file(
        &format!("{name}_inner_loop.toml"),
        format!(
            "# Seed 3, {name}: the closed inner loop θ/v (v the inner reference, rad/rad),\n\
             # identified in the loop from a chirp (ARX, instrumental variables, Euler map).\n{}",
            toml::to_string(&identified)?
        )
        .as_bytes(),
    )?;

    // The inner loop's step response, in HIL and as the identified model predicts it.
    let step_at = 0.1;
    let step = |t: f64| if t >= step_at { rig.step_rad } else { 0.0 };
    let step_run = run.run(
        &format!("{name}_inner_step"),
        &bench,
        &alone,
        &|t, r| r[0] = step(t),
        rig.step_duration_s,
    )?;
    let id_step = identified.simulate(&step_run.r, DT_S)?;
    let ls_step = least_squares.continuous().simulate(&step_run.r, DT_S)?;
    let true_tf = rig.true_inner_loop();
    let true_step = true_tf.simulate(&step_run.r, DT_S)?;
    let rel_rms = |model: &[f64]| {
        let n = model.len().max(1) as f64;
        let se: f64 = model
            .iter()
            .zip(&step_run.y)
            .map(|(m, y)| (m - y).powi(2))
            .sum();
        (se / n).sqrt() / rig.step_rad
    };
    let step_fit = rel_rms(&id_step);
    let dc = |g: &TransferFunction| g.response(0.0).re;

    let ls_tf = least_squares.continuous();
    let mut rows = vec![
        vec![
            "true, linearised (no friction, filter or sampling)".into(),
            format_tf(&true_tf),
            format_roots(&true_tf.den),
            format!("{:.3}", dc(&true_tf)),
            format!("{:.1} %", 100.0 * rel_rms(&true_step)),
        ],
        vec![
            "ARX, least squares (the seed's)".into(),
            format_tf(&ls_tf),
            format_roots(&ls_tf.den),
            format!("{:.3}", dc(&ls_tf)),
            format!("{:.1} %", 100.0 * rel_rms(&ls_step)),
        ],
        vec![
            "ARX, instrumental variables".into(),
            format_tf(&identified),
            format_roots(&identified.den),
            format!("{:.3}", dc(&identified)),
            format!("{:.1} %", 100.0 * step_fit),
        ],
    ];
    run.study.paragraph(&format!(
        "The inner PD alone (`Cascade` with the outer loop off, so v = r) closes the loop; a \
         logarithmic chirp of {} rad from {} to {} Hz over {} s on its reference is recorded \
         in the loop ({name}_chirp.csv). The ARX `y(t) = A·u(t−1) + B·u(t−2) − C·y(t−1) − \
         D·y(t−2)` is fitted to it (u the inner reference, y the measured angle) and mapped by \
         the seed's Euler relations to `(a·s + b)/(s² + c·s + d)`; the instrumental-variable \
         fit (written as `{name}_inner_loop.toml`) is the design model. Each is judged on a \
         separate HIL run, the inner loop's {} rad step ({name}_inner_step.csv), by the RMS of \
         model − HIL relative to the step. The seed: {}.",
        rig.chirp.amplitude,
        rig.chirp.f0_hz,
        rig.chirp.f1_hz,
        rig.chirp.duration_s,
        rig.step_rad,
        rig.paper
    ));
    let paper = TransferFunction {
        num: vec![SEED_RIG_INNER_LOOP_NUMERATOR],
        den: vec![1.0, SEED_RIG_INNER_LOOP[0], SEED_RIG_INNER_LOOP[1]],
    };
    let on_rig = matches!(kind, Kind::Multirotor);
    if on_rig {
        rows.push(vec![
            "paper, the rig's identified loop".into(),
            format_tf(&paper),
            format_roots(&paper.den),
            format!("{:.3}", dc(&paper)),
            "—".into(),
        ]);
    }
    run.study.table(
        &[
            "inner loop θ/v",
            "transfer function",
            "poles (rad/s)",
            "static gain",
            "step: RMS(model − HIL)/step",
        ],
        &rows,
    );
    if on_rig {
        run.study.paragraph(&format!(
            "The rig's PD here is back-computed from the seed's identified denominator (its own \
             gains' PWM units are not legible), so the denominator agrees by construction and is \
             no finding. The numerator is: the seed's {SEED_RIG_INNER_LOOP_NUMERATOR} gives a \
             static gain of {:.3}, the identified loop {:.3} (instrumental variables) and {:.3} \
             (least squares, the seed's method), the true loop {:.3}.",
            dc(&paper),
            dc(&identified),
            dc(&ls_tf),
            dc(&true_tf)
        ));
    }

    run.study.plot(
        &format!("{name}_chirp.svg"),
        &format!("{}: chirp on the inner loop's reference", title(kind)),
        &[Panel {
            title: "inner reference v and measured θ".into(),
            x_label: "t (s)".into(),
            y_label: "rad".into(),
            curves: vec![
                curve("v (chirp)", 0, thin(&excitation.t, &excitation.r)),
                curve("θ", 2, thin(&excitation.t, &excitation.y)),
            ],
        }],
    )?;
    run.study.plot(
        &format!("{name}_inner_step.svg"),
        &format!("{}: inner loop step, identified vs true", title(kind)),
        &[Panel {
            title: format!("step of {} rad on the inner reference", rig.step_rad),
            x_label: "t (s)".into(),
            y_label: "θ (rad)".into(),
            curves: vec![
                curve("reference", 0, thin(&step_run.t, &step_run.r)),
                curve("HIL (nonlinear plant)", 1, thin(&step_run.t, &step_run.y)),
                curve("identified (ARX, IV)", 2, thin(&step_run.t, &id_step)),
                curve("ARX, least squares", 3, thin(&step_run.t, &ls_step)),
            ],
        }],
    )?;
    let omegas: Vec<f64> = (0..=300)
        .map(|i| 10f64.powf(-1.0 + i as f64 / 100.0))
        .collect();
    let (true_mag, true_phase) = bode(&omegas, |w| rig.inner_loop_response(Complex64::new(0.0, w)));
    let (id_mag, id_phase) = bode(&omegas, |w| identified.response(w));
    run.study.plot(
        &format!("{name}_inner_bode.svg"),
        &format!("{}: inner loop, identified vs true (Bode)", title(kind)),
        &[
            Panel {
                title: "magnitude".into(),
                x_label: "log10 ω (rad/s)".into(),
                y_label: "|θ/v| (dB)".into(),
                curves: vec![
                    curve("true (linearised, filter, hold)", 1, true_mag),
                    curve("identified (ARX, IV)", 2, id_mag),
                ],
            },
            Panel {
                title: "phase".into(),
                x_label: "log10 ω (rad/s)".into(),
                y_label: "phase (deg)".into(),
                curves: vec![
                    curve("true (linearised, filter, hold)", 1, true_phase),
                    curve("identified (ARX, IV)", 2, id_phase),
                ],
            },
        ],
    )?;

    // (3) The outer PI on the identified inner loop.
    let (kp32, ki32) = (rig.law.outer_kp, rig.law.outer_ki_per_s);
    let (kp, ki) = (kp32 as f64, ki32 as f64);
    let pi = |w: f64| Complex64::new(kp, -ki / w);
    let pm_identified = phase_margin_deg(|w| pi(w) * identified.response(w));
    let pm_true = phase_margin_deg(|w| pi(w) * rig.inner_loop_response(Complex64::new(0.0, w)));
    let closed = outer_closed_loop(&identified, kp, ki);
    run.study
        .section(&format!("{}: outer PI and tracking", title(kind)));
    run.study.paragraph(&format!(
        "Outer PI: the seed's gains, Kp = {kp32}, Ki = {ki32} 1/s, checked on the identified inner \
         loop: phase margin {pm_identified:.1}° (on the true inner loop {pm_true:.1}°); the \
         outer loop's closed-loop poles on the identified model: {} rad/s. The predicted \
         tracking is the identified model closed by the PI, `C·G/(1 + C·G)`, simulated on the \
         reference.",
        format_roots(&closed.den)
    ));

    // (4) Tracking: inner alone vs inner–outer.
    let tracking_ref = |t: f64, r: &mut [f64]| r[0] = reference(kind, short, t);
    let inner_run = run.run(
        &format!("{name}_track_inner"),
        &bench,
        &alone,
        &tracking_ref,
        rig.tracking_duration_s,
    )?;
    let cascade_run = run.run(
        &format!("{name}_track_inner_outer"),
        &bench,
        &rig.law,
        &tracking_ref,
        rig.tracking_duration_s,
    )?;
    let predicted = closed.simulate(&cascade_run.r, DT_S)?;
    let predicted_alone = identified.simulate(&inner_run.r, DT_S)?;
    let numbers = RigNumbers {
        plant: name.into(),
        identified_dc_gain: dc(&identified),
        true_dc_gain: dc(&true_tf),
        identified,
        least_squares: ls_tf,
        step_fit_relative_rms: step_fit,
        outer_phase_margin_deg: pm_identified,
        inner_alone: inner_run.errors(steady_window(kind, short)),
        inner_outer: cascade_run.errors(steady_window(kind, short)),
        predicted_inner_outer: TrackingErrors::new(
            &cascade_run.r,
            &predicted,
            steady_window(kind, short),
        ),
    };
    run.study.table(
        &TRACKING_HEADER,
        &[
            tracking_row("inner PD alone (HIL)", &numbers.inner_alone),
            tracking_row(
                "inner PD alone (identified model)",
                &TrackingErrors::new(&inner_run.r, &predicted_alone, steady_window(kind, short)),
            ),
            tracking_row("inner–outer (HIL)", &numbers.inner_outer),
            tracking_row(
                "inner–outer (identified model)",
                &numbers.predicted_inner_outer,
            ),
        ],
    );
    run.study.paragraph(&format!(
        "The seed gives these results as plots only (no error figures legible): the \
         inner–outer controller tracks clearly better than the inner one alone. Here the RMS \
         error goes from {:.4} to {:.4} rad ({:+.0} %), the steady-state error (mean |r − θ| over \
         the last 0.5 s of the step's hold) from {:.4} to {:.4} rad.",
        numbers.inner_alone.rms_rad,
        numbers.inner_outer.rms_rad,
        100.0 * (numbers.inner_outer.rms_rad / numbers.inner_alone.rms_rad - 1.0),
        numbers.inner_alone.steady_rad,
        numbers.inner_outer.steady_rad
    ));
    let error = |tr: &Trace| -> Vec<f64> { tr.r.iter().zip(&tr.y).map(|(r, y)| r - y).collect() };
    run.study.plot(
        &format!("{name}_tracking.svg"),
        &format!("{}: inner alone vs inner–outer", title(kind)),
        &[
            Panel {
                title: "tracking".into(),
                x_label: "t (s)".into(),
                y_label: "θ (rad)".into(),
                curves: vec![
                    curve("reference", 0, thin(&inner_run.t, &inner_run.r)),
                    curve("inner alone", 1, thin(&inner_run.t, &inner_run.y)),
                    curve("inner–outer", 2, thin(&cascade_run.t, &cascade_run.y)),
                    curve(
                        "inner–outer, identified model",
                        3,
                        thin(&cascade_run.t, &predicted),
                    ),
                ],
            },
            Panel {
                title: "error r − θ".into(),
                x_label: "t (s)".into(),
                y_label: "rad".into(),
                curves: vec![
                    curve("inner alone", 1, thin(&inner_run.t, &error(&inner_run))),
                    curve("inner–outer", 2, thin(&cascade_run.t, &error(&cascade_run))),
                ],
            },
        ],
    )?;
    Ok(RigStudy { numbers, arx })
}

fn title(kind: Kind) -> &'static str {
    match kind {
        Kind::Pendulum => "Inverted pendulum (simulation)",
        Kind::Multirotor => "1-DOF multirotor",
    }
}

/// Run the Seed 3 study into `study`; returns its key numbers (also written as
/// [`NUMBERS_FILE`]).
pub fn run_study(study: &mut Study) -> anyhow::Result<InnerOuterNumbers> {
    let short = study.is_short();
    study.paragraph(
        "The seed (Bajelani & Tayefi, K.N. Toosi University) identifies an unstable plant in \
         the loop: a simple inner controller (PD) stabilises it, the closed inner loop is \
         identified by least-squares ARX from a chirp on its reference, and an accurate outer \
         controller (PI) is designed on that model. It simulates an inverted pendulum (m = \
         0.1 kg, L = 0.2 m) and implements the method on a 1-DOF multirotor testbed (Iyy = \
         1.27e-2 kg·m², T-motor 2213, thrust = 1.361·PWM − 257.58 g). Here both run in HIL at \
         1 kHz against the simulated plants (`hil-sim/plants/pendulum.toml`, `multirotor.toml`: \
         the rig with its 40 ms motor lag and 1 µs PWM steps; both with a 16 384-count \
         encoder), the firmware's `Cascade` law with the seed's gains, the outer loop off for \
         the inner controller alone.",
    );
    let session = Session::open(&study.opts.firmware)?;
    study.note(&format!("firmware: {}", session.describe()));
    let mut run = Runner { study, session };
    let all = rigs(short);
    let mut results = Vec::new();
    for rig in &all {
        results.push(study_rig(&mut run, rig)?);
    }
    let (real_alone, real_outer, diagnosis) = sim_to_real(&mut run, &all[1], &results[1].arx)?;
    fidelity(run.study);
    let numbers = InnerOuterNumbers {
        rigs: results.into_iter().map(|r| r.numbers).collect(),
        real_inner_alone: real_alone,
        real_inner_outer: real_outer,
        verdict: diagnosis.verdict.effect.clone(),
        verdict_reduction: diagnosis.verdict.reduction,
    };
    run.study.write_file(
        NUMBERS_FILE,
        serde_json::to_string_pretty(&numbers)?.as_bytes(),
    )?;
    Ok(numbers)
}

/// The report's Fidelity table.
fn fidelity(study: &mut Study) {
    use super::Fidelity::{AsWritten, Substituted};
    study.fidelity(&[
        (
            "inverted pendulum (m = 0.1 kg, L = 0.2 m), inner PD 2 / 0.05, outer PI 0.3 / 11",
            AsWritten,
            "",
        ),
        (
            "1-DOF multirotor testbed (1.27e-2 kg·m², T-motor 2213 thrust map)",
            Substituted,
            "plantlab's simulated rotor on the paper's inertia and thrust map",
        ),
        (
            "rig inner PD Kp = 8, Kd = 2.62",
            Substituted,
            "their PWM units are not legible: the PD is back-computed from the paper's \
             identified denominator, so that denominator is an input here, not a finding",
        ),
        (
            "ARX by least squares with the Euler map, chirp excitation",
            AsWritten,
            "instrumental variables beside it",
        ),
        (
            "identified inner loop 42.96/(s² + 8.8625·s + 33.44)",
            Substituted,
            "its denominator is imposed through the PD (above), so it is not a finding here",
        ),
        ("outer PI 0.8 / 3.5 on the rig", AsWritten, ""),
        (
            "tracking plots of both loops",
            Substituted,
            "RMS and steady-state errors (the paper gives plots only)",
        ),
    ]);
}

/// (5) The "real" rig: both controllers on it, then its inner loop diagnosed against the
/// identified one.
fn sim_to_real(
    run: &mut Runner,
    rig: &Rig,
    arx: &Arx,
) -> anyhow::Result<(TrackingErrors, TrackingErrors, crate::diagnose::Diagnosis)> {
    let short = run.study.is_short();
    let mut real = rig.spec.clone();
    let effects = EffectSet {
        delay: Some(Delay {
            delay_s: Some(REAL_DELAY_S),
        }),
        sensor_noise: Some(SensorNoise {
            rms: Some(REAL_NOISE_RAD),
        }),
        ..EffectSet::default()
    };
    real.effects_mut().merge(effects);
    let effects_text = format!(
        "{}, delay(delay_s={REAL_DELAY_S}), sensor_noise(rms={REAL_NOISE_RAD})",
        rig.effects_text
    );
    let kind = rig.kind;
    let alone = rig.inner_alone();
    let bench = Bench {
        kind,
        spec: &real,
        effects_text: &effects_text,
    };
    let tracking_ref = |t: f64, r: &mut [f64]| r[0] = reference(kind, short, t);
    let inner = run.run(
        "real_multirotor_track_inner",
        &bench,
        &alone,
        &tracking_ref,
        rig.tracking_duration_s,
    )?;
    let cascade = run.run(
        "real_multirotor_track_inner_outer",
        &bench,
        &rig.law,
        &tracking_ref,
        rig.tracking_duration_s,
    )?;
    let (e_alone, e_outer) = (
        inner.errors(steady_window(kind, short)),
        cascade.errors(steady_window(kind, short)),
    );

    // The inner loop on the real rig: the chirp (training) and a multisine (held out).
    let chirp = rig.chirp.samples(DT_S)?;
    let chirp_run = run.run(
        "real_multirotor_chirp",
        &bench,
        &alone,
        &|t, r| {
            r[0] = chirp
                .get((t / DT_S).round() as usize)
                .copied()
                .unwrap_or(0.0)
        },
        rig.chirp.duration_s,
    )?;
    let period = if short { 4096 } else { 8192 };
    let multisine = Multisine {
        period_samples: period,
        dt_s: DT_S,
        f_min_hz: rig.chirp.f0_hz.max(1.0 / (period as f64 * DT_S)),
        f_max_hz: rig.chirp.f1_hz,
        rms: rig.chirp.amplitude / 2.0,
        lines: LineSelection::Full,
        seed: run.study.opts.seed,
    }
    .generate()?;
    let periods = 2;
    let holdout_run = run.run(
        "real_multirotor_multisine",
        &bench,
        &alone,
        &|t, r| {
            let i = (t / DT_S).round() as usize;
            r[0] = multisine.samples[i % multisine.samples.len()];
        },
        (periods * period) as f64 * DT_S,
    )?;
    // At the ARX's own period: block means, as it was identified.
    let record = |name: &str, tr: &Trace| {
        Record::new(name, DT_S, tr.r.clone(), tr.y.clone()).block_means(rig.arx_decimation)
    };
    // The identified ARX itself, in powers of z⁻¹.
    let nominal = NominalSpec::TransferFunction(DiscreteTf {
        num: vec![0.0, arx.a, arx.b],
        den: vec![1.0, arx.c, arx.d],
    });
    let study = &mut *run.study;
    study.section("The \"real\" multirotor: inner alone vs inner–outer");
    study.paragraph(&format!(
        "The rig as multirotor test benches are: a {:.0} ms transport delay of the drive (ESC \
         update and PWM frame) and {REAL_NOISE_RAD} rad RMS of vibration noise on the \
         angle, the same controllers (gains designed on the nominal rig's identified inner \
         loop).",
        REAL_DELAY_S * 1e3
    ));
    study.table(
        &TRACKING_HEADER,
        &[
            tracking_row("inner PD alone", &e_alone),
            tracking_row("inner–outer", &e_outer),
        ],
    );
    let diagnosis = study.sim_to_real(
        &format!(
            "{effects_text} (the chirp in the inner loop trains, a random-phase multisine \
             of the same band, {periods} periods of {period} samples, is held out)"
        ),
        record("real_multirotor_chirp", &chirp_run),
        Some(record("real_multirotor_multisine", &holdout_run)),
        &nominal,
    )?;
    let delay_found = diagnosis.verdict.effect == "delay";
    let delay_rank = diagnosis
        .candidates
        .iter()
        .position(|c| c.effect == "delay")
        .map_or("not ranked".into(), |i| format!("ranked {}", i + 1));
    study.paragraph(&if delay_found {
        format!(
            "The diagnosis names the drive's transport delay (gap reduction {:.1} %).",
            100.0 * diagnosis.verdict.reduction
        )
    } else {
        format!(
            "Not reproduced: the diagnosis does not name the drive's transport delay (verdict \
             `{}`; `delay` {delay_rank}). The delay sits inside the inner loop, so it changes \
             the closed loop's dynamics rather than delaying its input, and no single \
             input–output effect on the identified inner loop accounts for it.",
            diagnosis.verdict.effect
        )
    });
    Ok((e_alone, e_outer, diagnosis))
}

/// Run the Seed 3 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    run_study(study).map(|_| ())
}
