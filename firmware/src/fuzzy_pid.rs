//! Fuzzy self-tuning PID (seed 5).
//!
//! Inputs `E = e·e_scale` and `EC = ė·ec_scale`, clamped to the domain [−3, 3], each covered by
//! the seven uniform triangular sets NB NM NS ZO PS PM PB centred at −3 … 3 (unit spacing, unit
//! half-width). A rule `if E is A_i and EC is B_j then ΔK is C_ij` fires with strength
//! `M_ij = μ_Ai(E)·μ_Bj(EC)`, and the seed's centroid `ΔK = Σ M·F / Σ M` over the rule outputs'
//! centres F gives ΔKp, ΔTi and ΔTd on [−3, 3]. With such sets at most 2 × 2 rules fire and
//! their strengths sum to one, so the inference is exactly the bilinear interpolation of the
//! rule table between the four active cells: that is what [`infer`] computes (the host tests
//! prove it equal to evaluating all 49 rules).
//!
//! The PID is then `u = Kp·(e + (1/Ti)·∫e dt − Td·ẏ_f)` with `Kp = kp0 + dkp·ΔKp`,
//! `Ti = ti0 + dti·ΔTi`, `Td = td0 + dtd·ΔTd` (positive over the whole domain, validated), on
//! [`PidCore`]: bumpless under the gains changing at every step. `ė` is the filtered rate of the
//! error.

use crate::controller::{Controller, StepFlags};
use crate::loop_io::{clamp_nan_low, LoopScale};
use crate::pid::{bad_config, PidCore, PidGains, RateFilter, RateFilterConfig};
use plantlab_shared::params::FuzzyPidParams;
use plantlab_shared::{Channels, ErrorReport};

/// Linguistic values, as the centres of their sets on the domain.
const NB: i8 = -3;
const NM: i8 = -2;
const NS: i8 = -1;
const ZO: i8 = 0;
const PS: i8 = 1;
const PM: i8 = 2;
const PB: i8 = 3;

/// A 7×7 rule table: row E, column EC, both NB … PB.
pub type RuleTable = [[i8; 7]; 7];

/// ΔKp rules of seed 5.
pub const DELTA_KP_RULES: RuleTable = [
    [PB, PB, PM, PM, PS, ZO, ZO],
    [PB, PB, PM, PS, PS, ZO, NS],
    [PM, PM, PM, PS, ZO, NS, NS],
    [PM, PM, PS, ZO, NS, NM, NM],
    [PS, PS, ZO, NS, NS, NM, NM],
    [PS, ZO, NS, NM, NM, NM, NB],
    [ZO, ZO, NM, NM, NM, NB, NB],
];

/// ΔTi rules of seed 5.
pub const DELTA_TI_RULES: RuleTable = [
    [NB, NB, NM, NM, NS, ZO, ZO],
    [NB, NB, NM, NS, NS, ZO, ZO],
    [NB, NM, NS, NS, ZO, PS, PS],
    [NM, NM, NS, ZO, PS, PM, PM],
    [NM, NS, ZO, PS, PS, PM, PB],
    [ZO, ZO, PS, PS, PM, PB, PB],
    [ZO, ZO, PS, PM, PM, PB, PB],
];

/// ΔTd rules of seed 5 (the PS row is all ZO, as in the classic table; only ZO is legible).
pub const DELTA_TD_RULES: RuleTable = [
    [PS, NS, NB, NB, NB, NM, PS],
    [PS, NS, NB, NM, NM, NS, ZO],
    [ZO, NS, NM, NM, NS, NS, ZO],
    [ZO, NS, NS, NS, NS, NS, ZO],
    [ZO, ZO, ZO, ZO, ZO, ZO, ZO],
    [PB, NS, PS, PS, PS, PS, PB],
    [PB, PM, PM, PM, PS, PS, PB],
];

