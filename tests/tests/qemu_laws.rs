//! Every control law on the MCU binary under QEMU against the same library in-process: the same
//! scripted Sensor sequence must give the same Actuate sequence, bit for bit (opt-in on a bare
//! host: `cargo test -- --ignored`; `cargo xtask test` runs it).

use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_host::law_cost::{law_scripts, run_script};
use plantlab_shared::Actuate;
use std::time::Duration;

/// A law's name and the outputs and flags of its every step (the cost differs by design).
type LawOutputs = (&'static str, Vec<(Vec<i32>, u8)>);

fn outputs(choice: &FirmwareChoice, steps: usize) -> Vec<LawOutputs> {
    let mut session = Session::open(choice).unwrap();
    law_scripts(steps)
        .iter()
        .map(|script| {
            let answers: Vec<Actuate> =
                run_script(session.link_mut(), choice, script, Duration::from_secs(2)).unwrap();
            let key = answers.iter().map(|a| (a.u.to_vec(), a.flags.0)).collect();
            (script.name, key)
        })
        .collect()
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn every_law_gives_the_same_actuate_sequence_on_qemu_and_in_process() {
    let inproc = outputs(&FirmwareChoice::InProcess, 500);
    let qemu = outputs(&FirmwareChoice::Qemu { elf: None }, 500);
    for ((name, a), (_, b)) in inproc.iter().zip(&qemu) {
        let first = a.iter().zip(b).position(|(x, y)| x != y);
        assert_eq!(first, None, "{name}: first difference at step {first:?}");
        assert_eq!(a.len(), 500, "{name}");
    }
}
