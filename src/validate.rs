//! The paper's comparisons (docs/validation.md §2–3): improved vs traditional model (Table 3) and the
//! effect of a 1.95 m mortar defect, with its dependence on slab flexibility, defect position
//! and irregularity band. The cases are the bundled `studies/paper-*.json` run files.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::Result;
use crate::params::{Auto, RunParams};
use crate::solve::metrics::{std_of_difference, Stats};
use crate::solve::{prepare, RunOutput};

/// Bundled run file of the improved (three-layer, discrete mortar) baseline.
pub const PAPER_IMPROVED: &str = include_str!("../studies/paper-improved.json");
/// Bundled run file of the traditional (Zhai–Sun) baseline.
pub const PAPER_TRADITIONAL: &str = include_str!("../studies/paper-traditional.json");
/// Bundled run file of the 1.95 m defect centred at mid-track.
pub const PAPER_DEFECT: &str = include_str!("../studies/paper-defect.json");

/// One row of the Table 3 comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Table3Row {
    /// Response, as the paper names it.
    pub response: &'static str,
    /// Engine channel.
    pub channel: String,
    /// The paper's "normalised standard deviation".
    pub paper: f64,
    /// `|σ_improved/σ_traditional − 1|`.
    pub sigma_ratio_dev: f64,
    /// `std(improved − traditional)/std(traditional)`.
    pub std_diff: f64,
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

