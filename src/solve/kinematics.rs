//! Where the train is at each step, and which steps see a point of the track: the one place for
//! `x = x0 + v t` and for turning a position into a sample index.

/// Tolerance at window edges, in samples: a sample that lies on an edge up to rounding counts as
/// lying on it (so it belongs to the window that starts there).
const EDGE_SAMPLES: f64 = 1e-9;

/// The first whole sample index at or after the fractional index `s`, up to rounding.
pub fn first_index_at_or_after(s: f64) -> f64 {
    (s - EDGE_SAMPLES).ceil()
}

/// The last whole sample index at or before the fractional index `s`, up to rounding.
pub fn last_index_at_or_before(s: f64) -> f64 {
    (s + EDGE_SAMPLES).floor()
}

/// A point moving at constant speed along the track, sampled every `dt_s` from t = 0: at sample
/// n (time t = n Δt) it is at `start_m + speed_m_s · t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position at t = 0 (m).
    pub start_m: f64,
    /// Speed (m/s).
    pub speed_m_s: f64,
    /// Sampling interval, the time step (s).
    pub dt_s: f64,
}

impl Kinematics {
    /// Time (s) and position (m) at sample `n`.
    #[inline(always)]
    pub fn at(&self, n: usize) -> (f64, f64) {
        let t = n as f64 * self.dt_s;
        (t, self.start_m + self.speed_m_s * t)
    }

    /// The same motion for a point `offset_m` behind this one.
    pub fn behind(&self, offset_m: f64) -> Kinematics {
        Kinematics {
            start_m: self.start_m - offset_m,
            ..*self
        }
    }

    /// When the point is at `x_m` (s; negative before the start).
    pub fn time_when_at(&self, x_m: f64) -> f64 {
        (x_m - self.start_m) / self.speed_m_s
    }

    /// The fractional sample index at which the point is at `x_m`.
    fn index_at(&self, x_m: f64) -> f64 {
        (x_m - self.start_m) / (self.speed_m_s * self.dt_s)
    }

    /// The first sample at which the point is at or past `x_m` (up to rounding; negative
    /// before the start).
    pub fn first_sample_at_or_after(&self, x_m: f64) -> i64 {
        first_index_at_or_after(self.index_at(x_m)) as i64
    }

    /// The last sample at which the point is at or before `x_m` (up to rounding; negative
    /// before the start).
    pub fn last_sample_at_or_before(&self, x_m: f64) -> i64 {
        last_index_at_or_before(self.index_at(x_m)) as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_on_an_edge_up_to_rounding_is_on_it() {
        // Samples every 0.1 m. x = 0.3 m is sample 3, but 0.3 / 0.1 is 2.9999999999999996 in
        // floating point: without the tolerance sample 3 would not be "at or before" it.
        let k = Kinematics {
            start_m: 0.0,
            speed_m_s: 100.0,
            dt_s: 1e-3,
        };
        assert!(k.index_at(0.3) < 3.0);
        assert_eq!(k.first_sample_at_or_after(0.3), 3);
        assert_eq!(k.last_sample_at_or_before(0.3), 3);
        // Off the edge by a tenth of a sample: the neighbours.
        assert_eq!(k.first_sample_at_or_after(0.31), 4);
        assert_eq!(k.last_sample_at_or_before(0.29), 2);
        // A point 0.25 m behind reaches x = 0 2.5 samples later.
        let b = k.behind(0.25);
        assert_eq!(b.first_sample_at_or_after(0.0), 3);
        assert_eq!(b.last_sample_at_or_before(0.0), 2);
        let (t, x) = b.at(5);
        assert!((t - 5e-3).abs() < 1e-15 && (x - 0.25).abs() < 1e-12);
    }
}
