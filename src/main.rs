//! `slabtrack` command line: parse, call the library, print, set the exit code.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use slabtrack::{
    budget, dataset, plot, sensitivity, store, study, validate, RunParams, ENGINE_VERSION,
};

#[derive(Parser)]
#[command(
    name = "slabtrack",
    version,
    about = "Vehicle – CRTS II slab track – subgrade dynamics with CA-mortar deterioration"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Measure performance: the paper baseline (structured vs dense vs per-spring reference),
    /// campaign throughput with 1 and 2 threads, memory, and cost growth.
    Bench {
        /// Repetitions of the timed baseline run (best is reported).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Skip the slow reference runs: the per-spring track operator, and the converged run
        /// (Zhai, NM 1600) that the default numerics are compared with.
        #[arg(long)]
        skip_direct: bool,
        /// Runs per thread count in the throughput test.
        #[arg(long, default_value_t = 8)]
        campaign_runs: usize,
        /// Also write the report as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Only the baseline run and the track operator (skip throughput, memory, scaling).
        #[arg(long)]
        baseline_only: bool,
    },
    /// Run one simulation from a run file (JSON: optional "preset" plus overrides).
    Simulate {
        /// Run file.
        run: PathBuf,
        /// Output directory (created): histories.parquet and metrics.json.
        #[arg(long)]
        out: PathBuf,
        /// Accept a run above the default budget of 2 GiB of memory and 1e13 operations (up
        /// to 64 GiB and 1e14).
        #[arg(long)]
        allow_large: bool,
    },
    /// Reproduce the paper's comparisons (Table 3, deterioration ratios) and print them.
    Validate {
        /// Also write the report as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Also run the convergence study: the paper's and other numerics against a reference
        /// refined until its peaks move by less than 0.1 % (about a minute more on 2 cores).
        #[arg(long)]
        convergence: bool,
        /// Also write the paper's Figure 4 and 5 and the irregularity PSD as PNGs into DIR.
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
    },
    /// Plot time histories: one panel per channel, several runs overlaid with a legend.
    Plot {
        /// Histories Parquet files (`simulate`'s histories.parquet, `run --histories`'
        /// histories/run_id=<id>/data.parquet).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Output image: .png or .svg.
        #[arg(long)]
        out: PathBuf,
        /// Channels, comma-separated, one panel each (default: every channel).
        #[arg(long, value_delimiter = ',')]
        channels: Vec<String>,
        /// Legend labels, comma-separated, one per file (default: run id or directory name).
        #[arg(long, value_delimiter = ',')]
        labels: Vec<String>,
        /// X axis: `time` (s) or `position` of the leading wheel (m).
        #[arg(long, default_value = "time", value_parser = ["time", "position"])]
        x: String,
        /// Figure title.
        #[arg(long, default_value = "")]
        title: String,
        /// Image size in pixels, WIDTHxHEIGHT (default 900 wide, 220 per row of panels).
        #[arg(long)]
        size: Option<String>,
    },
    /// Summarise a finished study directory: metric-vs-parameter PNGs and summary.md, written
    /// next to its metrics.parquet.
    Report {
        /// Study output directory (of `slabtrack run`).
        dir: PathBuf,
        /// Axis on the x axis (default: the first numeric axis).
        #[arg(long)]
        x: Option<String>,
        /// Axis with one line per value (default: the next axis not zipped with x; "" for none).
        #[arg(long)]
        lines: Option<String>,
        /// Metrics to plot, comma-separated (default: the main metrics present).
        #[arg(long, value_delimiter = ',')]
        metrics: Vec<String>,
    },
    /// Expand a study file and print the number of runs and the first rows; runs nothing.
    Plan {
        /// Study file (JSON: name, base, axes, optional zip and max_runs; a "dataset" section
        /// is planned as `dataset` would).
        study: PathBuf,
        /// Rows of the expanded table to print.
        #[arg(long, default_value_t = 10)]
        rows: usize,
        /// Accept a study above its cap (`max_runs`, default 100 000 runs), runs above the
        /// default budget of 2 GiB and 1e13 operations each (up to 64 GiB and 1e14), and
        /// --histories output above 20 GiB.
        #[arg(long)]
        allow_large: bool,
    },
    /// Run every point of a study into DIR (resumable: finished runs are skipped).
    Run {
        /// Study file.
        study: PathBuf,
        /// Output directory: metrics.parquet, study.json, histories/ with --histories.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: every core).
        #[arg(short = 'j', long, value_parser = clap::value_parser!(u64).range(1..))]
        jobs: Option<u64>,
        /// Also write per-run time histories to DIR/histories/run_id=<id>/data.parquet.
        #[arg(long)]
        histories: bool,
        /// Run failed runs again instead of counting them as finished.
        #[arg(long)]
        retry_failed: bool,
        /// Accept a study above its cap (`max_runs`, default 100 000 runs), runs above the
        /// default budget of 2 GiB and 1e13 operations each (up to 64 GiB and 1e14), and
        /// --histories output above 20 GiB.
        #[arg(long)]
        allow_large: bool,
        /// Flush finished rows to DIR/parts after this many runs (or every 2 s).
        #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..))]
        flush_rows: u64,
        /// Run the study's base run at the points of this Parquet file (as written by
        /// `sample`) instead of its axes or sampling.
        #[arg(long)]
        points: Option<PathBuf>,
        /// Run only shard K of N (0-based: 0/3, 1/3, 2/3), a balanced split by run id; its files
        /// go to DIR/shards/K-of-N. Default inside a Slurm array task: the task's shard.
        #[arg(long, value_name = "K/N")]
        shard: Option<String>,
    },
    /// Write an sbatch script running the study as a Slurm job array, one task per shard, into
    /// DIR; prints how to submit it.
    Slurm {
        /// Study file.
        study: PathBuf,
        /// Results directory shared by the tasks (on a file system every node sees).
        #[arg(long)]
        out: PathBuf,
        /// Number of shards = array tasks (1 to the number of runs).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        shards: u64,
        /// CPUs per task; each task runs that many worker threads.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        cpus_per_task: u64,
        /// Time limit per task (minutes, HH:MM:SS, D-HH:MM:SS, …).
        #[arg(long, default_value = "01:00:00")]
        time: String,
        /// Memory per task (e.g. 500M, 2G).
        #[arg(long, default_value = "1G")]
        mem: String,
        /// Slurm partition.
        #[arg(long)]
        partition: Option<String>,
        /// Slurm account.
        #[arg(long)]
        account: Option<String>,
        /// Where to write the script (default DIR/slurm/<study name>.sbatch).
        #[arg(long)]
        script: Option<PathBuf>,
        /// The tasks also write per-run time histories (run --histories).
        #[arg(long)]
        histories: bool,
        /// Accept a study above its cap (`max_runs`, default 100 000 runs), runs above the
        /// default budget of 2 GiB and 1e13 operations each (up to 64 GiB and 1e14), and
        /// --histories output above 20 GiB.
        #[arg(long)]
        allow_large: bool,
        /// Run the study's base run at the points of this Parquet file (run --points).
        #[arg(long)]
        points: Option<PathBuf>,
    },
    /// How many planned runs of a results directory are done, failed and missing, per shard;
    /// which shards to rerun. Exit 0 all ok, 1 all done but some failed, 3 runs missing.
    Status {
        /// Results directory (of `run` or `slurm`).
        dir: PathBuf,
    },
    /// Merge the shards of a results directory into DIR/metrics.parquet (the file a single
    /// `run` writes), checking that every planned run is there exactly once.
    Merge {
        /// Results directory.
        dir: PathBuf,
    },
    /// Build labelled detection tables (on-board and wayside windows with features and defect
    /// labels) from a study file with a "dataset" section into DIR (resumable).
    Dataset {
        /// Study file with a "dataset" section.
        study: PathBuf,
        /// Output directory: onboard/ and wayside/ (Hive-partitioned Parquet), runs.parquet,
        /// study.json.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: every core).
        #[arg(short = 'j', long, value_parser = clap::value_parser!(u64).range(1..))]
        jobs: Option<u64>,
        /// Run failed runs again instead of counting them as finished.
        #[arg(long)]
        retry_failed: bool,
        /// Accept a study above its cap (`max_runs`, default 100 000 runs), runs above the
        /// default budget of 2 GiB and 1e13 operations each (up to 64 GiB and 1e14), and
        /// --histories output above 20 GiB.
        #[arg(long)]
        allow_large: bool,
        /// Flush finished runs to the ledger (DIR/parts) after this many runs (or every 2 s).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..))]
        flush_rows: u64,
    },
    /// Write the points of a sampled study to a Parquet file for external evaluation.
    Sample {
        /// Study file with "sampling" and "parameters".
        study: PathBuf,
        /// Output Parquet file: one column per parameter, design_block/index/step, run_id.
        #[arg(long)]
        out: PathBuf,
        /// Accept a study above its cap (`max_runs`, default 100 000 runs), runs above the
        /// default budget of 2 GiB and 1e13 operations each (up to 64 GiB and 1e14), and
        /// --histories output above 20 GiB.
        #[arg(long)]
        allow_large: bool,
    },
    /// Sobol' indices (saltelli design) or Morris statistics (morris design) of metrics in a
    /// results directory; prints the table, writes DIR/sensitivity_<metric>.{json,parquet}.
    Analyze {
        /// Results directory of `run` (its metrics.parquet).
        dir: PathBuf,
        /// Metric column(s) to analyse (repeat the option for several).
        #[arg(long, required = true)]
        metric: Vec<String>,
        /// Bootstrap resamples of the confidence intervals (0: none).
        #[arg(long, default_value_t = 1000)]
        bootstrap: usize,
        /// Confidence level of the percentile intervals.
        #[arg(long, default_value_t = 0.95)]
        confidence: f64,
        /// Seed of the bootstrap resampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// Exit code of `run` when some runs failed (usage and plan errors exit with 2).
const EXIT_RUNS_FAILED: u8 = 1;

/// Exit code of `run` stopped by Ctrl-C (128 + SIGINT).
const EXIT_INTERRUPTED: u8 = 130;

/// Exit code of `status` and `merge` when planned runs have no row yet.
const EXIT_INCOMPLETE: u8 = 3;

fn plan_study(path: &Path, rows: usize, allow_large: bool) -> Result<()> {
    let opts = study::PlanOptions { allow_large };
    if dataset::spec::has_dataset_section(path) {
        print!(
            "{}",
            dataset::DatasetPlan::from_file(path, opts)?.summary(rows)
        );
    } else {
        print!("{}", study::Plan::from_file(path, opts)?.summary(rows));
    }
    Ok(())
}

fn sample_study(path: &Path, out: &Path, allow_large: bool) -> Result<()> {
    let plan = study::Plan::from_file(path, study::PlanOptions { allow_large })?;
    if plan.design.is_none() {
        anyhow::bail!(
            "{}: the study has no \"sampling\"; `sample` writes the points of a sampled study",
            path.display()
        );
    }
    study::write_points(&plan, out)?;
    eprintln!(
        "{}: wrote {} points to {}",
        path.display(),
        plan.runs.len(),
        out.display()
    );
    Ok(())
}

fn analyze(dir: &Path, metrics: &[String], boot: sensitivity::Bootstrap) -> Result<()> {
    use sensitivity::file::{format_dropped, format_failures, format_table, write_report};
    let table = sensitivity::file::DesignTable::read(&dir.join("metrics.parquet"))?;
    let origin = table.path.display().to_string();
    let observations = metrics
        .iter()
        .map(|m| table.observations(m))
        .collect::<slabtrack::Result<Vec<_>>>()?;
    eprint!("{}", format_failures(&table, 5).unwrap_or_default());
    for (metric, obs) in metrics.iter().zip(observations) {
        let a = sensitivity::analyze(&table.design, &obs, metric, &boot, &origin)?;
        eprint!("{}", format_dropped(&a, 10).unwrap_or_default());
        print!("{}", format_table(&a));
        let (json, parquet) = write_report(dir, &a)?;
        println!("wrote {} and {}\n", json.display(), parquet.display());
    }
    Ok(())
}

fn run_study(
    path: &Path,
    out: &Path,
    points: Option<&Path>,
    opts: study::RunOptions,
    allow_large: bool,
) -> Result<u8> {
    let (plan, histories_bytes) = study::Plan::for_campaign(
        path,
        points,
        study::PlanOptions { allow_large },
        opts.histories,
    )?;
    if let Some(bytes) = histories_bytes {
        eprintln!(
            "{}: --histories writes about {} (before compression)",
            path.display(),
            budget::Bytes(bytes)
        );
    }
    let bar = study::progress_bar(plan.runs.len() as u64);
    let summary = study::execute(&plan, out, &opts, &bar)?;
    bar.finish_and_clear();
    eprint!(
        "{}",
        study::execute::RunReport {
            study: path,
            out,
            summary: &summary,
        }
    );
    Ok(if summary.interrupted {
        EXIT_INTERRUPTED
    } else if summary.failed > 0 || summary.histories_missing > 0 {
        EXIT_RUNS_FAILED
    } else {
        0
    })
}

fn slurm_script(
    path: &Path,
    out: &Path,
    points: Option<&Path>,
    mut opts: study::slurm::SbatchOptions,
) -> Result<()> {
    // Absolute paths: the tasks run on other nodes, from any directory.
    let absolute = |p: &Path| {
        p.canonicalize()
            .with_context(|| format!("{}: cannot resolve the path", p.display()))
    };
    opts.program = std::env::current_exe().context("cannot find the slabtrack binary")?;
    opts.study = absolute(path)?;
    opts.points = points.map(absolute).transpose()?;
    let (plan, _) = study::Plan::for_campaign(
        &opts.study,
        opts.points.as_deref(),
        study::PlanOptions {
            allow_large: opts.allow_large,
        },
        opts.histories,
    )?;
    let s = study::slurm::write_sbatch(&plan, out, &opts)?;
    eprintln!("{}", s.written(path, &opts));
    println!("{}", s.submit_command());
    eprintln!("{}", s.next_steps());
    Ok(())
}

fn campaign_status(dir: &Path) -> Result<u8> {
    let st = study::status(dir)?;
    print!("{st}");
    Ok(if st.missing() > 0 {
        EXIT_INCOMPLETE
    } else if st.failed > 0 {
        EXIT_RUNS_FAILED
    } else {
        0
    })
}

fn merge(dir: &Path) -> Result<u8> {
    let m = study::merge(dir)?;
    eprint!("{m}");
    Ok(if m.failed > 0 { EXIT_RUNS_FAILED } else { 0 })
}

fn build_dataset(
    path: &Path,
    out: &Path,
    opts: dataset::DatasetOptions,
    allow_large: bool,
) -> Result<u8> {
    let ds = dataset::DatasetPlan::from_file(path, study::PlanOptions { allow_large })?;
    let bar = study::progress_bar(ds.plan.runs.len() as u64);
    let s = dataset::execute(&ds, out, &opts, &bar)?;
    bar.finish_and_clear();
    eprint!(
        "{}",
        dataset::execute::DatasetReport {
            study: path,
            out,
            summary: &s,
        }
    );
    Ok(if s.interrupted {
        EXIT_INTERRUPTED
    } else if s.failed > 0 {
        EXIT_RUNS_FAILED
    } else {
        0
    })
}

/// A flag set by the first Ctrl-C, SIGTERM or SIGHUP (workers finish their runs, rows are
/// flushed; Slurm sends SIGTERM at a job's time limit or `scancel`); a second one exits at once.
fn cancel_on_ctrl_c() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let set = flag.clone();
    let installed = ctrlc::set_handler(move || {
        if set.swap(true, Ordering::SeqCst) {
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("\ninterrupt: finishing the runs in progress (Ctrl-C again to quit at once)");
    });
    if let Err(e) = installed {
        eprintln!("warning: Ctrl-C will not stop the campaign cleanly: {e}");
    }
    flag
}

fn simulate(run: PathBuf, out: PathBuf, allow_large: bool) -> Result<()> {
    let spec = RunParams::from_json_file(&run)?
        .resolve()
        .with_context(|| format!("{}: run refused", run.display()))?;
    let prepared = study::prepare_single(&spec, &budget::Budget::new(allow_large))
        .with_context(|| format!("{}: run refused", run.display()))?;
    eprintln!(
        "slabtrack {ENGINE_VERSION}: {} DOF, dt = {:e} s (stable up to {:e} s), {} steps",
        prepared.track.dof() + prepared.vehicle.as_ref().map_or(0, |v| v.dof()),
        prepared.dt_s,
        prepared.stability.dt_max_s,
        prepared.n_steps
    );
    let output = prepared
        .run()
        .with_context(|| format!("{}: run failed", run.display()))?;
    let written = study::write_single_run(&out, &spec, &output)
        .with_context(|| format!("{}: writing the run", out.display()))?;
    eprintln!("{written}");
    Ok(())
}

fn plot_histories(
    files: &[PathBuf],
    labels: &[String],
    out: &Path,
    opts: plot::histories::HistoryOptions,
) -> Result<()> {
    let runs = plot::histories::read_runs(files, labels)?;
    let figure = plot::histories::history_figure(&runs, &opts)?;
    plot::render(&figure, out)?;
    eprintln!(
        "wrote {} ({} panels, {} runs)",
        out.display(),
        figure.panels.len(),
        runs.len()
    );
    Ok(())
}

fn report(dir: &Path, opts: &plot::report::ReportOptions) -> Result<()> {
    let r = plot::report::report(dir, opts)?;
    let (runs, ok, failed) = r.counts;
    eprintln!("{}: {runs} runs, {ok} ok, {failed} failed", dir.display());
    for f in r.figures.iter().chain([&r.summary]) {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

fn validate_plots(dir: &Path) -> Result<()> {
    let runs = validate::paper_figure_runs()?;
    let written = plot::paper::write_paper_figures(&plot::paper::PaperRuns::from_runs(&runs), dir)?;
    for f in written {
        eprintln!("wrote {}", f.display());
    }
    Ok(())
}

fn bench(opts: slabtrack::bench::BenchOptions, json: Option<PathBuf>) -> Result<()> {
    let r = slabtrack::bench::run(&opts, &|what| eprintln!("bench: {what} …"))?;
    print!("{r}");
    if let Some(path) = json {
        store::write_json_atomic(
            &path,
            &serde_json::json!({ "engine_version": ENGINE_VERSION, "bench": r }),
        )?;
    }
    Ok(())
}

fn validate_paper(json: Option<PathBuf>, convergence: bool, plots: Option<PathBuf>) -> Result<()> {
    let report = validate::run()?;
    print!("{report}");
    let mut doc = serde_json::json!({ "engine_version": ENGINE_VERSION, "report": report });
    if convergence {
        let study = validate::convergence()?;
        print!("{study}");
        doc["convergence"] = serde_json::to_value(&study)?;
    }
    if let Some(path) = json {
        store::write_json_atomic(&path, &doc)?;
    }
    if let Some(dir) = plots {
        validate_plots(&dir)?;
    }
    Ok(())
}

/// The error and its causes on one line, each cause once (a library error that already prints
/// its source is not followed by the same text again).
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if !text.contains(&c) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&c);
        }
    }
    text
}

