//! The diagnosis on records it shares no assumption with: a mass–spring–damper integrated by
//! this file's own fine RK4 with the input's own intersample behaviour, held-out parts that are
//! separate experiments (from rest, in motion) as well as time splits, and the nominal given as
//! the plant's exact continuous transfer function.

use plantlab_host::diagnose::{
    data::Record,
    diagnose_with_progress, improvement_z,
    nominal::{discretise, ContinuousTf, Intersample},
    InitialState, NominalSpec, Options,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

const DT_S: f64 = 1e-3;
/// RK4 steps per sample.
const SUBSTEPS: usize = 40;
const MASS_KG: f64 = 1.0;
const NATURAL_HZ: f64 = 10.0;
const DAMPING_RATIO: f64 = 0.06;

fn stiffness_n_per_m() -> f64 {
    MASS_KG * (TAU * NATURAL_HZ).powi(2)
}

fn damping_ns_per_m() -> f64 {
    2.0 * DAMPING_RATIO * TAU * NATURAL_HZ * MASS_KG
}

/// The plant's transfer function x/F, descending powers of s.
fn plant_tf() -> ContinuousTf {
    ContinuousTf {
        num: vec![1.0 / MASS_KG],
        den: vec![
            1.0,
            damping_ns_per_m() / MASS_KG,
            stiffness_n_per_m() / MASS_KG,
        ],
    }
}

/// A force in continuous time.
type Force = Box<dyn Fn(f64) -> f64>;

/// Twelve sines from 0.5 to 25 Hz with random phases, about 0.3 mm of static deflection RMS.
fn multisine(seed: u64) -> Force {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tones: Vec<(f64, f64)> = (0..12)
        .map(|i| (0.5 + 24.5 * i as f64 / 11.0, rng.gen_range(0.0..TAU)))
        .collect();
    let amplitude = 0.3e-3 * stiffness_n_per_m() / 12f64.sqrt();
    Box::new(move |t| {
        tones
            .iter()
            .map(|(f, ph)| amplitude * (TAU * f * t + ph).sin())
            .sum()
    })
}

/// Random force levels held for 60–200 ms (a held drive: zero-order hold by construction).
fn random_steps(seed: u64, duration_s: f64) -> Force {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut edges = vec![(0.0, 0.0)];
    let mut t = 0.0;
    while t < duration_s + 1.0 {
        let level = rng.gen_range(-0.5e-3..0.5e-3) * stiffness_n_per_m();
        edges.push((t, level));
        t += (rng.gen_range(60..200) as f64) * DT_S;
    }
    Box::new(move |t| {
        edges
            .iter()
            .rev()
            .find(|(from, _)| *from <= t + 1e-12)
            .map_or(0.0, |e| e.1)
    })
}

/// `samples` of the plant driven by `force` from `start_s` on, from rest at t = 0 (the samples
/// before `start_s` are integrated, not recorded), read with white noise of `noise_m` RMS.
fn record(force: &Force, start_s: f64, samples: usize, noise_m: f64, seed: u64) -> Record {
    let (k, c) = (stiffness_n_per_m(), damping_ns_per_m());
    let accel = |x: f64, v: f64, t: f64| (force(t) - c * v - k * x) / MASS_KG;
    let (mut x, mut v) = (0.0, 0.0);
    let h = DT_S / SUBSTEPS as f64;
    let first = (start_s / DT_S).round() as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut u, mut y) = (Vec::new(), Vec::new());
    for i in 0..first + samples {
        let t0 = i as f64 * DT_S;
        if i >= first {
            u.push(force(t0));
            let n: f64 = rng.sample(rand_distr::StandardNormal);
            y.push(x + noise_m * n);
        }
        for j in 0..SUBSTEPS {
            let t = t0 + j as f64 * h;
            let (k1x, k1v) = (v, accel(x, v, t));
            let (k2x, k2v) = (
                v + 0.5 * h * k1v,
                accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v, t + 0.5 * h),
            );
            let (k3x, k3v) = (
                v + 0.5 * h * k2v,
                accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v, t + 0.5 * h),
            );
            let (k4x, k4v) = (v + h * k3v, accel(x + h * k3x, v + h * k3v, t + h));
            x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        }
    }
    let mut r = Record::new("blind", DT_S, u, y);
    r.t0_s = start_s;
    r
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// A linear and a band-limited discretisation follow a smooth input to well within a percent
/// of the response; the zero-order hold's half-sample lag leaves several times more.
#[test]
fn a_smooth_input_is_followed_by_the_linear_and_band_limited_discretisations() {
    let rec = record(&multisine(3), 0.0, 4000, 0.0, 0);
    let error = |kind| {
        let tf = discretise(&plant_tf().num, &plant_tf().den, DT_S, kind).unwrap();
        let sim = tf.simulate(&rec.u);
        let e: Vec<f64> = sim.iter().zip(&rec.y).map(|(s, y)| s - y).collect();
        rms(&e) / rms(&rec.y)
    };
    let (zoh, foh, band) = (
        error(Intersample::Zoh),
        error(Intersample::Foh),
        error(Intersample::Bandlimited),
    );
    assert!(foh < 2e-3, "foh {foh:.2e}");
    assert!(band < 2e-3, "band-limited {band:.2e}");
    assert!(zoh > 5.0 * foh, "zoh {zoh:.2e} vs foh {foh:.2e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Every discretisation keeps the static gain.
    #[test]
    fn every_discretisation_keeps_the_dc_gain(
        k in 0.1f64..10.0, w in 10.0f64..500.0, z in 0.05f64..2.0, which in 0usize..3
    ) {
        let kind = Intersample::ALL[which];
        let tf = discretise(&[k * w * w], &[1.0, 2.0 * z * w, w * w], DT_S, kind).unwrap();
        let dc = tf.num.iter().sum::<f64>() / tf.den.iter().sum::<f64>();
        prop_assert!((dc - k).abs() < 1e-3 * k, "{kind:?}: dc {dc} vs {k}");
    }
}

/// Two models with the same held-out error distribution are not told apart (white and
/// coloured errors), and a 10 % smaller error is.
#[test]
fn the_significance_test_holds_its_level_and_sees_a_real_difference() {
    let mut false_alarms = 0;
    let trials = 40;
    for seed in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut draw = |coloured: bool, n: usize| {
            let mut state = 0.0;
            (0..n)
                .map(|_| {
                    let e: f64 = rng.sample(rand_distr::StandardNormal);
                    state = if coloured { 0.95 * state + e } else { e };
                    state
                })
                .collect::<Vec<f64>>()
        };
        let coloured = seed % 2 == 1;
        let (a, b) = (draw(coloured, 4000), draw(coloured, 4000));
        if improvement_z(&a, &b) > 3.0 {
            false_alarms += 1;
        }
        let smaller: Vec<f64> = b.iter().map(|v| 0.9 * v).collect();
        let z = improvement_z(&b, &smaller);
        assert!(z > 3.0, "seed {seed}: a 10 % smaller error at z = {z:.2}");
    }
    assert!(
        false_alarms <= 2,
        "{false_alarms} of {trials} equal pairs told apart"
    );
}

