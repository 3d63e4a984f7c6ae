//! Study reports: metric-vs-parameter figures and a Markdown summary of a finished study
//! directory (`DIR/metrics.parquet`, written by `slabtrack run`).
//!
//! The x axis is a numeric axis column (default: the first); one line is drawn per value of a
//! second axis (default: the next axis that is not zipped with x). Further axes that vary
//! independently give one figure per combination of their values (named in the figure title
//! and the file name); axes zipped with the chosen ones follow them. Axis labels, legends and
//! titles use the human names of [`super::FIELD_NAMES`] and values with their units.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use arrow::array::{Array, Float64Array, StringArray, UInt64Array};
use arrow::datatypes::DataType;

use super::{
    axis_label, channel_title, display_unit, field_name, prefixed_unit, quantity_of_unit,
    quantity_text, render, Figure, Panel, Series,
};
use crate::error::{Error, Result};

/// Values of one column.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    /// Float64 or UInt64 values (null: `None`).
    Num(Vec<Option<f64>>),
    /// Utf8 values.
    Text(Vec<Option<String>>),
}

/// One column of `metrics.parquet` with its field metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Column name (an axis path, a metric name, `status`, …).
    pub name: String,
    /// `role` metadata: `id`, `axis`, `run` or `metric`.
    pub role: String,
    /// `unit` metadata (empty if none).
    pub unit: String,
    /// Whether the values are integers (UInt64 column).
    pub integer: bool,
    /// The values.
    pub data: ColumnData,
}

impl Column {
    /// Numeric value of row `i` (`None` for null or text).
    pub fn num(&self, i: usize) -> Option<f64> {
        match &self.data {
            ColumnData::Num(v) => v.get(i).copied().flatten(),
            ColumnData::Text(_) => None,
        }
    }

    /// Row `i` as text (numbers short, integers without a fraction; empty for null).
    pub fn display(&self, i: usize) -> String {
        match &self.data {
            ColumnData::Num(v) => match v.get(i).copied().flatten() {
                Some(x) if self.integer => format!("{x:.0}"),
                Some(x) => short(x),
                None => String::new(),
            },
            ColumnData::Text(v) => v.get(i).cloned().flatten().unwrap_or_default(),
        }
    }

    /// Whether the column holds numbers.
    pub fn is_numeric(&self) -> bool {
        matches!(self.data, ColumnData::Num(_))
    }
}

/// A number with up to 6 significant digits and no trailing zeros.
pub fn short(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let a = x.abs();
    if !(1e-4..1e6).contains(&a) {
        return format!("{x:.4e}");
    }
    let decimals = (5 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The table of a study's `metrics.parquet`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsTable {
    /// File read.
    pub path: PathBuf,
    /// Columns in file order.
    pub columns: Vec<Column>,
    /// Number of rows.
    pub rows: usize,
}

impl MetricsTable {
    /// Reads `metrics.parquet` (Float64, UInt64 and Utf8 columns; others are skipped).
    pub fn read(path: &Path) -> Result<MetricsTable> {
        let err = |reason: String| Error::Plot {
            path: path.to_path_buf(),
            reason,
        };
        let builder = super::open_parquet(path)?;
        let schema = builder.schema().clone();
        let mut columns: Vec<Option<Column>> = schema
            .fields()
            .iter()
            .map(|f| {
                let meta = |k: &str| f.metadata().get(k).cloned().unwrap_or_default();
                let data = match f.data_type() {
                    DataType::Float64 | DataType::UInt64 => ColumnData::Num(Vec::new()),
                    DataType::Utf8 => ColumnData::Text(Vec::new()),
                    _ => return None,
                };
                Some(Column {
                    name: f.name().clone(),
                    role: meta("role"),
                    unit: meta("unit"),
                    integer: f.data_type() == &DataType::UInt64,
                    data,
                })
            })
            .collect();
        let mut rows = 0;
        for batch in builder.build().map_err(|e| err(e.to_string()))? {
            let batch = batch.map_err(|e| err(e.to_string()))?;
            rows += batch.num_rows();
            for (col, array) in columns.iter_mut().zip(batch.columns()) {
                let Some(col) = col else { continue };
                let any = array.as_any();
                let n = array.len();
                match &mut col.data {
                    ColumnData::Num(v) => {
                        if let Some(a) = any.downcast_ref::<Float64Array>() {
                            v.extend((0..n).map(|i| a.is_valid(i).then(|| a.value(i))));
                        } else if let Some(a) = any.downcast_ref::<UInt64Array>() {
                            v.extend((0..n).map(|i| a.is_valid(i).then(|| a.value(i) as f64)));
                        }
                    }
                    ColumnData::Text(v) => {
                        if let Some(a) = any.downcast_ref::<StringArray>() {
                            v.extend((0..n).map(|i| a.is_valid(i).then(|| a.value(i).to_string())));
                        }
                    }
                }
            }
        }
        let columns: Vec<Column> = columns.into_iter().flatten().collect();
        if !columns.iter().any(|c| c.name == "status") {
            return Err(err(
                "no `status` column: give the directory of a finished `slabtrack run` (its \
                 metrics.parquet)"
                    .into(),
            ));
        }
        Ok(MetricsTable {
            path: path.to_path_buf(),
            columns,
            rows,
        })
    }

    /// The column called `name`.
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }

    /// Axis columns, in file (study) order.
    pub fn axes(&self) -> Vec<&Column> {
        self.columns.iter().filter(|c| c.role == "axis").collect()
    }

    /// Rows whose `status` is `ok`.
    pub fn ok_rows(&self) -> Vec<usize> {
        let status = self.column("status").expect("checked on read");
        (0..self.rows)
            .filter(|&i| status.display(i) == "ok")
            .collect()
    }
}

