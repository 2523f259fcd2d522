//! Where the gap lies: the region masks on constructed residuals, the localisation of each effect
//! family on records of a simulator of its own (a continuous-time mass–spring, not the diagnosis'
//! discrete model family), and the report's pictures.

use plantlab_host::diagnose::data::{split, Record};
use plantlab_host::diagnose::effects::{Context, Effect};
use plantlab_host::diagnose::localise::{
    Localisation, Localiser, RegionKind, Support, CONCENTRATED,
};
use plantlab_host::diagnose::model::Scales;
use plantlab_host::diagnose::nominal::{fit_linear, zoh_discretise, DiscreteTf, Intersample};
use plantlab_host::diagnose::report::add_report;
use plantlab_host::diagnose::{diagnose, NominalSpec};
use plantlab_host::output::Outputs;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

const DT_S: f64 = 1e-3;
const N: usize = 4000;
/// The plant's natural frequency, Hz, and damping ratio: a lightly damped 10 Hz mode.
const F_N_HZ: f64 = 10.0;
const ZETA: f64 = 0.05;

/// Random levels over ±0.95 held 50–300 ms.
fn steps(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = Vec::with_capacity(n);
    while u.len() < n {
        let level: f64 = rng.gen_range(-0.95..0.95);
        let hold = rng.gen_range(50..300);
        u.extend(std::iter::repeat_n(level, hold));
    }
    u.truncate(n);
    u
}

/// Eight sines log-spaced over 0.5–20 Hz, random phases, scaled to ±0.95.
fn multisine(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tones: Vec<(f64, f64)> = (0..8)
        .map(|i| (0.5 * 40f64.powf(i as f64 / 7.0), rng.gen_range(0.0..TAU)))
        .collect();
    let raw: Vec<f64> = (0..n)
        .map(|k| {
            let t = k as f64 * DT_S;
            tones.iter().map(|(f, p)| (TAU * f * t + p).sin()).sum()
        })
        .collect();
    let peak = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    raw.iter().map(|v| 0.95 * v / peak).collect()
}

/// The plant as a discrete transfer function (zero-order hold), unit static gain.
fn plant_tf() -> DiscreteTf {
    let w = TAU * F_N_HZ;
    zoh_discretise(&[w * w], &[1.0, 2.0 * ZETA * w, w * w], DT_S).unwrap()
}

/// The localisation of `y` against the exact nominal run `nominal` (both on input `u`).
fn localised(u: &[f64], y: Vec<f64>, nominal: &[f64]) -> Localisation {
    let rec = Record::new("constructed", DT_S, u.to_vec(), y);
    let scales = Scales::of(&rec);
    let (model, _, _) = fit_linear(&rec, &scales, &[Intersample::Zoh]).unwrap();
    let ctx = Context::new(model.structure.clone(), &rec, scales).starting_from(&model);
    Localiser::new(&rec, nominal, &ctx).localise(nominal)
}

fn ranked_lifts(l: &Localisation) -> Vec<(String, f64)> {
    l.regions
        .iter()
        .chain(&l.bands)
        .chain(&l.time_segments)
        .filter(|p| p.rank.is_some())
        .map(|p| (p.label.clone(), p.lift))
        .collect()
}

/// The samples where `u` turns by more than a tenth of its range (its extremes, found from the
/// noise-free signal by brute force: a sample above or below all within `reach` each side).
fn extremes(u: &[f64], reach: usize) -> Vec<usize> {
    let span = u.iter().fold(0.0f64, |m, v| m.max(v.abs())) * 2.0;
    (reach..u.len() - reach)
        .filter(|&k| {
            let w = &u[k - reach..=k + reach];
            let (lo, hi) = w
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            (u[k] == hi || u[k] == lo) && hi - lo > 0.1 * span
        })
        .collect()
}

