//! The study file (`studies/*.json`) as written by the user: serde structs, unknown fields
//! refused with their path.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};

/// A parameter study: a base run and the axes varied over it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Study {
    /// Name of the study (recorded in the output; a results directory belongs to one name).
    pub name: String,
    /// Free text, ignored by the engine.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The base run: a run-file object (optional `"preset"` plus overrides).
    #[serde(default = "empty_object")]
    pub base: Value,
    /// Axes in file order; the first axis (or zip group) varies slowest. Empty in a sampled
    /// study.
    #[serde(default)]
    pub axes: Vec<AxisSpec>,
    /// Groups of axis paths varied together (equal lengths) instead of crossed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub zip: Vec<Vec<String>>,
    /// Largest number of runs accepted without `--allow-large` (default 100 000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_runs: Option<u64>,
    /// A sampling design over `parameters`, instead of grid `axes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampling: Option<SamplingSpec>,
    /// Sampled parameters (with `sampling`), in design order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parameters: Vec<ParameterSpec>,
    /// Fields set from an axis or sampled parameter: `offset + scale × value`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub derived: Vec<DerivedSpec>,
}

/// `"sampling"`: the design of a sampled study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplingSpec {
    /// The design.
    pub method: crate::sampling::Method,
    /// latin, sobol: number of points; saltelli: base samples N (N (d + 2) runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<u64>,
    /// Seed of the design (ChaCha8); default 0.
    #[serde(default)]
    pub seed: u64,
    /// morris: number of trajectories r (r (d + 1) runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectories: Option<u64>,
    /// morris: grid levels p (even, default 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<u64>,
    /// saltelli: source of the A and B matrices, `sobol` (default) or `latin`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<crate::sampling::SaltelliBase>,
}

/// Distribution names of a sampled parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistributionName {
    /// `low`, `high`.
    Uniform,
    /// `mean`, `std`, optional `clip`.
    Normal,
    /// `low`, `high` with 0 < low.
    LogUniform,
}

/// One sampled parameter as written in the study file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    /// Dotted path of a real-valued field of the run parameters.
    pub path: String,
    /// The distribution.
    pub distribution: DistributionName,
    /// uniform, log_uniform: lower bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    /// uniform, log_uniform: upper bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
    /// normal: mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// normal: standard deviation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    /// normal: optional clamp `[lo, hi]` of the values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<[f64; 2]>,
}

/// A derived field: `path` = `offset` + `scale` × (value of `of`), set at every point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DerivedSpec {
    /// Dotted path of the real-valued field that is set.
    pub path: String,
    /// Path of the axis or sampled parameter it follows.
    pub of: String,
    /// Factor on the value of `of`.
    #[serde(default = "one")]
    pub scale: f64,
    /// Constant term.
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

fn empty_object() -> Value {
    Value::Object(Default::default())
}

/// One axis: a dotted field path of the run parameters and either explicit values or a range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisSpec {
    /// Dotted field path, e.g. `run.speed_kmh`, `track.defects.0.length_m`.
    pub path: String,
    /// Explicit values (numbers, or strings for enum fields such as `track.mortar.model`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<Value>>,
    /// An exact numeric range.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<RangeSpec>,
}

/// An exact range: `from` to `to` (both included) by `step`, or in `count` evenly spaced values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeSpec {
    /// First value.
    pub from: f64,
    /// Last value (included).
    pub to: f64,
    /// Distance between values (> 0; `(to − from)/step` must be a whole number).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
    /// Number of values (≥ 1), `from` and `to` included; may run downward.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
}

impl Study {
    /// Reads and parses a study file; errors name the file and the field path.
    pub fn from_file(path: &Path) -> Result<Study> {
        let text = crate::store::read_text_capped(path, crate::store::MAX_INPUT_FILE_BYTES)?;
        Study::from_json_str(&text, &path.display().to_string())
    }

    /// Parses a study from JSON text; `origin` names the source in errors.
    pub fn from_json_str(text: &str, origin: &str) -> Result<Study> {
        let mut de = serde_json::Deserializer::from_str(text);
        let study: Study = serde_path_to_error::deserialize(&mut de).map_err(|e| Error::Parse {
            file: origin.to_string(),
            path: match e.path().to_string() {
                p if p == "." => "(top level)".to_string(),
                p => p,
            },
            reason: match e.inner().to_string() {
                r if r.starts_with("unknown field `dataset`") => format!(
                    "{r}; a study with a `dataset` section builds detection tables: run it with \
                     `slabtrack dataset`"
                ),
                r => r,
            },
        })?;
        de.end().map_err(|e| Error::Parse {
            file: origin.to_string(),
            path: "(top level)".into(),
            reason: format!("trailing characters after the study object: {e}"),
        })?;
        Ok(study)
    }

    /// The study as a JSON value (what `DIR/study.json` records).
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).expect("study serialises")
    }
}
