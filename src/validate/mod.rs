//! The paper's comparisons (docs/validation.md §2–3): improved vs traditional model (Table 3,
//! as median and range over the irregularity seeds [`TABLE3_SEEDS`]) and the effect of a 1.95 m
//! mortar defect, with its dependence on slab flexibility, defect position and irregularity
//! band; and the convergence study against a reference the engine refines until it converges
//! ([`convergence`]). The cases are the bundled `studies/paper-*.json` run files. The report
//! types format themselves as `validate` prints them (`Display`).

use std::fmt;

use rayon::prelude::*;
use serde::Serialize;

use crate::budget::Budget;
use crate::error::Result;
use crate::params::{Auto, Modes, RunParams};
use crate::solve::metrics::{std_of_difference, Stats};
use crate::solve::{prepare, RunOutput};
use crate::study::execute::with_prepared;

pub mod convergence;
pub use convergence::{
    convergence, convergence_peaks, refine, CaseStudy, Convergence, ConvergenceRow, Reference,
    Refinement, CONVERGENCE_METRICS,
};

/// Bundled run file of the improved (three-layer) baseline: continuous (exactly integrated)
/// mortar; `RunParams::set_paper_numerics` turns it into the paper's discrete springs.
pub const PAPER_IMPROVED: &str = include_str!("../../studies/paper-improved.json");
/// Bundled run file of the traditional (Zhai–Sun) baseline.
pub const PAPER_TRADITIONAL: &str = include_str!("../../studies/paper-traditional.json");
/// Bundled run file of the 1.95 m defect centred at mid-track.
pub const PAPER_DEFECT: &str = include_str!("../../studies/paper-defect.json");

/// Irregularity seeds over which Table 3 is computed. One sample of the irregularity is noise
/// for differences of a few per cent (|σa/σb − 1| of the wheelset ranges 0.0003–0.04 over these
/// seeds), so the table gives the median and the range over 20 samples.
pub const TABLE3_SEEDS: std::ops::RangeInclusive<u64> = 1..=20;

/// Median and range of one quantity over a set of samples (NaN for none).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Median (the mean of the two middle values for an even count).
    pub median: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Spread {
    /// Median and range of `values` (NaN for an empty slice).
    pub fn of(values: &[f64]) -> Spread {
        if values.is_empty() {
            return Spread {
                median: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        Spread {
            median: 0.5 * (v[(n - 1) / 2] + v[n / 2]),
            min: v[0],
            max: v[n - 1],
        }
    }
}

/// One Table 3 response from one pair of runs over the same irregularity (channel units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table3Sample {
    /// σ of the improved model's history over its window.
    pub sigma_improved: f64,
    /// σ of the traditional model's history.
    pub sigma_traditional: f64,
    /// std(improved − traditional).
    pub std_of_difference: f64,
}

/// One row of the Table 3 comparison, over the seeds of its [`Table3Set`].
#[derive(Debug, Clone, Serialize)]
pub struct Table3Row {
    /// Response, as the paper names it.
    pub response: &'static str,
    /// Engine channel.
    pub channel: String,
    /// The paper's "normalised standard deviation".
    pub paper: f64,
    /// `|σ_improved/σ_traditional − 1|`, each seed's value aggregated.
    pub sigma_ratio_dev: Spread,
    /// `σ_improved/σ_traditional`.
    pub sigma_ratio: Spread,
    /// `std(improved − traditional)/std(traditional)`.
    pub std_diff: Spread,
}

impl Table3Row {
    /// The row of one response from its per-seed samples: each ratio is formed per seed, then
    /// aggregated (the median of |r − 1| is not |median r − 1|).
    pub fn from_samples(
        response: &'static str,
        channel: &str,
        paper: f64,
        samples: &[Table3Sample],
    ) -> Table3Row {
        let of =
            |f: fn(&Table3Sample) -> f64| Spread::of(&samples.iter().map(f).collect::<Vec<_>>());
        Table3Row {
            response,
            channel: channel.to_string(),
            paper,
            sigma_ratio_dev: of(|s| (s.sigma_improved / s.sigma_traditional - 1.0).abs()),
            sigma_ratio: of(|s| s.sigma_improved / s.sigma_traditional),
            std_diff: of(|s| s.std_of_difference / s.sigma_traditional),
        }
    }
}

/// Peak of a channel with and without the defect.
#[derive(Debug, Clone, Serialize)]
pub struct RatioRow {
    /// Variant of the model.
    pub variant: String,
    /// Channel (at the defect centre).
    pub channel: String,
    /// Peak |x| on the intact track.
    pub intact_peak: f64,
    /// Peak |x| with the defect.
    pub defect_peak: f64,
    /// defect / intact.
    pub ratio: f64,
    /// The paper's ratio, where it gives one.
    pub paper_ratio: Option<f64>,
}

/// Table 3 for one variant of the improved model (always against the traditional model over
/// the same irregularity samples).
#[derive(Debug, Clone, Serialize)]
pub struct Table3Set {
    /// What differs from the paper's improved model.
    pub variant: String,
    /// Irregularity seeds of the pairs of runs the rows aggregate.
    pub seeds: Vec<u64>,
    /// One row per response.
    pub rows: Vec<Table3Row>,
}

/// Everything `slabtrack validate` reports.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Table 3: the paper's improved model first, then the sensitivity variants.
    pub table3: Vec<Table3Set>,
    /// Deterioration ratios for every variant.
    pub ratios: Vec<RatioRow>,
    /// Wall times of each run (s), by case label: preparation and integration.
    pub run_times_s: Vec<(String, RunTimes)>,
}

