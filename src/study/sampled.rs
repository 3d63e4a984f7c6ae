//! Sampled studies and points files: `"sampling"` + `"parameters"` turned into explicit points
//! ([`design_points`]), points read from a Parquet file ([`read_points`]) and written by
//! `sample` ([`write_points`]), and `"derived"` fields ([`check_derived`]).
//!
//! A sampled study has no grid: its parameters are drawn jointly by the design, so mixing
//! `axes` (or `zip`) with `sampling` is refused. Each point is then resolved and validated like
//! a grid point, and run ids are computed the same way.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, AsArray, RecordBatch, StringArray};
use arrow::datatypes::{
    ArrowPrimitiveType, DataType, Field, Float64Type, Int64Type, Schema, UInt64Type,
};
use serde_json::Value;

use super::plan::{
    kind_name, lookup, unit_of_path, Axis, AxisKind, AxisValue, Plan, Points, Refuse,
};
use super::spec::{DerivedSpec, DistributionName, ParameterSpec, Study};
use super::table::{plan_metadata, point_columns};
use crate::error::{Error, Result};
use crate::sampling::{sobol, DesignInfo, DesignLabel, Distribution, Method, Parameter};
use crate::sensitivity::file::DESIGN_KEY;
use crate::store;

/// Columns of a points file that are not parameters.
const DESIGN_COLUMNS: [&str; 3] = ["design_block", "design_index", "design_step"];
const IGNORED_COLUMNS: [&str; 2] = ["run_id", "plan_index"];

/// The distribution of a parameter as written, checked.
fn distribution(r: &Refuse, p: &ParameterSpec) -> Result<Distribution> {
    let at = || format!("parameter '{}'", p.path);
    let need = |name: &str, v: Option<f64>| {
        v.ok_or_else(|| {
            r.at(
                at(),
                format!("a {:?} distribution needs `{name}`", p.distribution),
            )
        })
    };
    let refuse_extra = |names: &[(&str, bool)]| -> Result<()> {
        match names.iter().find(|(_, given)| *given) {
            Some((name, _)) => Err(r.at(
                at(),
                format!(
                    "`{name}` does not apply to a {} distribution",
                    serde_json::to_value(p.distribution).unwrap_or_default()
                ),
            )),
            None => Ok(()),
        }
    };
    let d = match p.distribution {
        DistributionName::Uniform | DistributionName::LogUniform => {
            refuse_extra(&[
                ("mean", p.mean.is_some()),
                ("std", p.std.is_some()),
                ("clip", p.clip.is_some()),
            ])?;
            let (low, high) = (need("low", p.low)?, need("high", p.high)?);
            if p.distribution == DistributionName::Uniform {
                Distribution::Uniform { low, high }
            } else {
                Distribution::LogUniform { low, high }
            }
        }
        DistributionName::Normal => {
            refuse_extra(&[("low", p.low.is_some()), ("high", p.high.is_some())])?;
            Distribution::Normal {
                mean: need("mean", p.mean)?,
                std: need("std", p.std)?,
                clip: p.clip,
            }
        }
    };
    d.check().map_err(|why| r.at(at(), why))?;
    Ok(d)
}

/// Checks that `path` names a real-valued field of the base run.
fn real_field(r: &Refuse, what: String, base: &Value, path: &str) -> Result<()> {
    let at = lookup(base, path)
        .map_err(|why| r.at(what.clone(), format!("unknown field path: {why}")))?;
    match at {
        Value::Number(n) if !n.is_u64() => Ok(()),
        Value::Number(_) => Err(r.at(
            what,
            format!("`{path}` takes whole numbers; sample real-valued fields only (grid it with an axis instead)"),
        )),
        other => Err(r.at(
            what,
            format!("`{path}` is {} in the run parameters; only real-valued (number) fields can be sampled or derived", kind_name(other)),
        )),
    }
}

