//! LuGre friction (seed 2) and the identification of its parameters: static ones (Fc, Fs, ωs, σ2)
//! from constant-velocity torque samples, dynamic ones (σ0, σ1) from a pre-sliding response.
//!
//! `g(ω) = Fc + (Fs − Fc)·exp(−(ω/ωs)²)`, `z' = ω − σ0·|ω|·z/g(ω)`,
//! `τ_f = σ0·z + σ1·z' + σ2·ω`; at constant velocity `τ_ss(ω) = g(ω)·sign(ω) + σ2·ω`.
//!
//! Seed 2 gives no measured records, only its identified values. The identification problems
//! here are the seed's experiments on a joint whose friction is the seed's CFA column, with
//! seeded Gaussian measurement noise: the static samples at 40 velocities over the ±8 rad/s of
//! the seed's Fig. 5, the pre-sliding record a constant torque below breakaway on a joint of
//! inertia 1e-3 kg·m².
//!
//! The static search runs, for every optimiser alike, over `[Fc, Fs, log10 ωs, σ2]`
//! ([`static_params`]): ωs spans three decades (1e-3..2 rad/s), and on a linear axis nine
//! tenths of its range lie above the seed's 0.22 rad/s. Near both ends of that range the cost is
//! flat in ωs (the Stribeck bump vanishes, or becomes a constant offset), so a search whose
//! points stick to the box's faces stops there; CFA reflects at the faces for that reason.

use super::cfa::Cfa;
use super::gso::Gso;
use super::pso::Pso;
use super::search_space::{Bounds, OptimiseError, Optimum};
use plantlab_hil::effects::friction::LuGreParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

/// LuGre parameters (rotary joint).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LuGre {
    /// Coulomb level Fc, N·m (N on a linear axis).
    pub fc: f64,
    /// Static (breakaway) level Fs ≥ Fc, N·m.
    pub fs: f64,
    /// Stribeck velocity ωs, rad/s.
    pub ws: f64,
    /// Bristle stiffness σ0, N·m/rad.
    pub sigma0: f64,
    /// Bristle damping σ1, N·m·s/rad.
    pub sigma1: f64,
    /// Viscous coefficient σ2, N·m·s/rad.
    pub sigma2: f64,
}

impl LuGre {
    /// The seed's CFA-identified joint friction: the simulated arm's ([`LuGreParams::SEED2`]).
    pub const SEED2_CFA: LuGre = LuGre::from_plant(&LuGreParams::SEED2);

    /// The seed's GSO-identified joint friction (Tables 6 and 7, GSO row).
    pub const SEED2_GSO: LuGre = LuGre::from_plant(&LuGreParams::SEED2_GSO);

    /// The same friction in the simulated plant's form.
    pub const fn from_plant(p: &LuGreParams) -> LuGre {
        LuGre {
            fc: p.stribeck.coulomb,
            fs: p.stribeck.static_level,
            ws: p.stribeck.stribeck_velocity,
            sigma0: p.sigma0,
            sigma1: p.sigma1,
            sigma2: p.stribeck.viscous,
        }
    }

    /// The Stribeck level `g(ω)`.
    pub fn stribeck(&self, w: f64) -> f64 {
        let r = w / self.ws;
        self.fc + (self.fs - self.fc) * (-r * r).exp()
    }

    /// Steady-state friction at constant velocity `w` (rad/s).
    pub fn steady_state(&self, w: f64) -> f64 {
        let s = if w > 0.0 {
            1.0
        } else if w < 0.0 {
            -1.0
        } else {
            0.0
        };
        self.stribeck(w) * s + self.sigma2 * w
    }

    /// One step of `h` seconds at velocity `w`: the friction force and the next bristle state.
    /// The bristle update is implicit in its decay term, so it is stable for any σ0·h.
    pub fn step(&self, z: f64, w: f64, h: f64) -> (f64, f64) {
        let decay = self.sigma0 * w.abs() / self.stribeck(w).max(f64::MIN_POSITIVE);
        let z_next = (z + h * w) / (1.0 + h * decay);
        let dz = (z_next - z) / h;
        (
            self.sigma0 * z_next + self.sigma1 * dz + self.sigma2 * w,
            z_next,
        )
    }
}

