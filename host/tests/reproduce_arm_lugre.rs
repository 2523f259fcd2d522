//! Seed 2's shortened study in-process: the identification recovers the friction the data were
//! made with, to the accuracy the short budget reaches; every law tracks the circle far better
//! than no control; the comparison is fair (same budget for every optimiser); and the report's
//! verdicts follow the measured figures (which law tracks best, whether the diagnosis found the
//! friction) rather than the test pinning them.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::identify::lugre::{LuGre, Optimiser};
use plantlab_host::reproduce::arm_lugre::{self, TaskLaw};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

mod common;

/// CFA's accuracy with the short study's 2000 evaluations a stage, relative to the true
/// friction. Measured at seed 1: Fc within 0.7 %, Fs 0.4 %, ωs 5.4 %, σ2 5.1 %, σ0 0.2 %,
/// σ1 0.02 %; the noise-limited optimum itself has σ2 −3.2 %. ωs shapes a bump of
/// Fs − Fc = 0.007 N·m, seven times the samples' 1e-3 N·m noise, and is the least determined;
/// the tolerances leave room for other platforms.
const CFA_SHORT_ACCURACY: [(&str, f64); 6] = [
    ("Fc", 0.04),
    ("Fs", 0.04),
    ("ωs", 0.25),
    ("σ2", 0.12),
    ("σ0", 0.04),
    ("σ1", 0.04),
];