/// The design of a sampled study, checked.
fn design_info(r: &Refuse, study: &Study, base: &Value) -> Result<DesignInfo> {
    let Some(s) = &study.sampling else {
        return Err(r.at(
            "parameters",
            "sampled `parameters` need a `sampling` object ({\"method\": \"latin\" | \"sobol\" | \"saltelli\" | \"morris\", …})",
        ));
    };
    if !study.axes.is_empty() || !study.zip.is_empty() {
        return Err(r.at(
            if study.axes.is_empty() { "zip" } else { "axes" },
            "a study either grids `axes` or samples `parameters` with `sampling`, not both: \
             a design draws its parameters jointly; move fixed values into `base`, or run a \
             sampled study per grid value",
        ));
    }
    if study.parameters.is_empty() {
        return Err(r.at("parameters", "a sampled study needs at least one parameter"));
    }
    let mut seen = BTreeSet::new();
    let mut parameters = Vec::new();
    for p in &study.parameters {
        let what = format!("parameter '{}'", p.path);
        if !seen.insert(p.path.as_str()) {
            return Err(r.at(what, "the parameter is given twice"));
        }
        real_field(r, what.clone(), base, &p.path)?;
        let distribution = distribution(r, p)?;
        if s.method == Method::Morris && !distribution.is_bounded() {
            return Err(r.at(
                what,
                "a morris design uses the ends of each range (levels 0 and 1); give a normal \
                 distribution a `clip`: [lo, hi]",
            ));
        }
        parameters.push(Parameter {
            path: p.path.clone(),
            distribution,
        });
    }
    let d = parameters.len();
    let m = s.method.as_str();
    let not_for = |name: &str, given: bool| {
        if given {
            Err(r.at(
                format!("sampling.{name}"),
                format!("does not apply to method \"{m}\""),
            ))
        } else {
            Ok(())
        }
    };
    not_for("levels", s.levels.is_some() && s.method != Method::Morris)?;
    not_for(
        "trajectories",
        s.trajectories.is_some() && s.method != Method::Morris,
    )?;
    not_for("base", s.base.is_some() && s.method != Method::Saltelli)?;
    not_for("samples", s.samples.is_some() && s.method == Method::Morris)?;
    let samples = if s.method == Method::Morris {
        s.trajectories.ok_or_else(|| {
            r.at(
                "sampling",
                "method \"morris\" needs `trajectories` (r; r (d + 1) runs)",
            )
        })?
    } else {
        s.samples.ok_or_else(|| {
            r.at(
                "sampling",
                format!(
                    "method \"{m}\" needs `samples` (the number of points{})",
                    if s.method == Method::Saltelli {
                        " N of A and B; N (d + 2) runs"
                    } else {
                        ""
                    }
                ),
            )
        })?
    };
    let least = if matches!(s.method, Method::Saltelli | Method::Morris) {
        2
    } else {
        1
    };
    if samples < least {
        return Err(r.at(
            format!(
                "sampling.{}",
                if s.method == Method::Morris {
                    "trajectories"
                } else {
                    "samples"
                }
            ),
            format!("{samples}: need at least {least}"),
        ));
    }
    let sobol_dims = match (s.method, s.base) {
        (Method::Sobol, _) => Some(d),
        (Method::Saltelli, None | Some(crate::sampling::SaltelliBase::Sobol)) => Some(2 * d),
        _ => None,
    };
    if let Some(dims) = sobol_dims {
        if !samples.is_power_of_two() {
            return Err(r.at(
                "sampling.samples",
                format!(
                    "{samples}: Sobol' points are balanced only for a power of two; use {} or {}",
                    samples.next_power_of_two() / 2,
                    samples.next_power_of_two()
                ),
            ));
        }
        if dims > sobol::MAX_DIMS {
            return Err(r.at(
                "parameters",
                format!(
                    "{d} parameters need {dims} Sobol' dimensions, above the {} provided; use \
                     fewer parameters{}",
                    sobol::MAX_DIMS,
                    if s.method == Method::Saltelli {
                        ", or \"base\": \"latin\""
                    } else {
                        ", or method \"latin\""
                    }
                ),
            ));
        }
    }
    let levels = match s.method {
        Method::Morris => {
            let p = s.levels.unwrap_or(4);
            if p < 2 || p % 2 != 0 {
                return Err(r.at(
                    "sampling.levels",
                    format!("{p}: morris needs an even number of levels ≥ 2 (usually 4)"),
                ));
            }
            Some(p)
        }
        _ => None,
    };
    let base = match s.method {
        Method::Saltelli => Some(s.base.unwrap_or(crate::sampling::SaltelliBase::Sobol)),
        _ => None,
    };
    Ok(DesignInfo {
        method: s.method,
        samples,
        seed: s.seed,
        base,
        levels,
        parameters,
    })
}

