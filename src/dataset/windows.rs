//! Windows: on-board windows are stretches of track, mapped to each sensor's own samples by
//! where that sensor is; wayside windows are stretches of time around the passages.
//!
//! Positions: the leading wheelset is at `x_1(t) = x_1(0) + v t`; a sensor `e` metres behind it
//! (wheelset j: `a_j`, bogie: mean of its two wheelsets, car body: mean of its four) is at
//! `x_1(t) − e`. Sample m of a record is taken at `t_m = m Δ`. An on-board window `[a, b)` of a
//! sensor holds the samples with `a ≤ x_1(t_m) − e < b`; a wayside window `[t_0, t_1)` the
//! samples with `t_0 ≤ t_m < t_1` (both with a 1e-9-sample tolerance at the edges, so a sample
//! that lies on an edge up to rounding is in the window that starts there). The motion and the
//! rounding are the solver's own, [`Kinematics`], so the windows pick the very steps it recorded.
//!
//! Partial windows are never used: a window is kept only when every sample it needs, for every
//! sensor of its table, lies inside the *valid* time range (see [`valid_samples`]); the others
//! are dropped whole, without a row.

use std::ops::Range;

use super::spec::{Passage, Placement, TrackWindows};
use crate::solve::kinematics::{first_index_at_or_after, last_index_at_or_before, Kinematics};

/// A stretch of track `[start_m, end_m)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackWindow {
    /// Tiled: position in the tiling, 0 for the first window that lies on the track; slab
    /// centred: the slab's index from x = 0.
    pub index: u64,
    /// Start (m).
    pub start_m: f64,
    /// End (m), excluded.
    pub end_m: f64,
}

impl TrackWindow {
    /// Centre (m).
    pub fn centre_m(&self) -> f64 {
        0.5 * (self.start_m + self.end_m)
    }
}

/// Every window of the layout that lies on the track `[0, track_length_m]`; `slabs` are the
/// slabs as (start, length) in m, `slab_length_m` the default window length.
pub fn track_windows(
    spec: &TrackWindows,
    slab_length_m: f64,
    track_length_m: f64,
    slabs: &[(f64, f64)],
) -> Vec<TrackWindow> {
    let len = spec.length_m.unwrap_or(slab_length_m);
    let on_track = |a: f64, b: f64| a >= -1e-9 && b <= track_length_m + 1e-9;
    match spec.placement {
        Placement::Tiled => {
            let first = first_index_at_or_after(-spec.start_m / len) as i64;
            (first..)
                .map(|k| {
                    let a = spec.start_m + k as f64 * len;
                    (k, a, spec.start_m + (k + 1) as f64 * len)
                })
                .take_while(|&(_, _, b)| b <= track_length_m + 1e-9)
                .filter(|&(_, a, b)| on_track(a, b))
                .map(|(k, a, b)| TrackWindow {
                    index: (k - first) as u64,
                    start_m: a,
                    end_m: b,
                })
                .collect()
        }
        Placement::SlabCentred => slabs
            .iter()
            .enumerate()
            .map(|(i, &(s, l))| {
                let c = s + 0.5 * l;
                TrackWindow {
                    index: i as u64,
                    start_m: c - 0.5 * len,
                    end_m: c + 0.5 * len,
                }
            })
            .filter(|w| on_track(w.start_m, w.end_m))
            .collect(),
    }
}

/// Sample indices `[lo, hi)` of a sensor at `x0_m + speed t_m` with `a ≤ x < b`.
pub fn moving_samples(a: f64, b: f64, x0_m: f64, speed_m_s: f64, dt_s: f64) -> (i64, i64) {
    let k = Kinematics {
        start_m: x0_m,
        speed_m_s,
        dt_s,
    };
    (k.first_sample_at_or_after(a), k.first_sample_at_or_after(b))
}

/// Sample indices `[lo, hi)` with `t0 ≤ t_m < t1`.
pub fn time_samples(t0_s: f64, t1_s: f64, dt_s: f64) -> (i64, i64) {
    let at = |t: f64| first_index_at_or_after(t / dt_s) as i64;
    (at(t0_s), at(t1_s))
}

