//! A seed plant's TOML as the nominal: the effect withheld from it is named, blind, and the
//! command line takes such a file.

use plantlab_hil::effects::EffectSet;
use plantlab_hil::plant::PlantSpec;
use plantlab_host::diagnose::seed::simulated_record;
use plantlab_host::diagnose::{self, data::Record, nominal, NominalSpec};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

mod common;
use common::plantlab;

const ACTUATOR_TOML: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../hil-sim/plants/piezo_actuator.toml"
);

/// Random drive levels over 10–140 V held 0.15–0.6 s, at 1 kHz.
fn random_steps(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = Vec::with_capacity(n);
    while u.len() < n {
        let level = rng.gen_range(10.0..140.0);
        let hold = rng.gen_range(150..600);
        u.extend(std::iter::repeat_n(level, hold));
    }
    u.truncate(n);
    u
}

/// The actuator of its TOML with `effects` on, read by its sensor (noise seeded), on `u`.
fn machine_record(effects: &[&str], u: &[f64], seed: u64) -> Record {
    let text = std::fs::read_to_string(ACTUATOR_TOML).unwrap();
    let mut spec = PlantSpec::from_toml(&text, ACTUATOR_TOML).unwrap();
    for e in effects {
        spec.effects_mut().merge(EffectSet::parse_arg(e).unwrap());
    }
    simulated_record(&spec, 0, u, 1e-3, seed).unwrap()
}

fn seed_nominal() -> NominalSpec {
    nominal::read_nominal(Path::new(ACTUATOR_TOML), 1e-3, None).unwrap()
}

fn verdict_of(effects: &[&str], seed: u64) -> diagnose::Diagnosis {
    let rec = machine_record(effects, &random_steps(20_000, seed), seed);
    let (d, _) = diagnose::diagnose(rec, None, &seed_nominal()).unwrap();
    d
}

#[test]
fn the_withheld_effect_is_named_on_the_seed_plant() {
    for (effect, truth) in [
        ("delay:delay_s=0.006", "delay"),
        ("saturation:min=25,max=110", "saturation"),
        ("actuator_lag:tau_s=0.02", "actuator_lag"),
        ("drift:rate_per_s=2e-5", "drift"),
    ] {
        let d = verdict_of(&[effect], 7);
        eprintln!(
            "{effect}: verdict {} ({:.1} %), top {:?}",
            d.verdict.effect,
            d.verdict.reduction * 100.0,
            d.candidates
                .iter()
                .take(3)
                .map(|c| (&c.effect, c.reduction, &c.params))
                .collect::<Vec<_>>()
        );
        assert_eq!(d.verdict.effect, truth, "{effect}: {}", d.verdict.reason);
        assert!(
            d.verdict.reduction > 0.8,
            "{effect}: {}",
            d.verdict.reduction
        );
        // Every parameter is recovered; the continuous ones within four of their standard
        // deviations (a delay is whole periods: exact).
        let params = &d.candidates[0].params;
        let given = effect.split_once(':').map_or("", |(_, p)| p);
        for (key, truth) in given.split(',').filter_map(|kv| kv.split_once('=')) {
            let truth: f64 = truth.parse().unwrap();
            let found = params[key];
            let spread = params.get(&format!("{key}_std")).copied().unwrap_or(0.0);
            assert!(
                (found - truth).abs() <= 4.0 * spread + 1e-9 * truth.abs(),
                "{effect}: {key} = {found} ± {spread}"
            );
        }
    }
}

#[test]
fn the_plant_as_given_is_at_the_noise_floor() {
    let d = verdict_of(&[], 8);
    assert_eq!(d.verdict.effect, "none", "{}", d.verdict.reason);
}

#[test]
fn a_heavier_mass_is_a_parameter_mismatch() {
    let d = verdict_of(&["parameter_mismatch:mass_scale=1.6"], 9);
    assert_eq!(
        d.verdict.effect, "parameter_mismatch",
        "{}",
        d.verdict.reason
    );
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("plantlab-seed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_csv(path: &Path, rec: &Record) {
    let mut s = String::from("t,u,y\n");
    for k in 0..rec.len() {
        s += &format!("{:e},{:e},{:e}\n", k as f64 * rec.dt_s, rec.u[k], rec.y[k]);
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn the_command_line_takes_a_seed_plant_toml() {
    let dir = scratch("cli");
    let real = dir.join("real.csv");
    write_csv(
        &real,
        &machine_record(&["delay:delay_s=0.005"], &random_steps(3000, 3), 3),
    );
    let json = dir.join("d.json");
    let (code, out, err) = plantlab(&[
        "diagnose",
        "--real",
        real.to_str().unwrap(),
        "--nominal",
        ACTUATOR_TOML,
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("verdict: delay"), "{out}");
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(d["verdict"]["effect"], "delay");
    assert!(d["nominal"].as_str().unwrap().contains("piezo_actuator"));
    let delay = d["candidates"][0]["params"]["delay_s"].as_f64().unwrap();
    assert!((delay - 0.005).abs() < 1e-9, "{delay}");
}

/// Exit code and standard error of `plantlab diagnose` on `real` against the nominal `model`.
fn refusal(real: &Path, model: &Path) -> (i32, String) {
    let (real, model) = (real.to_str().unwrap(), model.to_str().unwrap());
    let (code, _, err) = plantlab(&["diagnose", "--real", real, "--nominal", model]);
    (code, err)
}

#[test]
fn a_bad_seed_plant_toml_is_refused_with_where() {
    let dir = scratch("bad");
    let real = dir.join("real.csv");
    write_csv(&real, &machine_record(&[], &random_steps(1000, 4), 4));
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "kind = \"piezo_actuator\"\na0_per_s2 = \"fast\"\n").unwrap();
    let (code, err) = refusal(&real, &bad);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.toml:2:"), "{err}");
    let negative = dir.join("negative.toml");
    let actuator = std::fs::read_to_string(ACTUATOR_TOML).unwrap();
    std::fs::write(
        &negative,
        actuator.replace("stroke_m = 558.3e-6", "stroke_m = -1.0"),
    )
    .unwrap();
    let (code, err) = refusal(&real, &negative);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("stroke_m"), "{err}");
    let three = nominal::read_nominal(Path::new(ACTUATOR_TOML), 1e-3, Some(3));
    let message = three.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("--channel 3"), "{message}");
}
