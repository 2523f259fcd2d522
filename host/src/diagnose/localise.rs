//! Where the gap lies: the nominal's held-out residual broken down by time segment, frequency
//! band and operating region, each with its share of the gap, the share it would hold were the
//! gap spread as the samples (or the excitation) are, and their ratio, the concentration
//! (`lift`); the parts covering at most half of the record are ranked by lift. And residual
//! tests.
//!
//! The operating regions are judged on the *input-referred* residual: the output residual
//! deconvolved by the nominal's frequency response (an ARX fit of the nominal's own free run,
//! so any nominal will do) with a Wiener filter, which undoes the plant's ringing (a lightly
//! damped plant spreads an error at one instant over its whole settling time) without
//! amplifying the noise where the plant passes little. A clipped drive's error is the clipped
//! part itself (`input_near_limits`: its energy); a dead zone removes the drive's slope about
//! zero, a backlash, a play or a friction switches at a reversal (`input_near_zero`,
//! `input_reversal`, `velocity_reversal`, `low_velocity`: the energy of its change across the
//! window). Each region's share is compared with the share of the input's own energy (or
//! change) it holds, so that a wrong gain, whose error follows the input, concentrates nowhere.
//! `early`/`late` are judged on the straight line in time the output residual holds (a drift's
//! gap), the bands on the output residual's spectrum against the input's.

use super::data::Record;
use super::effects::{Context, Effect};
use crate::identify::lsq::solve;
use nalgebra::{DMatrix, DVector};
use rustfft::{num_complex::Complex, FftPlanner};
use serde::Serialize;

/// The kind of an operating region or band (`where.regions[].kind`, `where.bands[].kind`).
/// More may be added; none is ever renamed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RegionKind {
    /// |u − u₀| within [`NEAR_ZERO_SHARE`] of the drive range, u₀ the input's zero force (see
    /// [`Windows::input_zero`]): dead zone, Coulomb breakaway.
    InputNearZero,
    /// u within [`NEAR_LIMITS_SHARE`] of the drive range from either end: saturation.
    InputNearLimits,
    /// Within the window of an input direction change: backlash, hysteresis.
    InputReversal,
    /// Within the window of a sign change of the output's rate: friction.
    VelocityReversal,
    /// The slowest [`LOW_VELOCITY_QUANTILE`] of the smoothed output rate: stiction.
    LowVelocity,
    /// Above the excited band: harmonics, noise.
    HighFrequency,
    /// The excited band (where the input's energy is).
    Excited,
    /// Below the excited band: drift, creep.
    LowFrequency,
    /// The first [`EDGE_SHARE`] of the record.
    Early,
    /// The last [`EDGE_SHARE`] of the record: drift, creep.
    Late,
}

impl RegionKind {
    /// The region kinds where `effect`'s gap concentrates (empty: none of them does).
    pub fn of(effect: Effect) -> &'static [RegionKind] {
        use RegionKind as K;
        match effect {
            Effect::Saturation => &[K::InputNearLimits],
            Effect::DeadZone => &[K::InputNearZero],
            Effect::Backlash | Effect::Hysteresis | Effect::RateDependentHysteresis => {
                &[K::InputReversal]
            }
            Effect::CoulombFriction | Effect::StribeckFriction => {
                &[K::VelocityReversal, K::LowVelocity]
            }
            Effect::Drift | Effect::Creep => &[K::Late, K::LowFrequency],
            Effect::Delay
            | Effect::ActuatorLag
            | Effect::Resonance
            | Effect::CubicStiffness
            | Effect::Quantization
            | Effect::SensorNoise
            | Effect::ParameterMismatch => &[],
        }
    }

    /// The kind's name in the JSON.
    pub fn name(self) -> &'static str {
        use RegionKind as K;
        match self {
            K::InputNearZero => "input_near_zero",
            K::InputNearLimits => "input_near_limits",
            K::InputReversal => "input_reversal",
            K::VelocityReversal => "velocity_reversal",
            K::LowVelocity => "low_velocity",
            K::HighFrequency => "high_frequency",
            K::Excited => "excited",
            K::LowFrequency => "low_frequency",
            K::Early => "early",
            K::Late => "late",
        }
    }
}

/// What a part's `share` is a share of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// The energy of the output residual (time segments).
    OutputResidual,
    /// The energy of the straight line in time fitted to the output residual, over the
    /// residual's whole energy (`early`, `late`: a drift's gap, not one the input's content
    /// happens to bunch in time).
    OutputTrend,
    /// The energy of the input-referred residual (`input_near_limits`: a clipped drive's error
    /// is the clipped part itself).
    InputReferred,
    /// The energy of the change of the input-referred residual across the window
    /// (`input_near_zero`, `input_reversal`, `velocity_reversal`, `low_velocity`).
    InputReferredChange,
    /// The periodogram of the output residual (bands).
    ResidualSpectrum,
}

