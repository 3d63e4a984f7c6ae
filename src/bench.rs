//! `slabtrack bench`: the performance figures of the engine, each measured against a baseline
//! in the same process (never asserted in tests).
//!
//! 1. The paper baseline run (docs/validation.md §1) with the structured track operator, best of N, against
//!    the dense-matrix evaluation and the paper's per-spring evaluation (the reference), with
//!    the largest difference of any channel relative to its peak.
//! 2. Campaign throughput with 1 and 2 worker threads.
//! 3. Peak resident memory of one run without time histories written.
//! 4. Cost per step against track length (mode counts scaled with length) and mode counts.

use std::fmt;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::budget::Budget;
use crate::error::{Error, Result};
use crate::params::{Auto, Integrator, JointModel, Modes, RailBeam, RunParams, TrackOperator};
use crate::run_spec::RunSpec;
use crate::solve::track_operator::TrackForces;
use crate::solve::{prepare, RunOutput};
use crate::study::execute::{with_prepared, worker_pool};
use crate::validate::{bundled, convergence_peaks, PAPER_IMPROVED};

/// Options of the benchmark.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Repetitions of the timed structured run (best is reported).
    pub repeats: usize,
    /// Skip the slow references: the per-spring evaluation (minutes; the operators are then
    /// compared with the dense path only) and the converged run (about a minute).
    pub skip_direct: bool,
    /// Runs per thread count in the throughput test.
    pub campaign_runs: usize,
    /// Measure the baseline run and the track operator only (skip throughput, memory and
    /// scaling): the quick loop while optimising.
    pub baseline_only: bool,
}

/// One timed evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    /// What was timed.
    pub label: String,
    /// Integration wall time (s) of one run (best of the repetitions).
    pub seconds: f64,
    /// Microseconds per step.
    pub us_per_step: f64,
    /// Time relative to the structured path.
    pub ratio_to_structured: f64,
    /// Largest |difference| of any history from the structured path, relative to its peak.
    pub max_rel_diff: f64,
}

/// Cost of one model size.
#[derive(Debug, Clone, Serialize)]
pub struct Scaling {
    /// Track length (m).
    pub length_m: f64,
    /// NM, NMS, NMSS.
    pub modes: (usize, usize, usize),
    /// Degrees of freedom.
    pub dof: usize,
    /// Microseconds per step (best of 3).
    pub us_per_step: f64,
    /// Time of assembly, static solution and stability analysis (s).
    pub prepare_s: f64,
}

/// Preparation of one track above the dense size at the default numerics.
#[derive(Debug, Clone, Serialize)]
pub struct PreparationScaling {
    /// Track length (m).
    pub length_m: f64,
    /// Degrees of freedom (vehicle + track).
    pub dof: usize,
    /// Preparation wall time (s): assembly, track operator with its grid checks and low-rank
    /// support block, static start and stability limit; best of two.
    pub prepare_s: f64,
}

/// Track lengths (m) of [`BenchReport::preparation_scaling`]: every one above the dense size
/// at the default numerics (5 742 to 19 113 coordinates), prepared only.
pub const PREPARATION_LENGTHS_M: [f64; 3] = [600.0, 1000.0, 2000.0];

/// The run whose preparation [`BenchReport::preparation_scaling`] times at track length `l`:
/// the paper preset at the default numerics, German low irregularity, 300 km/h, the run ending
/// at 40 m (only the preparation is timed, which does not depend on the run's end).
fn preparation_run(l: f64) -> Result<RunParams> {
    RunParams::from_overrides(
        serde_json::json!({
            "track": { "length_m": l },
            "irregularity": { "source": "german_low", "seed": 1 },
            "run": { "speed_kmh": 300, "end_front_wheel_m": 40.0,
                     "window_front_wheel_m": [25.0, 40.0] }
        }),
        "bench",
    )
}

/// Cost of one evaluation of the track's internal forces `K u + C u̇` alone.
#[derive(Debug, Clone, Serialize)]
pub struct OperatorTiming {
    /// Which evaluation.
    pub label: String,
    /// Microseconds per evaluation (best of 5 batches).
    pub us_per_apply: f64,
    /// Time relative to the structured evaluation.
    pub ratio_to_structured: f64,
}

