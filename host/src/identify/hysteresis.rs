//! The seed-5 hysteresis study on a voltage → displacement record: Prandtl–Ishlinskii vs BP
//! network vs GA-initialised BP network, trained on the head of the record and judged on its
//! held-out tail with the seed's metrics (RE %, RMSE, MAE).

use super::bp::{BpFit, BpNetwork, Initial, Lm};
use super::ga::Ga;
use super::metrics::{check_excitation, check_lengths, check_signal, DataError, FitMetrics};
use super::play::PrandtlIshlinskii;
use super::progress;

/// Settings of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// Keep every `subsample`-th sample (the network's step T is this many record samples).
    pub subsample: usize,
    /// Fraction of the (subsampled) record, from its start, used for training.
    pub train_fraction: f64,
    /// Play operators of the PI model.
    pub operators: usize,
    /// Hidden neurons of the networks (12 in the seed).
    pub hidden: usize,
    /// Levenberg–Marquardt settings of both networks.
    pub lm: Lm,
    /// GA settings for the GA-BP initial weights.
    pub ga: Ga,
    /// Seed of the plain BP network's random initial weights.
    pub seed: u64,
}

impl Default for Study {
    fn default() -> Study {
        Study {
            subsample: 1,
            train_fraction: 0.6,
            operators: 10,
            hidden: 12,
            lm: Lm {
                max_epochs: 300,
                ..Lm::default()
            },
            ga: Ga::default(),
            seed: 1,
        }
    }
}

/// One model's held-out scores.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scores {
    /// Model name: `PI`, `BP`, `GA-BP`.
    pub model: String,
    /// Held-out metrics as the seed computes them (networks: one step ahead, the last output
    /// measured).
    pub holdout: FitMetrics,
    /// Held-out metrics in free run (networks fed their own last output); the PI model is
    /// always free-running.
    pub holdout_free_run: FitMetrics,
}

/// What the study found.
#[derive(Debug, Clone)]
pub struct StudyResult {
    /// The fitted PI model.
    pub pi: PrandtlIshlinskii,
    /// The BP network from random weights.
    pub bp: BpFit,
    /// The BP network from GA weights.
    pub ga_bp: BpFit,
    /// Scores of PI, BP, GA-BP.
    pub scores: Vec<Scores>,
    /// Training / held-out samples after subsampling.
    pub samples: (usize, usize),
    /// Subsampled drive, measured output, and each model's free-run output over the whole
    /// record (for plots), in the order of `scores`.
    pub curves: (Vec<f64>, Vec<f64>, Vec<Vec<f64>>),
}

impl Study {
    /// Run the study on drive `u` and measured displacement `y`.
    pub fn run(&self, u: &[f64], y: &[f64]) -> Result<StudyResult, DataError> {
        check_lengths("input/output", u.len(), y.len())?;
        if self.subsample == 0 || !(0.1..=0.9).contains(&self.train_fraction) {
            return Err(DataError::Setting {
                field: "subsample/train_fraction",
                reason: format!(
                    "{} / {}; need ≥ 1 / 0.1..=0.9",
                    self.subsample, self.train_fraction
                ),
            });
        }
        let u: Vec<f64> = u.iter().step_by(self.subsample).copied().collect();
        let y: Vec<f64> = y.iter().step_by(self.subsample).copied().collect();
        check_excitation("input", &u, 40)?;
        check_signal("output", &y, 40)?;
        let train = (self.train_fraction * u.len() as f64) as usize;
        let pi = PrandtlIshlinskii::fit(&u[..train], &y[..train], self.operators)?;
        let x = pi.output(&u);
        let fit_net = |initial: &Initial, label: &str| {
            BpNetwork::fit(
                &x[..train],
                &u[..train],
                &y[..train],
                self.hidden,
                initial,
                &self.lm,
                &progress::bar(0, label),
            )
        };
        let bp = fit_net(
            &Initial::Random {
                range: 0.5,
                seed: self.seed,
            },
            "BP (LM)",
        )?;
        let ga_bp = fit_net(
            &Initial::Ga {
                ga: self.ga.clone(),
                range: 3.0,
            },
            "GA-BP",
        )?;
        let held = |v: &[f64]| FitMetrics::new(&y[train..], &v[train..]);
        let mut scores = vec![Scores {
            model: "PI".into(),
            holdout: held(&x),
            holdout_free_run: held(&x),
        }];
        let mut runs = vec![x.clone()];
        for (name, net) in [("BP", &bp), ("GA-BP", &ga_bp)] {
            let one_step = net.network.predict(&x, &u, &y);
            let free = net.network.simulate(&x, &u, y[0]);
            scores.push(Scores {
                model: name.into(),
                holdout: held(&one_step),
                holdout_free_run: held(&free),
            });
            runs.push(free);
        }
        Ok(StudyResult {
            pi,
            bp,
            ga_bp,
            scores,
            samples: (train, u.len() - train),
            curves: (u, y, runs),
        })
    }
}

impl StudyResult {
    /// The metrics table, one row per model, output unit `unit`.
    pub fn table(&self, unit: &str) -> String {
        let mut out = format!(
            "held-out samples: {} (trained on {}); RMSE and MAE in {unit}; \
             networks one step ahead, then in free run\n\
             {:<8}{:>10}{:>12}{:>12}{:>12}{:>12}{:>12}\n",
            self.samples.1,
            self.samples.0,
            "model",
            "RE %",
            "RMSE",
            "MAE",
            "free RE %",
            "free RMSE",
            "free MAE",
        );
        for s in &self.scores {
            out.push_str(&format!(
                "{:<8}{:>10.4}{:>12.4}{:>12.4}{:>12.4}{:>12.4}{:>12.4}\n",
                s.model,
                s.holdout.re_pct,
                s.holdout.rmse,
                s.holdout.mae,
                s.holdout_free_run.re_pct,
                s.holdout_free_run.rmse,
                s.holdout_free_run.mae
            ));
        }
        out
    }
}
