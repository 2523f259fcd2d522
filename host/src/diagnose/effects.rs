//! The candidate effects: how each augments the nominal's structure from a few bounded
//! parameters, and the search that fits them.

use super::data::Record;
use super::model::{
    fit_from, gauss_newton_covariance, refine_from, Exogenous, Feedback, Fitted, InputMap, Model,
    OutputMap, Scales, Structure, REFINE_PASSES,
};
use std::collections::BTreeMap;

/// The named effects, the simulator's vocabulary (`plantlab_hil::effects`): the diagnosis
/// attributes a gap to the [`ALL_EFFECTS`] among them (`sensor_noise` and `parameter_mismatch`
/// are no augmentations; `parameter_mismatch` is a verdict of its own).
pub use plantlab_hil::effects::EffectKind as Effect;

/// Every effect, in the contract's order.
pub const ALL_EFFECTS: [Effect; 14] = [
    Effect::Delay,
    Effect::ActuatorLag,
    Effect::Saturation,
    Effect::DeadZone,
    Effect::Backlash,
    Effect::CoulombFriction,
    Effect::StribeckFriction,
    Effect::Hysteresis,
    Effect::RateDependentHysteresis,
    Effect::Creep,
    Effect::Resonance,
    Effect::CubicStiffness,
    Effect::Quantization,
    Effect::Drift,
];

/// Play operators in a Prandtl–Ishlinskii bank.
const PLAY_OPERATORS: usize = 5;

/// Width of the smooth sign of the friction terms, in standard deviations of the signal: small
/// against the motion, wide against a count of the encoder.
const SIGN_WIDTH: f64 = 0.02;

/// Elements of the logarithmic creep law, one a decade of time constant from the searched one.
const CREEP_DECADES: usize = 4;

/// Largest extra input delay searched, samples.
const MAX_EXTRA_DELAY: usize = 20;

/// What the effect builders need to know about the training data.
#[derive(Debug, Clone)]
pub struct Context {
    /// The nominal's structure (orders and delay) the effects augment.
    pub base: Structure,
    /// Scales of the training data.
    pub scales: Scales,
    /// Range of u on the training part.
    pub u_range: (f64, f64),
    /// Range of y on the training part.
    pub y_range: (f64, f64),
    /// Sample period, s.
    pub dt_s: f64,
    /// The lattice (step, a point on it) the measured output lies on, when it is read by a
    /// quantizing sensor (see [`output_lattice`]).
    pub y_lattice: Option<Lattice>,
    /// A coarser quantizing stage (step, a point on its lattice) before that reading, when the
    /// record occupies only the reading's levels such a stage reaches (see [`coarse_stage`]).
    pub y_coarse: Option<Lattice>,
    /// The nominal's output recursion coefficients `a_i` (`ŷ_k = Σ a_i ŷ_{k−i} + …`): every fit
    /// starts its Steiglitz–McBride passes from the nominal's poles (empty: from the
    /// equation-error fit alone).
    pub nominal_poles: Vec<f64>,
    /// The nominal's own coefficients (its `a_i`, then its input taps) held as given in every
    /// fit, only the effect's terms and an offset fitted (empty: every coefficient is refitted).
    pub kept: Vec<f64>,
    /// The highest frequency the training input excites, Hz (see [`excited_up_to_hz`]).
    pub excited_hz: f64,
}

/// Level below the input's peak power density (smoothed over [`EXCITED_SMOOTHING`] bins either
/// side) under which a frequency counts as not excited: 50 dB.
const EXCITED_FLOOR: f64 = 1e-5;
/// Bins either side a power density is averaged over (spreads a tone's leakage evenly).
const EXCITED_SMOOTHING: usize = 5;

/// The highest frequency at which the input `u` (sampled every `dt_s`) has power within
/// [`EXCITED_FLOOR`] of its peak, Hz: a feature above it is not identifiable from the record.
pub fn excited_up_to_hz(u: &[f64], dt_s: f64) -> f64 {
    use rustfft::{num_complex::Complex, FftPlanner};
    let n = u.len();
    if n < 4 {
        return 0.5 / dt_s;
    }
    let mean = u.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<Complex<f64>> = u.iter().map(|&v| Complex::new(v - mean, 0.0)).collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    let half: Vec<f64> = buf[..n / 2 + 1].iter().map(|c| c.norm_sqr()).collect();
    let smoothed: Vec<f64> = (0..half.len())
        .map(|k| {
            let (a, b) = (
                k.saturating_sub(EXCITED_SMOOTHING),
                (k + EXCITED_SMOOTHING + 1).min(half.len()),
            );
            half[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect();
    let peak = smoothed.iter().skip(1).copied().fold(0.0, f64::max);
    let top = smoothed
        .iter()
        .rposition(|&p| p >= EXCITED_FLOOR * peak)
        .unwrap_or(half.len() - 1);
    top as f64 / (n as f64 * dt_s)
}

fn range(x: &[f64]) -> (f64, f64) {
    x.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        })
}

impl Context {
    /// The context of `train` around the nominal structure `base`.
    pub fn new(base: Structure, train: &Record, scales: Scales) -> Context {
        let mut base = base;
        base.bias = true;
        let (lattice, coarse) = reading_lattice(&train.y);
        Context {
            base,
            scales,
            u_range: range(&train.u),
            y_range: range(&train.y),
            dt_s: train.dt_s,
            y_lattice: lattice,
            y_coarse: coarse,
            nominal_poles: Vec::new(),
            kept: Vec::new(),
            excited_hz: excited_up_to_hz(&train.u, train.dt_s),
        }
    }

    /// The same context whose fits start from the poles of `nominal`.
    pub fn starting_from(mut self, nominal: &Model) -> Context {
        self.nominal_poles = nominal.theta[..nominal.structure.na].to_vec();
        self
    }

    /// The same context whose fits keep the coefficients of `nominal` (whose poles they also
    /// start from) and fit only what an effect adds.
    pub fn keeping(self, nominal: &Model) -> Context {
        let mut ctx = self.starting_from(nominal);
        let s = &nominal.structure;
        ctx.kept = nominal.theta[..s.na + s.nb].to_vec();
        ctx
    }

    /// Whether the fits keep the nominal's coefficients (see [`Context::kept`]).
    pub fn keeps_nominal(&self) -> bool {
        !self.kept.is_empty()
    }

    /// Fit `structure` on `train` with `passes` refinement passes, from the nominal's poles (with
    /// its coefficients kept, a structure of other orders than the nominal's cannot be fitted).
    fn fit(&self, structure: &Structure, train: &Record, passes: usize) -> Option<Fitted> {
        if self.keeps_nominal() && (structure.na, structure.nb) != (self.base.na, self.base.nb) {
            return None;
        }
        fit_from(
            structure,
            train,
            &self.scales,
            passes,
            Some(self.nominal_poles.as_slice()).filter(|a| !a.is_empty()),
            &self.kept,
        )
    }
}

/// Histogram bins over the output's span for the lattice search (its finest step is a few bins).
const LATTICE_BINS: usize = 1 << 14;
/// Zero padding of the histogram before its transform (finer frequency grid, less scalloping).
const LATTICE_PAD: usize = 4;
/// Coarsest lattice searched, in steps over the output's span.
const LATTICE_MIN_STEPS: usize = 8;
/// Concentration (mean resultant length of the output's phase on the lattice) above which the
/// output counts as read on that lattice; the transform's peak must reach half of it.
const LATTICE_MIN_CONCENTRATION: f64 = 0.8;

/// Mean resultant length and mean phase of `y` wrapped on a lattice of `step`: 1 when every
/// sample sits on `offset + k·step`, near 0 for a smooth signal.
fn lattice_concentration(y: &[f64], step: f64) -> (f64, f64) {
    let (mut c, mut s) = (0.0, 0.0);
    for &v in y {
        let (sin, cos) = (std::f64::consts::TAU * v / step).sin_cos();
        c += cos;
        s += sin;
    }
    let n = y.len().max(1) as f64;
    ((c * c + s * s).sqrt() / n, s.atan2(c))
}

/// The coarsest lattice `offset + k·step` the samples `y` sit on (a quantizing sensor's
/// resolution, blurred a little by noise after it), or `None` for a smooth signal. The
/// concentration of y's phase on a lattice is the magnitude of the Fourier transform of y's
/// histogram at the lattice's frequency: the lowest strong peak of that transform is refined by
/// golden-section search on the samples themselves (divisors of the step fit as well, multiples
/// do not, hence the coarsest).
pub fn output_lattice(y: &[f64]) -> Option<Lattice> {
    use rustfft::num_complex::Complex;
    let (lo, hi) = range(y);
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) || y.len() < 16 {
        return None;
    }
    let centred: Vec<f64> = y.iter().map(|v| v - lo).collect();
    let width = span * (1.0 + 1e-9) / LATTICE_BINS as f64;
    let padded = LATTICE_BINS * LATTICE_PAD;
    let mut hist = vec![Complex::new(0.0, 0.0); padded];
    for v in &centred {
        let bin = ((v / width) as usize).min(LATTICE_BINS - 1);
        hist[bin].re += 1.0;
    }
    rustfft::FftPlanner::new()
        .plan_fft_forward(padded)
        .process(&mut hist);
    let n = y.len() as f64;
    let period = width * padded as f64;
    // Lattices of at least LATTICE_MIN_STEPS steps over the span and at least 4 bins a step.
    let first = LATTICE_MIN_STEPS * LATTICE_PAD;
    let last = padded / 4;
    let strength = |j: usize| hist[j].norm() / n;
    // Local peaks strong enough, coarsest first; a few levels held long give false peaks at
    // coarse steps, which the refinement on the samples rejects.
    (first..last)
        .filter(|&j| {
            strength(j) >= 0.5 * LATTICE_MIN_CONCENTRATION
                && strength(j) >= strength(j - 1)
                && strength(j) >= strength(j + 1)
        })
        .find_map(|j| {
            let f = |q: f64| -lattice_concentration(&centred, q).0;
            let (mut a, mut b) = (period / (j as f64 + 1.0), period / (j as f64 - 1.0));
            let g = (5f64.sqrt() - 1.0) / 2.0;
            for _ in 0..40 {
                let (x1, x2) = (b - g * (b - a), a + g * (b - a));
                if f(x1) < f(x2) {
                    b = x2;
                } else {
                    a = x1;
                }
            }
            let best = 0.5 * (a + b);
            let (r, phase) = lattice_concentration(&centred, best);
            (r >= LATTICE_MIN_CONCENTRATION)
                .then(|| (best, lo + best * phase / std::f64::consts::TAU))
        })
}