/// One scheme, resolution or track option on the paper baseline: its whole fresh run and its
/// peaks.
#[derive(Debug, Clone, Serialize)]
pub struct SchemeRun {
    /// Scheme, modes and Δt.
    pub label: String,
    /// Time step used (s).
    pub dt_s: f64,
    /// Preparation wall time (s).
    pub prepare_s: f64,
    /// Integration wall time (s).
    pub integrate_s: f64,
    /// Peak |x| (or std) of the convergence study's channels, by metric name.
    pub peaks: Vec<(String, f64)>,
}

/// The benchmark report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Steps of the paper baseline.
    pub steps: usize,
    /// Preparation time of the baseline (assembly, static start, stability), s: the first in
    /// the process (it also makes the FFT plans).
    pub prepare_s: f64,
    /// The same, best of the repeats after the first (what a campaign's later runs pay), s.
    pub prepare_repeat_s: f64,
    /// Paper baseline timings.
    pub timings: Vec<Timing>,
    /// The track operator alone, per evaluation, on the baseline track.
    pub operator: Vec<OperatorTiming>,
    /// Kept eigenpairs of the structured path's support-mortar correction, of NMSS.
    pub support_mortar_rank: (usize, usize),
    /// The structured path's sine grid on the baseline track.
    pub grid: GridReport,
    /// Runs per second with 1 and 2 threads, and their ratio: a seed sweep, every run
    /// prepared afresh.
    pub throughput: (f64, f64, f64),
    /// The same sweep as a campaign runs it, each worker thread reusing its preparation for
    /// the next seed ([`crate::solve::prepare_reusing`]).
    pub throughput_reused: (f64, f64, f64),
    /// Peak resident memory after one baseline run (MiB), if the OS reports it.
    pub peak_rss_mib: Option<f64>,
    /// Cost growth with track length.
    pub length_scaling: Vec<Scaling>,
    /// Cost growth with rail mode count (100 m).
    pub mode_scaling: Vec<Scaling>,
    /// Fitted exponent of cost per step against track length.
    pub length_exponent: f64,
    /// The preparation alone above the dense size ([`PREPARATION_LENGTHS_M`], default
    /// numerics).
    pub preparation_scaling: Vec<PreparationScaling>,
    /// Exponent of the preparation's time in track length from 1 km to 2 km.
    pub preparation_exponent: f64,
    /// The old default (the paper's numerics), the new default, the split scheme at other NM,
    /// the as-built options (connected slabs, Timoshenko rail) and a converged run, each a
    /// whole fresh run.
    pub schemes: Vec<SchemeRun>,
}

fn timed_run(p: &RunParams, repeats: usize) -> Result<(RunOutput, f64, f64, usize, usize)> {
    let t = Instant::now();
    let prep = prepare(&p.resolve()?)?;
    let prepare_s = t.elapsed().as_secs_f64();
    let (out, best, steps, dof) = time_prepared(&prep, repeats)?;
    Ok((out, best, prepare_s, steps, dof))
}

/// Best of `repeats` preparations after a first one: the FFT plans, made once per process,
/// then exist, as for every run of a campaign but its first.
fn repeated_prepare_s(p: &RunParams, repeats: usize) -> Result<f64> {
    let mut best = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let prep = prepare(&p.resolve()?)?;
        best = best.min(t.elapsed().as_secs_f64());
        drop(prep);
    }
    Ok(best)
}

fn time_prepared(
    prep: &crate::solve::Prepared,
    repeats: usize,
) -> Result<(RunOutput, f64, usize, usize)> {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..repeats.max(1) {
        let o = prep.run()?;
        best = best.min(o.info.integration_time_s);
        out = Some(o);
    }
    let dof = prep.track.dof() + prep.vehicle.as_ref().map_or(0, |v| v.dof());
    Ok((out.expect("at least one run"), best, prep.n_steps, dof))
}

/// Peak resident set size of this process (MiB), from /proc/self/status.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The structured path's sine grid (see `numerics::sine_grid`): its size and how closely its maps
/// reproduce the exact point sums, measured when it is built.
#[derive(Debug, Clone, Default, Serialize)]
pub struct GridReport {
    /// Grid intervals over the track (the length of its FFT).
    pub intervals: usize,
    /// Grid nodes each point reads.
    pub window_nodes: usize,
    /// Largest difference of the fastener map from `a sin(jπx/l)`, relative to a.
    pub fastener_error: f64,
    /// Largest difference of the slab–support block from the assembled one, relative to its
    /// largest entry.
    pub coupling_error: f64,
}

