//! Input–output records for the diagnosis: read from CSV (`t`, `u`, `y`), checked, split in time.

use crate::table::{Table, TableError};
use std::path::{Path, PathBuf};

/// Fewest samples a training or held-out part may have.
pub const MIN_PART_SAMPLES: usize = 64;

/// What is wrong with a record.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file itself (unreadable, ragged, non-numeric, missing column).
    #[error(transparent)]
    Table(#[from] TableError),
    /// The input or the output never changes: no excitation, or nothing measured.
    #[error(
        "{path}: column `{name}` is constant ({value}): a record the diagnosis can use needs an \
         input that varies and an output that responds"
    )]
    Constant {
        /// The file.
        path: PathBuf,
        /// `u` or `y`.
        name: &'static str,
        /// Its only value.
        value: f64,
    },
    /// Too few samples for a training and a held-out part.
    #[error("{what}: {samples} samples, at least {needed} needed for the split")]
    TooShort {
        /// The record or part.
        what: String,
        /// Samples it has.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// A training share outside [`TRAIN_FRACTIONS`].
    #[error("--train-fraction {0}: the training share of a split in time is 0.2..=0.8")]
    TrainFraction(f64),
    /// The sample periods of two records differ.
    #[error("{what}: sample period {found_s} s, the other record has {expected_s} s")]
    PeriodMismatch {
        /// The record.
        what: String,
        /// Its period, s.
        found_s: f64,
        /// The period expected, s.
        expected_s: f64,
    },
}

/// A uniformly sampled single-input single-output record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where it comes from (file, or a description), for messages.
    pub name: String,
    /// Sample period, s.
    pub dt_s: f64,
    /// Input samples (the unit of the data).
    pub u: Vec<f64>,
    /// Output samples (the unit of the data).
    pub y: Vec<f64>,
    /// Time of the first sample, s.
    pub t0_s: f64,
}

