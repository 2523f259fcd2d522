//! Particle swarm optimisation (seed 1: the Bouc–Wen parameters of the piezo stage).
//!
//! Written here rather than taken from a crate: the seed's update rule, its inertia schedules and
//! velocity clamp are the method under study, and the evaluation of the swarm runs in parallel
//! (rayon) while the random draws stay sequential, so a seed gives the same run on any core count.
//!
//! Update, per particle and coordinate: `v ← w·v + c1·r1·(pbest − x) + c2·r2·(gbest − x)`, `v`
//! clamped to `±vmax`, `x ← x + v`, `x` clamped to the bounds (the velocity component that hit a
//! wall is zeroed).

use super::search_space::{check_setting, Bounds, OptimiseError, Optimum};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The inertia weight `w` over the iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InertiaWeight {
    /// The same `w` every iteration.
    Constant(f64),
    /// `w` falls linearly from `start` (first iteration) to `end` (last).
    LinearlyDecreasing {
        /// Weight at the first iteration.
        start: f64,
        /// Weight at the last iteration.
        end: f64,
    },
}

impl InertiaWeight {
    /// The weight at 0-based `iteration` of `iterations`.
    pub fn at(&self, iteration: usize, iterations: usize) -> f64 {
        match *self {
            InertiaWeight::Constant(w) => w,
            InertiaWeight::LinearlyDecreasing { start, end } => {
                let f = iteration as f64 / (iterations.max(2) - 1) as f64;
                start + (end - start) * f.min(1.0)
            }
        }
    }
}

/// PSO settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Pso {
    /// Swarm size.
    pub particles: usize,
    /// Iteration budget (the initial swarm counts as iteration 0, not in the budget).
    pub iterations: usize,
    /// Inertia weight schedule.
    pub inertia: InertiaWeight,
    /// Cognitive coefficient (pull towards the particle's own best).
    pub c1: f64,
    /// Social coefficient (pull towards the swarm's best).
    pub c2: f64,
    /// Velocity clamp per coordinate, as a fraction of that coordinate's range `hi − lo`.
    pub max_velocity_fraction: f64,
    /// Stopping rule: the run has converged when the best cost improved by less than this
    /// fraction over the last `stall_iterations` iterations. 0 never stops early.
    pub tolerance: f64,
    /// Window of the stopping rule, iterations.
    pub stall_iterations: usize,
    /// Seed of the ChaCha8 random stream.
    pub seed: u64,
}

impl Default for Pso {
    /// Shi–Eberhart settings: w from 0.9 to 0.4, c1 = c2 = 2, vmax 20 % of the range.
    fn default() -> Self {
        Pso {
            particles: 40,
            iterations: 200,
            inertia: InertiaWeight::LinearlyDecreasing {
                start: 0.9,
                end: 0.4,
            },
            c1: 2.0,
            c2: 2.0,
            max_velocity_fraction: 0.2,
            tolerance: 1e-9,
            stall_iterations: 30,
            seed: 1,
        }
    }
}

/// Evaluate `cost` at every point in parallel; a non-finite cost counts as `+∞`.
pub fn evaluate_all<F>(cost: &F, points: &[Vec<f64>]) -> Vec<f64>
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    points
        .par_iter()
        .map(|x| {
            let c = cost(x);
            if c.is_nan() {
                f64::INFINITY
            } else {
                c
            }
        })
        .collect()
}

/// Index and value of the smallest cost.
pub fn best_of(costs: &[f64]) -> (usize, f64) {
    costs
        .iter()
        .copied()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |best, (i, c)| {
                if c < best.1 {
                    (i, c)
                } else {
                    best
                }
            },
        )
}

/// True when `trace` shows less than `tolerance` relative improvement over the last `window`
/// entries (and has that many).
pub fn stalled(trace: &[(usize, f64)], window: usize, tolerance: f64) -> bool {
    if tolerance <= 0.0 || window == 0 || trace.len() <= window {
        return false;
    }
    let now = trace[trace.len() - 1].1;
    let then = trace[trace.len() - 1 - window].1;
    then - now <= tolerance * then.abs()
}

/// A search in unit-cube coordinates of `bounds`: evaluates batches of points in parallel and
/// keeps the best point and the cost-vs-evaluations trace (CFA and GSO share it).
pub struct UnitCubeSearch<'a, F> {
    bounds: &'a Bounds,
    cost: &'a F,
    best: Vec<f64>,
    best_cost: f64,
    evaluations: usize,
    trace: Vec<(usize, f64)>,
}

impl<'a, F: Fn(&[f64]) -> f64 + Sync> UnitCubeSearch<'a, F> {
    /// A search that has evaluated nothing yet.
    pub fn new(bounds: &'a Bounds, cost: &'a F) -> Self {
        UnitCubeSearch {
            bounds,
            cost,
            best: Vec::new(),
            best_cost: f64::INFINITY,
            evaluations: 0,
            trace: Vec::new(),
        }
    }

