//! Play (backlash) operators and the Prandtl–Ishlinskii hysteresis built from them.
//! Written here because the seeds' operator forms (weighted plays, rate-dependent radii) are
//! a few lines each and no maintained crate provides them.

/// A play operator of half-width `r`: the output follows the input only once the input has
/// crossed the gap, `y = max(u − r, min(u + r, y_prev))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayOperator {
    /// Half-width of the gap, in the input's unit.
    pub radius: f64,
    /// Output now.
    pub y: f64,
}

impl PlayOperator {
    /// An operator of half-width `radius`, with output `y0`.
    pub fn new(radius: f64, y0: f64) -> Self {
        Self { radius, y: y0 }
    }

    /// Move the input to `u` with the gap `radius` (which may change from call to call).
    pub fn update(&mut self, u: f64, radius: f64) -> f64 {
        self.y = (u - radius).max((u + radius).min(self.y));
        self.y
    }
}

/// Prandtl–Ishlinskii hysteresis: `y = Σ w_i·play_{r_i}(u)` with the weights summing to 1, so
/// that a large excursion moves the output as much as the input.
#[derive(Debug, Clone, PartialEq)]
pub struct PrandtlIshlinskii {
    plays: Vec<PlayOperator>,
    weights: Vec<f64>,
}

impl PrandtlIshlinskii {
    /// `n ≥ 1` operators with radii `i·width/n` (i = 0…n−1) and weights falling as `1/(i+1)`,
    /// normalised to sum to 1; every operator starts at `u0`.
    pub fn new(width: f64, n: usize, u0: f64) -> Self {
        let n = n.max(1);
        let raw: Vec<f64> = (0..n).map(|i| 1.0 / (i + 1) as f64).collect();
        let total: f64 = raw.iter().sum();
        Self {
            plays: (0..n)
                .map(|i| PlayOperator::new(i as f64 * width / n as f64, u0))
                .collect(),
            weights: raw.iter().map(|w| w / total).collect(),
        }
    }

    /// The weighted operators as `(radius, weight)`.
    pub fn operators(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.plays
            .iter()
            .map(|p| p.radius)
            .zip(self.weights.iter().copied())
    }

    /// Output for the input `u`, every radius scaled by `radius_scale` (1 = rate-independent).
    pub fn update(&mut self, u: f64, radius_scale: f64) -> f64 {
        self.plays
            .iter_mut()
            .zip(&self.weights)
            .map(|(p, w)| w * p.update(u, p.radius * radius_scale))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn play_output_stays_within_the_gap(us in proptest::collection::vec(-10.0f64..10.0, 1..200), r in 0.0f64..3.0) {
            let mut p = PlayOperator::new(r, 0.0);
            for u in us {
                let y = p.update(u, r);
                prop_assert!((u - y).abs() <= r + 1e-12);
            }
        }

        #[test]
        fn pi_weights_sum_to_one_and_output_is_bounded(n in 1usize..12, width in 0.0f64..5.0, us in proptest::collection::vec(-10.0f64..10.0, 1..100)) {
            let mut h = PrandtlIshlinskii::new(width, n, 0.0);
            let total: f64 = h.operators().map(|(_, w)| w).sum();
            prop_assert!((total - 1.0).abs() < 1e-12);
            for u in us {
                let y = h.update(u, 1.0);
                prop_assert!((u - y).abs() <= width + 1e-9);
            }
        }
    }
}
