//! Closed-loop sanity of the seed-5 firmware laws on their plant, in-process: the linear piezo
//! actuator (G(s) with its asymmetric Prandtl–Ishlinskii hysteresis) tracking a 0.5 Hz,
//! 200 µm sinusoid. The Prandtl–Ishlinskii inverse feedforward, with a model identified from an
//! open-loop sweep of the same plant, must track far better than the same integral loop alone
//! (measured: 15.8 µm against 44.7 µm RMS; the symmetric 10-operator model leaves the plant's
//! asymmetry).

use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::runner::RunOptions;
use plantlab_hil::session::{FirmwareChoice, Session};
use plantlab_host::identify::play::PrandtlIshlinskii;
use plantlab_shared::params::{LoopIo, PidParams, PrandtlIshlinskiiModel, PrandtlIshlinskiiParams};
use plantlab_shared::ControllerConfig;
use std::time::Duration;

const DT_S: f64 = 1e-3;
/// Integral gain of both loops, V/(m·s): a crossover near 10 rad/s on the 3.7 µm/V actuator,
/// well below its 58 rad/s mode.
const KI_V_PER_M_S: f32 = 2.5e6;

fn io() -> LoopIo {
    LoopIo {
        dt_s: DT_S as f32,
        ..LoopIo::PIEZO_10KHZ
    }
}

/// The reference: 20…220 µm at 0.5 Hz, starting at its low point.
fn reference(t: f64, r: &mut [f64]) {
    r[0] = 120e-6 - 100e-6 * (std::f64::consts::TAU * 0.5 * t).cos();
}

/// A Prandtl–Ishlinskii model of the actuator from an open-loop triangle sweep (0…150 V, 0.1 Hz,
/// two cycles), with 10 operators.
fn identified_model() -> PrandtlIshlinskiiModel {
    let mut plant = PlantSpec::by_name("piezo_actuator")
        .unwrap()
        .build()
        .unwrap();
    let (mut u, mut y) = (Vec::new(), Vec::new());
    let mut out = [0.0];
    for k in 0..20_000 {
        let phase = (k as f64 * DT_S * 0.1).fract();
        let v = 150.0 * (1.0 - (2.0 * phase - 1.0).abs());
        plant.advance(&[v], DT_S);
        plant.outputs_si(&mut out);
        u.push(v);
        y.push(out[0]);
    }
    let model = PrandtlIshlinskii::fit(&u, &y, 10).unwrap();
    PrandtlIshlinskiiModel {
        thresholds_v: model.thresholds.iter().map(|&r| r as f32).collect(),
        weights_m_per_v: model.weights.iter().map(|&w| w as f32).collect(),
    }
}

/// RMS tracking error over the last 6 s of a 10 s run of `controller`, in m.
fn rms_error(controller: &ControllerConfig) -> f64 {
    let mut session = Session::open(&FirmwareChoice::InProcess).unwrap();
    let mut plant = PlantSpec::by_name("piezo_actuator")
        .unwrap()
        .build()
        .unwrap();
    let opts = RunOptions {
        dt_s: DT_S,
        steps: 10_000,
        seed: 1,
        response_timeout: Duration::ZERO,
    };
    let (mut sum, mut n) = (0.0, 0);
    let stats = session
        .run(controller, plant.as_mut(), &reference, &opts, |s| {
            if s.t >= 4.0 {
                sum += (s.r[0] - s.y[0]).powi(2);
                n += 1;
            }
        })
        .unwrap();
    assert_eq!(stats.answered, stats.steps, "every period answered");
    assert_eq!(stats.failsafe_steps, 0);
    (sum / n as f64).sqrt()
}

#[test]
fn prandtl_ishlinskii_inverse_feedforward_tracks_far_better_than_the_loop_alone() {
    let with_inverse = rms_error(&ControllerConfig::PrandtlIshlinskii(
        PrandtlIshlinskiiParams {
            io: io(),
            kp_v_per_m: 0.0,
            ki_v_per_m_s: KI_V_PER_M_S,
            model: identified_model(),
        },
    ));
    let alone = rms_error(&ControllerConfig::Pid(PidParams {
        io: io(),
        kp: 0.0,
        ki_per_s: KI_V_PER_M_S,
        kd_s: 0.0,
        derivative_filter_s: 0.0,
    }));
    eprintln!(
        "RMS error: PI inverse + I {:.2} µm, I alone {:.2} µm",
        with_inverse * 1e6,
        alone * 1e6
    );
    assert!(with_inverse < 0.5 * alone, "{with_inverse:e} vs {alone:e}");
    assert!(
        with_inverse < 20e-6,
        "{with_inverse:e} m of a 100 µm amplitude"
    );
}