/// Parses a bundled run file (they are part of the engine and always valid).
pub fn bundled(text: &str, name: &str) -> Result<RunParams> {
    RunParams::from_json_str(text, name)
}

fn with_defect_at(mut p: RunParams, centre: f64) -> RunParams {
    if let Some(d) = p.track.defects.first_mut() {
        d.start_m = centre - 0.5 * d.length_m;
    }
    p.run.observe_at_m = Some(vec![centre]);
    p
}

/// Variants of the improved model compared with the traditional one: the paper's, the subgrade
/// stiffness that drives the difference (×4, ×16), and the improved model on a rigid base (the
/// same physics as the traditional model, so a check of the two codes).
pub fn table3_cases() -> Result<Vec<(String, RunParams)>> {
    let improved = bundled(PAPER_IMPROVED, "studies/paper-improved.json")?;
    let mut cases = vec![("paper parameters".to_string(), improved.clone())];
    for f in [4.0, 16.0] {
        let mut p = improved.clone();
        p.track.support.subgrade_stiffness_n_per_m2 *= f;
        cases.push((format!("subgrade k_sg x {f}"), p));
    }
    let mut p = improved;
    p.track.support.base = crate::params::Base::Rigid;
    cases.push(("improved model on a rigid base".to_string(), p));
    Ok(cases)
}

