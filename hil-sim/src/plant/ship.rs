//! Planing hull heave–pitch with a stern interceptor on a servo (seed 4, JSNAK 55(5) 2018): a
//! 1.5 m model, 19.78 kg, towed at one speed; the interceptor (max stroke 9.4 mm) lowers trim
//! and sinkage.
//!
//! ```text
//! δ'  = clamp((δ_cmd − δ)/dt, ±servo_rate)                    (rate-limited servo, %)
//! x_s = (z_s(δ), θ_s(δ)) + waves(t)                           (the seed's static map)
//! x'' = −K·(x − x_s) − D·x'       x = (heave z, pitch θ)
//! K = [[ωh², c·ωh·ωp], [c·ωh·ωp, ωp²]],  D = diag(2ζh·ωh, 2ζp·ωp)
//! ```
//! The seed's state-space entries a1…a8, b1, b2 (its Table 7) cannot be placed (the equation
//! is not legible), so the model is built instead to settle exactly on the seed's static map,
//! trim 6.05/5.24/4.59/4.05/3.56/3.03° and sinkage (rise of the C.G.) 47.01/43.01/40.31/
//! 37.15/34.87/32.85 mm at interceptor 0/20/…/100 %, interpolated linearly between the
//! tested strokes. Chosen: heave 8 rad/s at ζ = 0.3, pitch 7 rad/s at ζ = 0.35 (the seed's
//! identification sinusoids span 6–10.4 rad/s), coupling c = 0.2, a servo covering the full
//! stroke in 0.2 s, 100 Hz control, a 0.1 mm heave sensor and a 0.01° pitch sensor. Waves
//! (off by default) add a regular sinusoid to the target heave and pitch.

use super::integrate::rk4_step;
use super::Plant;
use super::{check_non_negative, check_positive, check_substeps, held_input, InvalidPlant};
use crate::effects::{EffectSet, Mismatch};
use crate::sensor::SensorModel;
use serde::{Deserialize, Serialize};

/// Regular waves, as the motion they would cause on their own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waves {
    /// Heave amplitude, in m.
    pub heave_amplitude_m: f64,
    /// Pitch amplitude, in rad.
    pub pitch_amplitude_rad: f64,
    /// Encounter frequency, in rad/s.
    pub frequency_rad_s: f64,
    /// Phase of pitch after heave, in rad.
    pub pitch_phase_rad: f64,
}

/// Parameters of the planing hull (TOML `kind = "ship"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShipParams {
    /// Interceptor strokes of the static map, in % (ascending, 0…100).
    pub table_interceptor_pct: Vec<f64>,
    /// Trim at each stroke, in degrees.
    pub table_trim_deg: Vec<f64>,
    /// Sinkage (rise of the C.G.) at each stroke, in mm.
    pub table_sinkage_mm: Vec<f64>,
    /// Heave natural frequency ωh, in rad/s.
    pub heave_frequency_rad_s: f64,
    /// Heave damping ratio ζh.
    pub heave_damping_ratio: f64,
    /// Pitch natural frequency ωp, in rad/s.
    pub pitch_frequency_rad_s: f64,
    /// Pitch damping ratio ζp.
    pub pitch_damping_ratio: f64,
    /// Heave–pitch stiffness coupling c, |c| < 1.
    pub coupling: f64,
    /// Servo speed, in % of stroke per s.
    pub servo_rate_pct_per_s: f64,
    /// One command count, in %.
    pub command_lsb_pct: f64,
    /// Regular waves (still water when absent).
    pub waves: Option<Waves>,
    /// Heave sensor (m).
    pub heave_sensor: SensorModel,
    /// Pitch sensor (rad).
    pub pitch_sensor: SensorModel,
    /// RK4 steps per control period.
    pub substeps: u32,
    /// Switchable truth effects (the hull models `parameter_mismatch` itself).
    #[serde(default)]
    pub effects: EffectSet,
}

