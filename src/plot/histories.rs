//! Time-history figures: one panel per channel, several runs overlaid, defect extents shaded.
//!
//! Runs come from histories Parquet files (`simulate`'s `histories.parquet`, `run --histories`'
//! `histories/run_id=<id>/data.parquet`: columns `time_s`, `front_wheel_m`, one Float64 per
//! channel with its `unit` in the field metadata, the resolved parameters in the schema metadata
//! `params`) or from in-memory [`Histories`].

use std::path::Path;
use std::str::FromStr;

use arrow::array::{Array, Float64Array};

use super::{
    axis_label, channel_title, decimate, display_unit, quantity_of_unit, Figure, Panel, Series,
};
use crate::error::{Error, Result};
use crate::params::RunParams;
use crate::solve::Histories;

/// Buckets of [`decimate`] per series: about two points per pixel column of a 900 px figure.
pub const DEFAULT_BUCKETS: usize = 1000;

/// One recorded channel of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryChannel {
    /// Channel name (`rail_disp_at_mid`).
    pub name: String,
    /// SI unit (`m`, `m/s^2`, `N`).
    pub unit: String,
    /// One value per step.
    pub values: Vec<f64>,
    /// Steps [first, last] to plot (the vehicle window for vehicle channels; all when `None`).
    pub window: Option<(usize, usize)>,
}

/// The histories of one run, ready to plot.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryRun {
    /// Legend label.
    pub label: String,
    /// Where the run came from (file path or description), for messages.
    pub origin: String,
    /// Time (s).
    pub time_s: Vec<f64>,
    /// Leading wheel position (m).
    pub front_wheel_m: Vec<f64>,
    /// Channels.
    pub channels: Vec<HistoryChannel>,
    /// Defect extents along the track (m), zero-length defects left out.
    pub defects_m: Vec<(f64, f64)>,
}

/// What the x axis of a time-history figure shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum XAxis {
    /// Time (s).
    #[default]
    Time,
    /// Position of the leading wheel (m).
    Position,
}

impl FromStr for XAxis {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "time" => Ok(XAxis::Time),
            "position" => Ok(XAxis::Position),
            _ => Err(format!("unknown x axis `{s}`: use `time` or `position`")),
        }
    }
}

/// Defect extents (start, end) in m of a parameter document (`track.defects`).
pub fn defects_of_params(params: &serde_json::Value) -> Vec<(f64, f64)> {
    params["track"]["defects"]
        .as_array()
        .map(|ds| {
            ds.iter()
                .filter_map(|d| Some((d["start_m"].as_f64()?, d["length_m"].as_f64()?)))
                .filter(|&(_, l)| l > 0.0)
                .map(|(s, l)| (s, s + l))
                .collect()
        })
        .unwrap_or_default()
}

