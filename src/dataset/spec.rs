//! The `dataset` section of a study file, as written by the user (serde, unknown fields refused
//! with their path), and the dataset plan: the study planned like any other plus that section,
//! checked against every planned run before anything runs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::features::{band_name, Taper};
use crate::error::{Error, Result};
use crate::params::{Load, RunParams};
use crate::study::{AxisKind, Plan, PlanOptions, Study};

/// A sensor kind. On-board kinds ride on the train (one instance per wheelset, bogie or car
/// body); wayside kinds sit at fixed positions along the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// Axle-box acceleration = wheelset bounce acceleration, every wheelset (m/s²).
    AxleBoxAcc,
    /// Wheel–rail contact force of every wheel (N): an instrumented wheelset.
    ContactForce,
    /// Bogie frame bounce acceleration at its centre, every bogie (m/s²).
    BogieAcc,
    /// Car body bounce acceleration at the car centre, every car (m/s²).
    CarBodyAcc,
    /// Rail acceleration at a wayside position (m/s²).
    RailAcc,
    /// Rail displacement at a wayside position (m).
    RailDisp,
    /// Slab acceleration at a wayside position (m/s²).
    SlabAcc,
    /// Slab displacement at a wayside position (m).
    SlabDisp,
}

impl Sensor {
    /// On-board kinds, in column order.
    pub const ONBOARD: [Sensor; 4] = [
        Sensor::AxleBoxAcc,
        Sensor::ContactForce,
        Sensor::BogieAcc,
        Sensor::CarBodyAcc,
    ];
    /// Wayside kinds, in column order.
    pub const WAYSIDE: [Sensor; 4] = [
        Sensor::RailAcc,
        Sensor::RailDisp,
        Sensor::SlabAcc,
        Sensor::SlabDisp,
    ];

    /// The name used in study files and columns.
    pub fn name(self) -> &'static str {
        match self {
            Sensor::AxleBoxAcc => "axle_box_acc",
            Sensor::ContactForce => "contact_force",
            Sensor::BogieAcc => "bogie_acc",
            Sensor::CarBodyAcc => "car_body_acc",
            Sensor::RailAcc => "rail_acc",
            Sensor::RailDisp => "rail_disp",
            Sensor::SlabAcc => "slab_acc",
            Sensor::SlabDisp => "slab_disp",
        }
    }

    /// SI unit of the measured quantity.
    pub fn unit(self) -> &'static str {
        match self {
            Sensor::ContactForce => "N",
            Sensor::RailDisp | Sensor::SlabDisp => "m",
            _ => "m/s^2",
        }
    }

    /// Whether the sensor rides on the train.
    pub fn is_onboard(self) -> bool {
        Sensor::ONBOARD.contains(&self)
    }
}

/// `"dataset"`: what to measure, how, and how to cut, describe and label it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    /// On-board sensors and their track windows (none: no `onboard` table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onboard: Option<OnboardSpec>,
    /// Wayside sensors and their passage windows (none: no `wayside` table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wayside: Option<WaysideSpec>,
    /// Measurement realism: sampling rate, band-pass, sensor noise (default: the solver's
    /// samples as they are).
    #[serde(default)]
    pub measurement: MeasurementSpec,
    /// Features computed per window.
    #[serde(default)]
    pub features: FeatureSpec,
    /// Label settings.
    #[serde(default)]
    pub labels: LabelSpec,
    /// Axis paths whose values name the Hive partition directories, in order (default: those of
    /// `run.speed_kmh` and `irregularity.seed` that are axes of the study).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition_by: Option<Vec<String>>,
}

/// `"dataset.onboard"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnboardSpec {
    /// On-board sensor kinds (default: all four).
    #[serde(default = "all_onboard")]
    pub sensors: Vec<Sensor>,
    /// Windows along the track.
    #[serde(default)]
    pub windows: TrackWindows,
}

fn all_onboard() -> Vec<Sensor> {
    Sensor::ONBOARD.to_vec()
}

fn all_wayside() -> Vec<Sensor> {
    Sensor::WAYSIDE.to_vec()
}

/// How on-board windows are laid along the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Back to back from `start_m`: `[start + k L, start + (k + 1) L)` (default; with the
    /// default `start_m` = 0 and L = slab length, aligned to the slab joints).
    #[default]
    Tiled,
    /// One window of length L centred on the centre of each slab.
    SlabCentred,
}