impl ShipParams {
    /// The seed-4 hull with the choices of the module docs.
    pub fn seed4() -> Self {
        Self {
            table_interceptor_pct: vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0],
            table_trim_deg: vec![6.05, 5.24, 4.59, 4.05, 3.56, 3.03],
            table_sinkage_mm: vec![47.01, 43.01, 40.31, 37.15, 34.87, 32.85],
            heave_frequency_rad_s: 8.0,
            heave_damping_ratio: 0.3,
            pitch_frequency_rad_s: 7.0,
            pitch_damping_ratio: 0.35,
            coupling: 0.2,
            servo_rate_pct_per_s: 500.0,
            command_lsb_pct: 100.0 / 65535.0,
            waves: None,
            heave_sensor: SensorModel {
                lsb: 1e-4,
                noise_rms: 0.0,
            },
            pitch_sensor: SensorModel {
                lsb: 0.01f64.to_radians(),
                noise_rms: 0.0,
            },
            substeps: 2,
            effects: EffectSet::default(),
        }
    }

    /// Check ranges; the first offending field is named.
    pub fn validate(&self) -> Result<(), InvalidPlant> {
        check_positive(&[
            ("heave_frequency_rad_s", self.heave_frequency_rad_s),
            ("heave_damping_ratio", self.heave_damping_ratio),
            ("pitch_frequency_rad_s", self.pitch_frequency_rad_s),
            ("pitch_damping_ratio", self.pitch_damping_ratio),
            ("servo_rate_pct_per_s", self.servo_rate_pct_per_s),
            ("command_lsb_pct", self.command_lsb_pct),
            ("heave_sensor.lsb", self.heave_sensor.lsb),
            ("pitch_sensor.lsb", self.pitch_sensor.lsb),
        ])?;
        check_non_negative(&[
            ("heave_sensor.noise_rms", self.heave_sensor.noise_rms),
            ("pitch_sensor.noise_rms", self.pitch_sensor.noise_rms),
        ])?;
        if !(self.coupling.is_finite() && self.coupling.abs() < 1.0) {
            return Err(InvalidPlant::new(
                "coupling",
                self.coupling,
                "must be in (−1, 1)",
            ));
        }
        let n = self.table_interceptor_pct.len();
        let s = &self.table_interceptor_pct;
        if n < 2 || s[0] != 0.0 || s[n - 1] != 100.0 || s.windows(2).any(|w| w[1] <= w[0]) {
            let v = s.first().copied().unwrap_or(f64::NAN);
            return Err(InvalidPlant::new(
                "table_interceptor_pct",
                v,
                "must ascend from 0 to 100 (at least two entries)",
            ));
        }
        for (field, column) in [
            ("table_trim_deg", &self.table_trim_deg),
            ("table_sinkage_mm", &self.table_sinkage_mm),
        ] {
            if column.len() != n {
                let v = column.len() as f64;
                return Err(InvalidPlant::new(field, v, "needs one entry per stroke"));
            }
            if let Some(&v) = column.iter().find(|v| !v.is_finite()) {
                return Err(InvalidPlant::new(field, v, "must be finite"));
            }
        }
        if let Some(w) = &self.waves {
            check_non_negative(&[
                ("waves.heave_amplitude_m", w.heave_amplitude_m),
                ("waves.pitch_amplitude_rad", w.pitch_amplitude_rad),
                ("waves.frequency_rad_s", w.frequency_rad_s),
            ])?;
            if !w.pitch_phase_rad.is_finite() {
                let v = w.pitch_phase_rad;
                return Err(InvalidPlant::new(
                    "waves.pitch_phase_rad",
                    v,
                    "must be finite",
                ));
            }
        }
        check_substeps(self.substeps)
    }

    /// Static (sinkage m, trim rad) at interceptor stroke `pct`, linear between the table's.
    pub fn static_map(&self, pct: f64) -> [f64; 2] {
        let s = &self.table_interceptor_pct;
        let pct = pct.clamp(0.0, 100.0);
        let i = s.partition_point(|&x| x <= pct).clamp(1, s.len() - 1);
        let f = (pct - s[i - 1]) / (s[i] - s[i - 1]);
        let lerp = |c: &[f64]| c[i - 1] + f * (c[i] - c[i - 1]);
        [
            lerp(&self.table_sinkage_mm) * 1e-3,
            lerp(&self.table_trim_deg).to_radians(),
        ]
    }

    /// The hull as the machine is: frequencies scale with √(k/m), damping ratios with
    /// c/√(k·m) (the payload is part of `mass_scale` here: the seed's 19.78 kg model).
    pub fn mismatched(&self, m: &Mismatch) -> Self {
        let mass = m.mass_scale * (1.0 + m.payload_kg / MODEL_MASS_KG);
        let freq = (m.stiffness_scale / mass).sqrt();
        let zeta = m.damping_scale / (m.stiffness_scale * mass).sqrt();
        let mut p = self.clone();
        p.heave_frequency_rad_s *= freq;
        p.pitch_frequency_rad_s *= freq;
        p.heave_damping_ratio *= zeta;
        p.pitch_damping_ratio *= zeta;
        p
    }
}

