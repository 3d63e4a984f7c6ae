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
    /// Series, drawn in order (the figure's one legend, below the panels, lists the labelled
    /// ones).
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

/// Human names of run-parameter fields by path: the one table every axis label, legend entry
/// and title of the figures uses (defect fields are named by [`field_name`] for any defect).
pub const FIELD_NAMES: [(&str, &str); 13] = [
    ("run.speed_kmh", "speed"),
    ("run.dt_s", "time step"),
    ("irregularity.seed", "irregularity seed"),
    ("irregularity.source", "irregularity"),
    ("track.length_m", "track length"),
    ("track.mortar.stiffness_n_per_m2", "mortar stiffness"),
    ("track.mortar.damping_n_s_per_m2", "mortar damping"),
    ("track.fastener.stiffness_n_per_m", "fastener stiffness"),
    ("track.fastener.damping_n_s_per_m", "fastener damping"),
    (
        "track.support.subgrade_stiffness_n_per_m2",
        "subgrade stiffness",
    ),
    (
        "track.support.subgrade_damping_n_s_per_m2",
        "subgrade damping",
    ),
    (
        "track.slab.flexural_rigidity_n_m2",
        "slab bending stiffness",
    ),
    ("track.slab.mass_kg", "slab mass"),
];

/// The human name of a run-parameter path: from [`FIELD_NAMES`], `track.defects.<k>.<field>`
/// as "defect k+1 <field>", else the path itself (exact, if not pretty).
pub fn field_name(path: &str) -> String {
    if let Some((_, name)) = FIELD_NAMES.iter().find(|(p, _)| *p == path) {
        return name.to_string();
    }
    if let Some((k, field)) = path
        .strip_prefix("track.defects.")
        .and_then(|rest| rest.split_once('.'))
    {
        if let Ok(k) = k.parse::<usize>() {
            let field = match field {
                "length_m" => "length",
                "start_m" => "start",
                other => other,
            };
            return format!("defect {} {}", k + 1, field.replace('_', " "));
        }
    }
    path.to_string()
}

/// The factor and unit label for showing values up to `max_abs` in `si_unit`: an SI prefix
/// (k, M, G) for magnitudes of 10^4 and more, so that 6.25e8 N/m^2 reads 625 MN/m²; units
/// that carry their own prefix or count things (km/h, kg, steps, dimensionless) unchanged.
pub fn prefixed_unit(max_abs: f64, si_unit: &str) -> (f64, String) {
    let pretty = si_unit.replace("^2", "²").replace("^4", "⁴");
    let plain = matches!(si_unit, "" | "1" | "steps" | "s") || si_unit.starts_with('k');
    if plain || max_abs.is_nan() || max_abs < 1e4 {
        return (1.0, pretty);
    }
    let (f, p) = [(1e9, "G"), (1e6, "M"), (1e3, "k")]
        .into_iter()
        .find(|(f, _)| max_abs >= *f)
        .expect("max_abs ≥ 1e4");
    (1.0 / f, format!("{p}{pretty}"))
}

/// A value with its unit for legends and titles: `625 MN/m²`, `250 km/h`, `0.65 m`.
pub fn quantity_text(x: f64, si_unit: &str) -> String {
    let (f, unit) = prefixed_unit(x.abs(), si_unit);
    let v = report::short(x * f);
    if unit.is_empty() || unit == "1" {
        v
    } else {
        format!("{v} {unit}")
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
