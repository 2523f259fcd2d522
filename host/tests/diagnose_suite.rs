//! The reduced blind validation suite: the amplified actuator with each withheld effect at its
//! middle level, one excitation, against a nominal identified on the clean machine.

use plantlab_host::diagnose::suite::{
    case_lines, cases, confusion_table, run_suite, summary_lines, SuiteSize,
};

#[test]
fn reduced_suite_names_the_clear_cut_effects_and_accounts_for_every_case() {
    let s = run_suite(SuiteSize::Reduced, &|_, _| {}).expect("suite runs");
    let n = cases(SuiteSize::Reduced).len();
    assert_eq!(s.results.len(), n);
    assert_eq!(s.cases, n, "the reduced suite has no pair cases");
    let in_matrix: usize = s.confusion.values().flat_map(|r| r.values()).sum();
    assert_eq!(in_matrix, n, "every case is in the confusion matrix");
    // Effects whose signature is unmistakable must be named, and the gap they leave small.
    for truth in [
        "delay",
        "saturation",
        "drift",
        "parameter_mismatch",
        "creep",
        "resonance",
    ] {
        let r = s
            .results
            .iter()
            .find(|r| r.case.truth == truth)
            .expect("case present");
        assert_eq!(r.verdict, truth, "{}", case_lines(&s));
        assert!(r.reduction > 0.8, "{truth}: reduction {}", r.reduction);
    }
    // The clean machine is at the noise floor, and a coarse sensor is named from its lattice.
    for (truth, verdict) in [("none", "none"), ("quantization", "quantization")] {
        let r = s
            .results
            .iter()
            .find(|r| r.case.truth == truth)
            .expect("case present");
        assert_eq!(r.verdict, verdict, "{}", case_lines(&s));
    }
    assert_eq!(s.false_attribution_clean, 0.0);
    assert!(s.top1 >= 8.0 / n as f64 - 1e-12, "top-1 {}", s.top1);
    assert!((0.0..=1.0).contains(&s.calibration_error));
    let cases_in_bins: usize = s.calibration.iter().map(|b| b.cases).sum();
    assert_eq!(cases_in_bins, n);
    assert!(confusion_table(&s).contains("delay"));
    assert!(summary_lines(&s).contains("top-1 accuracy"));
}