/// The points of a sampled study: the design generated in the unit hypercube and mapped
/// through each parameter's distribution.
pub(super) fn design_points(r: &Refuse, study: &Study, base: &Value) -> Result<Points> {
    let design = design_info(r, study, base)?;
    let runs = design.runs();
    if runs > super::plan::HARD_MAX_RUNS {
        return Err(r.at(
            "sampling",
            format!(
                "the design has {runs} runs; the engine plans at most {}",
                super::plan::HARD_MAX_RUNS
            ),
        ));
    }
    let sample = design.generate();
    let axes = design
        .parameters
        .iter()
        .enumerate()
        .map(|(i, p)| Axis {
            path: p.path.clone(),
            kind: AxisKind::Float,
            values: sample
                .unit
                .iter()
                .map(|u| AxisValue::Float(p.distribution.quantile(u[i])))
                .collect(),
            unit: unit_of_path(&p.path),
        })
        .collect();
    Ok(Points {
        axes,
        labels: sample.labels,
        design: Some(design),
        points_file: None,
    })
}

/// The study's derived fields, checked against the axes: each sets a real-valued field that is
/// not an axis, from a real-valued axis.
pub(super) fn check_derived(
    r: &Refuse,
    study: &Study,
    base: &Value,
    axes: &[Axis],
) -> Result<Vec<(DerivedSpec, usize)>> {
    let mut seen = BTreeSet::new();
    study
        .derived
        .iter()
        .map(|d| {
            let what = format!("derived '{}'", d.path);
            if !seen.insert(d.path.as_str()) {
                return Err(r.at(what, "the field is derived twice"));
            }
            if axes.iter().any(|a| a.path == d.path) {
                return Err(r.at(
                    what,
                    "the field is also varied; derive it or vary it, not both",
                ));
            }
            real_field(r, what.clone(), base, &d.path)?;
            if !(d.scale.is_finite() && d.offset.is_finite()) {
                return Err(r.at(
                    what,
                    format!("scale = {}, offset = {}: must be finite", d.scale, d.offset),
                ));
            }
            let of = axes.iter().position(|a| a.path == d.of).ok_or_else(|| {
                let known: Vec<&str> = axes.iter().map(|a| a.path.as_str()).collect();
                r.at(
                    what.clone(),
                    format!(
                        "`of` = '{}' is not a varied parameter (varied: {})",
                        d.of,
                        known.join(", ")
                    ),
                )
            })?;
            if axes[of].kind != AxisKind::Float {
                return Err(r.at(what, format!("`of` = '{}' is not real-valued", d.of)));
            }
            Ok((d.clone(), of))
        })
        .collect()
}