#[test]
fn an_error_placed_near_input_reversals_puts_input_reversal_on_top() {
    for seed in 1..=3 {
        let u = multisine(N, seed);
        let nominal = plant_tf().simulate(&u);
        // A 5 ms error in the drive about each turn of the input (seen through the plant).
        let mut drive = u.clone();
        for k in extremes(&u, 20) {
            for (i, v) in drive.iter_mut().enumerate().skip(k - 2).take(5) {
                *v += 0.05 * (TAU * i as f64 / 5.0).sin();
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 50);
        let y: Vec<f64> = plant_tf()
            .simulate(&drive)
            .iter()
            .map(|v| v + 1e-3 * rng.gen_range(-1.0..1.0))
            .collect();
        let l = localised(&u, y, &nominal);
        let top = l.top().unwrap();
        assert_eq!(
            top.kind,
            Some(RegionKind::InputReversal),
            "{:#?}",
            l.regions
        );
        assert!(top.lift > 1.5, "{top:?}");
        assert!(top.sample_fraction < 0.5, "{top:?}");
    }
}

#[test]
fn a_white_or_coloured_residual_is_no_localisation() {
    for seed in 1..=4 {
        for (colour, rho) in [("white", 0.0f64), ("AR(1) 0.5", 0.5), ("AR(1) 0.9", 0.9)] {
            let u = if seed % 2 == 0 {
                steps(N, seed)
            } else {
                multisine(N, seed)
            };
            let nominal = plant_tf().simulate(&u);
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 10 + (rho * 10.0) as u64);
            let mut e = 0.0;
            let y: Vec<f64> = nominal
                .iter()
                .map(|v| {
                    e = rho * e + (1.0 - rho * rho).sqrt() * rng.gen_range(-1.0..1.0);
                    v + 0.01 * e
                })
                .collect();
            let l = localised(&u, y, &nominal);
            // A coloured residual does lie in its own band: bands count for white noise only.
            let lifts: Vec<(String, f64)> = if rho == 0.0 {
                ranked_lifts(&l)
            } else {
                l.regions
                    .iter()
                    .chain(&l.time_segments)
                    .filter(|p| p.rank.is_some())
                    .map(|p| (p.label.clone(), p.lift))
                    .collect()
            };
            for (label, lift) in lifts {
                assert!(
                    lift < CONCENTRATED,
                    "{colour}, seed {seed}: {label} lift {lift}"
                );
            }
        }
    }
}

#[test]
fn support_agrees_disagrees_or_has_no_region_kind() {
    let u = multisine(N, 7);
    let nominal = plant_tf().simulate(&u);
    // The drive clipped at ±0.7: the error sits where |u| is near its limits.
    let y = plant_tf().simulate(&u.iter().map(|v| v.clamp(-0.7, 0.7)).collect::<Vec<_>>());
    let l = localised(&u, y, &nominal);
    match l.support(Effect::Saturation) {
        Support::Agrees { region } => {
            assert_eq!(region.kind, Some(RegionKind::InputNearLimits));
            assert!(region.lift >= CONCENTRATED, "{region:?}");
        }
        other => panic!("saturation: {other:?}\n{:#?}", l.regions),
    }
    match l.support(Effect::DeadZone) {
        Support::Disagrees { expected, top } => {
            assert_eq!(
                expected.and_then(|p| p.kind),
                Some(RegionKind::InputNearZero)
            );
            assert_eq!(top.and_then(|p| p.kind), Some(RegionKind::InputNearLimits));
        }
        other => panic!("dead zone: {other:?}"),
    }
    assert_eq!(l.support(Effect::Delay), Support::NoRegionKind);
}

/// An effect of the test's own simulator.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Truth {
    Clean,
    Saturation,
    DeadZone,
    Backlash,
    Hysteresis,
    Coulomb,
    Stribeck,
    Drift,
}

impl Truth {
    fn effect(self) -> Option<Effect> {
        Some(match self {
            Truth::Clean => return None,
            Truth::Saturation => Effect::Saturation,
            Truth::DeadZone => Effect::DeadZone,
            Truth::Backlash => Effect::Backlash,
            Truth::Hysteresis => Effect::Hysteresis,
            Truth::Coulomb => Effect::CoulombFriction,
            Truth::Stribeck => Effect::StribeckFriction,
            Truth::Drift => Effect::Drift,
        })
    }
}

/// A play operator of half-width `r` (backlash), state `z`.
fn play(z: &mut f64, u: f64, r: f64) -> f64 {
    *z = z.clamp(u - r, u + r);
    *z
}

