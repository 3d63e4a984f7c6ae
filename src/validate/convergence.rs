//! The convergence study of `validate --convergence` (docs/validation.md §5): per channel, the
//! error of each scheme and resolution against a converged reference that the engine computes
//! itself, and what each of those runs costs.
//!
//! The reference is refined, not chosen: from a coarsest level, each level doubles the rail,
//! slab and support modes (NM, NMS, NMSS; the last two up to a ceiling) and halves Δt, until
//! every peak moves by less than a tolerance between the last two levels ([`refine`]). The study refines the split integrator,
//! whose step is capped by the couplings alone (the modal stiffness of rail, slabs and support
//! is propagated in closed form), so that resolving the rail far beyond the fastener spacing
//! stays affordable where Zhai's step falls as 1/NM². The refinement is capped in NM; a
//! reference stopped by the cap is reported as not converged, with its last change.

use std::fmt;

use serde::Serialize;

use super::{bundled, RunTimes, PAPER_DEFECT, PAPER_IMPROVED};
use crate::error::Result;
use crate::params::{Auto, Integrator, RunParams};
use crate::solve::prepare;

/// Channels of the study: the vehicle's peaks, the contact force's peak and std, and the
/// track's peaks at mid-track (the defect centre in the defect case).
pub const CONVERGENCE_METRICS: [&str; 10] = [
    "car_body_acc_peak",
    "bogie_acc_peak",
    "wheelset_acc_peak",
    "contact_force_peak",
    "contact_force_std",
    "rail_disp_at_mid_peak",
    "slab_disp_at_mid_peak",
    "support_disp_at_mid_peak",
    "rail_acc_at_mid_peak",
    "slab_acc_at_mid_peak",
];

/// The peaks (or std) of [`CONVERGENCE_METRICS`] in a run's metrics, by name (NaN where
/// missing).
pub fn convergence_peaks(metrics: &std::collections::BTreeMap<String, f64>) -> Vec<(String, f64)> {
    CONVERGENCE_METRICS
        .iter()
        .map(|m| (m.to_string(), metrics.get(*m).copied().unwrap_or(f64::NAN)))
        .collect()
}

/// One run of the study: its numerics, peaks and cost.
#[derive(Debug, Clone, Serialize)]
pub struct ConvergenceRow {
    /// What the run is (its scheme and resolution, or its refinement level).
    pub setting: String,
    /// Time integration scheme.
    pub integrator: Integrator,
    /// Resolved modes (NM, NMS, NMSS).
    pub modes: (usize, usize, usize),
    /// Time step used (s).
    pub dt_s: f64,
    /// Largest stable time step of that model and scheme (s).
    pub dt_limit_s: f64,
    /// Peak |x| (std for `contact_force_std`) of [`CONVERGENCE_METRICS`], by metric name.
    pub peaks: Vec<(String, f64)>,
    /// Wall times of the whole fresh run (s), one core.
    pub times_s: RunTimes,
}

impl ConvergenceRow {
    /// Prepares and runs `p` afresh and keeps its peaks and wall times.
    pub fn run(setting: &str, p: &RunParams) -> Result<ConvergenceRow> {
        let out = prepare(&p.resolve()?)?.run()?;
        let m = &out.info.modes;
        Ok(ConvergenceRow {
            setting: setting.to_string(),
            integrator: p.run.integrator,
            modes: (m.rail, m.slab, m.support),
            dt_s: out.info.dt_s,
            dt_limit_s: out.info.dt_limit_s,
            peaks: convergence_peaks(&out.metrics),
            times_s: RunTimes::of(&out.info),
        })
    }

    /// Cost of the run: preparation + integration (s).
    pub fn cost_s(&self) -> f64 {
        self.times_s.preparation + self.times_s.integration
    }
}

/// `(v / r − 1)` of each of `row`'s peaks against the peak of the same name in `reference`
/// (NaN where `reference` lacks it).
fn relative(row: &[(String, f64)], reference: &[(String, f64)]) -> Vec<f64> {
    row.iter()
        .map(|(name, v)| {
            reference
                .iter()
                .find(|(n, _)| n == name)
                .map_or(f64::NAN, |(_, r)| v / r - 1.0)
        })
        .collect()
}

/// How a reference is refined.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Refinement {
    /// Modes (NM, NMS, NMSS) of the coarsest level; level k has 2^k times as many, the slab and
    /// support modes at most [`Refinement::max_slab_support_modes`].
    pub modes: (usize, usize, usize),
    /// Time step of the coarsest level (s); level k takes 2^−k of it.
    pub dt_s: f64,
    /// Most rail modes a level may have: when the next level would have more, the refinement
    /// stops unconverged.
    pub max_rail_modes: usize,
    /// Where the slab and support mode counts (NMS, NMSS) stop growing.
    pub max_slab_support_modes: (usize, usize),
    /// The refinement stops when every peak moves by less than this fraction between the last
    /// two levels.
    pub tolerance: f64,
}