/// Plan lines describing the design (or points file) of a sampled plan.
pub(super) fn describe_design(plan: &Plan) -> String {
    let mut out = String::new();
    if let Some(p) = &plan.points_file {
        let _ = writeln!(out, "  points from {p}");
    }
    if let Some(d) = &plan.design {
        let what = match d.method {
            Method::Saltelli => format!(
                "N = {} base samples ({} A/B, seed {}), {} parameters: N (d + 2) = {} runs",
                d.samples,
                serde_json::to_value(d.base).unwrap_or_default(),
                d.seed,
                d.parameters.len(),
                d.runs()
            ),
            Method::Morris => format!(
                "r = {} trajectories, {} levels (Δ = {:.4}), seed {}, {} parameters: r (d + 1) = {} runs",
                d.samples,
                d.levels.unwrap_or(4),
                crate::sampling::morris_delta(d.levels.unwrap_or(4) as usize),
                d.seed,
                d.parameters.len(),
                d.runs()
            ),
            Method::Latin | Method::Sobol => format!("{} points, seed {}", d.samples, d.seed),
        };
        let _ = writeln!(out, "  design {}: {what}", d.method.as_str());
    }
    let dists: BTreeMap<&str, &Distribution> = plan
        .design
        .iter()
        .flat_map(|d| {
            d.parameters
                .iter()
                .map(|p| (p.path.as_str(), &p.distribution))
        })
        .collect();
    for a in &plan.axes {
        let dist = match dists.get(a.path.as_str()) {
            Some(Distribution::Uniform { low, high }) => format!("uniform [{low}, {high}]"),
            Some(Distribution::LogUniform { low, high }) => format!("log_uniform [{low}, {high}]"),
            Some(Distribution::Normal { mean, std, clip }) => format!(
                "normal mean {mean} std {std}{}",
                clip.map_or(String::new(), |[lo, hi]| format!(
                    " clipped to [{lo}, {hi}]"
                ))
            ),
            None => "from the points file".to_string(),
        };
        let _ = writeln!(
            out,
            "  parameter {:<32} {dist} [{}]",
            a.path,
            a.unit.unwrap_or("-")
        );
    }
    if plan.repeated_points() > 0 {
        let _ = writeln!(
            out,
            "  {} point(s) repeat an earlier point (same run id): each is run once",
            plan.repeated_points()
        );
    }
    out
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
    store::write_parquet_atomic(path, schema, &[batch])
}

/// Why a points-file column cannot be taken as its field's values: a value at a row (0-based
/// within the batch), or the column's type.
#[derive(Debug)]
enum Unfit {
    Row(usize, String),
    Type(String),
}

impl Unfit {
    /// The refusal naming the file, the column `what`, the row (counted from the file's first
    /// row: the batch starts at `row0`) and what to change.
    fn refuse(self, r: &Refuse, what: &str, row0: usize) -> Error {
        match self {
            Unfit::Row(i, why) => r.at(format!("{what} row {}", row0 + i), why),
            Unfit::Type(why) => r.at(what, why),
        }
    }
}

/// A column's values in the widest type of their kind, read exactly: every signed or unsigned
/// integer width as `i128`, every float width as `f64` (widening a float is exact), every
/// string layout (`Utf8`, `LargeUtf8`, `Utf8View`, dictionary-encoded) as `String`.
enum Values {
    Ints(Vec<i128>),
    Floats(Vec<f64>),
    Strs(Vec<String>),
}

/// Reads a column as [`Values`]; refuses nulls and types that are neither numbers nor strings.
fn decode(col: &ArrayRef) -> std::result::Result<Values, Unfit> {
    if let Some(i) = (0..col.len()).find(|&i| col.is_null(i)) {
        return Err(Unfit::Row(
            i,
            "null value; every point needs a value".into(),
        ));
    }
    let dt = col.data_type();
    let cast = |to: &DataType| {
        arrow::compute::cast(col.as_ref(), to).map_err(|e| Unfit::Type(format!("is {dt}: {e}")))
    };
    Ok(match dt {
        t if t.is_signed_integer() => Values::Ints(widen::<Int64Type>(&cast(&DataType::Int64)?)),
        t if t.is_unsigned_integer() => {
            Values::Ints(widen::<UInt64Type>(&cast(&DataType::UInt64)?))
        }
        t if t.is_floating() => Values::Floats(
            cast(&DataType::Float64)?
                .as_primitive::<Float64Type>()
                .values()
                .to_vec(),
        ),
        t if is_string(t) => Values::Strs(strs(&cast(&DataType::Utf8)?)),
        _ => {
            return Err(Unfit::Type(format!(
                "is {dt}, neither a number nor a string column"
            )))
        }
    })
}

/// Whether a column type holds strings: any string layout, or a dictionary of strings.
fn is_string(t: &DataType) -> bool {
    match t {
        DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => true,
        DataType::Dictionary(_, v) => is_string(v),
        _ => false,
    }
}

/// The values of an integer array as `i128` (exact for every integer width).
fn widen<T: ArrowPrimitiveType>(a: &ArrayRef) -> Vec<i128>
where
    T::Native: Into<i128>,
{
    a.as_primitive::<T>()
        .values()
        .iter()
        .map(|&n| n.into())
        .collect()
}

