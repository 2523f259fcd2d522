//! `plantlab reproduce piezo-stage`, shortened, in process: the seed's result (feedforward + PI
//! tracks better than feedforward alone) with margins, the identification near the simulated
//! stage, the Ziegler–Nichols PI stable with the margin its rules leave, the sim-to-real figures
//! consistent, and every file the report promises.

use nalgebra::Complex;
use plantlab_hil::plant::piezo_stage::PiezoStageParams as StageModel;
use plantlab_hil::plant::PlantSpec;
use plantlab_hil::session::FirmwareChoice;
use plantlab_host::diagnose::nominal::DiscreteTf;
use plantlab_host::reproduce::piezo_stage::{
    self, loop_ultimate_point, Control, IdentifiedAxis, Trajectory, ALPHA_BOUNDS,
    BETA_BOUNDS_PER_V, CONTROL_DT_S,
};
use plantlab_host::reproduce::{self, Seed, StudyOptions};
use plantlab_host::tuning::ultimate_point;
use plantlab_shared::ControllerConfig;

mod common;

/// Identification tolerances against the simulated stage (the short study's PSO + Nelder–Mead
/// on the "real" stage, whose creep and crosstalk the model lacks), relative to the true
/// value. Measured at seed 1, X and Y: gain +4.8 %, +4.9 % (the creep's slow rise reads as
/// gain), α +1.7 %, −2.0 %, resonance −0.3 %, +0.05 %; fit RMS 0.21, 0.28 µm. The bounds leave
/// room for other platforms.
const GAIN_TOLERANCE: f64 = 0.07;
const ALPHA_TOLERANCE: f64 = 0.06;
const RESONANCE_TOLERANCE: f64 = 0.015;
const FIT_RMS_M: f64 = 0.4e-6;
/// Gain margin of the ZN PI loop: 1/0.45 = 2.2 at the ultimate frequency, less what the
/// integral's lag (atan(1.2/2π) = 11° there) moves the phase crossover down. Measured: 1.93,
/// 1.93 on the identified loops, 1.93, 1.91 on the true stage's.
const ZN_GAIN_MARGIN: std::ops::Range<f64> = 1.7..2.23;

