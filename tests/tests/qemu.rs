//! End to end on the MCU binary under QEMU (opt-in on a bare host: `cargo test -- --ignored`;
//! `cargo xtask test` runs them).

use plantlab_hil::plant::piezo_stage::PiezoStage;
use plantlab_hil::runner::{fault_recovery_frames, RunOptions, Sample};
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_hil::transport::FaultRates;
use plantlab_host::demo::{self, Trajectory};
use plantlab_shared::params::PiezoStageParams;
use plantlab_shared::{ActuateFlags, Configure, ControllerConfig, Frame, LinkConfig, Sensor};
use std::time::{Duration, Instant};

fn run(choice: &FirmwareChoice, feedforward: bool, steps: usize) -> Vec<Sample> {
    let mut session = Session::open(choice).unwrap();
    let mut plant = PiezoStage::new(demo::demo_plant(false)).unwrap();
    let controller = ControllerConfig::PiezoStage(PiezoStageParams::seed1(feedforward));
    let opts = RunOptions {
        dt_s: demo::DT_S,
        steps,
        seed: 5,
        response_timeout: choice.response_timeout(),
    };
    let reference = |t: f64, r: &mut [f64]| Trajectory::Sine.reference(t, r);
    let mut samples = Vec::new();
    let stats = session
        .run(&controller, &mut plant, &reference, &opts, |s| {
            samples.push(*s)
        })
        .unwrap();
    assert_eq!(stats.timeouts, 0, "{}", stats.summary());
    samples
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn qemu_gives_the_same_actuate_sequence_as_in_process() {
    for feedforward in [true, false] {
        let inproc = run(&FirmwareChoice::InProcess, feedforward, 600);
        let qemu = run(&FirmwareChoice::Qemu { elf: None }, feedforward, 600);
        let key = |s: &Sample| (s.u_counts, s.flags);
        let a: Vec<_> = inproc.iter().map(key).collect();
        let b: Vec<_> = qemu.iter().map(key).collect();
        assert_eq!(
            a, b,
            "feedforward {feedforward}: fixed-point path must be bit-identical"
        );
        assert!(
            qemu.iter().all(|s| s.cost > 0),
            "every Actuate carries its cost"
        );
    }
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn qemu_firmware_enters_failsafe_on_silence_and_leaves_it_when_the_link_returns() {
    let mut session = Session::open(&FirmwareChoice::Qemu { elf: None }).unwrap();
    let link = session.link_mut();
    let cfg = Configure {
        link: LinkConfig {
            timeout_ms: 50,
            max_consecutive_bad_frames: 8,
        },
        controller: ControllerConfig::PiezoStage(PiezoStageParams::seed1(true)),
    };
    link.configure(&cfg, Duration::from_secs(5)).unwrap();
    // Silence: the firmware announces failsafe with a Status frame.
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut failsafe = None;
    while let Some(frame) = link.recv(deadline).unwrap() {
        if let Frame::Status(s) = frame {
            failsafe = Some(s);
            break;
        }
    }
    let status = failsafe.expect("a Status frame announcing failsafe");
    assert!(status.failsafe);
    assert_eq!(status.counters.timeouts, 1);
    // The link returns: the next Sensor is answered normally.
    let ch = |v: i32| plantlab_shared::Channels::from_slice(&[v, v]).unwrap();
    link.send(&Frame::Sensor(Sensor {
        seq: 1,
        t_us: 100,
        y: ch(0),
        r: ch(1000),
    }))
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        match link.recv(deadline).unwrap() {
            Some(Frame::Actuate(a)) => {
                assert_eq!(a.seq, 1);
                assert!(!a.flags.contains(ActuateFlags::FAILSAFE), "{:?}", a.flags);
                break;
            }
            Some(_) => continue,
            None => panic!("no Actuate after the link returned"),
        }
    }
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn qemu_counts_every_injected_bad_frame_and_recovers_within_one_frame() {
    let rates = FaultRates {
        drop: 0.02,
        corrupt: 0.02,
        ..FaultRates::default()
    };
    let choice = FirmwareChoice::Qemu { elf: None };
    let (mut session, log) = Session::open_with_faults(&choice, rates, rates, 21).unwrap();
    let mut plant = PiezoStage::new(demo::demo_plant(false)).unwrap();
    let controller = ControllerConfig::PiezoStage(PiezoStageParams::seed1(true));
    let opts = RunOptions {
        dt_s: demo::DT_S,
        steps: 200,
        seed: 5,
        // Long enough that a loaded host does not make clean periods late.
        response_timeout: choice.response_timeout(),
    };
    let reference = |t: f64, r: &mut [f64]| Trajectory::Sine.reference(t, r);
    let mut answered = Vec::new();
    let stats = session
        .run(&controller, &mut plant, &reference, &opts, |s| {
            answered.push(s.answered)
        })
        .unwrap();
    assert_eq!(stats.steps, 200, "no hang");
    // The status request itself may be hit: ask until one comes back.
    let link = session.link_mut();
    let fw = (0..20)
        .find_map(|_| link.request_status(Duration::from_millis(300)).unwrap())
        .expect("firmware status")
        .counters;
    let host_bad = u64::from(link.counters.bad_frames());
    let log = log.lock().unwrap().clone();
    assert!(
        log.to_firmware.corrupted + log.from_firmware.corrupted > 4,
        "{log:?}"
    );
    assert_eq!(
        u64::from(fw.bad_frames()),
        log.to_firmware.corrupted,
        "{log:?}"
    );
    assert_eq!(host_bad, log.from_firmware.corrupted, "{log:?}");
    assert_eq!(
        fault_recovery_frames(&answered, &log.seqs),
        1,
        "{}",
        stats.summary()
    );
}
