//! The shortened ship-interceptor study on the MCU binary under QEMU (opt-in on a bare host:
//! `cargo test -- --ignored`; `cargo xtask test` runs it).

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::ship_interceptor;
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn qemu_short_ship_study_keeps_the_in_process_results() {
    let opts = StudyOptions::short(
        FirmwareChoice::Qemu { elf: None },
        std::env::temp_dir().join(format!("plantlab-qemu-ship-{}", std::process::id())),
        1,
    );
    let (summary, r) = reproduce_with(
        Seed::ShipInterceptor,
        opts,
        |_| {},
        ship_interceptor::run_study,
    )
    .unwrap();
    let id = &r.identification;
    assert!(id.ga_refined.training_total <= id.least_squares.training_total);
    for rows in [&r.trim_still, &r.trim_waves] {
        assert!(!rows[0].reachable, "3°: {:?}", rows[0]);
        for row in &rows[1..] {
            assert!(
                row.reachable && row.pid.error_pct < 1.5 && row.smc.error_pct < 1.5,
                "{row:?}"
            );
        }
    }
    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(
        report.contains("firmware: qemu"),
        "report names its firmware"
    );
}