impl Refinement {
    /// The study's: the split scheme from NM/NMS/NMSS = 400/10/200 at Δt = 1e-4 s (below its
    /// stable limit of 1.05e-4 s there; the limit falls more slowly than Δt halves), to at most
    /// NM = 3200, until the peaks move by less than 0.1 %. Slab modes are refined with the
    /// rail because they matter at that level (NMS 10 → 20 moves the slab acceleration by
    /// 0.2 %), support modes too (NMSS 200 → 400 moves the support displacement by 0.08 %),
    /// up to NMS 40 and NMSS 800: at NM 3200, 80/1600 instead of 40/800 moves no peak by more
    /// than 0.043 % and makes the run about 20 times as costly (400 s against 19 s).
    pub const STUDY: Refinement = Refinement {
        modes: (400, 10, 200),
        dt_s: 1e-4,
        max_rail_modes: 3200,
        max_slab_support_modes: (40, 800),
        tolerance: 1e-3,
    };

    /// Modes and time step of level `k`.
    fn level(&self, k: u32) -> ((usize, usize, usize), f64) {
        let f = 1usize << k;
        let (nm, nms, nmss) = self.modes;
        let (max_nms, max_nmss) = self.max_slab_support_modes;
        (
            (nm * f, (nms * f).min(max_nms), (nmss * f).min(max_nmss)),
            self.dt_s / f as f64,
        )
    }
}

/// A reference refined by [`refine`].
#[derive(Debug, Clone, Serialize)]
pub struct Reference {
    /// How it was refined.
    pub refinement: Refinement,
    /// The levels run, coarsest first; the last is the reference.
    pub levels: Vec<ConvergenceRow>,
    /// Whether the last refinement moved every peak by less than the tolerance; false when the
    /// cap on NM stopped it first.
    pub converged: bool,
}

impl Reference {
    /// The reference run: the finest level.
    pub fn row(&self) -> &ConvergenceRow {
        self.levels
            .last()
            .expect("a reference has at least one level")
    }

    /// How much each peak moved in the last refinement: `finest / next-finest − 1` (empty with
    /// one level).
    pub fn last_change(&self) -> Vec<f64> {
        match self.levels.as_slice() {
            [.., a, b] => relative(&b.peaks, &a.peaks),
            _ => Vec::new(),
        }
    }

    /// `(v / reference − 1)` of each of `row`'s peaks, channel by channel.
    pub fn errors(&self, row: &ConvergenceRow) -> Vec<f64> {
        relative(&row.peaks, &self.row().peaks)
    }
}

/// `base` with the given scheme, modes and time step.
fn with_numerics(
    base: &RunParams,
    integrator: Integrator,
    (nm, nms, nmss): (usize, usize, usize),
    dt_s: Auto<f64>,
) -> RunParams {
    let mut p = base.clone();
    p.run.integrator = integrator;
    p.run.modes.rail = Auto::Value(nm);
    p.run.modes.slab = Auto::Value(nms);
    p.run.modes.support = Auto::Value(nmss);
    p.run.dt_s = dt_s;
    p
}

/// Refines `base` (its scheme as given) level by level as `r` says, each level a fresh run, until
/// every peak moves by less than `r.tolerance` between the last two levels or the next level
/// would pass `r.max_rail_modes`.
pub fn refine(base: &RunParams, r: &Refinement) -> Result<Reference> {
    let level = |k: u32| {
        let (modes, dt_s) = r.level(k);
        let p = with_numerics(base, base.run.integrator, modes, Auto::Value(dt_s));
        ConvergenceRow::run(&format!("level {k}"), &p)
    };
    let mut levels = vec![level(0)?];
    let converged = loop {
        let k = levels.len() as u32;
        if r.level(k).0 .0 > r.max_rail_modes {
            break false;
        }
        levels.push(level(k)?);
        let [.., a, b] = levels.as_slice() else {
            unreachable!("two levels at least")
        };
        if relative(&b.peaks, &a.peaks)
            .iter()
            .all(|c| c.abs() < r.tolerance)
        {
            break true;
        }
    };
    Ok(Reference {
        refinement: *r,
        levels,
        converged,
    })
}

