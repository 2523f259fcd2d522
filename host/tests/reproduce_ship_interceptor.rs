//! `plantlab reproduce ship-interceptor`, the shortened study with the in-process firmware: the
//! seed's qualitative results (GA beats least squares on validation; sliding mode's steady-state
//! trim error below PID's where it holds), the report and its files.

mod common;

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::ship_interceptor::{self, ShipResults};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions, StudySummary};

fn short_study(name: &str) -> (StudySummary, ShipResults) {
    let opts = StudyOptions::short(
        FirmwareChoice::InProcess,
        common::scratch("reproduce-ship", name),
        1,
    );
    reproduce_with(
        Seed::ShipInterceptor,
        opts,
        |_| {},
        ship_interceptor::run_study,
    )
    .unwrap()
}

#[test]
fn short_study_reproduces_the_seeds_identification_and_trim_results() {
    let (summary, r) = short_study("study");

    // GA vs least squares: the GA's model is better on training and on both validation tests,
    // by a margin.
    let (ga, ls) = r.training_total;
    assert!(ga < 0.95 * ls, "training: GA {ga} vs LS {ls}");
    assert_eq!(
        r.validation.iter().map(|v| v.0).collect::<Vec<_>>(),
        [8, 13]
    );
    for &(test, ga, ls) in &r.validation {
        assert!(ga < 0.98 * ls, "validation test {test}: GA {ga} vs LS {ls}");
        assert!(
            ga > 0.0 && ga < 0.1,
            "validation test {test}: GA objective {ga}"
        );
    }
    // The step tests, used in no fit, are far from the operating stroke: both models are worse.
    assert!(r.steps_total.0 > ga && r.steps_total.1 > ls);

    // Trim: 3° lies beyond the interceptor's reach; there sliding mode holds full stroke most of
    // the time and comes nearer the target than PID, whose P and D terms follow the waves.
    let desired: Vec<f64> = r.trim.iter().map(|row| row.desired_deg).collect();
    assert_eq!(desired, [3.0, 4.0, 5.0]);
    let at3 = &r.trim[0];
    assert!(
        at3.smc.error_pct < 0.6 * at3.pid.error_pct,
        "3°: SMC {:.2} % vs PID {:.2} %",
        at3.smc.error_pct,
        at3.pid.error_pct
    );
    assert!(
        at3.smc.full_stroke_share > 0.8 && at3.smc.full_stroke_share > at3.pid.full_stroke_share
    );
    // Within reach both laws integrate the error: each holds the mean trim within 1.5 %, and
    // the waves' share keeps the mean |error| between 0.02° and 0.3°.
    for row in &r.trim[1..] {
        for (law, m) in [("PID", &row.pid), ("SMC", &row.smc)] {
            assert!(
                m.error_pct < 1.5,
                "{}°: {law} {:.2} %",
                row.desired_deg,
                m.error_pct
            );
            assert!(
                (0.02..0.3).contains(&m.mean_abs_error_deg),
                "{}°: {law} mean |error| {:.3}°",
                row.desired_deg,
                m.mean_abs_error_deg
            );
        }
    }

    // The report: the tables, the verdicts as measured, the files and the sim-to-real section.
    let report = std::fs::read_to_string(&summary.report).unwrap();
    for text in [
        "GA vs least squares (the seed's objective table)",
        "validation tests: holds",
        "holds at 3°; not reproduced at 4°, 5°",
        "## Sim-to-real",
        "Does the diagnosis find the effect built into the \"real\" hull (backlash)?",
        "Wall time of the study",
    ] {
        assert!(report.contains(text), "report lacks {text:?}");
    }
    let dir = summary.report.parent().unwrap();
    let csvs = summary.files.iter().filter(|f| f.ends_with(".csv")).count();
    assert_eq!(csvs, 15 + 6 + 1, "{:?}", summary.files);
    for f in &summary.files {
        assert!(dir.join(f).is_file(), "{f} listed but not written");
    }
    let toml = std::fs::read_to_string(dir.join("identified_heave_pitch.toml")).unwrap();
    assert!(toml.contains("kind = \"heave_pitch\""), "{toml}");
    assert_eq!(summary.verdict.as_deref(), Some(r.verdict.as_str()));
    assert!(!r.verdict.is_empty());
    assert!(
        summary.wall_s < 60.0,
        "short study took {} s",
        summary.wall_s
    );
}

#[test]
fn an_unwritable_report_folder_is_a_clear_error_on_the_command_line() {
    let file = common::scratch("reproduce-ship", "a_file");
    std::fs::write(&file, b"not a folder").unwrap();
    let out = file.join("report");
    let (code, _, stderr) = common::plantlab(&[
        "reproduce",
        "ship-interceptor",
        "--short",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_ne!(code, 0, "{stderr}");
    assert!(stderr.to_lowercase().contains("error"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
