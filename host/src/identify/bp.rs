//! BP-network hysteresis model (seed 5): inputs the Prandtl–Ishlinskii output x(t), the drive
//! u(t) and the last output y(t − T); one hidden layer of log-sigmoid neurons (12 in the seed);
//! a linear output. Trained by Levenberg–Marquardt on the mean squared error, from random or
//! GA-found initial weights.
//!
//! Inputs and output are scaled to [−1, 1] by the training data's ranges, so one weight range
//! suits every record.

use super::ga::Ga;
use super::metrics::DataError;
use super::search_space::{Bounds, Optimum};
use indicatif::ProgressBar;
use nalgebra::{DMatrix, DVector};
use plantlab_shared::params::{LoopIo, MlpParams, MLP_HIDDEN};
use rand::{Rng, SeedableRng};

/// Network inputs per sample.
const INPUTS: usize = 3;

/// Affine map of a signal onto [−1, 1]: `(v − centre)/half_span`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Scale {
    /// Middle of the training range.
    pub centre: f64,
    /// Half the training range (never 0).
    pub half_span: f64,
}

impl Scale {
    fn of(x: &[f64]) -> Scale {
        let (lo, hi) = x
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        Scale {
            centre: 0.5 * (lo + hi),
            half_span: (0.5 * (hi - lo)).max(1e-12),
        }
    }
    fn normalise(&self, v: f64) -> f64 {
        (v - self.centre) / self.half_span
    }
    fn denormalise(&self, v: f64) -> f64 {
        v * self.half_span + self.centre
    }
}

/// A trained network with its scalings. Weights `θ`: per hidden neuron its 3 input weights and
/// bias, then the hidden-to-output weights, then the output bias (5·hidden + 1 values).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BpNetwork {
    /// Hidden neurons.
    pub hidden: usize,
    /// The weights θ, normalised units.
    pub weights: Vec<f64>,
    /// Scalings of x(t), u(t), y(t − T).
    pub input_scales: [Scale; INPUTS],
    /// Scaling of y(t).
    pub output_scale: Scale,
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

/// Number of weights of a network with `hidden` neurons.
pub fn weight_count(hidden: usize) -> usize {
    (INPUTS + 2) * hidden + 1
}

/// Network output (normalised) for normalised inputs `x`, and optionally its gradient in θ.
fn forward(theta: &[f64], hidden: usize, x: &[f64; INPUTS], grad: Option<&mut [f64]>) -> f64 {
    let out_w = &theta[(INPUTS + 1) * hidden..(INPUTS + 2) * hidden];
    let mut y = theta[(INPUTS + 2) * hidden];
    let mut g = grad;
    for k in 0..hidden {
        let w = &theta[(INPUTS + 1) * k..(INPUTS + 1) * (k + 1)];
        let a = w[INPUTS] + (0..INPUTS).map(|i| w[i] * x[i]).sum::<f64>();
        let h = sigmoid(a);
        y += out_w[k] * h;
        if let Some(g) = g.as_deref_mut() {
            let dh = out_w[k] * h * (1.0 - h);
            for i in 0..INPUTS {
                g[(INPUTS + 1) * k + i] = dh * x[i];
            }
            g[(INPUTS + 1) * k + INPUTS] = dh;
            g[(INPUTS + 1) * hidden + k] = h;
        }
    }
    if let Some(g) = g {
        g[(INPUTS + 2) * hidden] = 1.0;
    }
    y
}

/// Training samples: normalised inputs and targets.
#[derive(Debug, Clone)]
pub(crate) struct TrainingSet {
    inputs: Vec<[f64; INPUTS]>,
    targets: Vec<f64>,
}

impl TrainingSet {
    /// Mean squared error (normalised units) of weights θ.
    fn mse(&self, theta: &[f64], hidden: usize) -> f64 {
        self.inputs
            .iter()
            .zip(&self.targets)
            .map(|(x, t)| (forward(theta, hidden, x, None) - t).powi(2))
            .sum::<f64>()
            / self.targets.len() as f64
    }
}

/// Levenberg–Marquardt settings (the seed's: ≤ 1e4 epochs, goal 1e-7).
#[derive(Debug, Clone, PartialEq)]
pub struct Lm {
    /// Most epochs (one Jacobian each).
    pub max_epochs: usize,
    /// Stop once the normalised MSE is at or below this.
    pub goal_mse: f64,
    /// Initial damping μ.
    pub mu: f64,
}

impl Default for Lm {
    fn default() -> Lm {
        Lm {
            max_epochs: 10_000,
            goal_mse: 1e-7,
            mu: 1e-3,
        }
    }
}

/// How a training run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Training {
    /// Epochs run.
    pub epochs: usize,
    /// Final normalised training MSE.
    pub mse: f64,
    /// True when the goal was met; false when the epochs ran out or μ blew up first.
    pub converged: bool,
}

