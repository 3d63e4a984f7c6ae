//! Sampling designs over the unit hypercube and their mapping to parameter distributions.
//!
//! A design is a list of points `u ∈ [0, 1)^d` with a [`DesignLabel`] each (which block of the
//! design the point belongs to); [`Distribution::quantile`] maps each coordinate to a
//! parameter value. Designs:
//! - [`latin_hypercube`]: one point per stratum `[k/N, (k+1)/N)` in every dimension;
//! - [`sobol`]: the scrambled Sobol' sequence ([`sobol::Sobol`]);
//! - [`saltelli`]: the A, B, AB_i matrices of Saltelli (2010) for first-order and total
//!   Sobol' indices, `N (d + 2)` points;
//! - [`morris`]: `r` elementary-effects trajectories of `d + 1` points on a `p`-level grid
//!   (Morris 1991), jump Δ = p / (2 (p − 1)).
//!
//! Every design is a pure function of its sizes and its seed (ChaCha8).

pub mod sobol;

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The distribution of a sampled parameter; [`Distribution::quantile`] maps `u ∈ [0, 1]` to a
/// value. Checked by [`Distribution::check`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "distribution", rename_all = "snake_case")]
pub enum Distribution {
    /// Uniform on `[low, high]`.
    Uniform {
        /// Lower bound.
        low: f64,
        /// Upper bound (> low).
        high: f64,
    },
    /// Normal, optionally clipped (values outside `clip` are set to the nearer bound).
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation (> 0).
        std: f64,
        /// Optional `[lo, hi]` clamp of the values.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        clip: Option<[f64; 2]>,
    },
    /// Log-uniform on `[low, high]`, `0 < low < high`: `ln x` is uniform.
    LogUniform {
        /// Lower bound (> 0).
        low: f64,
        /// Upper bound (> low).
        high: f64,
    },
}

/// Smallest distance of `u` from 0 and 1 before a normal quantile (about ±8.2 σ).
const U_EDGE: f64 = 1.0 / (1u64 << 53) as f64;

impl Distribution {
    /// Why the distribution is ill-defined, if it is (`low ≥ high`, `std ≤ 0`, log-uniform
    /// with `low ≤ 0`, non-finite numbers, an empty clip).
    pub fn check(&self) -> Result<(), String> {
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        match *self {
            Distribution::Uniform { low, high } | Distribution::LogUniform { low, high } => {
                if !finite(&[low, high]) {
                    return Err(format!("low = {low}, high = {high}: bounds must be finite"));
                }
                if low >= high {
                    return Err(format!("low = {low} ≥ high = {high}: need low < high"));
                }
                if matches!(self, Distribution::LogUniform { .. }) && low <= 0.0 {
                    return Err(format!(
                        "low = {low}: a log_uniform range needs 0 < low (use uniform for ranges \
                         that include zero)"
                    ));
                }
                Ok(())
            }
            Distribution::Normal { mean, std, clip } => {
                if !finite(&[mean, std]) {
                    return Err(format!("mean = {mean}, std = {std}: must be finite"));
                }
                if std <= 0.0 {
                    return Err(format!(
                        "std = {std}: the standard deviation must be above 0"
                    ));
                }
                if let Some([lo, hi]) = clip {
                    if !(finite(&[lo, hi]) && lo < hi) {
                        return Err(format!("clip = [{lo}, {hi}]: need finite lo < hi"));
                    }
                }
                Ok(())
            }
        }
    }

    /// True when `quantile(0)` and `quantile(1)` are finite bounds (not a normal without clip).
    pub fn is_bounded(&self) -> bool {
        !matches!(self, Distribution::Normal { clip: None, .. })
    }

    /// The value at cumulative probability `u ∈ [0, 1]` (monotone non-decreasing in `u`).
    /// Normal: `mean + std Φ⁻¹(u)` with `u` kept 2^-53 away from 0 and 1, then clipped.
    pub fn quantile(&self, u: f64) -> f64 {
        match *self {
            Distribution::Uniform { low, high } => low + u * (high - low),
            Distribution::LogUniform { low, high } => (low.ln() + u * (high.ln() - low.ln()))
                .exp()
                .clamp(low, high),
            Distribution::Normal { mean, std, clip } => {
                let x = mean + std * normal_quantile(u.clamp(U_EDGE, 1.0 - U_EDGE));
                match clip {
                    Some([lo, hi]) => x.clamp(lo, hi),
                    None => x,
                }
            }
        }
    }
}

