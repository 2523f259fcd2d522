//! Real-coded genetic algorithm of seeds 4 and 5: roulette-wheel selection, two-point crossover,
//! Gaussian mutation and elitism over a bounded box. Written here because the seeds fix these
//! operators and their settings, which no maintained crate offers together.

use super::metrics::DataError;
use super::pso::{best_of, evaluate_all};
use super::search_space::{Bounds, Optimum};
use indicatif::ProgressBar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// GA settings. [`Default`] gives seed 5's (population 200, 80 generations, pc 0.8, pm 0.05);
/// seed 4 names its operators but its sizes are not legible.
#[derive(Debug, Clone, PartialEq)]
pub struct Ga {
    /// Individuals per generation.
    pub population: usize,
    /// Generations after the initial one.
    pub generations: usize,
    /// Probability that a selected pair is crossed over (two-point).
    pub crossover_prob: f64,
    /// Probability that each gene is mutated.
    pub mutation_prob: f64,
    /// Standard deviation of a mutation, as a fraction of the gene's bound width.
    pub mutation_sigma: f64,
    /// Best individuals copied unchanged into the next generation.
    pub elite: usize,
    /// Stop, converged, once the best cost is at or below this.
    pub target_cost: Option<f64>,
    /// Without a target: converged when the best cost improved by less than `stall_rel_tol`
    /// (relative) over the last `stall_generations` generations.
    pub stall_generations: usize,
    /// Relative improvement below which the search counts as stalled.
    pub stall_rel_tol: f64,
    /// Seed of every random choice.
    pub seed: u64,
}

impl Default for Ga {
    fn default() -> Ga {
        Ga {
            population: 200,
            generations: 80,
            crossover_prob: 0.8,
            mutation_prob: 0.05,
            mutation_sigma: 0.1,
            elite: 2,
            target_cost: None,
            stall_generations: 20,
            stall_rel_tol: 1e-6,
            seed: 1,
        }
    }
}

fn setting(field: &'static str, reason: String) -> DataError {
    DataError::Setting { field, reason }
}

impl Ga {
    fn validate(&self, bounds: &Bounds) -> Result<(), DataError> {
        bounds
            .validate()
            .map_err(|e| setting("bounds", e.to_string()))?;
        if self.population < 2 {
            return Err(setting(
                "population",
                format!("{}; need ≥ 2", self.population),
            ));
        }
        if self.elite >= self.population {
            return Err(setting(
                "elite",
                format!("{}; need < population", self.elite),
            ));
        }
        for (field, p) in [
            ("crossover_prob", self.crossover_prob),
            ("mutation_prob", self.mutation_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(setting(field, format!("{p}; need a probability in [0, 1]")));
            }
        }
        if !(self.mutation_sigma.is_finite() && self.mutation_sigma > 0.0) {
            return Err(setting(
                "mutation_sigma",
                format!("{}; need > 0", self.mutation_sigma),
            ));
        }
        Ok(())
    }