/// Best-of-5 time of `reps` evaluations of each track operator on the baseline track, at a
/// fixed non-trivial state.
fn operator_timings(
    p: &RunParams,
    skip_direct: bool,
) -> Result<(Vec<OperatorTiming>, (usize, usize), GridReport)> {
    let prep = prepare(&p.resolve()?)?;
    let t = &prep.track;
    let n = t.dof();
    let u: Vec<f64> = (0..n).map(|i| 1e-4 * ((i as f64) * 0.37).sin()).collect();
    let v: Vec<f64> = (0..n).map(|i| 1e-2 * ((i as f64) * 0.71).cos()).collect();
    let mut out = vec![0.0; n];
    let mut ops = vec![
        (TrackOperator::Structured, "structured (default)"),
        (TrackOperator::Dense, "dense assembled matrices"),
    ];
    if !skip_direct {
        ops.push((TrackOperator::Direct, "direct per-spring (reference)"));
    }
    let mut res: Vec<OperatorTiming> = Vec::new();
    let mut rank = (0, 0);
    let mut grid = GridReport::default();
    for (op, label) in ops {
        let f = TrackForces::new(op, t)?;
        let mut scratch = f.scratch();
        if let TrackForces::Structured(s) = &f {
            let (k, _, n) = s.support_mortar_rank();
            rank = (k, n);
            let ((intervals, window_nodes), (fastener_error, coupling_error)) =
                (s.grid_shape(), s.grid_error());
            grid = GridReport {
                intervals,
                window_nodes,
                fastener_error,
                coupling_error,
            };
        }
        let reps = if op == TrackOperator::Direct {
            20
        } else {
            2000
        };
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let clock = Instant::now();
            for _ in 0..reps {
                f.apply(&u, &v, &mut out, &mut scratch);
                std::hint::black_box(&mut out);
            }
            best = best.min(clock.elapsed().as_secs_f64() / reps as f64);
        }
        let base = res.first().map_or(best * 1e6, |r| r.us_per_apply);
        res.push(OperatorTiming {
            label: label.into(),
            us_per_apply: best * 1e6,
            ratio_to_structured: best * 1e6 / base,
        });
    }
    Ok((res, rank, grid))
}

fn with_operator(p: &RunParams, op: TrackOperator) -> RunParams {
    let mut q = p.clone();
    q.run.track_operator = op;
    q
}

fn scaled(base: &RunParams, length: f64, nm: usize, nmss: usize) -> RunParams {
    let mut p = base.clone();
    p.track.length_m = length;
    p.run.end_front_wheel_m = length - 20.0;
    p.run.window_front_wheel_m = [length - 60.0, length - 20.0];
    p.run.modes.rail = Auto::Value(nm);
    p.run.modes.support = Auto::Value(nmss);
    p
}

/// Label of the paper's numerics among the scheme rows (the defaults before converged ones).
const OLD_DEFAULT: &str = "old default: zhai, NM 200, dt 1e-4 (paper)";
/// Label of the default numerics among the scheme rows.
const NEW_DEFAULT: &str = "new default: split, NM 500, dt auto";
/// Label of the converged reference among the scheme rows: Zhai's method at NM 1600 and its
/// own stable step (docs/validation.md §5), about a minute; skipped with the slow references.
const CONVERGED: &str = "converged: zhai, NM 1600, dt auto";