/// Mass of the seed's towing-tank model, in kg.
pub const MODEL_MASS_KG: f64 = 19.78;

/// The simulated hull.
#[derive(Debug, Clone)]
pub struct Ship {
    p: ShipParams,
    /// z, θ, z', θ'.
    x: [f64; 4],
    /// Interceptor stroke now, in %.
    stroke_pct: f64,
    t_s: f64,
    k: [f64; 3],
    d: [f64; 2],
}

impl Ship {
    /// The hull settled at its static point with the interceptor retracted, parameters `p`
    /// (validated).
    pub fn new(p: ShipParams) -> Result<Self, InvalidPlant> {
        p.validate()?;
        let p = match &p.effects.parameter_mismatch {
            Some(m) => p.mismatched(&m.resolved()),
            None => p,
        };
        let (wh, wp) = (p.heave_frequency_rad_s, p.pitch_frequency_rad_s);
        let [z0, t0] = p.static_map(0.0);
        Ok(Self {
            x: [z0, t0, 0.0, 0.0],
            stroke_pct: 0.0,
            t_s: 0.0,
            k: [wh * wh, p.coupling * wh * wp, wp * wp],
            d: [
                2.0 * p.heave_damping_ratio * wh,
                2.0 * p.pitch_damping_ratio * wp,
            ],
            p,
        })
    }

    /// Interceptor stroke now, in %.
    pub fn stroke_pct(&self) -> f64 {
        self.stroke_pct
    }
}

impl Plant for Ship {
    fn inputs(&self) -> usize {
        1
    }

    fn outputs(&self) -> usize {
        2
    }

    fn input_limits(&self) -> (f64, f64) {
        (0.0, 100.0)
    }

    fn dac_lsb(&self) -> f64 {
        self.p.command_lsb_pct
    }

    fn sensor(&self, output: usize) -> SensorModel {
        if output == 0 {
            self.p.heave_sensor
        } else {
            self.p.pitch_sensor
        }
    }

    fn output_span(&self, output: usize) -> f64 {
        let [z0, t0] = self.p.static_map(0.0);
        let [z1, t1] = self.p.static_map(100.0);
        if output == 0 {
            (z0 - z1).abs()
        } else {
            (t0 - t1).abs()
        }
    }

    fn advance(&mut self, u: &[f64], dt_s: f64) {
        let cmd = held_input(u, 0, 0.0, 100.0, 0.0);
        let step = self.p.servo_rate_pct_per_s * dt_s;
        self.stroke_pct += (cmd - self.stroke_pct).clamp(-step, step);
        let [zs, ts] = self.p.static_map(self.stroke_pct);
        let (k, d) = (self.k, self.d);
        let waves = self.p.waves;
        let t0 = self.t_s;
        let h = dt_s / self.p.substeps as f64;
        // Time rides along as a fifth state so that the waves are sampled inside RK4.
        let mut s = [self.x[0], self.x[1], self.x[2], self.x[3], t0];
        for _ in 0..self.p.substeps {
            rk4_step(&mut s, h, |&[z, th, vz, vth, t]| {
                let (wz, wt) = waves.map_or((0.0, 0.0), |w| {
                    let phase = w.frequency_rad_s * t;
                    (
                        w.heave_amplitude_m * phase.sin(),
                        w.pitch_amplitude_rad * (phase + w.pitch_phase_rad).sin(),
                    )
                });
                let (ez, et) = (z - zs - wz, th - ts - wt);
                [
                    vz,
                    vth,
                    -k[0] * ez - k[1] * et - d[0] * vz,
                    -k[1] * ez - k[2] * et - d[1] * vth,
                    1.0,
                ]
            });
        }
        self.x = [s[0], s[1], s[2], s[3]];
        self.t_s = t0 + dt_s;
    }