/// `"dataset.onboard.windows"`: windows in track coordinates (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct TrackWindows {
    /// Placement (default `tiled`).
    #[serde(default)]
    pub placement: Placement,
    /// Window length L (m). Default: the slab length `track.slab.length_m` of each run (6.45).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_m: Option<f64>,
    /// Origin of a `tiled` layout (m). Default 0, the first slab joint.
    #[serde(default)]
    pub start_m: f64,
}

/// What one wayside window covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Passage {
    /// One window per axle, centred on the time the axle passes the sensor (default).
    #[default]
    Axle,
    /// One window per vehicle passage, from the first axle to the last.
    Vehicle,
}

/// `"dataset.wayside.windows"`: windows in time around the passages.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct PassageWindows {
    /// Per axle (default) or per vehicle.
    #[serde(default)]
    pub per: Passage,
    /// Travel of the train before and after the passage that the window includes (m): an axle
    /// window lasts `2 margin / v`. Default: half the bogie wheelbase of each run (1.25 m), so
    /// the windows of the two axles of a bogie touch without overlapping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin_m: Option<f64>,
}

/// `"dataset.wayside"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaysideSpec {
    /// Sensor positions along the track (m). They become the run's `run.observe_at_m`.
    pub positions_m: Vec<f64>,
    /// Wayside sensor kinds at every position (default: all four).
    #[serde(default = "all_wayside")]
    pub sensors: Vec<Sensor>,
    /// Windows around the passages.
    #[serde(default)]
    pub windows: PassageWindows,
    /// Length of track the labels of a wayside window describe, centred on the sensor (m).
    /// Default (null): the slab the sensor sits on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone_length_m: Option<f64>,
}

/// `"dataset.measurement"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MeasurementSpec {
    /// Output sampling rate (Hz): the solver's samples are low-pass filtered and resampled to
    /// it. Default (null): the solver's rate 1/Δt, unfiltered.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_rate_hz: Option<f64>,
    /// Zero-phase band-pass applied after sampling and noise (default: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub band_pass: Option<BandPassSpec>,
    /// White Gaussian sensor noise of this RMS (the sensor's unit) added to the sampled signal,
    /// by sensor kind (default: none).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub noise_rms: BTreeMap<Sensor, f64>,
    /// Seed of the noise (ChaCha8, with the run id and the channel). Default 0.
    #[serde(default)]
    pub seed: u64,
}

/// `"dataset.measurement.band_pass"`: pass band `[low_hz, high_hz]`, stop bands below
/// `low_hz − transition_hz` and above `high_hz + transition_hz`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BandPassSpec {
    /// Lower edge of the pass band (Hz).
    pub low_hz: f64,
    /// Upper edge of the pass band (Hz).
    pub high_hz: f64,
    /// Width of each transition band (Hz). Default `low_hz / 2`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transition_hz: Option<f64>,
}

impl BandPassSpec {
    /// The transition width (Hz).
    pub fn transition(&self) -> f64 {
        self.transition_hz.unwrap_or(0.5 * self.low_hz)
    }
}

/// `"dataset.features"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureSpec {
    /// Frequency bands `[low, high]` (Hz) of the band energies; `high` null = up to the Nyquist
    /// frequency, included. Default: 0–25, 25–50, 50–100, 100–200, 200–400, 400–800, 800–Nyquist.
    #[serde(default = "default_bands")]
    pub bands_hz: Vec<(f64, Option<f64>)>,
    /// Taper of the FFT (default `hann`).
    #[serde(default)]
    pub taper: Taper,
    /// Also store each window's measured samples as a list column `{sensor}_raw` (default
    /// false).
    #[serde(default)]
    pub raw: bool,
}

impl Default for FeatureSpec {
    fn default() -> Self {
        FeatureSpec {
            bands_hz: default_bands(),
            taper: Taper::Hann,
            raw: false,
        }
    }
}

fn default_bands() -> Vec<(f64, Option<f64>)> {
    let mut b: Vec<(f64, Option<f64>)> = vec![(0.0, Some(25.0))];
    let mut lo = 25.0;
    while lo < 800.0 {
        b.push((lo, Some(2.0 * lo)));
        lo *= 2.0;
    }
    b.push((800.0, None));
    b
}

/// `"dataset.labels"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelSpec {
    /// `defect_present` is true when the defects overlap the window by at least this much (m).
    /// Default 0.1.
    #[serde(default = "default_present_overlap")]
    pub present_min_overlap_m: f64,
}