/// The model variants of the deterioration study: (label, intact, defect).
pub fn deterioration_cases() -> Result<Vec<(String, RunParams, RunParams)>> {
    let intact = bundled(PAPER_IMPROVED, "studies/paper-improved.json")?;
    let defect = bundled(PAPER_DEFECT, "studies/paper-defect.json")?;
    let centre = defect.track.defects[0].centre_m();
    let pair = |label: &str, f: &dyn Fn(&mut RunParams)| {
        let (mut a, mut b) = (intact.clone(), defect.clone());
        a.run.observe_at_m = Some(vec![centre]);
        b.run.observe_at_m = Some(vec![centre]);
        f(&mut a);
        f(&mut b);
        (label.to_string(), a, b)
    };
    let ls = intact.track.slab.length_m;
    let joint = (centre / ls).round() * ls;
    let mid_slab = ((centre / ls).floor() + 0.5) * ls;
    let mut cases = vec![
        pair("paper baseline", &|_| {}),
        pair("slab E_s I_s x 0.25", &|p| {
            p.track.slab.flexural_rigidity_n_m2 *= 0.25
        }),
        pair("slab E_s I_s x 4", &|p| {
            p.track.slab.flexural_rigidity_n_m2 *= 4.0
        }),
        pair("rigid slab (NMS = 2)", &|p| {
            p.run.modes.slab = Auto::Value(2)
        }),
        pair("NMS = 4", &|p| p.run.modes.slab = Auto::Value(4)),
        pair("NMS = 6", &|p| p.run.modes.slab = Auto::Value(6)),
        pair("NMS = 20", &|p| p.run.modes.slab = Auto::Value(20)),
        pair("irregularity band 5-120 m", &|p| {
            p.irregularity.min_wavelength_m = 5.0
        }),
    ];
    cases.extend(as_built_cases(&pair));
    for (label, x) in [
        (
            format!("defect centred on the joint at {joint:.2} m"),
            joint,
        ),
        (
            format!("defect centred mid-slab at {mid_slab:.3} m"),
            mid_slab,
        ),
    ] {
        cases.push((
            label,
            with_defect_at(intact.clone(), x),
            with_defect_at(defect.clone(), x),
        ));
    }
    Ok(cases)
}

/// One deterioration case: label, intact run, run with the defect.
type Case = (String, RunParams, RunParams);

/// Builds a case from a label and a change applied to both runs.
type Pair<'a> = &'a dyn Fn(&str, &dyn Fn(&mut RunParams)) -> Case;

/// CRTS II as built, each beside the paper's model: slab damping, connected slabs (with the
/// joint next to the defect cracked or opened), the Timoshenko rail, and the defect as a void
/// whose gap closes. Every case runs at the default numerics (`dt_s = "auto"`; the split scheme
/// solves the joint springs implicitly, so connected slabs take the free slabs' step); the
/// Timoshenko rail gets that rail's default scheme and rail modes (Zhai's method at the
/// paper's NM, [`Modes::resolving`]) and needs the dense operator.
fn as_built_cases(pair: Pair) -> Vec<Case> {
    use crate::params::{GapVoid, Integrator, JointDefect, JointModel, RailBeam, TrackOperator};
    let connected = |p: &mut RunParams| p.track.slab.joints.model = JointModel::Connected;
    // The joint at the right end of the defect's slab (x = 8 L_s = 51.6 m).
    let joint = |factor: f64| {
        move |p: &mut RunParams| {
            connected(p);
            p.track.joint_defects = vec![JointDefect {
                joint: 8,
                bending_factor: factor,
                shear_factor: factor,
            }];
        }
    };
    let void = |gap_mm: f64| {
        move |p: &mut RunParams| {
            p.track.voids = p
                .track
                .defects
                .drain(..)
                .map(|d| GapVoid {
                    start_m: d.start_m,
                    length_m: d.length_m,
                    gap_mm,
                })
                .collect();
        }
    };
    vec![
        pair("slab damping ratio 0.02", &|p| {
            p.track.slab.damping_ratio = 0.02
        }),
        pair("connected slabs", &connected),
        pair("connected, joint 8 cracked (x 0.1)", &joint(0.1)),
        pair("connected, joint 8 opened", &joint(0.0)),
        pair("Timoshenko rail (zhai, NM 200, dense)", &|p| {
            p.track.rail.beam = RailBeam::Timoshenko;
            p.run.integrator = Integrator::for_rail(RailBeam::Timoshenko);
            p.run.modes.rail = Modes::resolving(&p.track).rail;
            p.run.track_operator = TrackOperator::Dense;
        }),
        pair("void with a 0.5 mm gap", &void(0.5)),
        pair("void with a 1.5 mm gap", &void(1.5)),
        pair("void with a 0.002 mm gap", &void(0.002)),
    ]
}