/// One part of the held-out record and its share of the gap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Part {
    /// What the part is.
    pub label: String,
    /// The region's or band's kind (absent for time segments).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kind: Option<RegionKind>,
    /// Start, s (time segments, early/late) or lower band edge, Hz (bands); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub from: Option<f64>,
    /// End, s, or upper band edge, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to: Option<f64>,
    /// What `share` is a share of.
    pub measure: Measure,
    /// Share of the gap (of `measure`'s energy) in this part (0–1).
    pub share: f64,
    /// What share of the gap the part would hold if the gap were spread as the samples or as
    /// the excitation is (0–1): for regions on the input-referred residual the larger of the
    /// share of the samples and the share of the input's energy about its mean (level) or of its
    /// change across the window (change) — a gap proportional to the input, a wrong gain, then
    /// has no lift; for time segments the share of the samples; for bands the larger of the
    /// band's share of the input's energy and its share of the spectrum's bins widened by three
    /// standard deviations of a white residual's share (a white residual has no lift in a band).
    pub fraction: f64,
    /// Share of the samples (or of the spectrum's bins, for bands) the part covers (0–1).
    pub sample_fraction: f64,
    /// Concentration `share / fraction` (1: the gap is spread as the samples are).
    pub lift: f64,
    /// Place by lift within its list (1: most concentrated); absent when the part covers more
    /// than [`MAX_FRACTION`] of the samples (`sample_fraction`: it is then no localisation) or
    /// is empty.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rank: Option<usize>,
    /// Nominal's RMS output error within the part.
    pub rms_before: f64,
    /// RMS output error of the verdict's model within the part.
    pub rms_after: f64,
    /// The part's runs of held-out samples, half-open `[start, end)` (regions and time
    /// segments; for the report's pictures, not in the JSON).
    #[serde(skip)]
    pub samples: Vec<(usize, usize)>,
}

/// The windows and thresholds the regions were drawn with, chosen from the record by one rule
/// for every record (`where.windows`).
#[derive(Debug, Clone, Serialize)]
pub struct Windows {
    /// Half-width of a reversal region and of the smoothing, samples: an eighth of the period
    /// of the excited band's upper edge, at least the nominal's input taps + 1 and 2.
    pub half_width_samples: usize,
    /// The same, s.
    pub half_width_s: f64,
    /// Half-width of the moving average smoothing the input-referred residual and the output
    /// rate, samples (half the window's).
    pub smoothing_half_width_samples: usize,
    /// The input's zero force u₀ of `input_near_zero`: 0 when the training drive range
    /// straddles 0 (a bipolar drive: zero force is u = 0), else the centre of the drive range
    /// (a unipolar drive, e.g. a piezo's 0–150 V, whose zero force is outside the record; a
    /// dead zone or breakaway then sits about the drive's operating centre).
    pub input_zero: f64,
    /// Half-width of `input_near_zero`, in u's unit ([`NEAR_ZERO_SHARE`] of the range).
    pub near_zero_half_width: f64,
    /// Depth of `input_near_limits` from each end, in u's unit.
    pub near_limits_depth: f64,
    /// Reversal threshold on u (a direction change counts once u has come back this far from
    /// its extreme): 4 noise standard deviations, at least [`REVERSAL_SHARE`] of the range.
    pub input_reversal_threshold: f64,
    /// The same on y.
    pub output_reversal_threshold: f64,
    /// Upper bound of `low_velocity` on the smoothed |dy/dt|, y's unit per s.
    pub low_velocity_bound_per_s: f64,
    /// The excited band (5–95 % of the held-out input's energy), Hz.
    pub excited_band_hz: (f64, f64),
    /// The nominal's coefficients `a_i` (output lags) and `b_j` (input taps) by which the
    /// residual is referred to the input (empty: it is not).
    pub nominal_a: Vec<f64>,
    /// See `nominal_a`.
    pub nominal_b: Vec<f64>,
}

/// The breakdown of the contract's `where`.
#[derive(Debug, Clone, Serialize)]
pub struct Localisation {
    /// Ten equal time segments, each labelled by what happens in it: `step` (an input jump of
    /// over 20 % of its range), `hold` (input nearly constant), `reversal` (a few output-rate
    /// reversals), `oscillation` (many), `transient` (none).
    pub time_segments: Vec<Part>,
    /// The residual spectrum below, in and above the excited band.
    pub bands: Vec<Part>,
    /// Operating regions (they may overlap), most concentrated first.
    pub regions: Vec<Part>,
    /// How the regions were drawn.
    pub windows: Windows,
    /// The nominal's residual referred to the input (for the report's pictures; not in the JSON).
    #[serde(skip)]
    pub input_referred_before: Vec<f64>,
    /// The verdict model's residual referred to the input the same way.
    #[serde(skip)]
    pub input_referred_after: Vec<f64>,
}

/// Whether the localisation bears out a named effect (see [`Localisation::support`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Support {
    /// The most concentrated region or band (lift ≥ [`CONCENTRATED`]) is of one of the
    /// effect's kinds.
    Agrees {
        /// That region.
        region: Part,
    },
    /// The effect has region kinds, but the most concentrated region is of another kind, or
    /// none reaches [`CONCENTRATED`]: evidence against the effect.
    Disagrees {
        /// The effect's own best region (by lift), if the record has one of its kinds.
        expected: Option<Part>,
        /// The most concentrated region or band, if any reaches [`CONCENTRATED`].
        top: Option<Part>,
    },
    /// The effect has no region kind (delay, resonance, …): the localisation says nothing.
    NoRegionKind,
}

