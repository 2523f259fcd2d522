//! Seed 5's shortened study with the firmware under QEMU (opt-in on a bare host:
//! `cargo test -- --ignored`; `cargo xtask test` runs it): the same report and the same key
//! results as in process.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::piezo_actuator;
use plantlab_host::reproduce::StudyOptions;

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn shortened_study_under_qemu_gives_the_papers_shape() {
    let out = std::env::temp_dir().join(format!("plantlab-s5-qemu-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::Qemu { elf: None }, out.clone(), 5);
    let (summary, f) = piezo_actuator::run(opts, |_| {}).unwrap();
    let row = |name: &str| {
        f.tracking
            .iter()
            .find(|r| r.controller == name)
            .unwrap()
            .mae_m
    };
    let (best, pid) = (row("GA-BP feedforward + fuzzy PID"), row("PID"));
    for j in 0..3 {
        assert!(best[j] < 0.8 * pid[j], "{} Hz: {best:?} vs {pid:?}", j + 1);
    }
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(report.contains("firmware: qemu") && report.contains("Table 6"));
    assert!(out.join("sim_to_real/diagnosis.json").is_file());
    std::fs::remove_dir_all(&out).unwrap();
}