/// The study of one baseline: its reference and the rows compared with it.
#[derive(Debug, Clone, Serialize)]
pub struct CaseStudy {
    /// The baseline (`intact`, `1.95 m defect`).
    pub case: String,
    /// The refined reference.
    pub reference: Reference,
    /// The schemes and resolutions compared with it.
    pub rows: Vec<ConvergenceRow>,
}

/// The convergence study: the intact and the defect baseline.
#[derive(Debug, Clone, Serialize)]
pub struct Convergence {
    /// One study per baseline.
    pub cases: Vec<CaseStudy>,
}

/// The run file `text` with every numerical choice left out (scheme, time step and its safety
/// factor, modes, track operator): what a user gets who states only the physics.
fn with_default_numerics(text: &str, name: &str) -> Result<RunParams> {
    let mut v: serde_json::Value =
        serde_json::from_str(text).expect("the bundled run files are JSON");
    if let Some(run) = v.get_mut("run").and_then(|r| r.as_object_mut()) {
        for key in [
            "integrator",
            "dt_s",
            "dt",
            "dt_safety",
            "modes",
            "track_operator",
        ] {
            run.remove(key);
        }
    }
    RunParams::from_json_str(&v.to_string(), name)
}

/// The rows compared with each reference: the paper's numerics (Zhai, 200/10/200, 1e-4 s, the
/// discrete mortar at Δl = vΔt), Zhai's method and the split scheme at their first converged
/// resolutions, the split scheme with the paper's density of support modes (what the defect's
/// support displacement needs more of), and the default numerics (the run file with none
/// stated).
fn rows_of(base: &RunParams, default: RunParams) -> Vec<(String, RunParams)> {
    use Integrator::{Split, Zhai};
    let at = |integrator, modes, dt| with_numerics(base, integrator, modes, dt);
    vec![
        ("the paper's numerics".to_string(), {
            let mut p = base.clone();
            p.set_paper_numerics();
            p
        }),
        (
            "zhai, dt auto".to_string(),
            at(Zhai, (400, 10, 200), Auto::Auto),
        ),
        (
            "split, dt 1e-4".to_string(),
            at(Split, (400, 10, 200), Auto::Value(1e-4)),
        ),
        (
            "split, NMSS 2 per metre".to_string(),
            at(Split, (500, 10, 200), Auto::Auto),
        ),
        ("the default (none given)".to_string(), default),
    ]
}

/// The convergence study on the intact and the 1.95 m defect paper baselines (paper physics,
/// German low irregularity seed 1, 300 km/h): each baseline's reference refined from
/// [`Refinement::STUDY`], and the rows of [`rows_of`], every run fresh on one core. The two
/// references and the rows run in parallel; the results do not depend on the thread count.
pub fn convergence() -> Result<Convergence> {
    use rayon::prelude::*;
    let files = [
        ("intact", PAPER_IMPROVED, "studies/paper-improved.json"),
        ("1.95 m defect", PAPER_DEFECT, "studies/paper-defect.json"),
    ];
    let bases = files
        .iter()
        .map(|&(_, text, name)| {
            let p = bundled(text, name)?;
            Ok((p, with_default_numerics(text, name)?))
        })
        .collect::<Result<Vec<_>>>()?;
    let per_case: Vec<Vec<(String, RunParams)>> = bases
        .iter()
        .map(|(p, default)| rows_of(p, default.clone()))
        .collect();
    let jobs: Vec<&(String, RunParams)> = per_case.iter().flatten().collect();
    let (references, rows) = rayon::join(
        || {
            bases
                .par_iter()
                .map(|(p, _)| {
                    let mut split = p.clone();
                    split.run.integrator = Integrator::Split;
                    refine(&split, &Refinement::STUDY)
                })
                .collect::<Result<Vec<_>>>()
        },
        || {
            jobs.par_iter()
                .map(|(label, p)| ConvergenceRow::run(label, p))
                .collect::<Result<Vec<_>>>()
        },
    );
    let mut rows = rows?.into_iter();
    let cases = files
        .iter()
        .zip(references?)
        .zip(&per_case)
        .map(|((&(case, _, _), reference), jobs)| CaseStudy {
            case: case.to_string(),
            reference,
            rows: rows.by_ref().take(jobs.len()).collect(),
        })
        .collect();
    Ok(Convergence { cases })
}

/// A convergence channel's short name (`slab_acc` for `slab_acc_at_mid_peak`).
fn short_name(metric: &str) -> &str {
    metric.trim_end_matches("_peak").trim_end_matches("_at_mid")
}