#[test]
fn shortened_study_identifies_tracks_and_reports_its_own_verdicts() {
    let out = std::env::temp_dir().join(format!("plantlab-repro-arm-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 1);
    let (summary, outcome) =
        reproduce_with(Seed::ArmLugre, opts, |_| {}, arm_lugre::run_study).unwrap();

    // Identification: every optimiser spent the same budget on the same samples.
    let truth = LuGre::SEED2_CFA;
    let params = |l: &LuGre| {
        [
            ("Fc", l.fc),
            ("Fs", l.fs),
            ("ωs", l.ws),
            ("σ2", l.sigma2),
            ("σ0", l.sigma0),
            ("σ1", l.sigma1),
        ]
    };
    let worst = |l: &LuGre| {
        params(l)
            .iter()
            .zip(params(&truth))
            .map(|((name, got), (_, want))| (((got - want) / want).abs(), *name))
            .fold((0.0, ""), |a, b| if b.0 > a.0 { b } else { a })
    };
    for id in &outcome.identified {
        let each: Vec<String> = params(&id.params)
            .iter()
            .zip(params(&truth))
            .map(|((name, got), (_, want))| format!("{name} {:+.2} %", 100.0 * (got / want - 1.0)))
            .collect();
        eprintln!("{:?}: {}", id.optimiser, each.join(", "));
        let (err, at) = worst(&id.params);
        eprintln!(
            "{:?}: worst parameter error {:.2} % ({at}), evaluations {:?}, costs {:.3e} / {:.3e}",
            id.optimiser,
            100.0 * err,
            id.evaluations,
            id.static_cost,
            id.dynamic_cost
        );
        assert!(id.static_cost.is_finite() && id.dynamic_cost.is_finite());
    }
    let budgets: Vec<[usize; 2]> = outcome.identified.iter().map(|i| i.evaluations).collect();
    let cfa = outcome.by(Optimiser::Cfa).unwrap();
    assert_eq!(budgets.len(), 3, "CFA, GSO and PSO");
    assert!(
        budgets.iter().all(|b| *b == [2000, 2000]),
        "unequal budgets {budgets:?}"
    );
    for ((name, got), (_, want)) in params(&cfa.params).iter().zip(params(&truth)) {
        if let Some((_, tolerance)) = CFA_SHORT_ACCURACY.iter().find(|(n, _)| n == name) {
            assert!(
                (got / want - 1.0).abs() < *tolerance,
                "CFA {name}: {got} against {want}"
            );
        }
    }

    // Tracking: every law follows the circle, far better than no control at all (the arm at
    // rest on the circle's first point; the short study runs half a lap, 2000 periods).
    let n = 2000;
    let open_loop = (0..n)
        .map(|k| {
            let (p, p0) = (arm_lugre::circle(k as f64 * 1e-3), arm_lugre::circle(0.0));
            (p[0] - p0[0]).powi(2) + (p[1] - p0[1]).powi(2)
        })
        .sum::<f64>()
        / n as f64;
    let open_loop = open_loop.sqrt();
    assert_eq!(outcome.tracking.len(), TaskLaw::ALL.len());
    for (law, e) in &outcome.tracking {
        eprintln!(
            "{}: RMS ‖e‖ {:.4} mm (open loop {:.2} mm)",
            law.label(),
            e.rms_distance_m * 1e3,
            open_loop * 1e3
        );
        assert!(e.rms_distance_m.is_finite(), "{}", law.label());
        assert!(
            e.rms_distance_m < 0.1 * open_loop,
            "{}: {:.3e} m against {open_loop:.3e} m open loop",
            law.label(),
            e.rms_distance_m
        );
        assert!((0..2).all(|i| e.max_m[i].is_finite() && e.max_m[i] >= e.rms_m[i]));
    }
    // MTJ as written (an integrator at zero error, bounded by the torque clamp) and the leaky
    // variant beside it both track.
    let leaky = outcome.leaky_mtj.rms_distance_m;
    eprintln!("MTJ + MB, leaky: RMS ‖e‖ {:.4} mm", leaky * 1e3);
    assert!(
        leaky.is_finite() && leaky < 0.1 * open_loop,
        "{leaky:.3e} m"
    );
    // In-process the cost clock is host time: no MCU step cost is claimed.
    assert!(outcome.mcu_cost.is_none());

    // The report states the ranking the figures give, whichever law it is.
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(
        report.contains("Table 6")
            && report.contains("Sim-to-real")
            && report.contains("## Fidelity")
    );
    let rms = |law| outcome.errors(law).unwrap().rms_distance_m;
    let best = TaskLaw::ALL
        .into_iter()
        .min_by(|a, b| rms(*a).total_cmp(&rms(*b)))
        .unwrap();
    if best == TaskLaw::MtjModelBased {
        assert!(report.contains("reproduced: MTJ + MB has the smallest RMS"));
    } else {
        assert!(report.contains(&format!(
            "**not reproduced**: {} has the smallest RMS",
            best.label()
        )));
    }
    assert!(report.contains("| GSO evaluations |"));
    // Whether CFA ends below GSO (the seed's claim), the report says from the costs.
    let gso = outcome.by(Optimiser::Gso).unwrap();
    let word = |a: f64, b: f64| if a <= b { "lower" } else { "**higher**" };
    assert!(report.contains(&format!(
        "CFA's final cost is {} than GSO's in the static stage and {} in the dynamic stage",
        word(cfa.static_cost, gso.static_cost),
        word(cfa.dynamic_cost, gso.dynamic_cost)
    )));
    // The sim-to-real verdict: the figures behind it agree, and the report says whether it is
    // the rig's friction.
    let verdict = common::sim_to_real_is_consistent(&out, &report).0;
    assert!(report.contains(&format!("The verdict is `{verdict}`")));
    assert_eq!(
        report.contains("**not found**"),
        !verdict.ends_with("friction"),
        "verdict {verdict}"
    );

    for file in [
        "report.md",
        "lugre_identified.toml",
        "lugre_comparison.svg",
        "task_paths.svg",
        "task_errors.svg",
        "circle_mtj_mb.csv",
        "circle_tj_mb.csv",
        "circle_tj_rbf.csv",
        "circle_ct_mb.csv",
        "circle_mtj_leaky_mb.csv",
        "real_joint1_pid.csv",
        "sim_to_real/report.md",
        "sim_to_real/diagnosis.json",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let toml_text = std::fs::read_to_string(out.join("lugre_identified.toml")).unwrap();
    let table: toml::Table = toml_text.parse().unwrap();
    let sigma0 = table["cfa"]["friction"]["sigma0_nm_per_rad"]
        .as_float()
        .unwrap();
    // Written as the firmware's f32.
    assert!((sigma0 / cfa.params.sigma0 - 1.0).abs() < 1e-6, "{sigma0}");
    std::fs::remove_dir_all(&out).unwrap();
}