/// Residual tests of the nominal on the held-out part.
#[derive(Debug, Clone, Serialize)]
pub struct ResidualTests {
    /// Largest |autocorrelation| of the residual over lags 1..=20.
    pub whiteness_max_autocorrelation: f64,
    /// 95 % bound for a white residual (1.96/√N).
    pub white_bound: f64,
    /// Largest |input–residual cross-correlation| over lags −20..=20.
    pub input_cross_correlation: f64,
    /// Lag of that peak, samples (positive: the residual follows the input).
    pub input_cross_correlation_lag: i64,
    /// Largest |autocorrelation| of the squared (centred) residual over lags 1..=20.
    pub squared_residual_correlation: f64,
    /// Share of the residual energy a straight line in time explains (drift).
    pub trend_share: f64,
    /// Frequency of the residual's spectral peak, Hz.
    pub peak_frequency_hz: f64,
    /// Peak bin power over median bin power (narrow band when large).
    pub peak_to_median: f64,
}

const SEGMENTS: usize = 10;
const MAX_LAG: usize = 20;
/// Concentration (share of the gap over share of the samples) that counts as a finding.
pub const CONCENTRATED: f64 = 1.5;
/// A part covering more of the samples than this is no localisation (listed, not ranked).
pub const MAX_FRACTION: f64 = 0.5;
/// Half-width of `input_near_zero`, share of the drive range (dead zones of 2–10 % of it).
pub const NEAR_ZERO_SHARE: f64 = 0.05;
/// Depth of `input_near_limits` from each end, share of the drive range.
pub const NEAR_LIMITS_SHARE: f64 = 0.15;
/// Share of the samples in `low_velocity`.
pub const LOW_VELOCITY_QUANTILE: f64 = 0.1;
/// Share of the record in `early` and in `late`.
pub const EDGE_SHARE: f64 = 0.2;
/// Fewest periodogram bins in a band.
const MIN_BAND_BINS: usize = 2;
/// Share of the input's energy left below and above the excited band.
const BAND_TAIL: f64 = 0.05;
/// Share of its range a signal must come back from its extreme for a reversal (smaller wiggles
/// pass through a backlash or a stuck contact without reversing it).
pub const REVERSAL_SHARE: f64 = 0.02;
/// Noise standard deviations a signal must come back from its extreme for a reversal.
const REVERSAL_NOISE_SIGMAS: f64 = 4.0;

/// The nominal's held-out residual, its input-referred change and the region masks.
pub struct Localiser {
    holdout: Record,
    residual: Vec<f64>,
    change_energy: Vec<f64>,
    referred_energy: Vec<f64>,
    trend_energy: Vec<f64>,
    guard: usize,
    input_level: Vec<f64>,
    input_change: Vec<f64>,
    regions: Vec<(String, RegionKind, Measure, Vec<bool>)>,
    segments: Vec<(String, usize, usize)>,
    windows: Windows,
    referral: Referral,
    referred: Vec<f64>,
    tests: ResidualTests,
    nominal: Vec<f64>,
}

/// How a residual is referred to the input: deconvolved by the nominal's frequency response
/// `G = B/A` (an ARX fit of the nominal's own free run) with the Wiener filter of a white
/// input-referred error under white measurement noise (the noise from the residual's second
/// differences), so that where the nominal passes little the residual is left out instead of
/// amplified.
#[derive(Debug, Clone)]
struct Referral {
    a: Vec<f64>,
    b: Vec<f64>,
    delay: usize,
    smooth: usize,
}

impl Referral {
    /// The nominal's frequency response at bin `k` of `m`.
    fn response(&self, k: usize, m: usize) -> Complex<f64> {
        let z = |lag: usize| {
            Complex::from_polar(
                1.0,
                -std::f64::consts::TAU * (k * lag % m) as f64 / m as f64,
            )
        };
        let num: Complex<f64> = self
            .b
            .iter()
            .enumerate()
            .map(|(j, bj)| z(self.delay + j) * *bj)
            .sum();
        let den: Complex<f64> = Complex::new(1.0, 0.0)
            - self
                .a
                .iter()
                .enumerate()
                .map(|(i, ai)| z(i + 1) * *ai)
                .sum::<Complex<f64>>();
        num / den
    }

    /// The residual `r` referred to the input (in the input's unit, on the input's samples).
    fn refer(&self, r: &[f64]) -> Vec<f64> {
        let n = r.len();
        if self.b.is_empty() || n < 4 {
            return r.to_vec();
        }
        // Zero-padded to twice the length: the circular deconvolution wraps into the padding.
        let m = 2 * n;
        let mut buf: Vec<Complex<f64>> = r
            .iter()
            .map(|&v| Complex::new(v, 0.0))
            .chain(std::iter::repeat_n(Complex::new(0.0, 0.0), n))
            .collect();
        let mut planner = FftPlanner::new();
        planner.plan_fft_forward(m).process(&mut buf);
        // The Wiener filter for a white input-referred error of power `level` per bin under
        // white noise of power `noise` per bin: D = conj(G)·R / (|G|² + noise/level), the level
        // fitted by least squares to the residual's power above the noise, |R|² − noise ≈
        // |G|²·level (bins where the nominal passes little are thus left out, not amplified).
        let sigma = noise_sigma(r);
        let noise = n as f64 * sigma * sigma;
        let response: Vec<Complex<f64>> = (0..m).map(|k| self.response(k, m)).collect();
        let (num, den) = buf
            .iter()
            .zip(&response)
            .fold((0.0, 0.0), |(a, b), (x, g)| {
                let g2 = g.norm_sqr();
                (a + g2 * (x.norm_sqr() - noise), b + g2 * g2)
            });
        let level = num / den.max(1e-300);
        if level <= 0.0 {
            return vec![0.0; n];
        }
        let lambda = noise / level;
        for (x, g) in buf.iter_mut().zip(&response) {
            *x = *x * g.conj() / (g.norm_sqr() + lambda).max(1e-300);
        }
        planner.plan_fft_inverse(m).process(&mut buf);
        let referred: Vec<f64> = buf[..n].iter().map(|c| c.re / m as f64).collect();
        moving_average(&referred, self.smooth)
    }

