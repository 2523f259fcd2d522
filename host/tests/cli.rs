//! The `plantlab` command line: exit codes, messages, and the `identify` JSON contracts.

mod common;
use common::plantlab;
use std::path::{Path, PathBuf};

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
    let plants = plantlab_hil::plant::KNOWN_PLANTS
        .iter()
        .map(|p| format!("plant_{p}_ns_per_step"));
    let names: Vec<String> = [
        "frame_sensor_bytes",
        "frame_actuate_bytes",
        "hil_inproc_steps_per_s",
        "hil_fault_recovery_frames",
        "hil_fault_bad_frames_detected_percent",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain(plants)
    .collect();
    let figure = |name: &str| -> f64 {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("{name}:")))
            .unwrap_or_default();
        line.split_whitespace()
            .nth(1)
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN)
    };
    for name in &names {
        let value = figure(name);
        assert!(value.is_finite() && value > 0.0, "{name}: {stdout}");
    }
    // What the figures claim, checked: the frames fit the protocol's largest frame, every
    // injected bad frame is detected and the link recovers within one frame.
    for name in ["frame_sensor_bytes", "frame_actuate_bytes"] {
        let bytes = figure(name);
        assert!(
            bytes.fract() == 0.0 && bytes <= plantlab_shared::frame::MAX_FRAME_LEN as f64,
            "{name}: {bytes}"
        );
    }
    assert_eq!(
        figure("hil_fault_bad_frames_detected_percent"),
        100.0,
        "{stdout}"
    );
    assert!(figure("hil_fault_recovery_frames") <= 1.0, "{stdout}");
    // A lockstep period costs more than the plant's step alone.
    let plant_ns = figure("plant_piezo_stage_ns_per_step");
    let period_ns = 1e9 / figure("hil_inproc_steps_per_s");
    assert!(
        period_ns > plant_ns,
        "period {period_ns} ns, plant step {plant_ns} ns"
    );
}

fn project(path: &str) -> String {
    format!("{}/../{path}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn hil_runs_a_plant_file_with_effects_and_faults_and_writes_the_csv() {
    let out = std::env::temp_dir().join(format!("plantlab-hil-{}.csv", std::process::id()));
    let (code, stdout, err) = plantlab(&[
        "hil",
        "--plant",
        &project("hil-sim/plants/piezo_stage_creep.toml"),
        "--controller",
        &project("hil-sim/controllers/piezo_stage_ff_pi.toml"),
        "--effect",
        "delay:delay_s=0.0002",
        "--faults",
        "drop=0.01,corrupt=0.01",
        "--duration",
        "0.2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("fault recovery: 1 frame(s)"), "{stdout}");
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(
        csv.contains("# effects: delay(delay_s=0.0002), creep("),
        "{csv:.600}"
    );
    assert!(csv
        .lines()
        .any(|l| l == "t,u0,u1,y0,y1,r0,r1,u_counts0,u_counts1,cost,flags"));
    assert!(csv
        .lines()
        .last()
        .unwrap()
        .starts_with("# stats: steps=2000"));
    let _ = std::fs::remove_file(out);
}

#[test]
fn hil_bad_input_is_named_with_exit_code_2_and_writes_nothing() {
    let out = std::env::temp_dir().join(format!("plantlab-hil-bad-{}.csv", std::process::id()));
    let bad_controller =
        std::env::temp_dir().join(format!("plantlab-ctl-{}.toml", std::process::id()));
    std::fs::write(&bad_controller, "[PiezoStage]\ndt_s = \"fast\"\n").unwrap();
    let controller = project("hil-sim/controllers/piezo_stage_ff_pi.toml");
    // A drive limit the firmware refuses (above its 1023 V): refused with its path before the
    // link opens, so the missing serial port is never reached.
    let over_drive =
        std::env::temp_dir().join(format!("plantlab-ctl-drive-{}.toml", std::process::id()));
    let text = std::fs::read_to_string(&controller).unwrap();
    std::fs::write(
        &over_drive,
        text.replacen("u_max_v = 150.0", "u_max_v = 2000.0", 1),
    )
    .unwrap();
    let cases: [(&[&str], &str); 7] = [
        (
            &["--plant", "piezo_actuator"],
            "plant `piezo_actuator` has 1 output(s)",
        ),
        (&["--plant", "crane"], "unknown plant `crane`"),
        (
            &["--plant", "piezo_stage", "--effect", "coulomb_friction"],
            "`coulomb_friction` does not apply to plant `piezo_stage`",
        ),
        (
            &["--plant", "arm", "--effect", "wobble"],
            "unknown effect `wobble`",
        ),
        (
            &["--plant", "piezo_stage", "--dt", "0.001"],
            "differs from the controller's dt_s",
        ),
        (
            &[
                "--plant",
                "piezo_stage",
                "--controller",
                bad_controller.to_str().unwrap(),
            ],
            ":2:",
        ),
        (
            &[
                "--plant",
                "piezo_stage",
                "--firmware",
                "/dev/plantlab-no-such-port",
                "--controller",
                over_drive.to_str().unwrap(),
            ],
            "controller parameter `axes[0].u_max_v` = 2000 is out of range",
        ),
    ];
    for (args, says) in cases {
        let mut all = vec!["hil", "--duration", "0.01", "--out", out.to_str().unwrap()];
        if !args.contains(&"--controller") {
            all.extend(["--controller", controller.as_str()]);
        }
        all.extend(args);
        let (code, _, err) = plantlab(&all);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "nothing written for {args:?}");
    }
    let _ = std::fs::remove_file(bad_controller);
    let _ = std::fs::remove_file(over_drive);
}

#[test]
fn hil_help_lists_every_plant() {
    let (code, stdout, _) = plantlab(&["hil", "--help"]);
    assert_eq!(code, 0);
    for name in plantlab_hil::plant::KNOWN_PLANTS {
        assert!(stdout.contains(name), "{name} missing from --help");
    }
}

#[test]
#[ignore = "needs qemu-system-arm and the thumbv7em-none-eabihf target (cargo xtask test)"]
fn hil_runs_on_the_mcu_binary_under_qemu_with_faults() {
    let out = std::env::temp_dir().join(format!("plantlab-hil-qemu-{}.csv", std::process::id()));
    let (code, stdout, err) = plantlab(&[
        "hil",
        "--plant",
        "piezo_stage",
        "--controller",
        &project("hil-sim/controllers/piezo_stage_ff_pi.toml"),
        "--firmware",
        "qemu",
        "--effect",
        "creep",
        "--faults",
        "corrupt=0.01",
        "--duration",
        "0.05",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("steps=500"), "{stdout}");
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(csv.contains("# firmware: plantlab-fw-qemu"), "{csv:.400}");
    let _ = std::fs::remove_file(out);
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
