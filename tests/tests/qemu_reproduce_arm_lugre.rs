//! Seed 2's shortened study on the MCU binary under QEMU (opt-in on a bare host:
//! `cargo test -- --ignored`; `cargo xtask test` runs it): the same ranking as in-process, the
//! same task-space errors to the last bit, and every law's step cost on the Cortex-M4.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::reproduce::arm_lugre::{self, Seed2Outcome, TaskLaw};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

fn study(firmware: FirmwareChoice, name: &str) -> Seed2Outcome {
    let out = std::env::temp_dir().join(format!("plantlab-{name}-{}", std::process::id()));
    let opts = StudyOptions::short(firmware, out.clone(), 1);
    let (summary, outcome) =
        reproduce_with(Seed::ArmLugre, opts, |_| {}, arm_lugre::run_study).unwrap();
    assert!(summary.report.is_file());
    std::fs::remove_dir_all(&out).unwrap();
    outcome
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn shortened_study_on_qemu_gives_the_in_process_result_and_the_step_costs() {
    let qemu = study(FirmwareChoice::Qemu { elf: None }, "repro-arm-qemu");
    let inproc = study(FirmwareChoice::InProcess, "repro-arm-inproc");
    assert_eq!(
        qemu.tracking, inproc.tracking,
        "bit-identical drive sequences"
    );
    let rms = |law| qemu.errors(law).unwrap().rms_distance_m;
    for law in [
        TaskLaw::TjModelBased,
        TaskLaw::TjRbf,
        TaskLaw::ComputedTorqueModelBased,
    ] {
        assert!(
            rms(TaskLaw::MtjModelBased) < 0.8 * rms(law),
            "{}",
            law.label()
        );
    }
    let costs = qemu.mcu_cost.expect("step costs measured under QEMU");
    assert_eq!(costs.len(), 4);
    for (law, c) in &costs {
        assert!(c.max >= c.mean && c.mean > 50.0, "{}: {c:?}", law.label());
    }
    let cost = |law| costs.iter().find(|(l, _)| *l == law).unwrap().1.mean;
    assert!(cost(TaskLaw::MtjModelBased) < cost(TaskLaw::TjRbf));
    assert_eq!(qemu.verdict, inproc.verdict);
}