/// Φ⁻¹(p) for 0 < p < 1: P. J. Acklam's rational approximation (relative error below
/// 1.2e-9), which is ample for sampling.
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Where a point sits in its design; stored as the `design_block`, `design_index` and
/// `design_step` columns of `metrics.parquet`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct DesignLabel {
    /// Saltelli: `A`, `B`, `AB1` … `ABd` (parameter i replaced from B; 1-based). Morris: `X0`
    /// for a trajectory's start, `X3+` / `X3-` for parameter 3 moved up / down by Δ from the
    /// previous step. Latin and Sobol': `sample`.
    pub block: String,
    /// Saltelli: the sample row j (shared by A_j, B_j, AB_ij); Morris: the trajectory; else the
    /// point's number.
    pub index: u64,
    /// Morris: position in the trajectory (0 … d); 0 otherwise.
    pub step: u64,
}

impl DesignLabel {
    fn new(block: impl Into<String>, index: usize, step: usize) -> DesignLabel {
        DesignLabel {
            block: block.into(),
            index: index as u64,
            step: step as u64,
        }
    }
}

/// A design: points in the unit hypercube and their labels, in run order.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Points, `d` coordinates each, in [0, 1].
    pub unit: Vec<Vec<f64>>,
    /// One label per point.
    pub labels: Vec<DesignLabel>,
}

/// Uniform draw in [0, 1) with 53 random bits.
fn uniform01(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform integer in `0..n` (n > 0), by multiply-shift.
pub fn below(rng: &mut impl Rng, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

/// Fisher–Yates permutation of `0..n`.
fn permutation(rng: &mut ChaCha8Rng, n: usize) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        p.swap(i, below(rng, i + 1));
    }
    p
}

/// `n` Latin-hypercube points in `d` dimensions (unit coordinates): in every dimension, each
/// stratum `[k/n, (k+1)/n)` holds exactly one point, placed uniformly inside it.
pub fn latin_points(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut unit = vec![vec![0.0; d]; n];
    for k in 0..d {
        let perm = permutation(&mut rng, n);
        for (point, &stratum) in unit.iter_mut().zip(&perm) {
            let x = (stratum as f64 + uniform01(&mut rng)) / n as f64;
            // Rounding must not push a point into the next stratum.
            let end = (stratum + 1) as f64 / n as f64;
            point[k] = if x < end {
                x
            } else {
                f64::from_bits(end.to_bits() - 1)
            };
        }
    }
    unit
}

fn plain(unit: Vec<Vec<f64>>) -> Sample {
    let labels = (0..unit.len())
        .map(|i| DesignLabel::new("sample", i, 0))
        .collect();
    Sample { unit, labels }
}

/// A Latin-hypercube design of `n` points ([`latin_points`]).
pub fn latin_hypercube(n: usize, d: usize, seed: u64) -> Sample {
    plain(latin_points(n, d, seed))
}

/// The first `n` points of the scrambled Sobol' sequence in `d ≤ 21` dimensions.
pub fn sobol(n: usize, d: usize, seed: u64) -> Sample {
    plain(sobol::Sobol::scrambled(d, seed).points(n))
}

/// A sampling method of a study (`"sampling": {"method": …}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Latin hypercube.
    Latin,
    /// Scrambled Sobol' sequence.
    Sobol,
    /// Saltelli's A/B/AB_i design for Sobol' indices.
    Saltelli,
    /// Morris elementary-effects trajectories.
    Morris,
}

impl Method {
    /// The name used in study files and outputs.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Latin => "latin",
            Method::Sobol => "sobol",
            Method::Saltelli => "saltelli",
            Method::Morris => "morris",
        }
    }
}

/// A sampled parameter: its dotted path and distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    /// Dotted field path of the run parameters.
    pub path: String,
    /// Its distribution.
    #[serde(flatten)]
    pub distribution: Distribution,
}

/// What `analyze` needs to rebuild a design from a metrics file: recorded as the `design`
/// key of the Parquet schema metadata (JSON) by `plan`, `sample` and `run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignInfo {
    /// The method.
    pub method: Method,
    /// Saltelli: base samples N; latin and sobol: points; Morris: trajectories r.
    pub samples: u64,
    /// Seed of the design.
    pub seed: u64,
    /// Saltelli: where A and B come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<SaltelliBase>,
    /// Morris: grid levels p.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub levels: Option<u64>,
    /// The sampled parameters in design order (parameter i of `ABi` / `Xi±` is the i-th).
    pub parameters: Vec<Parameter>,
}

