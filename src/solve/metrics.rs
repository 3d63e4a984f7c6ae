//! Channel statistics (docs/model.md §10): max, min, peak |x|, RMS and standard deviation over a window.

use std::collections::BTreeMap;

use serde::Serialize;

use super::system::Histories;

/// Statistics of one channel over its recording window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Largest value.
    pub max: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest absolute value.
    pub peak: f64,
    /// Root mean square.
    pub rms: f64,
    /// Standard deviation (population).
    pub std: f64,
}

impl Stats {
    /// Statistics of `x` (NaN for an empty slice).
    pub fn of(x: &[f64]) -> Stats {
        if x.is_empty() {
            return Stats {
                max: f64::NAN,
                min: f64::NAN,
                peak: f64::NAN,
                rms: f64::NAN,
                std: f64::NAN,
            };
        }
        let n = x.len() as f64;
        let (mut max, mut min, mut s, mut s2) = (f64::NEG_INFINITY, f64::INFINITY, 0.0, 0.0);
        for &v in x {
            max = max.max(v);
            min = min.min(v);
            s += v;
            s2 += v * v;
        }
        let mean = s / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        Stats {
            max,
            min,
            peak: max.abs().max(min.abs()),
            rms: (s2 / n).sqrt(),
            std: var.sqrt(),
        }
    }

    /// The named statistics, in a fixed order.
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("max", self.max),
            ("min", self.min),
            ("peak", self.peak),
            ("rms", self.rms),
            ("std", self.std),
        ]
    }
}

/// Standard deviation of `a − b` (same length).
pub fn std_of_difference(a: &[f64], b: &[f64]) -> f64 {
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    Stats::of(&d).std
}

/// A run's channel metrics: `{channel}_{max|min|peak|rms|std}` over each channel's recording
/// window, and for the leading wheel's `contact_force` its dynamic factor `max / P₀` and
/// unloading rate `(P₀ − min) / P₀`, with `nominal_wheel_load_n` the static wheel load P₀ (N).
pub fn channel_metrics(histories: &Histories, nominal_wheel_load_n: f64) -> BTreeMap<String, f64> {
    let p0 = nominal_wheel_load_n;
    let mut metrics = BTreeMap::new();
    for c in &histories.channels {
        let s = Stats::of(histories.window(c));
        for (k, val) in s.named() {
            metrics.insert(format!("{}_{k}", c.name), val);
        }
        if c.name == "contact_force" {
            metrics.insert("contact_force_dynamic_factor".into(), s.max / p0);
            metrics.insert("contact_force_unloading_rate".into(), (p0 - s.min) / p0);
        }
    }
    metrics
}