/// The mass–spring (unit mass, 10 Hz, ζ = 0.05, unit static gain from drive to position),
/// integrated in continuous time (RK4, 20 steps a sample) under a zero-order-held drive, with
/// `truth` switched on, and white sensor noise of RMS `noise`.
fn machine(u: &[f64], truth: Truth, noise: f64, seed: u64) -> Vec<f64> {
    let w = TAU * F_N_HZ;
    let (k, c) = (w * w, 2.0 * ZETA * w);
    // Friction levels in drive units (5 % of the drive's span of force), smoothed sign below 1 %
    // of the typical velocity.
    let (fc, fs, vs, v_eps) = match truth {
        Truth::Coulomb => (0.05 * k, 0.05 * k, 1.0, 0.01),
        Truth::Stribeck => (0.03 * k, 0.08 * k, 0.3, 0.01),
        _ => (0.0, 0.0, 1.0, 0.01),
    };
    let friction = |v: f64| (fc + (fs - fc) * (-(v / vs).powi(2)).exp()) * (v / v_eps).tanh();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut v) = (0.0, 0.0);
    let (mut z_backlash, mut z_play) = (0.0, 0.0);
    let h = DT_S / 20.0;
    u.iter()
        .enumerate()
        .map(|(i, &ui)| {
            let out = x
                + noise * rng.gen_range(-1.0..1.0) * 3f64.sqrt()
                + if truth == Truth::Drift {
                    0.1 * i as f64 * DT_S
                } else {
                    0.0
                };
            let drive = match truth {
                Truth::Saturation => ui.clamp(-0.65, 0.65),
                Truth::DeadZone => {
                    let width = 0.1;
                    ui.signum() * (ui.abs() - width).max(0.0)
                }
                Truth::Backlash => play(&mut z_backlash, ui, 0.05),
                Truth::Hysteresis => 0.6 * ui + 0.4 * play(&mut z_play, ui, 0.2),
                _ => ui,
            };
            let f = |x: f64, v: f64| -> (f64, f64) { (v, k * drive - c * v - k * x - friction(v)) };
            for _ in 0..20 {
                let (a1, b1) = f(x, v);
                let (a2, b2) = f(x + 0.5 * h * a1, v + 0.5 * h * b1);
                let (a3, b3) = f(x + 0.5 * h * a2, v + 0.5 * h * b2);
                let (a4, b4) = f(x + h * a3, v + h * b3);
                x += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
                v += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            }
            out
        })
        .collect()
}

/// The localisation the diagnosis makes of `rec`: a linear nominal fitted on the training part
/// (or the machine's own run without the effect, `exact`), its free run through the whole
/// record, the held-out part localised.
fn diagnosis_localisation(rec: Record, exact: Option<Vec<f64>>) -> Localisation {
    let whole = rec.clone();
    let parts = split(rec, None).unwrap();
    let scales = Scales::of(&parts.train);
    let (model, _, _) = fit_linear(&parts.train, &scales, &[Intersample::Zoh]).unwrap();
    let ctx = Context::new(model.structure.clone(), &parts.train, scales).starting_from(&model);
    let run = exact.unwrap_or_else(|| model.simulate(&whole).unwrap());
    let hold = parts.holdout;
    let nominal = &run[whole.len() - hold.len()..];
    Localiser::new(&hold, nominal, &ctx).localise(nominal)
}

/// The share of records of each truth the localisation gets right (clean: no region or band
/// with lift ≥ [`CONCENTRATED`]; an effect: [`Support::Agrees`]), against a fitted linear nominal
/// and against the machine's own run without the effect, over three noise levels (0.1 %, 1 %,
/// 3 % of the drive's span), two seeds and two excitations.
fn localisation_rates() -> Vec<(bool, Truth, usize, usize)> {
    use Truth as T;
    let truths = [
        T::Clean,
        T::Saturation,
        T::DeadZone,
        T::Backlash,
        T::Hysteresis,
        T::Coulomb,
        T::Stribeck,
        T::Drift,
    ];
    let mut rates = Vec::new();
    for exact in [false, true] {
        for truth in truths {
            let (mut hits, mut total) = (0, 0);
            for noise in [0.001, 0.01, 0.03] {
                for seed in 1..=2u64 {
                    for u in [steps(N, seed), multisine(N, seed)] {
                        let y = machine(&u, truth, noise, seed + 100);
                        let nominal = exact.then(|| machine(&u, Truth::Clean, 0.0, 0));
                        let rec = Record::new("mass-spring", DT_S, u, y);
                        let l = diagnosis_localisation(rec, nominal);
                        let hit = match truth.effect() {
                            None => l.top().is_none_or(|p| p.lift < CONCENTRATED),
                            Some(e) => matches!(l.support(e), Support::Agrees { .. }),
                        };
                        total += 1;
                        hits += usize::from(hit);
                    }
                }
            }
            rates.push((exact, truth, hits, total));
        }
    }
    rates
}

