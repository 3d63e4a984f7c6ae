//! The planner: a [`Study`] expanded into a validated, fully resolved run list.
//!
//! Every axis is a dotted path into the JSON value of the resolved base run. Ranges are exact:
//! values are counted, never accumulated. Axes (and zip groups, which act as one axis) combine
//! as a cartesian product in file order, the first varying slowest like nested loops. Every
//! point is deserialised and validated at plan time, so a plan that succeeds only contains runs
//! the engine accepts; each refusal names the study file, the axis and the value.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;
use sha2::{Digest, Sha256};

use super::axis::{
    kind_name, lookup, set_in_file, unit_of_path, Axis, AxisKind, AxisValue, Points, Refuse,
};
use super::sampled;
use super::spec::{AxisSpec, DerivedSpec, RangeSpec, Study};
use crate::budget::{Budget, Bytes, Estimate, Shown};
use crate::error::{Error, Result};
use crate::params::RunParams;
use crate::run_spec::RunSpec;
use crate::sampling::{DesignInfo, DesignLabel, Distribution, Method};
use crate::store;
use crate::ENGINE_VERSION;

/// Cap on the number of runs of a study that does not state `max_runs`.
pub const DEFAULT_MAX_RUNS: u64 = 100_000;

/// No plan is ever larger than this, even with `--allow-large` (memory of the resolved list).
pub const HARD_MAX_RUNS: u64 = 10_000_000;

/// Largest total of `--histories` output accepted without `--allow-large` (bytes): 20 GiB,
/// about 20 000 runs of the paper's baseline.
pub const HISTORIES_BUDGET_BYTES: f64 = 20.0 * (1u64 << 30) as f64;

/// What a plan will take ([`Plan::resources`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Resources {
    /// Memory of the largest run (bytes).
    pub max_run_bytes: f64,
    /// Work of the largest run (operations).
    pub max_run_work: f64,
    /// Total size of the time histories of every distinct run (bytes, before compression).
    pub histories_bytes: f64,
}

/// Options of the planner.
#[derive(Debug, Clone, Copy, Default)]
pub struct PlanOptions {
    /// Accept plans above the study's cap (`max_runs`, default [`DEFAULT_MAX_RUNS`]).
    pub allow_large: bool,
}

/// One point of the plan.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    /// Position in the plan (0-based): the order of the cartesian product.
    pub index: u64,
    /// Stable id: hash of the resolved parameters and the engine's major.minor version.
    pub run_id: String,
    /// The value of every axis at this point, in axis order.
    pub varied: Vec<AxisValue>,
    /// The point as validated and resolved at plan time: what the executor runs.
    pub spec: RunSpec,
    /// [`RunSpec::canonical_json`] of `spec` (what the id hashes).
    pub params_json: String,
    /// The budget the point was checked against; a run with `"dt_s": "auto"` is checked
    /// against it again once its time step is known ([`crate::budget::check_resolved`]).
    pub budget: Budget,
}

/// A validated, fully resolved study.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The study file (as named in errors and in `DIR/study.json`).
    pub file: String,
    /// The study as read.
    pub study: Study,
    /// Resolved parameters of the base run as JSON.
    pub base_json: Value,
    /// Axes in file order.
    pub axes: Vec<Axis>,
    /// Factors of the product: indices into `axes`, one group per zip group or free axis,
    /// ordered by the first member's position in the file.
    pub groups: Vec<Vec<usize>>,
    /// Every run, in plan order.
    pub runs: Vec<PlannedRun>,
    /// Derived fields, each with the index of the axis it follows.
    pub derived: Vec<(DerivedSpec, usize)>,
    /// The sampling design (sampled studies, and points files that record one).
    pub design: Option<DesignInfo>,
    /// Design label of every run, in plan order (empty for a grid or a points file without
    /// `design_*` columns).
    pub labels: Vec<DesignLabel>,
    /// The points file the runs come from (`run --points`).
    pub points_file: Option<String>,
}

/// The engine's `major.minor` version (part of every run id).
pub fn engine_major_minor() -> String {
    ENGINE_VERSION
        .split('.')
        .take(2)
        .collect::<Vec<_>>()
        .join(".")
}