/// The values of a Utf8 array (nulls were refused by [`decode`]).
fn strs(a: &ArrayRef) -> Vec<String> {
    a.as_string::<i32>()
        .iter()
        .map(|s| s.unwrap_or_default().to_string())
        .collect()
}

/// A column for a real-valued field: any float width, or integers that have an exact `f64`
/// (|n| ≤ 2^53, or larger ones that happen to be representable).
fn floats(col: &ArrayRef) -> std::result::Result<Vec<f64>, Unfit> {
    let xs = match decode(col)? {
        Values::Floats(xs) => xs,
        Values::Ints(ns) => ns
            .into_iter()
            .enumerate()
            .map(|(i, n)| {
                let x = n as f64;
                (x as i128 == n).then_some(x).ok_or_else(|| {
                    Unfit::Row(
                        i,
                        format!(
                            "{n} has no exact float64 (beyond 2^53); write the column as floats"
                        ),
                    )
                })
            })
            .collect::<std::result::Result<_, _>>()?,
        Values::Strs(_) => {
            return Err(Unfit::Type(format!(
            "is {}, a string column; the field takes a number (write any integer or float column)",
            col.data_type()
        )))
        }
    };
    match xs.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(Unfit::Row(
            i,
            format!(
                "{}: not a finite number; every point needs a finite value",
                xs[i]
            ),
        )),
        None => Ok(xs),
    }
}

/// 2^64, the first float above every `u64`.
const TWO_POW_64: f64 = 18_446_744_073_709_551_616.0;

/// A column for a whole-number field: any integer width with values from 0 to 2^64 − 1, or
/// floats that are all whole numbers in that range (as pandas writes an integer column that
/// once held a missing value).
fn whole_numbers(col: &ArrayRef) -> std::result::Result<Vec<u64>, Unfit> {
    match decode(col)? {
        Values::Ints(ns) => ns
            .into_iter()
            .enumerate()
            .map(|(i, n)| {
                u64::try_from(n).map_err(|_| {
                    Unfit::Row(i, format!("{n}: the field takes whole numbers from 0 to 2^64 - 1"))
                })
            })
            .collect(),
        Values::Floats(xs) => xs
            .into_iter()
            .enumerate()
            .map(|(i, x)| {
                let n = x as u64;
                ((0.0..TWO_POW_64).contains(&x) && n as f64 == x).then_some(n).ok_or_else(|| {
                    Unfit::Row(i, format!("{x} is not a whole number from 0 to 2^64 - 1; the field takes whole numbers (round the column or write it as integers)"))
                })
            })
            .collect(),
        Values::Strs(_) => Err(Unfit::Type(format!("is {}, a string column; the field takes a whole number (write an integer column)", col.data_type()))),
    }
}

/// A column for a name-valued field: any string layout.
fn strings(col: &ArrayRef) -> std::result::Result<Vec<String>, Unfit> {
    match decode(col)? {
        Values::Strs(ss) => Ok(ss),
        _ => Err(Unfit::Type(format!(
            "is {}, a number column; the field takes a name (write a string column)",
            col.data_type()
        ))),
    }
}