/// Table 3 for one variant of the improved model (always against the same traditional run).
#[derive(Debug, Clone, Serialize)]
pub struct Table3Set {
    /// What differs from the paper's improved model.
    pub variant: String,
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
    cases.push(("discrete mortar on a rigid base".to_string(), p));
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
        pair("NMS = 20 (dt auto)", &|p| {
            p.run.modes.slab = Auto::Value(20);
            p.run.dt_s = Auto::Auto;
        }),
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
/// whose gap closes. Connected slabs and the Timoshenko rail raise ω_max, so they run at
/// `dt_s = "auto"`; the Timoshenko rail needs the dense operator.
fn as_built_cases(pair: Pair) -> Vec<Case> {
    use crate::params::{GapVoid, JointDefect, JointModel, RailBeam, TrackOperator};
    let connected = |p: &mut RunParams| {
        p.track.slab.joints.model = JointModel::Connected;
        p.run.dt_s = Auto::Auto;
    };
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
        pair("connected slabs (dt auto)", &connected),
        pair("connected, joint 8 cracked (x 0.1)", &joint(0.1)),
        pair("connected, joint 8 opened", &joint(0.0)),
        pair("Timoshenko rail (dense, dt auto)", &|p| {
            p.track.rail.beam = RailBeam::Timoshenko;
            p.run.track_operator = TrackOperator::Dense;
            p.run.dt_s = Auto::Auto;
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

/// Table 3 from two runs over the same irregularity.
pub fn table3(improved: &RunOutput, traditional: &RunOutput) -> Vec<Table3Row> {
    TABLE3
        .iter()
        .filter_map(|&(response, channel, paper)| {
            let (a, b) = (
                improved.histories.channel(channel)?,
                traditional.histories.channel(channel)?,
            );
            let (wa, wb) = (
                improved.histories.window(a),
                traditional.histories.window(b),
            );
            let n = wa.len().min(wb.len());
            let (sa, sb) = (Stats::of(&wa[..n]).std, Stats::of(&wb[..n]).std);
            Some(Table3Row {
                response,
                channel: channel.to_string(),
                paper,
                sigma_ratio_dev: (sa / sb - 1.0).abs(),
                std_diff: std_of_difference(&wa[..n], &wb[..n]) / sb,
            })
        })
        .collect()
}

/// Runs every case (in parallel) and builds the report.
pub fn run() -> Result<Report> {
    let traditional = bundled(PAPER_TRADITIONAL, "studies/paper-traditional.json")?;
    let t3 = table3_cases()?;
    let cases = deterioration_cases()?;
    let mut jobs: Vec<(String, RunParams)> = vec![("traditional".into(), traditional)];
    for (label, p) in &t3 {
        jobs.push((format!("improved, {label}"), p.clone()));
    }
    for (label, a, b) in &cases {
        jobs.push((format!("{label} / intact"), a.clone()));
        jobs.push((format!("{label} / defect"), b.clone()));
    }
    let outputs: Vec<RunOutput> = jobs
        .par_iter()
        .map(|(_, p)| prepare(p)?.run())
        .collect::<Result<_>>()?;
    let table3 = t3
        .iter()
        .enumerate()
        .map(|(i, (label, _))| Table3Set {
            variant: label.clone(),
            rows: table3(&outputs[1 + i], &outputs[0]),
        })
        .collect();
    let base = 1 + t3.len();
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
    let run_times_s = jobs
        .iter()
        .zip(&outputs)
        .map(|((l, _), o)| (l.clone(), RunTimes::of(&o.info)))
        .collect();
    Ok(Report {
        table3,
        ratios,
        run_times_s,
    })
}

/// One setting of the mode-convergence study.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergenceRow {
    /// What was changed from the paper baseline.
    pub setting: String,
    /// Resolved modes (NM, NMS, NMSS).
    pub modes: (usize, usize, usize),
    /// Time step used (s).
    pub dt_s: f64,
    /// Largest stable time step of that model (s).
    pub dt_limit_s: f64,
    /// Peak |x| of the main channels, by metric name.
    pub peaks: Vec<(String, f64)>,
    /// Wall times of the run (s).
    pub times_s: RunTimes,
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

/// Channels reported by the convergence study.
pub const CONVERGENCE_METRICS: [&str; 7] = [
    "wheelset_acc_peak",
    "contact_force_std",
    "rail_disp_at_mid_peak",
    "rail_acc_at_mid_peak",
    "slab_disp_at_mid_peak",
    "slab_acc_at_mid_peak",
    "support_disp_at_mid_peak",
];

/// Mode-convergence study on the improved paper baseline: each of NM, NMS, NMSS doubled (and
/// NM quadrupled) with the time step each model needs (`dt = "auto"` below the limit), and the
/// split integrator at NM 400 (Δt 1e-4) and NM 800 (Δt auto).
pub fn convergence() -> Result<Vec<ConvergenceRow>> {
    let base = bundled(PAPER_IMPROVED, "studies/paper-improved.json")?;
    let set = |nm: usize, nms: usize, nmss: usize, auto: bool| {
        let mut p = base.clone();
        p.run.modes.rail = Auto::Value(nm);
        p.run.modes.slab = Auto::Value(nms);
        p.run.modes.support = Auto::Value(nmss);
        if auto {
            p.run.dt_s = Auto::Auto;
        }
        p
    };
    // The split integrator (closed-form diagonal, explicit couplings, implicit contacts).
    let split = |mut p: RunParams| {
        p.run.integrator = crate::params::Integrator::Split;
        p
    };
    let cases = vec![
        (
            "paper: NM 200, NMS 10, NMSS 200, dt 1e-4".to_string(),
            set(200, 10, 200, false),
        ),
        ("same, dt auto".to_string(), set(200, 10, 200, true)),
        ("NM x 2".to_string(), set(400, 10, 200, true)),
        ("NM x 4".to_string(), set(800, 10, 200, true)),
        ("NMS x 2".to_string(), set(200, 20, 200, true)),
        ("NMSS x 2".to_string(), set(200, 10, 400, true)),
        ("all x 2".to_string(), set(400, 20, 400, true)),
        (
            "split: NM 400, dt 1e-4".to_string(),
            split(set(400, 10, 200, false)),
        ),
        (
            "split: NM 800, dt auto".to_string(),
            split(set(800, 10, 200, true)),
        ),
    ];
    cases
        .par_iter()
        .map(|(label, p)| {
            let prep = prepare(p)?;
            let out = prep.run()?;
            Ok(ConvergenceRow {
                setting: label.clone(),
                modes: (prep.modes.rail, prep.modes.slab, prep.modes.support),
                dt_s: prep.dt_s,
                dt_limit_s: prep.stability.dt_max_s,
                peaks: CONVERGENCE_METRICS
                    .iter()
                    .map(|m| {
                        (
                            m.to_string(),
                            out.metrics.get(*m).copied().unwrap_or(f64::NAN),
                        )
                    })
                    .collect(),
                times_s: RunTimes::of(&out.info),
            })
        })
        .collect()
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
        .map(|p| prepare(p)?.run())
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