/// A lattice `offset + k·step`: (step, offset), unit of y.
pub type Lattice = (f64, f64);

/// The unit every difference of `y`'s values is a whole multiple of (the exact count of a
/// digital reading, whatever coarser lattice its levels keep to), or `None` when the values
/// are not exact multiples of one unit.
fn exact_unit(y: &[f64]) -> Option<f64> {
    let (lo, hi) = range(y);
    let tol = 1e-9 * lo.abs().max(hi.abs()).max(f64::MIN_POSITIVE);
    let mut values = y.to_vec();
    values.sort_by(f64::total_cmp);
    values.dedup_by(|a, b| (*a - *b).abs() <= tol);
    let gcd = |mut a: f64, mut b: f64| {
        while b > tol {
            let r = a % b;
            (a, b) = (b, if b - r <= tol { 0.0 } else { r });
        }
        a
    };
    let unit = values.windows(2).map(|w| w[1] - w[0]).reduce(gcd)?;
    (unit > 1e3 * tol).then_some(unit)
}

/// The reading's lattice of `y` and a coarser stage before it: the lattice [`output_lattice`]
/// finds, or the finer exact unit of the values when the found lattice is itself a coarser
/// stage of that unit (every level of the stage read on the unit's lattice).
pub fn reading_lattice(y: &[f64]) -> (Option<Lattice>, Option<Lattice>) {
    let Some(found) = output_lattice(y) else {
        return (None, None);
    };
    let finer = exact_unit(y)
        .filter(|&unit| unit * COARSE_MIN_RATIO < found.0)
        .and_then(|unit| {
            let reading = (unit, y[0]);
            coarse_stage(y, reading).map(|stage| (reading, stage))
        });
    match finer {
        Some((reading, stage)) => (Some(reading), Some(stage)),
        None => (Some(found), coarse_stage(y, found)),
    }
}

/// Fewest distinct levels of the reading a coarser stage is looked for in, and the widest span
/// of the reading in its own counts (a finer reading is no lattice worth a stage search).
const COARSE_MIN_LEVELS: usize = 16;
const COARSE_MAX_COUNTS: i64 = 4096;

/// Smallest coarser-stage step, in counts of the reading (a stage of nearly the reading's own
/// resolution cannot be told from it).
const COARSE_MIN_RATIO: f64 = 1.1;

/// Slack, in counts of the reading, within which a level counts as the reading of a stage point,
/// and the share of the occupied levels allowed to miss every stage point (noise flipping a
/// reading across a count's edge).
const COARSE_SLACK: f64 = 0.03;
const COARSE_MISS_SHARE: f64 = 0.03;

/// Largest share of the span's levels a coarser stage may reach (a stage that reaches nearly
/// every level is the reading itself).
const COARSE_MAX_REACH: f64 = 0.95;

/// Rounds of the offset-then-step refinement of a found stage.
const COARSE_REFINEMENTS: usize = 3;

/// Reachable levels one occupied level outside a stage's reach weighs as.
const COARSE_MISS_COST: usize = 5;

/// Levels probed before a stage candidate is checked against every level.
const COARSE_PROBES: usize = 64;

