//! The `plantlab` command line: exit codes, messages, and the `identify` JSON contracts.

use std::path::{Path, PathBuf};
use std::process::Command;

fn plantlab(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_plantlab"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn missing_serial_port_is_bad_input_and_writes_nothing() {
    let out = std::env::temp_dir().join(format!("plantlab-cli-{}", std::process::id()));
    let (code, _, err) = plantlab(&[
        "demo",
        "--port",
        "/dev/ttyPLANTLAB-NOPE",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("/dev/ttyPLANTLAB-NOPE"), "{err}");
    let csvs = std::fs::read_dir(&out)
        .map(|d| d.filter_map(Result::ok).count())
        .unwrap_or(0);
    assert_eq!(csvs, 0, "no half-written output");
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn unknown_command_is_bad_input() {
    let (code, _, err) = plantlab(&["identifyy"]);
    assert_eq!(code, 2, "{err}");
}

#[test]
fn bench_prints_one_figure_per_line() {
    let (code, stdout, err) = plantlab(&[
        "bench",
        "--no-qemu",
        "--inproc-steps",
        "2000",
        "--identify-iterations",
        "0",
    ]);
    assert_eq!(code, 0, "{err}");
    for name in [
        "frame_sensor_bytes",
        "frame_actuate_bytes",
        "hil_inproc_steps_per_s",
    ] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_default();
        let value: f64 = line
            .split_whitespace()
            .nth(1)
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0);
        assert!(value > 0.0, "{name}: {stdout}");
    }
}

fn data(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel)
        .display()
        .to_string()
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("plantlab-idcli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn bouc_wen_writes_params_tests_and_plots() {
    let dir = temp_dir("bw");
    let json = dir.join("bw.json");
    let (code, stdout, err) = plantlab(&[
        "identify",
        "bouc-wen",
        "--train",
        &data("bouc_wen/bw_train_hoekstra_multisine.csv"),
        "--test",
        &data("bouc_wen/bw_test_multisine.csv"),
        "--json",
        json.to_str().unwrap(),
        "--report",
        dir.to_str().unwrap(),
        "--train-samples",
        "256",
        "--particles",
        "4",
        "--iterations",
        "2",
        "--refine-iterations",
        "20",
    ]);
    assert_eq!(code, 0, "{err}");
    // A two-iteration search cannot meet its stopping rule, and says so.
    assert!(
        err.contains("PSO did not converge within 12 evaluations"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    for key in ["mL", "cL", "kL", "alpha", "beta", "gamma", "delta"] {
        assert!(v["params"][key].as_f64().is_some(), "{key}: {v}");
    }
    let test = &v["tests"][0];
    assert!(test["file"]
        .as_str()
        .unwrap()
        .ends_with("bw_test_multisine.csv"));
    assert!(test["rmse"].as_f64().unwrap() > 0.0);
    assert!(dir.join("bouc_wen_bw_test_multisine.svg").exists());
    assert!(stdout.contains("simulation RMSE"), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_data_file_is_exit_2_naming_file_and_line() {
    let dir = temp_dir("bad");
    let bad = dir.join("bad.csv");
    let mut text = String::from("u,y\n");
    for i in 0..100 {
        text += &format!("{i},{}\n", if i == 7 { "inf" } else { "0" });
    }
    std::fs::write(&bad, text).unwrap();
    let json = dir.join("out.json");
    let (code, _, err) = plantlab(&[
        "identify",
        "bouc-wen",
        "--train",
        bad.to_str().unwrap(),
        "--test",
        &data("bouc_wen/bw_test_multisine.csv"),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("bad.csv:9:3: `inf` is not a finite number"),
        "{err}"
    );
    assert!(!json.exists(), "nothing written on bad input");
    let (code, _, err) = plantlab(&[
        "identify",
        "bouc-wen",
        "--train",
        &data("bouc_wen/bw_test_multisine.csv"),
        "--test",
        &data("bouc_wen/bw_test_multisine.csv"),
        "--json",
        json.to_str().unwrap(),
        "--particles",
        "1",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("setting `particles` = 1"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn emps_writes_params_and_relative_errors() {
    let dir = temp_dir("emps");
    let json = dir.join("emps.json");
    let (code, stdout, err) = plantlab(&[
        "identify",
        "emps",
        "--train",
        &data("emps/DATA_EMPS.csv"),
        "--test",
        &data("emps/DATA_EMPS_PULSES.csv"),
        "--json",
        json.to_str().unwrap(),
        "--oe-evaluations",
        "0",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let m = v["params"]["M"].as_f64().unwrap();
    assert!((m - 95.11).abs() < 0.02 * 95.11, "{v}");
    for key in ["Fv", "Fc", "offset"] {
        assert!(v["params"][key].as_f64().is_some(), "{key}");
    }
    let t = &v["tests"][0];
    assert!(t["file"]
        .as_str()
        .unwrap()
        .ends_with("DATA_EMPS_PULSES.csv"));
    assert!(t["position_relerr_pct"].as_f64().unwrap() < 0.0080);
    assert!(t["force_relerr_pct"].as_f64().unwrap() < 8.94);
    assert!(stdout.contains("dev %"), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}
