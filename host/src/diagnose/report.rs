//! `--report DIR`: report.md and its SVG plots, added to the command's outputs (written all or
//! none at the end, each file atomically, beside whatever else the folder holds).

use super::effects::ALL_EFFECTS;
use super::localise::{smoothed_rate, Part, RegionKind, Support, CONCENTRATED};
use super::{Diagnosis, Traces};
use crate::output::Outputs;
use crate::plot::{
    render_marked_svg, render_svg, Curve, MarkedPanel, Panel, Shade, Style, PALETTE,
};
use plotters::style::RGBColor;
use std::fmt::Write as _;
use std::path::Path;

/// Most points drawn per curve (longer traces are decimated for the plot only).
const MAX_POINTS: usize = 4000;

fn decimated(xs: impl Iterator<Item = (f64, f64)> + Clone, len: usize) -> Vec<(f64, f64)> {
    let step = len.div_ceil(MAX_POINTS).max(1);
    xs.step_by(step).collect()
}

fn spectrum_db(r: &[f64], dt_s: f64) -> Vec<(f64, f64)> {
    use rustfft::{num_complex::Complex, FftPlanner};
    let n = r.len();
    let mut buf: Vec<Complex<f64>> = r.iter().map(|&v| Complex::new(v, 0.0)).collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut buf);
    let pts = (1..n / 2).map(|k| {
        let p = buf[k].norm_sqr() / (n as f64 * n as f64);
        (k as f64 / (n as f64 * dt_s), 10.0 * p.max(1e-300).log10())
    });
    decimated(pts, n / 2)
}

/// Most points drawn per scatter (operating-point maps are decimated for the plot only).
const MAX_SCATTER_POINTS: usize = 1500;

/// How many of the most concentrated regions are shaded on the time plots.
const SHADED_REGIONS: usize = 3;