/// Lowest and highest speed of the constant-velocity samples, rad/s (the top is the seed's
/// Fig. 5 axis).
pub const STATIC_SPEED_RAD_S: (f64, f64) = (1e-3, 8.0);

/// Constant-velocity friction samples: `(ω rad/s, τ N·m)`, 20 log-spaced speeds over
/// [`STATIC_SPEED_RAD_S`], both directions.
pub fn static_samples(truth: &LuGre, noise_nm: f64, seed: u64) -> Vec<(f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_nm.max(0.0)).unwrap_or_else(|_| unreachable!());
    let (lo, hi) = STATIC_SPEED_RAD_S;
    (0..40)
        .map(|i| {
            let mag = lo * (hi / lo).powf((i / 2) as f64 / 19.0);
            let w = if i % 2 == 0 { mag } else { -mag };
            (w, truth.steady_state(w) + noise.sample(&mut rng))
        })
        .collect()
}

/// The friction at a point `[Fc, Fs, log10 ωs, σ2]` of the static search
/// ([`static_bounds`]), its dynamic part from `dynamic`.
pub fn static_params(x: &[f64], dynamic: &LuGre) -> LuGre {
    let at = |i: usize| x.get(i).copied().unwrap_or(f64::NAN);
    LuGre {
        fc: at(0),
        fs: at(1),
        ws: 10f64.powf(at(2)),
        sigma2: at(3),
        ..*dynamic
    }
}

/// Sum of squared torque errors of the Stribeck curve at the static-search point `x`
/// ([`static_params`]) on `samples`.
pub fn static_cost(x: &[f64], samples: &[(f64, f64)]) -> f64 {
    let l = static_params(x, &LuGre::SEED2_CFA);
    samples
        .iter()
        .map(|&(w, t)| (t - l.steady_state(w)).powi(2))
        .sum()
}

/// The pre-sliding experiment: a joint of inertia [`PRESLIDING_INERTIA`] at rest, a constant
/// torque of [`PRESLIDING_TORQUE_NM`] (below breakaway) from t = 0.
pub const PRESLIDING_INERTIA: f64 = 1e-3;
/// Applied torque, N·m.
pub const PRESLIDING_TORQUE_NM: f64 = 0.04;
/// Record length, s, and sample period, s.
const PRESLIDING_T_S: f64 = 0.5;
const PRESLIDING_DT_S: f64 = 1e-4;

/// Joint angle (rad) every 1 ms of the pre-sliding experiment with friction `l`.
pub fn presliding_response(l: &LuGre) -> Vec<f64> {
    let steps = (PRESLIDING_T_S / PRESLIDING_DT_S) as usize;
    let (mut theta, mut w, mut z) = (0.0, 0.0, 0.0);
    let mut out = Vec::with_capacity(steps / 10);
    for k in 0..steps {
        if k % 10 == 0 {
            out.push(theta);
        }
        let (f, z_next) = l.step(z, w, PRESLIDING_DT_S);
        z = z_next;
        w += PRESLIDING_DT_S * (PRESLIDING_TORQUE_NM - f) / PRESLIDING_INERTIA;
        theta += PRESLIDING_DT_S * w;
    }
    out
}

/// The measured pre-sliding record: `truth`'s response with Gaussian noise of `noise_rad`.
pub fn presliding_samples(truth: &LuGre, noise_rad: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, noise_rad.max(0.0)).unwrap_or_else(|_| unreachable!());
    presliding_response(truth)
        .into_iter()
        .map(|t| t + noise.sample(&mut rng))
        .collect()
}