/// Reads a points file as pandas, polars, DuckDB or pyarrow write it (any compression the
/// engine is built with: uncompressed, snappy, gzip, lz4, zstd): every column except `run_id`,
/// `plan_index` and the `design_*` columns names a parameter, with no nulls. A real-valued
/// field takes any integer or float width whose values convert exactly; a whole-number field
/// any integer width (or whole floats) from 0 to 2^64 − 1; a name any string layout. The
/// `design_*` columns (all three or none) and a `design` metadata entry are kept.
pub(super) fn read_points(path: &Path, base: &Value) -> Result<Points> {
    let file = path.display().to_string();
    let r = Refuse { file: &file };
    let (schema, batches) = store::read_parquet_with_schema(path)?;
    let names: Vec<&str> = schema
        .fields()
        .iter()
        .map(|f| f.name().as_str())
        .filter(|n| !IGNORED_COLUMNS.contains(n) && !DESIGN_COLUMNS.contains(n))
        .collect();
    if names.is_empty() {
        return Err(r.at(
            "(columns)",
            "no parameter column: give one column per parameter path",
        ));
    }
    let concat = |name: &str| -> Vec<ArrayRef> {
        batches
            .iter()
            .filter_map(|b| b.column_by_name(name).cloned())
            .collect()
    };
    let mut axes = Vec::new();
    for name in &names {
        let what = format!("column '{name}'");
        let at = lookup(base, name)
            .map_err(|why| r.at(what.clone(), format!("unknown field path: {why}")))?;
        let field_kind = match at {
            Value::Number(n) if n.is_u64() => AxisKind::UInt,
            Value::Number(_) => AxisKind::Float,
            Value::String(_) => AxisKind::Str,
            other => {
                return Err(r.at(what, format!("`{name}` is {} in the run parameters; a parameter column must name a number or string field", kind_name(other))))
            }
        };
        let mut values = Vec::new();
        for col in concat(name) {
            let taken = match field_kind {
                AxisKind::Float => {
                    floats(&col).map(|xs| xs.into_iter().map(AxisValue::Float).collect())
                }
                AxisKind::UInt => {
                    whole_numbers(&col).map(|ns| ns.into_iter().map(AxisValue::UInt).collect())
                }
                AxisKind::Str => {
                    strings(&col).map(|ss| ss.into_iter().map(AxisValue::Str).collect())
                }
            };
            let taken: Vec<AxisValue> = taken.map_err(|e| e.refuse(&r, &what, values.len()))?;
            values.extend(taken);
        }
        axes.push(Axis {
            path: name.to_string(),
            kind: field_kind,
            values,
            unit: unit_of_path(name),
        });
    }
    if axes.first().is_some_and(|a| a.values.is_empty()) {
        return Err(r.at(
            "(rows)",
            "the file has no points (zero rows); write at least one row, e.g. with `slabtrack \
             sample`",
        ));
    }
    let present: Vec<&str> = DESIGN_COLUMNS
        .iter()
        .copied()
        .filter(|c| schema.column_with_name(c).is_some())
        .collect();
    let labels = match present.len() {
        0 => Vec::new(),
        3 => {
            let mut labels = Vec::new();
            for b in &batches {
                let col = |name: &str| b.column_by_name(name).expect("present");
                let row0 = labels.len();
                let refuse = |name: &str, e: Unfit| e.refuse(&r, &format!("column '{name}'"), row0);
                let block = strings(col("design_block")).map_err(|e| refuse("design_block", e))?;
                let index =
                    whole_numbers(col("design_index")).map_err(|e| refuse("design_index", e))?;
                let step =
                    whole_numbers(col("design_step")).map_err(|e| refuse("design_step", e))?;
                labels.extend(
                    block
                        .into_iter()
                        .zip(index)
                        .zip(step)
                        .map(|((block, index), step)| DesignLabel { block, index, step }),
                );
            }
            labels
        }
        _ => {
            return Err(r.at(
                format!("columns {}", present.join(", ")),
                "give all three of design_block, design_index, design_step, or none",
            ))
        }
    };
    let design = match schema.metadata().get(DESIGN_KEY) {
        None => None,
        Some(text) => {
            let d: DesignInfo = serde_json::from_str(text)
                .map_err(|e| r.at(format!("schema metadata `{DESIGN_KEY}`"), e.to_string()))?;
            let paths: Vec<&str> = d.parameters.iter().map(|p| p.path.as_str()).collect();
            if paths != names {
                return Err(r.at(
                    format!("schema metadata `{DESIGN_KEY}`"),
                    format!("the design's parameters ({}) differ from the parameter columns ({}); drop the metadata or the extra columns", paths.join(", "), names.join(", ")),
                ));
            }
            if labels.is_empty() {
                return Err(r.at("design columns", "the file records a design but has no design_block, design_index, design_step columns"));
            }
            Some(d)
        }
    };
    Ok(Points {
        axes,
        labels,
        design,
        points_file: Some(file),
    })
}
