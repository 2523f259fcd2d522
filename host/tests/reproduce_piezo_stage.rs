//! `plantlab reproduce piezo-stage`, shortened, in process: the seed's result (feedforward + PI
//! tracks better than feedforward alone) with margins, the identification near the simulated
//! stage, and every file the report promises.

use plantlab_hil::plant::PlantSpec;
use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::piezo_stage::{self, Control, Trajectory};
use plantlab_host::reproduce::{self, Seed, StudyOptions};
use plantlab_shared::ControllerConfig;

#[test]
fn shortened_study_shows_feedforward_plus_pi_beating_feedforward_alone() {
    let out = std::env::temp_dir().join(format!(
        "plantlab-reproduce-piezo-stage-{}",
        std::process::id()
    ));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 1);
    let summary = reproduce::reproduce(Seed::PiezoStage, opts, |_| {}).unwrap();
    let f = piezo_stage::read_findings(&out).unwrap();

    let failures = f.paper_result_failures();
    assert!(failures.is_empty(), "{failures:#?}");
    // Feedforward alone leaves the creep uncorrected on the contour by far more than the PI.
    let ff = f
        .tracking(Trajectory::Contour, Control::Feedforward)
        .unwrap();
    let pi = f
        .tracking(Trajectory::Contour, Control::FeedforwardPi)
        .unwrap();
    assert!(
        pi.contour_rms_m.unwrap() < 0.5 * ff.contour_rms_m.unwrap(),
        "{ff:?} {pi:?}"
    );

    // The identification lands near the simulated stage (creep and crosstalk bias it a little).
    for a in &f.axes {
        assert!((a.gain_m_per_v / 9.072e-7 - 1.0).abs() < 0.08, "{a:?}");
        assert!((a.alpha - 0.42).abs() < 0.1, "{a:?}");
        assert!((a.resonance_hz / 800.0 - 1.0).abs() < 0.05, "{a:?}");
        assert!(a.fit_rms_m < 0.5e-6, "{a:?}");
    }
    for t in &f.tuning {
        assert!(t.ultimate.gain > 0.0 && t.ultimate.period_s > 0.0);
        assert!((t.kp_v_per_m / t.ultimate.gain - 0.45).abs() < 1e-9);
    }
    assert_eq!(
        summary.verdict.as_deref(),
        Some(f.sim_to_real_verdict.as_str())
    );
    // The creep the "real" stage has is among the two best candidates and closes most of the
    // held-out gap (whether it is the verdict, the report says).
    let creep = f
        .sim_to_real_candidates
        .iter()
        .position(|(e, _)| e == "creep");
    assert!(
        creep.is_some_and(|k| k < 2 && f.sim_to_real_candidates[k].1 > 0.5),
        "{:?}",
        f.sim_to_real_candidates
    );

    for name in [
        "report.md",
        "identification.csv",
        "sim_to_real_run.csv",
        "identification.svg",
        "pso_convergence.svg",
        "contour_xy.svg",
        "sim_to_real/report.md",
        "sim_to_real/diagnosis.json",
    ] {
        assert!(out.join(name).is_file(), "{name} missing");
    }
    for t in Trajectory::ALL {
        for c in ["ff", "ff_pi"] {
            let csv = out.join(format!("{}_{c}.csv", t.name()));
            assert!(csv.is_file(), "{} missing", csv.display());
        }
        assert!(out.join(format!("tracking_{}.svg", t.name())).is_file());
    }
    let plant = std::fs::read_to_string(out.join("identified_stage.toml")).unwrap();
    let PlantSpec::PiezoStage(p) = PlantSpec::from_toml(&plant, "identified_stage.toml").unwrap()
    else {
        panic!("not a piezo stage");
    };
    assert!((p.gain_m_per_v() - f.axes[0].gain_m_per_v).abs() < 1e-12);
    for file in ["controller_ff.toml", "controller_ff_pi.toml"] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        let law: ControllerConfig = toml::from_str(&text).unwrap();
        assert!(matches!(law, ControllerConfig::PiezoStage(_)), "{file}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("Sim-to-real") && report.contains("Wall time"));
    std::fs::remove_dir_all(&out).unwrap();
}
