//! Each effect's signature: what it does to a plant's signals, open loop through the Plant API.

use plantlab_hil::effects::chain::Effected;
use plantlab_hil::effects::{EffectKind, EffectSet};
use plantlab_hil::plant::{Plant, PlantSpec};
use plantlab_hil::sensor::SensorModel;

/// A plant whose output is its input: input effects show exactly as they are.
struct Wire {
    y: f64,
}

impl Plant for Wire {
    fn inputs(&self) -> usize {
        1
    }
    fn outputs(&self) -> usize {
        1
    }
    fn input_limits(&self) -> (f64, f64) {
        (-10.0, 10.0)
    }
    fn dac_lsb(&self) -> f64 {
        1e-3
    }
    fn sensor(&self, _output: usize) -> SensorModel {
        SensorModel {
            lsb: 1e-6,
            noise_rms: 0.0,
        }
    }
    fn output_span(&self, _output: usize) -> f64 {
        20.0
    }
    fn advance(&mut self, u: &[f64], _dt_s: f64) {
        self.y = u[0];
    }
    fn outputs_si(&self, y: &mut [f64]) {
        y[0] = self.y;
    }
}

const DT: f64 = 1e-3;

fn effects(args: &[&str]) -> EffectSet {
    let mut set = EffectSet::default();
    for a in args {
        set.merge(EffectSet::parse_arg(a).unwrap());
    }
    set
}

/// The wire with `args` on its input (or output, for output effects), driven by `u`.
fn through_wire(args: &[&str], on_output: bool, u: &[f64]) -> Vec<f64> {
    let set = effects(args);
    let kinds = set.kinds();
    let (input, output): (&[EffectKind], &[EffectKind]) = if on_output {
        (&[], &kinds)
    } else {
        (&kinds, &[])
    };
    let mut p = Effected::new(Wire { y: 0.0 }, &set, input, output);
    drive(&mut p, u)
}

fn drive(p: &mut dyn Plant, u: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; p.outputs()];
    u.iter()
        .map(|&v| {
            let drive = vec![v; p.inputs()];
            p.advance(&drive, DT);
            p.outputs_si(&mut y);
            y[0]
        })
        .collect()
}

/// A seeded ±1 pseudo-random binary sequence, each level held `hold` samples.
fn prbs(n: usize, hold: usize) -> Vec<f64> {
    let mut state = 0x2545_f491_u32;
    let mut level = 1.0;
    (0..n)
        .map(|k| {
            if k % hold == 0 {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                level = if state & 1 == 0 { 1.0 } else { -1.0 };
            }
            level
        })
        .collect()
}

fn xcorr_peak_lag(a: &[f64], b: &[f64], max_lag: usize) -> usize {
    let score = |lag: usize| -> f64 { a.iter().zip(&b[lag..]).map(|(x, y)| x * y).sum() };
    (0..=max_lag)
        .max_by(|&i, &j| score(i).total_cmp(&score(j)))
        .unwrap()
}

fn triangle(n: usize, amplitude: f64, period: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let phase = (k % period) as f64 / period as f64;
            amplitude * (1.0 - 4.0 * (phase - 0.5).abs()).clamp(-1.0, 1.0)
        })
        .collect()
}

#[test]
fn delay_shifts_the_cross_correlation_peak_by_the_delay() {
    // On the seed-5 actuator: the delayed plant's output correlates best with the input 7
    // periods later than the nominal's does.
    let u: Vec<f64> = prbs(4000, 20).iter().map(|v| 75.0 + 40.0 * v).collect();
    let run = |args: &[&str]| {
        let mut spec = PlantSpec::by_name("piezo_actuator").unwrap();
        spec.effects_mut().merge(effects(args));
        let mut plant = spec.build().unwrap();
        drive(plant.as_mut(), &u)
    };
    let centred = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| x - m).collect::<Vec<_>>()
    };
    let uc = centred(&u);
    let nominal = xcorr_peak_lag(&uc, &centred(&run(&[])), 60);
    let delayed = xcorr_peak_lag(&uc, &centred(&run(&["delay:delay_s=0.007"])), 60);
    assert_eq!(
        delayed - nominal,
        7,
        "nominal peak {nominal}, delayed {delayed}"
    );
}