/// The noise on every blind record: 2e-5 m RMS, about 7 % of the motion's RMS.
const NOISE_M: f64 = 2e-5;

/// A clean record diagnosed against its exact nominal is at the noise floor whether its
/// held-out part starts at rest, in motion or mid-record, with a smooth or a held input; the
/// intersample behaviour is read from the training input.
#[test]
fn a_clean_record_with_its_exact_nominal_is_none_wherever_its_held_out_part_starts() {
    let nominal = NominalSpec::Continuous(plant_tf());
    let options = Options::default();
    let cases: Vec<(&str, Record, Option<Record>, bool)> = vec![
        (
            "smooth, separate from rest",
            record(&multisine(1), 0.0, 3000, NOISE_M, 11),
            Some(record(&multisine(2), 0.0, 3000, NOISE_M, 12)),
            true,
        ),
        (
            "smooth, separate in motion",
            record(&multisine(1), 0.0, 3000, NOISE_M, 13),
            Some(record(&multisine(4), 1.234, 3000, NOISE_M, 14)),
            true,
        ),
        (
            "smooth, split in time",
            record(&multisine(5), 0.0, 6000, NOISE_M, 15),
            None,
            true,
        ),
        (
            "held, separate in motion",
            record(&random_steps(6, 3.0), 0.0, 3000, NOISE_M, 16),
            Some(record(&random_steps(7, 5.0), 1.5, 3000, NOISE_M, 17)),
            false,
        ),
    ];
    for (what, train, hold, smooth) in cases {
        let (d, _) = diagnose_with_progress(train, hold, &nominal, &options, &|_| {}).unwrap();
        assert_eq!(d.initial, InitialState::Estimate);
        let read = d.intersample.expect("a continuous nominal is discretised");
        assert_eq!(
            read != Intersample::Zoh,
            smooth,
            "{what}: read as {read:?} ({})",
            d.intersample_basis
        );
        assert!(
            d.gap.rms < 1.3 * NOISE_M,
            "{what}: the exact nominal is {:.2e} m off with noise {NOISE_M:.0e} m",
            d.gap.rms
        );
        assert_eq!(d.verdict.effect, "none", "{what}: {}", d.verdict.reason);
    }
}