    /// The change of the referred residual `d` across the window.
    fn change(&self, d: &[f64]) -> Vec<f64> {
        let n = d.len() as isize;
        let at = |k: isize| d[k.clamp(0, n - 1) as usize];
        (0..n)
            .map(|k| at(k + self.smooth as isize) - at(k - self.smooth as isize))
            .collect()
    }
}

fn moving_average(x: &[f64], half: usize) -> Vec<f64> {
    let n = x.len();
    let mut prefix = vec![0.0; n + 1];
    for i in 0..n {
        prefix[i + 1] = prefix[i] + x[i];
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}

fn quantile(x: &[f64], q: f64) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn correlation(a: &[f64], b: &[f64], lag: i64) -> f64 {
    let n = a.len() as i64;
    let (ma, mb) = (mean(a), mean(b));
    let (sa, sb) = (energy_about(a, ma), energy_about(b, mb));
    let mut s = 0.0;
    for k in 0..n {
        let j = k - lag;
        if (0..n).contains(&j) {
            s += (a[j as usize] - ma) * (b[k as usize] - mb);
        }
    }
    s / (sa * sb).sqrt().max(1e-300)
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

fn energy_about(x: &[f64], m: f64) -> f64 {
    x.iter().map(|v| (v - m) * (v - m)).sum()
}

fn periodogram(x: &[f64]) -> Vec<f64> {
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v, 0.0)).collect();
    FftPlanner::new()
        .plan_fft_forward(buf.len())
        .process(&mut buf);
    buf.iter().map(|c| c.norm_sqr()).collect()
}

/// The one-sided periodogram (bins 0..=n/2, each positive frequency with its mirror).
fn one_sided(x: &[f64]) -> Vec<f64> {
    let p = periodogram(x);
    let n = p.len();
    (0..=n / 2)
        .map(|k| {
            if k == 0 || 2 * k == n {
                p[k]
            } else {
                p[k] + p[n - k]
            }
        })
        .collect()
}

/// Standard deviation of the white noise on a smooth signal `x`, from the median absolute second
/// difference (robust to the signal's own steps and reversals).
fn noise_sigma(x: &[f64]) -> f64 {
    if x.len() < 3 {
        return 0.0;
    }
    let d2: Vec<f64> = x
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .collect();
    quantile(&d2, 0.5) / 0.6745 / 6f64.sqrt()
}

/// The samples where `x` turns (its extreme before it comes back by more than `threshold`; the
/// latest sample of a flat extreme, where a held input leaves it).
pub fn reversals(x: &[f64], threshold: f64) -> Vec<bool> {
    let n = x.len();
    let mut flags = vec![false; n];
    let Some(&first) = x.first() else {
        return flags;
    };
    let (mut hi, mut hi_k, mut lo, mut lo_k) = (first, 0, first, 0);
    let mut direction = 0i8;
    for (k, &v) in x.iter().enumerate().skip(1) {
        if v >= hi {
            (hi, hi_k) = (v, k);
        }
        if v <= lo {
            (lo, lo_k) = (v, k);
        }
        if direction >= 0 && v < hi - threshold {
            if direction == 1 {
                flags[hi_k] = true;
            }
            direction = -1;
            (lo, lo_k) = (v, k);
        } else if direction <= 0 && v > lo + threshold {
            if direction == -1 {
                flags[lo_k] = true;
            }
            direction = 1;
            (hi, hi_k) = (v, k);
        }
    }
    flags
}

/// The rate of `x` (sampled every `dt_s` s), per s: `x` smoothed over `half` samples each side,
/// differenced across the same span (noise on single samples would flip its sign everywhere).
pub fn smoothed_rate(x: &[f64], dt_s: f64, half: usize) -> Vec<f64> {
    let n = x.len();
    let smooth = moving_average(x, half);
    (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(half), (k + half).min(n - 1));
            (smooth[b] - smooth[a]) / ((b - a).max(1) as f64 * dt_s)
        })
        .collect()
}

/// `flags` widened by `half` samples each side.
fn dilate(flags: &[bool], half: usize) -> Vec<bool> {
    let n = flags.len();
    let mut out = vec![false; n];
    for (k, _) in flags.iter().enumerate().filter(|(_, &f)| f) {
        out[k.saturating_sub(half)..(k + half + 1).min(n)].fill(true);
    }
    out
}