/// The three tables merged cell by cell as `[ΔKp, ΔTi, ΔTd]`, so one interpolation gives all.
const RULES: [[[f32; 3]; 7]; 7] = merge(&DELTA_KP_RULES, &DELTA_TI_RULES, &DELTA_TD_RULES);

// Evaluated at compile time only: an index out of range would fail the build, not panic.
#[allow(clippy::indexing_slicing)]
const fn merge(kp: &RuleTable, ti: &RuleTable, td: &RuleTable) -> [[[f32; 3]; 7]; 7] {
    let mut out = [[[0.0; 3]; 7]; 7];
    let mut i = 0;
    while i < 7 {
        let mut j = 0;
        while j < 7 {
            out[i][j] = [kp[i][j] as f32, ti[i][j] as f32, td[i][j] as f32];
            j += 1;
        }
        i += 1;
    }
    out
}

/// Half-width of the domain.
const DOMAIN: f32 = 3.0;

/// Cell index (0…5) and position within it (0…1) of `x` on the domain; NaN counts as −3.
#[inline]
fn cell(x: f32) -> (usize, f32) {
    let shifted = clamp_nan_low(x, -DOMAIN, DOMAIN).0 + DOMAIN;
    // `as` truncates toward zero; shifted ∈ [0, 6], so the index is 0…6 before the min.
    let index = (shifted as usize).min(5);
    (index, shifted - index as f32)
}

/// `[ΔKp, ΔTi, ΔTd]` for the scaled inputs `e`, `ec` (clamped to [−3, 3]).
#[inline]
pub fn infer(e: f32, ec: f32) -> [f32; 3] {
    let (i, te) = cell(e);
    let (j, tc) = cell(ec);
    let corner = |di: usize, dj: usize| {
        RULES
            .get(i + di)
            .and_then(|row| row.get(j + dj))
            .copied()
            .unwrap_or([0.0; 3])
    };
    let (a, b, c, d) = (corner(0, 0), corner(0, 1), corner(1, 0), corner(1, 1));
    let mut out = [0.0; 3];
    for (k, slot) in out.iter_mut().enumerate() {
        let pick = |v: [f32; 3]| v.get(k).copied().unwrap_or(0.0);
        let low = pick(a) + tc * (pick(b) - pick(a));
        let high = pick(c) + tc * (pick(d) - pick(c));
        *slot = low + te * (high - low);
    }
    out
}

/// Immutable coefficients of the fuzzy PID.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FuzzyPidConfig {
    kp0: f32,
    ti0_s: f32,
    td0_s: f32,
    e_scale: f32,
    ec_scale: f32,
    dkp: f32,
    dti_s: f32,
    dtd_s: f32,
}

/// The configured fuzzy self-tuning PID on channel 0, with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct FuzzyPid {
    io: LoopScale,
    cfg: FuzzyPidConfig,
    filter: RateFilterConfig,
    pid: PidCore,
    error_rate: RateFilter,
    /// Gains of the last step (for inspection).
    gains: PidGains,
}

impl FuzzyPid {
    /// Build the law from SI parameters; the first invalid field is reported.
    pub fn new(p: &FuzzyPidParams) -> Result<Self, ErrorReport> {
        p.validate().map_err(bad_config)?;
        Ok(Self {
            io: LoopScale::new(&p.io),
            cfg: FuzzyPidConfig {
                kp0: p.kp0,
                ti0_s: p.ti0_s,
                td0_s: p.td0_s,
                e_scale: p.e_scale,
                ec_scale: p.ec_scale,
                dkp: p.dkp,
                dti_s: p.dti_s,
                dtd_s: p.dtd_s,
            },
            filter: RateFilterConfig::new(p.io.dt_s, p.derivative_filter_s, p.io.sensor_lsb),
            pid: PidCore::default(),
            error_rate: RateFilter::default(),
            gains: PidGains {
                kp: p.kp0,
                ki_dt: 0.0,
                kd_s: 0.0,
            },
        })
    }

