//! Seed 2's shortened study in-process: the seed's qualitative results (CFA reaches a lower
//! identification cost than GSO; MTJ + MB tracks with the smallest task-space error) and the
//! report's files.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::identify::lugre::{LuGre, Optimiser};
use plantlab_host::reproduce::arm_lugre::{self, TaskLaw};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

#[test]
fn shortened_study_gives_the_seed_ranking_and_writes_the_report() {
    let out = std::env::temp_dir().join(format!("plantlab-repro-arm-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 1);
    let (summary, outcome) =
        reproduce_with(Seed::ArmLugre, opts, |_| {}, arm_lugre::run_study).unwrap();

    // Identification: CFA recovers the friction the data were made with, and beats GSO.
    let cfa = outcome.by(Optimiser::Cfa).unwrap();
    let gso = outcome.by(Optimiser::Gso).unwrap();
    let truth = LuGre::SEED2_CFA;
    for (name, got, want) in [
        ("Fc", cfa.params.fc, truth.fc),
        ("sigma2", cfa.params.sigma2, truth.sigma2),
        ("sigma0", cfa.params.sigma0, truth.sigma0),
    ] {
        assert!(
            ((got - want) / want).abs() < 0.1,
            "CFA {name}: {got} vs {want}"
        );
    }
    assert!(
        cfa.static_cost < gso.static_cost,
        "static cost CFA {} vs GSO {}",
        cfa.static_cost,
        gso.static_cost
    );

    // Tracking: MTJ + MB has the smallest task-space error, by a margin.
    let rms = |law| outcome.errors(law).unwrap().rms_distance_m;
    let mtj = rms(TaskLaw::MtjModelBased);
    for law in [
        TaskLaw::TjModelBased,
        TaskLaw::TjRbf,
        TaskLaw::ComputedTorqueModelBased,
    ] {
        assert!(
            mtj < 0.8 * rms(law),
            "MTJ + MB {mtj:.3e} m vs {} {:.3e} m",
            law.label(),
            rms(law)
        );
    }
    assert!(mtj < 1e-3, "MTJ + MB RMS {mtj:.3e} m");
    // In-process the cost clock is host time: no MCU step cost is claimed.
    assert!(outcome.mcu_cost.is_none());

    // Sim-to-real: the unmodelled joint friction is found.
    assert!(
        outcome.verdict.contains("friction"),
        "verdict {}",
        outcome.verdict
    );
    assert_eq!(summary.verdict.as_deref(), Some(outcome.verdict.as_str()));

    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(report.contains("Table 6") && report.contains("Sim-to-real"));
    // The report's verdicts follow the measured figures.
    assert!(report.contains("reproduced: MTJ + MB has the smallest RMS"));
    assert!(report.contains("| GSO evaluations |"));
    assert!(report.contains(&format!("The verdict is `{}`", outcome.verdict)));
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
    assert!((sigma0 - cfa.params.sigma0).abs() < 1e-5, "{sigma0}");
    std::fs::remove_dir_all(&out).unwrap();
}