const TABLE3: [(&str, &str, f64); 8] = [
    ("Acceleration of car body", "car_body_acc", 0.0066),
    ("Acceleration of bogie", "bogie_acc", 0.0034),
    ("Acceleration of wheelset", "wheelset_acc", 0.0024),
    ("Wheel-rail force", "contact_force", 0.0024),
    ("Displacement of rail", "rail_disp_at_mid", 0.0064),
    ("Acceleration of rail", "rail_acc_at_mid", 0.0017),
    ("Displacement of track plate", "slab_disp_at_mid", 0.0436),
    ("Acceleration of track plate", "slab_acc_at_mid", 0.0255),
];

/// The histories of the [`TABLE3`] responses over their windows, one per response (`None`
/// where the run lacks the channel).
type Table3Windows = Vec<Option<Vec<f64>>>;

fn table3_windows(out: &RunOutput) -> Table3Windows {
    TABLE3
        .iter()
        .map(|&(_, channel, _)| {
            let c = out.histories.channel(channel)?;
            Some(out.histories.window(c).to_vec())
        })
        .collect()
}

/// The Table 3 samples of two runs over the same irregularity, one per [`TABLE3`] response
/// (`None` where a run lacks the channel); both windows are cut to the shorter.
fn table3_samples(
    improved: &Table3Windows,
    traditional: &Table3Windows,
) -> Vec<Option<Table3Sample>> {
    improved
        .iter()
        .zip(traditional)
        .map(|(a, b)| {
            let (a, b) = (a.as_deref()?, b.as_deref()?);
            let n = a.len().min(b.len());
            Some(Table3Sample {
                sigma_improved: Stats::of(&a[..n]).std,
                sigma_traditional: Stats::of(&b[..n]).std,
                std_of_difference: std_of_difference(&a[..n], &b[..n]),
            })
        })
        .collect()
}

/// Table 3 of one variant from its samples, one list (in [`TABLE3`] order) per seed; a response
/// missing from any seed's runs is left out.
pub fn table3_set(
    variant: &str,
    seeds: &[u64],
    samples: &[Vec<Option<Table3Sample>>],
) -> Table3Set {
    let rows = TABLE3
        .iter()
        .enumerate()
        .filter_map(|(i, &(response, channel, paper))| {
            let per_seed: Vec<Table3Sample> = samples
                .iter()
                .map(|s| s.get(i).copied().flatten())
                .collect::<Option<_>>()?;
            Some(Table3Row::from_samples(response, channel, paper, &per_seed))
        })
        .collect();
    Table3Set {
        variant: variant.to_string(),
        seeds: seeds.to_vec(),
        rows,
    }
}

/// `p` with its irregularity drawn from `seed`.
fn with_seed(p: &RunParams, seed: u64) -> RunParams {
    let mut p = p.clone();
    p.irregularity.seed = seed;
    p
}

/// What is kept of one run of the report: its Table 3 samples (improved-model runs of Table 3)
/// or its metrics (deterioration runs), and its wall times. The histories are dropped as soon
/// as they are reduced, so that a hundred runs do not sit in memory at once.
struct Kept {
    samples: Vec<Option<Table3Sample>>,
    metrics: std::collections::BTreeMap<String, f64>,
    times: RunTimes,
}

