//! Learning-curve PNGs: normalised evaluation score against updates (top) and each run's training
//! loss on a log scale (bottom), one colour per algorithm.
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// One algorithm's curves: (update, value) points.
pub struct Curve {
    pub name: String,
    pub score: Vec<(f64, f64)>,
    /// The loss that tells whether it learns: BC's MSE, the critics' TD error otherwise.
    pub loss_name: &'static str,
    pub loss: Vec<(f64, f64)>,
}

const COLORS: [RGBColor; 4] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189)];

/// Where the text font comes from: $CASSETTE_FONT, else Debian's DejaVu Sans (fonts-dejavu-core,
/// which `make deps` installs).
fn font_path() -> PathBuf {
    std::env::var_os("CASSETTE_FONT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"))
}

/// Registers the plot font once; the error says how to get one.
pub(crate) fn ensure_font() -> std::result::Result<(), String> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = font_path();
        let bytes = std::fs::read(&path).map_err(|e| format!("no font at {} ({e}); set CASSETTE_FONT to a .ttf file or run `make deps`", path.display()))?;
        // plotters keeps fonts for the life of the process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{} is not a TrueType/OpenType font", path.display()))
    })
    .clone()
}

/// Draws `curves` into `path` (PNG), through a temporary file and a rename (`output`).
pub fn write_curves(path: &Path, title: &str, score_axis: &str, target_score: Option<f64>, curves: &[Curve]) -> Result<()> {
    let err = |e: String| Error::invalid(path, "png", e);
    ensure_font().map_err(err)?;
    crate::output::write_png(path, |tmp| draw(tmp, title, score_axis, target_score, curves).map_err(|e| err(e.to_string())))
}

fn draw(path: &Path, title: &str, score_axis: &str, target_score: Option<f64>, curves: &[Curve]) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (900, 720)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let (top, bottom) = root.split_vertically(440);
    let max_step = curves.iter().flat_map(|c| c.score.iter().chain(&c.loss)).map(|p| p.0).fold(1.0, f64::max);

    let scores = curves.iter().flat_map(|c| c.score.iter().map(|p| p.1));
    let (lo, hi) = scores.fold((0.0f64, 100.0f64), |(lo, hi), s| (lo.min(s), hi.max(s)));
    let mut chart = ChartBuilder::on(&top)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..max_step, (lo - 5.0)..(hi + 5.0))?;
    chart.configure_mesh().x_desc("updates").y_desc(score_axis).label_style(("sans-serif", 14)).draw()?;
    if let Some(t) = target_score {
        chart.draw_series(LineSeries::new([(0.0, t), (max_step, t)], BLACK.mix(0.4)))?;
    }
    for (i, c) in curves.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(c.score.iter().copied(), color.stroke_width(2)))?
            .label(c.name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
        chart.draw_series(c.score.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.9)).label_font(("sans-serif", 14)).draw()?;

    let losses = curves.iter().flat_map(|c| c.loss.iter().map(|p| p.1)).filter(|v| *v > 0.0 && v.is_finite());
    let (llo, lhi) = losses.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (llo, lhi) = if llo.is_finite() && lhi > 0.0 { (llo * 0.8, lhi * 1.25) } else { (1e-3, 1.0) };
    let mut chart = ChartBuilder::on(&bottom)
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..max_step, (llo..lhi).log_scale())?;
    chart.configure_mesh().x_desc("updates").y_desc("training loss").label_style(("sans-serif", 14)).draw()?;
    for (i, c) in curves.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let pts = c.loss.iter().copied().filter(|p| p.1 > 0.0 && p.1.is_finite());
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(1)))?
            .label(format!("{} ({})", c.name, c.loss_name))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().border_style(BLACK).background_style(WHITE.mix(0.9)).label_font(("sans-serif", 13)).draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let c = Curve {
            name: "bc".into(),
            score: vec![(0.0, 3.0), (500.0, 60.0), (1000.0, 90.0)],
            loss_name: "BC loss",
            loss: vec![(100.0, 0.5), (1000.0, 0.01)],
        };
        write_curves(&path, "test", "normalised score", Some(50.0), &[c]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 5000, "a real plot, not an empty image");
        assert!(!dir.path().join("curve.tmp.png").exists());
    }
}