/// Writes the leading columns of a row: setting, scheme, modes, step and its limit.
fn numerics(f: &mut fmt::Formatter<'_>, r: &ConvergenceRow) -> fmt::Result {
    let (nm, nms, nmss) = r.modes;
    let scheme = match r.integrator {
        Integrator::Zhai => "zhai",
        Integrator::Split => "split",
    };
    write!(
        f,
        "{:<32} {:<6} {:>14} {:>9.2e} {:>9.2e}",
        r.setting,
        scheme,
        format!("{nm}/{nms}/{nmss}"),
        r.dt_s,
        r.dt_limit_s
    )
}

/// Writes `values` in the columns of `names` (each as wide as its name, 11 at least), then
/// `tail`.
fn columns(
    f: &mut fmt::Formatter<'_>,
    names: &[&str],
    values: impl Iterator<Item = String>,
    tail: &str,
) -> fmt::Result {
    for (name, v) in names.iter().zip(values) {
        write!(f, " {:>w$}", v, w = name.len().max(11))?;
    }
    writeln!(f, " {tail}")
}

/// Writes one run's line: its numerics, `values` in the channel columns, then its cost (s).
fn run_line(
    f: &mut fmt::Formatter<'_>,
    names: &[&str],
    r: &ConvergenceRow,
    values: impl Iterator<Item = String>,
) -> fmt::Result {
    numerics(f, r)?;
    columns(f, names, values, &format!("{:.2}", r.cost_s()))
}

impl fmt::Display for CaseStudy {
    /// The reference's levels with their peaks, whether it converged and its last change per
    /// channel, then each row's error against it, in %, with the row's cost.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let reference = &self.reference;
        let r = &reference.refinement;
        let names: Vec<&str> = reference
            .row()
            .peaks
            .iter()
            .map(|(m, _)| short_name(m))
            .collect();
        let header = |f: &mut fmt::Formatter<'_>, what: &str| -> fmt::Result {
            write!(
                f,
                "{:<32} {:<6} {:>14} {:>9} {:>9}",
                what, "scheme", "NM/NMS/NMSS", "dt", "dt_max"
            )?;
            columns(f, &names, names.iter().map(|n| n.to_string()), "cost s")
        };
        let (nm, nms, nmss) = r.modes;
        writeln!(
            f,
            "\n{}: the reference, refined from NM/NMS/NMSS {nm}/{nms}/{nmss} at dt {:.2e} s, each \
             level doubling the modes (NMS up to {}, NMSS up to {}) and halving dt, until every \
             peak moves by less than {:.2} % (NM at most {}); peak |x| (std for \
             contact_force_std)",
            self.case,
            r.dt_s,
            r.max_slab_support_modes.0,
            r.max_slab_support_modes.1,
            100.0 * r.tolerance,
            r.max_rail_modes
        )?;
        header(f, "level")?;
        for l in &reference.levels {
            run_line(
                f,
                &names,
                l,
                l.peaks.iter().map(|(_, v)| format!("{v:.4e}")),
            )?;
        }
        let last = reference.row();
        let change = reference.last_change();
        let worst = change.iter().fold(0.0_f64, |w, c| w.max(c.abs()));
        if reference.converged {
            writeln!(
                f,
                "reference: {}: converged, every peak moved by less than {:.2} % in the last \
                 refinement (at most {:.3} %)",
                last.setting,
                100.0 * r.tolerance,
                100.0 * worst
            )?;
        } else if change.is_empty() {
            writeln!(
                f,
                "reference: {}: NOT CONVERGED: the cap of NM {} allows no refinement",
                last.setting, r.max_rail_modes
            )?;
        } else {
            writeln!(
                f,
                "reference: {}: NOT CONVERGED: the cap of NM {} stopped the refinement while its \
                 last one still moved a peak by {:.3} % (more than {:.2} %); the errors below are \
                 against an unconverged reference",
                last.setting,
                r.max_rail_modes,
                100.0 * worst,
                100.0 * r.tolerance
            )?;
        }
        write!(f, "{:<74}", "reference's last change, %")?;
        columns(
            f,
            &names,
            change.iter().map(|c| format!("{:+.3}", 100.0 * c)),
            "",
        )?;
        writeln!(f, "\n{}: error against the reference, %", self.case)?;
        header(f, "setting")?;
        for row in &self.rows {
            let errors = reference.errors(row);
            run_line(
                f,
                &names,
                row,
                errors.iter().map(|e| format!("{:+.2}", 100.0 * e)),
            )?;
        }
        Ok(())
    }
}

impl fmt::Display for Convergence {
    /// Every baseline's study.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "\nConvergence (paper physics, German low irregularity seed 1, 300 km/h): each \
             scheme and resolution against a reference refined until it converges; cost = \
             preparation + integration of a fresh run on one core"
        )?;
        for case in &self.cases {
            write!(f, "{case}")?;
        }
        Ok(())
    }
}
