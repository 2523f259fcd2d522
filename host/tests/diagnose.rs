//! The diagnosis engine end to end on synthetic records with a known effect.

use plantlab_host::diagnose::data::Record;
use plantlab_host::diagnose::localise::RegionKind;
use plantlab_host::diagnose::nominal::{zoh_discretise, DiscreteTf};
use plantlab_host::diagnose::{diagnose, NominalSpec, SCHEMA};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DT_S: f64 = 1e-3;

/// The plant: 400 rad/s, ζ = 0.3, unit DC gain.
fn plant() -> DiscreteTf {
    zoh_discretise(&[160_000.0], &[1.0, 240.0, 160_000.0], DT_S).unwrap()
}

/// Random steps held 20–80 samples, amplitude ±1.
fn excitation(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = Vec::with_capacity(n);
    while u.len() < n {
        let level: f64 = rng.gen_range(-1.0..1.0);
        let hold = rng.gen_range(20..80);
        u.extend(std::iter::repeat_n(level, hold));
    }
    u.truncate(n);
    u
}

/// Simulate `tf` with the input mapped by `input` and output noise of RMS `noise`.
fn record(tf: &DiscreteTf, u: &[f64], input: impl Fn(f64) -> f64, noise: f64, seed: u64) -> Record {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let v: Vec<f64> = u.iter().map(|&x| input(x)).collect();
    let y = tf.simulate(&v);
    let y = y
        .iter()
        .map(|&x| x + noise * (rng.gen::<f64>() - 0.5) * 12f64.sqrt())
        .collect();
    Record::new("synthetic", DT_S, u.to_vec(), y)
}

const N: usize = 4000;

#[test]
fn clean_plant_with_its_own_model_is_none() {
    let tf = plant();
    let real = record(&tf, &excitation(N, 1), |x| x, 0.01, 2);
    let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
    assert_eq!(d.schema, SCHEMA);
    assert_eq!(d.verdict.effect, "none", "{:#?}", d.verdict);
    assert!((d.gap.rms - 0.01).abs() < 0.002, "gap {}", d.gap.rms);
}

#[test]
fn gain_change_is_parameter_mismatch() {
    let tf = plant();
    let real = record(&tf, &excitation(N, 3), |x| 1.5 * x, 0.01, 4);
    let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
    assert_eq!(
        d.verdict.effect,
        "parameter_mismatch",
        "{:#?} {:?} {:#?}",
        d.verdict,
        d.bounds,
        d.candidates
            .iter()
            .map(|c| (&c.effect, c.holdout_rms_after))
            .collect::<Vec<_>>()
    );
    assert!(d.verdict.reduction > 0.8, "{:#?}", d.verdict);
}

#[test]
fn input_saturation_is_named_with_its_level() {
    let tf = plant();
    let real = record(&tf, &excitation(N, 5), |x| x.clamp(-0.6, 0.6), 0.005, 6);
    let (d, _) = diagnose(real, None, &NominalSpec::Linear).unwrap();
    assert_eq!(d.verdict.effect, "saturation", "{:#?}", d.candidates);
    assert!(d.verdict.reduction > 0.7, "{:#?}", d.verdict);
    let top = &d.candidates[0];
    assert!((top.params["upper"] - 0.6).abs() < 0.05, "{:?}", top.params);
    // Each limit comes with its spread, and the truth lies within a few of them.
    for (limit, truth) in [("lower", -0.6), ("upper", 0.6)] {
        let std = top.params[&format!("{limit}_std")];
        assert!(std.is_finite() && std > 0.0, "{:?}", top.params);
        assert!(
            (top.params[limit] - truth).abs() < 5.0 * std,
            "{:?}",
            top.params
        );
    }
    // The saturation closes the gap where the input is near its limits.
    let near_limits = d
        .location
        .regions
        .iter()
        .find(|p| p.kind == Some(RegionKind::InputNearLimits))
        .unwrap();
    assert!(
        near_limits.rms_after < 0.2 * near_limits.rms_before,
        "{near_limits:?}"
    );
}