    /// Gains of the last step: Kp, Kp·dt/Ti and Kp·Td.
    pub fn gains(&self) -> PidGains {
        self.gains
    }
}

impl Controller for FuzzyPid {
    fn step(&mut self, y: &[i32], r: &[i32], u: &mut Channels) -> StepFlags {
        let Some((y, r)) = self.io.inputs(y, r) else {
            return self.io.refuse(u);
        };
        let c = &self.cfg;
        let e_counts = r.saturating_sub(y);
        let e = self.io.to_si(e_counts);
        let ec = self.error_rate.update(&self.filter, e_counts);
        let [dkp, dti, dtd] = infer(e * c.e_scale, ec * c.ec_scale);
        let kp = c.kp0 + c.dkp * dkp;
        let ti = c.ti0_s + c.dti_s * dti;
        let td = c.td0_s + c.dtd_s * dtd;
        self.gains = PidGains {
            kp,
            ki_dt: kp * self.io.dt_s / ti,
            kd_s: kp * td,
        };
        let out = self.pid.step(&self.gains, &self.filter, &self.io, e, y);
        let (pid, error_rate) = (&mut self.pid, &mut self.error_rate);
        self.io.finish(out.u, out.saturated, u, || {
            *pid = PidCore::default();
            *error_rate = RateFilter::default();
        })
    }

    fn safe_output(&self, u: &mut Channels) {
        self.io.safe_output(u);
    }

