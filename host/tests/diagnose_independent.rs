//! The independent validation tier: its simulator against closed-form solutions, the physics and
//! bookkeeping of its cases, and its runner's per-tier summary. The diagnosis's accuracy on the
//! tier is measured by `plantlab diagnose-suite`, not asserted here.

use plantlab_host::diagnose::independent::sim::{
    transfer_function_response, BoucWen, Effect, ExcitationKind, Intersample, Machine, Mechanics,
    Signal, SUBSTEPS,
};
use plantlab_host::diagnose::independent::tiers::{
    independent_rows, reliability_svg, summarise_tier,
};
use plantlab_host::diagnose::independent::{
    cases, nominal_prediction, nominal_spec, plants, rms_difference, run_tier, HoldoutKind,
    TierSize, Truth,
};
use plantlab_host::diagnose::suite::unexercised_trace_share;
use rustfft::num_complex::Complex64;
use std::f64::consts::TAU;

/// A 10 Hz, ζ = 0.05 mass–spring–damper (0.5 kg), force in N.
fn msd() -> Mechanics {
    Mechanics::oscillator(0.5, 10.0, 0.05, 1.0, None)
}

fn clean(m: Mechanics) -> Machine {
    Machine {
        mechanics: m,
        effect: Effect::None,
    }
}

fn largest(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0, f64::max)
}

/// The step response from rest, closed form:
/// x(t) = F/k·(1 − e^{−ζωt}(cos ω_d t + ζ/√(1−ζ²)·sin ω_d t)).
#[test]
fn the_step_response_is_the_closed_form_one() {
    let p = msd();
    let dt = 1e-3;
    let u = Signal::from_samples(Intersample::Held, vec![2.0; 1000], dt);
    let x = clean(p).run(&u, dt, 1000, SUBSTEPS);
    let w = (p.stiffness_n_per_m / p.mass_kg).sqrt();
    let z = p.damping_n_s_per_m / (2.0 * (p.stiffness_n_per_m * p.mass_kg).sqrt());
    let wd = w * (1.0 - z * z).sqrt();
    let worst = largest(x.iter().enumerate().map(|(k, xk)| {
        let t = k as f64 * dt;
        let exact = 2.0 / p.stiffness_n_per_m
            * (1.0
                - (-z * w * t).exp()
                    * ((wd * t).cos() + z / (1.0 - z * z).sqrt() * (wd * t).sin()));
        (xk - exact).abs()
    }));
    // The static deflection is 1 mm; RK4 at dt/20 stays within 1 nm of the closed form.
    assert!(worst < 1e-9, "worst error {worst} m");
}

/// The sine response from rest, closed form: the steady state |G(jω)|·sin(ωt + ∠G) plus the
/// free transient that makes the initial position and velocity zero.
#[test]
fn the_sine_response_is_the_closed_form_one() {
    let p = msd();
    let dt = 1e-3;
    let om = TAU * 7.0;
    let u = Signal::from_tones(vec![(3.0, 7.0, 0.0)]);
    let x = clean(p).run(&u, dt, 2000, SUBSTEPS);
    let (m, c, k) = (p.mass_kg, p.damping_n_s_per_m, p.stiffness_n_per_m);
    let g = Complex64::new(k - m * om * om, c * om).inv() * 3.0;
    let (amp, phase) = (g.norm(), g.arg());
    let w = (k / m).sqrt();
    let z = c / (2.0 * (k * m).sqrt());
    let wd = w * (1.0 - z * z).sqrt();
    let a = -amp * phase.sin();
    let b = (-amp * om * phase.cos() + z * w * a) / wd;
    let worst = largest(x.iter().enumerate().map(|(i, xi)| {
        let t = i as f64 * dt;
        let exact = amp * (om * t + phase).sin()
            + (-z * w * t).exp() * (a * (wd * t).cos() + b * (wd * t).sin());
        (xi - exact).abs()
    }));
    assert!(worst < 1e-6 * amp, "worst error {worst} m of {amp} m");
}

/// A linear input is a ramp between samples (steady-state response to u = r·t:
/// x = r/k·(t − c/k)); the same samples held lag it by half a sample.
#[test]
fn a_linear_input_is_a_ramp_between_samples_and_a_held_one_is_not() {
    let p = msd();
    let dt = 1e-3;
    let r = 100.0; // N/s
    let ramp: Vec<f64> = (0..3000).map(|k| r * k as f64 * dt).collect();
    let linear = Signal::from_samples(Intersample::Linear, ramp.clone(), dt);
    let held = Signal::from_samples(Intersample::Held, ramp, dt);
    let (k, c) = (p.stiffness_n_per_m, p.damping_n_s_per_m);
    let i = 2900;
    let t = i as f64 * dt;
    let exact = r / k * (t - c / k);
    let xl = clean(p).run(&linear, dt, i + 1, SUBSTEPS)[i];
    let xh = clean(p).run(&held, dt, i + 1, SUBSTEPS)[i];
    assert!((xl - exact).abs() < 1e-6 * exact, "{xl} vs {exact}");
    let lag = (exact - xh) / (r / k);
    assert!((lag - 0.5 * dt).abs() < 0.05 * dt, "held lag {lag} s");
}

