//! The diagnosis on the real benchmark records of `../shared/data` with a linear nominal: it must
//! name the effect the published work says a linear model lacks. Records are subsampled or cut
//! so that each case runs in seconds.

use plantlab_host::diagnose::data::Record;
use plantlab_host::diagnose::{diagnose, Diagnosis, NominalSpec};
use plantlab_host::table::Table;
use std::path::PathBuf;

fn data(rel: &str) -> Table {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel);
    Table::read(&p).unwrap()
}

/// Block means of `x` over `m` samples (an anti-alias decimation).
fn block_mean(x: &[f64], m: usize) -> Vec<f64> {
    x.chunks_exact(m)
        .map(|c| c.iter().sum::<f64>() / m as f64)
        .collect()
}

fn run(name: &str, real: Record, holdout: Option<Record>) -> Diagnosis {
    let start = std::time::Instant::now();
    let (d, _) = diagnose(real, holdout, &NominalSpec::Linear).unwrap();
    println!("{name}: nominal {}", d.nominal);
    println!(
        "{name}: verdict {} (confidence {:.2}) reduction {:.1} %, gap {:.4e} -> {:.4e}, {:.2} s",
        d.verdict.effect,
        d.verdict.confidence,
        d.verdict.reduction * 100.0,
        d.gap.rms,
        d.candidates[0].holdout_rms_after,
        start.elapsed().as_secs_f64()
    );
    for c in d
        .candidates
        .iter()
        .take(if std::env::var("DIAG_ALL").is_ok() {
            20
        } else {
            4
        })
    {
        println!(
            "  {:<26} {:<28} {:>6.1} % {:?}",
            c.effect,
            c.variant,
            c.reduction * 100.0,
            c.params
        );
    }
    for a in &d.set_aside {
        println!("  set aside: {} {}: {}", a.effect, a.variant, a.reason);
    }
    d
}

/// The verdict names `effect`, closes more of the held-out gap than the noise floor's share, and
/// beats re-tuning the linear nominal (the recalibrated bound): a margin, not only a label.
fn assert_named_with_margin(d: &Diagnosis, effect: &str) {
    let v = &d.verdict;
    assert_eq!(v.effect, effect, "{v:?}");
    let after = d
        .candidates
        .iter()
        .find(|c| c.effect == effect)
        .map(|c| c.holdout_rms_after)
        .expect("the verdict is a candidate");
    assert!(v.reduction > 0.10, "{v:?}");
    assert!(
        after < d.bounds.recalibrated_rms,
        "{effect}: held-out RMS {after} against the recalibrated nominal's {}",
        d.bounds.recalibrated_rms
    );
}

#[test]
fn emps_force_to_velocity_is_coulomb_friction() {
    let t = data("emps/DATA_EMPS.csv");
    let q = t.column("qm").unwrap();
    let force = t.column("force_N(gtau*vir)").unwrap();
    let dt = 1e-3;
    // The controller's own velocity estimate: (qf(k) − qf(k−1))/dt, qf = mean of two samples.
    let v: Vec<f64> = (2..q.len())
        .map(|k| (q[k] - q[k - 2]) / (2.0 * dt))
        .collect();
    let m = 5;
    let real = Record::new(
        "EMPS force→velocity",
        dt * m as f64,
        block_mean(&force[2..], m),
        block_mean(&v, m),
    );
    let d = run("emps", real, None);
    assert_named_with_margin(&d, "coulomb_friction");
}

#[test]
fn silverbox_is_cubic_stiffness() {
    let t = data("silverbox/SNLS80mV_clean.csv");
    let (u, y) = (t.column_at(0).unwrap(), t.column_at(1).unwrap());
    let dt = 16384.0 / 1e7;
    let rec = |name: &str, r: std::ops::Range<usize>| {
        Record::new(name, dt, u[r.clone()].to_vec(), y[r].to_vec())
    };
    let d = run(
        "silverbox",
        rec("multisine", 40_650..52_650),
        Some(rec("arrow", 100..12_100)),
    );
    assert_named_with_margin(&d, "cubic_stiffness");
}

#[test]
fn bouc_wen_benchmark_is_hysteresis() {
    let train = data("bouc_wen/bw_train_hoekstra_multisine.csv");
    let test = data("bouc_wen/bw_test_multisine.csv");
    let dt = 1.0 / 750.0;
    let rec = |name: &str, t: &Table, n: usize| {
        Record::new(
            name,
            dt,
            t.column("u").unwrap()[..n].to_vec(),
            t.column("y").unwrap()[..n].to_vec(),
        )
    };
    let d = run(
        "bouc_wen",
        rec("train", &train, 16_384),
        Some(rec("test", &test, 8192)),
    );
    assert_named_with_margin(&d, "hysteresis");
}

#[test]
fn capacitive_piezo_records_are_hysteresis() {
    // Column 1 of both files is the actuator voltage (0–3.6 V); column 9 of the test file is a
    // ±20 signal in other units, so the voltage is taken from column 1 in both.
    let model = data("piezo_hysteresis/Model_Vi_Do.dat");
    let test = data("piezo_hysteresis/Test_Vi_Do_Di.dat");
    let rec = |name: &str, t: &Table| {
        Record::new(
            name,
            5e-3,
            t.column_at(0).unwrap().to_vec(),
            t.column_at(4).unwrap().to_vec(),
        )
    };
    let d = run(
        "piezo_capacitive",
        rec("model", &model),
        Some(rec("test", &test)),
    );
    assert_named_with_margin(&d, "hysteresis");
}