/// The first and last sample (inclusive) with time inside `[lo_s, hi_s]`, of a record of
/// `samples` samples every `dt_s`; `None` when the range holds no sample.
pub fn valid_samples(lo_s: f64, hi_s: f64, dt_s: f64, samples: usize) -> Option<(usize, usize)> {
    let first = first_index_at_or_after(lo_s / dt_s).max(0.0) as usize;
    let last = (last_index_at_or_before(hi_s / dt_s).max(-1.0) as i64).min(samples as i64 - 1);
    (last >= first as i64).then_some((first, last as usize))
}

/// `range` if it is not empty and lies inside `valid`.
fn inside(range: (i64, i64), valid: (usize, usize)) -> Option<Range<usize>> {
    let (lo, hi) = range;
    (hi > lo && lo >= valid.0 as i64 && hi - 1 <= valid.1 as i64)
        .then_some(lo as usize..hi as usize)
}

/// The on-board windows every sensor sees whole, with each sensor's samples: `offsets_m` are
/// the sensors' distances behind the leading wheelset, which starts at `front_start_m`.
pub fn onboard_windows(
    candidates: &[TrackWindow],
    offsets_m: &[f64],
    front_start_m: f64,
    speed_m_s: f64,
    dt_s: f64,
    valid: (usize, usize),
) -> Vec<(TrackWindow, Vec<Range<usize>>)> {
    candidates
        .iter()
        .filter_map(|w| {
            let ranges = offsets_m
                .iter()
                .map(|e| {
                    let r = moving_samples(w.start_m, w.end_m, front_start_m - e, speed_m_s, dt_s);
                    inside(r, valid)
                })
                .collect::<Option<Vec<_>>>()?;
            Some((*w, ranges))
        })
        .collect()
}

/// A window in time around a passage.
#[derive(Debug, Clone, PartialEq)]
pub struct PassageWindow {
    /// Axle number (1 = leading) for per-axle windows; 1 for the vehicle passage.
    pub index: u64,
    /// When the axle passes the sensor (per vehicle: midway between the first and last axle) (s).
    pub passage_s: f64,
    /// Start (s).
    pub start_s: f64,
    /// End (s), excluded.
    pub end_s: f64,
    /// Samples `[lo, hi)`.
    pub samples: Range<usize>,
}

/// The passage windows of a sensor at `sensor_m` that lie whole inside `valid`; wheel `j` is
/// `wheel_offsets_m[j]` behind the leading one, which starts at `front_start_m`; a window
/// reaches `margin_m` of travel before and after its passage.
#[allow(clippy::too_many_arguments)]
pub fn passage_windows(
    per: Passage,
    margin_m: f64,
    sensor_m: f64,
    wheel_offsets_m: &[f64],
    front_start_m: f64,
    speed_m_s: f64,
    dt_s: f64,
    valid: (usize, usize),
) -> Vec<PassageWindow> {
    let front = Kinematics {
        start_m: front_start_m,
        speed_m_s,
        dt_s,
    };
    let pass = |e: f64| front.behind(e).time_when_at(sensor_m);
    let half = margin_m / speed_m_s;
    let spans: Vec<(u64, f64, f64, f64)> = match per {
        Passage::Axle => wheel_offsets_m
            .iter()
            .enumerate()
            .map(|(j, &e)| (j as u64 + 1, pass(e), pass(e) - half, pass(e) + half))
            .collect(),
        Passage::Vehicle => {
            let first = wheel_offsets_m
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            let last = wheel_offsets_m
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            let (t0, t1) = (pass(first), pass(last));
            vec![(1, 0.5 * (t0 + t1), t0 - half, t1 + half)]
        }
    };
    spans
        .into_iter()
        .filter_map(|(index, passage_s, start_s, end_s)| {
            let samples = inside(time_samples(start_s, end_s, dt_s), valid)?;
            Some(PassageWindow {
                index,
                passage_s,
                start_s,
                end_s,
                samples,
            })
        })
        .collect()
}
