//! The `plantlab` command line: exit codes and messages.

mod support;
use support::plantlab;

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
    let (code, stdout, err) = plantlab(&["bench", "--no-qemu", "--inproc-steps", "2000"]);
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