/// Run id of resolved parameters given as canonical compact JSON: the first 16 hex digits of
/// SHA-256 over the JSON, a newline and the engine's major.minor version.
pub fn run_id(params_json: &str) -> String {
    let mut h = Sha256::new();
    h.update(params_json.as_bytes());
    h.update(b"\nslabtrack ");
    h.update(engine_major_minor().as_bytes());
    h.finalize()
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Rounds to 12 significant digits, so that counted range values are the decimals the user
/// means (0.65 × 3 → 1.95, not 1.9500000000000002) and equal points of two studies share ids.
pub(super) fn tidy(x: f64) -> f64 {
    format!("{x:.11e}").parse().unwrap_or(x)
}

/// Number of values of a range, checked (exact step count, non-empty, positive step).
fn range_len(r: &Refuse, path: &str, range: &RangeSpec) -> Result<u64> {
    let RangeSpec {
        from,
        to,
        step,
        count,
    } = *range;
    let shown = |tail: String| format!("range from {from} to {to} {tail}");
    match (step, count) {
        (Some(_), Some(_)) | (None, None) => Err(r.axis(
            path,
            "a range needs exactly one of `step` or `count` besides `from` and `to`",
        )),
        (Some(step), None) => {
            if !(step.is_finite() && step > 0.0) {
                return Err(r.value(
                    path,
                    format!("step {step}"),
                    "the step must be above zero (for a descending range give `count` instead)",
                ));
            }
            if to < from {
                return Err(r.value(
                    path,
                    shown(format!("step {step}")),
                    "empty range (`to` < `from`); swap them, or give `count` for a descending \
                     range",
                ));
            }
            let n = (to - from) / step;
            if (n - n.round()).abs() > 1e-9 {
                return Err(r.value(
                    path,
                    shown(format!("step {step}")),
                    format!(
                        "(to − from)/step = {n} is not a whole number of steps; change `to` or \
                         `step`, or give `count` instead"
                    ),
                ));
            }
            if n.round() + 1.0 > HARD_MAX_RUNS as f64 {
                return Err(r.value(
                    path,
                    shown(format!("step {step}")),
                    format!("more than {HARD_MAX_RUNS} values"),
                ));
            }
            Ok(n.round() as u64 + 1)
        }
        (None, Some(count)) => {
            if count == 0 {
                return Err(r.value(
                    path,
                    "count 0",
                    "empty range; a range needs at least one value",
                ));
            }
            if count == 1 && from != to {
                return Err(r.value(
                    path,
                    shown("count 1".into()),
                    "one value needs `from` = `to`; give count ≥ 2 to include both ends",
                ));
            }
            if count > HARD_MAX_RUNS {
                return Err(r.value(
                    path,
                    format!("count {count}"),
                    format!("more than {HARD_MAX_RUNS} values"),
                ));
            }
            Ok(count)
        }
    }
}

/// Values of a checked range: `from + i·step` (or `from + i·(to − from)/(count − 1)`), rounded
/// to 12 significant digits; the last value is `to` itself.
fn range_values(range: &RangeSpec, len: u64) -> Vec<f64> {
    let RangeSpec { from, to, step, .. } = *range;
    let step = step.unwrap_or(if len > 1 {
        (to - from) / (len - 1) as f64
    } else {
        0.0
    });
    (0..len)
        .map(|i| {
            if i + 1 == len {
                to
            } else {
                tidy(from + i as f64 * step)
            }
        })
        .collect()
}

/// Turns the raw values of an axis into typed values; `base` is the base run's value there.
fn typed_values(
    r: &Refuse,
    path: &str,
    base: &Value,
    raw: Vec<Value>,
) -> Result<(AxisKind, Vec<AxisValue>)> {
    if matches!(base, Value::Bool(_) | Value::Array(_) | Value::Object(_)) {
        return Err(r.axis(
            path,
            format!(
                "`{path}` is {} in the run parameters; an axis must name a number or a string \
                 field{}",
                kind_name(base),
                match base {
                    Value::Array(_) => format!(" (an element, e.g. `{path}.0`)"),
                    Value::Object(m) => m
                        .keys()
                        .next()
                        .map_or(String::new(), |k| format!(" (a member, e.g. `{path}.{k}`)")),
                    _ => String::new(),
                }
            ),
        ));
    }
    let Some(first) = raw.first() else {
        return Err(r.axis(path, "the axis has no values; give at least one"));
    };
    let kind = match first {
        Value::String(_) => AxisKind::Str,
        Value::Number(_) if base.is_u64() => AxisKind::UInt,
        Value::Number(_) => AxisKind::Float,
        other => {
            return Err(r.value(
                path,
                other,
                "axis values must be numbers, or strings for enum fields",
            ))
        }
    };
    let first_kind = kind_name(first);
    let mut out = Vec::with_capacity(raw.len());
    // Distinct values are checked in O(n log n): a million values plan in well under a second.
    let mut seen: BTreeSet<ValueKey> = BTreeSet::new();
    for v in raw {
        let typed = match (kind, &v) {
            (AxisKind::Str, Value::String(s)) => AxisValue::Str(s.clone()),
            (AxisKind::Float, Value::Number(n)) => AxisValue::Float(
                n.as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| r.value(path, &v, "not a finite number"))?,
            ),
            (AxisKind::UInt, Value::Number(n)) => {
                let whole = n.as_u64().or_else(|| {
                    n.as_f64()
                        .filter(|x| *x >= 0.0 && x.fract() == 0.0 && *x <= 9.007_199_254_740_992e15)
                        .map(|x| x as u64)
                });
                AxisValue::UInt(
                    whole.ok_or_else(|| r.value(path, &v, "this field takes whole numbers ≥ 0"))?,
                )
            }
            _ => {
                return Err(r.value(
                    path,
                    &v,
                    format!(
                        "all values of an axis must be of one type; the first value is \
                         {first_kind}"
                    ),
                ))
            }
        };
        if !seen.insert(ValueKey::of(&typed)) {
            return Err(r.value(path, &typed, "listed twice; every value must be distinct"));
        }
        out.push(typed);
    }
    Ok((kind, out))
}

