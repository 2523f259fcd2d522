//! Seed 3's shortened study on the MCU binary under QEMU (opt-in on a bare host:
//! `cargo test -- --ignored`; `cargo xtask test` runs it): the same identified inner loops and
//! tracking errors as in-process, to the last bit, and inner–outer beats the inner PD alone.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::inner_outer::{self, InnerOuterNumbers};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

fn study(firmware: FirmwareChoice, name: &str) -> InnerOuterNumbers {
    let out = std::env::temp_dir().join(format!("plantlab-{name}-{}", std::process::id()));
    let opts = StudyOptions::short(firmware, out.clone(), 1);
    let (summary, numbers) =
        reproduce_with(Seed::InnerOuter, opts, |_| {}, inner_outer::run_study).unwrap();
    assert!(summary.report.is_file());
    std::fs::remove_dir_all(&out).unwrap();
    numbers
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn shortened_study_on_qemu_gives_the_in_process_result() {
    let qemu = study(FirmwareChoice::Qemu { elf: None }, "repro-io-qemu");
    let inproc = study(FirmwareChoice::InProcess, "repro-io-inproc");
    assert_eq!(qemu.rigs, inproc.rigs, "bit-identical drive sequences");
    for rig in &qemu.rigs {
        assert!(
            rig.inner_outer.steady_rad < 0.3 * rig.inner_alone.steady_rad,
            "{}",
            rig.plant
        );
    }
    assert_eq!(qemu.real_inner_outer, inproc.real_inner_outer);
    assert_eq!(qemu.verdict, inproc.verdict);
}
