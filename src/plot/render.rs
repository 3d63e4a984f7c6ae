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
use plotters::style::text_anchor::{HPos, Pos, VPos};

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
    let legend = legend_entries(figure);
    let area = if legend.is_empty() {
        area
    } else {
        let (w, h) = area.dim_in_pixel();
        let rows = legend_rows(&area, &legend, w);
        let (body, strip) =
            area.split_vertically(h.saturating_sub(LEGEND_ROW_PX * rows.len() as u32 + 6));
        draw_legend(&strip, &legend, &rows)?;
        body
    };
    let columns = figure.columns.max(1);
    let rows = figure.panels.len().div_ceil(columns);
    for (panel, cell) in figure.panels.iter().zip(area.split_evenly((rows, columns))) {
        draw_panel(&cell, panel, &legend)?;
    }
    Ok(())
}

/// Height of one row of the figure's legend (px).
const LEGEND_ROW_PX: u32 = 24;

/// One entry of a figure's legend: a series label and its colour, or the shaded ranges.
#[derive(Debug, Clone, PartialEq)]
enum LegendEntry {
    Line(String, RGBColor),
    Shade(String),
}

/// The legend of a whole figure, drawn once below the panels where it hides no data: every
/// distinct series label in order of first appearance (one colour per label in every panel),
/// then the shaded-range label.
fn legend_entries(figure: &Figure) -> Vec<LegendEntry> {
    let mut labels: Vec<&str> = Vec::new();
    let mut shade: Option<&str> = None;
    for p in &figure.panels {
        for s in p.series.iter().filter(|s| !s.label.is_empty()) {
            if !labels.contains(&s.label.as_str()) {
                labels.push(&s.label);
            }
        }
        if !p.shaded.is_empty() && !p.shaded_label.is_empty() {
            shade = shade.or(Some(&p.shaded_label));
        }
    }
    let mut entries: Vec<LegendEntry> = labels
        .iter()
        .enumerate()
        .map(|(i, l)| LegendEntry::Line(l.to_string(), PALETTE[i % PALETTE.len()]))
        .collect();
    entries.extend(shade.map(|l| LegendEntry::Shade(l.to_string())));
    entries
}

/// The colour of series `i` of a panel: its label's colour in the figure legend, else by its
/// position in the panel.
fn series_color(legend: &[LegendEntry], label: &str, i: usize) -> RGBColor {
    legend
        .iter()
        .find_map(|e| match e {
            LegendEntry::Line(l, c) if l == label => Some(*c),
            _ => None,
        })
        .unwrap_or(PALETTE[i % PALETTE.len()])
}

/// Width of a legend entry: its 18 px sample, a gap, the label and the space to the next one.
fn entry_width<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, e: &LegendEntry) -> u32 {
    let label = match e {
        LegendEntry::Line(l, _) | LegendEntry::Shade(l) => l,
    };
    let text = area
        .estimate_text_size(label, &TextStyle::from((FAMILY, 13).into_font()))
        .map_or(8 * label.len() as u32, |(w, _)| w);
    18 + 6 + text + 24
}

/// The entries of each legend row (wrapped at the figure width), as index ranges.
fn legend_rows<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    legend: &[LegendEntry],
    width: u32,
) -> Vec<std::ops::Range<usize>> {
    let mut rows = Vec::new();
    let (mut start, mut used) = (0, 0);
    for (i, e) in legend.iter().enumerate() {
        let w = entry_width(area, e);
        if i > start && used + w > width.saturating_sub(20) {
            rows.push(start..i);
            (start, used) = (i, 0);
        }
        used += w;
    }
    rows.push(start..legend.len());
    rows
}

/// Draws the legend rows centred in `strip`.
fn draw_legend<DB: DrawingBackend>(
    strip: &DrawingArea<DB, Shift>,
    legend: &[LegendEntry],
    rows: &[std::ops::Range<usize>],
) -> std::result::Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (w, _) = strip.dim_in_pixel();
    let font = TextStyle::from((FAMILY, 13).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (r, range) in rows.iter().enumerate() {
        let total: u32 = legend[range.clone()]
            .iter()
            .map(|x| entry_width(strip, x))
            .sum();
        let mut x = (w.saturating_sub(total) / 2) as i32;
        let y = (r as u32 * LEGEND_ROW_PX + LEGEND_ROW_PX / 2) as i32;
        for entry in &legend[range.clone()] {
            let label = match entry {
                LegendEntry::Line(l, c) => {
                    strip
                        .draw(&PathElement::new(
                            vec![(x, y), (x + 18, y)],
                            c.stroke_width(2),
                        ))
                        .map_err(e)?;
                    l
                }
                LegendEntry::Shade(l) => {
                    strip
                        .draw(&Rectangle::new(
                            [(x, y - 5), (x + 18, y + 5)],
                            SHADE.mix(0.3).filled(),
                        ))
                        .map_err(e)?;
                    l
                }
            };
            strip
                .draw(&Text::new(label.clone(), (x + 24, y), font.clone()))
                .map_err(e)?;
            x += entry_width(strip, entry) as i32;
        }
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
    legend: &[LegendEntry],
) -> std::result::Result<(), String> {
    let xs = panel.series.iter().flat_map(|s| s.x.iter().copied());
    let markers = panel.series.iter().any(|s| s.markers);
    let (x0, x1) = range(xs, panel.x_scale, markers);
    let ys = panel.series.iter().flat_map(|s| s.y.iter().copied());
    let (y0, y1) = range(ys, panel.y_scale, true);
    match (panel.x_scale, panel.y_scale) {
        (Scale::Linear, Scale::Linear) => draw_in(area, panel, legend, x0..x1, y0..y1),
        (Scale::Log, Scale::Log) => draw_in(
            area,
            panel,
            legend,
            (x0..x1).log_scale(),
            (y0..y1).log_scale(),
        ),
        (Scale::Linear, Scale::Log) => draw_in(area, panel, legend, x0..x1, (y0..y1).log_scale()),
        (Scale::Log, Scale::Linear) => draw_in(area, panel, legend, (x0..x1).log_scale(), y0..y1),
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

fn draw_in<DB, X, Y>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    legend: &[LegendEntry],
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
        chart.draw_series(boxes).map_err(e)?;
    }
    for (i, s) in panel.series.iter().enumerate() {
        let color = series_color(legend, &s.label, i);
        let style = color.stroke_width(if s.markers { 2 } else { 1 });
        let points =
            s.x.iter()
                .zip(&s.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(&x, &y)| (x, y));
        let line = LineSeries::new(points, style);
        let line = if s.markers { line.point_size(3) } else { line };
        chart.draw_series(line).map_err(e)?;
    }
    Ok(())
}