/// The transfer function's canonical states and the physical ones give the same response (the
/// third-order plant with its actuator pole).
#[test]
fn the_transfer_function_route_agrees_with_the_physical_one() {
    let mut p = msd();
    p.actuator_tau_s = Some(4e-3);
    p.force_per_input = 2.0;
    let dt = 1e-3;
    let u = Signal::new(
        ExcitationKind::BandLimitedNoise,
        (0.5, 30.0),
        (0.02, 0.1),
        10.0,
        dt,
        2000,
        3,
    );
    let x = clean(p).run(&u, dt, 2000, SUBSTEPS);
    let (num, den) = p.transfer_function();
    let y = transfer_function_response(&num, &den, &u, dt, 2000, SUBSTEPS);
    let peak = largest(x.iter().map(|v| v.abs()));
    let worst = largest(x.iter().zip(&y).map(|(a, b)| (a - b).abs()));
    assert!(worst < 1e-9 * peak, "{worst} of {peak}");
}

/// Halving the step moves no sample by more than 0.1 % of the stroke (a tenth of the smallest
/// noise the tier uses), for every effect in the simulator.
#[test]
fn halving_the_step_converges_for_every_effect() {
    let p = msd();
    let dt = 1e-3;
    let u = Signal::new(
        ExcitationKind::RandomSteps,
        (0.5, 30.0),
        (0.02, 0.15),
        18.0,
        dt,
        1500,
        5,
    );
    let stroke = 2.0 * 20.0 / p.stiffness_n_per_m;
    let effects = [
        Effect::Delay { delay_s: 2.5e-3 },
        Effect::ActuatorLag { tau_s: 0.01 },
        Effect::Saturation { limit: 12.0 },
        Effect::DeadZone { half_width: 2.0 },
        Effect::InputBacklash { half_width: 1.0 },
        Effect::OutputBacklash {
            half_width_m: 0.03 * stroke,
        },
        Effect::Coulomb {
            force_n: 1.0,
            smoothing_m_per_s: 1e-3,
        },
        Effect::Stribeck {
            coulomb_n: 0.8,
            static_n: 2.0,
            stribeck_m_per_s: 0.02,
            smoothing_m_per_s: 1e-3,
        },
        Effect::Hysteresis(BoucWen {
            a: 0.3,
            beta_per_unit: 0.1,
            gamma_per_unit: 0.1,
        }),
        Effect::Creep {
            tau_s: vec![0.02, 0.2, 2.0],
            share_each: 0.05,
        },
        Effect::Resonance {
            frequency_hz: 27.0,
            damping_ratio: 0.03,
            share: 0.05,
        },
        Effect::CubicStiffness {
            k3_n_per_m3: 0.3 * p.stiffness_n_per_m / 0.01f64.powi(2),
        },
    ];
    for effect in effects {
        let m = Machine {
            mechanics: p,
            effect: effect.clone(),
        };
        let a = m.run(&u, dt, 1500, SUBSTEPS);
        let b = m.run(&u, dt, 1500, 2 * SUBSTEPS);
        let worst = largest(a.iter().zip(&b).map(|(a, b)| (a - b).abs()));
        assert!(
            worst < 1e-3 * stroke,
            "{}: halving the step moves a sample by {worst} m",
            effect.contract_name()
        );
    }
}

/// Every reduced case is a sane record: finite, long enough, its nominal accepted; a clean
/// case's record is the nominal transfer function's own response (computed here from the TOML)
/// to within its noise; an effect case expected to be named leaves a held-out trace above the
/// noise, and one relabelled `none` does not.
#[test]
fn every_reduced_case_is_a_sane_record() {
    let all = cases(TierSize::Reduced);
    assert!((12..=20).contains(&all.len()), "{} cases", all.len());
    let truths: Vec<&str> = all.iter().map(|c| c.info.truth_name).collect();
    for needed in [
        "none",
        "parameter_mismatch",
        "saturation",
        "backlash",
        "drift",
    ] {
        assert!(truths.contains(&needed), "no {needed} case");
    }
    for c in &all {
        let i = &c.info;
        let records = std::iter::once(&c.train).chain(c.holdout.iter());
        for r in records {
            assert!(
                r.u.iter().chain(&r.y).all(|v| v.is_finite()),
                "{}: non-finite sample",
                i.name
            );
            assert!(r.len() >= 2000, "{}: {} samples", i.name, r.len());
        }
        assert_eq!(
            c.holdout.is_none(),
            i.holdout == HoldoutKind::TimeSplit,
            "{}",
            i.name
        );
        nominal_spec(c).unwrap_or_else(|e| panic!("{}: nominal refused: {e}", i.name));
        let floor = i.noise.rms_m;
        match &i.truth {
            Truth::Clean => {
                let predicted = nominal_prediction(c).expect("the TOML has num and den");
                let residual = rms_difference(&c.train.y, &predicted);
                assert!(
                    (0.8..1.25).contains(&(residual / floor)),
                    "{}: the record is the nominal's response ± {residual} m, the noise is {floor} m",
                    i.name
                );
            }
            _ if i.expected == "none" => assert!(
                i.held_out_trace_m < unexercised_trace_share() * floor,
                "{}",
                i.name
            ),
            _ => {
                assert_eq!(i.expected, i.truth_name);
                assert!(
                    i.held_out_trace_m >= unexercised_trace_share() * floor,
                    "{}: trace {} m under noise {floor} m",
                    i.name,
                    i.held_out_trace_m
                );
            }
        }
    }
}