    /// Minimise `cost` over `bounds`. `initial` individuals (clamped into the box) replace the
    /// first random ones. Costs are evaluated in parallel; a non-finite cost counts as +∞.
    pub fn minimise<F>(
        &self,
        bounds: &Bounds,
        cost: F,
        initial: &[Vec<f64>],
        progress: &ProgressBar,
    ) -> Result<Optimum, DataError>
    where
        F: Fn(&[f64]) -> f64 + Sync,
    {
        self.validate(bounds)?;
        let dim = bounds.dim();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut pop: Vec<Vec<f64>> = (0..self.population)
            .map(|i| match initial.get(i) {
                Some(x) if x.len() == dim => {
                    let mut x = x.clone();
                    bounds.clamp(&mut x);
                    x
                }
                _ => (0..dim)
                    .map(|j| rng.gen_range(bounds.lo[j]..bounds.hi[j]))
                    .collect(),
            })
            .collect();
        let evaluate = |pop: &[Vec<f64>]| evaluate_all(&cost, pop);
        let mut costs = evaluate(&pop);
        let mut evaluations = pop.len();
        let mut trace = Vec::with_capacity(self.generations + 1);
        let best_of = |costs: &[f64]| best_of(costs).0;
        let mut best = best_of(&costs);
        let mut best_x = pop[best].clone();
        let mut best_cost = costs[best];
        trace.push((evaluations, best_cost));
        progress.set_length(self.generations as u64);
        let mut converged = self.target_cost.is_some_and(|t| best_cost <= t);
        for _ in 0..self.generations {
            if converged {
                break;
            }
            let mut order: Vec<usize> = (0..pop.len()).collect();
            order.sort_by(|&a, &b| costs[a].total_cmp(&costs[b]));
            let weights = roulette_weights(&costs);
            let total: f64 = weights.iter().sum();
            let spin = |rng: &mut ChaCha8Rng| {
                let mut r = rng.gen_range(0.0..total);
                for (i, w) in weights.iter().enumerate() {
                    if r < *w {
                        return i;
                    }
                    r -= w;
                }
                weights.len() - 1
            };
            let mut next: Vec<Vec<f64>> = order[..self.elite]
                .iter()
                .map(|&i| pop[i].clone())
                .collect();
            while next.len() < self.population {
                let mut a = pop[spin(&mut rng)].clone();
                let mut b = pop[spin(&mut rng)].clone();
                if dim >= 2 && rng.gen_bool(self.crossover_prob) {
                    let p = rng.gen_range(0..dim);
                    let q = rng.gen_range(0..dim);
                    let (p, q) = (p.min(q), p.max(q) + 1);
                    a[p..q].swap_with_slice(&mut b[p..q]);
                }
                for child in [a, b] {
                    if next.len() < self.population {
                        next.push(self.mutate(child, bounds, &mut rng));
                    }
                }
            }
            pop = next;
            costs = evaluate(&pop);
            evaluations += pop.len();
            best = best_of(&costs);
            if costs[best] < best_cost {
                best_cost = costs[best];
                best_x = pop[best].clone();
            }
            trace.push((evaluations, best_cost));
            progress.inc(1);
            converged = match self.target_cost {
                Some(t) => best_cost <= t,
                None => {
                    let g = trace.len() - 1;
                    g >= self.stall_generations && {
                        let before = trace[g - self.stall_generations].1;
                        before - best_cost <= self.stall_rel_tol * before.abs()
                    }
                }
            };
        }
        progress.finish_and_clear();
        Ok(Optimum {
            x: best_x,
            cost: best_cost,
            evaluations,
            trace,
            converged,
        })
    }

    fn mutate(&self, mut x: Vec<f64>, bounds: &Bounds, rng: &mut ChaCha8Rng) -> Vec<f64> {
        for (j, xj) in x.iter_mut().enumerate() {
            if rng.gen_bool(self.mutation_prob) {
                let z: f64 = StandardNormal.sample(rng);
                *xj += z * self.mutation_sigma * (bounds.hi[j] - bounds.lo[j]);
            }
        }
        bounds.clamp(&mut x);
        x
    }
}