#[test]
fn cascaded_tanks_gap_is_not_called_noise() {
    // The linear nominal misses overflow and the square-root outflow together; no single named
    // effect closes the gap here, and a coloured residual must not be called the noise floor.
    let t = data("cascaded_tanks/cascaded_tanks_est_val.csv");
    let rec = |u: &str, y: &str| {
        Record::new(
            u,
            4.0,
            t.column(u).unwrap().to_vec(),
            t.column(y).unwrap().to_vec(),
        )
    };
    let d = run("tanks", rec("uEst", "yEst"), Some(rec("uVal", "yVal")));
    assert_ne!(d.verdict.effect, "none", "{:?}", d.verdict);
}

/// The SmartHysteresis piezo record (150 V, 1 Hz; 10-sample block means, 2 ms, split in time):
/// a symmetric loop about zero, which a linear model misses by its hysteresis.
#[test]
fn smart_hysteresis_piezo_record_is_hysteresis() {
    // Columns after the empty first one: t, displacement (µm), voltage (V).
    let t = data("piezo_hysteresis/SmartHysteresis_hysteresis_v_150_1hz.csv");
    let (y, u) = (t.column_at(1).unwrap(), t.column_at(2).unwrap());
    let m = 10;
    let real = Record::new(
        "smart_hysteresis",
        2e-4 * m as f64,
        block_mean(u, m),
        block_mean(y, m),
    );
    let d = run("smart_hysteresis", real, None);
    // The drive is a smooth sine, read as such: the piezo's loop widens with rate, and the
    // rate-dependent form of the bank may be the closer one; either is the published hysteresis.
    let named = d.verdict.effect.clone();
    assert!(named.contains("hysteresis"), "{:?}", d.verdict);
    assert_named_with_margin(&d, &named);
    assert!(d.verdict.reduction > 0.5, "{:?}", d.verdict);
}

/// Whether `d` names an effect of `family` (any whose name contains one of its words), or
/// lists one as equivalent on the record.
fn names_family(d: &Diagnosis, family: &[&str]) -> bool {
    let of = |e: &str| family.iter().any(|f| e.contains(f));
    of(&d.verdict.effect) || d.verdict.equivalent.iter().any(|e| of(&e.effect))
}

/// A diagnosis of `real` split in time at `train_fraction`.
fn run_split(name: &str, real: Record, train_fraction: f64) -> Diagnosis {
    use plantlab_host::diagnose::{diagnose_with_progress, Options};
    let options = Options {
        train_fraction,
        ..Options::default()
    };
    let (d, _) = diagnose_with_progress(real, None, &NominalSpec::Linear, &options, &|_| {})
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    println!(
        "{name}: verdict {} ({:.1} %), equivalent {:?}",
        d.verdict.effect,
        d.verdict.reduction * 100.0,
        d.verdict
            .equivalent
            .iter()
            .map(|e| e.effect.as_str())
            .collect::<Vec<_>>()
    );
    d
}

/// The published effect survives other reasonable preparations of the record: another velocity
/// estimate and decimation for the EMPS, another decimation for the piezo, other splits in time;
/// it is the verdict or an effect the record cannot tell from it.
#[test]
fn published_effects_survive_other_preparations() {
    let t = data("emps/DATA_EMPS.csv");
    let q = t.column("qm").unwrap();
    let force = t.column("force_N(gtau*vir)").unwrap();
    let dt = 1e-3;
    let central: Vec<f64> = (1..q.len() - 1)
        .map(|k| (q[k + 1] - q[k - 1]) / (2.0 * dt))
        .collect();
    let backward: Vec<f64> = (1..q.len() - 1).map(|k| (q[k] - q[k - 1]) / dt).collect();
    for (velocity, what, m, fraction) in [
        (&central, "central", 10, 0.6),
        (&backward, "backward", 4, 0.5),
    ] {
        let name = format!(
            "emps, {what} differences, ×{m}, {:.0} % trains",
            fraction * 100.0
        );
        let real = Record::new(
            &name,
            dt * m as f64,
            block_mean(&force[1..force.len() - 1], m),
            block_mean(velocity, m),
        );
        let d = run_split(&name, real, fraction);
        assert!(names_family(&d, &["friction"]), "{name}: {:?}", d.verdict);
    }
    let t = data("piezo_hysteresis/SmartHysteresis_hysteresis_v_150_1hz.csv");
    let (y, u) = (t.column_at(1).unwrap(), t.column_at(2).unwrap());
    for (m, fraction) in [(5, 0.6), (20, 0.8)] {
        let name = format!("smart hysteresis, ×{m}, {:.0} % trains", fraction * 100.0);
        let real = Record::new(&name, 2e-4 * m as f64, block_mean(u, m), block_mean(y, m));
        let d = run_split(&name, real, fraction);
        assert!(names_family(&d, &["hysteresis"]), "{name}: {:?}", d.verdict);
    }
}