#[test]
fn actuator_lag_is_first_order_with_its_time_constant() {
    let y = through_wire(&["actuator_lag:tau_s=0.02"], false, &vec![1.0; 100]);
    // Held command from the first period: after k periods 1 − e^{−k·dt/τ}.
    for k in [0usize, 19, 59] {
        let want = 1.0 - (-((k + 1) as f64) * DT / 0.02).exp();
        assert!((y[k] - want).abs() < 1e-12, "k {k}: {} vs {want}", y[k]);
    }
}

#[test]
fn saturation_clips_and_dead_zone_swallows_small_drives() {
    let u = triangle(400, 10.0, 400);
    let y = through_wire(&["saturation:min=-3,max=5"], false, &u);
    assert!(y.iter().all(|v| (-3.0..=5.0).contains(v)));
    assert!(y.contains(&5.0) && y.contains(&-3.0));
    let y = through_wire(&["dead_zone:width=2"], false, &u);
    for (&ui, &yi) in u.iter().zip(&y) {
        let want = if ui.abs() <= 1.0 {
            0.0
        } else {
            ui - ui.signum()
        };
        assert!((yi - want).abs() < 1e-12, "u {ui}: {yi}");
    }
}

#[test]
fn backlash_leaves_a_dead_band_at_reversals() {
    // On the arm's joint output: the link stands still while the motor crosses the play.
    let u = triangle(2000, 5.0, 1000);
    let y = through_wire(&["backlash:width=1"], true, &u);
    let top = (0..2000).find(|&k| u[k] == 5.0).unwrap();
    // After the reversal the output holds until the input has come back by the full width.
    let held = (top..top + 200).take_while(|&k| y[k] == y[top]).count();
    let per_step = 20.0 / 1000.0;
    assert!(
        ((held as f64) * per_step - 1.0).abs() <= 2.0 * per_step,
        "held {held} periods"
    );
    // The same through PlantSpec on the arm is accepted; on the piezo stage it is refused.
    let mut spec = PlantSpec::by_name("arm").unwrap();
    spec.effects_mut().merge(effects(&["backlash"]));
    assert!(spec.build().is_ok());
    let mut spec = PlantSpec::by_name("piezo_stage").unwrap();
    spec.effects_mut().merge(effects(&["backlash"]));
    let err = spec.build().err().unwrap().to_string();
    assert!(err.contains("geared or rack-and-pinion"), "{err}");
}

fn loop_width_at_zero(u: &[f64], y: &[f64]) -> f64 {
    // Width of the loop where the input crosses zero: output going down minus going up.
    let mut up = f64::NAN;
    let mut down = f64::NAN;
    for k in 1..u.len() {
        if u[k - 1] < 0.0 && u[k] >= 0.0 {
            up = y[k];
        }
        if u[k - 1] > 0.0 && u[k] <= 0.0 {
            down = y[k];
        }
    }
    down - up
}

#[test]
fn hysteresis_opens_a_loop_and_the_rate_dependent_one_widens_with_frequency() {
    let slow = triangle(4000, 8.0, 2000);
    let fast = triangle(800, 8.0, 400);
    let w = |args: &[&str], u: &[f64]| loop_width_at_zero(u, &through_wire(args, false, u));
    let plain = w(&["hysteresis:width=2"], &slow);
    assert!(plain > 0.5, "loop width {plain}");
    assert!((w(&["hysteresis:width=2"], &fast) - plain).abs() < 0.05 * plain);
    // Input rates 16/s and 80/s on a span of 20: radii ×1.4 and ×3.
    let rate_slow = w(&["rate_dependent_hysteresis:width=2,rate_s=0.5"], &slow);
    let rate_fast = w(&["rate_dependent_hysteresis:width=2,rate_s=0.5"], &fast);
    assert!(rate_slow > 1.2 * plain, "{plain} → {rate_slow}");
    assert!(rate_fast > 1.5 * rate_slow, "{rate_slow} → {rate_fast}");
}

#[test]
fn creep_keeps_moving_after_a_step_on_the_piezo_actuator() {
    let run = |args: &[&str]| {
        let mut spec = PlantSpec::by_name("piezo_actuator").unwrap();
        spec.effects_mut().merge(effects(args));
        let mut plant = spec.build().unwrap();
        drive(plant.as_mut(), &vec![100.0; 3000])
    };
    let (nominal, creeping) = (run(&[]), run(&["creep"]));
    let ratio = |k: usize| creeping[k] / nominal[k];
    // From 1 s to 3 s the τ = 1 s and 10 s elements add 0.7 % of the displacement.
    let drift = ratio(2999) - ratio(999);
    assert!(drift > 0.005 && drift < 0.01, "creep {drift}");
    assert!((nominal[2999] - nominal[999]).abs() < 1e-3 * nominal[999]);
}

