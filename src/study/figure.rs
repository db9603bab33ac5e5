//! The study's figures in the seed's layout: one PNG per figure (maze2d, gym-mujoco, cassie…),
//! one panel per dataset, rows by environment and columns by quality; in each panel every
//! algorithm's mean normalised score over seeds against updates, with a band of ± one std.
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::build::Ready;
use super::results::RunRecord;
use super::stats::{MeanPoint, mean_curve};
use cassette_data::error::{Error, Result};
use cassette_data::plot::PALETTE;

const PANEL: (u32, u32) = (360, 260);
/// The paper's three learners keep their colours; the others (TD3+BC at other α) take the rest.
const NAMED: [&str; 3] = ["bc", "td3", "td3bc"];

/// Every learner label of the runs in their order, with its colour.
fn learner_colors(runs: &[RunRecord]) -> Vec<(&str, RGBColor)> {
    let mut labels: Vec<&str> = Vec::new();
    for r in runs {
        if !labels.contains(&r.algo.as_str()) {
            labels.push(&r.algo);
        }
    }
    let mut more = PALETTE[NAMED.len()..].iter().cycle();
    labels
        .into_iter()
        .map(|l| (l, NAMED.iter().position(|n| *n == l).map_or_else(|| *more.next().expect("cycled"), |i| PALETTE[i])))
        .collect()
}

/// Writes `dir/FIGURE.png` for every figure the datasets name; returns the paths.
pub fn write_figures(dir: &Path, study: &str, datasets: &[Ready], runs: &[RunRecord]) -> Result<Vec<PathBuf>> {
    let mut figures: Vec<&str> = datasets.iter().map(|d| d.figure.as_str()).collect();
    figures.sort_unstable();
    figures.dedup();
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut written = Vec::new();
    for figure in figures {
        let these: Vec<&Ready> = datasets.iter().filter(|d| d.figure == figure).collect();
        let path = dir.join(format!("{figure}.png"));
        let err = |e: String| Error::invalid(&path, "png", e);
        cassette_data::plot::ensure_font().map_err(|e| err(e.to_string()))?;
        let rows = super::stats::distinct(these.iter().map(|d| d.row.as_str()));
        let cols = super::stats::distinct(these.iter().map(|d| d.column.as_str()));
        let size = (PANEL.0 * cols.len() as u32, PANEL.1 * rows.len() as u32 + 40);
        let title = if figure == study { study.to_string() } else { format!("{study}: {figure}") };
        cassette_data::plot::write_png(&path, size, |rgb| {
            draw(rgb, size, &title, &rows, &cols, &these, runs).map_err(|e| err(e.to_string()))
        })?;
        written.push(path);
    }
    Ok(written)
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

fn draw(
    rgb: &mut [u8],
    size: (u32, u32),
    title: &str,
    rows: &[&str],
    cols: &[&str],
    datasets: &[&Ready],
    runs: &[RunRecord],
) -> DrawResult {
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    let panels = root.split_evenly((rows.len(), cols.len()));
    // The legend goes in the first panel with curves (a partial study may have none in the first).
    let mut legend = true;
    for (k, area) in panels.iter().enumerate() {
        let (r, c) = (k / cols.len(), k % cols.len());
        if let Some(d) = datasets.iter().find(|d| d.row == rows[r] && d.column == cols[c])
            && panel(area, d, runs, legend)?
        {
            legend = false;
        }
    }
    root.present()?;
    Ok(())
}

/// Draws one dataset's panel; true if it had curves to draw.
fn panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    d: &Ready,
    runs: &[RunRecord],
    legend: bool,
) -> std::result::Result<bool, Box<dyn std::error::Error>> {
    let curves: Vec<(&str, RGBColor, Vec<MeanPoint>)> = learner_colors(runs)
        .into_iter()
        .map(|(algo, color)| {
            let these: Vec<&RunRecord> = runs.iter().filter(|r| r.dataset == d.name && r.algo == algo).collect();
            (algo, color, mean_curve(&these))
        })
        .filter(|c| !c.2.is_empty())
        .collect();
    let max_step = curves.iter().flat_map(|c| c.2.iter().map(|p| p.0)).fold(1.0, f64::max);
    let (lo, hi) = curves
        .iter()
        .flat_map(|c| c.2.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]))
        .fold((0.0f64, 100.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{} ({})", d.name, d.row), ("sans-serif", 15))
        .margin(8)
        .margin_right(24)
        .x_label_area_size(32)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..max_step, (lo - 5.0)..(hi + 5.0))?;
    chart
        .configure_mesh()
        .x_labels(4)
        .y_labels(5)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .x_desc("updates")
        .y_desc("normalised score")
        .label_style(("sans-serif", 11))
        .draw()?;
    for (algo, color, pts) in &curves {
        if pts.iter().any(|p| p.2 > 0.0) {
            let band: Vec<(f64, f64)> =
                pts.iter().map(|p| (p.0, p.1 + p.2)).chain(pts.iter().rev().map(|p| (p.0, p.1 - p.2))).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.18).filled())))?;
        }
        let color = *color;
        let s = chart.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), color.stroke_width(2)))?;
        if legend {
            s.label(*algo).legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
        }
    }
    if legend && !curves.is_empty() {
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.9))
            .label_font(("sans-serif", 11))
            .draw()?;
    }
    Ok(!curves.is_empty())
}