#[test]
fn clean_records_are_not_localised_and_drift_is() {
    let rates = localisation_rates();
    for (exact, truth, hits, total) in &rates {
        let nominal = if *exact {
            "machine's own"
        } else {
            "fitted linear"
        };
        println!("{nominal} nominal, {truth:?}: {hits}/{total} localised as their kind");
    }
    for (exact, truth, hits, total) in rates {
        if matches!(truth, Truth::Clean | Truth::Drift) {
            assert!(
                hits * 10 >= total * 9,
                "{truth:?} (exact nominal: {exact}): {hits}/{total}"
            );
        }
    }
}

/// `<tag …>` names of an SVG document balance (self-closing tags and the prolog aside).
fn well_formed(svg: &str) -> bool {
    let mut open: Vec<String> = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find('<') {
        let Some(j) = rest[i..].find('>') else {
            return false;
        };
        let tag = &rest[i + 1..i + j];
        rest = &rest[i + j + 1..];
        if tag.starts_with('?') || tag.starts_with('!') || tag.ends_with('/') {
            continue;
        }
        let name: String = tag
            .trim_start_matches('/')
            .chars()
            .take_while(|c| !c.is_whitespace())
            .collect();
        if tag.starts_with('/') {
            if open.pop().as_deref() != Some(name.as_str()) {
                return false;
            }
        } else {
            open.push(name);
        }
    }
    open.is_empty() && svg.contains("<svg")
}

/// The points of every `<polyline>` in `svg`, pixels.
fn polylines(svg: &str) -> Vec<Vec<(f64, f64)>> {
    svg.split("<polyline")
        .skip(1)
        .filter_map(|s| {
            let p = s.split("points=\"").nth(1)?.split('"').next()?;
            Some(
                p.split_whitespace()
                    .filter_map(|xy| {
                        let (x, y) = xy.split_once(',')?;
                        Some((x.parse().ok()?, y.parse().ok()?))
                    })
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn the_report_writes_its_pictures_of_the_traces() {
    let u = steps(3000, 21);
    let y = machine(&u, Truth::Saturation, 0.005, 22);
    let (d, traces) = diagnose(
        Record::new("mass-spring", DT_S, u, y),
        None,
        &NominalSpec::Linear,
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("plantlab-localise-{}", std::process::id()));
    let mut out = Outputs::new();
    add_report(&mut out, &dir, &d, &traces).unwrap();
    out.commit().unwrap();
    for f in [
        "report.md",
        "fit.svg",
        "residual_time.svg",
        "residual_vs_region.svg",
        "residual_loop.svg",
        "residual_spectrum.svg",
        "gap_by_region.svg",
    ] {
        let text = std::fs::read_to_string(dir.join(f)).unwrap();
        assert!(
            f.ends_with(".md") || well_formed(&text),
            "{f} is not valid SVG"
        );
        if f.ends_with(".svg") {
            assert!(text.contains("</svg>"), "{f}");
        }
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for f in [
        "residual_time.svg",
        "residual_vs_region.svg",
        "residual_loop.svg",
    ] {
        assert!(md.contains(f), "report.md does not show {f}");
    }
    // The residual-against-time panel plots the held-out residual: its pixels are one affine
    // map of (t, y − ŷ), sample by sample.
    let svg = std::fs::read_to_string(dir.join("residual_time.svg")).unwrap();
    let lines = polylines(&svg);
    let h = &traces.holdout;
    let residual: Vec<f64> =
        h.y.iter()
            .zip(&traces.nominal)
            .map(|(y, s)| y - s)
            .collect();
    let line = lines
        .iter()
        .find(|l| l.len() == residual.len())
        .expect("a polyline with one point per held-out sample");
    let fit = |data: &dyn Fn(usize) -> f64, pixel: &dyn Fn(usize) -> f64| {
        let n = line.len();
        let (mx, my) = (
            (0..n).map(data).sum::<f64>() / n as f64,
            (0..n).map(pixel).sum::<f64>() / n as f64,
        );
        let sxy: f64 = (0..n).map(|i| (data(i) - mx) * (pixel(i) - my)).sum();
        let sxx: f64 = (0..n).map(|i| (data(i) - mx).powi(2)).sum();
        let slope = sxy / sxx;
        (0..n)
            .map(|i| (pixel(i) - my - slope * (data(i) - mx)).abs())
            .fold(0.0, f64::max)
    };
    let t = |i: usize| h.t0_s + i as f64 * h.dt_s;
    assert!(fit(&t, &|i| line[i].0) <= 1.0, "time axis");
    assert!(
        fit(&|i| residual[i], &|i| line[i].1) <= 1.0,
        "residual axis"
    );
    let _ = std::fs::remove_dir_all(dir);
}
