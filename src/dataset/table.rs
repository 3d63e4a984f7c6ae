//! The dataset tables as Arrow record batches (one batch per run and table) and where their
//! files go.
//!
//! Layout: `DIR/<table>/<key>=<value>/…/run-<run_id>.parquet`, a Hive-partitioned dataset per
//! table (`onboard`, `wayside`) keyed by the partition axes; every file holds the rows of one
//! run and, in its schema metadata, the engine version, the study, the run id, the run's full
//! resolved parameters (`params`), the `dataset` section and the run info. The partition axes
//! are also ordinary columns inside every file, named by their full path.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BooleanArray, Float64Array, ListArray, RecordBatch, StringArray, UInt64Array,
};
use arrow::datatypes::{Field, Float64Type, Schema};

use super::features::{band_name, Features, SCALAR_NAMES};
use super::labels::Labels;
use super::sensors::{Extracted, Instance};
use super::spec::DatasetPlan;
use crate::error::{Error, Result};
use crate::study::table::{plan_metadata, point_columns};
use crate::study::AxisValue;
use crate::study::PlannedRun;

/// The two tables.
pub const TABLES: [&str; 2] = ["onboard", "wayside"];

/// Path of a run's file in `table` (`onboard` or `wayside`).
pub fn run_file(ds: &DatasetPlan, dir: &Path, table: &str, run: &PlannedRun) -> PathBuf {
    let mut path = dir.join(table);
    for (axis, key) in &ds.partitions {
        let value = match &run.varied[*axis] {
            AxisValue::Float(x) => format!("{x}"),
            AxisValue::UInt(n) => n.to_string(),
            AxisValue::Str(s) => s.clone(),
        };
        path.push(format!("{key}={value}"));
    }
    path.join(format!("run-{}.parquet", run.run_id))
}

/// Columns being built, with their fields.
#[derive(Default)]
struct Columns {
    fields: Vec<Field>,
    columns: Vec<ArrayRef>,
}

impl Columns {
    fn push(&mut self, name: &str, col: ArrayRef, nullable: bool, role: &str, unit: Option<&str>) {
        let mut meta = BTreeMap::from([("role".to_string(), role.to_string())]);
        if let Some(u) = unit {
            meta.insert("unit".to_string(), u.to_string());
        }
        self.fields
            .push(Field::new(name, col.data_type().clone(), nullable).with_metadata(meta));
        self.columns.push(col);
    }

    fn f64(&mut self, name: &str, v: impl Iterator<Item = f64>, role: &str, unit: &str) {
        let col = Arc::new(Float64Array::from_iter_values(v));
        self.push(name, col, false, role, Some(unit));
    }

    fn opt_f64(
        &mut self,
        name: &str,
        v: impl Iterator<Item = Option<f64>>,
        role: &str,
        unit: &str,
    ) {
        let col = Arc::new(Float64Array::from(v.collect::<Vec<_>>()));
        self.push(name, col, true, role, Some(unit));
    }

    fn u64(&mut self, name: &str, v: impl Iterator<Item = u64>, role: &str) {
        let col = Arc::new(UInt64Array::from_iter_values(v));
        self.push(name, col, false, role, None);
    }

