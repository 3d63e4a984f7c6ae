//! `slabtrack` command line: parse, call the library, print, set the exit code.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use slabtrack::{solve, store, validate, RunParams, ENGINE_VERSION};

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
    /// Run one simulation from a run file (JSON: optional "preset" plus overrides).
    Simulate {
        /// Run file.
        run: PathBuf,
        /// Output directory (created): histories.parquet and metrics.json.
        #[arg(long)]
        out: PathBuf,
    },
    /// Reproduce the paper's comparisons (Table 3, deterioration ratios) and print them.
    Validate {
        /// Also write the report as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn simulate(run: PathBuf, out: PathBuf) -> Result<()> {
    let params = RunParams::from_json_file(&run)?;
    let prepared =
        solve::prepare(&params).with_context(|| format!("{}: run refused", run.display()))?;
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
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let params_json = params.to_json();
    let info_json = serde_json::to_value(&output.info)?;
    let meta = BTreeMap::from([
        ("engine_version".to_string(), ENGINE_VERSION.to_string()),
        ("params".to_string(), params_json.to_string()),
        ("run_info".to_string(), info_json.to_string()),
    ]);
    store::write_histories(&out.join("histories.parquet"), &output.histories, meta)?;
    let metrics = serde_json::json!({
        "engine_version": ENGINE_VERSION,
        "params": params_json,
        "run_info": info_json,
        "metrics": output.metrics,
    });
    store::write_json_atomic(&out.join("metrics.json"), &metrics)?;
    eprintln!(
        "wrote {}/histories.parquet and metrics.json in {:.2} s",
        out.display(),
        output.info.wall_time_s
    );
    Ok(())
}

fn print_validation(report: &validate::Report) {
    println!("Table 3 — improved (discrete mortar, support layer) vs traditional (Zhai–Sun)");
    println!(
        "{:<30} {:>10} {:>16} {:>18}",
        "response", "paper", "|σa/σb − 1|", "std(a−b)/std(b)"
    );
    for r in &report.table3 {
        println!(
            "{:<30} {:>10.4} {:>16.4} {:>18.4}",
            r.response, r.paper, r.sigma_ratio_dev, r.std_diff
        );
    }
    println!();
    println!("Deterioration: 1.95 m defect (factor 0) vs intact, peak |x| at the defect centre");
    println!(
        "{:<40} {:<22} {:>12} {:>12} {:>8} {:>7}",
        "variant", "channel", "intact", "defect", "ratio", "paper"
    );
    for r in &report.ratios {
        let paper = r.paper_ratio.map_or("-".to_string(), |p| format!("{p:.1}"));
        println!(
            "{:<40} {:<22} {:>12.4e} {:>12.4e} {:>8.3} {:>7}",
            r.variant, r.channel, r.intact_peak, r.defect_peak, r.ratio, paper
        );
    }
    let total: f64 = report.wall_times_s.iter().map(|(_, t)| t).sum();
    println!(
        "\n{} runs, {:.1} s of integration in total",
        report.wall_times_s.len(),
        total
    );
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate { run, out } => simulate(run, out),
        Command::Validate { json } => (|| {
            let report = validate::run()?;
            print_validation(&report);
            if let Some(path) = json {
                store::write_json_atomic(&path, &serde_json::to_value(&report)?)?;
            }
            Ok(())
        })(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
