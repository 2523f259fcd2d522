//! The EMPS benchmark on its real files: closed-loop simulation and IDIM-LS identification.

use plantlab_host::identify::emps::{self, Friction, Record, REFERENCE};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/emps")
        .join(name)
}

#[test]
fn reference_model_in_the_simulated_closed_loop_meets_the_published_errors() {
    let train = Record::read(&data("DATA_EMPS.csv")).unwrap();
    let test = Record::read(&data("DATA_EMPS_PULSES.csv")).unwrap();
    // Published: training 0.0138 % / 5.85 %, test 0.0080 % / 8.94 %; measured here 0.0012 % /
    // 5.24 % and 0.0017 % / 5.91 %.
    let e = REFERENCE.relative_errors(&train, Friction::CoulombViscous);
    assert!(e.position_pct < 0.0138 && e.force_pct < 5.85, "{e:?}");
    let e = REFERENCE.relative_errors(&test, Friction::CoulombViscous);
    assert!(e.position_pct < 0.0080 && e.force_pct < 8.94, "{e:?}");
    // Open loop would drift: the pulses alone, without them the loop sees a different record.
    let no_pulses = Record {
        pulses: vec![0.0; test.pulses.len()],
        ..test.clone()
    };
    let e = REFERENCE.relative_errors(&no_pulses, Friction::CoulombViscous);
    assert!(e.force_pct > 20.0, "pulses matter: {e:?}");
}

#[test]
fn idim_ls_is_within_two_percent_of_the_reference_and_as_good_on_test() {
    let train = Record::read(&data("DATA_EMPS.csv")).unwrap();
    let test = Record::read(&data("DATA_EMPS_PULSES.csv")).unwrap();
    let rep = emps::identify(&train, &[test]).unwrap();
    let d = rep.deviation_pct;
    for (name, dev) in [("M", d.m), ("Fv", d.fv), ("Fc", d.fc), ("offset", d.offset)] {
        assert!(dev.abs() < 1.0, "{name}: {dev} % ({:?})", rep.params);
    }
    let t = &rep.tests[0];
    assert!(t.position_relerr_pct <= 0.0080, "{t:?}");
    assert!(t.force_relerr_pct <= 8.94, "{t:?}");
}

#[test]
fn a_record_without_motion_is_refused() {
    let dir = std::env::temp_dir().join(format!("plantlab-emps-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("still.csv");
    let record = |qg0: f64| {
        let mut text = String::from("t,qm,qg,vir,force_N(gtau*vir)\n");
        for i in 0..600 {
            let qg = if i == 0 { qg0 } else { 0.0 };
            text += &format!("{},0,{qg},0,0\n", i as f64 * 1e-3);
        }
        text
    };
    std::fs::write(&path, record(1e-6)).unwrap();
    let rec = Record::read(&path).unwrap();
    let e = emps::idim_ls(&rec, emps::IDIM_HALF_WINDOW).unwrap_err();
    assert!(
        e.to_string()
            .contains("still.csv: the record does not excite"),
        "{e}"
    );
    std::fs::write(&path, record(0.0)).unwrap();
    let e = Record::read(&path).unwrap_err().to_string();
    assert!(e.contains("column `qg` is constant"), "{e}");
    let backwards = record(1e-6).replace("\n0.005,", "\n0.003,");
    std::fs::write(&path, backwards).unwrap();
    let e = Record::read(&path).unwrap_err().to_string();
    assert!(
        e.contains("still.csv:7: column `t` does not increase"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn cuttlefish_output_error_fit_and_what_lugre_adds() {
    let train = Record::read(&data("DATA_EMPS.csv")).unwrap();
    let test = Record::read(&data("DATA_EMPS_PULSES.csv")).unwrap();
    let start = emps::idim_ls(&train, emps::IDIM_HALF_WINDOW).unwrap();
    // A short search (the CLI's default is 2000 evaluations per fit).
    let f = emps::output_error_fits(&train, &[test], &start, 400, 1).unwrap();
    let cv = f.coulomb_viscous;
    for (name, got, want) in [
        ("M", cv.m, REFERENCE.m),
        ("Fv", cv.fv, REFERENCE.fv),
        ("Fc", cv.fc, REFERENCE.fc),
    ] {
        assert!(
            ((got - want) / want).abs() < 0.05,
            "{name}: {got} vs {want}"
        );
    }
    let (cv_test, lugre_test) = (f.coulomb_viscous_tests[0], f.lugre_tests[0]);
    assert!(
        cv_test.force_pct < 8.94 && cv_test.position_pct < 0.0080,
        "{cv_test:?}"
    );
    // LuGre's bristle compliance smooths the force at velocity reversals: lower force error.
    assert!(
        lugre_test.force_pct < cv_test.force_pct,
        "{lugre_test:?} vs {cv_test:?}"
    );
}