/// Shade colours of the shaded regions, most concentrated first.
const SHADES: [RGBColor; SHADED_REGIONS] = [
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// The `(x, y)` pairs of two signals, every `len.div_ceil(most)`-th sample.
fn pairs(x: &[f64], y: &[f64], most: usize) -> Vec<(f64, f64)> {
    let step = x.len().div_ceil(most).max(1);
    x.iter()
        .copied()
        .zip(y.iter().copied())
        .step_by(step)
        .collect()
}

/// Add the report's files (`report.md` and its SVG plots, inside `dir`) to `out`; they are
/// written when `out` is committed, beside whatever else the folder holds.
///
/// - `fit.svg`: measured, nominal and augmented outputs against time;
/// - `residual_time.svg`: the output residual and the input-referred residual against time,
///   before and after, the most concentrated regions shaded;
/// - `residual_vs_region.svg`: the operating-point map, the input-referred residual against u
///   and against the output's rate, before and after;
/// - `residual_loop.svg`: the loop u → input-referred residual in time order (a rate-independent
///   effect traces one loop at every speed);
/// - `residual_spectrum.svg`: the residual periodogram, the excited band shaded;
/// - `gap_by_region.svg`: each region's lift, before and after.
pub fn add_report(out: &mut Outputs, dir: &Path, d: &Diagnosis, tr: &Traces) -> anyhow::Result<()> {
    let h = &tr.holdout;
    let n = h.len();
    let loc = &d.location;
    let t = |k: usize| h.t0_s + k as f64 * h.dt_s;
    let time: Vec<f64> = (0..n).map(t).collect();
    let series = |v: &[f64]| pairs(&time, v, MAX_POINTS);
    let curve = |label: &str, c: usize, points| Curve {
        label: label.into(),
        color: PALETTE[c],
        points,
    };
    let aug_label = format!("nominal + {}", d.verdict.effect);
    out.add(
        dir.join("fit.svg"),
        render_svg(
            "held-out part: measured, nominal, augmented (free run)",
            &[Panel {
                title: d.split.clone(),
                x_label: "t (s)".into(),
                y_label: "y".into(),
                curves: vec![
                    curve("measured", 0, series(&h.y)),
                    curve("nominal", 1, series(&tr.nominal)),
                    curve(&aug_label, 2, series(&tr.augmented)),
                ],
            }],
        )?,
    );
    let res = |sim: &[f64]| -> Vec<f64> { h.y.iter().zip(sim).map(|(y, s)| y - s).collect() };
    let (rb, ra) = (res(&tr.nominal), res(&tr.augmented));
    let (db, da) = (&loc.input_referred_before, &loc.input_referred_after);
    let shaded: Vec<&Part> = loc
        .regions
        .iter()
        .filter(|p| p.rank.is_some())
        .take(SHADED_REGIONS)
        .collect();
    let shades: Vec<Shade> = shaded
        .iter()
        .zip(SHADES)
        .flat_map(|(p, color)| {
            p.samples.iter().map(move |&(a, b)| Shade {
                from: t(a),
                to: t(b),
                color,
            })
        })
        .collect();
    let legend: Vec<String> = shaded
        .iter()
        .zip(["orange", "purple", "cyan"])
        .map(|(p, c)| {
            format!(
                "{c}: {} (lift {:.1})",
                p.kind.map_or("", RegionKind::name),
                p.lift
            )
        })
        .collect();
    let time_panel = |title: String, y_label: &str, before: &[f64], after: &[f64]| MarkedPanel {
        panel: Panel {
            title,
            x_label: "t (s)".into(),
            y_label: y_label.into(),
            curves: vec![
                curve("nominal", 1, series(before)),
                curve(&aug_label, 2, series(after)),
            ],
        },
        style: Style::Lines,
        shades: shades.clone(),
    };
    out.add(
        dir.join("residual_time.svg"),
        render_marked_svg(
            "held-out residual against time, most concentrated regions shaded",
            &[
                time_panel(
                    format!("output residual y − ŷ; {}", legend.join(", ")),
                    "residual (y's unit)",
                    &rb,
                    &ra,
                ),
                time_panel(
                    "input-referred residual (equation error A(q)·(y − ŷ), smoothed, on the input's time)"
                        .into(),
                    "equation error (y's unit)",
                    db,
                    da,
                ),
            ],
        )?,
    );
    let rate = smoothed_rate(&h.y, h.dt_s, loc.windows.smoothing_half_width_samples);
    let map_panel = |title: &str, x_label: &str, x: &[f64]| MarkedPanel {
        panel: Panel {
            title: title.into(),
            x_label: x_label.into(),
            y_label: "equation error (y's unit)".into(),
            curves: vec![
                curve("nominal", 1, pairs(x, db, MAX_SCATTER_POINTS)),
                curve(&aug_label, 2, pairs(x, da, MAX_SCATTER_POINTS)),
            ],
        },
        style: Style::Points,
        shades: Vec::new(),
    };
    out.add(
        dir.join("residual_vs_region.svg"),
        render_marked_svg(
            "operating-point map: input-referred residual against u and against dy/dt",
            &[
                map_panel("against the input", "u", &h.u),
                map_panel(
                    "against the output's rate (smoothed)",
                    "dy/dt (y's unit per s)",
                    &rate,
                ),
            ],
        )?,
    );
    out.add(
        dir.join("residual_loop.svg"),
        render_svg(
            "loop u → input-referred residual, in time order",
            &[Panel {
                title: "a rate-independent effect (backlash, play hysteresis, Coulomb friction) traces one loop at every speed".into(),
                x_label: "u".into(),
                y_label: "equation error (y's unit)".into(),
                curves: vec![
                    curve("nominal", 1, pairs(&h.u, db, MAX_POINTS)),
                    curve(&aug_label, 2, pairs(&h.u, da, MAX_POINTS)),
                ],
            }],
        )?,
    );
    let (f_lo, f_hi) = loc.windows.excited_band_hz;
    out.add(
        dir.join("residual_spectrum.svg"),
        render_marked_svg(
            "residual spectrum before and after",
            &[MarkedPanel {
                panel: Panel {
                    title: format!(
                        "periodogram of the held-out residual; shaded: the excited band {f_lo:.4}–{f_hi:.4} Hz"
                    ),
                    x_label: "f (Hz)".into(),
                    y_label: "power (dB)".into(),
                    curves: vec![
                        curve("nominal", 1, spectrum_db(&rb, h.dt_s)),
                        curve(&aug_label, 2, spectrum_db(&ra, h.dt_s)),
                    ],
                },
                style: Style::Lines,
                shades: vec![Shade {
                    from: f_lo,
                    to: f_hi,
                    color: SHADES[0],
                }],
            }],
        )?,
    );
    let bars = |parts: &[Part], after: bool| Curve {
        label: if after {
            format!("{aug_label} (RMS after / before × lift)")
        } else {
            "nominal".into()
        },
        color: PALETTE[if after { 2 } else { 1 }],
        points: parts
            .iter()
            .enumerate()
            .flat_map(|(i, p)| {
                let v = if after {
                    p.lift * p.rms_after / p.rms_before.max(1e-300)
                } else {
                    p.lift
                };
                let x = i as f64 + if after { 0.45 } else { 0.05 };
                [(x, 0.0), (x, v), (x + 0.4, v), (x + 0.4, 0.0)]
            })
            .collect(),
    };
    out.add(
        dir.join("gap_by_region.svg"),
        render_svg(
            "concentration (lift) of the gap by operating region (index as in report.md)",
            &[Panel {
                title: format!("a lift of {CONCENTRATED} or more is a localisation"),
                x_label: "region index".into(),
                y_label: "lift (share of the gap / share of the samples)".into(),
                curves: vec![bars(&loc.regions, false), bars(&loc.regions, true)],
            }],
        )?,
    );
    out.add(dir.join("report.md"), markdown(d));
    Ok(())
}

fn markdown(d: &Diagnosis) -> String {
    let mut s = String::new();
    let v = &d.verdict;
    let _ = writeln!(s, "# Sim-to-real gap diagnosis\n");
    let _ = writeln!(
        s,
        "**Verdict: `{}`** (confidence {:.2}, held-out gap reduction {:.1} %). {}\n",
        v.effect,
        v.confidence,
        v.reduction * 100.0,
        v.reason
    );
    if let Some(p) = &d.pair {
        let _ = writeln!(
            s,
            "**Two effects:** `{}` with `{}` on top (held-out gap reduction {:.1} %; the second closes {:.1} % of what the first leaves).\n",
            p.effects[0],
            p.effects[1],
            p.reduction * 100.0,
            p.gain_over_single * 100.0
        );
    }
    let _ = writeln!(s, "- Data: {}\n- Nominal: {}", d.split, d.nominal);
    let _ = writeln!(
        s,
        "- Nominal held-out free-run RMS {:.6e} (NRMSE {:.4}) over {} samples",
        d.gap.rms, d.gap.nrmse, d.gap.samples
    );
    let _ = writeln!(
        s,
        "- Recalibrated nominal: {:.6e}; flexible polynomial NARX bound: {:.6e}\n",
        d.bounds.recalibrated_rms, d.bounds.flexible_rms
    );
    let _ = writeln!(s, "![fit](fit.svg)\n\n## Candidates\n");
    let _ = writeln!(
        s,
        "| effect | where | RMS after | reduction | ΔBIC | confidence | parameters | evidence |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    for c in &d.candidates {
        let params: Vec<String> = c
            .params
            .iter()
            .map(|(k, v)| format!("{k}={v:.4e}"))
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {:.4e} | {:.1} % | {:.1} | {:.2} | {} | {} |",
            c.effect,
            c.variant,
            c.holdout_rms_after,
            c.reduction * 100.0,
            c.delta_bic,
            c.confidence,
            params.join(", "),
            c.evidence.join("; ")
        );
    }
    let loc = &d.location;
    let _ = writeln!(s, "\n## Where the gap lies\n");
    match loc.top() {
        Some(p) => {
            let _ = writeln!(
                s,
                "Most concentrated: **`{}`** — {:.1} % of the gap in {:.1} % of the samples (lift {:.2}): {}.",
                p.kind.map_or("", RegionKind::name),
                p.share * 100.0,
                p.fraction * 100.0,
                p.lift,
                p.label
            );
        }
        None => {
            let _ = writeln!(s, "No region or band covers at most half of the record.");
        }
    }
    let support = ALL_EFFECTS
        .iter()
        .find(|e| e.name() == v.effect)
        .map(|&e| loc.support(e));
    let said = match support {
        Some(Support::Agrees { region }) => format!(
            "The verdict `{}` and the localisation agree: the gap is concentrated in `{}` (lift {:.2}).",
            v.effect,
            region.kind.map_or("", RegionKind::name),
            region.lift
        ),
        Some(Support::Disagrees { expected, top }) => format!(
            "The verdict `{}` and the localisation disagree: {} {} — evidence against the verdict.",
            v.effect,
            expected.map_or("the record has no region of its kind;".to_owned(), |p| format!(
                "its region `{}` has lift {:.2};",
                p.kind.map_or("", RegionKind::name),
                p.lift
            )),
            top.map_or(
                format!("no region reaches lift {CONCENTRATED}"),
                |p| format!(
                    "the gap is most concentrated in `{}` (lift {:.2})",
                    p.kind.map_or("", RegionKind::name),
                    p.lift
                )
            )
        ),
        _ => format!(
            "`{}` has no region kind: the localisation neither supports nor contradicts it.",
            v.effect
        ),
    };
    let w = &loc.windows;
    let _ = writeln!(
        s,
        "{said}\n\nWindows: ±{} samples ({:.4e} s) about each reversal, smoothing ±{} samples; excited band {:.4}–{:.4} Hz; input zero force u₀ = {:.4e}.\n\n![residual against time](residual_time.svg)\n\n![operating-point map](residual_vs_region.svg)\n\n![loop](residual_loop.svg)",
        w.half_width_samples,
        w.half_width_s,
        w.smoothing_half_width_samples,
        w.excited_band_hz.0,
        w.excited_band_hz.1,
        w.input_zero
    );
    let table = |s: &mut String, title: &str, parts: &[Part]| {
        let _ = writeln!(s, "\n## {title}\n\n| # | part | kind | from | to | share of gap | fraction | lift | rank | RMS before | RMS after |\n|---|---|---|---|---|---|---|---|---|---|---|");
        for (i, p) in parts.iter().enumerate() {
            let f = |o: Option<f64>| o.map_or(String::new(), |v| format!("{v:.4}"));
            let _ = writeln!(
                s,
                "| {i} | {} | {} | {} | {} | {:.1} % | {:.1} % | {:.2} | {} | {:.4e} | {:.4e} |",
                p.label.replace('|', "\\|"),
                p.kind.map_or("", RegionKind::name),
                f(p.from),
                f(p.to),
                p.share * 100.0,
                p.fraction * 100.0,
                p.lift,
                p.rank.map_or("—".to_owned(), |r| r.to_string()),
                p.rms_before,
                p.rms_after
            );
        }
    };
    table(&mut s, "Operating regions", &loc.regions);
    let _ = writeln!(s, "\n![regions](gap_by_region.svg)");
    table(&mut s, "Time segments (s)", &loc.time_segments);
    table(&mut s, "Frequency bands (Hz)", &loc.bands);
    let _ = writeln!(s, "\n![spectrum](residual_spectrum.svg)");
    let r = &d.residual_tests;
    let _ = writeln!(
        s,
        "\n## Residual tests (nominal, held out)\n\n- whiteness: max |autocorrelation| {:.3} (white bound {:.3})\n- input–residual cross-correlation {:.3} at lag {} samples\n- squared-residual correlation {:.3}\n- trend share {:.3}\n- spectral peak {:.4} Hz, {:.1}× the median bin",
        r.whiteness_max_autocorrelation,
        r.white_bound,
        r.input_cross_correlation,
        r.input_cross_correlation_lag,
        r.squared_residual_correlation,
        r.trend_share,
        r.peak_frequency_hz,
        r.peak_to_median
    );
    s
}