/// A coarser quantizing stage before the reading `(step, offset)` of `y`: the lattice
/// `coarse_offset + j·coarse_step` (unit of y) whose points, each rounded to the reading, are
/// the only levels the record occupies, or `None` (every level of the reading in its range is
/// reached, as a smooth signal read by that sensor alone does).
///
/// The stage's step starts from the occupied share of the reading's levels (one level in r is
/// reached when the stage's step is r counts), is searched around it and over the offset on a
/// grid fine enough that the span's top level is placed within the slack, and is refined to the
/// middle of what every level's reading allows.
pub fn coarse_stage(y: &[f64], (step, offset): Lattice) -> Option<Lattice> {
    let mut counts: BTreeMap<i64, usize> = BTreeMap::new();
    for v in y {
        *counts
            .entry(((v - offset) / step).round() as i64)
            .or_default() += 1;
    }
    let levels: Vec<f64> = counts.keys().map(|&k| k as f64).collect();
    let (first, last) = (*counts.keys().next()?, *counts.keys().next_back()?);
    let span = last - first;
    if levels.len() < COARSE_MIN_LEVELS || span > COARSE_MAX_COUNTS {
        return None;
    }
    let start = (span + 1) as f64 / levels.len() as f64;
    if start < COARSE_MIN_RATIO {
        return None;
    }
    let anchor = counts
        .iter()
        .max_by_key(|(_, n)| **n)
        .map(|(&k, _)| k as f64)?;
    let misses = |r: f64, c: f64, slack: f64, at: &mut dyn Iterator<Item = f64>| {
        at.filter(|k| {
            let j = ((k - c) / r).round();
            (c + j * r - k).abs() > 0.5 + slack
        })
        .count()
    };
    let stride = (levels.len() / COARSE_PROBES).max(1);
    let allowed = |n: usize| (COARSE_MISS_SHARE * n as f64).floor() as usize;
    let probes = levels.len().div_ceil(stride);
    let ratio_step = COARSE_SLACK / span as f64;
    let offsets = (1.0 / COARSE_SLACK).ceil() as usize;
    let (lo, hi) = ((0.7 * start).max(COARSE_MIN_RATIO), 1.2 * start);
    let mut best: Option<(usize, f64, f64)> = None;
    let mut r = lo;
    while r <= hi {
        for i in 0..offsets {
            let c = anchor + (i as f64 + 0.5) / offsets as f64 - 0.5;
            let mut probed = levels.iter().step_by(stride).copied();
            if misses(r, c, COARSE_SLACK, &mut probed) > allowed(probes)
                || misses(r, c, COARSE_SLACK, &mut levels.iter().copied()) > allowed(levels.len())
            {
                continue;
            }
            // The most specific stage: the fewest of the span's levels its points read as,
            // each occupied level none reads as counted as several.
            let reach =
                (span + 1) as usize - misses(r, c, 0.0, &mut (first..=last).map(|k| k as f64));
            let score = reach + COARSE_MISS_COST * misses(r, c, 0.0, &mut levels.iter().copied());
            if best.is_none_or(|b| score < b.0) {
                best = Some((score, r, c));
            }
        }
        r *= 1.0 + ratio_step;
    }
    let (score, r, c) = best?;
    if score as f64 > COARSE_MAX_REACH * (span + 1) as f64 {
        return None;
    }
    // Then the offset and the step in turn at the middle of the interval every level's
    // reading allows (a level k of index j reads the point c + j·r within half a count); when
    // noise leaves no common interval, the few allowed misses aside.
    let middle = |bounds: Vec<(f64, f64)>| {
        let (mut lower, mut upper): (Vec<f64>, Vec<f64>) = bounds.into_iter().unzip();
        lower.sort_by(|a, b| b.total_cmp(a));
        upper.sort_by(f64::total_cmp);
        [0, allowed(levels.len())].into_iter().find_map(|skip| {
            match (lower.get(skip), upper.get(skip)) {
                (Some(&lo), Some(&hi)) if lo <= hi => Some(0.5 * (lo + hi)),
                _ => None,
            }
        })
    };
    let (mut r, mut c) = (r, c);
    for _ in 0..COARSE_REFINEMENTS {
        let (r0, c0) = (r, c);
        let index = |k: f64| ((k - c0) / r0).round();
        c = middle(
            levels
                .iter()
                .map(|&k| (k - index(k) * r - 0.5, k - index(k) * r + 0.5))
                .collect(),
        )
        .unwrap_or(c);
        r = middle(
            levels
                .iter()
                .filter(|&&k| index(k) != 0.0)
                .map(|&k| {
                    let (a, b) = ((k - 0.5 - c) / index(k), (k + 0.5 - c) / index(k));
                    (a.min(b), a.max(b))
                })
                .collect(),
        )
        .unwrap_or(r);
    }
    (r >= COARSE_MIN_RATIO).then_some((r * step, offset + c * step))
}

/// Discrete pole of a first-order lag with time constant `tau` samples.
fn pole(tau_samples: f64) -> f64 {
    (-1.0 / tau_samples).exp()
}

/// Time constant in samples from a unit parameter, log-spaced over [lo, hi].
fn log_span(p: f64, lo: f64, hi: f64) -> f64 {
    lo * (hi / lo).powf(p.clamp(0.0, 1.0))
}

fn thresholds(r_max: f64) -> Vec<f64> {
    (1..=PLAY_OPERATORS)
        .map(|i| r_max * i as f64 / PLAY_OPERATORS as f64)
        .collect()
}

/// How a candidate effect augments the nominal's structure.
trait Augmentation {
    /// Number of continuous parameters (each searched in [0, 1]) in `ctx` (the nominal's
    /// coefficients kept or refitted, the reading's lattice).
    fn dims(self, ctx: &Context) -> usize;
    /// Discrete variants (where the effect sits, or an integer parameter).
    fn variants(self) -> Vec<&'static str>;
    /// The augmented structure for unit parameters `p` and variant `variant`.
    fn build(self, ctx: &Context, p: &[f64], variant: usize) -> Structure;
    /// The effect's physical parameters of a fitted structure.
    fn describe(self, ctx: &Context, fitted: &Fitted) -> BTreeMap<String, f64>;
}

impl Augmentation for Effect {
    fn dims(self, ctx: &Context) -> usize {
        let kept = ctx.keeps_nominal();
        match self {
            Effect::Saturation | Effect::DeadZone | Effect::RateDependentHysteresis => 2,
            // Kept, the mode's frequency and damping are searched; refitted, two more poles.
            Effect::Resonance if kept => 2,
            Effect::ActuatorLag
            | Effect::Backlash
            | Effect::StribeckFriction
            | Effect::Hysteresis
            | Effect::Creep => 1,
            // A read lattice (and its coarser stage) is found in the data; else an input step.
            Effect::Quantization => usize::from(ctx.y_lattice.is_none()),
            Effect::Delay
            | Effect::CoulombFriction
            | Effect::Resonance
            | Effect::CubicStiffness
            | Effect::Drift
            | Effect::SensorNoise
            | Effect::ParameterMismatch => 0,
        }
    }