    /// Evaluate the unit-cube `points` (one iteration): their costs, in order.
    pub fn evaluate(&mut self, points: &[Vec<f64>]) -> Vec<f64> {
        let boxed: Vec<Vec<f64>> = points.iter().map(|t| self.bounds.from_unit(t)).collect();
        let costs = evaluate_all(self.cost, &boxed);
        self.evaluations += points.len();
        let (i, c) = best_of(&costs);
        if c < self.best_cost || self.best.is_empty() {
            self.best_cost = c;
            self.best.clone_from(&points[i]);
        }
        self.trace.push((self.evaluations, self.best_cost));
        costs
    }

    /// The best unit-cube point so far.
    pub fn best(&self) -> &[f64] {
        &self.best
    }

    /// [`stalled`] on this search's trace.
    pub fn stalled(&self, window: usize, tolerance: f64) -> bool {
        stalled(&self.trace, window, tolerance)
    }

    /// The result, in the bounds' coordinates.
    pub fn finish(self, converged: bool) -> Optimum {
        Optimum {
            x: self.bounds.from_unit(&self.best),
            cost: self.best_cost,
            evaluations: self.evaluations,
            trace: self.trace,
            converged,
        }
    }
}

impl Pso {
    fn validate(&self, bounds: &Bounds) -> Result<(), OptimiseError> {
        bounds.validate()?;
        check_setting("particles", self.particles, self.particles >= 2, "≥ 2")?;
        check_setting("iterations", self.iterations, self.iterations >= 1, "≥ 1")?;
        let v = self.max_velocity_fraction;
        check_setting("max_velocity_fraction", v, v > 0.0 && v <= 1.0, "in (0, 1]")?;
        for (name, c) in [("c1", self.c1), ("c2", self.c2)] {
            check_setting(name, c, c.is_finite() && c >= 0.0, "finite, ≥ 0")?;
        }
        Ok(())
    }

    /// Minimise `cost` over `bounds` with the seeded ChaCha8 stream.
    pub fn minimise<F>(&self, bounds: &Bounds, cost: &F) -> Result<Optimum, OptimiseError>
    where
        F: Fn(&[f64]) -> f64 + Sync,
    {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.minimise_with(bounds, cost, &mut rng, |_, _| {})
    }

    /// Minimise `cost` over `bounds` drawing from `rng`; `on_iteration(iteration, best cost)` is
    /// called after each iteration (progress bars). Draw order: initial positions (particle-major),
    /// initial velocities `(2r − 1)·vmax`, then per iteration `r1, r2` per particle and coordinate.
    pub fn minimise_with<F, R>(
        &self,
        bounds: &Bounds,
        cost: &F,
        rng: &mut R,
        mut on_iteration: impl FnMut(usize, f64),
    ) -> Result<Optimum, OptimiseError>
    where
        F: Fn(&[f64]) -> f64 + Sync,
        R: RngCore,
    {
        self.validate(bounds)?;
        let dim = bounds.dim();
        let vmax: Vec<f64> = (0..dim)
            .map(|d| self.max_velocity_fraction * (bounds.hi[d] - bounds.lo[d]))
            .collect();
        let mut x: Vec<Vec<f64>> = (0..self.particles)
            .map(|_| {
                (0..dim)
                    .map(|d| bounds.lo[d] + rng.gen::<f64>() * (bounds.hi[d] - bounds.lo[d]))
                    .collect()
            })
            .collect();
        let mut v: Vec<Vec<f64>> = (0..self.particles)
            .map(|_| {
                (0..dim)
                    .map(|d| (2.0 * rng.gen::<f64>() - 1.0) * vmax[d])
                    .collect()
            })
            .collect();
        let mut costs = evaluate_all(cost, &x);
        let mut evaluations = self.particles;
        let mut pbest = x.clone();
        let mut pbest_cost = costs.clone();
        let (i, c) = best_of(&costs);
        let (mut gbest, mut gbest_cost) = (x[i].clone(), c);
        let mut trace = vec![(evaluations, gbest_cost)];
        let mut converged = false;
        for it in 0..self.iterations {
            let w = self.inertia.at(it, self.iterations);
            for p in 0..self.particles {
                for d in 0..dim {
                    let (r1, r2) = (rng.gen::<f64>(), rng.gen::<f64>());
                    let vel = w * v[p][d]
                        + self.c1 * r1 * (pbest[p][d] - x[p][d])
                        + self.c2 * r2 * (gbest[d] - x[p][d]);
                    v[p][d] = vel.clamp(-vmax[d], vmax[d]);
                    let moved = x[p][d] + v[p][d];
                    x[p][d] = moved.clamp(bounds.lo[d], bounds.hi[d]);
                    if x[p][d] != moved {
                        v[p][d] = 0.0;
                    }
                }
            }
            costs = evaluate_all(cost, &x);
            evaluations += self.particles;
            for p in 0..self.particles {
                if costs[p] < pbest_cost[p] {
                    pbest_cost[p] = costs[p];
                    pbest[p].clone_from(&x[p]);
                }
            }
            let (i, c) = best_of(&pbest_cost);
            if c < gbest_cost {
                gbest_cost = c;
                gbest.clone_from(&pbest[i]);
            }
            trace.push((evaluations, gbest_cost));
            on_iteration(it + 1, gbest_cost);
            if stalled(&trace, self.stall_iterations, self.tolerance) {
                converged = true;
                break;
            }
        }
        Ok(Optimum {
            x: gbest,
            cost: gbest_cost,
            evaluations,
            trace,
            converged,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 0.3) * (v - 0.3)).sum()
    }