#[test]
fn zoh_of_a_first_order_lag_is_exact() {
    let a = 50.0;
    let tf = zoh_discretise(&[a], &[1.0, a], DT_S).unwrap();
    let p = (-a * DT_S).exp();
    assert!((tf.den[1] + p).abs() < 1e-12, "{tf:?}");
    assert!(
        tf.num[0].abs() < 1e-12 && (tf.num[1] - (1.0 - p)).abs() < 1e-12,
        "{tf:?}"
    );
}

proptest::proptest! {
    #[test]
    fn zoh_keeps_the_dc_gain(k in 0.1f64..10.0, w in 10.0f64..500.0, z in 0.05f64..2.0) {
        let tf = zoh_discretise(&[k * w * w], &[1.0, 2.0 * z * w, w * w], DT_S).unwrap();
        let dc = tf.num.iter().sum::<f64>() / tf.den.iter().sum::<f64>();
        proptest::prop_assert!((dc - k).abs() < 1e-6 * k, "dc {} vs {}", dc, k);
    }
}

/// A mass with viscous and Coulomb friction, force → velocity: m v' = F − c v − Fc sign(v).
fn friction_record(n: usize, seed: u64) -> Record {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (m, c, fc) = (1.0, 5.0, 0.3);
    let u: Vec<f64> = (0..n)
        .map(|k| (k as f64 * DT_S * 2.0).sin() + 0.4 * (k as f64 * DT_S * 7.3).sin())
        .collect();
    let mut v = 0.0;
    let y = u
        .iter()
        .map(|&f| {
            let out = v;
            v += DT_S / m * (f - c * v - fc * v.signum());
            out + 1e-4 * (rng.gen::<f64>() - 0.5)
        })
        .collect();
    Record::new("friction", DT_S, u, y)
}

#[test]
fn coulomb_friction_is_named() {
    // The output here is the velocity itself: the localisation's friction regions (reversals
    // of the output's rate, taken as a position's) do not describe it, so no evidence is asked.
    let (d, _) = diagnose(friction_record(8000, 7), None, &NominalSpec::Linear).unwrap();
    assert_eq!(d.verdict.effect, "coulomb_friction", "{:#?}", d.candidates);
    assert!(d.verdict.reduction > 0.7, "{:#?}", d.verdict);
}

#[test]
fn extra_delay_is_found_in_samples() {
    let tf = plant();
    let u = excitation(N, 9);
    let delayed: Vec<f64> = (0..N)
        .map(|k| if k >= 7 { u[k - 7] } else { 0.0 })
        .collect();
    let clean = record(&tf, &delayed, |x| x, 0.005, 10);
    let real = Record::new("delayed", DT_S, u, clean.y);
    let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
    assert_eq!(d.verdict.effect, "delay", "{:#?}", d.candidates);
    assert_eq!(d.candidates[0].params["delay_samples"], 7.0);
    assert!(d.residual_tests.input_cross_correlation > d.residual_tests.white_bound);
}

#[test]
fn breakdowns_cover_the_gap() {
    let tf = plant();
    let real = record(&tf, &excitation(N, 11), |x| x.clamp(-0.5, 0.5), 0.005, 12);
    let (d, traces) = diagnose(real, None, &NominalSpec::Linear).unwrap();
    let sum = |parts: &[plantlab_host::diagnose::localise::Part]| {
        parts.iter().map(|p| p.share).sum::<f64>()
    };
    assert!((sum(&d.location.time_segments) - 1.0).abs() < 1e-9);
    assert!((sum(&d.location.bands) - 1.0).abs() < 1e-9);
    let covered: f64 = d.location.time_segments.iter().map(|p| p.fraction).sum();
    assert!((covered - 1.0).abs() < 1e-9);
    for p in &d.location.regions {
        assert!((p.lift - p.share / p.fraction).abs() < 1e-9, "{p:?}");
    }
    assert_eq!(traces.augmented.len(), traces.holdout.len());
    // The verdict's model is better overall, so its RMS after is below the gap.
    let after: f64 = d
        .location
        .time_segments
        .iter()
        .map(|p| p.rms_after.powi(2) * p.fraction)
        .sum::<f64>()
        .sqrt();
    assert!(
        after < d.gap.rms
            && (after - d.candidates[0].holdout_rms_after).abs()
                < 1e-9 * d.gap.rms.max(1.0) + 1e-12
    );
}