/// The nominal's coefficients `(a_i, b_j)` (`ŷ_k = Σ a_i ŷ_{k−i} + Σ b_j u_{k−delay−j} + c`),
/// fitted by least squares on its own noise-free free run (exact for a linear nominal of these
/// orders); empty when they cannot be fitted.
fn nominal_arx(u: &[f64], sim: &[f64], na: usize, nb: usize, delay: usize) -> (Vec<f64>, Vec<f64>) {
    let start = na.max(delay + nb.max(1) - 1);
    let n = sim.len();
    let cols = na + nb + 1;
    if nb == 0 || n <= start + 2 * cols {
        return (Vec::new(), Vec::new());
    }
    let rows = n - start;
    let a = DMatrix::from_fn(rows, cols, |i, j| {
        let k = start + i;
        if j < na {
            sim[k - 1 - j]
        } else if j < na + nb {
            u[k - delay - (j - na)]
        } else {
            1.0
        }
    });
    let b = DVector::from_iterator(rows, sim[start..].iter().copied());
    match solve("nominal free run (input referral)", &a, &b) {
        Ok(theta) if theta.iter().all(|v| v.is_finite()) => (
            theta.as_slice()[..na].to_vec(),
            theta.as_slice()[na..na + nb].to_vec(),
        ),
        _ => (Vec::new(), Vec::new()),
    }
}

/// The excited band: bins (lo, hi) of the one-sided spectrum `p` holding [`BAND_TAIL`] of the
/// energy below and above (the DC bin left out).
fn excited_bins(p: &[f64]) -> (usize, usize) {
    let total: f64 = p[1..].iter().sum::<f64>();
    let last = p.len() - 1;
    if total <= 0.0 {
        return (1, last);
    }
    let mut cum = 0.0;
    let (mut lo, mut hi) = (None, last);
    for (k, &v) in p.iter().enumerate().skip(1) {
        cum += v / total;
        if lo.is_none() && cum >= BAND_TAIL {
            lo = Some(k);
        }
        if cum >= 1.0 - BAND_TAIL {
            hi = k;
            break;
        }
    }
    (lo.unwrap_or(1), hi)
}

/// The runs `[start, end)` of consecutive indices in the increasing `idx`.
fn runs(idx: &[usize]) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::new();
    for &k in idx {
        match out.last_mut() {
            Some((_, end)) if *end == k => *end = k + 1,
            _ => out.push((k, k + 1)),
        }
    }
    out
}

/// `lift` of a part, 0 for an empty one.
fn lift(share: f64, fraction: f64) -> f64 {
    if fraction > 0.0 {
        share / fraction
    } else {
        0.0
    }
}

/// Rank `parts` by lift (the ones covering at most [`MAX_FRACTION`], and not empty).
fn rank(parts: &mut [Part]) {
    let mut order: Vec<usize> = (0..parts.len())
        .filter(|&i| parts[i].fraction > 0.0 && parts[i].sample_fraction <= MAX_FRACTION)
        .collect();
    order.sort_by(|&a, &b| parts[b].lift.total_cmp(&parts[a].lift));
    for p in parts.iter_mut() {
        p.rank = None;
    }
    for (place, i) in order.into_iter().enumerate() {
        parts[i].rank = Some(place + 1);
    }
}

