//! Drawing a [`Figure`] with `plotters`: PNG (bitmap backend) or SVG, by file extension.
//!
//! Fonts: plotters' `ab_glyph` text path with DejaVu Sans registered from bytes compiled into
//! the binary (`dejavu` crate); plotters' `ttf` feature (font-kit, system fonts) is not used.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Figure, Panel, Scale};
use crate::error::{Error, Result};

/// Colours of the series, in order (colour-blind friendly, after Okabe–Ito).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(230, 159, 0),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// Colour of shaded x ranges (defects).
const SHADE: RGBColor = RGBColor(200, 60, 60);

/// Font family name every text style uses.
const FAMILY: &str = "sans-serif";

static FONTS: Once = Once::new();

/// Registers the embedded DejaVu Sans (regular and bold) as plotters' `sans-serif` family.
/// Called by [`render`]; safe to call any number of times.
pub fn register_fonts() {
    FONTS.call_once(|| {
        // The bytes are a valid TrueType font shipped by the `dejavu` crate.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// Output format of a figure file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PNG raster image.
    Png,
    /// SVG vector image.
    Svg,
}

impl Format {
    /// The format named by a file's extension (`.png` or `.svg`, any case).
    pub fn of_path(path: &Path) -> Result<Format> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Ok(Format::Png),
            Some("svg") => Ok(Format::Svg),
            _ => Err(Error::Plot {
                path: path.to_path_buf(),
                reason: "unknown image format: give the output file the extension .png or .svg"
                    .into(),
            }),
        }
    }
}

fn plot_err(path: &Path, e: impl ToString) -> Error {
    Error::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// A sibling temporary name (hidden, keeping the extension).
fn temp_sibling(path: &Path) -> PathBuf {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!(".{name}.tmp-{}.{}", std::process::id(), {
        path.extension().unwrap_or_default().to_string_lossy()
    }))
}

/// Draws `figure` into `path` (PNG or SVG by extension), through a temporary file renamed into
/// place. The parent directory must exist.
pub fn render(figure: &Figure, path: &Path) -> Result<()> {
    register_fonts();
    let format = Format::of_path(path)?;
    if figure.panels.is_empty() {
        return Err(plot_err(path, "the figure has no panels"));
    }
    let tmp = temp_sibling(path);
    let drawn = match format {
        Format::Png => {
            let (w, h) = figure.size;
            let mut rgb = vec![0u8; w as usize * h as usize * 3];
            let drawn = {
                let root = BitMapBackend::with_buffer(&mut rgb, figure.size).into_drawing_area();
                draw_figure(&root, figure).and_then(|()| root.present().map_err(|e| e.to_string()))
            };
            drawn.and_then(|()| write_png(&tmp, &rgb, figure.size))
        }
        Format::Svg => {
            let mut text = String::new();
            let drawn = {
                let root = SVGBackend::with_string(&mut text, figure.size).into_drawing_area();
                draw_figure(&root, figure).and_then(|()| root.present().map_err(|e| e.to_string()))
            };
            drawn.and_then(|()| std::fs::write(&tmp, text).map_err(|e| e.to_string()))
        }
    };
    if let Err(e) = drawn {
        let _ = std::fs::remove_file(&tmp);
        return Err(plot_err(path, e));
    }
    std::fs::rename(&tmp, path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reduces an RGB image to at most 256 colours: exactly when it has no more, else by dropping
/// low bits of every channel (1 to 4) until it fits. Returns the palette and one index per
/// pixel, or `None` if even 4 dropped bits leave more than 256 colours.
pub fn palette_of(rgb: &[u8]) -> Option<(Vec<[u8; 3]>, Vec<u8>)> {
    for drop in 0..=4u8 {
        // Snap to the top of each step so that white stays white.
        let snap = |v: u8| v | ((1u8 << drop) - 1);
        let mut index: HashMap<[u8; 3], u8> = HashMap::new();
        let mut palette = Vec::new();
        let mut pixels = Vec::with_capacity(rgb.len() / 3);
        let fits = rgb.chunks_exact(3).all(|c| {
            let key = [snap(c[0]), snap(c[1]), snap(c[2])];
            let i = match index.get(&key) {
                Some(&i) => i,
                None if palette.len() < 256 => {
                    let i = palette.len() as u8;
                    index.insert(key, i);
                    palette.push(key);
                    i
                }
                None => return false,
            };
            pixels.push(i);
            true
        });
        if fits {
            return Some((palette, pixels));
        }
    }
    None
}

/// Writes an RGB buffer as a PNG: indexed (at most 256 colours, see [`palette_of`]) where
/// possible, else true colour; best compression.
fn write_png(path: &Path, rgb: &[u8], (w, h): (u32, u32)) -> std::result::Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| e.to_string())?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_compression(png::Compression::Best);
    enc.set_depth(png::BitDepth::Eight);
    let data = match palette_of(rgb) {
        Some((palette, pixels)) => {
            enc.set_color(png::ColorType::Indexed);
            enc.set_palette(palette.concat());
            pixels
        }
        None => {
            enc.set_color(png::ColorType::Rgb);
            rgb.to_vec()
        }
    };
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&data).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
) -> std::result::Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let area = if figure.title.is_empty() {
        root.clone()
    } else {
        root.titled(
            &figure.title,
            (FAMILY, 20).into_font().style(FontStyle::Bold),
        )
        .map_err(|e| e.to_string())?
    };
    let columns = figure.columns.max(1);
    let rows = figure.panels.len().div_ceil(columns);
    for (panel, cell) in figure.panels.iter().zip(area.split_evenly((rows, columns))) {
        draw_panel(&cell, panel)?;
    }
    Ok(())
}

