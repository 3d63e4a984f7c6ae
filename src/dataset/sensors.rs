//! Sensors on one run: which solver channel each sensor reads and where it sits, and the
//! extraction of a run's windows (measurement chain → windows → labels and features). No I/O.

use std::ops::Range;

use super::features::{Extractor, Features};
use super::labels::{label, Labels};
use super::signal::{noise_seed, Chain};
use super::spec::{DatasetSpec, Sensor};
use super::windows::{
    onboard_windows, passage_windows, track_windows, valid_samples, PassageWindow, TrackWindow,
};
use crate::error::{Error, Result};
use crate::model::track::lay_slabs;
use crate::params::{position_label, RunParams};
use crate::solve::{self, Observe, RunOutput};
use crate::study::PlannedRun;

/// Fewest samples a window may hold (features of shorter windows mean little).
pub const MIN_SAMPLES: usize = 16;

/// One sensor on one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Column prefix: `axle_box2_acc`, `contact_force2`, `bogie1_acc`, `car_body1_acc`;
    /// wayside: the kind (`slab_acc`), the row names the position.
    pub column: String,
    /// Kind.
    pub sensor: Sensor,
    /// Solver channel read (`wheelset2_acc`, `slab_acc_at_48_375m`); also names its noise.
    pub channel: String,
    /// On-board: distance behind the leading wheelset (m); wayside: the position (m).
    pub position_m: f64,
}

/// The on-board sensors of a train whose wheelsets are `wheel_offsets_m` behind the leading
/// one (four per car, front to rear), in the order of `sensors`.
pub fn onboard_instances(sensors: &[Sensor], wheel_offsets_m: &[f64]) -> Vec<Instance> {
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let mut out = Vec::new();
    for &s in sensors {
        let (group, column, channel): (usize, &str, &str) = match s {
            Sensor::AxleBoxAcc => (1, "axle_box{}_acc", "wheelset{}_acc"),
            Sensor::ContactForce => (1, "contact_force{}", "contact_force{}"),
            Sensor::BogieAcc => (2, "bogie{}_acc", "bogie{}_acc"),
            Sensor::CarBodyAcc => (4, "car_body{}_acc", "car_body{}_acc"),
            _ => continue,
        };
        for (i, wheels) in wheel_offsets_m.chunks(group).enumerate() {
            let n = (i + 1).to_string();
            out.push(Instance {
                column: column.replace("{}", &n),
                sensor: s,
                channel: channel.replace("{}", &n),
                position_m: mean(wheels),
            });
        }
    }
    out
}

/// The wayside sensors at `position_m`, in the order of `sensors`.
pub fn wayside_instances(sensors: &[Sensor], position_m: f64) -> Vec<Instance> {
    let label = position_label(position_m);
    sensors
        .iter()
        .filter(|s| !s.is_onboard())
        .map(|&s| Instance {
            column: s.name().to_string(),
            sensor: s,
            channel: format!("{}_at_{label}", s.name()),
            position_m,
        })
        .collect()
}

/// One on-board window of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct OnboardRow {
    /// The stretch of track.
    pub window: TrackWindow,
    /// Its labels.
    pub labels: Labels,
    /// Features of each sensor (instance order).
    pub features: Vec<Features>,
    /// Measured samples of each sensor (empty unless `features.raw`).
    pub raw: Vec<Vec<f64>>,
}

/// One wayside window of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct WaysideRow {
    /// Sensor position (m).
    pub sensor_m: f64,
    /// The passage window.
    pub window: PassageWindow,
    /// The stretch of track the labels describe `[start, end)` (m).
    pub zone_m: (f64, f64),
    /// Its labels (reference point: the sensor).
    pub labels: Labels,
    /// Features of each sensor kind (instance order).
    pub features: Vec<Features>,
    /// Measured samples (empty unless `features.raw`).
    pub raw: Vec<Vec<f64>>,
}

/// Everything a run contributes to the dataset.
#[derive(Debug, Clone)]
pub struct Extracted {
    /// The solver's output (metrics, info; histories with every body when on-board).
    pub output: RunOutput,
    /// Sample interval of the measured records (s).
    pub dt_s: f64,
    /// On-board sensors and rows.
    pub onboard: Option<(Vec<Instance>, Vec<OnboardRow>)>,
    /// Wayside sensor kinds (every position has the same; `position_m` is the last one's) and
    /// rows.
    pub wayside: Option<(Vec<Instance>, Vec<WaysideRow>)>,
}

fn too_short(field: &str, value: f64, n: usize, speed: f64, dt: f64) -> Error {
    Error::invalid(
        field,
        value,
        format!(
            "a window holds only {n} samples (at {speed:.2} m/s and {:.1} Hz; at least \
             {MIN_SAMPLES} are needed): lengthen the windows or raise \
             `dataset.measurement.sample_rate_hz`",
            1.0 / dt
        ),
    )
}

/// Runs one planned point and cuts, labels and describes its windows.
pub fn extract(spec: &DatasetSpec, run: &PlannedRun) -> Result<Extracted> {
    crate::study::execute::with_prepared(&run.spec, &run.budget, |prepared| {
        extract_from(spec, run, prepared)
    })
}

