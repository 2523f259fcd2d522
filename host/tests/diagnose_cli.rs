//! `plantlab diagnose` on the command line: JSON, report, and bad input.

use std::path::{Path, PathBuf};

mod common;
use common::plantlab;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("plantlab-diag-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A first-order lag y_k = 0.9 y_{k-1} + 0.1 u_{k-1} driven by a square wave, with a small
/// seeded white measurement noise.
fn csv() -> String {
    let mut s = String::from("# plant: synthetic first-order lag\nt,u,y\n");
    let mut y = 0.0;
    let mut u_prev = 0.0;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for k in 0..600 {
        let u = if (k / 37) % 2 == 0 { 1.0 } else { -1.0 };
        y = 0.9 * y + 0.1 * u_prev;
        u_prev = u;
        let noise = 1e-3 * (rng.gen::<f64>() - 0.5);
        s += &format!("{},{u},{}\n", k as f64 * 0.01, y + noise);
    }
    s
}

fn channel_1_with_linear_nominal(real: &Path) -> (i32, String, String) {
    let real = real.to_str().unwrap();
    plantlab(&[
        "diagnose",
        "--real",
        real,
        "--nominal",
        "linear",
        "--channel",
        "1",
    ])
}

#[test]
fn writes_json_and_report() {
    let dir = scratch("ok");
    let real = dir.join("real.csv");
    std::fs::write(&real, csv()).unwrap();
    let model = dir.join("model.toml");
    std::fs::write(
        &model,
        "kind = \"transfer_function\"\nnum = [10.536]\nden = [1.0, 10.536]\n",
    )
    .unwrap();
    let json = dir.join("d.json");
    let report = dir.join("report");
    let (code, out, err) = plantlab(&[
        "diagnose",
        "--real",
        real.to_str().unwrap(),
        "--nominal",
        model.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("verdict: none"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["schema"], "plantlab.diagnosis/1");
    for key in ["time_segments", "bands", "regions"] {
        assert!(
            v["where"][key].as_array().is_some_and(|a| !a.is_empty()),
            "{key}"
        );
    }
    let first = &v["candidates"][0];
    for key in [
        "effect",
        "params",
        "holdout_rms_after",
        "reduction",
        "delta_bic",
        "confidence",
    ] {
        assert!(!first[key].is_null(), "{key}");
    }
    for f in [
        "report.md",
        "fit.svg",
        "residual_spectrum.svg",
        "residual_vs_region.svg",
        "gap_by_region.svg",
    ] {
        assert!(report.join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_input_says_where_and_writes_nothing() {
    let dir = scratch("bad");
    let json = dir.join("d.json");
    let report = dir.join("report");
    let run = |real: &PathBuf, nominal: &str| {
        plantlab(&[
            "diagnose",
            "--real",
            real.to_str().unwrap(),
            "--nominal",
            nominal,
            "--json",
            json.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ])
    };
    let real = dir.join("real.csv");
    let mut text = csv();
    text = text.replacen("0.05,1,", "0.05,1x,", 1);
    std::fs::write(&real, &text).unwrap();
    let (code, _, err) = run(&real, "linear");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("real.csv:8:6: `1x` is not a finite number"),
        "{err}"
    );

    std::fs::write(&real, csv().replacen("0.05,", "0.01,", 1)).unwrap();
    let (code, _, err) = run(&real, "linear");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("real.csv:8: column `t` does not increase"),
        "{err}"
    );

    std::fs::write(&real, csv().lines().take(50).collect::<Vec<_>>().join("\n")).unwrap();
    let (code, _, err) = run(&real, "linear");
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("samples, at least"), "{err}");

    std::fs::write(&real, csv()).unwrap();
    let (code, _, err) = channel_1_with_linear_nominal(&real);
    assert_eq!(code, 2, "{err}");
    // A single-input record drives every channel: the output is what is missing.
    assert!(err.contains("no column `y1` (columns: t,u,y)"), "{err}");

    let model = dir.join("model.toml");
    std::fs::write(
        &model,
        "kind = \"transfer_function\"\nnum = [1.0\nden = [1.0, 2.0]\n",
    )
    .unwrap();
    let (code, _, err) = run(&real, model.to_str().unwrap());
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("model.toml:3:1: invalid array"), "{err}");

    assert!(!json.exists() && !report.exists(), "nothing half-written");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn diagnoses_one_channel_of_a_two_channel_record() {
    let dir = scratch("mimo");
    let real = dir.join("xy.csv");
    let text: String = csv()
        .lines()
        .map(|l| match l.split(',').collect::<Vec<_>>()[..] {
            ["t", "u", "y"] => "t,u0,y0,u1,y1\n".to_owned(),
            [t, u, y] => format!("{t},{u},{y},{u},{}\n", 2.0 * y.parse::<f64>().unwrap()),
            _ => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&real, text).unwrap();
    let (code, out, err) = channel_1_with_linear_nominal(&real);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("verdict: none"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A reader that goes before the output is written (`plantlab … | head -0`): the program ends
/// quietly with success instead of panicking in its print.
#[test]
fn a_closed_stdout_ends_quietly() {
    let dir = scratch("pipe");
    let real = dir.join("real.csv");
    std::fs::write(&real, csv()).unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_plantlab"))
        .args([
            "diagnose",
            "--real",
            real.to_str().unwrap(),
            "--nominal",
            "linear",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.code(), Some(0), "{err}");
}