#[test]
fn resonance_rings_at_its_frequency() {
    // On the wire: a 50 Hz mode at ζ = 0.01 between body and sensor.
    let y = through_wire(
        &["resonance:frequency_hz=50,damping_ratio=0.01"],
        true,
        &[1.0; 400],
    );
    let ups: Vec<usize> = (1..400)
        .filter(|&k| y[k - 1] < 1.0 && y[k] >= 1.0)
        .collect();
    let period = (ups[4] - ups[1]) as f64 / 3.0 * DT;
    assert!((1.0 / period - 50.0).abs() < 1.5, "f = {}", 1.0 / period);
    assert!(
        y.iter().fold(0.0f64, |m, v| m.max(*v)) > 1.9,
        "lightly damped overshoot"
    );
}

#[test]
fn cubic_stiffness_lowers_the_large_signal_gain_only() {
    let settle = |args: &[&str], u: f64| {
        let mut spec = PlantSpec::by_name("piezo_actuator").unwrap();
        spec.effects_mut().merge(effects(args));
        let mut plant = spec.build().unwrap();
        *drive(plant.as_mut(), &vec![u; 3000]).last().unwrap()
    };
    let stiff = ["cubic_stiffness:coefficient=0.5"];
    let small = settle(&stiff, 10.0) / settle(&[], 10.0);
    let large = settle(&stiff, 150.0) / settle(&[], 150.0);
    assert!(small > 0.995, "small-signal ratio {small}");
    assert!(large < 0.9, "large-signal ratio {large}");
}

#[test]
fn quantization_drift_and_noise_act_on_the_sensor_side() {
    let u = triangle(1000, 5.0, 1000);
    let y = through_wire(&["quantization:lsb=0.25"], true, &u);
    assert!(y
        .iter()
        .all(|v| (v / 0.25 - (v / 0.25).round()).abs() < 1e-9));
    let y = through_wire(&["drift:rate_per_s=0.5"], true, &[0.0; 1000]);
    assert!((y[999] - 0.5).abs() < 1e-9, "{}", y[999]);
    let set = effects(&["sensor_noise:rms=0.003"]);
    let plant = Effected::new(Wire { y: 0.0 }, &set, &[], &[]);
    assert!((plant.sensor(0).noise_rms - 0.003).abs() < 1e-12);
}

#[test]
fn friction_effects_stop_the_arm_below_their_level() {
    let run = |args: &[&str]| {
        let mut spec = PlantSpec::by_name("arm").unwrap();
        if let PlantSpec::Arm(p) = &mut spec {
            p.friction = None;
        }
        spec.effects_mut().merge(effects(args));
        let mut plant = spec.build().unwrap();
        let y = (0..500).map(|_| {
            plant.advance(&[0.0, 0.03], DT);
            let mut y = [0.0; 2];
            plant.outputs_si(&mut y);
            y[1]
        });
        y.last().unwrap()
    };
    let free = run(&[]);
    assert!(free > 0.5, "frictionless arm moves: {free}");
    for f in [
        "coulomb_friction:level=0.05",
        "stribeck_friction:coulomb=0.04,static_level=0.06",
    ] {
        let held = run(&[f]);
        assert!(held.abs() < 0.02 * free, "{f}: {held}");
    }
}

#[test]
fn parameter_mismatch_shifts_the_resonance_by_root_stiffness_over_mass() {
    let first_peak = |args: &[&str]| {
        let mut spec = PlantSpec::by_name("piezo_actuator").unwrap();
        spec.effects_mut().merge(effects(args));
        let mut plant = spec.build().unwrap();
        let y = drive(plant.as_mut(), &vec![50.0; 400]);
        (1..399)
            .find(|&k| y[k] > y[k - 1] && y[k] >= y[k + 1])
            .unwrap() as f64
    };
    let nominal = first_peak(&[]);
    let heavy = first_peak(&["parameter_mismatch:mass_scale=4"]);
    // Four times the mass: half the frequency, twice the time to the first peak.
    assert!((heavy / nominal - 2.0).abs() < 0.06, "{nominal} → {heavy}");
}
