//! Sensitivity indices from a sampled design: first-order and total Sobol' indices from a
//! Saltelli design, Morris μ*, μ, σ from elementary-effects trajectories, with bootstrap
//! percentile confidence intervals.
//!
//! The estimators ([`sobol_indices`], [`morris_indices`]) take plain arrays. [`analyze`] takes
//! the observations of a design — one labelled value per design point, `None` for a failed or
//! missing run — checks that the design is complete, drops incomplete groups explicitly (a
//! Saltelli row j with any of A_j, B_j, AB_ij missing; a Morris trajectory with any step
//! missing) and reports them. [`file`] reads the observations from a `metrics.parquet`.

pub mod file;

use std::collections::{BTreeMap, BTreeSet};

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::sampling::{below, morris_delta, DesignInfo, DesignLabel, Method};

/// Bootstrap settings: resample the sample rows j (Saltelli) or trajectories (Morris) with
/// replacement, `resamples` times, and take the central `confidence` percentile interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bootstrap {
    /// Number of resamples (0: no intervals, they equal the estimate).
    pub resamples: usize,
    /// Level of the percentile interval, e.g. 0.95.
    pub confidence: f64,
    /// Seed of the resampling (ChaCha8).
    pub seed: u64,
}

impl Default for Bootstrap {
    fn default() -> Self {
        Bootstrap {
            resamples: 1000,
            confidence: 0.95,
            seed: 0,
        }
    }
}

/// Sobol' indices of one parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SobolIndex {
    /// Dotted parameter path.
    pub parameter: String,
    /// First-order index S_i (Saltelli 2010).
    pub s1: f64,
    /// Lower end of the bootstrap interval of S_i.
    pub s1_low: f64,
    /// Upper end of the bootstrap interval of S_i.
    pub s1_high: f64,
    /// Total index ST_i (Jansen 1999).
    pub st: f64,
    /// Lower end of the bootstrap interval of ST_i.
    pub st_low: f64,
    /// Upper end of the bootstrap interval of ST_i.
    pub st_high: f64,
}

/// Morris statistics of one parameter, elementary effects in units of the output per full
/// parameter range (see [`morris_indices`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MorrisIndex {
    /// Dotted parameter path.
    pub parameter: String,
    /// Mean of the absolute elementary effects.
    pub mu_star: f64,
    /// Lower end of the bootstrap interval of μ*.
    pub mu_star_low: f64,
    /// Upper end of the bootstrap interval of μ*.
    pub mu_star_high: f64,
    /// Mean of the elementary effects.
    pub mu: f64,
    /// Sample standard deviation of the elementary effects (r − 1 in the denominator; 0 for a
    /// single trajectory).
    pub sigma: f64,
}

fn mean(x: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = x.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    s / n as f64
}

/// Most bootstrap resamples accepted: every resample keeps one value per statistic, so the
/// intervals of a few dozen statistics stay within some hundred megabytes.
pub const MAX_RESAMPLES: usize = 1_000_000;

/// Central `confidence` percentile interval of `values` (linear interpolation).
fn percentile_interval(mut values: Vec<f64>, confidence: f64) -> (f64, f64) {
    values.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let x = p * (values.len() - 1) as f64;
        let (i, f) = (x.floor() as usize, x.fract());
        let j = (i + 1).min(values.len() - 1);
        values[i] + f * (values[j] - values[i])
    };
    let tail = 0.5 * (1.0 - confidence);
    (q(tail), q(1.0 - tail))
}