#[test]
fn shortened_study_shows_feedforward_plus_pi_beating_feedforward_alone() {
    let out = std::env::temp_dir().join(format!(
        "plantlab-reproduce-piezo-stage-{}",
        std::process::id()
    ));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 1);
    let summary = reproduce::reproduce(Seed::PiezoStage, opts, |_| {}).unwrap();
    let f = piezo_stage::read_findings(&out).unwrap();

    let failures = f.paper_result_failures();
    assert!(failures.is_empty(), "{failures:#?}");
    // Feedforward alone leaves the creep uncorrected on the contour by far more than the PI.
    let ff = f
        .tracking(Trajectory::Contour, Control::Feedforward)
        .unwrap();
    let pi = f
        .tracking(Trajectory::Contour, Control::FeedforwardPi)
        .unwrap();
    assert!(
        pi.contour_rms_m.unwrap() < 0.5 * ff.contour_rms_m.unwrap(),
        "{ff:?} {pi:?}"
    );

    // Without creep feedforward alone drifts no more; the contour error left to it is the
    // model's own (its gain, identified on the creeping stage), which the PI still takes out.
    let no_creep = |control: Control| {
        f.tracking_no_creep
            .iter()
            .find(|r| r.trajectory == Trajectory::Contour && r.control == control)
            .unwrap()
    };
    let (ff_still, pi_still) = (
        no_creep(Control::Feedforward),
        no_creep(Control::FeedforwardPi),
    );
    assert!(
        pi_still.contour_rms_m.unwrap() < ff_still.contour_rms_m.unwrap(),
        "{ff_still:?} {pi_still:?}"
    );
    assert_eq!(f.tracking_no_creep.len(), f.tracking.len());

    // Fairness: the PSO bounds hold the seed's identified set (α = 0.92, β = 0.102 /V).
    assert!((ALPHA_BOUNDS.0..=ALPHA_BOUNDS.1).contains(&0.92));
    assert!((BETA_BOUNDS_PER_V.0..=BETA_BOUNDS_PER_V.1).contains(&0.102));

    // The identification lands near the simulated stage (creep and crosstalk bias it a little).
    let truth = StageModel::seed1();
    for a in &f.axes {
        eprintln!(
            "axis: gain {:+.2} %, α {:.3} ({:+.1} %), β {:.3e}, γ {:.3e}, resonance {:+.2} %, ζ {:.4}, fit RMS {:.3} µm",
            100.0 * (a.gain_m_per_v / truth.gain_m_per_v() - 1.0),
            a.alpha,
            100.0 * (a.alpha / truth.bouc_wen.alpha as f64 - 1.0),
            a.beta_per_v,
            a.gamma_per_v,
            100.0 * (a.resonance_hz / truth.resonance_hz - 1.0),
            a.damping_ratio,
            a.fit_rms_m * 1e6
        );
        assert!(
            (a.gain_m_per_v / truth.gain_m_per_v() - 1.0).abs() < GAIN_TOLERANCE,
            "{a:?}"
        );
        assert!(
            (a.alpha / truth.bouc_wen.alpha as f64 - 1.0).abs() < ALPHA_TOLERANCE,
            "{a:?}"
        );
        assert!(
            (a.resonance_hz / truth.resonance_hz - 1.0).abs() < RESONANCE_TOLERANCE,
            "{a:?}"
        );
        assert!(a.fit_rms_m < FIT_RMS_M, "{a:?}");
    }

    // The Ziegler–Nichols PI: its ultimate point is where the identified loop's phase crosses
    // −180° at unit loop gain, and the PI closed around that loop — and around the true
    // stage's — is stable with the gain margin the ZN rules leave.
    let true_axis = IdentifiedAxis {
        gain_m_per_v: truth.gain_m_per_v(),
        alpha: truth.bouc_wen.alpha as f64,
        beta_per_v: truth.bouc_wen.beta_per_v as f64,
        gamma_per_v: truth.bouc_wen.gamma_per_v as f64,
        resonance_hz: truth.resonance_hz,
        damping_ratio: truth.damping_ratio,
        fit_rms_m: 0.0,
        evaluations: 0,
    };
    let (_, true_slope) = loop_ultimate_point(&true_axis, CONTROL_DT_S).unwrap();
    for (a, t) in f.axes.iter().zip(&f.tuning) {
        let looped = sampled_loop(a, t.critical_slope);
        let wt = std::f64::consts::TAU * CONTROL_DT_S / t.ultimate.period_s;
        let at_ultimate = response(&looped, wt) * t.ultimate.gain;
        assert!(
            (at_ultimate + 1.0).norm() < 1e-6,
            "Ku·G at the ultimate frequency is {at_ultimate}, not −1"
        );
        for (plant, name) in [
            (looped, "identified"),
            (sampled_loop(&true_axis, true_slope), "true"),
        ] {
            let pi_loop = with_pi(&plant, t.kp_v_per_m, t.ki_v_per_m_s);
            let radius = closed_loop(&pi_loop).largest_pole_magnitude().unwrap();
            let margin = ultimate_point(&pi_loop, CONTROL_DT_S).unwrap().gain;
            eprintln!("ZN PI on the {name} loop: closed-loop pole radius {radius:.5}, gain margin {margin:.3}");
            assert!(radius < 1.0, "{name}: unstable, pole radius {radius}");
            assert!(
                ZN_GAIN_MARGIN.contains(&margin),
                "{name}: gain margin {margin}"
            );
        }
    }
    // Sim-to-real: the creep the "real" stage has is among the two best candidates and closes
    // most of the held-out gap (whether it is the verdict, the report says), and the figures the
    // findings give are those of the diagnosis.
    let creep = f
        .sim_to_real_candidates
        .iter()
        .position(|(e, _)| e == "creep");
    assert!(
        creep.is_some_and(|k| k < 2 && f.sim_to_real_candidates[k].1 > 0.5),
        "{:?}",
        f.sim_to_real_candidates
    );
    let report = std::fs::read_to_string(&summary.report).unwrap();
    let (verdict, reduction) = common::sim_to_real_is_consistent(&out, &report);
    assert_eq!(verdict, f.sim_to_real_verdict);
    assert!((reduction - f.sim_to_real_reduction).abs() < 1e-12);
    assert_eq!(
        report.contains("**Not reproduced: the diagnosis names"),
        verdict != "creep"
    );

    for name in [
        "report.md",
        "identification.csv",
        "sim_to_real_run.csv",
        "identification.svg",
        "pso_convergence.svg",
        "contour_xy.svg",
        "sim_to_real/report.md",
        "sim_to_real/diagnosis.json",
    ] {
        assert!(out.join(name).is_file(), "{name} missing");
    }
    for t in Trajectory::ALL {
        for c in ["ff", "ff_pi"] {
            let csv = out.join(format!("{}_{c}.csv", t.name()));
            assert!(csv.is_file(), "{} missing", csv.display());
        }
        assert!(out.join(format!("tracking_{}.svg", t.name())).is_file());
    }
    let plant = std::fs::read_to_string(out.join("identified_stage.toml")).unwrap();
    let PlantSpec::PiezoStage(p) = PlantSpec::from_toml(&plant, "identified_stage.toml").unwrap()
    else {
        panic!("not a piezo stage");
    };
    assert!((p.gain_m_per_v() - f.axes[0].gain_m_per_v).abs() < 1e-12);
    for file in ["controller_ff.toml", "controller_ff_pi.toml"] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        let law: ControllerConfig = toml::from_str(&text).unwrap();
        assert!(matches!(law, ControllerConfig::PiezoStage(_)), "{file}");
    }
    assert!(
        report.contains("Sim-to-real")
            && report.contains("Wall time")
            && report.contains("## Fidelity")
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// The proportional loop as the firmware closes it around `a` with the inverse feedforward at
/// hysteresis slope `c` (see [`loop_ultimate_point`]): `G(z)·(1 − c)/(1 − c·z⁻¹)`.
fn sampled_loop(a: &IdentifiedAxis, c: f64) -> DiscreteTf {
    let g = a.linear_part(CONTROL_DT_S).unwrap();
    let mut den = vec![0.0; g.den.len() + 1];
    for (k, d) in g.den.iter().enumerate() {
        den[k] += d;
        den[k + 1] -= c * d;
    }
    DiscreteTf {
        num: g.num.iter().map(|b| b * (1.0 - c)).collect(),
        den,
    }
}

/// `tf` at `e^{jωT}`.
fn response(tf: &DiscreteTf, wt: f64) -> Complex<f64> {
    let poly = |c: &[f64]| -> Complex<f64> {
        c.iter()
            .enumerate()
            .map(|(k, v)| Complex::from_polar(*v, -(k as f64) * wt))
            .sum()
    };
    poly(&tf.num) / poly(&tf.den)
}

/// Polynomial product, powers of z⁻¹.
fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            p[i + j] += x * y;
        }
    }
    p
}

/// The firmware's PI (`u_k = kp·e_k + ki·dt·Σ_{j<k} e_j`, see `firmware/src/pi.rs`) in series
/// with `plant`: `(kp·(1 − z⁻¹) + ki·dt·z⁻¹)/(1 − z⁻¹) · G(z)`.
fn with_pi(plant: &DiscreteTf, kp: f64, ki: f64) -> DiscreteTf {
    let c_num = [kp, ki * CONTROL_DT_S - kp];
    DiscreteTf {
        num: mul(&c_num, &plant.num),
        den: mul(&[1.0, -1.0], &plant.den),
    }
}

/// The closed loop of the unity-feedback loop `l`: poles are the roots of `den + num`.
fn closed_loop(l: &DiscreteTf) -> DiscreteTf {
    let n = l.den.len().max(l.num.len());
    let mut den: Vec<f64> = (0..n)
        .map(|k| l.den.get(k).unwrap_or(&0.0) + l.num.get(k).unwrap_or(&0.0))
        .collect();
    let lead = den[0];
    den.iter_mut().for_each(|d| *d /= lead);
    DiscreteTf {
        num: vec![1.0],
        den,
    }
}