impl Lm {
    /// Train θ in place on `set`.
    pub(crate) fn train(
        &self,
        theta: &mut [f64],
        hidden: usize,
        set: &TrainingSet,
        progress: &ProgressBar,
    ) -> Training {
        let p = theta.len();
        let mut mu = self.mu;
        let mut mse = set.mse(theta, hidden);
        let mut grad = vec![0.0; p];
        progress.set_length(self.max_epochs as u64);
        let mut epochs = 0;
        while epochs < self.max_epochs && mse > self.goal_mse && mu < 1e10 {
            epochs += 1;
            progress.inc(1);
            let mut jac = DMatrix::<f64>::zeros(set.targets.len(), p);
            let mut err = DVector::<f64>::zeros(set.targets.len());
            for (row, (x, t)) in set.inputs.iter().zip(&set.targets).enumerate() {
                err[row] = forward(theta, hidden, x, Some(&mut grad)) - t;
                for (j, g) in grad.iter().enumerate() {
                    jac[(row, j)] = *g;
                }
            }
            let jtj = jac.tr_mul(&jac);
            let jte = jac.tr_mul(&err);
            loop {
                let mut damped = jtj.clone();
                for i in 0..p {
                    damped[(i, i)] += mu * (1.0 + jtj[(i, i)]);
                }
                let Some(step) = damped.cholesky().map(|c| c.solve(&jte)) else {
                    mu *= 10.0;
                    if mu >= 1e10 {
                        break;
                    }
                    continue;
                };
                let trial: Vec<f64> = theta.iter().zip(step.iter()).map(|(t, s)| t - s).collect();
                let trial_mse = set.mse(&trial, hidden);
                if trial_mse < mse {
                    theta.copy_from_slice(&trial);
                    mse = trial_mse;
                    mu = (mu * 0.1).max(1e-12);
                    break;
                }
                mu *= 10.0;
                if mu >= 1e10 {
                    break;
                }
            }
        }
        progress.finish_and_clear();
        Training {
            epochs,
            mse,
            converged: mse <= self.goal_mse,
        }
    }
}

/// Where a network's initial weights come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Initial {
    /// Uniform in ±`range`, seeded.
    Random {
        /// Half-width of the uniform range.
        range: f64,
        /// Seed.
        seed: u64,
    },
    /// The best individual of a GA over weights in ±`range` with fitness = training MSE.
    Ga {
        /// The GA's settings.
        ga: Ga,
        /// Half-width of every weight's bounds.
        range: f64,
    },
}

/// A trained network and how it got there.
#[derive(Debug, Clone, PartialEq)]
pub struct BpFit {
    /// The network.
    pub network: BpNetwork,
    /// Levenberg–Marquardt's end.
    pub training: Training,
    /// The GA's result, when it initialised the weights.
    pub ga: Option<Optimum>,
}