/// The default legend label of a histories file: the run id of a `run_id=<id>` directory, else
/// the name of the directory holding the file, else the file stem.
pub fn default_label(path: &Path) -> String {
    for c in path.components().rev() {
        if let Some(id) = c.as_os_str().to_string_lossy().strip_prefix("run_id=") {
            return id.to_string();
        }
    }
    path.parent()
        .and_then(|p| p.file_name())
        .or_else(|| path.file_stem())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

impl HistoryRun {
    /// Reads a histories Parquet file. `label` defaults to [`default_label`].
    pub fn read(path: &Path, label: Option<String>) -> Result<HistoryRun> {
        let err = |reason: String| Error::Plot {
            path: path.to_path_buf(),
            reason,
        };
        let builder = super::open_parquet(path)?;
        let schema = builder.schema().clone();
        let defects_m = schema
            .metadata()
            .get("params")
            .and_then(|p| serde_json::from_str::<serde_json::Value>(p).ok())
            .map(|p| defects_of_params(&p))
            .unwrap_or_default();
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); schema.fields().len()];
        let reader = builder.build().map_err(|e| err(e.to_string()))?;
        for batch in reader {
            let batch = batch.map_err(|e| err(e.to_string()))?;
            for (i, col) in batch.columns().iter().enumerate() {
                let name = schema.field(i).name();
                let values = col.as_any().downcast_ref::<Float64Array>().ok_or_else(|| {
                    err(format!(
                        "column `{name}` is {}, not Float64: is this a histories file \
                             (`simulate` or `run --histories`)?",
                        col.data_type()
                    ))
                })?;
                columns[i].extend((0..values.len()).map(|j| {
                    if values.is_null(j) {
                        f64::NAN
                    } else {
                        values.value(j)
                    }
                }));
            }
        }
        let (mut time_s, mut front_wheel_m, mut channels) = (None, None, Vec::new());
        for (field, values) in schema.fields().iter().zip(columns) {
            match field.name().as_str() {
                "time_s" => time_s = Some(values),
                "front_wheel_m" => front_wheel_m = Some(values),
                name => channels.push(HistoryChannel {
                    name: name.to_string(),
                    unit: field.metadata().get("unit").cloned().unwrap_or_default(),
                    values,
                    window: None,
                }),
            }
        }
        let missing = |c: &str| {
            err(format!(
                "no `{c}` column: a histories file has `time_s`, `front_wheel_m` and one column \
                 per channel (written by `simulate` or `run --histories`)"
            ))
        };
        Ok(HistoryRun {
            label: label.unwrap_or_else(|| default_label(path)),
            origin: path.display().to_string(),
            time_s: time_s.ok_or_else(|| missing("time_s"))?,
            front_wheel_m: front_wheel_m.ok_or_else(|| missing("front_wheel_m"))?,
            channels,
            defects_m,
        })
    }

    /// A run from in-memory histories; vehicle channels are limited to the vehicle window when
    /// `vehicle_window` is set.
    pub fn from_histories(
        label: &str,
        h: &Histories,
        params: &RunParams,
        vehicle_window: bool,
    ) -> HistoryRun {
        HistoryRun {
            label: label.to_string(),
            origin: label.to_string(),
            time_s: h.time_s.clone(),
            front_wheel_m: h.front_wheel_m.clone(),
            channels: h
                .channels
                .iter()
                .map(|c| HistoryChannel {
                    name: c.name.clone(),
                    unit: c.unit.to_string(),
                    values: c.values.clone(),
                    window: (vehicle_window && c.vehicle).then_some(h.vehicle_window),
                })
                .collect(),
            defects_m: params
                .track
                .defects
                .iter()
                .filter(|d| d.length_m > 0.0)
                .map(|d| (d.start_m, d.start_m + d.length_m))
                .collect(),
        }
    }

    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&HistoryChannel> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Time (s) when the leading wheel is at `x` m (linear interpolation; `None` outside the run).
    pub fn time_at_position(&self, x: f64) -> Option<f64> {
        let p = &self.front_wheel_m;
        let j = p.partition_point(|&v| v < x);
        if j == 0 || j >= p.len() {
            return (p.first() == Some(&x)).then(|| self.time_s[0]);
        }
        let t = (x - p[j - 1]) / (p[j] - p[j - 1]);
        Some(self.time_s[j - 1] + t * (self.time_s[j] - self.time_s[j - 1]))
    }

    /// Defect extents in x-axis units (in time: while the leading wheel is over the defect).
    pub fn shaded(&self, x: XAxis) -> Vec<(f64, f64)> {
        self.defects_m
            .iter()
            .filter_map(|&(a, b)| match x {
                XAxis::Position => Some((a, b)),
                XAxis::Time => Some((self.time_at_position(a)?, self.time_at_position(b)?)),
            })
            .collect()
    }
}

/// Options of [`history_figure`].
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryOptions {
    /// Channels to plot, one panel each (`None`: every channel of the runs, in file order).
    pub channels: Option<Vec<String>>,
    /// What the x axis shows.
    pub x: XAxis,
    /// Figure title.
    pub title: String,
    /// Panel columns (`None`: 1 up to three panels, else 2).
    pub columns: Option<usize>,
    /// Image size (`None`: 900 px wide, 600 px or 220 px per row of panels).
    pub size: Option<(u32, u32)>,
    /// Decimation buckets per series ([`decimate`]).
    pub buckets: usize,
}

impl Default for HistoryOptions {
    fn default() -> Self {
        HistoryOptions {
            channels: None,
            x: XAxis::Time,
            title: String::new(),
            columns: None,
            size: None,
            buckets: DEFAULT_BUCKETS,
        }
    }
}

/// Label of the x axis.
pub fn x_label(x: XAxis) -> &'static str {
    match x {
        XAxis::Time => "time (s)",
        XAxis::Position => "leading wheel position (m)",
    }
}