/// The logarithmic creep law on the input: `per_decade` of the drive again, relaxing through one
/// first-order element a decade of time constant (0.01 s … 10 s), from rest at zero drive or
/// settled at the first input.
fn creeping(u: &[f64], per_decade: f64, from_rest: bool) -> Vec<f64> {
    let poles: Vec<f64> = [0.01, 0.1, 1.0, 10.0]
        .iter()
        .map(|tau: &f64| (-DT_S / tau).exp())
        .collect();
    let settled = if from_rest { 0.0 } else { per_decade * u[0] };
    let mut z = vec![settled; poles.len()];
    u.iter()
        .map(|&x| {
            for (zi, p) in z.iter_mut().zip(&poles) {
                *zi = p * *zi + (1.0 - p) * per_decade * x;
            }
            x + z.iter().sum::<f64>()
        })
        .collect()
}

#[test]
fn logarithmic_creep_is_named_with_its_decades_and_its_start() {
    for from_rest in [false, true] {
        let tf = plant();
        let u = excitation(N, 7);
        let mut real = record(&tf, &creeping(&u, 0.05, from_rest), |x| x, 0.002, 8);
        real.u = u;
        let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
        assert_eq!(d.verdict.effect, "creep", "{:#?}", d.candidates);
        let creep = &d.candidates[0];
        // Which start the law was given, not its wording.
        assert_eq!(
            creep.variant.contains("from rest"),
            from_rest,
            "{:#?}",
            d.candidates
        );
        // The decades' placement (truth: 0.01 s … 10 s) within three of its reported standard
        // deviations, the deviation itself below 2 % of the value (measured: 0.7 % off, at
        // 1.1–1.4 σ, with σ = 0.5 %).
        for (name, truth) in [("tau_s", 0.01), ("longest_tau_s", 10.0)] {
            let (got, std) = (creep.params[name], creep.params[&format!("{name}_std")]);
            assert!(
                (got - truth).abs() < 3.0 * std && std < 0.02 * truth,
                "{name}: {got} ± {std} against {truth}"
            );
        }
        assert!(d.verdict.reduction > 0.8, "{:#?}", d.verdict);
    }
}

#[test]
fn a_stage_coarser_than_the_sensor_is_quantization() {
    let tf = plant();
    // The sensor reads counts of 0.01; a converter before it rounds to 0.0237.
    let (count, coarse) = (0.01, 0.0237);
    let clean = record(&tf, &excitation(N, 9), |x| x, 0.0, 10);
    let y = clean
        .y
        .iter()
        .map(|v| count * ((coarse * (v / coarse).round()) / count).round())
        .collect();
    let real = Record::new("synthetic", DT_S, clean.u.clone(), y);
    let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
    assert_eq!(d.verdict.effect, "quantization", "{:#?}", d.candidates);
    let q = &d.candidates[0];
    assert!(
        (q.params["coarse_step"] / coarse - 1.0).abs() < 0.01,
        "{:?}",
        q.params
    );
    assert!(
        (q.params["reading_step"] / count - 1.0).abs() < 1e-6,
        "{:?}",
        q.params
    );
}

/// A sensor offset growing at a constant rate is `drift`, reported as the output's rate (the
/// trend's coefficient through the recursion's static gain), within a few of its deviations.
#[test]
fn drift_is_named_with_the_output_rate() {
    let tf = plant();
    let rate_per_s = 0.05;
    let mut real = record(&tf, &excitation(N, 11), |x| x, 0.002, 12);
    for (k, y) in real.y.iter_mut().enumerate() {
        *y += rate_per_s * k as f64 * DT_S;
    }
    let (d, _) = diagnose(real, None, &NominalSpec::TransferFunction(tf)).unwrap();
    assert_eq!(d.verdict.effect, "drift", "{:#?}", d.candidates);
    let drift = &d.candidates[0].params;
    let (got, std) = (drift["trend_per_s"], drift["trend_per_s_std"]);
    assert!((got - rate_per_s).abs() < 0.02 * rate_per_s, "{drift:?}");
    assert!((got - rate_per_s).abs() < 5.0 * std, "{drift:?}");
}