impl Localiser {
    /// Masks and tests for the held-out `holdout` and the nominal's free run `nominal`.
    pub fn new(holdout: &Record, nominal: &[f64], ctx: &Context) -> Localiser {
        let n = holdout.len();
        let (u, y) = (&holdout.u, &holdout.y);
        let residual: Vec<f64> = y.iter().zip(nominal).map(|(y, s)| y - s).collect();
        let u_mean = mean(u);
        let p_u = one_sided(&u.iter().map(|v| v - u_mean).collect::<Vec<_>>());
        let df = 1.0 / (n as f64 * holdout.dt_s);
        let (k_lo, k_hi) = excited_bins(&p_u);
        let s = &ctx.base;
        // An eighth of the shortest period the input excites: the time a reversal's effect takes
        // to pass, and the smoothing that keeps the input-referred noise down.
        let by_band = (1.0 / (8.0 * (k_hi as f64 * df).max(df) * holdout.dt_s)).round() as usize;
        let half_width = by_band.max(s.nb + 1).max(2).min((n / 40).max(2));
        let smooth = (half_width / 2).max(1);
        let (a, b) = nominal_arx(u, nominal, s.na, s.nb, s.delay);
        let referral = Referral {
            a,
            b,
            delay: s.delay,
            smooth,
        };
        let referred = referral.refer(&residual);
        let change = referral.change(&referred);
        // The deconvolution puts the record's start (the response to what came before it) and
        // its end into the input-referred residual's first and last samples: a guard of four
        // windows at each end is left out of the input-referred measures.
        let guard = (4 * half_width).min(n / 8);
        let inside = |k: usize| k >= guard && k + guard < n;
        let keep = |x: Vec<f64>| -> Vec<f64> {
            x.into_iter()
                .enumerate()
                .map(|(k, v)| if inside(k) { v } else { 0.0 })
                .collect()
        };
        let change_energy = keep(change.iter().map(|v| v * v).collect());
        let referred_energy = keep(referred.iter().map(|v| v * v).collect());
        let trend_energy = {
            let t: Vec<f64> = (0..n).map(|k| k as f64).collect();
            let (mt, mr) = (mean(&t), mean(&residual));
            let slope = t
                .iter()
                .zip(&residual)
                .map(|(t, r)| (t - mt) * (r - mr))
                .sum::<f64>()
                / energy_about(&t, mt).max(1e-300);
            t.iter().map(|t| (mr + slope * (t - mt)).powi(2)).collect()
        };
        let input_level = keep(u.iter().map(|v| (v - u_mean).powi(2)).collect());
        let input_change = keep(referral.change(u).iter().map(|v| v * v).collect());
        let (u0, u1) = ctx.u_range;
        let span = (u1 - u0).max(1e-300);
        let input_zero = if u0 < 0.0 && u1 > 0.0 {
            0.0
        } else {
            0.5 * (u0 + u1)
        };
        let near_zero_half_width = NEAR_ZERO_SHARE * span;
        let near_limits_depth = NEAR_LIMITS_SHARE * span;
        let y_span = (ctx.y_range.1 - ctx.y_range.0).max(1e-300);
        let reading_step = ctx.y_lattice.map_or(0.0, |(step, _)| step);
        let du = (REVERSAL_NOISE_SIGMAS * noise_sigma(u)).max(REVERSAL_SHARE * span);
        let dy = (REVERSAL_NOISE_SIGMAS * noise_sigma(y))
            .max(REVERSAL_SHARE * y_span)
            .max(2.0 * reading_step);
        let rate = smoothed_rate(y, holdout.dt_s, smooth);
        let abs_rate: Vec<f64> = rate.iter().map(|v| v.abs()).collect();
        let slow = quantile(&abs_rate, LOW_VELOCITY_QUANTILE);
        let edge = ((EDGE_SHARE * n as f64).round() as usize).max(1);
        use Measure::{
            InputReferred as Level, InputReferredChange as Change, OutputTrend as Trend,
        };
        use RegionKind as K;
        let regions = vec![
            (
                format!(
                    "u within {:.0} % of the range from a limit",
                    NEAR_LIMITS_SHARE * 100.0
                ),
                K::InputNearLimits,
                Level,
                u.iter()
                    .map(|&v| v <= u0 + near_limits_depth || v >= u1 - near_limits_depth)
                    .collect(),
            ),
            (
                format!("|u − {input_zero:.4e}| ≤ {near_zero_half_width:.4e}"),
                K::InputNearZero,
                Change,
                u.iter()
                    .map(|&v| (v - input_zero).abs() <= near_zero_half_width)
                    .collect(),
            ),
            (
                format!("within {half_width} samples of an input reversal"),
                K::InputReversal,
                Change,
                dilate(&reversals(u, du), half_width),
            ),
            (
                format!("within {half_width} samples of an output-rate reversal"),
                K::VelocityReversal,
                Change,
                dilate(&reversals(y, dy), half_width),
            ),
            (
                format!(
                    "slowest {:.0} % of |dy/dt| (≤ {slow:.4e} per s)",
                    LOW_VELOCITY_QUANTILE * 100.0
                ),
                K::LowVelocity,
                Change,
                abs_rate.iter().map(|&v| v <= slow).collect(),
            ),
            (
                format!("first {:.0} % of the record", EDGE_SHARE * 100.0),
                K::Early,
                Trend,
                (0..n).map(|k| k < edge).collect(),
            ),
            (
                format!("last {:.0} % of the record", EDGE_SHARE * 100.0),
                K::Late,
                Trend,
                (0..n).map(|k| k + edge >= n).collect(),
            ),
        ];
        let u_span = span;
        let rate_flip = reversals(y, dy);
        let segments = (0..SEGMENTS)
            .map(|s| {
                let (a, b) = (
                    s * n / SEGMENTS,
                    ((s + 1) * n / SEGMENTS).max(s * n / SEGMENTS + 1),
                );
                let u = &holdout.u[a..b];
                let jump = u
                    .windows(2)
                    .map(|w| (w[1] - w[0]).abs())
                    .fold(0.0, f64::max);
                let spread = u.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v))
                    - u.iter().fold(f64::INFINITY, |m, &v| m.min(v));
                let reversals = rate_flip[a..b].iter().filter(|&&f| f).count();
                let kind = if jump > 0.2 * u_span {
                    "step"
                } else if spread < 0.02 * u_span {
                    "hold"
                } else if reversals == 0 {
                    "transient"
                } else if reversals <= (b - a) / 100 + 2 {
                    "reversal"
                } else {
                    "oscillation"
                };
                (kind.to_owned(), a, b)
            })
            .collect();
        let windows = Windows {
            half_width_samples: half_width,
            half_width_s: half_width as f64 * holdout.dt_s,
            smoothing_half_width_samples: smooth,
            input_zero,
            near_zero_half_width,
            near_limits_depth,
            input_reversal_threshold: du,
            output_reversal_threshold: dy,
            low_velocity_bound_per_s: slow,
            excited_band_hz: (k_lo as f64 * df, k_hi as f64 * df),
            nominal_a: referral.a.clone(),
            nominal_b: referral.b.clone(),
        };
        let tests = residual_tests(holdout, &residual);
        Localiser {
            holdout: holdout.clone(),
            residual,
            change_energy,
            referred_energy,
            trend_energy,
            guard,
            input_level,
            input_change,
            regions,
            segments,
            windows,
            referral,
            referred,
            tests,
            nominal: nominal.to_vec(),
        }
    }

    /// The residual tests.
    pub fn tests(&self) -> ResidualTests {
        self.tests.clone()
    }

    /// The breakdown, with `after` (the verdict model's free run) for the after-figures.
    pub fn localise(&self, after: &[f64]) -> Localisation {
        let h = &self.holdout;
        let n = h.len();
        let after_res: Vec<f64> = h.y.iter().zip(after).map(|(y, s)| y - s).collect();
        let output_energy: Vec<f64> = self.residual.iter().map(|r| r * r).collect();
        let part = |label: String, kind, measure, mask: &dyn Fn(usize) -> bool, from, to| {
            let (energy, excitation) = match measure {
                Measure::InputReferredChange => (&self.change_energy, Some(&self.input_change)),
                Measure::InputReferred => (&self.referred_energy, Some(&self.input_level)),
                Measure::OutputTrend => (&self.trend_energy, None),
                Measure::OutputResidual | Measure::ResidualSpectrum => (&output_energy, None),
            };
            let within = |k: usize| excitation.is_none() || (k >= self.guard && k + self.guard < n);
            let idx: Vec<usize> = (0..n).filter(|&k| mask(k) && within(k)).collect();
            let counted = (0..n).filter(|&k| within(k)).count().max(1);
            let share_of = |x: &[f64]| {
                idx.iter().map(|&k| x[k]).sum::<f64>() / x.iter().sum::<f64>().max(1e-300)
            };
            let share = match measure {
                Measure::OutputTrend => {
                    idx.iter().map(|&k| energy[k]).sum::<f64>()
                        / output_energy.iter().sum::<f64>().max(1e-300)
                }
                _ => share_of(energy),
            };
            let e_before: f64 = idx.iter().map(|&k| self.residual[k].powi(2)).sum();
            let e_after: f64 = idx.iter().map(|&k| after_res[k].powi(2)).sum();
            let m = idx.len().max(1) as f64;
            let sample_fraction = idx.len() as f64 / counted as f64;
            let fraction = excitation.map_or(0.0, |x| share_of(x)).max(sample_fraction);
            Part {
                label,
                kind,
                from,
                to,
                measure,
                share,
                fraction,
                sample_fraction,
                lift: lift(share, fraction),
                rank: None,
                rms_before: (e_before / m).sqrt(),
                rms_after: (e_after / m).sqrt(),
                samples: runs(&idx),
            }
        };
        let t = |k: usize| h.t0_s + k as f64 * h.dt_s;
        let mut time_segments: Vec<Part> = self
            .segments
            .iter()
            .map(|(label, a, b)| {
                part(
                    label.clone(),
                    None,
                    Measure::OutputResidual,
                    &|k| (*a..*b).contains(&k),
                    Some(t(*a)),
                    Some(t(*b)),
                )
            })
            .collect();
        rank(&mut time_segments);
        let mut regions: Vec<Part> = self
            .regions
            .iter()
            .map(|(label, kind, measure, m)| {
                let first = m.iter().position(|&f| f);
                let last = m.iter().rposition(|&f| f);
                let edges = match kind {
                    RegionKind::Early | RegionKind::Late => (first.map(t), last.map(|k| t(k + 1))),
                    _ => (None, None),
                };
                part(
                    label.clone(),
                    Some(*kind),
                    *measure,
                    &|k| m[k],
                    edges.0,
                    edges.1,
                )
            })
            .collect();
        rank(&mut regions);
        regions.sort_by_key(|p| p.rank.unwrap_or(usize::MAX));
        let mut bands = bands(h, &self.residual, &after_res, &self.windows);
        rank(&mut bands);
        Localisation {
            time_segments,
            bands,
            regions,
            windows: self.windows.clone(),
            input_referred_before: self.referred.clone(),
            input_referred_after: self.referral.refer(&after_res),
        }
    }

    /// Findings of the localisation that point at `effect`.
    pub fn evidence(&self, effect: Effect) -> Vec<String> {
        let t = &self.tests;
        let mut out = Vec::new();
        match effect {
            Effect::Delay | Effect::ActuatorLag
                if t.input_cross_correlation > 2.0 * t.white_bound =>
            {
                out.push(format!(
                    "input–residual cross-correlation {:.2} peaks at lag {} samples",
                    t.input_cross_correlation, t.input_cross_correlation_lag
                ));
            }
            Effect::Resonance if t.peak_to_median > 100.0 => {
                out.push(format!(
                    "narrow-band residual peak at {:.3} Hz ({:.0}× the median bin)",
                    t.peak_frequency_hz, t.peak_to_median
                ));
            }
            Effect::Drift | Effect::Creep if t.trend_share > 0.1 => {
                out.push(format!(
                    "a straight line in time explains {:.0} % of the residual energy",
                    t.trend_share * 100.0
                ));
            }
            _ => {}
        }
        if let Support::Agrees { region } = self.localise(&self.nominal).support(effect) {
            out.push(format!(
                "{:.0} % of the gap in {:.0} % of the samples (lift {:.1}, `{}`): {}",
                region.share * 100.0,
                region.fraction * 100.0,
                region.lift,
                region.kind.map_or("", RegionKind::name),
                region.label
            ));
        }
        out
    }
}