impl Default for LabelSpec {
    fn default() -> Self {
        LabelSpec {
            present_min_overlap_m: default_present_overlap(),
        }
    }
}

fn default_present_overlap() -> f64 {
    0.1
}

/// A planned dataset: the study's plan (wayside positions added to the base run's
/// `run.observe_at_m`), the checked `dataset` section and the partition keys.
#[derive(Debug, Clone)]
pub struct DatasetPlan {
    /// The plan of the study.
    pub plan: Plan,
    /// The `dataset` section.
    pub spec: DatasetSpec,
    /// Partition axes: (index into `plan.axes`, directory key).
    pub partitions: Vec<(usize, String)>,
}

fn refuse(file: &str, path: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::Parse {
        file: file.to_string(),
        path: path.into(),
        reason: reason.into(),
    }
}

impl DatasetPlan {
    /// Reads a study file with a `dataset` section and plans it.
    pub fn from_file(path: &Path, opts: PlanOptions) -> Result<DatasetPlan> {
        let text = crate::store::read_text_capped(path, crate::store::MAX_INPUT_FILE_BYTES)?;
        DatasetPlan::from_json_str(&text, &path.display().to_string(), opts)
    }

    /// Plans a dataset study given as JSON text; `file` names it in every refusal.
    pub fn from_json_str(text: &str, file: &str, opts: PlanOptions) -> Result<DatasetPlan> {
        let mut value: Value = serde_json::from_str(text).map_err(|e| {
            refuse(
                file,
                format!("line {} column {}", e.line(), e.column()),
                format!("not valid JSON: {e}"),
            )
        })?;
        let obj = value
            .as_object_mut()
            .ok_or_else(|| refuse(file, "(top level)", "a study file must be a JSON object"))?;
        let section = obj.remove("dataset").ok_or_else(|| {
            refuse(
                file,
                "dataset",
                "missing: `slabtrack dataset` needs a \"dataset\" section (sensors, windows, \
                 features, labels); see docs/guide/datasets.md",
            )
        })?;
        let spec: DatasetSpec = serde_path_to_error::deserialize(section).map_err(|e| {
            let path = e.path().to_string();
            let path = if path == "." {
                "dataset".to_string()
            } else {
                format!("dataset.{path}")
            };
            refuse(file, path, e.inner().to_string())
        })?;
        let mut study = Study::from_json_str(&value.to_string(), file)?;
        if let Some(w) = &spec.wayside {
            // Positions off the base run's track are refused here, naming the dataset field
            // (the planner would name `run.observe_at_m`); varied track lengths are checked
            // run by run after planning.
            if let Ok(base) = RunParams::from_overrides(study.base.clone(), file) {
                on_track(file, &w.positions_m, base.track.length_m, "the base run")?;
            }
            observe_wayside(file, &mut study, &w.positions_m)?;
        }
        let plan = Plan::new(study, file, opts)?;
        let partitions = check(file, &spec, &plan)?;
        Ok(DatasetPlan {
            plan,
            spec,
            partitions,
        })
    }

    /// The plan's summary ([`Plan::summary`]) followed by what the dataset measures.
    pub fn summary(&self, rows: usize) -> String {
        let mut out = self.plan.summary(rows);
        let names = |s: &[Sensor]| s.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ");
        if let Some(o) = &self.spec.onboard {
            let len = o
                .windows
                .length_m
                .map_or("slab-long".to_string(), |l| format!("{l} m"));
            out += &format!(
                "dataset: onboard {} ({len} windows, {})\n",
                names(&o.sensors),
                serde_json::to_value(o.windows.placement).expect("serialises")
            );
        }
        if let Some(w) = &self.spec.wayside {
            out += &format!(
                "dataset: wayside {} at {:?} m (one window per {})\n",
                names(&w.sensors),
                w.positions_m,
                serde_json::to_value(w.windows.per).expect("serialises")
            );
        }
        let keys: Vec<&str> = self.partitions.iter().map(|(_, k)| k.as_str()).collect();
        out += &format!(
            "dataset: partitioned by {}\n",
            if keys.is_empty() {
                "nothing (one directory per table)".to_string()
            } else {
                keys.join(", ")
            }
        );
        out
    }
}

/// Whether `path` is a JSON object with a `dataset` member (false if it cannot be read).
pub fn has_dataset_section(path: &Path) -> bool {
    crate::store::read_text_capped(path, crate::store::MAX_INPUT_FILE_BYTES)
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .is_some_and(|v| v.get("dataset").is_some())
}

