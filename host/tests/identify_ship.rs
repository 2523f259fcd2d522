//! Seed-4 heave–pitch identification on data simulated from known matrices (the seed's Table 7),
//! with the seed's train/validation split: GA on simulation error vs equation-error least
//! squares.

mod common;

use indicatif::ProgressBar;
use plantlab_host::identify::ga::Ga;
use plantlab_host::identify::ship::{self, Experiment, HeavePitch};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const DT: f64 = 0.02;

/// The seed's tests through the known hull, 3 % sensor noise on heave and pitch.
fn experiments(tests: &[usize]) -> Vec<Experiment> {
    let truth = HeavePitch::seed4();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    tests
        .iter()
        .map(|&test| {
            let u = ship::plan_input(test, 6.0, DT).unwrap();
            let (mut heave, mut pitch) = truth.simulate(&u, DT);
            for v in [&mut heave, &mut pitch] {
                let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
                let noise = Normal::new(0.0, 0.03 * rms).unwrap();
                for x in v.iter_mut() {
                    *x += noise.sample(&mut rng);
                }
            }
            Experiment {
                test,
                u,
                heave,
                pitch,
            }
        })
        .collect()
}

#[test]
fn ga_refining_least_squares_beats_it_on_the_seed_split() {
    let train = experiments(&ship::TRAINING);
    let val = experiments(&ship::VALIDATION);
    let ga = Ga {
        population: 60,
        generations: 40,
        seed: 4,
        ..Ga::default()
    };
    let search = ship::ShipSearch {
        ga,
        start: ship::GaStart::AroundLeastSquares { spread: 0.2 },
        smoothing: 5,
    };
    let fit = ship::identify(&train, &val, DT, &search, &ProgressBar::hidden()).unwrap();
    let (ga_total, ls_total) = fit.training_total;
    // Measured: training total GA 0.0179 vs LS 0.0484; validation 0.0020 vs 0.0058 (test 8),
    // 0.0023 vs 0.0060 (test 13); the noise floor is 2·0.03² = 0.0018 per test.
    assert!(ga_total < 0.5 * ls_total, "{ga_total} vs {ls_total}");
    for (test, g, l) in &fit.validation {
        assert!(*g < 0.6 * l && *g < 0.0035, "test {test}: GA {g} vs LS {l}");
    }
    // Least squares without the prefilter: differencing the noise ruins it.
    let raw = ship::least_squares(&train, DT, 1).unwrap();
    let raw_total: f64 = train.iter().map(|e| raw.objective(e, DT)).sum();
    assert!(raw_total > 10.0 * ls_total, "{raw_total} vs {ls_total}");
    assert!(fit.ga.is_stable());
}

fn plan_csv(tests: &[usize]) -> String {
    let mut csv = String::from("test,t,u,heave,pitch\n");
    for e in experiments(tests) {
        for k in 0..e.u.len() {
            let t = k as f64 * DT;
            let (test, u, z, th) = (e.test, e.u[k], e.heave[k], e.pitch[k]);
            csv.push_str(&format!("{test},{t},{u},{z},{th}\n"));
        }
    }
    csv
}

#[test]
fn cli_prints_ga_vs_least_squares_and_names_a_missing_test() {
    let data = common::scratch("ship", "plan.csv");
    let all: Vec<usize> = (6..=15).collect();
    std::fs::write(&data, plan_csv(&all)).unwrap();
    let out = common::scratch("ship", "hull.toml");
    let (code, stdout, err) = common::plantlab(&[
        "identify".as_ref(),
        "ship".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--ga-population".as_ref(),
        "20".as_ref(),
        "--ga-generations".as_ref(),
        "3".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("validation test 8") && stdout.contains("validation test 13"),
        "{stdout}"
    );
    let toml_text = std::fs::read_to_string(&out).unwrap();
    assert!(toml_text.contains("kind = \"heave_pitch\""), "{toml_text}");

    std::fs::write(&data, plan_csv(&[6, 7, 8, 9, 10, 11, 12, 14, 15])).unwrap();
    let (code, _, err) = common::plantlab(&[
        "identify".as_ref(),
        "ship".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("plan.csv") && err.contains("test 13: 0 samples"),
        "{err}"
    );

    std::fs::write(&data, plan_csv(&all)).unwrap();
    let (code, _, err) = common::plantlab(&[
        "identify".as_ref(),
        "ship".as_ref(),
        "--data".as_ref(),
        data.as_os_str(),
        "--spread".as_ref(),
        "0".as_ref(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bounds of `a1`"), "{err}");
}