/// The exit code of a command that sets its own, or the error printed with its code: 3 for
/// `merge` refused because planned runs have no row yet, 2 for every other error (bad input,
/// refused plan, I/O).
fn exit_code(result: Result<u8>) -> ExitCode {
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            let incomplete = matches!(
                e.downcast_ref::<slabtrack::Error>(),
                Some(slabtrack::Error::Incomplete { .. })
            );
            ExitCode::from(if incomplete { EXIT_INCOMPLETE } else { 2 })
        }
    }
}

/// Worker threads, retries, flushing and Ctrl-C of a `run` or `dataset` campaign.
fn campaign(jobs: Option<u64>, retry_failed: bool, flush_rows: u64) -> study::CampaignOptions {
    study::CampaignOptions {
        jobs: jobs.map(|j| j as usize),
        retry_failed,
        flush_rows: flush_rows as usize,
        cancel: Some(cancel_on_ctrl_c()),
        ..Default::default()
    }
}

fn main() -> ExitCode {
    exit_code(command(Cli::parse().command))
}

/// Runs one command: its exit code (0 unless the command sets one), or the error.
fn command(command: Command) -> Result<u8> {
    let done = |r: Result<()>| r.map(|()| 0);
    match command {
        Command::Plan {
            study,
            rows,
            allow_large,
        } => done(plan_study(&study, rows, allow_large)),
        Command::Run {
            study,
            out,
            jobs,
            histories,
            retry_failed,
            allow_large,
            flush_rows,
            points,
            shard,
        } => {
            let shard = study::Shard::select(shard.as_deref(), &|k| std::env::var(k).ok())?;
            let opts = study::RunOptions {
                campaign: campaign(jobs, retry_failed, flush_rows),
                histories,
                shard,
            };
            run_study(&study, &out, points.as_deref(), opts, allow_large)
        }
        Command::Slurm {
            study,
            out,
            shards,
            cpus_per_task,
            time,
            mem,
            partition,
            account,
            script,
            histories,
            allow_large,
            points,
        } => done(slurm_script(
            &study,
            &out,
            points.as_deref(),
            study::slurm::SbatchOptions {
                shards: shards as usize,
                cpus_per_task: cpus_per_task as usize,
                time,
                mem,
                partition,
                account,
                program: PathBuf::new(),
                study: PathBuf::new(),
                points: None,
                histories,
                allow_large,
                script,
            },
        )),
        Command::Status { dir } => campaign_status(&dir),
        Command::Merge { dir } => merge(&dir),
        Command::Dataset {
            study,
            out,
            jobs,
            retry_failed,
            allow_large,
            flush_rows,
        } => build_dataset(
            &study,
            &out,
            campaign(jobs, retry_failed, flush_rows),
            allow_large,
        ),
        Command::Sample {
            study,
            out,
            allow_large,
        } => done(sample_study(&study, &out, allow_large)),
        Command::Analyze {
            dir,
            metric,
            bootstrap,
            confidence,
            seed,
        } => done(analyze(
            &dir,
            &metric,
            sensitivity::Bootstrap {
                resamples: bootstrap,
                confidence,
                seed,
            },
        )),
        Command::Simulate {
            run,
            out,
            allow_large,
        } => done(simulate(run, out, allow_large)),
        Command::Bench {
            repeats,
            skip_direct,
            campaign_runs,
            json,
            baseline_only,
        } => done(bench(
            slabtrack::bench::BenchOptions {
                repeats,
                skip_direct,
                campaign_runs,
                baseline_only,
            },
            json,
        )),
        Command::Plot {
            files,
            out,
            channels,
            labels,
            x,
            title,
            size,
        } => {
            let opts = plot::histories::HistoryOptions {
                channels: Some(channels),
                x: x.parse().map_err(anyhow::Error::msg)?,
                title,
                size: size
                    .map(|s| plot::parse_size(&s))
                    .transpose()
                    .map_err(|e| anyhow::anyhow!("--size: {e}"))?,
                ..Default::default()
            };
            done(plot_histories(&files, &labels, &out, opts))
        }
        Command::Report {
            dir,
            x,
            lines,
            metrics,
        } => done(report(
            &dir,
            &plot::report::ReportOptions {
                x,
                lines,
                metrics: Some(metrics),
            },
        )),
        Command::Validate {
            json,
            convergence,
            plots,
        } => done(validate_paper(json, convergence, plots)),
    }
}