impl BpNetwork {
    /// Train on the PI output `x`, drive `u` and measured output `y` (the series-parallel form:
    /// y(t − T) is the measured last output).
    pub fn fit(
        x: &[f64],
        u: &[f64],
        y: &[f64],
        hidden: usize,
        initial: &Initial,
        lm: &Lm,
        progress: &ProgressBar,
    ) -> Result<BpFit, DataError> {
        if y.len() < 2 * weight_count(hidden) || x.len() != y.len() || u.len() != y.len() {
            return Err(DataError::TooFewSamples {
                place: "network training data".into(),
                found: y.len().min(x.len()).min(u.len()),
                need: 2 * weight_count(hidden),
            });
        }
        let input_scales = [Scale::of(x), Scale::of(u), Scale::of(y)];
        let output_scale = Scale::of(y);
        let mut network = BpNetwork {
            hidden,
            weights: Vec::new(),
            input_scales,
            output_scale,
        };
        let set = TrainingSet {
            inputs: (0..y.len())
                .map(|t| network.inputs(x[t], u[t], y[t.saturating_sub(1)]))
                .collect(),
            targets: y.iter().map(|&v| output_scale.normalise(v)).collect(),
        };
        let p = weight_count(hidden);
        let (mut theta, ga) = match initial {
            Initial::Random { range, seed } => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(*seed);
                (
                    (0..p).map(|_| rng.gen_range(-range..*range)).collect(),
                    None,
                )
            }
            Initial::Ga { ga, range } => {
                let bounds = Bounds::new((0..p).map(|i| (format!("w{i}"), -range, *range)))
                    .map_err(|e| DataError::Setting {
                        field: "range",
                        reason: e.to_string(),
                    })?;
                let best = ga.minimise(&bounds, |th| set.mse(th, hidden), &[], progress)?;
                (best.x.clone(), Some(best))
            }
        };
        let training = lm.train(&mut theta, hidden, &set, progress);
        network.weights = theta;
        Ok(BpFit {
            network,
            training,
            ga,
        })
    }

    fn inputs(&self, x: f64, u: f64, y_prev: f64) -> [f64; INPUTS] {
        let s = &self.input_scales;
        [s[0].normalise(x), s[1].normalise(u), s[2].normalise(y_prev)]
    }

    /// Output (the output's unit) for PI output `x`, drive `u` and last output `y_prev`.
    pub fn output(&self, x: f64, u: f64, y_prev: f64) -> f64 {
        let v = forward(&self.weights, self.hidden, &self.inputs(x, u, y_prev), None);
        self.output_scale.denormalise(v)
    }

    /// One-step-ahead output: each step sees the measured last output.
    pub fn predict(&self, x: &[f64], u: &[f64], y_measured: &[f64]) -> Vec<f64> {
        (0..y_measured.len())
            .map(|t| self.output(x[t], u[t], y_measured[t.saturating_sub(1)]))
            .collect()
    }

    /// The firmware's MLP feedforward ([`MlpParams`]) computing this network, on the loop `io`,
    /// for a network trained as an inverse model: inputs `x` = the displacement now, `u` = the
    /// displacement one period before, `y_prev` = the previous drive, and output the drive. The
    /// firmware scales each input by a factor only, so the centres of the input scalings move
    /// into the hidden biases, and the output scaling into the output weights and bias. `None`
    /// unless the network has the firmware's 12 hidden neurons.
    pub fn to_mlp_params(&self, io: LoopIo) -> Option<MlpParams> {
        if self.hidden != MLP_HIDDEN || self.weights.len() != weight_count(MLP_HIDDEN) {
            return None;
        }
        let s = &self.input_scales;
        let input_scale = [0, 1, 2].map(|i| (1.0 / s[i].half_span) as f32);
        let (mut hidden_weights, mut hidden_biases, mut output_weights) = (
            heapless::Vec::new(),
            heapless::Vec::new(),
            heapless::Vec::new(),
        );
        for neuron in self.weights.chunks_exact(INPUTS + 1).take(MLP_HIDDEN) {
            // w·(v − c)/h + b = w·(v/h) + (b − w·c/h).
            let shift: f64 = (0..INPUTS)
                .map(|i| neuron[i] * s[i].centre / s[i].half_span)
                .sum();
            for &w in &neuron[..INPUTS] {
                hidden_weights.push(w as f32).ok()?;
            }
            hidden_biases.push((neuron[INPUTS] - shift) as f32).ok()?;
        }
        let out = &self.output_scale;
        let tail = &self.weights[(INPUTS + 1) * MLP_HIDDEN..];
        for &w in &tail[..MLP_HIDDEN] {
            output_weights.push((w * out.half_span) as f32).ok()?;
        }
        Some(MlpParams {
            io,
            input_scale,
            hidden_weights,
            hidden_biases,
            output_weights,
            output_bias: (tail[MLP_HIDDEN] * out.half_span + out.centre) as f32,
        })
    }

    /// Free-run output: each step sees the network's own last output, starting from `y0`.
    pub fn simulate(&self, x: &[f64], u: &[f64], y0: f64) -> Vec<f64> {
        let mut last = y0;
        x.iter()
            .zip(u)
            .map(|(&xt, &ut)| {
                last = self.output(xt, ut, last);
                last
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_gradient_matches_finite_differences() {
        let hidden = 4;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let theta: Vec<f64> = (0..weight_count(hidden))
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        let x = [0.3, -0.7, 0.2];
        let mut g = vec![0.0; theta.len()];
        forward(&theta, hidden, &x, Some(&mut g));
        for i in 0..theta.len() {
            let mut t = theta.clone();
            t[i] += 1e-6;
            let up = forward(&t, hidden, &x, None);
            t[i] -= 2e-6;
            let down = forward(&t, hidden, &x, None);
            assert!(((up - down) / 2e-6 - g[i]).abs() < 1e-7, "weight {i}");
        }
    }

    #[test]
    fn lm_fits_a_smooth_map_and_says_when_it_met_the_goal() {
        let n = 300;
        let u: Vec<f64> = (0..n).map(|i| (i as f64 * 0.05).sin()).collect();
        let x: Vec<f64> = u.iter().map(|v| v * 0.9).collect();
        let y: Vec<f64> = u.iter().map(|v| v + 0.2 * v * v * v).collect();
        let lm = Lm {
            max_epochs: 200,
            goal_mse: 1e-8,
            mu: 1e-3,
        };
        let init = Initial::Random {
            range: 0.5,
            seed: 1,
        };
        let fit = BpNetwork::fit(&x, &u, &y, 6, &init, &lm, &ProgressBar::hidden()).unwrap();
        let pred = fit.network.predict(&x, &u, &y);
        let rmse = (pred
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        assert!(rmse < 1e-3, "{rmse} {:?}", fit.training);
        assert_eq!(fit.training.converged, fit.training.mse <= 1e-8);
    }
}