    /// Discrete variants (where the effect sits, or an integer parameter).
    fn variants(self) -> Vec<&'static str> {
        match self {
            Effect::Saturation | Effect::Hysteresis => vec!["input", "output"],
            Effect::CoulombFriction | Effect::StribeckFriction => {
                vec!["sign of the output", "sign of the output's rate"]
            }
            Effect::Delay => vec!["samples"; MAX_EXTRA_DELAY],
            Effect::CubicStiffness => vec!["about the record's centre", "about y = 0"],
            // From rest only in the logarithmic law: one element from rest is an input lag's
            // start-up from zero drive, which is not creep.
            Effect::Creep => vec![
                "one element",
                "logarithmic, an element a decade",
                "logarithmic, from rest at zero drive",
            ],
            _ => vec![""],
        }
    }

    /// The augmented structure for unit parameters `p` and variant `variant`.
    fn build(self, ctx: &Context, p: &[f64], variant: usize) -> Structure {
        let mut s = ctx.base.clone();
        let (u0, u1) = ctx.u_range;
        let (y0, y1) = ctx.y_range;
        let du = (u1 - u0).max(1e-300);
        let dy = (y1 - y0).max(1e-300);
        let fb_lags = s.nb.clamp(1, 2);
        if ctx.keeps_nominal() {
            s.kept_taps = Some(ctx.kept[s.na..].to_vec());
        }
        match self {
            Effect::Delay => s.delay += variant + 1,
            Effect::ActuatorLag => {
                s.input = InputMap::Lag {
                    pole: pole(log_span(p[0], 0.3, 300.0)),
                }
            }
            Effect::Saturation => {
                // A limit at the training range's edge was never reached there: it is left open
                // (else the held-out part would be clipped at the training's extreme).
                let limit = |edge: f64, span: f64, inward: f64| {
                    if span > 0.0 {
                        edge + inward * span
                    } else {
                        inward * f64::NEG_INFINITY
                    }
                };
                let (lo_span, hi_span) = (p[0] * 0.45, p[1] * 0.45);
                if variant == 0 {
                    s.input = InputMap::Saturation {
                        lo: limit(u0, lo_span * du, 1.0),
                        hi: limit(u1, hi_span * du, -1.0),
                    };
                } else {
                    s.output = OutputMap::Clip {
                        lo: limit(y0 - 0.01 * dy, lo_span * dy, 1.0),
                        hi: limit(y1 + 0.01 * dy, hi_span * dy, -1.0),
                    };
                }
            }
            Effect::DeadZone => {
                s.input = InputMap::DeadZone {
                    center: ctx.scales.u_center + (p[0] - 0.5) * 0.5 * du,
                    width: p[1] * 0.3 * du,
                }
            }
            Effect::Backlash => {
                s.input = InputMap::Backlash {
                    width: p[0] * 0.3 * du,
                }
            }
            Effect::CoulombFriction => {
                s.feedback = Some((
                    Feedback::Sign {
                        rate: variant == 1,
                        width: SIGN_WIDTH,
                    },
                    fb_lags,
                ))
            }
            Effect::StribeckFriction => {
                s.feedback = Some((
                    Feedback::Stribeck {
                        rate: variant == 1,
                        width: SIGN_WIDTH,
                        vs: log_span(p[0], 0.02, 2.0),
                    },
                    fb_lags,
                ))
            }
            Effect::Hysteresis | Effect::RateDependentHysteresis => {
                let bank = thresholds(log_span(p[0], 0.05, 3.0));
                if variant == 0 {
                    s.exogenous.push(Exogenous::PlayBank {
                        thresholds: bank,
                        rate_gain: p.get(1).map_or(0.0, |g| 4.0 * g),
                        relative: ctx.keeps_nominal(),
                    });
                } else {
                    s.feedback = Some((
                        Feedback::PlayBank {
                            thresholds: bank,
                            relative: ctx.keeps_nominal(),
                        },
                        fb_lags,
                    ));
                }
            }
            Effect::Creep => {
                // One element's time constant, or the shortest of the decades, samples.
                // Variant 2 is variant 1 started at rest at zero drive.
                let (tau, elements) = if variant == 0 {
                    (log_span(p[0], 20.0, 20_000.0), 1)
                } else {
                    (log_span(p[0], 2.0, 2_000.0), CREEP_DECADES)
                };
                s.exogenous.push(Exogenous::SlowFilter {
                    poles: (0..elements)
                        .map(|i| pole(tau * 10f64.powi(i as i32)))
                        .collect(),
                    from_rest: variant >= 2,
                })
            }
            Effect::Resonance if ctx.keeps_nominal() => {
                // Cycles per sample and damping ratio, log-spaced.
                let w = std::f64::consts::TAU * log_span(p[0], 2e-3, 0.4);
                let zeta = log_span(p[1], 5e-3, RESONANCE_MAX_DAMPING);
                let r = (-zeta * w).exp();
                s.input = InputMap::Mode {
                    a1: 2.0 * r * (w * (1.0 - zeta * zeta).sqrt()).cos(),
                    a2: -r * r,
                };
            }
            Effect::Resonance => {
                s.na += 2;
                s.nb += 2;
            }
            Effect::CubicStiffness => {
                let origin = if variant == 0 {
                    ctx.scales.y_center
                } else {
                    0.0
                };
                s.feedback = Some((Feedback::Cubic { origin }, fb_lags))
            }
            Effect::Quantization => match ctx.y_lattice {
                Some((step, offset)) => {
                    s.output = OutputMap::Quantize {
                        step,
                        offset,
                        coarse: ctx.y_coarse,
                    }
                }
                None => {
                    s.input = InputMap::Quantization {
                        step: log_span(p[0], 1e-3, 0.2) * du,
                    }
                }
            },
            Effect::Drift => s.exogenous.push(Exogenous::Trend),
            // Not among the candidates (see `ALL_EFFECTS`): the nominal as it is.
            Effect::SensorNoise | Effect::ParameterMismatch => {}
        }
        s
    }

    /// The effect's physical parameters of a fitted structure.
    fn describe(self, ctx: &Context, fitted: &Fitted) -> BTreeMap<String, f64> {
        let s = &fitted.model.structure;
        let sc = &ctx.scales;
        let mut out = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            out.insert(k.to_owned(), v);
        };
        let feedback_sum = |width: usize, which: usize| -> (f64, f64) {
            let at = s.na + s.nb;
            let lags = s.feedback.as_ref().map_or(0, |f| f.1);
            let idx: Vec<usize> = (0..lags).map(|l| at + l * width + which).collect();
            let v = idx.iter().map(|&i| fitted.model.theta[i]).sum();
            let sd = idx
                .iter()
                .map(|&i| fitted.std[i].powi(2))
                .sum::<f64>()
                .sqrt();
            (v, sd)
        };
        match (self, &s.input, &s.output, &s.feedback, s.exogenous.last()) {
            (Effect::Delay, ..) => {
                let extra = s.delay - ctx.base.delay;
                put("delay_samples", extra as f64);
                put("delay_s", extra as f64 * ctx.dt_s);
            }
            (Effect::ActuatorLag, InputMap::Lag { pole }, ..) => {
                put("tau_s", -ctx.dt_s / pole.ln());
            }
            (Effect::Saturation, InputMap::Saturation { lo, hi }, ..)
            | (Effect::Saturation, _, OutputMap::Clip { lo, hi }, ..) => {
                // An open limit (never reached in training) is not reported.
                if lo.is_finite() {
                    put("lower", *lo);
                }
                if hi.is_finite() {
                    put("upper", *hi);
                }
            }
            (Effect::DeadZone, InputMap::DeadZone { center, width }, ..) => {
                put("center", *center);
                put("half_width", *width);
            }
            (Effect::Backlash, InputMap::Backlash { width }, ..) => put("half_width", *width),
            (Effect::CoulombFriction, _, _, Some(_), _) => {
                let (v, sd) = feedback_sum(1, 0);
                put("sign_gain", v);
                put("sign_gain_std", sd);
            }
            (Effect::StribeckFriction, _, _, Some((Feedback::Stribeck { rate, vs, .. }, _)), _) => {
                let (v, sd) = feedback_sum(2, 0);
                let (w, wd) = feedback_sum(2, 1);
                put("sign_gain", v);
                put("sign_gain_std", sd);
                put("stribeck_gain", w);
                put("stribeck_gain_std", wd);
                put(
                    "stribeck_velocity",
                    vs * if *rate {
                        sc.dy_scale / ctx.dt_s
                    } else {
                        sc.y_scale
                    },
                );
            }
            (Effect::Hysteresis | Effect::RateDependentHysteresis, _, _, fb, exo) => {
                let (bank, scale) = match (fb, exo) {
                    (Some((Feedback::PlayBank { thresholds, .. }, _)), _) => {
                        (thresholds, sc.y_scale)
                    }
                    (
                        _,
                        Some(Exogenous::PlayBank {
                            thresholds,
                            rate_gain,
                            ..
                        }),
                    ) => {
                        if self == Effect::RateDependentHysteresis {
                            put("rate_gain", *rate_gain);
                        }
                        (thresholds, sc.u_scale)
                    }
                    _ => return out,
                };
                put(
                    "largest_play_threshold",
                    bank.last().copied().unwrap_or(0.0) * scale,
                );
            }
            (Effect::Resonance, InputMap::Mode { a1, a2 }, ..) => {
                // z² − a1·z − a2 = 0: r² = −a2, 2r·cos θ = a1, then s = ln(r·e^{jθ})/dt.
                let r = (-a2).max(0.0).sqrt();
                let theta = (a1 / (2.0 * r).max(1e-300)).clamp(-1.0, 1.0).acos();
                let (re, im) = (r.ln(), theta);
                let wn = (re * re + im * im).sqrt() / ctx.dt_s;
                put("frequency_hz", wn / std::f64::consts::TAU);
                put("damping_ratio", -re / (wn * ctx.dt_s).max(1e-300));
            }
            (Effect::Creep, _, _, _, Some(Exogenous::SlowFilter { poles, .. })) => {
                let tau_s = |pole: &f64| -ctx.dt_s / pole.ln();
                put("tau_s", poles.first().map_or(0.0, tau_s));
                if poles.len() > 1 {
                    put("longest_tau_s", poles.last().map_or(0.0, tau_s));
                }
            }
            (Effect::CubicStiffness, ..) => {
                let (v, sd) = feedback_sum(1, 0);
                put("cubic_gain", v);
                put("cubic_gain_std", sd);
            }
            (Effect::Quantization, InputMap::Quantization { step }, ..) => put("step", *step),
            (Effect::Quantization, _, OutputMap::Quantize { step, coarse, .. }, ..) => {
                put("reading_step", *step);
                if let Some((coarse_step, _)) = coarse {
                    put("coarse_step", *coarse_step);
                }
            }
            (Effect::Drift, ..) => {
                // The trend enters the output recursion: the output drifts at its coefficient
                // times the recursion's static gain 1/(1 − Σ aᵢ).
                let i = fitted.model.theta.len() - 2;
                let static_gain = 1.0 / (1.0 - fitted.model.theta[..s.na].iter().sum::<f64>());
                let per_s = static_gain / sc.span_s;
                put("trend_per_s", fitted.model.theta[i] * per_s);
                put("trend_per_s_std", fitted.std[i] * per_s.abs());
            }
            _ => {}
        }
        out
    }
}

