//! Cuttlefish Algorithm (Eesa, Mohsin, Brifcani, Orman 2013), as seed 2 uses it for LuGre.
//!
//! Written here: no crate implements CFA. The population is split into four groups that mimic
//! the cuttlefish's skin: reflection `R = rand·(r1 − r2) + r2` and visibility
//! `V = rand·(v1 − v2) + v2`, a new point being `R + V`:
//! - G1: `R·P + V·(best − P)` (reflection and visibility on the current cells),
//! - G2: `best + V·(best − P)` (around the best),
//! - G3: `best + V·(best − mean(best))` (the best against its own average),
//! - G4: a random point (re-initialisation).
//!
//! The search runs in unit-cube coordinates (so `R·P` and `mean(best)` are scale-free), each
//! cell keeps its new point only when it is better (greedy), and the evaluations of an iteration
//! run in parallel. A coordinate that leaves the box is reflected back into it: clamped, it
//! would sit on the face, where `R·P` (P = 0) and `best + V·(best − P)` (best on the face too)
//! keep it, so a face of a flat direction would hold the search.

use super::pso::UnitCubeSearch;
use super::search_space::{check_setting, reflect_into_unit, Bounds, OptimiseError, Optimum};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// CFA settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Cfa {
    /// Population (split into four equal groups; at least 4).
    pub population: usize,
    /// Iteration budget.
    pub iterations: usize,
    /// Reflection range `[r2, r1]`.
    pub r1: f64,
    /// Lower end of the reflection range.
    pub r2: f64,
    /// Visibility range `[v2, v1]`.
    pub v1: f64,
    /// Lower end of the visibility range.
    pub v2: f64,
    /// Converged when the best cost improved by less than this fraction over
    /// `stall_iterations`; 0 never stops early.
    pub tolerance: f64,
    /// Window of the stopping rule, iterations.
    pub stall_iterations: usize,
    /// Seed of the ChaCha8 random stream.
    pub seed: u64,
}

impl Default for Cfa {
    /// Eesa et al.'s ranges: r1 = 2, r2 = −1, v1 = 2, v2 = −2; 40 cells, 200 iterations.
    fn default() -> Self {
        Cfa {
            population: 40,
            iterations: 200,
            r1: 2.0,
            r2: -1.0,
            v1: 2.0,
            v2: -2.0,
            tolerance: 0.0,
            stall_iterations: 30,
            seed: 1,
        }
    }
}

impl Cfa {
    /// Minimise `cost` over `bounds`.
    pub fn minimise<F>(&self, bounds: &Bounds, cost: &F) -> Result<Optimum, OptimiseError>
    where
        F: Fn(&[f64]) -> f64 + Sync,
    {
        bounds.validate()?;
        check_setting("population", self.population, self.population >= 4, "≥ 4")?;
        check_setting("iterations", self.iterations, self.iterations >= 1, "≥ 1")?;
        let dim = bounds.dim();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut search = UnitCubeSearch::new(bounds, cost);
        let mut cells: Vec<Vec<f64>> = (0..self.population)
            .map(|_| (0..dim).map(|_| rng.gen::<f64>()).collect())
            .collect();
        let mut costs = search.evaluate(&cells);
        let mut converged = false;
        let group = self.population / 4;
        for _ in 0..self.iterations {
            let best = search.best().to_vec();
            let mean_best = best.iter().sum::<f64>() / dim as f64;
            let candidates: Vec<Vec<f64>> = cells
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    (0..dim)
                        .map(|d| {
                            let r = rng.gen::<f64>() * (self.r1 - self.r2) + self.r2;
                            let v = rng.gen::<f64>() * (self.v1 - self.v2) + self.v2;
                            let t = match k / group.max(1) {
                                0 => r * p[d] + v * (best[d] - p[d]),
                                1 => best[d] + v * (best[d] - p[d]),
                                2 => best[d] + v * (best[d] - mean_best),
                                _ => rng.gen::<f64>(),
                            };
                            reflect_into_unit(t)
                        })
                        .collect()
                })
                .collect();
            let new_costs = search.evaluate(&candidates);
            for (k, cand) in candidates.into_iter().enumerate() {
                if new_costs[k] < costs[k] {
                    costs[k] = new_costs[k];
                    cells[k] = cand;
                }
            }
            if search.stalled(self.stall_iterations, self.tolerance) {
                converged = true;
                break;
            }
        }
        Ok(search.finish(converged))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_shifted_sphere_minimum_and_is_reproducible() {
        let b = Bounds::new([("a", -5.0, 5.0), ("b", 0.0, 100.0), ("c", -1.0, 1.0)]).unwrap();
        let cost = |x: &[f64]| (x[0] - 1.2).powi(2) + ((x[1] - 40.0) / 20.0).powi(2) + x[2].powi(2);
        let o = Cfa::default().minimise(&b, &cost).unwrap();
        assert!(o.cost < 1e-6, "{o:?}");
        assert_eq!(o, Cfa::default().minimise(&b, &cost).unwrap());
        assert!(o.trace.windows(2).all(|w| w[1].1 <= w[0].1));
        assert_eq!(o.evaluations, 40 * 201);
        assert!(
            !o.converged,
            "no stopping rule by default: the budget ran out"
        );
    }

    #[test]
    fn bad_settings_are_named() {
        let b = Bounds::new([("a", 0.0, 1.0)]).unwrap();
        let e = Cfa {
            population: 3,
            ..Cfa::default()
        }
        .minimise(&b, &|x: &[f64]| x[0])
        .unwrap_err();
        assert_eq!(e.to_string(), "setting `population` = 3: ≥ 4");
    }
}
