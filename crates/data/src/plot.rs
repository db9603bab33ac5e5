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

/// The colours of curves in order (matplotlib's tab10 less olive), shared with the study's figures.
pub const PALETTE: [RGBColor; 9] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

/// Where the text font comes from: $CASSETTE_FONT, else Debian's DejaVu Sans (fonts-dejavu-core,
/// which `make deps` installs).
fn font_path() -> PathBuf {
    std::env::var_os("CASSETTE_FONT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"))
}

/// Why no figure can be drawn: the plot font is missing or is not a font.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FontError {
    #[error("no font at {} ({reason}); set CASSETTE_FONT to a .ttf file or run `make deps`", .path.display())]
    Missing { path: PathBuf, reason: String },
    #[error("{} is not a TrueType/OpenType font", .path.display())]
    NotAFont { path: PathBuf },
}

/// Registers the plot font once; the error says how to get one.
pub fn ensure_font() -> std::result::Result<(), FontError> {
    static FONT: OnceLock<std::result::Result<(), FontError>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = font_path();
        let bytes =
            std::fs::read(&path).map_err(|e| FontError::Missing { path: path.clone(), reason: e.to_string() })?;
        // plotters keeps fonts for the life of the process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| FontError::NotAFont { path: path.clone() })
    })
    .clone()
}

/// Draws `curves` into `path` (PNG), through a temporary file and a rename (`output`).
pub fn write_curves(
    path: &Path,
    title: &str,
    score_axis: &str,
    target_score: Option<f64>,
    curves: &[Curve],
) -> Result<()> {
    let err = |e: String| Error::invalid(path, "png", e);
    ensure_font().map_err(|e| err(e.to_string()))?;
    write_png(path, CURVES_SIZE, |rgb| {
        draw(rgb, title, score_axis, target_score, curves).map_err(|e| err(e.to_string()))
    })
}

const CURVES_SIZE: (u32, u32) = (900, 720);

/// Draws into a `size` RGB buffer with `draw` (through `BitMapBackend::with_buffer`), then writes
/// it to `path` as a PNG, atomically (`output::write_file`). cassette encodes the PNG itself (one
/// zlib stream through libdeflate): plotters' encoder would compile the `image` crate and its
/// codecs, about 95 s of a first build, for this one format.
pub fn write_png(path: &Path, size: (u32, u32), draw: impl FnOnce(&mut [u8]) -> Result<()>) -> Result<()> {
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    draw(&mut rgb)?;
    crate::output::write_file(path, &encode_png(&rgb, size))
}

/// An 8-bit RGB PNG of `rgb` (rows top to bottom), every row unfiltered.
fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Vec<u8> {
    let row = w as usize * 3;
    let mut raw = Vec::with_capacity((row + 1) * h as usize);
    for line in rgb.chunks_exact(row) {
        raw.push(0); // filter type None
        raw.extend_from_slice(line);
    }
    let mut zlib = libdeflater::Compressor::new(libdeflater::CompressionLvl::default());
    let mut idat = vec![0; zlib.zlib_compress_bound(raw.len())];
    let n = zlib.zlib_compress(&raw, &mut idat).expect("the buffer holds the bound");
    idat.truncate(n);
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8 bits, RGB, deflate, no filter set, no interlace
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    for (kind, data) in [(b"IHDR", &ihdr[..]), (b"IDAT", &idat[..]), (b"IEND", &[][..])] {
        png.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut crc = crc32fast::Hasher::new();
        crc.update(kind);
        crc.update(data);
        png.extend_from_slice(kind);
        png.extend_from_slice(data);
        png.extend_from_slice(&crc.finalize().to_be_bytes());
    }
    png
}

fn draw(
    rgb: &mut [u8],
    title: &str,
    score_axis: &str,
    target_score: Option<f64>,
    curves: &[Curve],
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::with_buffer(rgb, CURVES_SIZE).into_drawing_area();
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
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(c.score.iter().copied(), color.stroke_width(2)))?
            .label(c.name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
        chart.draw_series(c.score.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font(("sans-serif", 14))
        .draw()?;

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
        let color = PALETTE[i % PALETTE.len()];
        let pts = c.loss.iter().copied().filter(|p| p.1 > 0.0 && p.1.is_finite());
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(1)))?
            .label(format!("{} ({})", c.name, c.loss_name))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font(("sans-serif", 13))
        .draw()?;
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
        assert!(!dir.path().join("curve.png.tmp").exists());
    }

    /// Reads back what `encode_png` wrote, chunk by chunk, checking every CRC.
    fn decode(png: &[u8]) -> ((u32, u32), Vec<u8>) {
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let (mut at, mut size, mut idat, mut kinds) = (8, (0, 0), Vec::new(), Vec::new());
        while at < png.len() {
            let len = u32::from_be_bytes(png[at..at + 4].try_into().unwrap()) as usize;
            let (kind, data) = (&png[at + 4..at + 8], &png[at + 8..at + 8 + len]);
            let crc = u32::from_be_bytes(png[at + 8 + len..at + 12 + len].try_into().unwrap());
            assert_eq!(crc, crc32fast::hash(&png[at + 4..at + 8 + len]), "CRC of {}", String::from_utf8_lossy(kind));
            match kind {
                b"IHDR" => {
                    size = (
                        u32::from_be_bytes(data[..4].try_into().unwrap()),
                        u32::from_be_bytes(data[4..8].try_into().unwrap()),
                    );
                    assert_eq!(&data[8..], [8, 2, 0, 0, 0]);
                }
                b"IDAT" => idat.extend_from_slice(data),
                _ => {}
            }
            kinds.push(String::from_utf8_lossy(kind).into_owned());
            at += 12 + len;
        }
        assert_eq!(kinds, ["IHDR", "IDAT", "IEND"]);
        let row = size.0 as usize * 3 + 1;
        let mut raw = vec![0; row * size.1 as usize];
        assert_eq!(libdeflater::Decompressor::new().zlib_decompress(&idat, &mut raw).unwrap(), raw.len());
        let rgb = raw.chunks(row).flat_map(|r| {
            assert_eq!(r[0], 0, "unfiltered rows");
            r[1..].to_vec()
        });
        (size, rgb.collect())
    }

    #[test]
    fn the_png_encoder_round_trips_pixels() {
        let size = (7, 3);
        let rgb: Vec<u8> = (0..7 * 3 * 3).map(|i| (i * 37 % 251) as u8).collect();
        assert_eq!(decode(&encode_png(&rgb, size)), (size, rgb));
    }
}