    fn rosenbrock(x: &[f64]) -> f64 {
        (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2)
    }

    fn bounds(dim: usize) -> Bounds {
        Bounds::new((0..dim).map(|d| (format!("x{d}"), -2.0, 2.0))).unwrap()
    }

    #[test]
    fn finds_the_minimum_with_both_inertia_schedules() {
        for inertia in [
            InertiaWeight::Constant(0.729),
            InertiaWeight::LinearlyDecreasing {
                start: 0.9,
                end: 0.4,
            },
        ] {
            let pso = Pso {
                inertia,
                c1: 1.49445,
                c2: 1.49445,
                iterations: 300,
                tolerance: 0.0,
                ..Pso::default()
            };
            let o = pso.minimise(&bounds(2), &rosenbrock).unwrap();
            assert!(o.cost < 1e-6, "{inertia:?}: {o:?}");
            assert!((o.x[0] - 1.0).abs() < 1e-2 && (o.x[1] - 1.0).abs() < 2e-2);
        }
    }

    #[test]
    fn same_seed_same_run_and_trace_is_monotone() {
        let pso = Pso {
            iterations: 50,
            ..Pso::default()
        };
        let a = pso.minimise(&bounds(4), &sphere).unwrap();
        let b = pso.minimise(&bounds(4), &sphere).unwrap();
        assert_eq!(a, b);
        assert!(a
            .trace
            .windows(2)
            .all(|w| w[1].1 <= w[0].1 && w[1].0 > w[0].0));
        assert_eq!(a.trace.last().map(|t| t.0), Some(a.evaluations));
        let c = Pso { seed: 2, ..pso }
            .minimise(&bounds(4), &sphere)
            .unwrap();
        assert_ne!(a.x, c.x);
    }

    #[test]
    fn stops_early_when_stalled_and_reports_budget_exhaustion() {
        let flat = |_: &[f64]| 1.0;
        let o = Pso::default().minimise(&bounds(2), &flat).unwrap();
        assert!(o.converged);
        assert_eq!(o.evaluations, 40 * 31);
        let budget = Pso {
            iterations: 5,
            tolerance: 0.0,
            ..Pso::default()
        };
        let o = budget.minimise(&bounds(2), &sphere).unwrap();
        assert!(!o.converged);
        assert_eq!(o.evaluations, 40 * 6);
        assert!(o
            .summary()
            .starts_with("did not converge within 240 evaluations"));
    }

    #[test]
    fn nan_costs_are_never_best_and_bad_settings_are_named() {
        let nan_left = |x: &[f64]| if x[0] < 0.0 { f64::NAN } else { sphere(x) };
        let o = Pso::default().minimise(&bounds(2), &nan_left).unwrap();
        assert!(o.cost.is_finite() && o.x[0] >= 0.0);
        let e = Pso {
            particles: 1,
            ..Pso::default()
        }
        .minimise(&bounds(2), &sphere)
        .unwrap_err();
        assert_eq!(e.to_string(), "setting `particles` = 1: ≥ 2");
        let empty = Bounds {
            names: vec!["kL".into()],
            lo: vec![1.0],
            hi: vec![0.0],
        };
        let e = Pso::default().minimise(&empty, &sphere).unwrap_err();
        assert!(e.to_string().contains("`kL`"), "{e}");
    }

    proptest::proptest! {
        #[test]
        fn particles_stay_inside_the_bounds(seed in 0u64..1000, lo in -5.0f64..0.0, width in 0.1f64..5.0) {
            let b = Bounds::new([("a", lo, lo + width), ("b", lo, lo + width)]).unwrap();
            let outside = std::sync::atomic::AtomicBool::new(false);
            let cost = |x: &[f64]| {
                if x.iter().any(|&v| v < lo || v > lo + width) {
                    outside.store(true, std::sync::atomic::Ordering::Relaxed);
                }
                // Minimum outside the box: pushes particles against the walls.
                (x[0] - 100.0).powi(2) + (x[1] + 100.0).powi(2)
            };
            let o = Pso { seed, iterations: 20, ..Pso::default() }.minimise(&b, &cost).unwrap();
            proptest::prop_assert!(!outside.load(std::sync::atomic::Ordering::Relaxed));
            proptest::prop_assert!((o.x[0] - (lo + width)).abs() < 1e-9 && (o.x[1] - lo).abs() < 1e-9);
        }
    }
}