/// Runs the benchmark; `progress` is told what is being measured.
pub fn run(opts: &BenchOptions, progress: &dyn Fn(&str)) -> Result<BenchReport> {
    // The run file as bundled takes the default numerics; sections 1–4 measure the paper's.
    let default = bundled(PAPER_IMPROVED, "studies/paper-improved.json")?;
    let mut base = default.clone();
    base.set_paper_numerics();
    progress("paper baseline, structured track operator");
    let (s_out, s_time, prepare_s, steps, _) = timed_run(&base, opts.repeats)?;
    let peak_rss_mib = peak_rss_mib();
    let prepare_repeat_s = repeated_prepare_s(&base, opts.repeats)?;
    let mut timings = vec![Timing {
        label: "structured (default)".into(),
        seconds: s_time,
        us_per_step: s_time / steps as f64 * 1e6,
        ratio_to_structured: 1.0,
        max_rel_diff: 0.0,
    }];
    let mut others = vec![(TrackOperator::Dense, "dense assembled matrices")];
    if !opts.skip_direct {
        others.push((
            TrackOperator::Direct,
            "direct per-spring (paper's equations, reference)",
        ));
    }
    for (op, label) in others {
        progress(label);
        let (o, t, _, _, _) = timed_run(&with_operator(&base, op), 1)?;
        timings.push(Timing {
            label: label.into(),
            seconds: t,
            us_per_step: t / steps as f64 * 1e6,
            ratio_to_structured: t / s_time,
            max_rel_diff: s_out.histories.max_relative_difference(&o.histories),
        });
    }

    progress("track operator alone");
    let (operator, support_mortar_rank, grid) = operator_timings(&base, opts.skip_direct)?;
    let mut report = BenchReport {
        steps,
        prepare_s,
        prepare_repeat_s,
        timings,
        operator,
        support_mortar_rank,
        grid,
        throughput: (f64::NAN, f64::NAN, f64::NAN),
        throughput_reused: (f64::NAN, f64::NAN, f64::NAN),
        peak_rss_mib,
        length_scaling: Vec::new(),
        mode_scaling: Vec::new(),
        length_exponent: f64::NAN,
        preparation_scaling: Vec::new(),
        preparation_exponent: f64::NAN,
        schemes: Vec::new(),
    };
    progress("old default (paper numerics), new default and a converged run; as-built options");
    type Variant = (&'static str, fn(&mut RunParams));
    let mut variants: Vec<Variant> = vec![
        (OLD_DEFAULT, RunParams::set_paper_numerics),
        (NEW_DEFAULT, |_| {}),
        ("split, NM 400, dt auto", |p| {
            p.run.modes.rail = Auto::Value(400)
        }),
        ("split, NM 800, dt auto", |p| {
            p.run.modes.rail = Auto::Value(800)
        }),
        // The as-built options' cost: connected slabs (the split scheme solves the joints
        // implicitly and keeps the free slabs' step; the joints' solve adds a little per
        // step); the Timoshenko rail runs with Zhai's method at its default NM 200, only on
        // the dense operator.
        ("connected slabs (default numerics)", |p| {
            p.track.slab.joints.model = JointModel::Connected;
        }),
        ("timoshenko rail, zhai, NM 200, dense, dt auto", |p| {
            p.track.rail.beam = RailBeam::Timoshenko;
            p.run.integrator = Integrator::for_rail(RailBeam::Timoshenko);
            p.run.modes.rail = Modes::resolving(&p.track).rail;
            p.run.track_operator = TrackOperator::Dense;
        }),
    ];
    if !opts.skip_direct {
        variants.push((CONVERGED, |p| {
            p.run.integrator = Integrator::Zhai;
            p.run.modes.rail = Auto::Value(1600);
        }));
    }
    for (label, vary) in variants {
        let mut p = default.clone();
        vary(&mut p);
        let (o, t, prep_s, _, _) = timed_run(&p, 1)?;
        report.schemes.push(SchemeRun {
            label: label.into(),
            dt_s: o.info.dt_s,
            prepare_s: prep_s,
            integrate_s: t,
            peaks: convergence_peaks(&o.metrics),
        });
    }
    if opts.baseline_only {
        return Ok(report);
    }

    progress("campaign throughput, 1 and 2 threads");
    // Resolved up front, as a campaign's points are at plan time.
    let campaign: Vec<RunSpec> = (0..opts.campaign_runs.max(2))
        .map(|i| {
            let mut p = base.clone();
            p.irregularity.seed = 100 + i as u64;
            p.resolve()
        })
        .collect::<Result<_>>()?;
    let mut rates = Vec::new();
    for reuse in [false, true] {
        for threads in [1usize, 2] {
            let pool = worker_pool(Some(threads))
                .map_err(|reason| Error::invalid("bench threads", threads, reason))?;
            let t = Instant::now();
            pool.install(|| {
                campaign
                    .par_iter()
                    .map(|p| {
                        if reuse {
                            with_prepared(p, &Budget::HARD, |prepared| prepared.run().map(|_| ()))
                        } else {
                            prepare(p)?.run().map(|_| ())
                        }
                    })
                    .collect::<Result<Vec<()>>>()
            })?;
            rates.push(campaign.len() as f64 / t.elapsed().as_secs_f64());
        }
    }

    progress("cost against track length");
    let mut length_scaling = Vec::new();
    for (l, nm, nmss) in [(100.0, 200, 200), (200.0, 400, 400), (400.0, 800, 800)] {
        let p = scaled(&base, l, nm, nmss);
        let (_, t, prep_s, n, dof) = timed_run(&p, 1)?;
        length_scaling.push(Scaling {
            length_m: l,
            modes: (nm, 10, nmss),
            dof,
            us_per_step: t / n as f64 * 1e6,
            prepare_s: prep_s,
        });
    }
    let (x0, x1) = (
        length_scaling[0].length_m.ln(),
        length_scaling[2].length_m.ln(),
    );
    let (y0, y1) = (
        length_scaling[0].us_per_step.ln(),
        length_scaling[2].us_per_step.ln(),
    );
    let length_exponent = (y1 - y0) / (x1 - x0);

    progress("preparation against track length (default numerics)");
    let mut preparation_scaling = Vec::new();
    for l in PREPARATION_LENGTHS_M {
        let spec = preparation_run(l)?.resolve()?;
        let mut best = f64::INFINITY;
        let mut dof = 0;
        for _ in 0..2 {
            let t = Instant::now();
            let prep = prepare(&spec)?;
            best = best.min(t.elapsed().as_secs_f64());
            dof = prep.track.dof() + prep.vehicle.as_ref().map_or(0, |v| v.dof());
        }
        preparation_scaling.push(PreparationScaling {
            length_m: l,
            dof,
            prepare_s: best,
        });
    }
    let preparation_exponent = match preparation_scaling.as_slice() {
        [_, a, b] => (b.prepare_s / a.prepare_s).ln() / (b.length_m / a.length_m).ln(),
        _ => f64::NAN,
    };

    progress("cost against rail mode count");
    let mut mode_scaling = Vec::new();
    for nm in [100usize, 200, 400] {
        let mut p = base.clone();
        p.run.modes.rail = Auto::Value(nm);
        p.run.dt_s = Auto::Auto;
        p.run.end_front_wheel_m = 40.0;
        p.run.window_front_wheel_m = [30.0, 40.0];
        let (_, t, prep_s, n, dof) = timed_run(&p, 1)?;
        mode_scaling.push(Scaling {
            length_m: 100.0,
            modes: (nm, 10, 200),
            dof,
            us_per_step: t / n as f64 * 1e6,
            prepare_s: prep_s,
        });
    }
    report.throughput = (rates[0], rates[1], rates[1] / rates[0]);
    report.throughput_reused = (rates[2], rates[3], rates[3] / rates[2]);
    report.length_scaling = length_scaling;
    report.mode_scaling = mode_scaling;
    report.length_exponent = length_exponent;
    report.preparation_scaling = preparation_scaling;
    report.preparation_exponent = preparation_exponent;
    Ok(report)
}

impl fmt::Display for BenchReport {
    /// What `slabtrack bench` prints (with `baseline_only`, the measurements up to the schemes).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = self;
        writeln!(
            f,
            "Paper baseline (docs/validation.md §1: 300 km/h, 100 m, dt 1e-4 s, NM 200, NMS 10, \
             NMSS 200, discrete mortar dl = v dt, German low): {} steps, one core",
            r.steps
        )?;
        writeln!(
            f,
            "preparation (assembly, static start, stability limit): {:.3} s first in the process, \
             {:.3} s repeated (a campaign's later runs, FFT plans made)",
            r.prepare_s, r.prepare_repeat_s
        )?;
        if let Some(t) = r.timings.first() {
            writeln!(
                f,
                "whole run, structured (preparation + integration): {:.3} s first, {:.3} s \
                 repeated",
                r.prepare_s + t.seconds,
                r.prepare_repeat_s + t.seconds
            )?;
        }
        writeln!(
            f,
            "{:<50} {:>10} {:>10} {:>12} {:>14}",
            "track operator", "run s", "us/step", "x structured", "max rel diff"
        )?;
        for t in &r.timings {
            writeln!(
                f,
                "{:<50} {:>10.3} {:>10.1} {:>12.1} {:>14.2e}",
                t.label, t.seconds, t.us_per_step, t.ratio_to_structured, t.max_rel_diff
            )?;
        }
        writeln!(
            f,
            "{:<50} {:>10} {:>12}",
            "one evaluation of K u + C v", "us", "x structured"
        )?;
        for o in &r.operator {
            writeln!(
                f,
                "{:<50} {:>10.2} {:>12.1}",
                o.label, o.us_per_apply, o.ratio_to_structured
            )?;
        }
        writeln!(
            f,
            "support-mortar block of the structured path: identity plus rank {} of {}",
            r.support_mortar_rank.0, r.support_mortar_rank.1
        )?;
        let g = &r.grid;
        writeln!(
            f,
            "sine grid of the structured path: {} intervals (FFT length), {} nodes per window; \
             largest error against the exact point sums: fasteners {:.1e}, slab-support {:.1e}",
            g.intervals, g.window_nodes, g.fastener_error, g.coupling_error
        )?;
        if !r.schemes.is_empty() {
            let find = |label: &str| r.schemes.iter().find(|row| row.label == label);
            let reference = find(CONVERGED);
            writeln!(
                f,
                "old default, new default and a converged run; as-built options (whole fresh run, \
                 one core; peaks against the converged run{}):",
                if reference.is_none() {
                    ": skipped with --skip-direct"
                } else {
                    ""
                }
            )?;
            for row in &r.schemes {
                let rel: Vec<String> = reference.map_or_else(Vec::new, |c| {
                    row.peaks
                        .iter()
                        .zip(&c.peaks)
                        .map(|((name, v), (_, p))| {
                            format!("{} {:+.1}%", name, (v / p - 1.0) * 100.0)
                        })
                        .collect()
                });
                writeln!(
                    f,
                    "  {:<46} dt {:.2e} s  prepare {:.3} s  integrate {:.3} s  {}",
                    row.label,
                    row.dt_s,
                    row.prepare_s,
                    row.integrate_s,
                    rel.join(", ")
                )?;
            }
            if let (Some(old), Some(new)) = (find(OLD_DEFAULT), find(NEW_DEFAULT)) {
                let whole = |row: &SchemeRun| row.prepare_s + row.integrate_s;
                writeln!(
                    f,
                    "new default / old default: whole run x{:.2} ({:.3} s / {:.3} s), steps x{:.2}",
                    whole(new) / whole(old),
                    whole(new),
                    whole(old),
                    old.dt_s / new.dt_s
                )?;
            }
        }
        let (r1, r2, ratio) = r.throughput;
        if r1.is_nan() {
            return Ok(());
        }
        writeln!(
            f,
            "campaign throughput, every run prepared: {r1:.3} runs/s with -j 1, {r2:.3} runs/s \
             with -j 2: x{ratio:.2}"
        )?;
        let (q1, q2, qratio) = r.throughput_reused;
        writeln!(
            f,
            "seed sweep as a campaign runs it (preparation reused): {q1:.3} runs/s with -j 1, \
             {q2:.3} runs/s with -j 2: x{qratio:.2}"
        )?;
        match r.peak_rss_mib {
            Some(m) => writeln!(f, "peak resident memory after one baseline run: {m:.1} MiB")?,
            None => writeln!(f, "peak resident memory: not reported by this OS")?,
        }
        writeln!(
            f,
            "cost per step against track length (modes scaled with length):"
        )?;
        for s in r.length_scaling.iter().chain(&r.mode_scaling) {
            writeln!(
                f,
                "  l = {:>5.0} m  NM/NMS/NMSS = {:>4}/{:>2}/{:>4}  DOF {:>5}  {:>9.1} us/step  \
                 prepare {:.3} s",
                s.length_m, s.modes.0, s.modes.1, s.modes.2, s.dof, s.us_per_step, s.prepare_s
            )?;
        }
        writeln!(
            f,
            "fitted exponent of cost per step in track length: {:.2}",
            r.length_exponent
        )?;
        writeln!(
            f,
            "preparation against track length (default numerics, German low, 300 km/h; \
             best of two):"
        )?;
        for s in &r.preparation_scaling {
            writeln!(
                f,
                "  l = {:>5.0} m  DOF {:>6}  prepare {:.3} s",
                s.length_m, s.dof, s.prepare_s
            )?;
        }
        writeln!(
            f,
            "exponent of the preparation in track length, 1 km to 2 km: {:.2}",
            r.preparation_exponent
        )
    }
}
