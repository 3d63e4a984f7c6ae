//! `analyze` at the file level: design observations read from a `metrics.parquet` (its
//! `design` schema metadata and `design_*`, `status` and metric columns), and the index table
//! written as JSON and Parquet and printed.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};

use super::{Analysis, Indices, Observation};
use crate::error::{Error, Result};
use crate::sampling::{DesignInfo, DesignLabel};
use crate::store;

/// Schema-metadata key holding the [`DesignInfo`] JSON.
pub const DESIGN_KEY: &str = "design";

/// The rows of a metrics file, as design points.
#[derive(Debug, Clone)]
pub struct DesignTable {
    /// The file read.
    pub path: PathBuf,
    /// The design, from the schema metadata.
    pub design: DesignInfo,
    /// Labels of every row, in file order.
    pub labels: Vec<DesignLabel>,
    /// `true` for rows with `status` = `ok`.
    pub ok: Vec<bool>,
    /// `reason` of every row (failed rows).
    pub reasons: Vec<Option<String>>,
    /// Names of the metric columns (role `metric`), in file order.
    pub metrics: Vec<String>,
    batches: Vec<RecordBatch>,
}

fn refuse(path: &Path, what: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::Parse {
        file: path.display().to_string(),
        path: what.into(),
        reason: reason.into(),
    }
}

fn column<'a, T: 'static>(b: &'a RecordBatch, name: &str, ty: &str, path: &Path) -> Result<&'a T> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| {
            refuse(
                path,
                format!("column `{name}`"),
                format!("missing or not {ty}; analyze needs a metrics.parquet of a sampled study"),
            )
        })
}

impl DesignTable {
    /// Reads `path` (a `metrics.parquet` written by `run` for a sampled study).
    pub fn read(path: &Path) -> Result<DesignTable> {
        let (schema, batches) = store::read_parquet_with_schema(path)?;
        let text = schema.metadata().get(DESIGN_KEY).ok_or_else(|| {
            refuse(
                path,
                format!("schema metadata `{DESIGN_KEY}`"),
                "missing: these results come from a grid study (or a points file without a \
                 design); analyze needs a study sampled with \"saltelli\" or \"morris\"",
            )
        })?;
        let design: DesignInfo = serde_json::from_str(text).map_err(|e| {
            refuse(
                path,
                format!("schema metadata `{DESIGN_KEY}`"),
                e.to_string(),
            )
        })?;
        let metrics = schema
            .fields()
            .iter()
            .filter(|f| f.metadata().get("role").map(String::as_str) == Some("metric"))
            .map(|f| f.name().clone())
            .collect();
        let mut t = DesignTable {
            path: path.to_path_buf(),
            design,
            labels: Vec::new(),
            ok: Vec::new(),
            reasons: Vec::new(),
            metrics,
            batches: Vec::new(),
        };
        for b in &batches {
            let block = column::<StringArray>(b, "design_block", "Utf8", path)?;
            let index = column::<UInt64Array>(b, "design_index", "UInt64", path)?;
            let step = column::<UInt64Array>(b, "design_step", "UInt64", path)?;
            let status = column::<StringArray>(b, "status", "Utf8", path)?;
            let reason = column::<StringArray>(b, "reason", "Utf8", path)?;
            for i in 0..b.num_rows() {
                t.labels.push(DesignLabel {
                    block: block.value(i).to_string(),
                    index: index.value(i),
                    step: step.value(i),
                });
                t.ok.push(status.value(i) == "ok");
                t.reasons
                    .push(reason.is_valid(i).then(|| reason.value(i).to_string()));
            }
        }
        t.batches = batches;
        Ok(t)
    }

    /// The observations of `metric` (failed rows and nulls give `None`); refuses a name that
    /// is not a metric column, listing the metric columns.
    pub fn observations(&self, metric: &str) -> Result<Vec<Observation>> {
        if !self.metrics.iter().any(|m| m == metric) {
            let close: Vec<&str> = self
                .metrics
                .iter()
                .map(String::as_str)
                .filter(|m| metric.split('_').any(|w| w.len() > 2 && m.contains(w)))
                .collect();
            let (which, list) = if close.is_empty() {
                ("metric columns", self.metrics.join(", "))
            } else {
                ("similar metric columns", close.join(", "))
            };
            return Err(refuse(
                &self.path,
                format!("--metric '{metric}'"),
                format!("no such metric column; {which}: {list}"),
            ));
        }
        let mut values = Vec::with_capacity(self.labels.len());
        for b in &self.batches {
            let c = column::<Float64Array>(b, metric, "Float64", &self.path)?;
            values.extend((0..b.num_rows()).map(|i| c.is_valid(i).then(|| c.value(i))));
        }
        Ok(self
            .labels
            .iter()
            .zip(&self.ok)
            .zip(values)
            .map(|((label, &ok), v)| Observation {
                label: label.clone(),
                value: v.filter(|_| ok),
            })
            .collect())
    }
}

/// `DIR/sensitivity_<metric>.json` and `.parquet`: where [`write_report`] puts an analysis.
pub fn report_paths(dir: &Path, metric: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("sensitivity_{metric}.json")),
        dir.join(format!("sensitivity_{metric}.parquet")),
    )
}

