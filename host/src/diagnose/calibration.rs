//! The verdict's confidence, calibrated on the validation suite: the raw confidence (separation
//! from the runner-up, share of the flexible bound, distance from the noise floor) is mapped,
//! per kind of verdict and raw-confidence bin, to the hit rate the suite observed there.
//! `plantlab diagnose-suite` prints the table it measures (fitted on all its cases) and judges
//! the map cross-validated: fitted on the random-step cases, applied to the multisine ones, and
//! the other way round.

use serde::Serialize;

/// Kinds of verdict the map tells apart: a named effect, `none`, `unknown`,
/// `parameter_mismatch`.
pub const KINDS: usize = 4;
/// Bins of the raw confidence over [0, 1].
pub const BINS: usize = 5;

/// Hit rate per verdict kind (rows: effect, none, unknown, parameter_mismatch) and raw-confidence
/// bin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Table(pub [[f64; BINS]; KINDS]);

/// The table measured by the full suite (`cargo run --release -- diagnose-suite`, 198 cases,
/// 2026-12-18; its "calibration table" line).
pub const SUITE: Table = Table([
    [0.951, 0.967, 0.964, 0.905, 0.962],
    [0.913, 0.609, 0.913, 0.913, 0.992],
    [0.500, 0.500, 0.500, 0.500, 0.500],
    [0.947, 0.947, 0.993, 0.947, 0.982],
]);

/// The kind of a verdict (row of a [`Table`]).
fn kind(verdict: &str) -> usize {
    match verdict {
        "none" => 1,
        "unknown" => 2,
        "parameter_mismatch" => 3,
        _ => 0,
    }
}

/// The bin of a confidence (column of a [`Table`]): `[i/BINS, (i+1)/BINS)`, 1 in the last.
pub fn bin(raw: f64) -> usize {
    ((raw.clamp(0.0, 1.0) * BINS as f64) as usize).min(BINS - 1)
}

impl Table {
    /// The calibrated confidence of `verdict` at raw confidence `raw`.
    pub fn confidence(&self, verdict: &str, raw: f64) -> f64 {
        self.0[kind(verdict)][bin(raw)]
    }

    /// The table of observed hit rates of `cases` (verdict, raw confidence, hit), each cell
    /// smoothed as (hits + 1)/(cases + 2) towards its row's rate (an empty row: one half).
    pub fn fit<'a>(cases: impl IntoIterator<Item = (&'a str, f64, bool)>) -> Table {
        let mut counts = [[(0usize, 0usize); BINS]; KINDS];
        for (verdict, raw, hit) in cases {
            let cell = &mut counts[kind(verdict)][bin(raw)];
            cell.0 += usize::from(hit);
            cell.1 += 1;
        }
        let mut table = [[0.5; BINS]; KINDS];
        for (row, cells) in table.iter_mut().zip(&counts) {
            let (hits, n) = cells
                .iter()
                .fold((0, 0), |(h, k), &(ch, ck)| (h + ch, k + ck));
            let row_rate = (hits as f64 + 1.0) / (n as f64 + 2.0);
            for (value, &(h, k)) in row.iter_mut().zip(cells) {
                *value = (h as f64 + row_rate * 2.0) / (k as f64 + 2.0);
            }
        }
        Table(table)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fitted_table_gives_back_the_observed_hit_rates() {
        // 18 effect verdicts at raw 0.9, two thirds right; 8 `none` at raw 0.1, all right.
        let mut cases: Vec<(&str, f64, bool)> =
            (0..18).map(|i| ("delay", 0.9, i % 3 != 0)).collect();
        cases.extend((0..8).map(|_| ("none", 0.1, true)));
        let t = Table::fit(cases);
        let effect = t.confidence("backlash", 0.95);
        assert!((effect - 2.0 / 3.0).abs() < 0.03, "{effect}");
        assert!(t.confidence("none", 0.05) > 0.85);
        // An empty cell falls back to its row's rate, an empty row to one half.
        assert!((t.confidence("delay", 0.1) - t.confidence("creep", 0.3)).abs() < 1e-12);
        assert_eq!(t.confidence("unknown", 0.5), 0.5);
    }
}