impl Record {
    /// A record from samples; `name` appears in messages.
    pub fn new(name: &str, dt_s: f64, u: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            name: name.into(),
            dt_s,
            u,
            y,
            t0_s: 0.0,
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// Samples `range` as a record of their own (time origin kept).
    pub fn slice(&self, range: std::ops::Range<usize>) -> Record {
        Record {
            name: self.name.clone(),
            dt_s: self.dt_s,
            t0_s: self.t0_s + range.start as f64 * self.dt_s,
            u: self.u[range.clone()].to_vec(),
            y: self.y[range].to_vec(),
        }
    }

    /// This record followed by `next` (the samples of both, in turn; time origin of this one).
    pub fn followed_by(&self, next: &Record) -> Record {
        Record {
            name: next.name.clone(),
            dt_s: self.dt_s,
            t0_s: self.t0_s,
            u: self.u.iter().chain(&next.u).copied().collect(),
            y: self.y.iter().chain(&next.y).copied().collect(),
        }
    }

    /// Block means over `m` samples each (an anti-alias decimation to the period `m·dt_s`); a
    /// last partial block is dropped.
    pub fn block_means(&self, m: usize) -> Record {
        let m = m.max(1);
        let mean = |x: &[f64]| -> Vec<f64> {
            x.chunks_exact(m)
                .map(|c| c.iter().sum::<f64>() / m as f64)
                .collect()
        };
        Record {
            name: self.name.clone(),
            dt_s: self.dt_s * m as f64,
            u: mean(&self.u),
            y: mean(&self.y),
            t0_s: self.t0_s,
        }
    }

    /// Read a CSV with columns `t` (s), `u` and `y` (or `u0`, `y0`: the first channel); with
    /// `channel = Some(i)`, the columns `u{i}` and `y{i}` of a multi-channel record (`y{i}` and
    /// the only input of a single-input one).
    pub fn read(path: &Path, channel: Option<usize>) -> Result<Record, DataError> {
        let table = Table::read(path)?;
        let (t, dt_s) = table.uniform_time_column("t")?;
        let (u, y) = match channel {
            Some(i) => (
                // A single-input record drives every output channel.
                table
                    .column(&format!("u{i}"))
                    .or_else(|e| only_input(&table).ok_or(e))?,
                table.column(&format!("y{i}"))?,
            ),
            None => {
                let pick = |a: &str, b: &str| table.column(a).or_else(|_| table.column(b));
                (
                    pick("u", "u0").map_err(|_| missing(&table, "u"))?,
                    pick("y", "y0").map_err(|_| missing(&table, "y"))?,
                )
            }
        };
        if t.len() < 2 * MIN_PART_SAMPLES {
            return Err(DataError::TooShort {
                what: path.display().to_string(),
                samples: t.len(),
                needed: 2 * MIN_PART_SAMPLES,
            });
        }
        for (name, column) in [("u", u), ("y", y)] {
            if column.iter().all(|&v| v == column[0]) {
                return Err(DataError::Constant {
                    path: path.to_owned(),
                    name,
                    value: column[0],
                });
            }
        }
        Ok(Record {
            name: path.display().to_string(),
            dt_s,
            u: u.to_vec(),
            y: y.to_vec(),
            t0_s: t[0],
        })
    }
}

/// The input column of a record that has exactly one (`u` or `u0`).
fn only_input(table: &Table) -> Option<&[f64]> {
    let is_input = |n: &str| {
        n == "u"
            || n.strip_prefix('u')
                .is_some_and(|d| d.parse::<usize>().is_ok())
    };
    let mut inputs = table.names.iter().filter(|n| is_input(n));
    match (inputs.next(), inputs.next()) {
        (Some(name), None) => table.column(name).ok(),
        _ => None,
    }
}

fn missing(table: &Table, name: &str) -> DataError {
    DataError::Table(TableError::MissingColumn {
        path: table.path.clone(),
        name: name.into(),
        available: table.names.join(","),
    })
}

/// Training and held-out parts, and where the split was made.
#[derive(Debug, Clone)]
pub struct Split {
    /// The part models are fitted on.
    pub train: Record,
    /// The part all judgements are made on.
    pub holdout: Record,
    /// For a split in time, the samples just before the holdout (the training part): a free run
    /// goes through them to reach the holdout in the machine's state, rather than starting it
    /// from rest at noisy measured outputs. They are never scored.
    pub lead: Option<Record>,
    /// Where the holdout comes from, in words.
    pub description: String,
}

/// Fraction of a single record kept for training when no held-out file is given, by default.
pub const TRAIN_FRACTION: f64 = 0.7;
/// The training fractions a split in time may use: each part keeps a fifth of the record.
pub const TRAIN_FRACTIONS: std::ops::RangeInclusive<f64> = 0.2..=0.8;

/// Split `real` in time (first 70 % train, rest held out), or pair it with `holdout`.
pub fn split(real: Record, holdout: Option<Record>) -> Result<Split, DataError> {
    split_at_fraction(real, holdout, TRAIN_FRACTION)
}

/// [`split`], a split in time keeping `train_fraction` of `real` for training (refused outside
/// [`TRAIN_FRACTIONS`]).
pub fn split_at_fraction(
    real: Record,
    holdout: Option<Record>,
    train_fraction: f64,
) -> Result<Split, DataError> {
    if !TRAIN_FRACTIONS.contains(&train_fraction) {
        return Err(DataError::TrainFraction(train_fraction));
    }
    match holdout {
        Some(h) => {
            if ((h.dt_s - real.dt_s) / real.dt_s).abs() > 1e-3 {
                return Err(DataError::PeriodMismatch {
                    what: h.name.clone(),
                    found_s: h.dt_s,
                    expected_s: real.dt_s,
                });
            }
            for r in [&real, &h] {
                if r.len() < MIN_PART_SAMPLES {
                    return Err(DataError::TooShort {
                        what: r.name.clone(),
                        samples: r.len(),
                        needed: MIN_PART_SAMPLES,
                    });
                }
            }
            let description = format!("trained on {}, held out: {}", real.name, h.name);
            Ok(Split {
                train: real,
                holdout: h,
                lead: None,
                description,
            })
        }
        None => {
            let n = real.len();
            let cut = (n as f64 * train_fraction).round() as usize;
            if cut < MIN_PART_SAMPLES || n - cut < MIN_PART_SAMPLES {
                return Err(DataError::TooShort {
                    what: real.name.clone(),
                    samples: n,
                    needed: (MIN_PART_SAMPLES as f64 / (1.0 - train_fraction).min(train_fraction))
                        .ceil() as usize,
                });
            }
            let t_cut = real.t0_s + cut as f64 * real.dt_s;
            Ok(Split {
                description: format!(
                    "{} split in time at t = {t_cut:.6} s (sample {cut}): first {:.0} % trains, the rest is held out",
                    real.name,
                    train_fraction * 100.0
                ),
                train: real.slice(0..cut),
                holdout: real.slice(cut..n),
                lead: Some(real.slice(0..cut)),
            })
        }
    }
}