impl Localisation {
    /// The most concentrated region or band that is a localisation (ranked), by lift; the
    /// excited band, where a linear model's error lies, is none.
    pub fn top(&self) -> Option<&Part> {
        self.regions
            .iter()
            .chain(&self.bands)
            .filter(|p| p.rank.is_some() && p.kind.is_some_and(|k| k != RegionKind::Excited))
            .max_by(|a, b| a.lift.total_cmp(&b.lift))
    }

    /// Whether the gap lies where `effect` would put it: [`Support::Agrees`] when the most
    /// concentrated region or band ([`Localisation::top`]) has lift ≥ [`CONCENTRATED`] and is of
    /// one of the effect's kinds ([`RegionKind::of`]); [`Support::Disagrees`] when the effect has
    /// kinds but the top is of another kind or nothing reaches [`CONCENTRATED`] (evidence against
    /// a verdict naming `effect`: its confidence should be lowered); [`Support::NoRegionKind`]
    /// when the effect has no kind (the localisation neither supports nor contradicts it).
    pub fn support(&self, effect: Effect) -> Support {
        let kinds = RegionKind::of(effect);
        if kinds.is_empty() {
            return Support::NoRegionKind;
        }
        let of_effect = |p: &&Part| p.kind.is_some_and(|k| kinds.contains(&k));
        let top = self.top().filter(|p| p.lift >= CONCENTRATED);
        match top {
            Some(p) if of_effect(&p) => Support::Agrees { region: p.clone() },
            _ => Support::Disagrees {
                expected: self
                    .regions
                    .iter()
                    .chain(&self.bands)
                    .filter(of_effect)
                    .max_by(|a, b| a.lift.total_cmp(&b.lift))
                    .cloned(),
                top: top.cloned(),
            },
        }
    }
}

