//! Seed 2: LuGre static and dynamic identification by CFA, GSO and PSO.

use plantlab_host::identify::lugre::{self, LuGre, Optimiser};

/// The six parameters of a friction, by name.
fn params(l: &LuGre) -> [(&'static str, f64); 6] {
    [
        ("Fc", l.fc),
        ("Fs", l.fs),
        ("ws", l.ws),
        ("sigma2", l.sigma2),
        ("sigma0", l.sigma0),
        ("sigma1", l.sigma1),
    ]
}

#[test]
fn every_optimiser_recovers_the_seed_friction() {
    let runs = lugre::identify_seed2(2000, 1).unwrap();
    let t = LuGre::SEED2_CFA;
    for r in &runs {
        for ((name, got), (_, want)) in params(&r.params).into_iter().zip(params(&t)) {
            eprintln!(
                "{:?} {name}: {got:.5} ({:+.2} %)",
                r.optimiser,
                100.0 * (got / want - 1.0)
            );
        }
    }
    // Measured at seed 1 (printed above; the noise-limited optimum itself, reached with 8000
    // evaluations, has σ2 −3.2 % and ωs −0.7 %): twice the worst error leaves room for other
    // platforms. ωs shapes a 0.007 N·m bump against 1e-3 N·m noise and is the least determined.
    let tol = |name: &str| match name {
        "ws" => 0.2,
        "sigma2" => 0.12,
        _ => 0.04,
    };
    let check = |who: &str, l: &LuGre, names: &[&str]| {
        for ((name, got), (_, want)) in params(l).into_iter().zip(params(&t)) {
            if names.contains(&name) {
                assert!(
                    ((got - want) / want).abs() < tol(name),
                    "{who} {name}: {got} vs {want}"
                );
            }
        }
    };
    let all = ["Fc", "Fs", "ws", "sigma2", "sigma0", "sigma1"];
    for r in runs.iter().filter(|r| r.optimiser != Optimiser::Gso) {
        check(r.optimiser.name(), &r.params, &all);
    }
    // GSO (every move the full step s) is slower: its static stage at four times the budget.
    let samples = lugre::static_samples(&t, lugre::STATIC_NOISE_NM, 1);
    let cost = |x: &[f64]| lugre::static_cost(x, &samples);
    let gso = Optimiser::Gso
        .minimise(&lugre::static_bounds(), &cost, 8000, 1)
        .unwrap();
    check("GSO at 8000", &lugre::static_params(&gso.x, &t), &all[..4]);
    // A fair comparison (which optimiser wins is the study's finding, not this test's): every
    // optimiser spends the whole budget of each stage, no more and no less, and its best cost
    // keeps falling with the budget (a search that freezes fails here).
    for r in &runs {
        assert_eq!(
            (r.static_stage.evaluations, r.dynamic_stage.evaluations),
            (2000, 2000),
            "{:?}",
            r.optimiser
        );
        for stage in [&r.static_stage, &r.dynamic_stage] {
            let early = lugre::cost_at(&stage.trace, 200);
            let late = lugre::cost_at(&stage.trace, 2000);
            assert!(late < early, "{:?}: {early} then {late}", r.optimiser);
        }
    }
}

#[test]
fn every_optimiser_searches_one_box_that_holds_the_papers_values() {
    // Table 6 and 7, both columns, at the search's coordinates.
    let (s, d) = (lugre::static_bounds(), lugre::dynamic_bounds());
    for l in [LuGre::SEED2_CFA, LuGre::SEED2_GSO] {
        let x = [l.fc, l.fs, l.ws.log10(), l.sigma2];
        let back = lugre::static_params(&x, &l);
        assert!(
            (back.ws / l.ws - 1.0).abs() < 1e-12 && back.fs == l.fs,
            "decodes back"
        );
        for (k, v) in x.iter().enumerate() {
            assert!(s.lo[k] < *v && *v < s.hi[k], "{} = {v}", s.names[k]);
        }
        for (k, v) in [l.sigma0, l.sigma1].iter().enumerate() {
            assert!(d.lo[k] < *v && *v < d.hi[k], "{} = {v}", d.names[k]);
        }
    }
    // Every point of the box has positive levels and Stribeck velocity, and no negative
    // viscous friction.
    let corner = lugre::static_params(&s.lo, &LuGre::SEED2_CFA);
    assert!(corner.fc > 0.0 && corner.fs > 0.0 && corner.ws > 0.0 && corner.sigma2 >= 0.0);
}

#[test]
fn static_samples_span_the_papers_fig5() {
    // Fig. 5: ±8 rad/s against ±0.15 N·m. The truth here comes from the plain Stribeck formula,
    // not from the identification's model.
    let t = LuGre::SEED2_CFA;
    let samples = lugre::static_samples(&t, 0.0, 1);
    let top = samples.iter().map(|s| s.0.abs()).fold(0.0, f64::max);
    assert!((top - 8.0).abs() < 1e-9, "{top}");
    for &(w, tau) in &samples {
        let g = t.fc + (t.fs - t.fc) * (-(w / t.ws).powi(2)).exp();
        assert!((tau - (g * w.signum() + t.sigma2 * w)).abs() < 1e-12);
        assert!(tau.abs() < 0.15 && tau * w > 0.0, "ω {w}: {tau}");
    }
}
