//! Sampled studies and points files: `"sampling"` + `"parameters"` turned into explicit points
//! ([`design_info`], [`design_points`]), the values of a points file (read by
//! [`crate::store::read_points_table`]) taken as points ([`table_points`]), and `"derived"`
//! fields ([`check_derived`]).
//!
//! A sampled study has no grid: its parameters are drawn jointly by the design, so mixing
//! `axes` (or `zip`) with `sampling` is refused. Each point is then resolved and validated like
//! a grid point, and run ids are computed the same way.

use std::collections::BTreeSet;

use serde_json::Value;

use super::axis::{kind_name, lookup, unit_of_path, Axis, AxisKind, AxisValue, Points, Refuse};
use super::spec::{DerivedSpec, DistributionName, ParameterSpec, Study};
use crate::error::{Error, Result};
use crate::sampling::{sobol, DesignInfo, DesignLabel, Distribution, Method, Parameter};
use crate::sensitivity::file::DESIGN_KEY;
use crate::store::{ColumnFault, PointValues, PointsColumn, PointsTable};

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
pub(super) fn design_info(r: &Refuse, study: &Study, base: &Value) -> Result<DesignInfo> {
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
pub(super) fn design_points(design: DesignInfo) -> Points {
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
    Points {
        axes,
        labels: sample.labels,
        design: Some(design),
        points_file: None,
    }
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

/// The refusal naming the file, the column `what`, the row (counted from the file's first row)
/// and what to change.
fn refuse(fault: ColumnFault, r: &Refuse, what: &str) -> Error {
    match fault {
        ColumnFault::Row(i, why) => r.at(format!("{what} row {i}"), why),
        ColumnFault::Type(why) => r.at(what, why),
    }
}

/// A column for a real-valued field: any float width, or integers that have an exact `f64`
/// (|n| ≤ 2^53, or larger ones that happen to be representable).
fn floats(col: &PointsColumn) -> std::result::Result<Vec<f64>, ColumnFault> {
    let xs = match col.values.clone()? {
        PointValues::Floats(xs) => xs,
        PointValues::Ints(ns) => ns
            .into_iter()
            .enumerate()
            .map(|(i, n)| {
                let x = n as f64;
                (x as i128 == n).then_some(x).ok_or_else(|| {
                    ColumnFault::Row(
                        i,
                        format!(
                            "{n} has no exact float64 (beyond 2^53); write the column as floats"
                        ),
                    )
                })
            })
            .collect::<std::result::Result<_, _>>()?,
        PointValues::Strs(_) => {
            return Err(ColumnFault::Type(format!(
            "is {}, a string column; the field takes a number (write any integer or float column)",
            col.data_type
        )))
        }
    };
    match xs.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(ColumnFault::Row(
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
fn whole_numbers(col: &PointsColumn) -> std::result::Result<Vec<u64>, ColumnFault> {
    match col.values.clone()? {
        PointValues::Ints(ns) => ns
            .into_iter()
            .enumerate()
            .map(|(i, n)| {
                u64::try_from(n).map_err(|_| {
                    ColumnFault::Row(i, format!("{n}: the field takes whole numbers from 0 to 2^64 - 1"))
                })
            })
            .collect(),
        PointValues::Floats(xs) => xs
            .into_iter()
            .enumerate()
            .map(|(i, x)| {
                let n = x as u64;
                ((0.0..TWO_POW_64).contains(&x) && n as f64 == x).then_some(n).ok_or_else(|| {
                    ColumnFault::Row(i, format!("{x} is not a whole number from 0 to 2^64 - 1; the field takes whole numbers (round the column or write it as integers)"))
                })
            })
            .collect(),
        PointValues::Strs(_) => Err(ColumnFault::Type(format!("is {}, a string column; the field takes a whole number (write an integer column)", col.data_type))),
    }
}

/// A column for a name-valued field: any string layout.
fn strings(col: &PointsColumn) -> std::result::Result<Vec<String>, ColumnFault> {
    match col.values.clone()? {
        PointValues::Strs(ss) => Ok(ss),
        _ => Err(ColumnFault::Type(format!(
            "is {}, a number column; the field takes a name (write a string column)",
            col.data_type
        ))),
    }
}

/// The points of a points file `file` (its values as [`crate::store::read_points_table`] read
/// them): every column except `run_id`, `plan_index` and the `design_*` columns names a
/// parameter, with no nulls. A real-valued field takes any integer or float width whose values
/// convert exactly; a whole-number field any integer width (or whole floats) from 0 to
/// 2^64 − 1; a name any string layout. The `design_*` columns (all three or none) and a
/// `design` metadata entry are kept.
pub(super) fn table_points(file: &str, table: &PointsTable, base: &Value) -> Result<Points> {
    let r = Refuse { file };
    let names: Vec<&str> = table
        .columns
        .iter()
        .map(|c| c.name.as_str())
        .filter(|n| !IGNORED_COLUMNS.contains(n) && !DESIGN_COLUMNS.contains(n))
        .collect();
    if names.is_empty() {
        return Err(r.at(
            "(columns)",
            "no parameter column: give one column per parameter path",
        ));
    }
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
        let col = table.column(name).expect("a column of the table");
        // A file without rows has no values to take (and is refused below).
        let values: Vec<AxisValue> = if table.rows == 0 {
            Vec::new()
        } else {
            match field_kind {
                AxisKind::Float => {
                    floats(col).map(|xs| xs.into_iter().map(AxisValue::Float).collect())
                }
                AxisKind::UInt => {
                    whole_numbers(col).map(|ns| ns.into_iter().map(AxisValue::UInt).collect())
                }
                AxisKind::Str => {
                    strings(col).map(|ss| ss.into_iter().map(AxisValue::Str).collect())
                }
            }
            .map_err(|e| refuse(e, &r, &what))?
        };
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
        .filter(|c| table.column(c).is_some())
        .collect();
    let labels = match present.len() {
        0 => Vec::new(),
        3 => {
            let col = |name: &str| table.column(name).expect("present");
            let fault = |name: &str, e: ColumnFault| refuse(e, &r, &format!("column '{name}'"));
            let block = strings(col("design_block")).map_err(|e| fault("design_block", e))?;
            let index = whole_numbers(col("design_index")).map_err(|e| fault("design_index", e))?;
            let step = whole_numbers(col("design_step")).map_err(|e| fault("design_step", e))?;
            block
                .into_iter()
                .zip(index)
                .zip(step)
                .map(|((block, index), step)| DesignLabel { block, index, step })
                .collect()
        }
        _ => {
            return Err(r.at(
                format!("columns {}", present.join(", ")),
                "give all three of design_block, design_index, design_step, or none",
            ))
        }
    };
    let design = match table.metadata.get(DESIGN_KEY) {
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
        points_file: Some(file.to_string()),
    })
}