/// Sum of squared angle errors of `[σ0, σ1]` (the static part from `static_part`) on `measured`.
pub fn dynamic_cost(x: &[f64], static_part: &LuGre, measured: &[f64]) -> f64 {
    let l = LuGre {
        sigma0: x[0],
        sigma1: x[1],
        ..*static_part
    };
    presliding_response(&l)
        .iter()
        .zip(measured)
        .map(|(a, b)| (a - b).powi(2))
        .sum()
}

/// Noise of the static torque samples, N·m, and of the pre-sliding angle, rad.
pub const STATIC_NOISE_NM: f64 = 1e-3;
/// Noise of the pre-sliding angle, rad.
pub const PRESLIDING_NOISE_RAD: f64 = 1e-5;

/// Search box of the static parameters `[Fc N·m, Fs N·m, log10(ωs / 1 rad/s), σ2 N·m·s/rad]`:
/// Fc 0.01..0.2, Fs 0.01..0.3, ωs 1e-3..2 rad/s, σ2 up to 0.1 N·m·s/rad (0.8 N·m at 8 rad/s,
/// near the joints' 1 N·m limit); the seed's values (Table 6) lie inside.
pub fn static_bounds() -> Bounds {
    Bounds::new([
        ("Fc_nm", 0.01, 0.2),
        ("Fs_nm", 0.01, 0.3),
        ("log10_ws_rad_s", -3.0, 2f64.log10()),
        ("sigma2_nm_s_per_rad", 0.0, 0.1),
    ])
    .unwrap_or_else(|_| unreachable!("constant bounds are valid"))
}

/// Search box of the dynamic parameters `[σ0, σ1]`.
pub fn dynamic_bounds() -> Bounds {
    Bounds::new([
        ("sigma0_nm_per_rad", 0.1, 20.0),
        ("sigma1_nm_s_per_rad", 0.0, 5.0),
    ])
    .unwrap_or_else(|_| unreachable!("constant bounds are valid"))
}

/// The optimisers compared on the seed-2 problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Optimiser {
    /// Cuttlefish Algorithm.
    Cfa,
    /// Glowworm Swarm Optimization.
    Gso,
    /// Particle swarm (seed 1's), for reference.
    Pso,
}

impl Optimiser {
    /// All three, in table order.
    pub const ALL: [Optimiser; 3] = [Optimiser::Cfa, Optimiser::Gso, Optimiser::Pso];

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Optimiser::Cfa => "CFA",
            Optimiser::Gso => "GSO",
            Optimiser::Pso => "PSO",
        }
    }

    /// Minimise `cost` over `bounds` with about `evaluations` evaluations.
    pub fn minimise<F>(
        self,
        bounds: &Bounds,
        cost: &F,
        evaluations: usize,
        seed: u64,
    ) -> Result<Optimum, OptimiseError>
    where
        F: Fn(&[f64]) -> f64 + Sync,
    {
        match self {
            Optimiser::Cfa => Cfa {
                iterations: (evaluations / 40).max(2) - 1,
                seed,
                ..Cfa::default()
            }
            .minimise(bounds, cost),
            Optimiser::Gso => Gso {
                iterations: (evaluations / 50).max(2) - 1,
                seed,
                ..Gso::default()
            }
            .minimise(bounds, cost),
            Optimiser::Pso => Pso {
                iterations: (evaluations / 40).max(2) - 1,
                tolerance: 0.0,
                seed,
                ..Pso::default()
            }
            .minimise(bounds, cost),
        }
    }
}

/// One optimiser's identification of both stages.
#[derive(Debug, Clone)]
pub struct Seed2Run {
    /// Which optimiser.
    pub optimiser: Optimiser,
    /// The identified friction.
    pub params: LuGre,
    /// Static stage (`[Fc, Fs, ωs, σ2]`, cost N²·m²).
    pub static_stage: Optimum,
    /// Dynamic stage (`[σ0, σ1]`, cost rad²).
    pub dynamic_stage: Optimum,
}