/// Writes an analysis as JSON (everything) and Parquet (one row per parameter, the analysis
/// without its table in the schema metadata `analysis`), atomically; returns both paths.
pub fn write_report(dir: &Path, a: &Analysis) -> Result<(PathBuf, PathBuf)> {
    let (json_path, parquet_path) = report_paths(dir, &a.metric);
    let doc = serde_json::json!({ "engine_version": crate::ENGINE_VERSION, "analysis": a });
    store::write_json_atomic(&json_path, &doc)?;
    let (names, params, cols): (Vec<&str>, Vec<&str>, Vec<Vec<f64>>) = match &a.indices {
        Indices::Sobol { indices, .. } => (
            vec!["s1", "s1_low", "s1_high", "st", "st_low", "st_high"],
            indices.iter().map(|x| x.parameter.as_str()).collect(),
            indices
                .iter()
                .map(|x| vec![x.s1, x.s1_low, x.s1_high, x.st, x.st_low, x.st_high])
                .collect(),
        ),
        Indices::Morris { indices, .. } => (
            vec!["mu_star", "mu_star_low", "mu_star_high", "mu", "sigma"],
            indices.iter().map(|x| x.parameter.as_str()).collect(),
            indices
                .iter()
                .map(|x| vec![x.mu_star, x.mu_star_low, x.mu_star_high, x.mu, x.sigma])
                .collect(),
        ),
    };
    let mut fields = vec![Field::new("parameter", DataType::Utf8, false)];
    let mut arrays: Vec<ArrayRef> = vec![Arc::new(StringArray::from(params))];
    for (k, name) in names.iter().enumerate() {
        fields.push(Field::new(*name, DataType::Float64, false));
        arrays.push(Arc::new(Float64Array::from_iter_values(
            cols.iter().map(|row| row[k]),
        )));
    }
    let mut head = doc["analysis"].clone();
    if let Some(m) = head.as_object_mut() {
        m.remove("indices");
    }
    let meta = [
        ("analysis".to_string(), head.to_string()),
        ("metric".to_string(), a.metric.clone()),
        (
            "engine_version".to_string(),
            crate::ENGINE_VERSION.to_string(),
        ),
    ];
    let schema =
        Arc::new(Schema::new(fields).with_metadata(std::collections::BTreeMap::from(meta)));
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| Error::Store {
        path: parquet_path.clone(),
        reason: e.to_string(),
    })?;
    store::write_parquet_atomic(&parquet_path, schema, &[batch])?;
    Ok((json_path, parquet_path))
}

/// The failed rows of the table (at most `max`), one line each: block, index, step, reason;
/// `None` when every run is ok.
pub fn format_failures(t: &DesignTable, max: usize) -> Option<String> {
    let failed: Vec<usize> = (0..t.ok.len()).filter(|&i| !t.ok[i]).collect();
    if failed.is_empty() {
        return None;
    }
    let mut out = format!("{}: {} run(s) failed:\n", t.path.display(), failed.len());
    for &i in failed.iter().take(max) {
        let l = &t.labels[i];
        let why = t.reasons[i].as_deref().unwrap_or("no reason recorded");
        out += &format!("  {} j={} step {}: {why}\n", l.block, l.index, l.step);
    }
    if failed.len() > max {
        out += &format!("  … {} more\n", failed.len() - max);
    }
    Some(out)
}

/// The groups an analysis dropped (at most `max` listed), or `None` if it used every group.
pub fn format_dropped(a: &Analysis, max: usize) -> Option<String> {
    if a.dropped.is_empty() {
        return None;
    }
    let shown: Vec<String> = a
        .dropped
        .iter()
        .take(max)
        .map(|g| {
            let mut parts: Vec<String> = g.failed.iter().map(|b| format!("{b} failed")).collect();
            parts.extend(g.missing.iter().map(|b| format!("{b} missing")));
            format!("{} ({})", g.index, parts.join(", "))
        })
        .collect();
    Some(format!(
        "{}: dropped {} of {} incomplete design group(s) ({} failed, {} missing point(s)): {}{}\n",
        a.metric,
        a.dropped.len(),
        a.groups,
        a.failed_points(),
        a.missing_points(),
        shown.join("; "),
        if a.dropped.len() > max { "; …" } else { "" }
    ))
}

/// The index table of an analysis as text (what `analyze` prints).
pub fn format_table(a: &Analysis) -> String {
    let mut out = format!(
        "{}: {} design, {} of {} groups used",
        a.metric,
        a.method.as_str(),
        a.groups_used,
        a.groups
    );
    let level = (a.bootstrap.confidence * 100.0).round();
    match &a.indices {
        Indices::Sobol { variance, indices } => {
            out += &format!(", V = {variance:.4e}; {level} % bootstrap intervals\n");
            out += &format!(
                "{:<36} {:>8} {:>19} {:>8} {:>19}\n",
                "parameter", "S1", "S1 interval", "ST", "ST interval"
            );
            for x in indices {
                out += &format!(
                    "{:<36} {:>8.4} [{:>7.4}, {:>7.4}] {:>8.4} [{:>7.4}, {:>7.4}]\n",
                    x.parameter, x.s1, x.s1_low, x.s1_high, x.st, x.st_low, x.st_high
                );
            }
        }
        Indices::Morris { delta, indices } => {
            out += &format!(
                ", Δ = {delta:.4}; effects per full parameter range; {level} % intervals of μ*\n"
            );
            out += &format!(
                "{:<36} {:>11} {:>25} {:>11} {:>11}\n",
                "parameter", "mu*", "mu* interval", "mu", "sigma"
            );
            for x in indices {
                out += &format!(
                    "{:<36} {:>11.4e} [{:>11.4e}, {:>11.4e}] {:>11.4e} {:>11.4e}\n",
                    x.parameter, x.mu_star, x.mu_star_low, x.mu_star_high, x.mu, x.sigma
                );
            }
        }
    }
    out
}