/// Adds the wayside positions to the base run's `run.observe_at_m` (after any it lists).
fn observe_wayside(file: &str, study: &mut Study, positions: &[f64]) -> Result<()> {
    let Some(base) = study.base.as_object_mut() else {
        return Ok(()); // the planner refuses a base that is not an object
    };
    let run = base
        .entry("run")
        .or_insert_with(|| Value::Object(Default::default()));
    let Some(run) = run.as_object_mut() else {
        return Ok(()); // refused by the planner with its path
    };
    let mut points: Vec<Value> = match run.get("observe_at_m") {
        None | Some(Value::Null) => Vec::new(),
        Some(Value::Array(a)) => a.clone(),
        Some(_) => {
            return Err(refuse(
                file,
                "base.run.observe_at_m",
                "must be a list of positions (m) or null",
            ))
        }
    };
    for &x in positions {
        let v = Value::from(x);
        if !points.contains(&v) {
            points.push(v);
        }
    }
    run.insert("observe_at_m".into(), Value::Array(points));
    Ok(())
}

/// Refuses a wayside position outside the track `(0, length_m)` of `what`.
fn on_track(file: &str, positions: &[f64], length_m: f64, what: &str) -> Result<()> {
    for (i, &x) in positions.iter().enumerate() {
        if !(x.is_finite() && x > 0.0 && x < length_m) {
            return Err(refuse(
                file,
                format!("dataset.wayside.positions_m.{i}"),
                format!("{x} m is not on the track (0, {length_m}) m of {what}"),
            ));
        }
    }
    Ok(())
}

/// The directory key of a partition axis: the last segment of its path.
fn partition_key(path: &str) -> String {
    path.rsplit('.').next().unwrap_or(path).to_string()
}

fn positive(file: &str, path: &str, x: f64) -> Result<()> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(refuse(
            file,
            path,
            format!("{x} must be a finite number above 0"),
        ))
    }
}

fn sensor_list(file: &str, path: &str, list: &[Sensor], onboard: bool) -> Result<()> {
    if list.is_empty() {
        return Err(refuse(file, path, "empty; list at least one sensor"));
    }
    let mut seen = BTreeSet::new();
    for (i, s) in list.iter().enumerate() {
        if s.is_onboard() != onboard {
            let (here, kinds) = if onboard {
                ("on-board", Sensor::ONBOARD)
            } else {
                ("wayside", Sensor::WAYSIDE)
            };
            let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
            return Err(refuse(
                file,
                format!("{path}.{i}"),
                format!(
                    "`{}` is not a {here} sensor; choose from {}",
                    s.name(),
                    names.join(", ")
                ),
            ));
        }
        if !seen.insert(*s) {
            return Err(refuse(
                file,
                format!("{path}.{i}"),
                format!("`{}` is listed twice", s.name()),
            ));
        }
    }
    Ok(())
}

