//! `plantlab reproduce piezo-stage`, shortened, on the MCU binary under QEMU (opt-in on a bare
//! host: `cargo test -- --ignored`; `cargo xtask test` runs it): the study completes and gives
//! the seed's result, feedforward + PI tracking better than feedforward alone.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::piezo_stage;
use plantlab_host::reproduce::{self, Seed, StudyOptions};

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn shortened_study_on_qemu_shows_feedforward_plus_pi_beating_feedforward_alone() {
    let out = std::env::temp_dir().join(format!(
        "plantlab-qemu-reproduce-piezo-stage-{}",
        std::process::id()
    ));
    let opts = StudyOptions::short(FirmwareChoice::Qemu { elf: None }, out.clone(), 1);
    let summary = reproduce::reproduce(Seed::PiezoStage, opts, |_| {}).unwrap();
    let findings = piezo_stage::read_findings(&out).unwrap();
    let failures = findings.paper_result_failures();
    assert!(failures.is_empty(), "{failures:#?}");
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(
        report.contains("firmware: qemu"),
        "the report names the firmware"
    );
    std::fs::remove_dir_all(&out).unwrap();
}
