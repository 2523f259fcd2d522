//! Seed 5's shortened study in process: the paper's qualitative results that hold, with margins,
//! and the report's files. The seed's "GA-BP fuzzy PID has the lowest MAE at every frequency"
//! holds at some seeds only (it ties with BP feedforward + PID; the report says so per run), so
//! the test asserts the tie and that both beat PID alone.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::piezo_actuator::{self, PAPER_A0_PER_S2, PAPER_A1_PER_S};
use plantlab_host::reproduce::StudyOptions;

mod common;

/// The "real" actuator's mechanism is the seed's G(s): ωn = √3376.77 = 58.1 rad/s,
/// ζ = 18.59/(2·58.1) = 0.160. The chirp's FRF fit on it (creep and rate-dependent hysteresis
/// on, which the second-order model lacks; held-out complex error 19.8 %) measured at seeds 1, 2,
/// 3, 5: ωn −4.34 %, ζ −2.9 … −3.0 %. The bounds leave some 40 % and 3× of that for platforms.
const WN_TOLERANCE: f64 = 0.06;
const ZETA_TOLERANCE: f64 = 0.1;

#[test]
fn shortened_study_gives_the_papers_shape() {
    let out = std::env::temp_dir().join(format!("plantlab-s5-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 5);
    let (summary, f) = piezo_actuator::run(opts, |_| {}).unwrap();

    // G(s): the mechanism's mode and damping, as the simulated actuator has them.
    let wn = f.identified.natural_frequency_rad_s().unwrap();
    let zeta = f.identified.damping_ratio().unwrap();
    let (true_wn, true_zeta) = (
        PAPER_A0_PER_S2.sqrt(),
        PAPER_A1_PER_S / (2.0 * PAPER_A0_PER_S2.sqrt()),
    );
    eprintln!(
        "G(s): ωn {wn:.2} rad/s ({:+.2} %), ζ {zeta:.4} ({:+.1} %), held-out complex error {:.2} %",
        100.0 * (wn / true_wn - 1.0),
        100.0 * (zeta / true_zeta - 1.0),
        f.frf_fit.holdout_re_pct
    );
    assert!((wn / true_wn - 1.0).abs() < WN_TOLERANCE, "ωn {wn}");
    assert!((zeta / true_zeta - 1.0).abs() < ZETA_TOLERANCE, "ζ {zeta}");

    // Table 5: both networks (one step ahead) well below the PI model's RMSE.
    let rmse = |name: &str| {
        f.hysteresis
            .iter()
            .find(|s| s.model == name)
            .unwrap()
            .holdout
            .rmse
    };
    eprintln!(
        "held-out RMSE: PI {:.3} µm, BP {:.3} µm, GA-BP {:.3} µm",
        rmse("PI"),
        rmse("BP"),
        rmse("GA-BP")
    );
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
    // margin, GA-BP fuzzy PID and BP feedforward + PID (an extra row) tie, and all feedback
    // beats open loop.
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
    eprintln!("MAE 1/2/3 Hz: GA-BP fuzzy {best:?}, BP {bp:?}, PID {pid:?}, open {open:?}");
    for j in 0..3 {
        let hz = j + 1;
        assert!(best[j] < 0.8 * pid[j], "{hz} Hz: {best:?} vs PID {pid:?}");
        assert!(bp[j] < 0.8 * pid[j], "{hz} Hz: {bp:?} vs PID {pid:?}");
        assert!(best[j] < 1.2 * bp[j], "{hz} Hz: {best:?} vs BP {bp:?}");
        assert!(pid[j] < 0.5 * open[j], "{hz} Hz: {pid:?} vs open {open:?}");
    }
    // The seed's "BP feedforward" row is the BP inverse alone, open loop: it takes out part of
    // the hysteresis (below uncontrolled) but, without feedback, not the creep and the drift.
    let ff = row("BP feedforward");
    eprintln!("MAE 1/2/3 Hz: BP feedforward alone {ff:?}");
    for j in 0..3 {
        assert!(ff[j] < open[j] && ff[j] > bp[j], "{} Hz: {ff:?}", j + 1);
    }
    // The error grows with frequency, as in the seed's table.
    assert!(best[0] < best[2], "{best:?}");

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
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(
        report.contains("Table 6")
            && report.contains("Sim-to-real")
            && report.contains("## Fidelity")
    );
    assert_eq!(
        common::sim_to_real_is_consistent(&out, &report).0,
        f.verdict
    );
    std::fs::remove_dir_all(&out).unwrap();
}
