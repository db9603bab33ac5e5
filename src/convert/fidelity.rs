//! How well relabelled rewards match the simulator's: for hardware-style logs of simulated
//! episodes, each converted step is paired with the same step of the simulated dataset, and per
//! reward term (and the total) we report the Pearson correlation, the bias (mean relabelled −
//! true) and the mean absolute error. A term that is constant on either side has no correlation
//! (reported as null). `write_plot` draws relabelled against true total reward (left) and both
//! over time for the first paired episode (right).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use cassette_data::dataset::Episode;
use cassette_data::error::{Error, Result};
use cassette_sim::reward::TERM_NAMES;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TermFidelity {
    /// Pearson r; None when either side is constant.
    pub correlation: Option<f64>,
    pub bias: f64,
    pub mae: f64,
    pub true_mean: f64,
    pub relabelled_mean: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Fidelity {
    /// The simulated dataset compared against.
    pub truth: PathBuf,
    pub episodes: usize,
    pub steps: usize,
    /// Converted episodes with no counterpart in the truth dataset.
    pub unpaired_episodes: usize,
    pub total: TermFidelity,
    /// One entry per reward term, by name.
    pub terms: BTreeMap<String, TermFidelity>,
    pub plot: Option<PathBuf>,
}

/// Collects (relabelled, true) pairs episode by episode.
#[derive(Debug, Default)]
pub struct FidelityAccum {
    total: (Vec<f64>, Vec<f64>),
    terms: Vec<(Vec<f64>, Vec<f64>)>,
    first: Option<(Vec<f64>, Vec<f64>)>,
    episodes: usize,
    pub unpaired: usize,
}

impl FidelityAccum {
    pub fn new() -> Self {
        FidelityAccum { terms: vec![(Vec::new(), Vec::new()); TERM_NAMES.len()], ..Default::default() }
    }

    /// Pairs `relabelled` with `truth` from the truth's step `offset` on (steps beyond either
    /// episode's end are left out).
    pub fn add(&mut self, relabelled: &Episode, truth: &Episode, offset: usize) {
        let n = relabelled.len().min(truth.len().saturating_sub(offset));
        if n == 0 {
            self.unpaired += 1;
            return;
        }
        self.episodes += 1;
        let r = |v: &[f32], i: usize| v[i] as f64;
        for i in 0..n {
            self.total.0.push(r(&relabelled.rewards, i));
            self.total.1.push(r(&truth.rewards, offset + i));
            for (k, (a, b)) in self.terms.iter_mut().enumerate() {
                a.push(r(&relabelled.reward_terms[k], i));
                b.push(r(&truth.reward_terms[k], offset + i));
            }
        }
        if self.first.is_none() {
            let a = relabelled.rewards[..n].iter().map(|&x| x as f64).collect();
            let b = truth.rewards[offset..offset + n].iter().map(|&x| x as f64).collect();
            self.first = Some((a, b));
        }
    }

    pub fn finish(self, truth: &Path, plot: Option<&Path>) -> Result<Fidelity> {
        let plot = match (plot, self.total.0.is_empty()) {
            (Some(p), false) => {
                write_plot(p, &self.total, self.first.as_ref().expect("non-empty"))?;
                Some(p.to_path_buf())
            }
            _ => None,
        };
        Ok(Fidelity {
            truth: truth.to_path_buf(),
            episodes: self.episodes,
            steps: self.total.0.len(),
            unpaired_episodes: self.unpaired,
            total: term(&self.total.0, &self.total.1),
            terms: TERM_NAMES.iter().zip(&self.terms).map(|(n, (a, b))| (n.to_string(), term(a, b))).collect(),
            plot,
        })
    }
}

fn term(a: &[f64], b: &[f64]) -> TermFidelity {
    let n = a.len().max(1) as f64;
    TermFidelity {
        correlation: correlation(a, b),
        bias: a.iter().zip(b).map(|(x, y)| x - y).sum::<f64>() / n,
        mae: a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / n,
        true_mean: b.iter().sum::<f64>() / n,
        relabelled_mean: a.iter().sum::<f64>() / n,
    }
}

/// Pearson correlation, or None for fewer than two points or a constant side.
pub fn correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() < 2 || a.len() != b.len() {
        return None;
    }
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        cov += (x - ma) * (y - mb);
        va += (x - ma).powi(2);
        vb += (y - mb).powi(2);
    }
    (va > 1e-18 && vb > 1e-18).then(|| cov / (va * vb).sqrt())
}

/// Left: relabelled (y) against true (x) total reward with the y = x line. Right: true (blue)
/// and relabelled (red) total reward over the first paired episode.
fn write_plot(path: &Path, total: &(Vec<f64>, Vec<f64>), first: &(Vec<f64>, Vec<f64>)) -> Result<()> {
    cassette_data::plot::write_png(path, (1000, 450), |rgb| draw_plot(rgb, path, total, first))
}

fn draw_plot(rgb: &mut [u8], path: &Path, total: &(Vec<f64>, Vec<f64>), first: &(Vec<f64>, Vec<f64>)) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: String| Error::invalid(path, "plot", e);
    let root = BitMapBackend::with_buffer(rgb, (1000, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (left, right) = root.split_horizontally(450);
    let range = |v: &[f64]| {
        let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
        if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) }
    };
    let all: Vec<f64> = total.0.iter().chain(&total.1).copied().collect();
    let (lo, hi) = range(&all);
    // Axes and captions need a font; without one the plot is still drawn, unlabelled.
    let text = cassette_data::plot::ensure_font().is_ok();
    let labels = if text { 40 } else { 0 };
    let left = left.margin(10, 10, 10, 10);
    let mut chart = ChartBuilder::on(&left);
    if text {
        chart.caption("relabelled vs true total reward", ("sans-serif", 18));
    }
    let mut chart = chart
        .x_label_area_size(labels)
        .y_label_area_size(labels)
        .build_cartesian_2d(lo..hi, lo..hi)
        .map_err(|e| err(e.to_string()))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("true reward")
            .y_desc("relabelled reward")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    chart
        .draw_series(std::iter::once(PathElement::new(vec![(lo, lo), (hi, hi)], BLACK.stroke_width(1))))
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(total.1.iter().zip(&total.0).map(|(&x, &y)| Circle::new((x, y), 2, BLUE.mix(0.4).filled())))
        .map_err(|e| err(e.to_string()))?;
    let (lo, hi) = range(&first.0.iter().chain(&first.1).copied().collect::<Vec<_>>());
    let n = first.0.len().max(2) as f64;
    let right = right.margin(10, 10, 10, 10);
    let mut chart = ChartBuilder::on(&right);
    if text {
        chart.caption("first episode: true (blue), relabelled (red)", ("sans-serif", 18));
    }
    let mut chart = chart
        .x_label_area_size(labels)
        .y_label_area_size(labels)
        .build_cartesian_2d(0.0..n, lo..hi)
        .map_err(|e| err(e.to_string()))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("control step")
            .y_desc("reward")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    chart
        .draw_series(std::iter::once(PathElement::new(
            first.1.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect::<Vec<_>>(),
            BLUE.stroke_width(2),
        )))
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            first.0.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect::<Vec<_>>(),
            RED.stroke_width(2),
        )))
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlation_bias_and_mae() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [1.5, 2.5, 3.5, 4.5];
        let t = term(&a, &b);
        assert!((t.correlation.unwrap() - 1.0).abs() < 1e-12);
        assert!((t.bias + 0.5).abs() < 1e-12 && (t.mae - 0.5).abs() < 1e-12);
        assert_eq!(correlation(&[1.0, 1.0], &[0.0, 1.0]), None);
    }
}