/// The residual spectrum below (its mean included: a drift's offset), in and above the excited
/// band of `w` (each at least [`MIN_BAND_BINS`] wide where the record allows).
fn bands(h: &Record, before: &[f64], after: &[f64], w: &Windows) -> Vec<Part> {
    let n = before.len();
    let (pb, pa) = (one_sided(before), one_sided(after));
    let u_mean = mean(&h.u);
    let pu = one_sided(&h.u.iter().map(|v| v - u_mean).collect::<Vec<_>>());
    let df = 1.0 / (n as f64 * h.dt_s);
    let bins = pb.len();
    let (k_lo, k_hi) = (
        (w.excited_band_hz.0 / df).round() as usize,
        (w.excited_band_hz.1 / df).round() as usize,
    );
    let low_end = k_lo.max(MIN_BAND_BINS).min(bins);
    let high_start = (k_hi + 1)
        .min(bins.saturating_sub(MIN_BAND_BINS))
        .max(low_end);
    let (tb, tu) = (
        pb.iter().sum::<f64>().max(1e-300),
        pu.iter().sum::<f64>().max(1e-300),
    );
    [
        (Some(RegionKind::LowFrequency), 0, low_end),
        (Some(RegionKind::Excited), low_end, high_start),
        (Some(RegionKind::HighFrequency), high_start, bins),
    ]
    .into_iter()
    .filter(|(_, a, b)| b > a)
    .map(|(kind, a, b)| {
        let (eb, ea, eu): (f64, f64, f64) = (
            pb[a..b].iter().sum(),
            pa[a..b].iter().sum(),
            pu[a..b].iter().sum(),
        );
        let share = eb / tb;
        // A white residual's share of a band of b bins scatters by 1/√b about the band's share
        // of the bins: three of those are left to chance.
        let chance = (b - a) as f64 / bins as f64 * (1.0 + 3.0 / ((b - a) as f64).sqrt());
        let fraction = (eu / tu).max(chance).min(1.0);
        // Parseval: Σ|x|² = Σ|X|²/N.
        Part {
            label: format!(
                "{} band",
                kind.map_or("", RegionKind::name).replace('_', " ")
            ),
            kind,
            from: Some(a as f64 * df),
            to: Some(b.min(bins - 1) as f64 * df),
            measure: Measure::ResidualSpectrum,
            share,
            fraction,
            sample_fraction: (b - a) as f64 / bins as f64,
            lift: lift(share, fraction),
            rank: None,
            rms_before: (eb / n as f64 / n as f64).sqrt(),
            rms_after: (ea / n as f64 / n as f64).sqrt(),
            samples: Vec::new(),
        }
    })
    .collect()
}

fn residual_tests(h: &Record, r: &[f64]) -> ResidualTests {
    let n = r.len();
    let white = (1..=MAX_LAG)
        .map(|l| correlation(r, r, l as i64).abs())
        .fold(0.0, f64::max);
    let (cross, lag) = (-(MAX_LAG as i64)..=MAX_LAG as i64)
        .map(|l| (correlation(&h.u, r, l).abs(), l))
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a });
    let m = mean(r);
    let sq: Vec<f64> = r.iter().map(|v| (v - m) * (v - m)).collect();
    let sq_corr = (1..=MAX_LAG)
        .map(|l| correlation(&sq, &sq, l as i64).abs())
        .fold(0.0, f64::max);
    let t: Vec<f64> = (0..n).map(|k| k as f64).collect();
    let rho = correlation(&t, r, 0);
    let p = periodogram(r);
    let half = &p[1..n / 2];
    let (peak_bin, peak) = half
        .iter()
        .enumerate()
        .fold((0, 0.0), |a, (i, &v)| if v > a.1 { (i, v) } else { a });
    ResidualTests {
        whiteness_max_autocorrelation: white,
        white_bound: 1.96 / (n as f64).sqrt(),
        input_cross_correlation: cross,
        input_cross_correlation_lag: lag,
        squared_residual_correlation: sq_corr,
        trend_share: rho * rho,
        peak_frequency_hz: (peak_bin + 1) as f64 / (n as f64 * h.dt_s),
        peak_to_median: peak / quantile(half, 0.5).max(1e-300),
    }
}