fn extract_from(
    spec: &DatasetSpec,
    run: &PlannedRun,
    prepared: &solve::Prepared,
) -> Result<Extracted> {
    let p: &RunParams = run.spec.params();
    let output = prepared.run_observing(Observe {
        every_body: spec.onboard.is_some(),
    })?;
    let h = &output.histories;
    let m = &spec.measurement;
    let band = m.band_pass.map(|b| (b.low_hz, b.high_hz, b.transition()));
    let chain = Chain::new(prepared.dt_s, m.sample_rate_hz, band)
        .map_err(|reason| Error::invalid("dataset.measurement", "(see reason)", reason))?;
    let dt = chain.dt_s;
    let speed = prepared.spec.speed_m_s();
    let end_s = h.time_s.last().copied().unwrap_or(0.0);
    let margin = chain.margin_s();
    let start_s = run.spec.fade_in_s().max(margin);
    let measure = |inst: &Instance| -> Result<Vec<f64>> {
        let c = h.channel(&inst.channel).ok_or_else(|| {
            Error::invalid(
                "dataset",
                inst.column.as_str(),
                format!("the run has no channel `{}`", inst.channel),
            )
        })?;
        let rms = m.noise_rms.get(&inst.sensor).copied().unwrap_or(0.0);
        Ok(chain.measure(
            &c.values,
            rms,
            noise_seed(m.seed, &run.run_id, &inst.channel),
        ))
    };
    let slabs: Vec<(f64, f64)> = lay_slabs(&p.track, 2)
        .iter()
        .map(|&(s, l, _)| (s, l))
        .collect();
    let threshold = spec.labels.present_min_overlap_m;
    let bands = &spec.features.bands_hz;
    let taper = spec.features.taper;
    let mut ex = Extractor::default();
    let mut describe = |signals: &[Vec<f64>], ranges: &[Range<usize>]| {
        let features: Vec<Features> = signals
            .iter()
            .zip(ranges)
            .map(|(s, r)| ex.features(&s[r.clone()], dt, bands, taper))
            .collect();
        let raw: Vec<Vec<f64>> = if spec.features.raw {
            signals
                .iter()
                .zip(ranges)
                .map(|(s, r)| s[r.clone()].to_vec())
                .collect()
        } else {
            Vec::new()
        };
        (features, raw)
    };

    let onboard = match &spec.onboard {
        None => None,
        Some(o) => {
            let instances = onboard_instances(&o.sensors, prepared.spec.wheel_offsets_m());
            let signals: Vec<Vec<f64>> = instances.iter().map(measure).collect::<Result<_>>()?;
            let n = signals.first().map_or(0, Vec::len);
            let (i0, i1) = h.vehicle_window;
            let lo = start_s.max(h.time_s[i0]);
            let hi = (end_s - margin).min(h.time_s[i1]);
            let candidates =
                track_windows(&o.windows, p.track.slab.length_m, p.track.length_m, &slabs);
            let offsets: Vec<f64> = instances.iter().map(|i| i.position_m).collect();
            let windows = valid_samples(lo, hi, dt, n).map_or(Vec::new(), |valid| {
                onboard_windows(
                    &candidates,
                    &offsets,
                    prepared.spec.front_start_m(),
                    speed,
                    dt,
                    valid,
                )
            });
            let mut rows = Vec::with_capacity(windows.len());
            for (w, ranges) in windows {
                if let Some(short) = ranges.iter().map(|r| r.len()).find(|&k| k < MIN_SAMPLES) {
                    let len = w.end_m - w.start_m;
                    return Err(too_short(
                        "dataset.onboard.windows.length_m",
                        len,
                        short,
                        speed,
                        dt,
                    ));
                }
                let labels = label(
                    &p.track.defects,
                    w.start_m,
                    w.end_m,
                    w.centre_m(),
                    threshold,
                );
                let (features, raw) = describe(&signals, &ranges);
                rows.push(OnboardRow {
                    window: w,
                    labels,
                    features,
                    raw,
                });
            }
            Some((instances, rows))
        }
    };

    let wayside = match &spec.wayside {
        None => None,
        Some(w) => {
            let margin_m = w.windows.margin_m.unwrap_or(0.5 * p.vehicle.wheelbase_m);
            let mut rows = Vec::new();
            let mut kinds = Vec::new();
            for &x in &w.positions_m {
                let instances = wayside_instances(&w.sensors, x);
                let signals: Vec<Vec<f64>> =
                    instances.iter().map(measure).collect::<Result<_>>()?;
                let n = signals.first().map_or(0, Vec::len);
                let zone = match w.zone_length_m {
                    Some(z) => (x - 0.5 * z, x + 0.5 * z),
                    None => slabs.iter().find(|&&(s, l)| s <= x && x < s + l).map_or(
                        (
                            x - 0.5 * p.track.slab.length_m,
                            x + 0.5 * p.track.slab.length_m,
                        ),
                        |&(s, l)| (s, s + l),
                    ),
                };
                let labels = label(&p.track.defects, zone.0, zone.1, x, threshold);
                let windows =
                    valid_samples(start_s, end_s - margin, dt, n).map_or(Vec::new(), |valid| {
                        passage_windows(
                            w.windows.per,
                            margin_m,
                            x,
                            prepared.spec.wheel_offsets_m(),
                            prepared.spec.front_start_m(),
                            speed,
                            dt,
                            valid,
                        )
                    });
                for pw in windows {
                    if pw.samples.len() < MIN_SAMPLES {
                        return Err(too_short(
                            "dataset.wayside.windows.margin_m",
                            margin_m,
                            pw.samples.len(),
                            speed,
                            dt,
                        ));
                    }
                    let ranges = vec![pw.samples.clone(); signals.len()];
                    let (features, raw) = describe(&signals, &ranges);
                    rows.push(WaysideRow {
                        sensor_m: x,
                        window: pw,
                        zone_m: zone,
                        labels,
                        features,
                        raw,
                    });
                }
                kinds = instances;
            }
            Some((kinds, rows))
        }
    };
    Ok(Extracted {
        output,
        dt_s: dt,
        onboard,
        wayside,
    })
}