/// Runs every case (in parallel; a worker reuses its preparation across a model's seeds) and
/// builds the report: first the traditional model over [`TABLE3_SEEDS`], then the improved
/// variants over the same seeds and the deterioration cases.
pub fn run() -> Result<Report> {
    let traditional = bundled(PAPER_TRADITIONAL, "studies/paper-traditional.json")?;
    let t3 = table3_cases()?;
    let cases = deterioration_cases()?;
    let seeds: Vec<u64> = TABLE3_SEEDS.collect();
    let run =
        |p: &RunParams| with_prepared(&p.resolve()?, &Budget::HARD, |prepared| prepared.run());
    let reference: Vec<(Table3Windows, RunTimes)> = seeds
        .par_iter()
        .map(|&seed| {
            let out = run(&with_seed(&traditional, seed))?;
            Ok((table3_windows(&out), RunTimes::of(&out.info)))
        })
        .collect::<Result<_>>()?;
    // Each variant's seeds one after another, so that a worker prepares each model once;
    // the job's seed index says which traditional run it is compared with.
    let mut jobs: Vec<(String, RunParams, Option<usize>)> = Vec::new();
    for (label, p) in &t3 {
        for (k, &seed) in seeds.iter().enumerate() {
            jobs.push((
                format!("improved, {label}, seed {seed}"),
                with_seed(p, seed),
                Some(k),
            ));
        }
    }
    for (label, a, b) in &cases {
        jobs.push((format!("{label} / intact"), a.clone(), None));
        jobs.push((format!("{label} / defect"), b.clone(), None));
    }
    let outputs: Vec<Kept> = jobs
        .par_iter()
        .map(|(_, p, seed_index)| {
            let out = run(p)?;
            let samples = seed_index.map_or_else(Vec::new, |k| {
                table3_samples(&table3_windows(&out), &reference[k].0)
            });
            Ok(Kept {
                samples,
                metrics: out.metrics,
                times: RunTimes::of(&out.info),
            })
        })
        .collect::<Result<_>>()?;
    let n = seeds.len();
    let table3 = t3
        .iter()
        .enumerate()
        .map(|(i, (label, _))| {
            let samples: Vec<_> = outputs[n * i..n * (i + 1)]
                .iter()
                .map(|k| k.samples.clone())
                .collect();
            table3_set(label, &seeds, &samples)
        })
        .collect();
    let base = n * t3.len();
    let mut ratios = Vec::new();
    for (i, (label, _, b)) in cases.iter().enumerate() {
        let (oi, od) = (&outputs[base + 2 * i], &outputs[base + 1 + 2 * i]);
        let observed = b.run.observe_at_m.as_ref().and_then(|x| x.first().copied());
        let lab = crate::params::position_label(observed.unwrap_or(f64::NAN));
        for (layer, paper) in [
            ("slab_acc", Some(2.0)),
            ("slab_disp", Some(1.6)),
            ("rail_acc", None),
            ("rail_disp", None),
        ] {
            let key = format!("{layer}_at_{lab}_peak");
            let (ip, dp) = (oi.metrics[&key], od.metrics[&key]);
            ratios.push(RatioRow {
                variant: label.clone(),
                channel: format!("{layer}_at_{lab}"),
                intact_peak: ip,
                defect_peak: dp,
                ratio: dp / ip,
                paper_ratio: paper,
            });
        }
    }
    let run_times_s = seeds
        .iter()
        .zip(&reference)
        .map(|(seed, (_, t))| (format!("traditional, seed {seed}"), *t))
        .chain(
            jobs.iter()
                .zip(&outputs)
                .map(|((l, _, _), k)| (l.clone(), k.times)),
        )
        .collect();
    Ok(Report {
        table3,
        ratios,
        run_times_s,
    })
}

/// Wall times of one run (s).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RunTimes {
    /// Assembly, track operator, static state and stability limit.
    pub preparation: f64,
    /// Time steps, recording and metrics.
    pub integration: f64,
}

impl RunTimes {
    fn of(info: &crate::solve::RunInfo) -> Self {
        RunTimes {
            preparation: info.preparation_time_s,
            integration: info.integration_time_s,
        }
    }
}

/// The runs behind the paper's Figures 4 and 5, each with its parameters. The improved run is
/// also the intact track of Figure 5 (the same run file, observed at mid-track, which is the
/// defect centre of `studies/paper-defect.json`).
#[derive(Debug, Clone)]
pub struct FigureRuns {
    /// `studies/paper-improved.json`.
    pub improved: (RunParams, RunOutput),
    /// `studies/paper-traditional.json`.
    pub traditional: (RunParams, RunOutput),
    /// `studies/paper-defect.json` (1.95 m defect, factor 0, centred at mid-track).
    pub defect: (RunParams, RunOutput),
}