/// Bootstrap intervals of the statistics `stat(rows)` (a vector of k values computed from a
/// list of row indices): `resamples` draws of n rows with replacement.
fn bootstrap(
    n: usize,
    k: usize,
    boot: &Bootstrap,
    estimate: &[f64],
    stat: impl Fn(&[usize]) -> Vec<f64>,
) -> Vec<(f64, f64)> {
    if boot.resamples == 0 || n == 0 {
        return estimate.iter().map(|&e| (e, e)).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(boot.seed);
    let mut draws: Vec<Vec<f64>> = vec![Vec::with_capacity(boot.resamples); k];
    let mut rows = vec![0usize; n];
    for _ in 0..boot.resamples {
        for r in rows.iter_mut() {
            *r = below(&mut rng, n);
        }
        for (d, v) in draws.iter_mut().zip(stat(&rows)) {
            d.push(v);
        }
    }
    draws
        .into_iter()
        .map(|d| percentile_interval(d, boot.confidence))
        .collect()
}

/// Output variance of the rows: population variance of f_A and f_B together.
fn variance(f_a: &[f64], f_b: &[f64], rows: &[usize]) -> f64 {
    let all = || rows.iter().flat_map(|&j| [f_a[j], f_b[j]]);
    let m = mean(all());
    mean(all().map(|y| (y - m) * (y - m)))
}

/// `[S_1 … S_d, ST_1 … ST_d]` over the given rows.
fn sobol_stats(f_a: &[f64], f_b: &[f64], f_ab: &[Vec<f64>], rows: &[usize]) -> Vec<f64> {
    let v = variance(f_a, f_b, rows);
    let m = mean(rows.iter().flat_map(|&j| [f_a[j], f_b[j]]));
    let first = f_ab
        .iter()
        .map(|ab| mean(rows.iter().map(|&j| (f_b[j] - m) * (ab[j] - f_a[j]))) / v);
    let total = f_ab
        .iter()
        .map(|ab| mean(rows.iter().map(|&j| (f_a[j] - ab[j]) * (f_a[j] - ab[j]))) / (2.0 * v));
    first.chain(total).collect()
}

/// First-order and total Sobol' indices from a Saltelli design with N complete rows:
/// `f_a[j]`, `f_b[j]` and `f_ab[i][j]` (parameter i from B). With V the variance and m the mean
/// of f_A and f_B together, S_i = mean((f_B − m) (f_ABi − f_A)) / V (Saltelli et al. 2010, on
/// the centred output: E[f_ABi − f_A] = 0, so centring leaves the estimator's expectation
/// unchanged, but stops its variance growing with m², which matters for outputs such as a
/// contact force of 10^5 N ± 10 %) and ST_i = mean((f_A − f_ABi)²) / (2V) (Jansen 1999). Also
/// returns V. A constant output (V = 0) gives NaN indices.
pub fn sobol_indices(
    f_a: &[f64],
    f_b: &[f64],
    f_ab: &[Vec<f64>],
    names: &[String],
    boot: &Bootstrap,
) -> (f64, Vec<SobolIndex>) {
    let d = f_ab.len();
    let all: Vec<usize> = (0..f_a.len()).collect();
    let est = sobol_stats(f_a, f_b, f_ab, &all);
    let ci = bootstrap(f_a.len(), 2 * d, boot, &est, |rows| {
        sobol_stats(f_a, f_b, f_ab, rows)
    });
    let indices = (0..d)
        .map(|i| SobolIndex {
            parameter: names[i].clone(),
            s1: est[i],
            s1_low: ci[i].0,
            s1_high: ci[i].1,
            st: est[d + i],
            st_low: ci[d + i].0,
            st_high: ci[d + i].1,
        })
        .collect();
    (variance(f_a, f_b, &all), indices)
}

/// Morris statistics from elementary effects `effects[i][t]` (parameter i, trajectory t). An
/// elementary effect is (f(x ± Δ e_i) − f(x)) / (±Δ) with x and Δ in unit coordinates (the
/// parameters' cumulative probabilities), so it is the output change per full parameter range:
/// for f = Σ β_i x_i with x_i uniform on [low_i, high_i] every effect is β_i (high_i − low_i).
pub fn morris_indices(
    effects: &[Vec<f64>],
    names: &[String],
    boot: &Bootstrap,
) -> Vec<MorrisIndex> {
    let r = effects.first().map_or(0, Vec::len);
    let mu_star = |rows: &[usize]| -> Vec<f64> {
        effects
            .iter()
            .map(|e| mean(rows.iter().map(|&t| e[t].abs())))
            .collect()
    };
    let all: Vec<usize> = (0..r).collect();
    let est = mu_star(&all);
    let ci = bootstrap(r, effects.len(), boot, &est, mu_star);
    effects
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let mu = mean(e.iter().copied());
            let sigma = if r > 1 {
                (e.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / (r - 1) as f64).sqrt()
            } else {
                0.0
            };
            MorrisIndex {
                parameter: names[i].clone(),
                mu_star: est[i],
                mu_star_low: ci[i].0,
                mu_star_high: ci[i].1,
                mu,
                sigma,
            }
        })
        .collect()
}