/// An axis value as a totally ordered key, equal exactly when the values are `==` (a float by
/// its bits, with −0 read as 0).
#[derive(PartialEq, Eq, PartialOrd, Ord)]
enum ValueKey {
    Float(u64),
    UInt(u64),
    Str(String),
}

impl ValueKey {
    fn of(v: &AxisValue) -> Self {
        match v {
            AxisValue::Float(x) => ValueKey::Float((x + 0.0).to_bits()),
            AxisValue::UInt(n) => ValueKey::UInt(*n),
            AxisValue::Str(s) => ValueKey::Str(s.clone()),
        }
    }
}

fn expand_axis(r: &Refuse, spec: &AxisSpec, base: &Value) -> Result<Axis> {
    let path = spec.path.as_str();
    let at =
        lookup(base, path).map_err(|why| r.axis(path, format!("unknown field path: {why}")))?;
    let raw: Vec<Value> = match (&spec.values, &spec.range) {
        (Some(values), None) => values.clone(),
        (None, Some(range)) => {
            let len = range_len(r, path, range)?;
            range_values(range, len)
                .into_iter()
                .map(Value::from)
                .collect()
        }
        _ => {
            return Err(r.axis(
                path,
                "give exactly one of `values` (a list) or `range` ({from, to, step} or \
                 {from, to, count})",
            ))
        }
    };
    let (kind, values) = typed_values(r, path, at, raw)?;
    Ok(Axis {
        path: path.to_string(),
        kind,
        values,
        unit: unit_of_path(path),
    })
}

/// Factors of the product: zip groups and free axes, in order of first appearance.
fn groups(r: &Refuse, study: &Study, axes: &[Axis]) -> Result<Vec<Vec<usize>>> {
    let index: BTreeMap<&str, usize> = axes
        .iter()
        .enumerate()
        .map(|(i, a)| (a.path.as_str(), i))
        .collect();
    let mut group_of: BTreeMap<usize, usize> = BTreeMap::new();
    for (g, names) in study.zip.iter().enumerate() {
        let label = format!("zip group {} {names:?}", g + 1);
        if names.is_empty() {
            return Err(r.at(label, "a zip group needs at least one axis path"));
        }
        for name in names {
            let &i = index.get(name.as_str()).ok_or_else(|| {
                r.at(
                    label.clone(),
                    format!("'{name}' is not the path of an axis of this study"),
                )
            })?;
            if group_of.insert(i, g).is_some() {
                return Err(r.axis(name, "appears in more than one zip group (or twice in one)"));
            }
        }
        let first = index[names[0].as_str()];
        for name in &names[1..] {
            let i = index[name.as_str()];
            if axes[i].values.len() != axes[first].values.len() {
                return Err(r.at(
                    label,
                    format!(
                        "axis '{}' has {} values but axis '{name}' has {}; zipped axes must \
                         have equal lengths",
                        names[0],
                        axes[first].values.len(),
                        axes[i].values.len()
                    ),
                ));
            }
        }
    }
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut placed: BTreeMap<usize, usize> = BTreeMap::new(); // zip group → position in out
    for i in 0..axes.len() {
        match group_of.get(&i) {
            None => out.push(vec![i]),
            Some(&g) => match placed.get(&g) {
                Some(&pos) => out[pos].push(i),
                None => {
                    placed.insert(g, out.len());
                    out.push(vec![i]);
                }
            },
        }
    }
    Ok(out)
}