/// Selection weights for minimisation: `1/(1 + (c − c_min)/s)` with `s` the mean excess cost,
/// so the wheel favours low costs whatever their scale; infinite costs get no share, unless no
/// cost is finite (a random population of diverging candidates), when every one has an equal
/// share.
fn roulette_weights(costs: &[f64]) -> Vec<f64> {
    let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
    let finite: Vec<f64> = costs
        .iter()
        .filter(|c| c.is_finite())
        .map(|c| c - min)
        .collect();
    if finite.is_empty() {
        return vec![1.0; costs.len()];
    }
    let scale = (finite.iter().sum::<f64>() / finite.len().max(1) as f64).max(1e-300);
    costs
        .iter()
        .map(|&c| {
            if c.is_finite() {
                1.0 / (1.0 + (c - min) / scale)
            } else {
                0.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere(x: &[f64]) -> f64 {
        x.iter()
            .enumerate()
            .map(|(i, v)| (v - i as f64 * 0.5).powi(2))
            .sum()
    }

    #[test]
    fn finds_the_sphere_minimum_and_is_reproducible() {
        let b = Bounds::new((0..4).map(|i| (format!("x{i}"), -5.0, 5.0))).unwrap();
        let ga = Ga::default();
        let a = ga
            .minimise(&b, sphere, &[], &ProgressBar::hidden())
            .unwrap();
        assert!(a.cost < 1e-2, "cost {}", a.cost);
        assert_eq!(a.evaluations, a.trace.last().unwrap().0);
        assert!(a.trace.windows(2).all(|w| w[1].1 <= w[0].1));
        let again = ga
            .minimise(&b, sphere, &[], &ProgressBar::hidden())
            .unwrap();
        assert_eq!(a, again);
    }

    #[test]
    fn target_cost_stops_early_and_reports_failure_otherwise() {
        let b = Bounds::new([("x", -5.0, 5.0), ("y", -5.0, 5.0)]).unwrap();
        let ga = Ga {
            target_cost: Some(1.0),
            ..Ga::default()
        };
        let o = ga
            .minimise(&b, sphere, &[], &ProgressBar::hidden())
            .unwrap();
        assert!(o.converged && o.cost <= 1.0 && o.evaluations < 200 * 81);
        let ga = Ga {
            target_cost: Some(-1.0),
            generations: 3,
            ..Ga::default()
        };
        let o = ga
            .minimise(&b, sphere, &[], &ProgressBar::hidden())
            .unwrap();
        assert!(!o.converged);
        assert_eq!(o.evaluations, 200 * 4);
    }

    #[test]
    fn initial_individuals_seed_the_search() {
        let b = Bounds::new([("x", -5.0, 5.0), ("y", -5.0, 5.0)]).unwrap();
        let ga = Ga {
            generations: 0,
            population: 4,
            ..Ga::default()
        };
        let o = ga
            .minimise(&b, sphere, &[vec![0.0, 0.5]], &ProgressBar::hidden())
            .unwrap();
        assert_eq!(o.cost, 0.0);
    }

    #[test]
    fn a_population_without_a_finite_cost_still_breeds() {
        let b = Bounds::new([("x", -5.0, 5.0), ("y", -5.0, 5.0)]).unwrap();
        let ga = Ga {
            population: 10,
            generations: 3,
            ..Ga::default()
        };
        let o = ga
            .minimise(&b, |_| f64::INFINITY, &[], &ProgressBar::hidden())
            .unwrap();
        assert_eq!(o.evaluations, 40);
        assert_eq!(roulette_weights(&[f64::INFINITY; 3]), [1.0; 3]);
    }

    #[test]
    fn bad_settings_are_named() {
        let b = Bounds::new([("x", -1.0, 1.0)]).unwrap();
        let ga = Ga {
            mutation_prob: 1.5,
            ..Ga::default()
        };
        let e = ga
            .minimise(&b, sphere, &[], &ProgressBar::hidden())
            .unwrap_err();
        assert!(e.to_string().contains("mutation_prob"));
    }

    proptest::proptest! {
        #[test]
        fn result_stays_inside_the_bounds(lo in -10.0f64..0.0, width in 0.1f64..5.0, seed in 0u64..100) {
            // The unconstrained minimum (0.5 per axis) may lie outside the box.
            let b = Bounds::new([("x", lo, lo + width), ("y", lo + 1.0, lo + 1.0 + width)]).unwrap();
            let ga = Ga { population: 20, generations: 5, seed, ..Ga::default() };
            let o = ga.minimise(&b, sphere, &[vec![100.0, -100.0]], &ProgressBar::hidden()).unwrap();
            for (x, (l, h)) in o.x.iter().zip(b.lo.iter().zip(&b.hi)) {
                proptest::prop_assert!(l <= x && x <= h);
            }
            proptest::prop_assert_eq!(o.cost, sphere(&o.x));
        }

        #[test]
        fn weights_favour_lower_costs(costs in proptest::collection::vec(0.0f64..1e6, 2..50)) {
            let w = roulette_weights(&costs);
            for i in 0..costs.len() {
                for j in 0..costs.len() {
                    if costs[i] < costs[j] {
                        proptest::prop_assert!(w[i] >= w[j]);
                    }
                }
            }
            proptest::prop_assert!(w.iter().all(|v| *v > 0.0 && *v <= 1.0));
        }
    }
}