impl DesignInfo {
    /// The design's points (unit coordinates) and labels.
    pub fn generate(&self) -> Sample {
        let (n, d) = (self.samples as usize, self.parameters.len());
        match self.method {
            Method::Latin => latin_hypercube(n, d, self.seed),
            Method::Sobol => sobol(n, d, self.seed),
            Method::Saltelli => saltelli(n, d, self.base.unwrap_or(SaltelliBase::Sobol), self.seed),
            Method::Morris => morris(n, d, self.levels.unwrap_or(4) as usize, self.seed),
        }
    }

    /// The labels of the design's points, in run order. A Saltelli design's labels do not
    /// depend on its base matrices, so they come without generating them (a design recorded
    /// by another tool, such as SALib, may have more parameters than the Sobol' base here).
    pub fn labels(&self) -> Vec<DesignLabel> {
        match self.method {
            Method::Saltelli => saltelli_labels(self.samples as usize, self.parameters.len()),
            _ => self.generate().labels,
        }
    }

    /// Number of points of the design.
    pub fn runs(&self) -> u64 {
        let d = self.parameters.len() as u64;
        match self.method {
            Method::Latin | Method::Sobol => self.samples,
            Method::Saltelli => self.samples.saturating_mul(d + 2),
            Method::Morris => self.samples.saturating_mul(d + 1),
        }
    }
}

/// Where the A and B matrices of a Saltelli design come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SaltelliBase {
    /// Scrambled Sobol' points in 2d dimensions (d ≤ 10): A the first d, B the last d.
    Sobol,
    /// A Latin hypercube in 2d dimensions.
    Latin,
}

/// The Saltelli design for `n` base samples in `d` dimensions: for every j, the rows A_j, B_j
/// and AB_ij (A_j with coordinate i taken from B_j), i = 1 … d, in that order.
pub fn saltelli(n: usize, d: usize, base: SaltelliBase, seed: u64) -> Sample {
    let m = match base {
        SaltelliBase::Sobol => sobol::Sobol::scrambled(2 * d, seed).points(n),
        SaltelliBase::Latin => latin_points(n, 2 * d, seed),
    };
    let mut unit = Vec::with_capacity(n * (d + 2));
    for row in &m {
        let (a, b) = row.split_at(d);
        unit.push(a.to_vec());
        unit.push(b.to_vec());
        for i in 0..d {
            let mut ab = a.to_vec();
            ab[i] = b[i];
            unit.push(ab);
        }
    }
    Sample {
        unit,
        labels: saltelli_labels(n, d),
    }
}

/// The labels of a Saltelli design in run order: for each row j, `A`, `B`, `AB1` … `ABd`.
fn saltelli_labels(n: usize, d: usize) -> Vec<DesignLabel> {
    (0..n)
        .flat_map(|j| {
            ["A".to_string(), "B".to_string()]
                .into_iter()
                .chain((1..=d).map(|i| format!("AB{i}")))
                .map(move |block| DesignLabel::new(block, j, 0))
        })
        .collect()
}

/// Morris jump in unit coordinates for `levels` (even) grid levels: p / (2 (p − 1)).
pub fn morris_delta(levels: usize) -> f64 {
    levels as f64 / (2.0 * (levels as f64 - 1.0))
}

/// `r` Morris trajectories in `d` dimensions on a grid of `levels` (even, ≥ 2) levels
/// `0, 1/(p−1), …, 1`. Each trajectory starts at a random grid point and moves every
/// parameter once, in random order, by Δ = p/(2(p−1)) — up if that stays inside [0, 1], else
/// down — so each parameter's levels are equally likely.
pub fn morris(r: usize, d: usize, levels: usize, seed: u64) -> Sample {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let half = levels / 2;
    let top = (levels - 1) as f64;
    let mut unit = Vec::with_capacity(r * (d + 1));
    let mut labels = Vec::with_capacity(r * (d + 1));
    for t in 0..r {
        let mut level: Vec<usize> = (0..d).map(|_| below(&mut rng, levels)).collect();
        let order = permutation(&mut rng, d);
        unit.push(level.iter().map(|&l| l as f64 / top).collect());
        labels.push(DesignLabel::new("X0", t, 0));
        for (k, &i) in order.iter().enumerate() {
            let sign = if level[i] < half {
                level[i] += half;
                '+'
            } else {
                level[i] -= half;
                '-'
            };
            unit.push(level.iter().map(|&l| l as f64 / top).collect());
            labels.push(DesignLabel::new(format!("X{}{sign}", i + 1), t, k + 1));
        }
    }
    Sample { unit, labels }
}