    fn reset(&mut self) {
        self.pid = PidCore::default();
        self.error_rate = RateFilter::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pid::tests::Reference;
    use plantlab_shared::params::LoopIo;
    use proptest::prelude::*;

    /// Membership of `x` in the triangular set centred at `centre` (half-width 1).
    fn membership(x: f64, centre: f64) -> f64 {
        (1.0 - (x - centre).abs()).max(0.0)
    }

    /// Plain Mamdani inference in f64: every one of the 49 rules evaluated, product "and",
    /// centroid `Σ M·F / Σ M` over the rule outputs' centres (seed 5's defuzzification).
    fn mamdani(table: &RuleTable, e: f64, ec: f64) -> f64 {
        let (e, ec) = (e.clamp(-3.0, 3.0), ec.clamp(-3.0, 3.0));
        let (mut num, mut den) = (0.0, 0.0);
        for (i, row) in table.iter().enumerate() {
            for (j, &out) in row.iter().enumerate() {
                let m = membership(e, i as f64 - 3.0) * membership(ec, j as f64 - 3.0);
                num += m * out as f64;
                den += m;
            }
        }
        num / den
    }

    #[test]
    fn interpolation_equals_mamdani_over_a_dense_grid() {
        let tables = [&DELTA_KP_RULES, &DELTA_TI_RULES, &DELTA_TD_RULES];
        let mut worst = 0.0f64;
        // 0.005 steps over [−3.5, 3.5]² (clamping included): 1 401² points.
        for a in 0..=1400 {
            for b in 0..=1400 {
                let (e, ec) = (-3.5 + a as f64 * 0.005, -3.5 + b as f64 * 0.005);
                let got = infer(e as f32, ec as f32);
                for (k, table) in tables.iter().enumerate() {
                    // The f32 inputs are what the firmware sees.
                    let want = mamdani(table, e as f32 as f64, ec as f32 as f64);
                    worst = worst.max((got[k] as f64 - want).abs());
                }
            }
        }
        std::eprintln!("fuzzy interpolation vs Mamdani: worst |Δ| = {worst:.3e}");
        // 1e-6 of the domain's width (6).
        assert!(worst <= 6e-6, "worst {worst}");
    }

    #[test]
    fn table_corners_and_centre_are_the_seed_rules() {
        assert_eq!(infer(-3.0, -3.0), [3.0, -3.0, 1.0]);
        assert_eq!(infer(3.0, 3.0), [-3.0, 3.0, 3.0]);
        assert_eq!(infer(0.0, 0.0), [0.0, 0.0, -1.0]);
        assert_eq!(infer(f32::NAN, 10.0), infer(-3.0, 3.0));
    }

    fn params() -> FuzzyPidParams {
        let mut p = FuzzyPidParams::seed5(LoopIo::LAB_1KHZ);
        // A faster loop than the seed's base gains, so that the tables are exercised.
        p.kp0 = 2.0;
        p.dkp = 0.5;
        p.ti0_s = 0.1;
        p.dti_s = 0.02;
        p.td0_s = 0.01;
        p.dtd_s = 0.002;
        p.derivative_filter_s = 2e-3;
        p
    }

    /// Closed loop on a first-order plant: the firmware law against the f64 reference (all 49
    /// rules, f64 PID): the drive agrees within 2 DAC counts (2e-3) over a step response with a
    /// disturbance.
    #[test]
    fn tracks_f64_reference_in_closed_loop() {
        let p = params();
        let mut law = FuzzyPid::new(&p).unwrap();
        let mut pid = Reference::new();
        let mut e_rate = Reference::new();
        let mut u = Channels::new();
        let (mut x, mut worst) = (0.0f64, 0.0f64);
        let (dt, tf) = (1e-3, 2e-3);
        for k in 0..2000 {
            let r = 1.0f64;
            let yc = (x / 1e-6).round() as i32;
            assert!(!law.step(&[yc], &[1_000_000], &mut u).bad_input);
            let y = yc as f64 * 1e-6;
            let e = r - y;
            // The reference's rate filter, on the error.
            e_rate.step((0.0, 0.0, 0.0), tf, dt, (-1.0, 1.0), 0.0, e);
            let ec = e_rate.rate;
            let (dkp, dti, dtd) = (
                mamdani(&DELTA_KP_RULES, e * 3.0, ec * 0.09),
                mamdani(&DELTA_TI_RULES, e * 3.0, ec * 0.09),
                mamdani(&DELTA_TD_RULES, e * 3.0, ec * 0.09),
            );
            let kp = 2.0 + 0.5 * dkp;
            let (ti, td) = (0.1 + 0.02 * dti, 0.01 + 0.002 * dtd);
            let u_ref = pid.step((kp, kp / ti, kp * td), tf, dt, (-5.0, 10.0), e, y);
            let u_law = u[0] as f64 * 1e-3;
            worst = worst.max((u_law - u_ref).abs());
            let disturbance = if k >= 1000 { 0.5 } else { 0.0 };
            x += dt / 0.02 * (u_law + disturbance - x);
        }
        assert!(worst <= 2e-3, "worst drive difference {worst}");
        assert!((x - 1.0).abs() < 2e-3, "settles after the disturbance: {x}");
    }

    proptest! {
        #[test]
        fn any_input_keeps_gains_positive_and_drive_in_limits(
            inputs in prop::collection::vec((any::<i32>(), any::<i32>()), 1..100),
            e_scale in 0.0f32..1e6, ec_scale in 0.0f32..1e6,
        ) {
            let mut p = params();
            (p.e_scale, p.ec_scale) = (e_scale, ec_scale);
            let mut law = FuzzyPid::new(&p).unwrap();
            let mut u = Channels::new();
            for (y, r) in inputs {
                law.step(&[y], &[r], &mut u);
                prop_assert!(u[0] >= -5_000 && u[0] <= 10_000, "{}", u[0]);
                let g = law.gains();
                prop_assert!(g.kp >= 0.5 && g.ki_dt > 0.0 && g.kd_s > 0.0, "{g:?}");
            }
        }

        #[test]
        fn inference_stays_on_the_domain(e in any::<f32>(), ec in any::<f32>()) {
            for v in infer(e, ec) {
                prop_assert!((-3.0..=3.0).contains(&v), "{v}");
            }
        }
    }
}