/// Checks the section against the plan; returns the partition axes.
fn check(file: &str, spec: &DatasetSpec, plan: &Plan) -> Result<Vec<(usize, String)>> {
    if spec.onboard.is_none() && spec.wayside.is_none() {
        return Err(refuse(
            file,
            "dataset",
            "no sensors: give `onboard`, `wayside` or both",
        ));
    }
    if plan.repeated_points() > 0 {
        return Err(refuse(
            file,
            "sampling",
            "the design repeats points; a dataset needs every run distinct",
        ));
    }
    let mut configured: BTreeSet<Sensor> = BTreeSet::new();
    if let Some(o) = &spec.onboard {
        sensor_list(file, "dataset.onboard.sensors", &o.sensors, true)?;
        configured.extend(&o.sensors);
        if let Some(l) = o.windows.length_m {
            positive(file, "dataset.onboard.windows.length_m", l)?;
        }
        if !o.windows.start_m.is_finite() {
            return Err(refuse(
                file,
                "dataset.onboard.windows.start_m",
                "must be a finite position (m)",
            ));
        }
        let cars = plan.runs.first().map(|r| r.spec.params().vehicle.cars);
        for run in &plan.runs {
            if !matches!(run.spec.params().load, Load::Vehicle) {
                return Err(refuse(
                    file,
                    format!("run {} load", run.index),
                    "on-board sensors need `load.kind` = \"vehicle\"",
                ));
            }
            if Some(run.spec.params().vehicle.cars) != cars {
                return Err(refuse(
                    file,
                    format!("run {} vehicle.cars", run.index),
                    "every run of a dataset with on-board sensors needs the same number of \
                     cars (the table's columns name every wheelset)",
                ));
            }
        }
    }
    if let Some(w) = &spec.wayside {
        sensor_list(file, "dataset.wayside.sensors", &w.sensors, false)?;
        configured.extend(&w.sensors);
        if w.positions_m.is_empty() {
            return Err(refuse(
                file,
                "dataset.wayside.positions_m",
                "empty; give at least one sensor position (m)",
            ));
        }
        for run in &plan.runs {
            let what = format!("run {}", run.index);
            on_track(
                file,
                &w.positions_m,
                run.spec.params().track.length_m,
                &what,
            )?;
        }
        for (i, &x) in w.positions_m.iter().enumerate() {
            if w.positions_m[..i].contains(&x) {
                let path = format!("dataset.wayside.positions_m.{i}");
                return Err(refuse(file, path, format!("{x} m is listed twice")));
            }
        }
        if let Some(m) = w.windows.margin_m {
            positive(file, "dataset.wayside.windows.margin_m", m)?;
        }
        if let Some(z) = w.zone_length_m {
            positive(file, "dataset.wayside.zone_length_m", z)?;
        }
    }
    let m = &spec.measurement;
    if let Some(fs) = m.sample_rate_hz {
        positive(file, "dataset.measurement.sample_rate_hz", fs)?;
    }
    if let Some(bp) = &m.band_pass {
        let at = "dataset.measurement.band_pass";
        positive(file, &format!("{at}.low_hz"), bp.low_hz)?;
        positive(file, &format!("{at}.high_hz"), bp.high_hz)?;
        positive(file, &format!("{at}.transition_hz"), bp.transition())?;
        if bp.high_hz <= bp.low_hz {
            return Err(refuse(
                file,
                format!("{at}.high_hz"),
                format!("{} Hz must lie above low_hz = {} Hz", bp.high_hz, bp.low_hz),
            ));
        }
        if bp.transition() >= bp.low_hz {
            return Err(refuse(
                file,
                format!("{at}.transition_hz"),
                format!(
                    "{} Hz must be below low_hz = {} Hz (the lower stop band starts at low_hz − \
                     transition_hz)",
                    bp.transition(),
                    bp.low_hz
                ),
            ));
        }
        if let Some(fs) = m.sample_rate_hz {
            if bp.high_hz + bp.transition() > 0.5 * fs {
                return Err(refuse(
                    file,
                    format!("{at}.high_hz"),
                    format!(
                        "high_hz + transition_hz = {} Hz is above the Nyquist frequency {} Hz \
                         of sample_rate_hz; lower it or raise the sample rate",
                        bp.high_hz + bp.transition(),
                        0.5 * fs
                    ),
                ));
            }
        }
    }
    for (s, &rms) in &m.noise_rms {
        let path = format!("dataset.measurement.noise_rms.{}", s.name());
        if !(rms.is_finite() && rms >= 0.0) {
            return Err(refuse(file, path, format!("{rms} must be ≥ 0 and finite")));
        }
        if !configured.contains(s) {
            return Err(refuse(
                file,
                path,
                format!("`{}` is not among the configured sensors", s.name()),
            ));
        }
    }
    let mut names = BTreeSet::new();
    for (i, &(lo, hi)) in spec.features.bands_hz.iter().enumerate() {
        let path = format!("dataset.features.bands_hz.{i}");
        let ok = lo.is_finite() && lo >= 0.0 && hi.is_none_or(|h| h.is_finite() && h > lo);
        if !ok {
            return Err(refuse(
                file,
                path,
                format!("[{lo}, {hi:?}] needs 0 ≤ low < high (high null = to Nyquist)"),
            ));
        }
        if !names.insert(band_name(lo, hi)) {
            return Err(refuse(file, path, "the band is listed twice"));
        }
    }
    let t = spec.labels.present_min_overlap_m;
    if !(t.is_finite() && t >= 0.0) {
        return Err(refuse(
            file,
            "dataset.labels.present_min_overlap_m",
            format!("{t} must be ≥ 0 m"),
        ));
    }
    for run in &plan.runs {
        check_windows(file, spec, run)?;
    }
    partitions(file, spec, plan)
}

