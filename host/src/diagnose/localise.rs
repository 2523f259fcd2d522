//! Where the gap lies: the nominal's held-out residual broken down by time segment, frequency
//! band and operating region (each with its share of the residual energy), and residual tests.

use super::data::Record;
use super::effects::{Context, Effect};
use rustfft::{num_complex::Complex, FftPlanner};
use serde::Serialize;

/// One part of the held-out record and its share of the gap.
#[derive(Debug, Clone, Serialize)]
pub struct Part {
    /// What the part is.
    pub label: String,
    /// Start, s (time segments) or lower band edge, Hz (bands); absent for regions.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub from: Option<f64>,
    /// End, s, or upper band edge, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to: Option<f64>,
    /// Share of the nominal's residual energy in this part (0–1).
    pub share: f64,
    /// Share of the samples (or of the spectrum) the part covers (0–1).
    pub fraction: f64,
    /// Nominal's RMS error within the part.
    pub rms_before: f64,
    /// RMS error of the verdict's model within the part.
    pub rms_after: f64,
}

/// The breakdown of the contract's `where`.
#[derive(Debug, Clone, Serialize)]
pub struct Localisation {
    /// Ten equal time segments, each labelled by what happens in it: `step` (an input jump of
    /// over 20 % of its range), `hold` (input nearly constant), `reversal` (a few output-rate
    /// sign changes), `oscillation` (many), `transient` (none).
    pub time_segments: Vec<Part>,
    /// Octave bands of the residual spectrum.
    pub bands: Vec<Part>,
    /// Operating regions (they may overlap).
    pub regions: Vec<Part>,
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
const AMPLITUDE_BINS: usize = 5;
/// Concentration (energy share over sample share) that counts as a finding.
const CONCENTRATED: f64 = 1.5;

/// The nominal's held-out residual and the region masks.
pub struct Localiser {
    holdout: Record,
    residual: Vec<f64>,
    regions: Vec<(String, Vec<bool>)>,
    segments: Vec<(String, usize, usize)>,
    tests: ResidualTests,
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

impl Localiser {
    /// Masks and tests for the held-out `holdout` and the nominal's free run `nominal`.
    pub fn new(holdout: &Record, nominal: &[f64], ctx: &Context) -> Localiser {
        let n = holdout.len();
        let residual: Vec<f64> = holdout.y.iter().zip(nominal).map(|(y, s)| y - s).collect();
        let rate = moving_average(
            &(0..n)
                .map(|k| holdout.y[k] - holdout.y[k.saturating_sub(1)])
                .collect::<Vec<_>>(),
            3,
        );
        let accel: Vec<f64> = (0..n)
            .map(|k| rate[k] - rate[k.saturating_sub(1)])
            .collect();
        let (u0, u1) = ctx.u_range;
        let (mid, half) = ((u0 + u1) / 2.0, ((u1 - u0) / 2.0).max(1e-300));
        let near = |flags: &[bool], k: usize, w: usize| {
            flags[k.saturating_sub(w)..(k + w + 1).min(n)]
                .iter()
                .any(|&f| f)
        };
        let window = (n / 200).clamp(2, 50);
        let rate_flip: Vec<bool> = (0..n)
            .map(|k| k > 0 && rate[k].signum() != rate[k - 1].signum())
            .collect();
        let zero_cross: Vec<bool> = (0..n)
            .map(|k| k > 0 && holdout.y[k].signum() != holdout.y[k - 1].signum())
            .collect();
        let abs_rate: Vec<f64> = rate.iter().map(|v| v.abs()).collect();
        let abs_acc: Vec<f64> = accel.iter().map(|v| v.abs()).collect();
        let (slow, hard) = (quantile(&abs_rate, 0.1), quantile(&abs_acc, 0.9));
        let mut regions = vec![
            (
                "|u| near its limits (outer 20 % of the range)".to_owned(),
                holdout
                    .u
                    .iter()
                    .map(|u| (u - mid).abs() >= 0.8 * half)
                    .collect(),
            ),
            (
                "output-rate reversals".to_owned(),
                (0..n).map(|k| near(&rate_flip, k, window)).collect(),
            ),
            (
                "output zero crossings (velocity reversals when y is a velocity)".to_owned(),
                (0..n).map(|k| near(&zero_cross, k, window)).collect(),
            ),
            (
                "low output rate (slowest 10 %)".to_owned(),
                abs_rate.iter().map(|&v| v <= slow).collect(),
            ),
            (
                "high acceleration (top 10 %)".to_owned(),
                abs_acc.iter().map(|&v| v >= hard).collect(),
            ),
        ];
        let edges: Vec<f64> = (0..=AMPLITUDE_BINS)
            .map(|i| quantile(&holdout.y, i as f64 / AMPLITUDE_BINS as f64))
            .collect();
        for b in 0..AMPLITUDE_BINS {
            let (lo, hi) = (edges[b], edges[b + 1]);
            regions.push((
                format!(
                    "y in amplitude bin {} of {AMPLITUDE_BINS} [{lo:.4e}, {hi:.4e}]",
                    b + 1
                ),
                holdout
                    .y
                    .iter()
                    .map(|&y| y >= lo && (y < hi || (b + 1 == AMPLITUDE_BINS && y <= hi)))
                    .collect(),
            ));
        }
        let u_span = (u1 - u0).max(1e-300);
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
        let tests = residual_tests(holdout, &residual);
        Localiser {
            holdout: holdout.clone(),
            residual,
            regions,
            segments,
            tests,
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
        let total: f64 = self.residual.iter().map(|r| r * r).sum::<f64>().max(1e-300);
        let part = |label: String, mask: &dyn Fn(usize) -> bool, from, to| {
            let idx: Vec<usize> = (0..n).filter(|&k| mask(k)).collect();
            let e_before: f64 = idx.iter().map(|&k| self.residual[k].powi(2)).sum();
            let e_after: f64 = idx.iter().map(|&k| after_res[k].powi(2)).sum();
            let m = idx.len().max(1) as f64;
            Part {
                label,
                from,
                to,
                share: e_before / total,
                fraction: idx.len() as f64 / n as f64,
                rms_before: (e_before / m).sqrt(),
                rms_after: (e_after / m).sqrt(),
            }
        };
        let time_segments = self
            .segments
            .iter()
            .map(|(kind, a, b)| {
                part(
                    kind.clone(),
                    &|k| (*a..*b).contains(&k),
                    Some(h.t0_s + *a as f64 * h.dt_s),
                    Some(h.t0_s + *b as f64 * h.dt_s),
                )
            })
            .collect();
        let regions = self
            .regions
            .iter()
            .map(|(label, m)| part(label.clone(), &|k| m[k], None, None))
            .collect();
        Localisation {
            time_segments,
            bands: bands(h, &self.residual, &after_res),
            regions,
        }
    }

    fn concentration(&self, prefix: &str) -> Option<(String, f64, f64)> {
        let total: f64 = self.residual.iter().map(|r| r * r).sum::<f64>().max(1e-300);
        let n = self.residual.len() as f64;
        self.regions
            .iter()
            .filter(|(l, _)| l.starts_with(prefix))
            .map(|(l, m)| {
                let e: f64 = m
                    .iter()
                    .zip(&self.residual)
                    .filter(|(f, _)| **f)
                    .map(|(_, r)| r * r)
                    .sum();
                let frac = m.iter().filter(|&&f| f).count() as f64 / n;
                (l.clone(), e / total, frac)
            })
            .filter(|(_, share, frac)| *frac > 0.0 && share / frac >= CONCENTRATED)
            .max_by(|a, b| (a.1 / a.2).total_cmp(&(b.1 / b.2)))
    }

    /// Findings of the localisation that point at `effect`.
    pub fn evidence(&self, effect: Effect) -> Vec<String> {
        let t = &self.tests;
        let mut out = Vec::new();
        let mut prefixes: Vec<String> = Vec::new();
        let mut region = |prefix: &str| prefixes.push(prefix.to_owned());
        match effect {
            Effect::CoulombFriction | Effect::StribeckFriction | Effect::Backlash => {
                region("output-rate reversals");
                region("output zero crossings");
                region("low output rate");
            }
            Effect::Hysteresis | Effect::RateDependentHysteresis => {
                region("output-rate reversals");
            }
            Effect::Saturation | Effect::DeadZone | Effect::CubicStiffness => {
                region("|u| near");
                region("y in amplitude bin 1 ");
                region(&format!("y in amplitude bin {AMPLITUDE_BINS} "));
            }
            Effect::Delay | Effect::ActuatorLag => {
                if t.input_cross_correlation > 2.0 * t.white_bound {
                    out.push(format!(
                        "input–residual cross-correlation {:.2} peaks at lag {} samples",
                        t.input_cross_correlation, t.input_cross_correlation_lag
                    ));
                }
                region("high acceleration");
            }
            Effect::Resonance => {
                if t.peak_to_median > 100.0 {
                    out.push(format!(
                        "narrow-band residual peak at {:.3} Hz ({:.0}× the median bin)",
                        t.peak_frequency_hz, t.peak_to_median
                    ));
                }
            }
            Effect::Drift | Effect::Creep => {
                if t.trend_share > 0.1 {
                    out.push(format!(
                        "a straight line in time explains {:.0} % of the residual energy",
                        t.trend_share * 100.0
                    ));
                }
            }
            Effect::Quantization | Effect::SensorNoise | Effect::ParameterMismatch => {}
        }
        for prefix in &prefixes {
            if let Some((l, share, frac)) = self.concentration(prefix) {
                out.push(format!(
                    "{:.0} % of the residual energy in {:.0} % of the samples: {l}",
                    share * 100.0,
                    frac * 100.0
                ));
            }
        }
        out
    }
}

fn bands(h: &Record, before: &[f64], after: &[f64]) -> Vec<Part> {
    let n = before.len();
    let (pb, pa) = (periodogram(before), periodogram(after));
    let fs = 1.0 / h.dt_s;
    let df = fs / n as f64;
    let total: f64 = pb.iter().sum::<f64>().max(1e-300);
    let nyquist = fs / 2.0;
    let mut edges = vec![nyquist];
    while edges.len() < 10 && *edges.last().unwrap_or(&0.0) / 2.0 > 2.0 * df {
        let e = edges[edges.len() - 1] / 2.0;
        edges.push(e);
    }
    edges.push(0.0);
    edges.reverse();
    edges
        .windows(2)
        .map(|w| {
            let (lo, hi) = (w[0], w[1]);
            let bins: Vec<usize> = (0..n)
                .filter(|&k| {
                    let f = (k.min(n - k)) as f64 * df;
                    f >= lo && (f < hi || hi == nyquist)
                })
                .collect();
            let eb: f64 = bins.iter().map(|&k| pb[k]).sum();
            let ea: f64 = bins.iter().map(|&k| pa[k]).sum();
            // Parseval: Σ|x|² = Σ|X|²/N.
            Part {
                label: format!("{lo:.4} – {hi:.4} Hz"),
                from: Some(lo),
                to: Some(hi),
                share: eb / total,
                fraction: bins.len() as f64 / n as f64,
                rms_before: (eb / n as f64 / n as f64).sqrt(),
                rms_after: (ea / n as f64 / n as f64).sqrt(),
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