/// Data range of a panel along one axis, padded; log axes use positive values only.
fn range(values: impl Iterator<Item = f64>, scale: Scale, pad: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (scale == Scale::Linear || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return match scale {
            Scale::Linear => (-1.0, 1.0),
            Scale::Log => (0.1, 10.0),
        };
    }
    match scale {
        Scale::Linear => {
            let span = hi - lo;
            let span = if span > 0.0 {
                span
            } else {
                lo.abs().max(1e-12)
            };
            if pad {
                (lo - 0.05 * span, hi + 0.05 * span)
            } else if hi > lo {
                (lo, hi)
            } else {
                (lo - 0.5 * span, hi + 0.5 * span)
            }
        }
        Scale::Log => {
            let f = if pad { 1.25 } else { 1.0 };
            if hi > lo {
                (lo / f, hi * f)
            } else {
                (lo / 2.0, hi * 2.0)
            }
        }
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> std::result::Result<(), String> {
    let xs = panel.series.iter().flat_map(|s| s.x.iter().copied());
    let markers = panel.series.iter().any(|s| s.markers);
    let (x0, x1) = range(xs, panel.x_scale, markers);
    let ys = panel.series.iter().flat_map(|s| s.y.iter().copied());
    let (y0, y1) = range(ys, panel.y_scale, true);
    match (panel.x_scale, panel.y_scale) {
        (Scale::Linear, Scale::Linear) => draw_in(area, panel, x0..x1, y0..y1),
        (Scale::Log, Scale::Log) => {
            draw_in(area, panel, (x0..x1).log_scale(), (y0..y1).log_scale())
        }
        (Scale::Linear, Scale::Log) => draw_in(area, panel, x0..x1, (y0..y1).log_scale()),
        (Scale::Log, Scale::Linear) => draw_in(area, panel, (x0..x1).log_scale(), y0..y1),
    }
}

/// Tick label: short, with an exponent for very large or small magnitudes.
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".into()
        } else {
            s.to_string()
        }
    }
}

/// The corner of the plot area whose quarter holds the fewest points, for the legend.
fn legend_corner(
    panel: &Panel,
    xr: &std::ops::Range<f64>,
    yr: &std::ops::Range<f64>,
) -> SeriesLabelPosition {
    let frac = |v: f64, r: &std::ops::Range<f64>, scale: Scale| match scale {
        Scale::Linear => (v - r.start) / (r.end - r.start),
        Scale::Log => (v.ln() - r.start.ln()) / (r.end.ln() - r.start.ln()),
    };
    let mut counts = [0usize; 4]; // upper right, upper left, lower right, lower left
    for s in &panel.series {
        let pts: Vec<(f64, f64)> =
            s.x.iter()
                .zip(&s.y)
                .map(|(&x, &y)| (frac(x, xr, panel.x_scale), frac(y, yr, panel.y_scale)))
                .collect();
        // Points along the drawn segments too (a few points joined by lines cross corners).
        let along = pts.windows(2).flat_map(|w| {
            (0..8).map(move |k| {
                let t = k as f64 / 8.0;
                (
                    w[0].0 + t * (w[1].0 - w[0].0),
                    w[0].1 + t * (w[1].1 - w[0].1),
                )
            })
        });
        for (fx, fy) in along.chain(pts.last().copied()) {
            let (right, left) = (fx > 0.55, fx < 0.45);
            let (upper, lower) = (fy > 0.6, fy < 0.4);
            let inside = [upper && right, upper && left, lower && right, lower && left];
            for (c, i) in counts.iter_mut().zip(inside) {
                *c += usize::from(i);
            }
        }
    }
    match (0..4).min_by_key(|&i| (counts[i], i)) {
        Some(1) => SeriesLabelPosition::UpperLeft,
        Some(2) => SeriesLabelPosition::LowerRight,
        Some(3) => SeriesLabelPosition::LowerLeft,
        _ => SeriesLabelPosition::UpperRight,
    }
}

fn draw_in<DB, X, Y>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    x_spec: X,
    y_spec: Y,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 15))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(58)
        .build_cartesian_2d(x_spec, y_spec)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 13))
        .light_line_style(TRANSPARENT)
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(e)?;
    let y_range = chart.y_range();
    let x_range = chart.x_range();
    let mut legend = false;
    if !panel.shaded.is_empty() {
        let boxes = panel
            .shaded
            .iter()
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|&(a, b)| {
                let (a, b) = (a.max(x_range.start), b.min(x_range.end));
                Rectangle::new(
                    [(a, y_range.start), (b, y_range.end)],
                    SHADE.mix(0.15).filled(),
                )
            })
            .collect::<Vec<_>>();
        let s = chart.draw_series(boxes).map_err(e)?;
        if !panel.shaded_label.is_empty() {
            legend = true;
            s.label(panel.shaded_label.as_str()).legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 18, y + 5)], SHADE.mix(0.3).filled())
            });
        }
    }
    for (i, s) in panel.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let style = color.stroke_width(if s.markers { 2 } else { 1 });
        let points =
            s.x.iter()
                .zip(&s.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(&x, &y)| (x, y));
        let line = LineSeries::new(points, style);
        let line = if s.markers { line.point_size(3) } else { line };
        let drawn = chart.draw_series(line).map_err(e)?;
        if !s.label.is_empty() {
            legend = true;
            drawn.label(s.label.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
    }
    if legend {
        chart
            .configure_series_labels()
            .position(legend_corner(panel, &x_range, &y_range))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FAMILY, 12))
            .draw()
            .map_err(e)?;
    }
    Ok(())
}
