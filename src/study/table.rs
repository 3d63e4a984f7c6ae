//! The aggregator's table: one row per run, as Arrow record batches and back.
//!
//! Columns, in order: `run_id`, `plan_index`, one column per axis named by its path (Float64,
//! UInt64 or Utf8), `status`, `reason`, `wall_time_s`, `engine_version`, `params_json`, then
//! every metric (Float64, null for failed runs) in sorted order. A sampled plan adds
//! `design_block`, `design_index`, `design_step` after the axes (role `design`) and its design
//! as the `design` schema metadata (JSON). Units are in the field
//! metadata (`unit`); every field also says its `role` (`id`, `axis`, `run`, `metric`).
//!
//! The points file `sample` writes ([`write_points`]) has the same axis and design columns.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};

use super::axis::{AxisKind, AxisValue};
use super::plan::Plan;
use crate::error::{Error, Result};
use crate::solve::Histories;
use crate::ENGINE_VERSION;

/// Outcome of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The run finished; its metrics are set.
    Ok,
    /// The run was refused or failed at run time; `reason` says why.
    Failed,
}

impl Status {
    /// `ok` or `failed`, as stored.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Failed => "failed",
        }
    }
}

/// One stored row (the axis values and parameters come from the plan).
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Position in the plan.
    pub plan_index: u64,
    /// Run id.
    pub run_id: String,
    /// Outcome.
    pub status: Status,
    /// Why the run failed (`None` for ok runs).
    pub reason: Option<String>,
    /// Wall time of the run: preparation, integration and histories (s).
    pub wall_time_s: f64,
    /// Engine version that produced the row.
    pub engine_version: String,
    /// Metrics of an ok run (empty for a failed one).
    pub metrics: BTreeMap<String, f64>,
}

/// Unit of every metric seen so far, by metric name.
pub type Units = BTreeMap<String, String>;

/// Columns that are neither axes nor metrics.
pub const RUN_COLUMNS: [&str; 7] = [
    "run_id",
    "plan_index",
    "status",
    "reason",
    "wall_time_s",
    "engine_version",
    "params_json",
];

/// Units of the metrics of a run (docs/model.md §10): a channel's statistics carry the channel's
/// unit; the contact-force factors are dimensionless (`1`), `contact_loss_steps` counts steps.
pub fn metric_units(metrics: &BTreeMap<String, f64>, histories: &Histories) -> Units {
    let mut units = Units::new();
    for c in &histories.channels {
        for stat in ["max", "min", "peak", "rms", "std"] {
            units.insert(format!("{}_{stat}", c.name), c.unit.to_string());
        }
    }
    metrics
        .keys()
        .map(|k| {
            let unit = units.get(k).cloned().unwrap_or_else(|| {
                if k == "contact_loss_steps" {
                    "steps"
                } else {
                    "1"
                }
                .to_string()
            });
            (k.clone(), unit)
        })
        .collect()
}

fn field(name: &str, dt: DataType, nullable: bool, role: &str, unit: Option<&str>) -> Field {
    let mut meta = BTreeMap::from([("role".to_string(), role.to_string())]);
    if let Some(u) = unit {
        meta.insert("unit".to_string(), u.to_string());
    }
    Field::new(name, dt, nullable).with_metadata(meta)
}

