//! Seed 5's shortened study in process: the paper's qualitative results that hold, with margins,
//! and the report's files. The seed's "GA-BP fuzzy PID has the lowest MAE at every frequency"
//! holds at some seeds only (it ties with BP feedforward + PID; the report says so per run), so
//! the test asserts the tie and that both beat PID alone.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::piezo_actuator::{self, PAPER_A0_PER_S2};
use plantlab_host::reproduce::StudyOptions;

#[test]
fn shortened_study_gives_the_papers_shape() {
    let out = std::env::temp_dir().join(format!("plantlab-s5-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 5);
    let (summary, f) = piezo_actuator::run(opts, |_| {}).unwrap();

    // G(s): the mechanism's mode within 8 % of the seed's ωn, lightly damped as the seed's.
    let wn = f.identified.natural_frequency_rad_s().unwrap();
    let zeta = f.identified.damping_ratio().unwrap();
    assert!((wn / PAPER_A0_PER_S2.sqrt() - 1.0).abs() < 0.08, "ωn {wn}");
    assert!((0.08..0.3).contains(&zeta), "ζ {zeta}");

    // Table 5: both networks (one step ahead) well below the PI model's RMSE.
    let rmse = |name: &str| {
        f.hysteresis
            .iter()
            .find(|s| s.model == name)
            .unwrap()
            .holdout
            .rmse
    };
    assert!(rmse("BP") < 0.6 * rmse("PI"), "{:?}", f.hysteresis);
    assert!(rmse("GA-BP") < 0.6 * rmse("PI"), "{:?}", f.hysteresis);

    // Step + disturbance: feedback shrinks the disturbance's peak against feedforward alone.
    let peak = |i: usize| f.step[i].disturbance_peak_m;
    assert!(
        peak(1) < 0.7 * peak(0) && peak(2) < 0.7 * peak(0),
        "{:?}",
        f.step
    );

    // Table 6: the hysteresis feedforward with feedback beats PID alone at every frequency by a
    // margin, GA-BP fuzzy PID and BP feedforward + PID tie, and all feedback beats open loop.
    let row = |name: &str| {
        f.tracking
            .iter()
            .find(|r| r.controller == name)
            .unwrap()
            .mae_m
    };
    let best = row("GA-BP feedforward + fuzzy PID");
    let bp = row("BP feedforward + PID");
    let (pid, open) = (row("PID"), row("uncontrolled"));
    for j in 0..3 {
        let hz = j + 1;
        assert!(best[j] < 0.8 * pid[j], "{hz} Hz: {best:?} vs PID {pid:?}");
        assert!(bp[j] < 0.8 * pid[j], "{hz} Hz: {bp:?} vs PID {pid:?}");
        assert!(best[j] < 1.2 * bp[j], "{hz} Hz: {best:?} vs BP {bp:?}");
        assert!(pid[j] < 0.5 * open[j], "{hz} Hz: {pid:?} vs open {open:?}");
    }
    // The error grows with frequency, as in the seed's table.
    assert!(best[0] < best[2], "{best:?}");

    assert!(!f.verdict.is_empty());
    for file in [
        "report.md",
        "g_identified.toml",
        "g_paper.toml",
        "frf_chirp.csv",
        "hysteresis.csv",
        "track_3hz_ga_bp_ff_fuzzy_pid.csv",
        "bode.svg",
        "sim_to_real/report.md",
        "sim_to_real/diagnosis.json",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    assert_eq!(summary.verdict.as_deref(), Some(f.verdict.as_str()));
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(report.contains("Table 6") && report.contains("Sim-to-real"));
    std::fs::remove_dir_all(&out).unwrap();
}
