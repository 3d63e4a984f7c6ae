//! Pictures of results: time histories, the paper's figures and study summaries.
//!
//! Data preparation and rendering are separate. The builders ([`histories`], [`paper`],
//! [`report`]) turn results into a plain [`Figure`] — panels with titles, axis labels (with
//! units), series and shaded x ranges — and [`render`] draws a figure with `plotters` into a
//! PNG or SVG file (chosen by the file extension). Text uses DejaVu Sans embedded in the binary
//! (the `dejavu` crate), so no system font or external program is needed at run time.

pub mod histories;
pub mod paper;
pub mod render;
pub mod report;

pub use render::render;

/// A figure: panels laid out on a grid of `columns` columns, row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Title drawn above the panels (empty: none).
    pub title: String,
    /// Panels, row by row.
    pub panels: Vec<Panel>,
    /// Number of panel columns (at least 1).
    pub columns: usize,
    /// Image size in pixels (width, height).
    pub size: (u32, u32),
}

/// Axis scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    /// Linear axis.
    #[default]
    Linear,
    /// Base-10 logarithmic axis (only positive values are drawn).
    Log,
}

/// One panel: a set of series on common axes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// X axis label, with its unit.
    pub x_label: String,
    /// Y axis label, with its unit.
    pub y_label: String,
    /// X axis scale.
    pub x_scale: Scale,
    /// Y axis scale.
    pub y_scale: Scale,
    /// Series, drawn in order (the legend lists the labelled ones).
    pub series: Vec<Series>,
    /// X ranges shaded behind the series (defect extents), in x-axis units.
    pub shaded: Vec<(f64, f64)>,
    /// Legend entry of the shaded ranges (empty: none).
    pub shaded_label: String,
}

/// One line (or set of markers) of a panel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend label (empty: not in the legend).
    pub label: String,
    /// X values, in x-axis units.
    pub x: Vec<f64>,
    /// Y values, in y-axis units.
    pub y: Vec<f64>,
    /// Draw a marker at every point (for few points, such as study results).
    pub markers: bool,
}

impl Series {
    /// A line series.
    pub fn line(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Series {
            label: label.into(),
            x,
            y,
            markers: false,
        }
    }

    /// (x, y) of the largest finite y value.
    pub fn max_point(&self) -> Option<(f64, f64)> {
        self.extreme(|a, b| a > b)
    }

    /// (x, y) of the smallest finite y value.
    pub fn min_point(&self) -> Option<(f64, f64)> {
        self.extreme(|a, b| a < b)
    }

    fn extreme(&self, better: impl Fn(f64, f64) -> bool) -> Option<(f64, f64)> {
        self.x
            .iter()
            .zip(&self.y)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .fold(None, |best: Option<(f64, f64)>, (&x, &y)| match best {
                Some((_, by)) if !better(y, by) => best,
                _ => Some((x, y)),
            })
    }
}

/// Reduces a long series to at most `2 · buckets` points for drawing: the samples are split into
/// `buckets` consecutive runs and each run keeps its smallest and largest y in their original
/// order. Every local extreme that matters at plot resolution survives, and the global maximum
/// and minimum are kept exactly. Series at or below `2 · buckets` points are returned unchanged.
pub fn decimate(x: &[f64], y: &[f64], buckets: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().min(y.len());
    if buckets == 0 || n <= 2 * buckets {
        return (x[..n].to_vec(), y[..n].to_vec());
    }
    let (mut xs, mut ys) = (
        Vec::with_capacity(2 * buckets),
        Vec::with_capacity(2 * buckets),
    );
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, (b + 1) * n / buckets);
        let (mut imin, mut imax) = (lo, lo);
        for i in lo..hi {
            if y[i] < y[imin] {
                imin = i;
            }
            if y[i] > y[imax] {
                imax = i;
            }
        }
        let (first, second) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        xs.push(x[first]);
        ys.push(y[first]);
        if second != first {
            xs.push(x[second]);
            ys.push(y[second]);
        }
    }
    (xs, ys)
}

/// How a quantity is shown on an axis: the factor applied to SI values and the unit label.
/// Displacements are shown in mm, forces in kN, accelerations in m/s².
pub fn display_unit(si_unit: &str) -> (f64, String) {
    match si_unit {
        "m" => (1e3, "mm".into()),
        "N" => (1e-3, "kN".into()),
        "m/s^2" => (1.0, "m/s²".into()),
        "m/s" => (1.0, "m/s".into()),
        other => (1.0, other.replace("^2", "²")),
    }
}

/// A readable name of a channel: `rail_disp_at_mid` → "rail displacement at mid-track".
pub fn channel_title(name: &str) -> String {
    let (quantity, at) = match name.split_once("_at_") {
        Some((q, at)) => (q, Some(at)),
        None => (name, None),
    };
    let quantity = match quantity {
        "car_body_acc" => "car body acceleration".to_string(),
        "bogie_acc" => "bogie acceleration".to_string(),
        "wheelset_acc" => "wheelset acceleration".to_string(),
        "contact_force" => "wheel–rail contact force".to_string(),
        q => q
            .replace("_disp", " displacement")
            .replace("_acc", " acceleration")
            .replace('_', " "),
    };
    match at {
        None => quantity,
        Some("mid") => format!("{quantity} at mid-track"),
        Some(d) if d.starts_with("defect") => {
            format!("{quantity} at the centre of defect {}", &d[6..])
        }
        Some(pos) => format!(
            "{quantity} at {} m",
            pos.trim_end_matches('m').replace('_', ".")
        ),
    }
}

/// The quantity an SI unit measures, for axis labels.
pub fn quantity_of_unit(si_unit: &str) -> &'static str {
    match si_unit {
        "m" => "displacement",
        "m/s^2" => "acceleration",
        "N" => "force",
        "m/s" => "velocity",
        "s" => "time",
        _ => "value",
    }
}

/// An axis label "quantity (unit)", or just the quantity without a unit.
pub fn axis_label(quantity: &str, unit: &str) -> String {
    if unit.is_empty() || unit == "1" {
        quantity.to_string()
    } else {
        format!("{quantity} ({unit})")
    }
}

/// Parses an image size `WIDTHxHEIGHT` in pixels (each 100 to 10 000).
pub fn parse_size(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("`{s}` is not a size: write WIDTHxHEIGHT in pixels, such as 900x600");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (u32, u32) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if !(100..=10_000).contains(&w) || !(100..=10_000).contains(&h) {
        return Err(format!(
            "`{s}`: width and height must be between 100 and 10000 pixels"
        ));
    }
    Ok((w, h))
}

/// Opens a Parquet file for reading with Arrow (the builder's schema carries the file's
/// key-value and field metadata).
pub fn open_parquet(
    path: &std::path::Path,
) -> crate::Result<parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder<std::fs::File>> {
    let file = std::fs::File::open(path).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| {
        crate::Error::Plot {
            path: path.to_path_buf(),
            reason: format!("not a readable Parquet file: {e}"),
        }
    })
}
