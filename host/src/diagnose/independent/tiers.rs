//! The figures of one validation tier, the same for the seed-plant suite and the independent
//! tier: top-1 and top-3 accuracy, the confusion matrix, false attribution on clean records,
//! the hit rate of confident verdicts, the confidence on wrong verdicts, and the calibration
//! error of the confidence cross-validated leave-one-plant-out (the map fitted on the other
//! plants' cases judges each plant's), with a reliability diagram.

use super::IndependentResult;
use crate::diagnose::calibration::Table;
use crate::diagnose::suite::{
    calibration_bins, confusion_text, names_an_effect, CalibrationBin, SuiteSummary,
};
use crate::plot::{render_svg, Curve, Panel, PALETTE};
use serde::Serialize;
use std::collections::BTreeMap;

/// The schema name of `diagnose-suite --json`.
pub const SCHEMA: &str = "plantlab.diagnose_tiers/1";

/// Confidence above which a verdict counts as confident.
pub const CONFIDENT: f64 = 0.9;

/// One scored case, whichever tier it comes from.
#[derive(Debug, Clone)]
pub struct Scored {
    /// The machine.
    pub plant: String,
    /// The truth's contract name.
    pub truth: String,
    /// The verdict scored against (the truth, or `none` without a held-out trace).
    pub expected: String,
    /// The verdict.
    pub verdict: String,
    /// The first three candidates.
    pub top3: Vec<String>,
    /// Calibrated confidence (0–1), as the diagnosis reports it.
    pub confidence: f64,
    /// Raw confidence (0–1).
    pub raw_confidence: f64,
}

impl Scored {
    fn hit(&self) -> bool {
        self.verdict == self.expected
    }
}

/// The seed-plant suite's single-effect cases as scored rows.
pub fn seed_rows(s: &SuiteSummary) -> Vec<Scored> {
    s.results
        .iter()
        .filter(|r| r.case.second.is_none())
        .map(|r| Scored {
            plant: r.case.plant.into(),
            truth: r.case.truth.clone(),
            expected: r.expected.clone(),
            verdict: r.verdict.clone(),
            top3: r.top3.clone(),
            confidence: r.confidence,
            raw_confidence: r.raw_confidence,
        })
        .collect()
}

/// The independent tier's results as scored rows.
pub fn independent_rows(results: &[IndependentResult]) -> Vec<Scored> {
    results
        .iter()
        .map(|r| Scored {
            plant: r.case.plant.into(),
            truth: r.case.truth_name.into(),
            expected: r.case.expected.into(),
            verdict: r.verdict.clone(),
            top3: r.top3.clone(),
            confidence: r.confidence,
            raw_confidence: r.raw_confidence,
        })
        .collect()
}

/// The figures of one tier.
#[derive(Debug, Clone, Serialize)]
pub struct TierSummary {
    /// `seed` or `independent`.
    pub tier: String,
    /// Cases judged.
    pub cases: usize,
    /// Cases whose truth leaves no trace on the held-out output (they expect `none`).
    pub relabelled_none: usize,
    /// Share whose verdict is the expected one.
    pub top1: f64,
    /// Share whose expected verdict is the verdict or among the first three candidates.
    pub top3: f64,
    /// Clean cases (truth `none`).
    pub clean_cases: usize,
    /// Share of clean cases whose verdict names an effect.
    pub false_attribution_clean: f64,
    /// Verdicts with confidence above [`CONFIDENT`].
    pub confident_cases: usize,
    /// Their hit rate (`None`: no such verdict).
    pub confident_hit_rate: Option<f64>,
    /// Mean confidence of the wrong verdicts (`None`: none wrong).
    pub wrong_mean_confidence: Option<f64>,
    /// Expected calibration error of the confidence calibrated leave-one-plant-out.
    pub calibration_error_lopo: f64,
    /// The same of the confidence as the diagnosis reports it.
    pub calibration_error_reported: f64,
    /// Bins of the leave-one-plant-out calibrated confidence.
    pub calibration: Vec<CalibrationBin>,
    /// `confusion[truth][verdict]` = cases (truth marked when it expects `none`).
    pub confusion: BTreeMap<String, BTreeMap<String, usize>>,
    /// Wall time of the tier, s.
    pub wall_s: f64,
}

