//! The statistics over runs that the study's table and its figures share.
use serde::Serialize;

use super::results::RunRecord;

#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct MeanStd {
    pub mean: f64,
    /// Sample standard deviation over seeds (0 for one seed).
    pub std: f64,
}

pub(crate) fn mean_std(xs: &[f64]) -> Option<MeanStd> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 { xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    Some(MeanStd { mean, std: var.sqrt() })
}

/// (step, mean, std) of one algorithm's score on one dataset, over the seeds evaluated at that step.
pub(crate) type MeanPoint = (f64, f64, f64);

pub(crate) fn mean_curve(runs: &[&RunRecord]) -> Vec<MeanPoint> {
    let mut steps: Vec<u64> = runs.iter().flat_map(|r| r.evaluations.iter().map(|e| e.step)).collect();
    steps.sort_unstable();
    steps.dedup();
    steps
        .into_iter()
        .map(|s| {
            let xs: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.evaluations.iter().find(|e| e.step == s))
                .map(|e| e.normalized_score)
                .collect();
            let m = mean_std(&xs).expect("a step some run was evaluated at");
            (s as f64, m.mean, m.std)
        })
        .collect()
}

/// Each value once, in the order first seen.
pub(crate) fn distinct<'a>(xs: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for x in xs {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}