/// Choices of [`report`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReportOptions {
    /// Axis on the x axis (`None`: the first numeric axis).
    pub x: Option<String>,
    /// Axis with one line per value (`None`: the next axis not zipped with x; `Some("")`: none).
    pub lines: Option<String>,
    /// Metrics to plot (`None`: [`main_metrics`]).
    pub metrics: Option<Vec<String>>,
}

/// Candidate main metrics, by group: the first present of each group is plotted.
pub const MAIN_METRICS: [&[&str]; 7] = [
    &["slab_acc_at_defect1_peak", "slab_acc_at_mid_peak"],
    &["slab_disp_at_defect1_peak", "slab_disp_at_mid_peak"],
    &["rail_disp_at_defect1_peak", "rail_disp_at_mid_peak"],
    &["rail_acc_at_defect1_peak", "rail_acc_at_mid_peak"],
    &["contact_force_dynamic_factor"],
    &["wheelset_acc_peak"],
    &["car_body_acc_peak"],
];

/// The main metrics present in the table with at least one value.
pub fn main_metrics(t: &MetricsTable) -> Vec<String> {
    let has = |m: &str| {
        t.column(m)
            .is_some_and(|c| c.role == "metric" && (0..t.rows).any(|i| c.num(i).is_some()))
    };
    MAIN_METRICS
        .iter()
        .filter_map(|group| group.iter().find(|m| has(m)).map(|m| m.to_string()))
        .collect()
}

/// Which axis goes where, and the rows plotted.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Axis on x.
    pub x: String,
    /// Axis with one line per value.
    pub lines: Option<String>,
    /// Further independent axes: one figure per combination of their values.
    pub held: Vec<String>,
    /// Axes that follow the chosen ones (zipped).
    pub dependent: Vec<String>,
    /// The figures' slices: the held axes' values (path, value as text) and the ok rows with
    /// them, in order of first appearance; one slice with no values when nothing is held.
    pub slices: Vec<Slice>,
}

/// The rows of one figure: the values of the held axes and the ok rows that have them.
#[derive(Debug, Clone, PartialEq)]
pub struct Slice {
    /// (axis path, value as text) of every held axis.
    pub values: Vec<(String, String)>,
    /// Ok rows with these values.
    pub rows: Vec<usize>,
}

/// Whether `c` takes a single value within every group of rows with equal `keys`.
fn determined_by(c: &Column, keys: &[&Column], rows: &[usize]) -> bool {
    let mut seen: BTreeMap<Vec<String>, String> = BTreeMap::new();
    rows.iter().all(|&i| {
        let key = keys.iter().map(|k| k.display(i)).collect();
        let v = c.display(i);
        seen.entry(key).or_insert_with(|| v.clone()) == &v
    })
}