    fn outputs_si(&self, y: &mut [f64]) {
        for (yi, x) in y.iter_mut().zip(&self.x[..2]) {
            *yi = *x;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settles_on_the_seeds_trim_and_sinkage_table_within_one_percent() {
        let table = [
            (0.0, 6.05, 47.01),
            (20.0, 5.24, 43.01),
            (40.0, 4.59, 40.31),
            (60.0, 4.05, 37.15),
            (80.0, 3.56, 34.87),
            (100.0, 3.03, 32.85),
        ];
        for (pct, trim_deg, sinkage_mm) in table {
            let mut ship = Ship::new(ShipParams::seed4()).unwrap();
            for _ in 0..1000 {
                ship.advance(&[pct], 0.01);
            }
            let mut y = [0.0; 2];
            ship.outputs_si(&mut y);
            let (sinkage, trim) = (y[0] * 1e3, y[1].to_degrees());
            assert!(
                (sinkage - sinkage_mm).abs() < 0.01 * sinkage_mm,
                "{pct} %: {sinkage} mm"
            );
            assert!(
                (trim - trim_deg).abs() < 0.01 * trim_deg,
                "{pct} %: {trim}°"
            );
        }
    }

    #[test]
    fn servo_is_rate_limited_and_heave_and_pitch_are_coupled() {
        let mut ship = Ship::new(ShipParams::seed4()).unwrap();
        ship.advance(&[100.0], 0.01);
        assert!((ship.stroke_pct() - 5.0).abs() < 1e-12);
        for _ in 0..19 {
            ship.advance(&[100.0], 0.01);
        }
        assert!((ship.stroke_pct() - 100.0).abs() < 1e-9);
        // Uncoupled, pitch would move monotonically to its new trim; the heave coupling
        // makes it overshoot differently. Compare with c = 0.
        let run = |c: f64| {
            let mut p = ShipParams::seed4();
            p.coupling = c;
            let mut s = Ship::new(p).unwrap();
            let mut y = [0.0; 2];
            (0..100)
                .map(|_| {
                    s.advance(&[100.0], 0.01);
                    s.outputs_si(&mut y);
                    y[1]
                })
                .collect::<Vec<_>>()
        };
        let (coupled, free) = (run(0.2), run(0.0));
        let gap = coupled
            .iter()
            .zip(&free)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(gap > 0.01f64.to_radians(), "coupling changes pitch: {gap}");
    }

    #[test]
    fn waves_move_the_hull_at_their_frequency() {
        let mut p = ShipParams::seed4();
        p.waves = Some(Waves {
            heave_amplitude_m: 0.005,
            pitch_amplitude_rad: 0.0,
            frequency_rad_s: 2.0,
            pitch_phase_rad: 0.0,
        });
        let mut ship = Ship::new(p).unwrap();
        let z0 = ShipParams::seed4().static_map(0.0)[0];
        let mut y = [0.0; 2];
        let mut ups = Vec::new();
        let mut prev = 0.0;
        for k in 0..2000 {
            ship.advance(&[0.0], 0.01);
            ship.outputs_si(&mut y);
            let e = y[0] - z0;
            if prev < 0.0 && e >= 0.0 && k > 500 {
                ups.push(k as f64 * 0.01);
            }
            prev = e;
        }
        let period = (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64;
        assert!(
            (period - std::f64::consts::PI).abs() < 0.05,
            "period {period}"
        );
    }
}