/// One point of a design as observed: its label and the metric value (`None` if the run
/// failed, or its value is missing or not finite).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The design label.
    pub label: DesignLabel,
    /// The metric value of an ok run.
    pub value: Option<f64>,
}

/// A design group (Saltelli row j, Morris trajectory) left out of the estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Incomplete {
    /// Saltelli row j or Morris trajectory index.
    pub index: u64,
    /// Blocks with no row at all.
    pub missing: Vec<String>,
    /// Blocks whose run failed (or whose value is not finite).
    pub failed: Vec<String>,
}

/// The indices of an analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Indices {
    /// From a Saltelli design.
    Sobol {
        /// Output variance V used by the estimators.
        variance: f64,
        /// One entry per parameter, in design order.
        indices: Vec<SobolIndex>,
    },
    /// From Morris trajectories.
    Morris {
        /// Jump Δ in unit coordinates.
        delta: f64,
        /// One entry per parameter, in design order.
        indices: Vec<MorrisIndex>,
    },
}

/// The result of [`analyze`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// The metric analysed.
    pub metric: String,
    /// The design method.
    pub method: Method,
    /// Groups of the design (Saltelli rows N, Morris trajectories r).
    pub groups: usize,
    /// Complete groups used by the estimate.
    pub groups_used: usize,
    /// Groups dropped, with what was missing or failed.
    pub dropped: Vec<Incomplete>,
    /// Bootstrap settings of the intervals.
    pub bootstrap: Bootstrap,
    /// The indices.
    pub indices: Indices,
}

impl Analysis {
    /// Design points whose run failed (over every group).
    pub fn failed_points(&self) -> usize {
        self.dropped.iter().map(|g| g.failed.len()).sum()
    }
    /// Design points with no row (over every group).
    pub fn missing_points(&self) -> usize {
        self.dropped.iter().map(|g| g.missing.len()).sum()
    }
}

fn refuse(origin: &str, what: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::Parse {
        file: origin.to_string(),
        path: what.into(),
        reason: reason.into(),
    }
}

/// Parses a Morris block `Xi+` / `Xi-` into (0-based parameter, +1 or −1).
fn morris_move(block: &str) -> Option<(usize, f64)> {
    let rest = block.strip_prefix('X')?;
    let (num, sign) = match rest.strip_suffix('+') {
        Some(n) => (n, 1.0),
        None => (rest.strip_suffix('-')?, -1.0),
    };
    let i: usize = num.parse().ok()?;
    (i >= 1).then_some((i - 1, sign))
}