/// An effect fitted on the training part.
#[derive(Debug, Clone)]
pub struct EffectFit {
    /// Which effect.
    pub effect: Effect,
    /// Where it sits (`input`, `output`, …), empty when it has one place.
    pub variant: String,
    /// The augmented model.
    pub fitted: Fitted,
    /// Number of fitted parameters (coefficients and continuous effect parameters).
    pub n_params: usize,
    /// The effect's parameters in physical units (`…_std`: one standard deviation).
    pub params: BTreeMap<String, f64>,
    /// Whether the nominal's own coefficients were kept (see [`Context::kept`]).
    pub nominal_kept: bool,
    /// Where its searched parameters sit.
    pub search: Search,
}

/// A fit's searched parameters: the effect, its variant and its unit parameters (the seed grid
/// and simplex search's result), what [`Search::polish`] moves and perturbs.
#[derive(Debug, Clone)]
pub struct Search {
    /// Which effect.
    pub effect: Effect,
    /// Index of its variant in [`Augmentation::variants`].
    pub variant: usize,
    /// The unit parameters found.
    pub unit: Vec<f64>,
}

/// Step of the forward differences of [`Search::linearise`], in the unit box.
const SPREAD_STEP: f64 = 1e-2;

/// A fit's free run linearised in its free unit parameters.
struct Linearisation {
    /// The unit parameters differenced (see [`Search::free`]).
    free: Vec<usize>,
    /// Its free run on the training part.
    run: Vec<f64>,
    /// ∂run/∂unit by forward differences (samples × free parameters).
    jacobian: nalgebra::DMatrix<f64>,
    /// The physical parameters of each perturbed fit.
    moved_physical: Vec<BTreeMap<String, f64>>,
    /// The step of each difference.
    steps: Vec<f64>,
}

/// Gauss–Newton steps of [`Search::polish`], and the halvings of each before it counts as failed.
const POLISH_STEPS: usize = 3;
const POLISH_HALVINGS: usize = 2;

impl Search {
    /// The unit parameters inside the box: one at its edge is where the search put a limit the
    /// record does not reach (an open saturation limit), held there.
    fn free(&self) -> Vec<usize> {
        (0..self.unit.len())
            .filter(|&j| self.unit[j] > 0.0 && self.unit[j] < 1.0)
            .collect()
    }

    /// The fit of the point `unit` in `ctx` on `train`.
    fn fit_at(&self, ctx: &Context, train: &Record, unit: &[f64]) -> Option<Fitted> {
        ctx.fit(
            &self.effect.build(ctx, unit, self.variant),
            train,
            FINAL_PASSES,
        )
    }

    /// The free run of `fitted` (this point's fit in `ctx` on `train`) and its forward
    /// differences in each [`Search::free`] unit parameter, the nominal's coefficients refitted
    /// at each perturbed point (a profile). `None` when nothing is free or a run fails.
    fn linearise(&self, ctx: &Context, train: &Record, fitted: &Fitted) -> Option<Linearisation> {
        let free = self.free();
        if free.is_empty() {
            return None;
        }
        let run = fitted.model.simulate(train)?;
        let mut jacobian = nalgebra::DMatrix::<f64>::zeros(train.len(), free.len());
        let mut moved_physical = Vec::with_capacity(free.len());
        let mut steps = Vec::with_capacity(free.len());
        for (column, &j) in free.iter().enumerate() {
            let mut moved = self.unit.clone();
            let h = if moved[j] + SPREAD_STEP <= 1.0 {
                SPREAD_STEP
            } else {
                -SPREAD_STEP
            };
            moved[j] += h;
            let refit = self.fit_at(ctx, train, &moved)?;
            let shifted = refit.model.simulate(train)?;
            for (k, (s1, s0)) in shifted.iter().zip(&run).enumerate() {
                jacobian[(k, column)] = (s1 - s0) / h;
            }
            moved_physical.push(self.effect.describe(ctx, &refit));
            steps.push(h);
        }
        Some(Linearisation {
            free,
            run,
            jacobian,
            moved_physical,
            steps,
        })
    }

    /// Polish the searched point by damped Gauss–Newton steps on the training free-run error of
    /// the final fit (the search scores fits of one refinement pass; the final fit's optimum
    /// lies a little aside): `fitted` (this point's fit in `ctx` on `train`) and the point move
    /// while the error falls. Returns the physical parameters of the point reached, each with
    /// its spread (see [`Search::with_spreads`]).
    pub fn polish(
        &mut self,
        ctx: &Context,
        train: &Record,
        fitted: &mut Fitted,
    ) -> BTreeMap<String, f64> {
        let mut lin = self.linearise(ctx, train, fitted);
        for _ in 0..POLISH_STEPS {
            let Some(at) = &lin else {
                break;
            };
            if !self.gauss_newton_step(ctx, train, fitted, at) {
                break;
            }
            lin = self.linearise(ctx, train, fitted);
        }
        self.with_spreads(ctx, train, fitted, lin.as_ref())
    }