/// The full tier has 80–120 cases, clean and parameter-only cases on every machine ×
/// excitation, and every effect meets at least two excitations, two held-out kinds and both
/// noise colours; its parameter-only nominals are off by 15–30 % in one parameter.
#[test]
fn the_full_tier_rotates_its_conditions() {
    let all = cases(TierSize::Full);
    assert!((80..=120).contains(&all.len()), "{} cases", all.len());
    for p in plants() {
        for exc in [
            ExcitationKind::Multisine,
            ExcitationKind::RandomSteps,
            ExcitationKind::BandLimitedNoise,
            ExcitationKind::LinearProfile,
        ] {
            for truth in ["none", "parameter_mismatch"] {
                assert!(
                    all.iter().any(|c| c.info.plant == p.name
                        && c.info.excitation == exc
                        && c.info.truth_name == truth),
                    "{} {exc:?}: no {truth} case",
                    p.name
                );
            }
        }
    }
    let mut effects: Vec<&str> = all.iter().map(|c| c.info.truth_name).collect();
    effects.sort_unstable();
    effects.dedup();
    for e in effects.iter().filter(|e| **e != "none") {
        let of: Vec<_> = all.iter().filter(|c| c.info.truth_name == *e).collect();
        let count = |f: &dyn Fn(&&_) -> String| {
            let mut v: Vec<String> = of.iter().map(f).collect();
            v.sort();
            v.dedup();
            v.len()
        };
        let excitations = count(&|c: &&_| format!("{:?}", c.info.excitation));
        let holdouts = count(&|c: &&_| format!("{:?}", c.info.holdout));
        let colours = count(&|c: &&_| format!("{}", c.info.noise.ar1));
        assert!(
            excitations >= 2 && holdouts >= 2 && colours >= 2,
            "{e}: {excitations} excitations, {holdouts} held-out kinds, {colours} noise colours"
        );
    }
    for c in &all {
        if let Truth::ParameterOnly { scale, .. } = c.info.truth {
            let off = (scale - 1.0).abs();
            assert!((0.15..=0.3).contains(&off), "{}: {scale}", c.info.name);
        }
        let share = c.info.noise_share_of_stroke;
        assert!((0.001..=0.02).contains(&share), "{}: {share}", c.info.name);
    }
}

/// The runner diagnoses every reduced case and the summary accounts for each of them: the
/// confusion matrix, the calibration bins, the clean cases, and the reliability diagram.
#[test]
fn the_runner_produces_the_per_tier_summary() {
    let all = cases(TierSize::Reduced);
    let (results, wall_s) = run_tier(&all, &|_, _| {});
    assert_eq!(results.len(), all.len());
    for (r, c) in results.iter().zip(&all) {
        assert_eq!(r.case.index, c.info.index, "results in case order");
    }
    let s = summarise_tier("independent", &independent_rows(&results), wall_s);
    assert_eq!(s.cases, all.len());
    let in_matrix: usize = s.confusion.values().flat_map(|r| r.values()).sum();
    assert_eq!(
        in_matrix,
        all.len(),
        "every case is in the confusion matrix"
    );
    let binned: usize = s.calibration.iter().map(|b| b.cases).sum();
    assert_eq!(binned, all.len(), "every case is in a calibration bin");
    assert_eq!(
        s.clean_cases,
        all.iter().filter(|c| c.info.truth_name == "none").count()
    );
    for v in [
        s.top1,
        s.top3,
        s.false_attribution_clean,
        s.calibration_error_lopo,
    ] {
        assert!((0.0..=1.0).contains(&v), "{v}");
    }
    assert!(s.top3 >= s.top1);
    let svg = reliability_svg(&[s]).expect("diagram renders");
    assert!(svg.contains("<svg"));
}
