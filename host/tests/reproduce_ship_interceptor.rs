//! `plantlab reproduce ship-interceptor`, the shortened study with the in-process firmware: the
//! fairness of the GA-vs-least-squares comparison (random starts, one budget, least squares
//! refined never worse), the trim physics in still water and in waves (integral action within
//! reach, saturation beyond it), the report's verdicts as the figures give them, and its files.

mod common;

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::identify::ga::Ga;
use plantlab_host::reproduce::ship_interceptor::{self, ShipResults, TrimRow, GA_RUNS};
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

fn show(water: &str, rows: &[TrimRow]) {
    for row in rows {
        eprintln!(
            "{water} {}°: PID {:.3}° {:.2} % (|e| {:.3}°, full stroke {:.0} %), SMC {:.3}° {:.2} % (|e| {:.3}°, full stroke {:.0} %)",
            row.desired_deg,
            row.pid.mean_deg,
            row.pid.error_pct,
            row.pid.mean_abs_error_deg,
            100.0 * row.pid.full_stroke_share,
            row.smc.mean_deg,
            row.smc.error_pct,
            row.smc.mean_abs_error_deg,
            100.0 * row.smc.full_stroke_share
        );
    }
}

#[test]
fn short_study_compares_ga_and_least_squares_fairly_and_holds_trim_within_reach() {
    let (summary, r) = short_study("study");
    let id = &r.identification;

    // The GA from random populations: several runs of their own seeds, one budget each (at
    // most the GA's population × (generations + 1) evaluations).
    let budget = {
        let ga = Ga::default();
        ga.population * (ga.generations + 1)
    };
    assert!(id.ga_random.len() >= 3 && id.ga_random.len() <= GA_RUNS);
    let mut seeds: Vec<u64> = id.ga_random.iter().map(|run| run.seed).collect();
    seeds.dedup();
    assert_eq!(seeds.len(), id.ga_random.len(), "{seeds:?}");
    let ls = &id.least_squares;
    for run in &id.ga_random {
        let o = &run.objectives;
        eprintln!(
            "GA seed {}: training {:.4}, validation {:.4} / {:.4}, steps {:.4} ({} evaluations)",
            run.seed,
            o.training_total,
            o.validation[0].1,
            o.validation[1].1,
            o.steps_total,
            run.evaluations
        );
        assert!(run.evaluations > 0 && run.evaluations <= budget);
        assert!(o.training_total.is_finite() && o.training_total > 0.0);
    }
    eprintln!(
        "LS: training {:.4}, validation {:.4} / {:.4}; GA refining LS: training {:.4}, validation {:.4} / {:.4}",
        ls.training_total,
        ls.validation[0].1,
        ls.validation[1].1,
        id.ga_refined.training_total,
        id.ga_refined.validation[0].1,
        id.ga_refined.validation[1].1
    );
    assert_eq!(
        ls.validation.iter().map(|v| v.0).collect::<Vec<_>>(),
        [8, 13]
    );
    // Started from least squares and elitist, the refinement never ends above it on training.
    assert!(id.ga_refined.training_total <= ls.training_total);
    // The step tests, used in no fit, lie far from the operating stroke: worse than training.
    assert!(ls.steps_total > ls.training_total);

    // Trim. The hull's static map ends at 3.03° at full stroke: 3° is out of reach, 4° and 5°
    // within it.
    assert!(
        (r.full_stroke_deg - 3.03).abs() < 0.01,
        "{}",
        r.full_stroke_deg
    );
    show("still", &r.trim_still);
    show("waves", &r.trim_waves);
    for rows in [&r.trim_still, &r.trim_waves] {
        let desired: Vec<f64> = rows.iter().map(|row| row.desired_deg).collect();
        assert_eq!(desired, [3.0, 4.0, 5.0]);
        assert_eq!(
            rows.iter().map(|row| row.reachable).collect::<Vec<_>>(),
            [false, true, true]
        );
    }
    // Beyond reach the interceptor saturates: in still water neither law trims below the
    // full-stroke trim (by more than the gauge's noise), and sliding mode sits at full stroke.
    let at3 = &r.trim_still[0];
    for m in [&at3.pid, &at3.smc] {
        assert!(m.mean_deg > r.full_stroke_deg - 0.05, "3°: {}", m.mean_deg);
    }
    assert!(
        at3.smc.full_stroke_share > 0.8,
        "{}",
        at3.smc.full_stroke_share
    );
    // Within reach both laws integrate the error: the mean trim within 1.5 % in both waters;
    // in still water the gauge noise (0.05° RMS) and the laws' chatter are left in the mean
    // |error|, in waves the waves' share besides.
    for (rows, band) in [(&r.trim_still, 0.0..0.15), (&r.trim_waves, 0.02..0.3)] {
        for row in &rows[1..] {
            for (law, m) in [("PID", &row.pid), ("SMC", &row.smc)] {
                assert!(
                    m.error_pct < 1.5,
                    "{}°: {law} {:.2} %",
                    row.desired_deg,
                    m.error_pct
                );
                assert!(
                    band.contains(&m.mean_abs_error_deg),
                    "{}°: {law} mean |error| {:.3}°",
                    row.desired_deg,
                    m.mean_abs_error_deg
                );
            }
        }
    }

    // The report: the tables, the verdicts the figures give (whichever they are), the files and
    // the sim-to-real section.
    let report = std::fs::read_to_string(&summary.report).unwrap();
    let trim = |rows: &[TrimRow]| -> String {
        let at = |smc_better: bool| -> String {
            rows.iter()
                .filter(|row| {
                    row.reachable && (row.smc.error_pct < row.pid.error_pct) == smc_better
                })
                .map(|row| format!("{:.0}°", row.desired_deg))
                .collect::<Vec<_>>()
                .join(", ")
        };
        match (at(true), at(false)) {
            (holds, fails) if fails.is_empty() => {
                format!("holds at every reachable trim ({holds}).")
            }
            (holds, fails) if holds.is_empty() => format!("not reproduced ({fails})."),
            (holds, fails) => format!("holds at {holds}; not reproduced at {fails}."),
        }
    };
    for text in [
        "GA vs least squares (the seed's objective table)",
        "GA from random (the seed's method)",
        &format!("(reachable set points): {}", trim(&r.trim_still)),
        &format!("(reachable set points): {}", trim(&r.trim_waves)),
        "3° is unreachable",
        "## Fidelity",
        "## Sim-to-real",
        "Does the diagnosis find the effect built into the \"real\" hull (backlash)?",
        "Wall time of the study",
    ] {
        assert!(report.contains(text), "report lacks {text:?}");
    }
    let dir = summary.report.parent().unwrap();
    let csvs = summary.files.iter().filter(|f| f.ends_with(".csv")).count();
    assert_eq!(csvs, 15 + 2 * 6 + 1, "{:?}", summary.files);
    for f in &summary.files {
        assert!(dir.join(f).is_file(), "{f} listed but not written");
    }
    let toml = std::fs::read_to_string(dir.join("identified_heave_pitch.toml")).unwrap();
    assert!(toml.contains("kind = \"heave_pitch\""), "{toml}");
    assert_eq!(common::sim_to_real_is_consistent(dir, &report).0, r.verdict);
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