/// One panel of `channel` with every run that has it (`None` if none has).
pub fn channel_panel(runs: &[HistoryRun], channel: &str, opts: &HistoryOptions) -> Option<Panel> {
    let mut panel: Option<Panel> = None;
    for run in runs {
        let Some(c) = run.channel(channel) else {
            continue;
        };
        let (factor, unit) = display_unit(&c.unit);
        let p = panel.get_or_insert_with(|| Panel {
            title: channel_title(channel),
            x_label: x_label(opts.x).to_string(),
            y_label: axis_label(quantity_of_unit(&c.unit), &unit),
            shaded_label: match opts.x {
                XAxis::Time => "leading wheel over the defect".into(),
                XAxis::Position => "defect".into(),
            },
            ..Panel::default()
        });
        let n = c.values.len().min(run.time_s.len());
        let (lo, hi) = c.window.map_or((0, n), |(a, b)| (a.min(n), (b + 1).min(n)));
        let xs = match opts.x {
            XAxis::Time => &run.time_s[lo..hi],
            XAxis::Position => &run.front_wheel_m[lo..hi],
        };
        let ys: Vec<f64> = c.values[lo..hi].iter().map(|v| v * factor).collect();
        let (x, y) = decimate(xs, &ys, opts.buckets);
        let label = if runs.len() > 1 {
            run.label.clone()
        } else {
            String::new()
        };
        p.series.push(Series::line(label, x, y));
        for s in run.shaded(opts.x) {
            if !p
                .shaded
                .iter()
                .any(|q| (q.0 - s.0).abs() < 1e-9 && (q.1 - s.1).abs() < 1e-9)
            {
                p.shaded.push(s);
            }
        }
    }
    if let Some(p) = panel.as_mut() {
        if p.shaded.is_empty() {
            p.shaded_label.clear();
        }
    }
    panel
}

/// Default layout: (columns, size) for `n` panels.
pub fn layout(n: usize) -> (usize, (u32, u32)) {
    let columns = if n <= 3 { 1 } else { 2 };
    let rows = n.div_ceil(columns) as u32;
    (columns, (900, (rows * 220).max(600)))
}

/// A time-history figure: one panel per channel, every run overlaid (legend by run label when
/// there are several), defect extents shaded.
pub fn history_figure(runs: &[HistoryRun], opts: &HistoryOptions) -> Result<Figure> {
    let first = runs.first().ok_or_else(|| Error::Plot {
        path: "<no input>".into(),
        reason: "no runs to plot: give at least one histories file".into(),
    })?;
    let mut all: Vec<&str> = Vec::new();
    for r in runs {
        for c in &r.channels {
            if !all.contains(&c.name.as_str()) {
                all.push(&c.name);
            }
        }
    }
    let names: Vec<String> = match &opts.channels {
        Some(list) if !list.is_empty() => list.clone(),
        _ => all.iter().map(|s| s.to_string()).collect(),
    };
    let mut panels = Vec::new();
    for name in &names {
        let panel = channel_panel(runs, name, opts).ok_or_else(|| Error::Plot {
            path: first.origin.clone().into(),
            reason: format!(
                "no channel `{name}` in any run; available channels: {} (choose with \
                 `--channels`)",
                all.join(", ")
            ),
        })?;
        panels.push(panel);
    }
    if panels.is_empty() {
        return Err(Error::Plot {
            path: first.origin.clone().into(),
            reason: "the runs have no channels to plot".into(),
        });
    }
    let (columns, size) = layout(panels.len());
    Ok(Figure {
        title: opts.title.clone(),
        columns: opts.columns.unwrap_or(columns),
        size: opts.size.unwrap_or(size),
        panels,
    })
}

/// Reads histories files, labelled by `labels` (one per file) or by [`default_label`].
pub fn read_runs(files: &[std::path::PathBuf], labels: &[String]) -> Result<Vec<HistoryRun>> {
    if !labels.is_empty() && labels.len() != files.len() {
        return Err(Error::Plot {
            path: files.first().cloned().unwrap_or_default(),
            reason: format!(
                "{} labels for {} files: give one label per file in `--labels`, or none",
                labels.len(),
                files.len()
            ),
        });
    }
    files
        .iter()
        .enumerate()
        .map(|(i, f)| HistoryRun::read(f, labels.get(i).cloned()))
        .collect()
}
