//! Seed 3's shortened study in-process: the seed's qualitative results (the inner loop
//! identified in the loop from a chirp predicts the HIL; the inner–outer cascade tracks better
//! than the inner PD alone, on both plants and on the "real" rig) and the report's files.

use plantlab_hil::session::FirmwareChoice;
use plantlab_host::identify::transfer_function::TransferFunction;
use plantlab_host::reproduce::inner_outer::{self, NUMBERS_FILE};
use plantlab_host::reproduce::{reproduce_with, Seed, StudyOptions};

mod common;

#[test]
fn shortened_study_gives_the_seed_result_and_writes_the_report() {
    let out = std::env::temp_dir().join(format!("plantlab-repro-io-{}", std::process::id()));
    let opts = StudyOptions::short(FirmwareChoice::InProcess, out.clone(), 1);
    let (summary, numbers) =
        reproduce_with(Seed::InnerOuter, opts, |_| {}, inner_outer::run_study).unwrap();
    let [pendulum, rotor] = &numbers.rigs[..] else {
        panic!("two plants expected, got {}", numbers.rigs.len());
    };
    assert_eq!(
        (pendulum.plant.as_str(), rotor.plant.as_str()),
        ("pendulum", "multirotor")
    );

    for rig in [pendulum, rotor] {
        eprintln!(
            "{}: step fit {:.4}, DC gain {:+.2} %, den {:?}, PM {:.1}°, RMS alone {:.4e} / cascade {:.4e} / predicted {:.4e}, steady {:.3e} / {:.3e}",
            rig.plant,
            rig.step_fit_relative_rms,
            100.0 * (rig.identified_dc_gain / rig.true_dc_gain - 1.0),
            rig.identified.den,
            rig.outer_phase_margin_deg,
            rig.inner_alone.rms_rad,
            rig.inner_outer.rms_rad,
            rig.predicted_inner_outer.rms_rad,
            rig.inner_alone.steady_rad,
            rig.inner_outer.steady_rad
        );
    }
    // Identification in the loop: the identified inner loop predicts the HIL step.
    assert!(
        pendulum.step_fit_relative_rms < 0.03,
        "pendulum step fit {}",
        pendulum.step_fit_relative_rms
    );
    assert!(
        (pendulum.identified_dc_gain / pendulum.true_dc_gain - 1.0).abs() < 0.05,
        "pendulum static gain {} vs {}",
        pendulum.identified_dc_gain,
        pendulum.true_dc_gain
    );
    assert!(
        rotor.step_fit_relative_rms < 0.1,
        "rig step fit {}",
        rotor.step_fit_relative_rms
    );
    // The rig's inner loop has the seed's identified denominator s² + 8.8625·s + 33.44.
    let den = &rotor.identified.den;
    assert_eq!(den.len(), 3, "{den:?}");
    assert!((den[1] / den[0] / 8.8625 - 1.0).abs() < 0.2, "{den:?}");
    assert!((den[2] / den[0] / 33.44 - 1.0).abs() < 0.1, "{den:?}");
    // The seed's outer PI is stable on the identified inner loop.
    assert!(pendulum.outer_phase_margin_deg > 15.0);
    assert!(rotor.outer_phase_margin_deg > 50.0);

    // Inner–outer beats the inner PD alone: the outer PI removes the static error.
    for rig in [pendulum, rotor] {
        let (alone, cascade) = (&rig.inner_alone, &rig.inner_outer);
        assert!(
            cascade.steady_rad < 0.3 * alone.steady_rad,
            "{}: steady-state {} vs {}",
            rig.plant,
            cascade.steady_rad,
            alone.steady_rad
        );
        assert!(cascade.rms_rad < alone.rms_rad, "{}: RMS", rig.plant);
        // The identified model predicts the cascade's tracking.
        let predicted = rig.predicted_inner_outer.rms_rad;
        assert!(
            (predicted / cascade.rms_rad - 1.0).abs() < 0.1,
            "{}: predicted RMS {predicted} vs HIL {}",
            rig.plant,
            cascade.rms_rad
        );
    }
    assert!(rotor.inner_outer.rms_rad < 0.9 * rotor.inner_alone.rms_rad);
    assert!(
        numbers.real_inner_outer.steady_rad < 0.3 * numbers.real_inner_alone.steady_rad
            && numbers.real_inner_outer.rms_rad < numbers.real_inner_alone.rms_rad,
        "real rig: {:?} vs {:?}",
        numbers.real_inner_outer,
        numbers.real_inner_alone
    );

    let report = std::fs::read_to_string(&summary.report).unwrap();
    assert!(
        report.contains("inner–outer (HIL)")
            && report.contains("Sim-to-real")
            && report.contains("## Fidelity")
    );
    let (verdict, reduction) = common::sim_to_real_is_consistent(&out, &report);
    assert_eq!(verdict, numbers.verdict);
    assert!((reduction - numbers.verdict_reduction).abs() < 1e-12);
    // The report says plainly whether the diagnosis found the rig's drive delay.
    assert_eq!(
        report.contains("Not reproduced: the diagnosis"),
        numbers.verdict != "delay"
    );
    for file in [
        "report.md",
        "pendulum_chirp.csv",
        "pendulum_inner_step.csv",
        "pendulum_track_inner.csv",
        "pendulum_track_inner_outer.csv",
        "pendulum_tracking.svg",
        "multirotor_chirp.csv",
        "multirotor_inner_bode.svg",
        "multirotor_track_inner_outer.csv",
        "real_multirotor_track_inner.csv",
        "real_multirotor_multisine.csv",
        "sim_to_real/report.md",
        "sim_to_real/diagnosis.json",
        NUMBERS_FILE,
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let toml_text = std::fs::read_to_string(out.join("multirotor_inner_loop.toml")).unwrap();
    let written: TransferFunction = toml::from_str(&toml_text).unwrap();
    assert_eq!(written, rotor.identified);
    std::fs::remove_dir_all(&out).unwrap();
}