/// Refuses, at plan time, a run whose measurement chain cannot be built (a sample rate above
/// the solver's) or whose filters' settling margins leave no time for a single window: the
/// record usable for windows starts after the fade-in and the margin, ends a margin before the
/// end of the run (on board also within the metrics window), and must hold at least the
/// shortest window (an on-board window's length, a wayside axle window's `2 margin`, at the
/// run's speed). For `run.dt_s = "auto"` the chain is designed at an upper bound of the
/// step the run will resolve ([`crate::budget::Estimate::dt_upper_s`]): a chain accepted there
/// is accepted at the smaller step (the solver's rate is higher; the filters' margins in
/// seconds change by less than a step).
fn check_windows(file: &str, spec: &DatasetSpec, run: &crate::study::PlannedRun) -> Result<()> {
    let point = &run.spec;
    let p = point.params();
    let e = crate::budget::Estimate::of(point);
    let m = &spec.measurement;
    let band = m.band_pass.map(|b| (b.low_hz, b.high_hz, b.transition()));
    let at = format!("run {}", run.index);
    let design = super::signal::ChainDesign::new(e.dt_upper_s, m.sample_rate_hz, band)
        .map_err(|reason| refuse(file, format!("{at}: dataset.measurement"), reason))?;
    let v = point.speed_m_s();
    let front0 = point.front_start_m();
    let duration = point.duration_s();
    let margin = design.margin_s();
    let start = point.fade_in_s().max(margin);
    let end = duration - margin;
    let no_room = |what: &str, needed: f64, lo: f64, hi: f64| {
        refuse(
            file,
            format!("{at}: dataset.{what}"),
            format!(
                "no window fits: the record usable for windows runs from {lo:.3} s to {hi:.3} s \
                 (the filters need {margin:.3} s at each end, the fade-in {:.3} s), shorter than \
                 one window ({needed:.3} s); widen the band-pass transition \
                 (dataset.measurement.band_pass.transition_hz), lengthen the run \
                 (run.end_front_wheel_m) or shorten the windows",
                point.fade_in_s()
            ),
        )
    };
    if let Some(o) = &spec.onboard {
        let [w0, w1] = point.window_front_wheel_m();
        let lo = start.max((w0 - front0) / v);
        let hi = end.min((w1 - front0) / v);
        let needed = o.windows.length_m.unwrap_or(p.track.slab.length_m) / v;
        if hi - lo < needed {
            return Err(no_room("onboard", needed, lo, hi));
        }
    }
    if let Some(w) = &spec.wayside {
        let margin_m = w.windows.margin_m.unwrap_or(0.5 * p.vehicle.wheelbase_m);
        let needed = 2.0 * margin_m / v;
        if end - start < needed {
            return Err(no_room("wayside", needed, start, end));
        }
    }
    Ok(())
}

fn partitions(file: &str, spec: &DatasetSpec, plan: &Plan) -> Result<Vec<(usize, String)>> {
    let axis_of = |p: &str| plan.axes.iter().position(|a| a.path == p);
    let paths: Vec<String> = match &spec.partition_by {
        Some(p) => p.clone(),
        None => ["run.speed_kmh", "irregularity.seed"]
            .iter()
            .filter(|p| axis_of(p).is_some())
            .map(|p| p.to_string())
            .collect(),
    };
    let mut out: Vec<(usize, String)> = Vec::new();
    for (i, p) in paths.iter().enumerate() {
        let path = format!("dataset.partition_by.{i}");
        let Some(a) = axis_of(p) else {
            let axes: Vec<&str> = plan.axes.iter().map(|a| a.path.as_str()).collect();
            return Err(refuse(
                file,
                path,
                format!(
                    "`{p}` is not an axis of the study (axes: {})",
                    if axes.is_empty() {
                        "none".to_string()
                    } else {
                        axes.join(", ")
                    }
                ),
            ));
        };
        let key = partition_key(p);
        if out.iter().any(|(_, k)| *k == key) {
            return Err(refuse(
                file,
                path,
                format!("two partition axes end in `{key}`; keep one"),
            ));
        }
        if plan.axes[a].kind == AxisKind::Str {
            for v in &plan.axes[a].values {
                let s = v.to_string();
                let s = s.trim_matches('"');
                if !s
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
                {
                    return Err(refuse(
                        file,
                        path,
                        format!("value {s:?} cannot name a directory"),
                    ));
                }
            }
        }
        out.push((a, key));
    }
    Ok(out)
}
