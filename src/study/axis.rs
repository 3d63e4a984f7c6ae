//! Axes and points: the values a study varies, and the dotted field paths they vary in the JSON
//! value of the resolved base run. Shared by the planner ([`super::plan`]), the sampled designs
//! and points files ([`super::sampled`]) and the tables ([`super::table`]); it knows none of them.

use std::fmt;

use serde_json::Value;

use crate::error::Error;
use crate::sampling::{DesignInfo, DesignLabel};

/// Column type of an axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxisKind {
    /// Real numbers (Float64).
    Float,
    /// Whole numbers ≥ 0, for integer fields such as seeds and counts (UInt64).
    UInt,
    /// Strings, for enum fields such as `track.mortar.model` (Utf8).
    Str,
}

/// One value of an axis.
#[derive(Debug, Clone, PartialEq)]
pub enum AxisValue {
    /// A real number.
    Float(f64),
    /// A whole number.
    UInt(u64),
    /// A string.
    Str(String),
}

impl AxisValue {
    /// The value as JSON, as set into the run parameters.
    pub fn to_json(&self) -> Value {
        match self {
            AxisValue::Float(x) => Value::from(*x),
            AxisValue::UInt(n) => Value::from(*n),
            AxisValue::Str(s) => Value::from(s.as_str()),
        }
    }
}

impl fmt::Display for AxisValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AxisValue::Float(x) if *x != 0.0 && !(1e-3..1e6).contains(&x.abs()) => {
                write!(f, "{x:e}")
            }
            AxisValue::Float(x) => write!(f, "{x}"),
            AxisValue::UInt(n) => write!(f, "{n}"),
            AxisValue::Str(s) => write!(f, "{s:?}"),
        }
    }
}

/// An expanded axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted field path (also the column name in the output).
    pub path: String,
    /// Column type.
    pub kind: AxisKind,
    /// Values in order.
    pub values: Vec<AxisValue>,
    /// Unit, from the field name's suffix (`_kmh` → km/h, `_m` → m, …), if known.
    pub unit: Option<&'static str>,
}

/// The points of a sampled study or points file, before resolution: the axes (one per
/// parameter, every value in run order) and, optionally, the design.
#[derive(Debug, Clone)]
pub(super) struct Points {
    pub axes: Vec<Axis>,
    pub labels: Vec<DesignLabel>,
    pub design: Option<DesignInfo>,
    pub points_file: Option<String>,
}

/// Unit of a parameter from its field name's suffix, if it has one.
pub fn unit_of_path(path: &str) -> Option<&'static str> {
    const SUFFIXES: [(&str, &str); 19] = [
        ("_n_s_per_m2", "N s/m^2"),
        ("_n_per_m2", "N/m^2"),
        ("_n_s_per_m", "N s/m"),
        ("_n_per_m", "N/m"),
        ("_per_m_kg", "kg/m"),
        ("_kg_m2", "kg m^2"),
        ("_n_m2", "N m^2"),
        ("_m_s2", "m/s^2"),
        ("_kmh", "km/h"),
        ("_hz", "Hz"),
        ("_pa", "Pa"),
        ("_m4", "m^4"),
        ("_m2", "m^2"),
        ("_mm", "mm"),
        ("_kg", "kg"),
        ("_factor", "1"),
        ("_n", "N"),
        ("_s", "s"),
        ("_m", "m"),
    ];
    let last = path.rsplit('.').next().unwrap_or(path);
    SUFFIXES
        .iter()
        .find(|(suffix, _)| last.ends_with(suffix))
        .map(|&(_, unit)| unit)
}

/// What a JSON value is, for messages ("a number", "an object", …).
pub(super) fn kind_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// The value at a dotted path, or a description of why the path does not exist.
pub fn lookup<'a>(root: &'a Value, path: &str) -> std::result::Result<&'a Value, String> {
    let mut here = root;
    let mut walked = String::new();
    for seg in path.split('.') {
        let at = if walked.is_empty() {
            "the run parameters".to_string()
        } else {
            format!("`{walked}`")
        };
        if seg.is_empty() {
            return Err(
                "the path has an empty segment (two dots, or a leading/trailing dot)".into(),
            );
        }
        here = match here {
            Value::Object(map) => map.get(seg).ok_or_else(|| {
                let fields: Vec<&str> = map.keys().map(String::as_str).collect();
                format!("{at} has no field `{seg}` (fields: {})", fields.join(", "))
            })?,
            Value::Array(items) => {
                let i: usize = seg.parse().map_err(|_| {
                    format!("{at} is an array; the next segment must be an index, not `{seg}`")
                })?;
                items.get(i).ok_or_else(|| {
                    if items.is_empty() {
                        format!("{at} is empty in the base run; add an element to `base.{walked}` first")
                    } else {
                        format!(
                            "{at} has {} element(s) in the base run, so index {i} does not exist; \
                             add it to `base.{walked}` first",
                            items.len()
                        )
                    }
                })?
            }
            other => {
                return Err(format!(
                    "{at} is {}, it has no field `{seg}`",
                    kind_name(other)
                ))
            }
        };
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(seg);
    }
    Ok(here)
}

/// Sets `new` at the dotted `path` of the run-file object `file`, whose resolved parameters
/// `resolved` hold the path ([`lookup`] checked it there): object members the file
/// leaves out are created, anything else it leaves out (a list of defaults) is copied from
/// `resolved` first.
pub(super) fn set_in_file(file: &mut Value, resolved: &Value, path: &str, new: Value) {
    let mut here = file;
    let mut there = resolved;
    for seg in path.split('.') {
        there = match there {
            Value::Array(items) => &items[seg.parse::<usize>().expect("path checked by lookup")],
            other => &other[seg],
        };
        here = match here {
            Value::Object(map) => map.entry(seg).or_insert_with(|| match there {
                Value::Object(_) => Value::Object(Default::default()),
                other => other.clone(),
            }),
            Value::Array(items) => {
                &mut items[seg.parse::<usize>().expect("path checked by lookup")]
            }
            _ => unreachable!("path checked by lookup"),
        };
    }
    *here = new;
}

/// Builds refusals that name the study file.
pub(super) struct Refuse<'a> {
    pub file: &'a str,
}

impl Refuse<'_> {
    pub(super) fn at(&self, what: impl Into<String>, reason: impl Into<String>) -> Error {
        Error::Parse {
            file: self.file.to_string(),
            path: what.into(),
            reason: reason.into(),
        }
    }
    pub(super) fn axis(&self, path: &str, reason: impl Into<String>) -> Error {
        self.at(format!("axis '{path}'"), reason)
    }
    pub(super) fn value(
        &self,
        path: &str,
        value: impl fmt::Display,
        reason: impl Into<String>,
    ) -> Error {
        self.at(format!("axis '{path}' value {value}"), reason)
    }
}