/// Identify the seed-2 joint friction with each optimiser at about `evaluations` evaluations per
/// stage: static parameters from the constant-velocity samples, then σ0, σ1 from the
/// pre-sliding record with that optimiser's static part.
pub fn identify_seed2(evaluations: usize, seed: u64) -> Result<Vec<Seed2Run>, OptimiseError> {
    let truth = LuGre::SEED2_CFA;
    let samples = static_samples(&truth, STATIC_NOISE_NM, seed);
    let measured = presliding_samples(&truth, PRESLIDING_NOISE_RAD, seed + 1);
    Optimiser::ALL
        .iter()
        .map(|&optimiser| {
            let static_cost = |x: &[f64]| static_cost(x, &samples);
            let s = optimiser.minimise(&static_bounds(), &static_cost, evaluations, seed)?;
            let static_part = static_params(&s.x, &truth);
            let dyn_cost = |x: &[f64]| dynamic_cost(x, &static_part, &measured);
            let d = optimiser.minimise(&dynamic_bounds(), &dyn_cost, evaluations, seed)?;
            Ok(Seed2Run {
                optimiser,
                params: LuGre {
                    sigma0: d.x[0],
                    sigma1: d.x[1],
                    ..static_part
                },
                static_stage: s,
                dynamic_stage: d,
            })
        })
        .collect()
}

/// The best cost an optimiser had reached after `evaluations` (its trace's last entry at or
/// before that count; +∞ before the first).
pub fn cost_at(trace: &[(usize, f64)], evaluations: usize) -> f64 {
    trace
        .iter()
        .take_while(|(e, _)| *e <= evaluations)
        .last()
        .map_or(f64::INFINITY, |t| t.1)
}

/// Evaluation counts at which the comparison table reads each optimiser's best cost.
pub fn checkpoints(evaluations: usize) -> Vec<usize> {
    [100, 200, 500, 1000, 2000, 5000, 10_000, 20_000, 50_000]
        .into_iter()
        .filter(|&e| e < evaluations)
        .chain(std::iter::once(evaluations))
        .collect()
}

/// Reads one parameter of a [`LuGre`].
type ParamOf = fn(&LuGre) -> f64;

/// The comparison as text: identified parameters against the seed's, then the best cost of each
/// optimiser and stage after each checkpoint.
pub fn comparison_table(runs: &[Seed2Run], evaluations: usize) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let t = LuGre::SEED2_CFA;
    let _ = writeln!(
        out,
        "{:<8}{:>12}{}",
        "param",
        "seed (CFA)",
        runs.iter()
            .map(|r| format!("{:>12}", r.optimiser.name()))
            .collect::<String>()
    );
    let fields: [(&str, ParamOf); 6] = [
        ("Fc", |l| l.fc),
        ("Fs", |l| l.fs),
        ("ws", |l| l.ws),
        ("sigma2", |l| l.sigma2),
        ("sigma0", |l| l.sigma0),
        ("sigma1", |l| l.sigma1),
    ];
    for (name, get) in fields {
        let _ = write!(out, "{name:<8}{:>12.5}", get(&t));
        for r in runs {
            let _ = write!(out, "{:>12.5}", get(&r.params));
        }
        let _ = writeln!(out);
    }
    let _ = writeln!(
        out,
        "\nbest cost after N evaluations (static: N²·m², dynamic: rad²)"
    );
    let _ = write!(out, "{:>8}", "N");
    for r in runs {
        let _ = write!(
            out,
            "{:>13}{:>13}",
            format!("{} static", r.optimiser.name()),
            format!("{} dynamic", r.optimiser.name())
        );
    }
    let _ = writeln!(out);
    for n in checkpoints(evaluations) {
        let _ = write!(out, "{n:>8}");
        for r in runs {
            let _ = write!(
                out,
                "{:>13.4e}{:>13.4e}",
                cost_at(&r.static_stage.trace, n),
                cost_at(&r.dynamic_stage.trace, n)
            );
        }
        let _ = writeln!(out);
    }
    out
}