impl Plan {
    /// Reads a study file and plans it.
    pub fn from_file(path: &Path, opts: PlanOptions) -> Result<Plan> {
        let study = Study::from_file(path)?;
        Plan::new(study, &path.display().to_string(), opts)
    }

    /// Reads a study file and plans it, or (with `points`) its base run at the points of a
    /// points file: what `run`, `slurm` and the Python `run_study` plan.
    pub fn load(path: &Path, points: Option<&Path>, opts: PlanOptions) -> Result<Plan> {
        match points {
            None => Plan::from_file(path, opts),
            Some(p) => {
                let study = Study::from_file(path)?;
                Plan::with_points_file(study, &path.display().to_string(), p, opts)
            }
        }
    }

    /// Plans a study; `file` names the study file in every refusal.
    pub fn new(study: Study, file: &str, opts: PlanOptions) -> Result<Plan> {
        let r = Refuse { file };
        if !study.base.is_object() {
            return Err(r.at(
                "base",
                "must be a run-file object (optional \"preset\" plus overrides)",
            ));
        }
        let base_json = base_json(&r, &study)?;
        if study.sampling.is_some() || !study.parameters.is_empty() {
            let design = sampled::design_info(&r, &study, &base_json)?;
            let runs = design.runs();
            if runs > HARD_MAX_RUNS {
                return Err(r.at(
                    "sampling",
                    format!("the design has {runs} runs; the engine plans at most {HARD_MAX_RUNS}"),
                ));
            }
            let points = sampled::design_points(design);
            return Plan::from_points(study, file, base_json, points, opts);
        }

        let mut seen = BTreeSet::new();
        for a in &study.axes {
            if !seen.insert(a.path.as_str()) {
                return Err(r.axis(
                    &a.path,
                    "the axis is given twice; merge the two into one list of values",
                ));
            }
        }
        let axes: Vec<Axis> = study
            .axes
            .iter()
            .map(|spec| expand_axis(&r, spec, &base_json))
            .collect::<Result<_>>()?;
        let groups = groups(&r, &study, &axes)?;
        let derived = sampled::check_derived(&r, &study, &base_json, &axes)?;

        let cap = study.max_runs.unwrap_or(DEFAULT_MAX_RUNS);
        let sizes: Vec<u64> = groups
            .iter()
            .map(|g| axes[g[0]].values.len() as u64)
            .collect();
        let total = sizes
            .iter()
            .try_fold(1u64, |acc, &n| acc.checked_mul(n))
            .unwrap_or(u64::MAX);
        if total > cap.min(HARD_MAX_RUNS) && (!opts.allow_large || total > HARD_MAX_RUNS) {
            let breakdown: Vec<String> = groups
                .iter()
                .zip(&sizes)
                .map(|(g, n)| {
                    let names: Vec<&str> = g.iter().map(|&i| axes[i].path.as_str()).collect();
                    format!("{} ({n})", names.join(" + "))
                })
                .collect();
            let advice = if total > HARD_MAX_RUNS {
                format!("the engine plans at most {HARD_MAX_RUNS} runs; split the study")
            } else {
                "reduce the axes, raise `max_runs`, or pass --allow-large".to_string()
            };
            return Err(r.at(
                format!("axes {}", breakdown.join(" × ")),
                format!("the study expands to {total} runs, above its cap of {cap}; {advice}"),
            ));
        }

        let budget = Budget::new(opts.allow_large);
        let base = PointBase {
            file: &study.base,
            resolved: &base_json,
        };
        let mut runs: Vec<PlannedRun> = Vec::with_capacity(total as usize);
        let mut ids: BTreeMap<String, u64> = BTreeMap::new();
        let mut digits = vec![0usize; groups.len()];
        for index in 0..total {
            // Odometer: the last group varies fastest.
            let mut rest = index;
            for (d, n) in digits.iter_mut().zip(&sizes).rev() {
                *d = (rest % n) as usize;
                rest /= n;
            }
            let mut varied: Vec<AxisValue> = vec![AxisValue::UInt(0); axes.len()];
            for (g, &d) in groups.iter().zip(&digits) {
                for &i in g {
                    varied[i] = axes[i].values[d].clone();
                }
            }
            let run = resolve_point(&r, &base, &axes, &derived, index, varied, &budget)?;
            if let Some(other) = ids.insert(run.run_id.clone(), index) {
                return Err(r.at(
                    format!("runs {other} and {index}"),
                    format!(
                        "both resolve to the same parameters (run id {}): {} and {}; remove the \
                         duplicate values",
                        run.run_id,
                        describe(&axes, &runs[other as usize].varied),
                        describe(&axes, &run.varied)
                    ),
                ));
            }
            runs.push(run);
        }
        Ok(Plan {
            file: file.to_string(),
            study,
            base_json,
            axes,
            groups,
            runs,
            derived,
            design: None,
            labels: Vec::new(),
            points_file: None,
        })
    }