/// Chooses the x and line axes and the rows to plot.
pub fn select(t: &MetricsTable, opts: &ReportOptions) -> Result<Selection> {
    let axes = t.axes();
    let names = || {
        axes.iter()
            .map(|a| a.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let bad = |reason: String| Error::Plot {
        path: t.path.clone(),
        reason,
    };
    if axes.is_empty() {
        return Err(bad(
            "no axis columns (field metadata role = axis): is this the metrics.parquet of \
             `slabtrack run`?"
                .into(),
        ));
    }
    let find = |name: &str, what: &str| {
        axes.iter()
            .copied()
            .find(|a| a.name == name)
            .ok_or_else(|| {
                bad(format!(
                    "`{name}` ({what}) is not an axis of this study; axes: {}",
                    names()
                ))
            })
    };
    let x = match &opts.x {
        Some(name) => find(name, "--x")?,
        None => axes
            .iter()
            .copied()
            .find(|a| a.is_numeric())
            .ok_or_else(|| {
                bad(format!(
                    "no numeric axis to put on x; axes: {} (metric-vs-parameter plots need a \
                 numeric axis)",
                    names()
                ))
            })?,
    };
    if !x.is_numeric() {
        return Err(bad(format!(
            "axis `{}` (--x) holds text values; choose a numeric axis with --x: {}",
            x.name,
            names()
        )));
    }
    let ok = t.ok_rows();
    let lines = match opts.lines.as_deref() {
        Some("") => None,
        Some(name) => Some(find(name, "--lines")?),
        None => axes
            .iter()
            .copied()
            .find(|a| a.name != x.name && !determined_by(a, &[x], &ok)),
    };
    if lines.is_some_and(|l| l.name == x.name) {
        return Err(bad(format!(
            "--lines and --x are the same axis `{}`; choose another for --lines",
            x.name
        )));
    }
    let mut keys: Vec<&Column> = vec![x];
    keys.extend(lines);
    let (mut held, mut dependent) = (Vec::<&Column>::new(), Vec::new());
    for a in axes.iter().copied() {
        if keys.iter().any(|k| k.name == a.name) {
            continue;
        }
        let mut by = keys.clone();
        by.extend(held.iter().copied());
        if determined_by(a, &by, &ok) {
            dependent.push(a.name.clone());
        } else {
            held.push(a);
        }
    }
    let mut slices: Vec<Slice> = Vec::new();
    for &i in &ok {
        let values: Vec<(String, String)> = held
            .iter()
            .map(|a| (a.name.clone(), a.display(i)))
            .collect();
        match slices.iter_mut().find(|s| s.values == values) {
            Some(s) => s.rows.push(i),
            None => slices.push(Slice {
                values,
                rows: vec![i],
            }),
        }
    }
    Ok(Selection {
        x: x.name.clone(),
        lines: lines.map(|l| l.name.clone()),
        held: held.iter().map(|a| a.name.clone()).collect(),
        dependent,
        slices,
    })
}

/// `name = value unit` of an axis value given as text (numbers with their unit).
fn value_text(t: &MetricsTable, path: &str, value: &str) -> String {
    let unit = t.column(path).map_or("", |c| c.unit.as_str());
    match value.parse::<f64>() {
        Ok(x) => format!("{} = {}", field_name(path), quantity_text(x, unit)),
        Err(_) => format!("{} = {value}", field_name(path)),
    }
}

/// A readable name of a metric: `slab_acc_at_defect1_peak` → "peak |slab acceleration …|".
pub fn metric_title(name: &str) -> String {
    match name {
        "contact_force_dynamic_factor" => "contact force dynamic factor (max / P0)".into(),
        "contact_force_unloading_rate" => "wheel unloading rate ((P0 − min) / P0)".into(),
        "contact_loss_steps" => "steps with a wheel out of contact".into(),
        _ => {
            for (suffix, what) in [
                ("_peak", "peak |x|"),
                ("_max", "max"),
                ("_min", "min"),
                ("_rms", "rms"),
                ("_std", "std"),
            ] {
                if let Some(ch) = name.strip_suffix(suffix) {
                    return format!("{what} of {}", channel_title(ch));
                }
            }
            name.replace('_', " ")
        }
    }
}

/// The figure of one metric against the x axis for one slice, one line per value of the line
/// axis.
pub fn metric_figure(
    t: &MetricsTable,
    metric: &str,
    sel: &Selection,
    slice: &Slice,
) -> Result<Figure> {
    let m = t
        .column(metric)
        .filter(|c| c.is_numeric())
        .ok_or_else(|| Error::Plot {
            path: t.path.clone(),
            reason: format!(
                "no numeric column `{metric}`; metrics are named {{channel}}_{{max,min,peak,rms,std}} \
                 (see docs/guide/studies.md, \"Columns of metrics.parquet\")"
            ),
        })?;
    let x = t.column(&sel.x).expect("selected axis exists");
    let lines = sel.lines.as_deref().and_then(|l| t.column(l));
    let (factor, unit) = display_unit(&m.unit);
    let unit = if unit == "1" { String::new() } else { unit };
    let x_max = slice
        .rows
        .iter()
        .filter_map(|&i| x.num(i))
        .fold(0.0, |a: f64, v| a.max(v.abs()));
    let (x_factor, x_unit) = prefixed_unit(x_max, &x.unit);
    let mut groups: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for &i in &slice.rows {
        let (Some(xv), Some(yv)) = (x.num(i), m.num(i)) else {
            continue;
        };
        let key = lines.map(|l| l.display(i)).unwrap_or_default();
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, pts)) => pts.push((xv * x_factor, yv * factor)),
            None => groups.push((key, vec![(xv * x_factor, yv * factor)])),
        }
    }
    if lines.is_some_and(Column::is_numeric) {
        let num = |k: &str| k.parse::<f64>().unwrap_or(f64::NAN);
        groups.sort_by(|a, b| num(&a.0).total_cmp(&num(&b.0)));
    }
    let series = groups
        .into_iter()
        .map(|(key, mut pts)| {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let label = match lines {
                Some(l) => value_text(t, &l.name, &key),
                None => String::new(),
            };
            Series {
                label,
                x: pts.iter().map(|p| p.0).collect(),
                y: pts.iter().map(|p| p.1).collect(),
                markers: true,
            }
        })
        .collect();
    let mut title = metric_title(metric);
    if !slice.values.is_empty() {
        let held: Vec<String> = slice
            .values
            .iter()
            .map(|(p, v)| value_text(t, p, v))
            .collect();
        title = format!("{title}, {}", held.join(", "));
    }
    let quantity = match quantity_of_unit(&m.unit) {
        "value" => metric_title(metric),
        q => q.to_string(),
    };
    Ok(Figure {
        title: String::new(),
        panels: vec![Panel {
            title,
            x_label: axis_label(&field_name(&x.name), &x_unit),
            y_label: axis_label(&quantity, &unit),
            series,
            ..Panel::default()
        }],
        columns: 1,
        size: (900, 600),
    })
}