    fn labels<'a>(&mut self, labels: impl Iterator<Item = &'a Labels> + Clone) {
        let l = || labels.clone();
        self.f64("defect_overlap_m", l().map(|x| x.overlap_m), "label", "m");
        let frac = l().map(|x| x.overlap_fraction);
        self.f64("defect_overlap_fraction", frac, "label", "1");
        let k = l().map(|x| x.stiffness_factor);
        self.f64("defect_stiffness_factor", k, "label", "1");
        let present = Arc::new(BooleanArray::from(
            l().map(|x| x.present).collect::<Vec<_>>(),
        ));
        self.push("defect_present", present, false, "label", None);
        self.opt_f64("defect_distance_m", l().map(|x| x.distance_m), "label", "m");
    }

    /// Feature columns of every sensor: `{column}_{feature}`; `features[row][sensor]`.
    fn features(
        &mut self,
        instances: &[Instance],
        features: &[&[Features]],
        bands: &[(f64, Option<f64>)],
    ) {
        for (s, inst) in instances.iter().enumerate() {
            let unit = inst.sensor.unit();
            let energy_unit = format!("({unit})^2 s");
            let f = || features.iter().map(move |row| &row[s]);
            let p = &inst.column;
            for name in SCALAR_NAMES {
                let col = format!("{p}_{name}");
                match name {
                    "mean" => self.f64(&col, f().map(|x| x.mean), "feature", unit),
                    "std" => self.f64(&col, f().map(|x| x.std), "feature", unit),
                    "rms" => self.f64(&col, f().map(|x| x.rms), "feature", unit),
                    "peak" => self.f64(&col, f().map(|x| x.peak), "feature", unit),
                    "peak_to_peak" => self.f64(&col, f().map(|x| x.peak_to_peak), "feature", unit),
                    "crest_factor" => {
                        self.opt_f64(&col, f().map(|x| x.crest_factor), "feature", "1")
                    }
                    "skewness" => self.opt_f64(&col, f().map(|x| x.skewness), "feature", "1"),
                    "kurtosis" => self.opt_f64(&col, f().map(|x| x.kurtosis), "feature", "1"),
                    "dominant_frequency_hz" => {
                        self.opt_f64(&col, f().map(|x| x.dominant_frequency_hz), "feature", "Hz")
                    }
                    "samples" => self.u64(&col, f().map(|x| x.samples as u64), "feature"),
                    _ => unreachable!("every scalar feature has a column"),
                }
            }
            for (b, &(lo, hi)) in bands.iter().enumerate() {
                let col = format!("{p}_{}", band_name(lo, hi));
                self.f64(&col, f().map(|x| x.band_energy[b]), "feature", &energy_unit);
            }
        }
    }

    fn raw(&mut self, instances: &[Instance], raw: &[&[Vec<f64>]]) {
        for (s, inst) in instances.iter().enumerate() {
            let lists = raw
                .iter()
                .map(|row| Some(row[s].iter().map(|&v| Some(v)).collect::<Vec<_>>()));
            let col = Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(lists));
            let name = format!("{}_raw", inst.column);
            self.push(&name, col, false, "raw", Some(inst.sensor.unit()));
        }
    }

    fn batch(self, meta: BTreeMap<String, String>, path: &Path) -> Result<RecordBatch> {
        let schema = Arc::new(Schema::new(self.fields).with_metadata(meta));
        RecordBatch::try_new(schema, self.columns).map_err(|e| Error::Store {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }
}

/// Id and axis columns of `rows` rows of `run`, then `channel_set`.
fn head(ds: &DatasetPlan, run: &PlannedRun, channel_sets: Vec<String>) -> Columns {
    let rows = channel_sets.len();
    let mut c = Columns::default();
    let ids = Arc::new(StringArray::from_iter_values(std::iter::repeat_n(
        run.run_id.as_str(),
        rows,
    )));
    c.push("run_id", ids, false, "id", None);
    c.u64("plan_index", std::iter::repeat_n(run.index, rows), "id");
    let (fields, cols) = point_columns(&ds.plan, &vec![run.index; rows]);
    c.fields.extend(fields);
    c.columns.extend(cols);
    let sets = Arc::new(StringArray::from_iter_values(channel_sets));
    c.push("channel_set", sets, false, "id", None);
    c
}

/// Schema metadata of a run's files.
fn metadata(
    ds: &DatasetPlan,
    run: &PlannedRun,
    ex: &Extracted,
    table: &str,
) -> BTreeMap<String, String> {
    let mut meta = plan_metadata(&ds.plan);
    meta.insert("table".into(), table.into());
    meta.insert("run_id".into(), run.run_id.clone());
    meta.insert("params".into(), run.params_json.clone());
    meta.insert(
        "dataset".into(),
        serde_json::to_string(&ds.spec).expect("dataset section serialises"),
    );
    // The run info without its wall times, so that the file is reproducible to the bit.
    let mut info = serde_json::to_value(&ex.output.info).expect("run info serialises");
    if let Some(o) = info.as_object_mut() {
        o.remove("preparation_time_s");
        o.remove("integration_time_s");
    }
    meta.insert("run_info".into(), info.to_string());
    meta.insert("sample_interval_s".into(), format!("{:e}", ex.dt_s));
    meta
}

/// The `onboard` batch of a run (None when the dataset has no on-board sensors).
pub fn onboard_batch(
    ds: &DatasetPlan,
    run: &PlannedRun,
    ex: &Extracted,
    path: &Path,
) -> Result<Option<RecordBatch>> {
    let Some((instances, rows)) = &ex.onboard else {
        return Ok(None);
    };
    let mut c = head(ds, run, vec!["onboard".to_string(); rows.len()]);
    c.u64(
        "window_index",
        rows.iter().map(|r| r.window.index),
        "window",
    );
    c.f64(
        "window_start_m",
        rows.iter().map(|r| r.window.start_m),
        "window",
        "m",
    );
    c.f64(
        "window_end_m",
        rows.iter().map(|r| r.window.end_m),
        "window",
        "m",
    );
    c.f64(
        "window_centre_m",
        rows.iter().map(|r| r.window.centre_m()),
        "window",
        "m",
    );
    c.labels(rows.iter().map(|r| &r.labels));
    let feats: Vec<&[Features]> = rows.iter().map(|r| r.features.as_slice()).collect();
    c.features(instances, &feats, &ds.spec.features.bands_hz);
    if ds.spec.features.raw {
        let raw: Vec<&[Vec<f64>]> = rows.iter().map(|r| r.raw.as_slice()).collect();
        c.raw(instances, &raw);
    }
    c.batch(metadata(ds, run, ex, "onboard"), path).map(Some)
}

/// The `wayside` batch of a run (None when the dataset has no wayside sensors).
pub fn wayside_batch(
    ds: &DatasetPlan,
    run: &PlannedRun,
    ex: &Extracted,
    path: &Path,
) -> Result<Option<RecordBatch>> {
    let Some((instances, rows)) = &ex.wayside else {
        return Ok(None);
    };
    let sets = rows
        .iter()
        .map(|r| format!("wayside_{}", crate::params::position_label(r.sensor_m)))
        .collect();
    let mut c = head(ds, run, sets);
    c.f64(
        "sensor_position_m",
        rows.iter().map(|r| r.sensor_m),
        "window",
        "m",
    );
    c.u64(
        "window_index",
        rows.iter().map(|r| r.window.index),
        "window",
    );
    c.f64(
        "passage_time_s",
        rows.iter().map(|r| r.window.passage_s),
        "window",
        "s",
    );
    c.f64(
        "window_start_s",
        rows.iter().map(|r| r.window.start_s),
        "window",
        "s",
    );
    c.f64(
        "window_end_s",
        rows.iter().map(|r| r.window.end_s),
        "window",
        "s",
    );
    c.f64(
        "zone_start_m",
        rows.iter().map(|r| r.zone_m.0),
        "window",
        "m",
    );
    c.f64("zone_end_m", rows.iter().map(|r| r.zone_m.1), "window", "m");
    c.labels(rows.iter().map(|r| &r.labels));
    let feats: Vec<&[Features]> = rows.iter().map(|r| r.features.as_slice()).collect();
    c.features(instances, &feats, &ds.spec.features.bands_hz);
    if ds.spec.features.raw {
        let raw: Vec<&[Vec<f64>]> = rows.iter().map(|r| r.raw.as_slice()).collect();
        c.raw(instances, &raw);
    }
    c.batch(metadata(ds, run, ex, "wayside"), path).map(Some)
}