    /// Plans the study's base run at the points of a points file (`run --points`, as written
    /// by `sample`): the file's points replace the study's axes or sampling; its `derived`
    /// fields still apply. The file is read by [`store::read_points_table`]; the planner takes
    /// its values.
    pub fn with_points_file(
        study: Study,
        file: &str,
        points: &Path,
        opts: PlanOptions,
    ) -> Result<Plan> {
        let r = Refuse { file };
        let base_json = base_json(&r, &study)?;
        let table = store::read_points_table(points)?;
        let pts = sampled::table_points(&points.display().to_string(), &table, &base_json)?;
        Plan::from_points(study, file, base_json, pts, opts)
    }

    /// Resolves explicit points: every axis zipped into one factor, repeated points allowed
    /// (they share a run id and are run once).
    fn from_points(
        study: Study,
        file: &str,
        base_json: Value,
        points: Points,
        opts: PlanOptions,
    ) -> Result<Plan> {
        let r = Refuse { file };
        let Points {
            axes,
            labels,
            design,
            points_file,
        } = points;
        let derived = sampled::check_derived(&r, &study, &base_json, &axes)?;
        let total = axes.first().map_or(0, |a| a.values.len()) as u64;
        let cap = study.max_runs.unwrap_or(DEFAULT_MAX_RUNS);
        if total > cap.min(HARD_MAX_RUNS) && (!opts.allow_large || total > HARD_MAX_RUNS) {
            return Err(r.at(
                points_file.as_deref().unwrap_or("sampling"),
                format!(
                    "the design has {total} runs, above the cap of {cap}; reduce the samples, \
                     raise `max_runs`, or pass --allow-large (at most {HARD_MAX_RUNS})"
                ),
            ));
        }
        let budget = Budget::new(opts.allow_large);
        let base = PointBase {
            file: &study.base,
            resolved: &base_json,
        };
        let runs = (0..total)
            .map(|index| {
                let varied = axes
                    .iter()
                    .map(|a| a.values[index as usize].clone())
                    .collect();
                resolve_point(&r, &base, &axes, &derived, index, varied, &budget)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Plan {
            file: file.to_string(),
            study,
            base_json,
            groups: vec![(0..axes.len()).collect()],
            axes,
            runs,
            derived,
            design,
            labels,
            points_file,
        })
    }

    /// The plan of a campaign about to run (`run`, `slurm`, Python's `run_study`): [`Plan::load`],
    /// and with `histories` the check of the time histories it would write
    /// ([`Plan::check_histories`]). Returns the plan and that size (bytes, before compression;
    /// `None` without histories).
    pub fn for_campaign(
        path: &Path,
        points: Option<&Path>,
        opts: PlanOptions,
        histories: bool,
    ) -> Result<(Plan, Option<f64>)> {
        let plan = Plan::load(path, points, opts)?;
        let bytes = match histories {
            true => Some(plan.check_histories(opts.allow_large)?),
            false => None,
        };
        Ok((plan, bytes))
    }

    /// Number of runs that repeat an earlier point of the plan (sampled designs only).
    pub fn repeated_points(&self) -> usize {
        let ids: BTreeSet<&str> = self.runs.iter().map(|r| r.run_id.as_str()).collect();
        self.runs.len() - ids.len()
    }

    /// The resource estimates of the plan: the largest run's memory and work, and the total
    /// size of the histories `--histories` writes (distinct runs only).
    pub fn resources(&self) -> Resources {
        let mut out = Resources::default();
        let mut seen = BTreeSet::new();
        for run in &self.runs {
            if !seen.insert(run.run_id.as_str()) {
                continue;
            }
            let e = Estimate::of(&run.spec);
            out.max_run_bytes = out.max_run_bytes.max(e.bytes);
            out.max_run_work = out.max_run_work.max(e.work);
            out.histories_bytes += e.histories_bytes;
        }
        out
    }

    /// Refuses to write histories above [`HISTORIES_BUDGET_BYTES`] unless `allow_large`;
    /// returns the expected size (bytes, before compression).
    pub fn check_histories(&self, allow_large: bool) -> Result<f64> {
        let bytes = self.resources().histories_bytes;
        if bytes > HISTORIES_BUDGET_BYTES && !allow_large {
            return Err(Error::Parse {
                file: self.file.clone(),
                path: "--histories".into(),
                reason: format!(
                    "the {} runs would write about {} of time histories, above the budget of \
                     {}; run without --histories, reduce the study, or pass --allow-large",
                    self.runs.len(),
                    Bytes(bytes),
                    Bytes(HISTORIES_BUDGET_BYTES)
                ),
            });
        }
        Ok(bytes)
    }

    /// Number of values of each factor of the product (zip groups count once).
    pub fn shape(&self) -> Vec<usize> {
        self.groups
            .iter()
            .map(|g| self.axes[g[0]].values.len())
            .collect()
    }

    /// A digest of the plan (axis paths and every run id in order): two plans with the same
    /// digest run the same points.
    pub fn digest(&self) -> String {
        let mut h = Sha256::new();
        for a in &self.axes {
            h.update(a.path.as_bytes());
            h.update(b"\n");
        }
        for run in &self.runs {
            h.update(run.run_id.as_bytes());
            h.update(b"\n");
        }
        for l in &self.labels {
            h.update(format!("{} {} {}\n", l.block, l.index, l.step).as_bytes());
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A human-readable summary: number of runs, the axes and the first `rows` rows.
    pub fn summary(&self, rows: usize) -> String {
        let shape: Vec<String> = self.shape().iter().map(|n| n.to_string()).collect();
        let mut out = format!(
            "{}: study '{}': {} run(s) ({}), engine {}\n",
            self.file,
            self.study.name,
            self.runs.len(),
            if shape.is_empty() {
                "no axes".to_string()
            } else {
                shape.join(" × ")
            },
            ENGINE_VERSION
        );
        let res = self.resources();
        out += &format!(
            "  largest run: about {} of memory and {} operations; --histories would write \
             about {}\n",
            Bytes(res.max_run_bytes),
            Shown(res.max_run_work),
            Bytes(res.histories_bytes)
        );
        if self.points_file.is_some() || self.design.is_some() {
            out += &describe_design(self);
        }
        for (d, of) in &self.derived {
            out += &format!(
                "  derived {} = {} + {} × {}\n",
                d.path, d.offset, d.scale, self.axes[*of].path
            );
        }
        for g in self
            .groups
            .iter()
            .filter(|_| self.labels.is_empty() && self.design.is_none())
        {
            for (k, &i) in g.iter().enumerate() {
                let a = &self.axes[i];
                let zipped = if g.len() > 1 && k > 0 {
                    "  (zipped with the axis above)"
                } else {
                    ""
                };
                out += &format!(
                    "  axis {:<32} {:>4} value(s) [{}]{zipped}\n",
                    a.path,
                    a.values.len(),
                    a.unit.unwrap_or("-"),
                );
            }
        }
        let mut header = vec!["index".to_string(), "run_id".to_string()];
        if !self.labels.is_empty() {
            header.extend(["block", "j", "step"].map(String::from));
        }
        header.extend(self.axes.iter().map(|a| a.path.clone()));
        let mut table: Vec<Vec<String>> = vec![header];
        for run in self.runs.iter().take(rows) {
            let mut row = vec![run.index.to_string(), run.run_id.clone()];
            if let Some(l) = self.labels.get(run.index as usize) {
                row.extend([l.block.clone(), l.index.to_string(), l.step.to_string()]);
            }
            row.extend(run.varied.iter().map(|v| v.to_string()));
            table.push(row);
        }
        let widths: Vec<usize> = (0..table[0].len())
            .map(|c| {
                table
                    .iter()
                    .map(|row| row[c].chars().count())
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        for row in &table {
            let cells: Vec<String> = row
                .iter()
                .zip(&widths)
                .map(|(cell, w)| format!("{cell:>w$}"))
                .collect();
            out += &cells.join("  ");
            out.push('\n');
        }
        if self.runs.len() > rows {
            out += &format!("… {} more run(s)\n", self.runs.len() - rows);
        }
        out
    }
}

/// The resolved parameters of the study's base run as JSON; a refusal names the field under
/// `base`.
fn base_json(r: &Refuse, study: &Study) -> Result<Value> {
    let base = RunParams::from_overrides(study.base.clone(), r.file).map_err(|e| match e {
        Error::Parse { path, reason, .. } => r.at(format!("base.{path}"), reason),
        other => other,
    })?;
    Ok(base.to_json())
}

/// Plan lines describing the design (or points file) of a sampled plan.
fn describe_design(plan: &Plan) -> String {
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

/// `a = 1, b = 2` for the values of one point.
fn describe(axes: &[Axis], varied: &[AxisValue]) -> String {
    axes.iter()
        .zip(varied)
        .map(|(a, v)| format!("{} = {v}", a.path))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The study's base run: as the file gives it (what a point's values are set in) and resolved
/// (where an axis path was checked).
#[derive(Clone, Copy)]
struct PointBase<'a> {
    file: &'a Value,
    resolved: &'a Value,
}

/// Resolves and validates one point and checks it against the run budget; a refusal names the
/// axis whose value is refused (or, when the refused field is not an axis, every varied value
/// of the point). The point is the study's base run file with the point's values set, read as
/// any run file is: the numerics it leaves to the engine get the default resolution of the
/// point's own track (a track-length axis scales the mode counts).
fn resolve_point(
    r: &Refuse,
    base: &PointBase,
    axes: &[Axis],
    derived: &[(DerivedSpec, usize)],
    index: u64,
    varied: Vec<AxisValue>,
    budget: &Budget,
) -> Result<PlannedRun> {
    let PointBase {
        file: base,
        resolved: base_json,
    } = *base;
    let mut value = base.clone();
    for (a, v) in axes.iter().zip(&varied) {
        set_in_file(&mut value, base_json, &a.path, v.to_json());
    }
    for (d, of) in derived {
        if let AxisValue::Float(x) = varied[*of] {
            set_in_file(
                &mut value,
                base_json,
                &d.path,
                Value::from(tidy(d.offset + d.scale * x)),
            );
        }
    }
    // `shown` is the refused field with its value, for when the field is not an axis.
    let refuse = |field: &str, shown: String, reason: String| {
        let hit = axes.iter().position(|a| a.path == field);
        match hit {
            Some(i) => {
                let others: Vec<String> = axes
                    .iter()
                    .zip(&varied)
                    .enumerate()
                    .filter(|(k, _)| *k != i)
                    .map(|(_, (a, v))| format!("{} = {v}", a.path))
                    .collect();
                let with = if others.is_empty() {
                    String::new()
                } else {
                    format!(" (with {})", others.join(", "))
                };
                r.at(format!("axis '{field}' value {}{with}", varied[i]), reason)
            }
            None => r.at(
                format!("run {index} ({})", describe(axes, &varied)),
                format!("{shown}: {reason}"),
            ),
        }
    };
    let params = RunParams::from_overrides(value, r.file).map_err(|e| match e {
        Error::Parse { path, reason, .. } => refuse(&path, format!("`{path}`"), reason),
        other => other,
    })?;
    let checked = params
        .resolve()
        .and_then(|spec| crate::budget::check(&spec, budget).map(|_| spec));
    let spec = checked.map_err(|e| match e {
        Error::Invalid {
            path,
            value,
            reason,
        } => refuse(&path, format!("`{path}` = {value}"), reason),
        other => other,
    })?;
    let params_json = spec.canonical_json();
    Ok(PlannedRun {
        index,
        run_id: run_id(&params_json),
        varied,
        spec,
        params_json,
        budget: *budget,
    })
}