/// The axis columns (role `axis`) and, for a design, the `design_block`, `design_index` and
/// `design_step` columns (role `design`) of the runs at `indices`.
pub fn point_columns(plan: &Plan, indices: &[u64]) -> (Vec<Field>, Vec<ArrayRef>) {
    let mut fields = Vec::new();
    let mut columns: Vec<ArrayRef> = Vec::new();
    for (i, axis) in plan.axes.iter().enumerate() {
        let values = indices.iter().map(|&k| &plan.runs[k as usize].varied[i]);
        let (dt, col): (DataType, ArrayRef) = match axis.kind {
            AxisKind::Float => (
                DataType::Float64,
                Arc::new(Float64Array::from_iter_values(values.map(|v| match v {
                    AxisValue::Float(x) => *x,
                    _ => f64::NAN,
                }))),
            ),
            AxisKind::UInt => (
                DataType::UInt64,
                Arc::new(UInt64Array::from_iter_values(values.map(|v| match v {
                    AxisValue::UInt(n) => *n,
                    _ => 0,
                }))),
            ),
            AxisKind::Str => (
                DataType::Utf8,
                Arc::new(StringArray::from_iter_values(values.map(|v| match v {
                    AxisValue::Str(s) => s.as_str(),
                    _ => "",
                }))),
            ),
        };
        fields.push(field(&axis.path, dt, false, "axis", axis.unit));
        columns.push(col);
    }
    if !plan.labels.is_empty() {
        let labels = || indices.iter().map(|&k| &plan.labels[k as usize]);
        fields.extend([
            field("design_block", DataType::Utf8, false, "design", None),
            field("design_index", DataType::UInt64, false, "design", None),
            field("design_step", DataType::UInt64, false, "design", None),
        ]);
        columns.extend([
            Arc::new(StringArray::from_iter_values(
                labels().map(|l| l.block.as_str()),
            )) as ArrayRef,
            Arc::new(UInt64Array::from_iter_values(labels().map(|l| l.index))),
            Arc::new(UInt64Array::from_iter_values(labels().map(|l| l.step))),
        ]);
    }
    (fields, columns)
}

/// Schema metadata of a plan's tables: engine version, study name, the resolved parameters of
/// the study's base run (`base_params`, JSON; each row's own are in `params_json`) and, for a
/// design, the design (`design`, JSON) and points file (`points_file`).
pub fn plan_metadata(plan: &Plan) -> BTreeMap<String, String> {
    let mut meta = BTreeMap::from([
        ("engine_version".to_string(), ENGINE_VERSION.to_string()),
        ("study".to_string(), plan.study.name.clone()),
        ("base_params".to_string(), plan.base_json.to_string()),
    ]);
    if let Some(d) = &plan.design {
        let text = serde_json::to_string(d).expect("design serialises");
        meta.insert(crate::sensitivity::file::DESIGN_KEY.to_string(), text);
    }
    if let Some(p) = &plan.points_file {
        meta.insert("points_file".to_string(), p.clone());
    }
    meta
}

/// Writes the points of a sampled plan for external evaluation: one column per parameter,
/// the `design_*` columns, and `run_id`; the design in the schema metadata (`design`).
pub fn write_points(plan: &Plan, path: &Path) -> Result<()> {
    let indices: Vec<u64> = plan.runs.iter().map(|r| r.index).collect();
    let (mut fields, mut columns) = point_columns(plan, &indices);
    fields.push(Field::new("run_id", DataType::Utf8, false));
    columns.push(Arc::new(StringArray::from_iter_values(
        plan.runs.iter().map(|r| r.run_id.as_str()),
    )));
    let schema = Arc::new(Schema::new(fields).with_metadata(plan_metadata(plan)));
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| Error::Store {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    crate::store::write_parquet_atomic(path, schema, &[batch])
}

/// The record batch of `rows` (metric columns: the union over the rows, sorted).
pub fn to_batch(plan: &Plan, rows: &[&Row], units: &Units, path: &Path) -> Result<RecordBatch> {
    let store_err = |e: arrow::error::ArrowError| Error::Store {
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut fields = vec![
        field("run_id", DataType::Utf8, false, "id", None),
        field("plan_index", DataType::UInt64, false, "id", None),
    ];
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.run_id.as_str()),
        )),
        Arc::new(UInt64Array::from_iter_values(
            rows.iter().map(|r| r.plan_index),
        )),
    ];
    let indices: Vec<u64> = rows.iter().map(|r| r.plan_index).collect();
    let (point_fields, point_cols) = point_columns(plan, &indices);
    fields.extend(point_fields);
    columns.extend(point_cols);
    fields.extend([
        field("status", DataType::Utf8, false, "run", None),
        field("reason", DataType::Utf8, true, "run", None),
        field("wall_time_s", DataType::Float64, false, "run", Some("s")),
        field("engine_version", DataType::Utf8, false, "run", None),
        field("params_json", DataType::Utf8, false, "run", None),
    ]);
    columns.extend([
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.status.as_str()),
        )) as ArrayRef,
        Arc::new(StringArray::from(
            rows.iter().map(|r| r.reason.as_deref()).collect::<Vec<_>>(),
        )),
        Arc::new(Float64Array::from_iter_values(
            rows.iter().map(|r| r.wall_time_s),
        )),
        Arc::new(StringArray::from_iter_values(
            rows.iter().map(|r| r.engine_version.as_str()),
        )),
        Arc::new(StringArray::from_iter_values(
            rows.iter()
                .map(|r| plan.runs[r.plan_index as usize].params_json.as_str()),
        )),
    ]);
    let mut names: Vec<&str> = rows
        .iter()
        .flat_map(|r| r.metrics.keys().map(String::as_str))
        .collect();
    names.sort_unstable();
    names.dedup();
    for name in names {
        let unit = units.get(name).map_or("1", String::as_str);
        fields.push(field(name, DataType::Float64, true, "metric", Some(unit)));
        columns.push(Arc::new(Float64Array::from(
            rows.iter()
                .map(|r| r.metrics.get(name).copied())
                .collect::<Vec<_>>(),
        )));
    }
    let schema = Arc::new(Schema::new(fields).with_metadata(plan_metadata(plan)));
    RecordBatch::try_new(schema, columns).map_err(store_err)
}

fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str, path: &Path) -> Result<&'a T> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| Error::Store {
            path: path.to_path_buf(),
            reason: format!(
                "column `{name}` is missing or of the wrong type; this is not a slabtrack \
                 metrics file (move it away and rerun)"
            ),
        })
}

/// Reads the rows of a metrics file written by [`to_batch`]; rows whose run id is not in the
/// plan are skipped. Returns the rows (with the plan's index) and the metric units. A run id
/// at several plan indices (a point repeated in a design) takes the stored `plan_index` when
/// that is one of them.
pub fn read_rows(plan: &Plan, path: &Path) -> Result<(Vec<Row>, Units)> {
    let mut index: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for r in &plan.runs {
        index.entry(r.run_id.as_str()).or_default().push(r.index);
    }
    let mut rows = Vec::new();
    let mut units = Units::new();
    for batch in crate::store::read_parquet(path)? {
        let schema = batch.schema();
        let metric_cols: Vec<(&str, &Float64Array)> = schema
            .fields()
            .iter()
            .filter(|f| f.metadata().get("role").map(String::as_str) == Some("metric"))
            .map(|f| {
                if let Some(u) = f.metadata().get("unit") {
                    units.insert(f.name().clone(), u.clone());
                }
                column::<Float64Array>(&batch, f.name(), path).map(|c| (f.name().as_str(), c))
            })
            .collect::<Result<_>>()?;
        let ids = column::<StringArray>(&batch, "run_id", path)?;
        let status = column::<StringArray>(&batch, "status", path)?;
        let reason = column::<StringArray>(&batch, "reason", path)?;
        let wall = column::<Float64Array>(&batch, "wall_time_s", path)?;
        let version = column::<StringArray>(&batch, "engine_version", path)?;
        let stored_index = column::<UInt64Array>(&batch, "plan_index", path)?;
        for i in 0..batch.num_rows() {
            let Some(at) = index.get(ids.value(i)) else {
                continue;
            };
            let stored = stored_index.value(i);
            let plan_index = if at.contains(&stored) { stored } else { at[0] };
            let status = match status.value(i) {
                "ok" => Status::Ok,
                _ => Status::Failed,
            };
            let metrics = metric_cols
                .iter()
                .filter(|(_, c)| c.is_valid(i))
                .map(|(name, c)| (name.to_string(), c.value(i)))
                .collect();
            rows.push(Row {
                plan_index,
                run_id: ids.value(i).to_string(),
                status,
                reason: reason.is_valid(i).then(|| reason.value(i).to_string()),
                wall_time_s: wall.value(i),
                engine_version: version.value(i).to_string(),
                metrics,
            });
        }
    }
    Ok((rows, units))
}