/// Indices of a metric over a design. `observations` holds one entry per row found (labels
/// must be unique and belong to `design`); design points without an entry count as missing.
/// Incomplete groups are dropped and listed in [`Analysis::dropped`]; it is an error when no
/// group is complete, or when the method has no estimator (latin, sobol). `origin` names the
/// source in errors.
pub fn analyze(
    design: &DesignInfo,
    observations: &[Observation],
    metric: &str,
    boot: &Bootstrap,
    origin: &str,
) -> Result<Analysis> {
    if !(boot.confidence > 0.0 && boot.confidence < 1.0) {
        return Err(Error::invalid(
            "confidence",
            boot.confidence,
            "the confidence level must be between 0 and 1 (e.g. 0.95)",
        ));
    }
    if boot.resamples > MAX_RESAMPLES {
        return Err(Error::invalid(
            "--bootstrap",
            boot.resamples,
            format!(
                "at most {MAX_RESAMPLES} resamples (10 000 already give percentile intervals \
                 to about 1 %); give fewer"
            ),
        ));
    }
    let d = design.parameters.len();
    let n = design.samples as usize;
    let names: Vec<String> = design.parameters.iter().map(|p| p.path.clone()).collect();
    let expected: BTreeSet<(u64, u64, String)> = design
        .labels()
        .into_iter()
        .map(|l| (l.index, l.step, l.block))
        .collect();
    let blocks_of = |index: u64| -> Vec<&(u64, u64, String)> {
        expected
            .range((index, 0, String::new())..(index + 1, 0, String::new()))
            .collect()
    };
    let mut seen: BTreeMap<(u64, u64, String), Option<f64>> = BTreeMap::new();
    for o in observations {
        let key = (o.label.index, o.label.step, o.label.block.clone());
        let shown = format!(
            "design point ({}, index {}, step {})",
            o.label.block, o.label.index, o.label.step
        );
        if !expected.contains(&key) {
            return Err(refuse(
                origin,
                shown,
                format!(
                    "not a point of this {} design ({} groups, {d} parameters)",
                    design.method.as_str(),
                    n
                ),
            ));
        }
        if seen
            .insert(key, o.value.filter(|v| v.is_finite()))
            .is_some()
        {
            return Err(refuse(origin, shown, "appears twice"));
        }
    }
    let mut dropped = Vec::new();
    let mut complete = Vec::new();
    for index in 0..n as u64 {
        let mut g = Incomplete {
            index,
            missing: Vec::new(),
            failed: Vec::new(),
        };
        let mut values = Vec::new();
        for key in blocks_of(index) {
            match seen.get(key) {
                None => g.missing.push(key.2.clone()),
                Some(None) => g.failed.push(key.2.clone()),
                Some(Some(v)) => values.push((key.2.as_str(), *v)),
            }
        }
        if g.missing.is_empty() && g.failed.is_empty() {
            complete.push(values);
        } else {
            dropped.push(g);
        }
    }
    if complete.is_empty() {
        return Err(refuse(
            origin,
            format!("metric '{metric}'"),
            format!(
                "no complete design group: all {n} were dropped ({} point(s) failed, {} \
                 missing)",
                dropped.iter().map(|g| g.failed.len()).sum::<usize>(),
                dropped.iter().map(|g| g.missing.len()).sum::<usize>()
            ),
        ));
    }
    let indices = match design.method {
        Method::Saltelli => {
            let mut f_a = Vec::new();
            let mut f_b = Vec::new();
            let mut f_ab = vec![Vec::new(); d];
            for group in &complete {
                for &(block, v) in group {
                    match block {
                        "A" => f_a.push(v),
                        "B" => f_b.push(v),
                        ab => {
                            let i: usize = ab[2..].parse().expect("label of the design");
                            f_ab[i - 1].push(v);
                        }
                    }
                }
            }
            let (variance, indices) = sobol_indices(&f_a, &f_b, &f_ab, &names, boot);
            Indices::Sobol { variance, indices }
        }
        Method::Morris => {
            let delta = morris_delta(design.levels.unwrap_or(4) as usize);
            let mut effects = vec![Vec::new(); d];
            for group in &complete {
                // Sorted by step: X0 first, then one move per step.
                for w in group.windows(2) {
                    let (i, sign) = morris_move(w[1].0).expect("label of the design");
                    effects[i].push((w[1].1 - w[0].1) / (sign * delta));
                }
            }
            Indices::Morris {
                delta,
                indices: morris_indices(&effects, &names, boot),
            }
        }
        Method::Latin | Method::Sobol => {
            return Err(refuse(
                origin,
                format!("design method '{}'", design.method.as_str()),
                "has no sensitivity estimator; sample with \"saltelli\" (Sobol' indices) or \
                 \"morris\" (elementary effects)",
            ))
        }
    };
    Ok(Analysis {
        metric: metric.to_string(),
        method: design.method,
        groups: n,
        groups_used: complete.len(),
        dropped,
        bootstrap: *boot,
        indices,
    })
}