/// The file name of a metric's figure for a slice: `<metric>.png`, with the held axes' values
/// appended (`<metric>_<path>=<value>….png`) when there are several slices.
pub fn figure_file(metric: &str, sel: &Selection, slice: &Slice) -> String {
    if sel.slices.len() <= 1 {
        return format!("{metric}.png");
    }
    let values: String = slice
        .values
        .iter()
        .map(|(p, v)| format!("_{p}={}", v.replace(['/', ' '], "-")))
        .collect();
    format!("{metric}{values}.png")
}

/// What [`report`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOutput {
    /// Figures, one per metric.
    pub figures: Vec<PathBuf>,
    /// The Markdown summary.
    pub summary: PathBuf,
    /// Runs, ok runs, failed runs.
    pub counts: (usize, usize, usize),
}

/// Where the extreme of a metric occurs: the value and every axis value of that row.
fn extreme_row(m: &Column, rows: &[usize], max: bool) -> Option<(f64, usize)> {
    rows.iter()
        .filter_map(|&i| m.num(i).filter(|v| v.is_finite()).map(|v| (v, i)))
        .reduce(|a, b| {
            if (max && b.0 > a.0) || (!max && b.0 < a.0) {
                b
            } else {
                a
            }
        })
}

/// The Markdown summary of a study table: runs, failures, axes, and the extremes of `metrics`
/// over the ok runs with the axis values where they occur; `figures` are listed as images.
pub fn summary_markdown(
    t: &MetricsTable,
    name: &str,
    metrics: &[String],
    sel: &Selection,
    figures: &[PathBuf],
) -> String {
    let mut s = String::new();
    let ok = t.ok_rows();
    let failed = t.rows - ok.len();
    let _ = writeln!(s, "# Study `{name}`: summary\n");
    let wall: f64 = t
        .column("wall_time_s")
        .map_or(0.0, |c| (0..t.rows).filter_map(|i| c.num(i)).sum());
    let _ = writeln!(
        s,
        "{} runs: **{} ok**, **{} failed**; {:.1} s of run time in total. Source: `{}`.\n",
        t.rows,
        ok.len(),
        failed,
        wall,
        t.path.file_name().unwrap_or_default().to_string_lossy()
    );
    let _ = writeln!(s, "## Axes\n");
    let _ = writeln!(s, "| axis | unit | values |\n|---|---|---|");
    for a in t.axes() {
        let mut values: Vec<String> = Vec::new();
        for i in 0..t.rows {
            let v = a.display(i);
            if !values.contains(&v) {
                values.push(v);
            }
        }
        let _ = writeln!(s, "| `{}` | {} | {} |", a.name, a.unit, values.join(", "));
    }
    let _ = writeln!(s);
    if failed > 0 {
        let _ = writeln!(s, "## Failures\n");
        let (status, reason) = (t.column("status"), t.column("reason"));
        let index = t.column("plan_index");
        let failures: Vec<usize> = (0..t.rows)
            .filter(|&i| status.is_some_and(|c| c.display(i) != "ok"))
            .collect();
        for &i in failures.iter().take(5) {
            let _ = writeln!(
                s,
                "- run {} ({}): {}",
                index.map(|c| c.display(i)).unwrap_or_default(),
                where_text(t, i),
                reason.map(|c| c.display(i)).unwrap_or_default()
            );
        }
        if failures.len() > 5 {
            let _ = writeln!(s, "- … and {} more", failures.len() - 5);
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "## Extremes over the ok runs\n");
    let _ = writeln!(
        s,
        "| metric | unit | min | where | max | where |\n|---|---|---|---|---|---|"
    );
    for name in metrics {
        let Some(m) = t.column(name) else { continue };
        let (lo, hi) = (extreme_row(m, &ok, false), extreme_row(m, &ok, true));
        let cell = |e: Option<(f64, usize)>| match e {
            Some((v, i)) => (short(v), where_text(t, i)),
            None => ("–".into(), "–".into()),
        };
        let ((lv, lw), (hv, hw)) = (cell(lo), cell(hi));
        let unit = match m.unit.as_str() {
            "" | "1" => "–".to_string(),
            u => u.replace("^2", "²"),
        };
        let _ = writeln!(s, "| `{name}` | {unit} | {lv} | {lw} | {hv} | {hw} |");
    }
    let _ = writeln!(s);
    if !figures.is_empty() {
        let _ = writeln!(s, "## Figures\n");
        let lines = sel
            .lines
            .as_deref()
            .map_or(String::new(), |l| format!(", one line per `{l}`"));
        let held = if sel.held.is_empty() {
            String::new()
        } else {
            let f: Vec<String> = sel.held.iter().map(|p| format!("`{p}`")).collect();
            format!("; one figure per value of {}", f.join(", "))
        };
        let _ = writeln!(s, "x = `{}`{lines}{held}.\n", sel.x);
        for f in figures {
            let file = f.file_name().unwrap_or_default().to_string_lossy();
            let _ = writeln!(s, "![{file}]({file})");
        }
    }
    s
}

/// Axis values of row `i`, as `path = value` pairs.
fn where_text(t: &MetricsTable, i: usize) -> String {
    t.axes()
        .iter()
        .map(|a| format!("{} = {}", a.name, a.display(i)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The study's name from `DIR/study.json` (the directory name if unreadable).
fn study_name(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("study.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
        .and_then(|v| v["name"].as_str().map(str::to_string))
        .unwrap_or_else(|| {
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
}

/// Reports a finished study directory: `DIR/<metric>.png` for every metric plotted and
/// `DIR/summary.md`.
pub fn report(dir: &Path, opts: &ReportOptions) -> Result<ReportOutput> {
    let path = dir.join("metrics.parquet");
    if !path.is_file() {
        return Err(Error::Plot {
            path,
            reason: "not found: `report` needs the directory of a finished `slabtrack run` \
                     (`run` writes metrics.parquet when the campaign completes)"
                .into(),
        });
    }
    let t = MetricsTable::read(&path)?;
    let sel = select(&t, opts)?;
    let metrics = match &opts.metrics {
        Some(list) if !list.is_empty() => list.clone(),
        _ => main_metrics(&t),
    };
    let mut figures = Vec::new();
    for m in &metrics {
        for slice in &sel.slices {
            let fig = metric_figure(&t, m, &sel, slice)?;
            let out = dir.join(figure_file(m, &sel, slice));
            render(&fig, &out)?;
            figures.push(out);
        }
    }
    let text = summary_markdown(&t, &study_name(dir), &metrics, &sel, &figures);
    let summary = dir.join("summary.md");
    let tmp = crate::store::temp_path(&summary);
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &summary))
        .map_err(|source| Error::Io {
            path: summary.clone(),
            source,
        })?;
    let ok = t.ok_rows().len();
    Ok(ReportOutput {
        figures,
        summary,
        counts: (t.rows, ok, t.rows - ok),
    })
}