/// The figures of `rows`, a tier named `tier` run in `wall_s` seconds.
pub fn summarise_tier(tier: &str, rows: &[Scored], wall_s: f64) -> TierSummary {
    let share = |set: &[&Scored], f: &dyn Fn(&Scored) -> bool| {
        set.iter().filter(|r| f(r)).count() as f64 / set.len().max(1) as f64
    };
    let all: Vec<&Scored> = rows.iter().collect();
    let clean: Vec<&Scored> = rows.iter().filter(|r| r.truth == "none").collect();
    let confident: Vec<&Scored> = rows.iter().filter(|r| r.confidence > CONFIDENT).collect();
    let wrong: Vec<f64> = rows
        .iter()
        .filter(|r| !r.hit())
        .map(|r| r.confidence)
        .collect();
    let mut confusion: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for r in rows {
        let label = if r.expected == r.truth {
            r.truth.clone()
        } else {
            format!("{} (no held-out trace)", r.truth)
        };
        *confusion
            .entry(label)
            .or_default()
            .entry(r.verdict.clone())
            .or_default() += 1;
    }
    let plants: Vec<&str> = {
        let mut p: Vec<&str> = rows.iter().map(|r| r.plant.as_str()).collect();
        p.sort_unstable();
        p.dedup();
        p
    };
    // Each plant's cases judged by the map fitted on the other plants' cases.
    let lopo: Vec<(f64, bool)> = plants
        .iter()
        .flat_map(|&held| {
            let table = Table::fit(
                rows.iter()
                    .filter(|r| r.plant != held)
                    .map(|r| (r.verdict.as_str(), r.raw_confidence, r.hit())),
            );
            rows.iter()
                .filter(move |r| r.plant == held)
                .map(move |r| (table.confidence(&r.verdict, r.raw_confidence), r.hit()))
        })
        .collect();
    let (calibration_error_lopo, calibration) = calibration_bins(&lopo);
    let reported: Vec<(f64, bool)> = rows.iter().map(|r| (r.confidence, r.hit())).collect();
    TierSummary {
        tier: tier.into(),
        cases: rows.len(),
        relabelled_none: rows.iter().filter(|r| r.expected != r.truth).count(),
        top1: share(&all, &|r| r.hit()),
        top3: share(&all, &|r| r.hit() || r.top3.contains(&r.expected)),
        clean_cases: clean.len(),
        false_attribution_clean: share(&clean, &|r| names_an_effect(&r.verdict)),
        confident_cases: confident.len(),
        confident_hit_rate: (!confident.is_empty()).then(|| share(&confident, &|r| r.hit())),
        wrong_mean_confidence: (!wrong.is_empty())
            .then(|| wrong.iter().sum::<f64>() / wrong.len() as f64),
        calibration_error_lopo,
        calibration_error_reported: calibration_bins(&reported).0,
        calibration,
        confusion,
        wall_s,
    }
}

/// The tier's figures as text: a header, the confusion matrix and one line per figure.
pub fn tier_lines(s: &TierSummary) -> String {
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    let mut out = format!(
        "== tier {}: {} cases, {:.1} s ({} expect `none`: their truth leaves no held-out trace above the noise)\n",
        s.tier, s.cases, s.wall_s, s.relabelled_none
    );
    out.push_str(&confusion_text(&s.confusion));
    out.push_str(&format!("[{}] top-1 accuracy: {}\n", s.tier, pct(s.top1)));
    out.push_str(&format!("[{}] top-3 accuracy: {}\n", s.tier, pct(s.top3)));
    out.push_str(&format!(
        "[{}] false attribution on clean records: {} of {}\n",
        s.tier,
        pct(s.false_attribution_clean),
        s.clean_cases
    ));
    match s.confident_hit_rate {
        Some(h) => out.push_str(&format!(
            "[{}] hit rate of verdicts with confidence above {CONFIDENT}: {} of {}\n",
            s.tier,
            pct(h),
            s.confident_cases
        )),
        None => out.push_str(&format!(
            "[{}] no verdict with confidence above {CONFIDENT}\n",
            s.tier
        )),
    }
    if let Some(c) = s.wrong_mean_confidence {
        out.push_str(&format!(
            "[{}] mean confidence of wrong verdicts: {c:.2}\n",
            s.tier
        ));
    }
    out.push_str(&format!(
        "[{}] calibration error (ECE), calibrated leave-one-plant-out: {:.3} (confidence as reported: {:.3})\n",
        s.tier, s.calibration_error_lopo, s.calibration_error_reported
    ));
    out
}

/// A reliability diagram of `tiers`: observed hit rate against mean confidence per bin of the
/// leave-one-plant-out calibrated confidence, beside the diagonal of perfect calibration.
pub fn reliability_svg(tiers: &[TierSummary]) -> anyhow::Result<String> {
    let mut curves = vec![Curve {
        label: "perfect calibration".into(),
        color: PALETTE[0],
        points: vec![(0.0, 0.0), (1.0, 1.0)],
    }];
    for (i, s) in tiers.iter().enumerate() {
        curves.push(Curve {
            label: format!("{} tier (ECE {:.3})", s.tier, s.calibration_error_lopo),
            color: PALETTE[1 + i % (PALETTE.len() - 1)],
            points: s
                .calibration
                .iter()
                .filter(|b| b.cases > 0)
                .map(|b| (b.mean_confidence, b.hit_rate))
                .collect(),
        });
    }
    render_svg(
        "diagnose-suite: reliability of the confidence (calibrated leave-one-plant-out)",
        &[Panel {
            title: "hit rate per confidence bin".into(),
            x_label: "mean confidence".into(),
            y_label: "observed hit rate".into(),
            curves,
        }],
    )
}