/// Cost (log10) against evaluations for each optimiser, one panel per stage.
pub fn comparison_panels(runs: &[Seed2Run]) -> Vec<crate::plot::Panel> {
    use crate::plot::{Curve, Panel, PALETTE};
    let panel = |title: &str, stage: fn(&Seed2Run) -> &Optimum| Panel {
        title: title.into(),
        x_label: "cost evaluations".into(),
        y_label: "log10(best cost)".into(),
        curves: runs
            .iter()
            .enumerate()
            .map(|(k, r)| Curve {
                label: r.optimiser.name().into(),
                color: PALETTE[1 + k % 3],
                points: stage(r)
                    .trace
                    .iter()
                    .map(|&(e, c)| (e as f64, c.max(1e-300).log10()))
                    .collect(),
            })
            .collect(),
    };
    vec![
        panel(
            "static: Stribeck curve from constant-velocity torques",
            |r| &r.static_stage,
        ),
        panel("dynamic: σ0, σ1 from the pre-sliding response", |r| {
            &r.dynamic_stage
        }),
    ]
}

/// [`comparison_panels`] as an SVG document.
pub fn plot_comparison(runs: &[Seed2Run]) -> anyhow::Result<String> {
    crate::plot::render_svg(
        "LuGre identification (seed 2): CFA vs GSO vs PSO",
        &comparison_panels(runs),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_state_is_the_stribeck_curve() {
        let l = LuGre::SEED2_CFA;
        assert!((l.steady_state(1e-6) - l.fs).abs() < 1e-6);
        // Far past ωs only Coulomb and viscous friction remain.
        assert!((l.steady_state(-8.0) + l.fc + 8.0 * l.sigma2).abs() < 1e-12);
        // Sliding at constant velocity, the dynamic model settles on the steady-state curve.
        let (mut z, mut f) = (0.0, 0.0);
        // 50 s: twenty bristle time constants g/(σ0·|ω|) = 2.6 s.
        for _ in 0..500_000 {
            (f, z) = l.step(z, 0.01, 1e-4);
        }
        assert!((f - l.steady_state(0.01)).abs() < 1e-9, "{f}");
    }

    #[test]
    fn presliding_stays_between_the_bristle_and_the_relaxed_deflection() {
        let l = LuGre::SEED2_CFA;
        let theta = presliding_response(&l);
        let end = *theta.last().unwrap();
        // The bristles hold σ0·z ≤ τ (no overshoot: the bristle mode is overdamped,
        // σ1 / (2·√(σ0·J)) ≈ 5.8), and while the joint moves they relax, dz/dθ = 1 − σ0·z/g ≥
        // 1 − τ/Fc: the angle ends between the bristle deflection τ/σ0 and τ/(σ0·(1 − τ/Fc)).
        let bristle = PRESLIDING_TORQUE_NM / l.sigma0;
        let relaxed = bristle / (1.0 - PRESLIDING_TORQUE_NM / l.fc);
        assert!(
            end > 0.9 * bristle && end < relaxed,
            "{end}: {bristle}..{relaxed}"
        );
        // Still creeping at 0.5 s, never back: the slow pole σ0/σ1 ≈ 4.8 /s.
        assert!(theta.windows(2).all(|w| w[1] >= w[0] - 1e-15));
    }

    #[test]
    fn cost_at_reads_the_trace_as_a_staircase() {
        let trace = [(40, 3.0), (80, 2.0), (120, 1.0)];
        assert_eq!(cost_at(&trace, 10), f64::INFINITY);
        assert_eq!(cost_at(&trace, 100), 2.0);
        assert_eq!(cost_at(&trace, 1000), 1.0);
    }

    #[test]
    fn costs_vanish_at_the_truth() {
        let l = LuGre::SEED2_CFA;
        let s = static_samples(&l, 0.0, 1);
        let x = [l.fc, l.fs, l.ws.log10(), l.sigma2];
        assert!(static_cost(&x, &s) < 1e-24);
        assert!((static_params(&x, &l).ws / l.ws - 1.0).abs() < 1e-12);
        let m = presliding_samples(&l, 0.0, 1);
        assert!(dynamic_cost(&[l.sigma0, l.sigma1], &l, &m) < 1e-24);
    }
}