    /// One damped Gauss–Newton step from the linearisation `at` of `fitted`: whether it lowered
    /// the training error (then `fitted` and the point have moved).
    fn gauss_newton_step(
        &mut self,
        ctx: &Context,
        train: &Record,
        fitted: &mut Fitted,
        at: &Linearisation,
    ) -> bool {
        let residual = nalgebra::DVector::from_iterator(
            train.len(),
            train.y.iter().zip(&at.run).map(|(y, s)| y - s),
        );
        let jt = at.jacobian.transpose();
        let Some(inverse) = (&jt * &at.jacobian).try_inverse() else {
            return false;
        };
        let delta = inverse * (jt * residual);
        let mut step = 1.0;
        for _ in 0..=POLISH_HALVINGS {
            let mut moved = self.unit.clone();
            for (&j, d) in at.free.iter().zip(delta.iter()) {
                // Kept inside the box: an edge is an open limit, not a nearby value.
                moved[j] = (moved[j] + step * d).clamp(SPREAD_STEP, 1.0 - SPREAD_STEP);
            }
            let refit = self.fit_at(ctx, train, &moved);
            if let Some(refit) = refit.filter(|r| r.train_rms < fitted.train_rms) {
                *fitted = refit;
                self.unit = moved;
                return true;
            }
            step *= 0.5;
        }
        false
    }

    /// The physical parameters of `fitted` (this point's fit in `ctx`, linearised as `lin` on
    /// `train`) with one standard deviation of each that has none yet, as `…_std`: the
    /// Gauss–Newton covariance of the training free-run residual in the free unit parameters
    /// (see [`Search::linearise`]), carried to the physical parameters by their forward
    /// differences; infinite for a parameter the record cannot see. Without a linearisation
    /// (nothing free, or a perturbed fit failed), the parameters alone.
    fn with_spreads(
        &self,
        ctx: &Context,
        train: &Record,
        fitted: &Fitted,
        lin: Option<&Linearisation>,
    ) -> BTreeMap<String, f64> {
        let physical = self.effect.describe(ctx, fitted);
        let Some(lin) = lin else {
            return physical;
        };
        let d = lin.steps.len();
        let covariance = gauss_newton_covariance(&lin.jacobian, &lin.run, &train.y);
        let mut out = physical.clone();
        for (name, value) in &physical {
            let std_name = format!("{name}_std");
            if name.ends_with("_std") || physical.contains_key(&std_name) {
                continue;
            }
            let gradient: Vec<f64> = (0..d)
                .map(|j| {
                    lin.moved_physical[j]
                        .get(name)
                        .map_or(0.0, |v| (v - value) / lin.steps[j])
                })
                .collect();
            let variance: f64 = (0..d)
                .flat_map(|i| (0..d).map(move |j| (i, j)))
                .filter(|&(i, j)| gradient[i] != 0.0 && gradient[j] != 0.0)
                .map(|(i, j)| gradient[i] * covariance[(i, j)] * gradient[j])
                .sum();
            out.insert(std_name, variance.abs().sqrt());
        }
        out
    }
}