/// Runs the three bundled paper cases of the figures (in parallel, about 1.5 s each).
pub fn paper_figure_runs() -> Result<FigureRuns> {
    let params = [
        bundled(PAPER_IMPROVED, "studies/paper-improved.json")?,
        bundled(PAPER_TRADITIONAL, "studies/paper-traditional.json")?,
        bundled(PAPER_DEFECT, "studies/paper-defect.json")?,
    ];
    let mut outputs: Vec<RunOutput> = params
        .par_iter()
        .map(|p| prepare(&p.resolve()?)?.run())
        .collect::<Result<_>>()?;
    let [improved, traditional, defect] = params;
    let d = outputs.pop().expect("three runs");
    let t = outputs.pop().expect("three runs");
    let i = outputs.pop().expect("three runs");
    Ok(FigureRuns {
        improved: (improved, i),
        traditional: (traditional, t),
        defect: (defect, d),
    })
}

/// `1–20` for a run of consecutive seeds, else the list.
fn seed_list(seeds: &[u64]) -> String {
    match (seeds.first(), seeds.last()) {
        (Some(a), Some(b)) if seeds.windows(2).all(|w| w[1] == w[0] + 1) && a != b => {
            format!("{a}–{b}")
        }
        _ => seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
    }
}

/// `min–max` with four decimals.
fn range(s: &Spread) -> String {
    format!("{:.4}–{:.4}", s.min, s.max)
}

impl fmt::Display for Table3Set {
    /// The table as `validate` prints it: per response the paper's value, then the median and
    /// range over the seeds of |σa/σb − 1| and σa/σb, and the median of std(a−b)/std(b).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.seeds.len();
        writeln!(
            f,
            "Table 3 — improved ({}) vs traditional (Zhai–Sun): median and range over {n} \
             irregularity seed{} ({})",
            self.variant,
            if n == 1 { "" } else { "s" },
            seed_list(&self.seeds)
        )?;
        writeln!(
            f,
            "{:<30} {:>7} {:>12} {:>14} {:>8} {:>14} {:>16}",
            "response", "paper", "|σa/σb − 1|", "range", "σa/σb", "range", "std(a−b)/std(b)"
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "{:<30} {:>7.4} {:>12.4} {:>14} {:>8.4} {:>14} {:>16.4}",
                r.response,
                r.paper,
                r.sigma_ratio_dev.median,
                range(&r.sigma_ratio_dev),
                r.sigma_ratio.median,
                range(&r.sigma_ratio),
                r.std_diff.median
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for Report {
    /// What `slabtrack validate` prints: every Table 3 set, the deterioration ratios and the
    /// total run time.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for set in &self.table3 {
            writeln!(f, "{set}")?;
        }
        writeln!(
            f,
            "Deterioration: 1.95 m defect (factor 0) vs intact, peak |x| at the defect centre"
        )?;
        writeln!(
            f,
            "{:<40} {:<22} {:>12} {:>12} {:>8} {:>7}",
            "variant", "channel", "intact", "defect", "ratio", "paper"
        )?;
        for r in &self.ratios {
            let paper = r.paper_ratio.map_or("-".to_string(), |p| format!("{p:.1}"));
            writeln!(
                f,
                "{:<40} {:<22} {:>12.4e} {:>12.4e} {:>8.3} {:>7}",
                r.variant, r.channel, r.intact_peak, r.defect_peak, r.ratio, paper
            )?;
        }
        let total =
            |t: fn(&RunTimes) -> f64| self.run_times_s.iter().map(|(_, r)| t(r)).sum::<f64>();
        writeln!(
            f,
            "\n{} runs: {:.1} s of preparation and {:.1} s of integration in total",
            self.run_times_s.len(),
            total(|t| t.preparation),
            total(|t| t.integration)
        )
    }
}