/// Nelder–Mead on the unit box (a few lines; no optimiser crate needed for ≤ 2 parameters).
pub(super) fn nelder_mead(
    f: &mut impl FnMut(&[f64]) -> f64,
    start: &[f64],
    step: f64,
    evals: usize,
) -> (Vec<f64>, f64) {
    let n = start.len();
    let clamp = |x: Vec<f64>| x.into_iter().map(|v| v.clamp(0.0, 1.0)).collect::<Vec<_>>();
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    let s0 = clamp(start.to_vec());
    simplex.push((s0.clone(), f(&s0)));
    for i in 0..n {
        let mut x = s0.clone();
        x[i] = if x[i] + step <= 1.0 {
            x[i] + step
        } else {
            x[i] - step
        };
        let v = f(&x);
        simplex.push((x, v));
    }
    let mut used = n + 1;
    while used < evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let worst = simplex[n].clone();
        let centroid: Vec<f64> = (0..n)
            .map(|j| simplex[..n].iter().map(|s| s.0[j]).sum::<f64>() / n as f64)
            .collect();
        let towards = |t: f64| -> Vec<f64> {
            clamp(
                (0..n)
                    .map(|j| centroid[j] + t * (worst.0[j] - centroid[j]))
                    .collect(),
            )
        };
        let xr = towards(-1.0);
        let fr = f(&xr);
        used += 1;
        if fr < simplex[0].1 {
            let xe = towards(-2.0);
            let fe = f(&xe);
            used += 1;
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            let xc = towards(0.5);
            let fc = f(&xc);
            used += 1;
            if fc < worst.1 {
                simplex[n] = (xc, fc);
            } else {
                let best = simplex[0].0.clone();
                for s in simplex.iter_mut().skip(1) {
                    s.0 = (0..n).map(|j| best[j] + 0.5 * (s.0[j] - best[j])).collect();
                    s.1 = f(&s.0);
                    used += 1;
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex.swap_remove(0)
}

/// Refinement passes of each fit during the parameter search, and of the final fit.
const SEARCH_PASSES: usize = 1;
const FINAL_PASSES: usize = REFINE_PASSES;

/// Evaluations of the simplex search after the seed grid.
const SIMPLEX_EVALS: usize = 16;

/// Evaluations a parameter of the simplex search on the nominal as given: a fit there is a
/// least squares of the effect's few terms alone, cheap enough to place the effect's parameters
/// to the noise floor (a saturation's limits to a hundredth of a volt instead of half a volt).
const KEPT_SIMPLEX_EVALS_PER_DIMENSION: usize = 30;

/// Fit `effect` on `train`: every variant and a seed grid of its parameters scored by free-run
/// training error (fits with one refinement pass), a simplex search from the best seed, then the final
/// fit with full refinement.
pub fn fit_effect(effect: Effect, ctx: &Context, train: &Record) -> Option<EffectFit> {
    let dims = effect.dims(ctx);
    let seeds: Vec<Vec<f64>> = match dims {
        0 => vec![vec![]],
        1 => [0.05, 0.25, 0.5, 0.75, 0.95]
            .iter()
            .map(|&v| vec![v])
            .collect(),
        _ => {
            let g = [0.1, 0.5, 0.9];
            g.iter()
                .flat_map(|&a| g.iter().map(move |&b| vec![a, b]))
                .collect()
        }
    };
    let score = |p: &[f64], v: usize| {
        ctx.fit(&effect.build(ctx, p, v), train, SEARCH_PASSES)
            .map_or(f64::INFINITY, |f| f.train_rms)
    };
    let mut best: Option<(f64, Vec<f64>, usize)> = None;
    for (v, _) in effect.variants().iter().enumerate() {
        for p in &seeds {
            let e = score(p, v);
            if best.as_ref().is_none_or(|b| e < b.0) {
                best = Some((e, p.clone(), v));
            }
        }
    }
    let (mut e, mut p, variant) = best?;
    if dims > 0 {
        let mut f = |x: &[f64]| score(x, variant);
        let evals = if ctx.keeps_nominal() {
            KEPT_SIMPLEX_EVALS_PER_DIMENSION * dims
        } else {
            SIMPLEX_EVALS
        };
        let (x, fx) = nelder_mead(&mut f, &p, 0.1, evals);
        if fx < e {
            (p, e) = (x, fx);
        }
    }
    if !e.is_finite() {
        return None;
    }
    let structure = effect.build(ctx, &p, variant);
    let fitted = ctx.fit(&structure, train, FINAL_PASSES)?;
    let params = effect.describe(ctx, &fitted);
    Some(EffectFit {
        effect,
        variant: effect.variants()[variant].to_owned(),
        n_params: structure.n_coefficients() - ctx.kept.len()
            + dims
            + usize::from(effect == Effect::Delay),
        params,
        fitted,
        nominal_kept: ctx.keeps_nominal(),
        search: Search {
            effect,
            variant,
            unit: p,
        },
    })
}

/// How close to an edge of the unit search box a searched parameter counts as at its bound.
const AT_BOUND: f64 = 1e-3;
/// Share of the training samples a saturation must clip, or a dead zone hold, to be seen.
const MIN_SHARE_AFFECTED: f64 = 0.01;

/// Why the fitted effect `fit` is not identifiable from the training record `train` in `ctx`,
/// if it is not: a saturation that clips or a dead zone that holds under 1 % of the training
/// samples, a resonance above the band the input excites or with its frequency or damping at
/// the search bound, the longest delay searched, or another effect's searched parameter at the
/// lower edge of its box (where the effect, or its rate-dependent part, vanishes: the record
/// does not show it). A size at the upper edge is an effect larger than the search, still the
/// effect.
pub fn unidentifiable(fit: &EffectFit, ctx: &Context, train: &Record) -> Option<String> {
    let unit = &fit.search.unit;
    let at_bound = |j: usize| {
        unit.get(j)
            .is_some_and(|&p| p <= AT_BOUND || p >= 1.0 - AT_BOUND)
    };
    let share = |hit: &dyn Fn(f64) -> bool, x: &[f64]| {
        x.iter().filter(|&&v| hit(v)).count() as f64 / x.len().max(1) as f64
    };
    let s = &fit.fitted.model.structure;
    match fit.effect {
        Effect::Saturation => {
            let (lo, hi, x) = match (&s.input, &s.output) {
                (InputMap::Saturation { lo, hi }, _) => (*lo, *hi, &train.u),
                (_, OutputMap::Clip { lo, hi }) => (*lo, *hi, &train.y),
                _ => return None,
            };
            let clipped = share(&|v| v < lo || v > hi, x);
            (clipped < MIN_SHARE_AFFECTED).then(|| {
                format!(
                    "its limits clip {:.2} % of the training samples: never reached",
                    clipped * 100.0
                )
            })
        }
        Effect::DeadZone => {
            let InputMap::DeadZone { center, width } = s.input else {
                return None;
            };
            let inside = share(&|v| (v - center).abs() < width, &train.u);
            (inside < MIN_SHARE_AFFECTED).then(|| {
                format!(
                    "the input is inside its band in {:.2} % of the training samples",
                    inside * 100.0
                )
            })
        }
        Effect::Resonance => {
            if let Some(&f) = fit.params.get("frequency_hz") {
                if f > ctx.excited_hz {
                    return Some(format!(
                        "at {f:.4} Hz, above the {:.4} Hz the input excites",
                        ctx.excited_hz
                    ));
                }
            }
            (0..unit.len())
                .any(at_bound)
                .then(|| "its frequency or damping at the search bound".into())
        }
        Effect::Delay => (fit.search.variant + 1 == MAX_EXTRA_DELAY).then(|| {
            format!("{MAX_EXTRA_DELAY} samples, the longest searched")
        }),
        _ => unit
            .iter()
            .any(|&p| p <= AT_BOUND)
            .then(|| "a searched parameter at the lower edge of its search box, where the effect vanishes".into()),
    }
}

/// Whether `effect` can be added on top of `ctx`'s base without taking a place the base already
/// fills (its input map, its output map, its output-history feature), in every variant.
pub fn composes(effect: Effect, ctx: &Context) -> bool {
    let p = vec![0.5; effect.dims(ctx)];
    let b = &ctx.base;
    (0..effect.variants().len()).all(|v| {
        let s = effect.build(ctx, &p, v);
        (b.input == InputMap::Identity || s.input == b.input)
            && (b.output == OutputMap::Identity || s.output == b.output)
            && (b.feedback.is_none() || s.feedback == b.feedback)
    })
}

/// Damping ratio below which a complex pole pair counts as a resonance.
const RESONANCE_MAX_DAMPING: f64 = 0.3;

/// Continuous-time (natural frequency in Hz, damping ratio) of each complex pole pair of the
/// output recursion `y_k = Σ a_i·y_{k−i} + …`, sampled at `dt_s`.
fn complex_modes(a: &[f64], dt_s: f64) -> Vec<(f64, f64)> {
    if a.len() < 2 {
        return Vec::new();
    }
    // The characteristic polynomial z^n − a_1·z^(n−1) − … − a_n.
    let characteristic: Vec<f64> = std::iter::once(1.0).chain(a.iter().map(|v| -v)).collect();
    let Some(poles) = super::nominal::polynomial_roots(&characteristic) else {
        return Vec::new();
    };
    poles
        .iter()
        .filter(|z| z.im > 1e-9 && z.norm() > 0.0)
        .map(|z| {
            let s = z.ln() / dt_s;
            let wn = s.norm();
            (wn / std::f64::consts::TAU, -s.re / wn)
        })
        .collect()
}

/// The lightly damped mode `augmented` has beyond those of `base` (each base mode takes away
/// the augmented mode nearest to it in frequency): (frequency Hz, damping ratio), or `None`.
fn added_mode(base: &[f64], augmented: &[f64], dt_s: f64) -> Option<(f64, f64)> {
    let mut modes = complex_modes(augmented, dt_s);
    for (f, _) in complex_modes(base, dt_s) {
        if let Some(i) = (0..modes.len())
            .min_by(|&i, &j| (modes[i].0 - f).abs().total_cmp(&(modes[j].0 - f).abs()))
        {
            modes.swap_remove(i);
        }
    }
    modes
        .into_iter()
        .filter(|m| m.1 < RESONANCE_MAX_DAMPING)
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Keep a `resonance` fit only when it is the nominal kept with a searched mode, or when its two
/// added poles are a lightly damped pair that
/// `recalibrated` (the nominal's own structure refitted) does not have — two more poles fit any
/// extra dynamics — and put the pair's frequency and damping among its parameters.
pub fn confirm_resonance(resonance: &mut EffectFit, recalibrated: &Fitted, ctx: &Context) -> bool {
    if resonance.nominal_kept {
        // The mode is the fit's own, its damping bounded by the search.
        return true;
    }
    let augmented = &resonance.fitted.model;
    let Some((frequency_hz, damping)) = added_mode(
        &recalibrated.model.theta[..recalibrated.model.structure.na],
        &augmented.theta[..augmented.structure.na],
        ctx.dt_s,
    ) else {
        return false;
    };
    resonance.params.insert("frequency_hz".into(), frequency_hz);
    resonance.params.insert("damping_ratio".into(), damping);
    true
}

/// The generic flexible model: the nominal's structure plus a polynomial NARX in
/// (y_k, y_{k-1}, u_k) — an upper bound of what a smooth augmentation explains.
pub fn fit_flexible(ctx: &Context, train: &Record) -> Option<Fitted> {
    let mut s = ctx.base.clone();
    s.feedback = Some((Feedback::Polynomial, 1));
    ctx.fit(&s, train, FINAL_PASSES)
}

/// The nominal's own structure refitted (with a constant term): what recalibration alone gives.
/// The fit starts from the nominal's poles, again from those of each of `starts` (the effects'
/// refits: the criterion of lightly damped dynamics has many basins, and a recalibration stuck
/// in another one than the machine's would pass for an effect), and is refined from each start's
/// own linear part; the lowest training error wins.
pub fn fit_recalibrated(ctx: &Context, train: &Record, starts: &[&Fitted]) -> Option<Fitted> {
    let (na, nb) = (ctx.base.na, ctx.base.nb);
    let from_poles = starts
        .iter()
        .filter(|f| f.model.structure.na == na)
        .map(|f| {
            Context {
                nominal_poles: f.model.theta[..na].to_vec(),
                ..ctx.clone()
            }
            .fit(&ctx.base, train, FINAL_PASSES)
        });
    // A start's own linear part (poles, input taps, constant): a fit whose effect came out
    // negligible is the recalibration in another basin, and refining it there keeps that.
    let from_linear_part = starts
        .iter()
        .filter(|f| (f.model.structure.na, f.model.structure.nb) == (na, nb))
        .map(|f| {
            let theta = &f.model.theta;
            let bias = if f.model.structure.bias {
                theta.last().copied().unwrap_or(0.0)
            } else {
                0.0
            };
            let mut linear = theta[..na + nb].to_vec();
            linear.push(bias);
            refine_from(
                Model {
                    structure: ctx.base.clone(),
                    theta: linear,
                    scales: ctx.scales,
                },
                train,
                FINAL_PASSES,
            )
        });
    std::iter::once(ctx.fit(&ctx.base, train, FINAL_PASSES))
        .chain(from_poles)
        .chain(from_linear_part)
        .flatten()
        .min_by(|a, b| a.train_rms.total_cmp(&b.train_rms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A smooth signal read by a quantizing sensor (a little noise after it) gives back the
        /// sensor's step and a point of its lattice.
        #[test]
        fn lattice_of_a_quantized_reading(step in 1e-3f64..1.0, offset in -1.0f64..1.0, f in 0.001f64..0.05) {
            let amplitude = 60.0 * step;
            let y: Vec<f64> = (0..3000)
                .map(|k| {
                    let x = amplitude * (f * k as f64).sin() + 0.3 * amplitude * (2.7 * f * k as f64).cos();
                    offset + step * ((x - offset) / step).round() + 0.01 * step * ((k * 7919 % 13) as f64 / 13.0 - 0.5)
                })
                .collect();
            let (s, o) = output_lattice(&y).expect("a lattice");
            prop_assert!((s - step).abs() <= 1e-3 * step, "step {s} for {step}");
            let k = (o - offset) / step;
            prop_assert!((k - k.round()).abs() <= 0.02, "offset {o} off the lattice at {offset}");
        }
    }

    /// A smooth signal through a stage of `ratio` counts, then read on a lattice of `step`.
    fn staged_reading(step: f64, ratio: f64, stage_offset: f64, f: f64) -> Vec<f64> {
        let amplitude = 150.0 * step;
        let coarse = ratio * step;
        (0..3000)
            .map(|k| {
                let x =
                    amplitude * (f * k as f64).sin() + 0.3 * amplitude * (2.7 * f * k as f64).cos();
                let staged = stage_offset + coarse * ((x - stage_offset) / coarse).round();
                step * (staged / step).round()
            })
            .collect()
    }

    proptest! {
        // Each case searches a stage over thousands of steps and offsets.
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// A stage coarser than the reading is found with its step within 2 % (a single slow
        /// sweep near a whole ratio fits either side of it), and 95 % of the samples read as
        /// its nearest point would be.
        #[test]
        fn coarser_stage_before_the_reading(ratio in 1.3f64..8.0, phase in 0.0f64..1.0, f in 0.002f64..0.02) {
            let step = 1.7e-4;
            let y = staged_reading(step, ratio, phase * ratio * step, f);
            let (s, o) = coarse_stage(&y, (step, 0.0)).expect("a coarser stage");
            prop_assert!((s / step - ratio).abs() <= 0.02 * ratio, "step {} counts for {ratio}", s / step);
            let read = |v: f64| step * ((o + s * ((v - o) / s).round()) / step).round();
            let agree = y.iter().filter(|&&v| (read(v) - v).abs() < 0.5 * step).count();
            prop_assert!(agree as f64 >= 0.95 * y.len() as f64, "{agree} of {} levels", y.len());
        }

        /// A smooth signal read by the sensor alone has no coarser stage.
        #[test]
        fn no_stage_in_a_reading_alone(f in 0.002f64..0.02) {
            let y = staged_reading(1.7e-4, 1.0, 0.0, f);
            prop_assert_eq!(coarse_stage(&y, (1.7e-4, 0.0)), None);
        }
    }

    /// A saturation limit at the training range's edge (never reached there) is left open, so
    /// that the held-out part is not clipped at the training's extreme; the other stays inside.
    #[test]
    fn a_saturation_limit_not_reached_in_training_is_open() {
        let u: Vec<f64> = (0..400).map(|k| (k as f64 * 0.05).sin()).collect();
        let train = Record::new("train", 0.01, u.clone(), u);
        let ctx = Context::new(Structure::linear(1, 1, 1), &train, Scales::of(&train));
        match Effect::Saturation.build(&ctx, &[0.0, 0.5], 0).input {
            InputMap::Saturation { lo, hi } => {
                assert_eq!(lo, f64::NEG_INFINITY);
                assert!(hi.is_finite() && hi < 1.0, "{hi}");
            }
            other => panic!("input saturation expected, got {other:?}"),
        }
        match Effect::Saturation.build(&ctx, &[0.5, 0.0], 1).output {
            OutputMap::Clip { lo, hi } => {
                assert!(lo.is_finite() && lo > -1.0, "{lo}");
                assert_eq!(hi, f64::INFINITY);
            }
            other => panic!("output clip expected, got {other:?}"),
        }
    }

    #[test]
    fn smooth_signal_has_no_lattice() {
        let y: Vec<f64> = (0..3000)
            .map(|k| (0.013 * k as f64).sin() + 0.2 * (0.0371 * k as f64).cos())
            .collect();
        assert_eq!(output_lattice(&y), None);
    }

    #[test]
    fn added_mode_is_the_lightly_damped_pair_beyond_the_nominal() {
        // A sampled pair with ωn and ζ: poles exp((−ζ ± j·√(1−ζ²))·ωn·dt).
        let dt = 1e-3;
        let pair = |f_hz: f64, zeta: f64| {
            let wn = std::f64::consts::TAU * f_hz;
            let (re, im) = (-zeta * wn * dt, (1.0 - zeta * zeta).sqrt() * wn * dt);
            let r = re.exp();
            // z² − 2r·cos(im)·z + r²: y_k = a1·y_{k−1} + a2·y_{k−2}.
            [2.0 * r * im.cos(), -r * r]
        };
        let nominal = pair(9.0, 0.16);
        let mode = pair(40.0, 0.02);
        // The product of the two polynomials, as recursion coefficients.
        let p = [1.0, -nominal[0], -nominal[1]];
        let q = [1.0, -mode[0], -mode[1]];
        let mut prod = [0.0; 5];
        for (i, a) in p.iter().enumerate() {
            for (j, b) in q.iter().enumerate() {
                prod[i + j] += a * b;
            }
        }
        let augmented: Vec<f64> = prod[1..].iter().map(|c| -c).collect();
        let (f, zeta) = added_mode(&nominal, &augmented, dt).expect("a mode");
        assert!(
            (f - 40.0).abs() < 1e-6 && (zeta - 0.02).abs() < 1e-6,
            "{f} Hz, ζ {zeta}"
        );
        // An extra real pole (a lag) is no resonance.
        let lag = 0.9;
        let with_lag = [
            nominal[0] + lag,
            nominal[1] - lag * nominal[0],
            -lag * nominal[1],
        ];
        assert_eq!(added_mode(&nominal, &with_lag, dt), None);
    }
}
