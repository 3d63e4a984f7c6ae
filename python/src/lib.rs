//! `slabtrack._native`: the engine for Python, wrapped by the `slabtrack` package
//! (python/slabtrack/__init__.py). Thin on purpose: every call goes to the same library code as
//! the command line (same results bit for bit, same error messages), with the GIL released
//! while the engine runs.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use slabtrack::budget::Budget;
use slabtrack::{study, RunParams, ENGINE_VERSION};

create_exception!(
    _native,
    SlabtrackError,
    PyException,
    "A refused input or failed run; the message is the command line's."
);

fn refused(e: impl std::fmt::Display) -> PyErr {
    SlabtrackError::new_err(e.to_string())
}

/// One history column: name, SI unit and the values as native-endian f64 bytes.
type Column = (String, String, Vec<u8>);

fn column(name: &str, unit: &str, values: &[f64]) -> Column {
    let bytes = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    (name.to_string(), unit.to_string(), bytes)
}

/// What [`simulate`] hands to Python: the history columns as (name, unit, the values' native-endian
/// f64 bytes), then the metrics, the run info and the resolved parameters as JSON text.
type Simulated<'py> = (
    Vec<(String, String, Bound<'py, PyBytes>)>,
    String,
    String,
    String,
);

/// Runs one simulation from run parameters as JSON text (`origin` names them in errors, as the
/// run file does on the command line). Returns the history columns (`time_s`, `front_wheel_m`,
/// then every channel) and, as JSON text, the metrics, the run info and the resolved
/// parameters: what `slabtrack simulate` writes to histories.parquet and metrics.json. Without
/// `allow_large` a run above the default budget is refused, as `simulate` without
/// `--allow-large` refuses it: before anything is prepared.
#[pyfunction]
#[pyo3(signature = (run_json, origin, allow_large=false))]
fn simulate<'py>(
    py: Python<'py>,
    run_json: &str,
    origin: &str,
    allow_large: bool,
) -> PyResult<Simulated<'py>> {
    let (columns, metrics, info, params) = py.detach(|| {
        let params = RunParams::from_json_str(run_json, origin).map_err(refused)?;
        let budget = Budget::new(allow_large);
        let spec = params
            .resolve()
            .and_then(|spec| study::prepare_single(&spec, &budget).map(|p| (spec, p)));
        let (spec, prepared) = spec.map_err(|e| refused(format!("{origin}: run refused: {e}")))?;
        let output = prepared
            .run()
            .map_err(|e| refused(format!("{origin}: run failed: {e}")))?;
        let h = &output.histories;
        let mut columns = vec![
            column("time_s", "s", &h.time_s),
            column("front_wheel_m", "m", &h.front_wheel_m),
        ];
        columns.extend(
            h.channels
                .iter()
                .map(|c| column(&c.name, c.unit, &c.values)),
        );
        let json = |v: serde_json::Value| v.to_string();
        PyResult::Ok((
            columns,
            json(serde_json::to_value(&output.metrics).expect("metrics serialise")),
            json(serde_json::to_value(&output.info).expect("run info serialises")),
            json(spec.to_json()),
        ))
    })?;
    let columns = columns
        .into_iter()
        .map(|(n, u, b)| (n, u, PyBytes::new(py, &b)))
        .collect();
    Ok((columns, metrics, info, params))
}

/// Runs a study into `out` exactly as `slabtrack run` does (resumable: finished runs are
/// skipped; the same files, the same progress bar on a terminal). A KeyboardInterrupt stops it
/// as Ctrl-C stops the command: runs in progress finish, their rows are kept, and the same call
/// resumes. Returns the summary as a dict.
#[pyfunction]
#[pyo3(signature = (study_file, out, jobs=None, points=None, histories=false, retry_failed=false, allow_large=false))]
#[allow(clippy::too_many_arguments)]
fn run_study(
    py: Python<'_>,
    study_file: PathBuf,
    out: PathBuf,
    jobs: Option<usize>,
    points: Option<PathBuf>,
    histories: bool,
    retry_failed: bool,
    allow_large: bool,
) -> PyResult<Py<PyAny>> {
    if jobs == Some(0) {
        return Err(refused(
            "jobs = 0: give at least one worker thread (or None for every core)",
        ));
    }
    let cancel = Arc::new(AtomicBool::new(false));
    let opts = study::RunOptions {
        campaign: study::CampaignOptions {
            jobs,
            retry_failed,
            cancel: Some(cancel.clone()),
            ..Default::default()
        },
        histories,
        ..Default::default()
    };
    let worker = std::thread::spawn(move || -> slabtrack::Result<study::Summary> {
        let (plan, _) = study::Plan::for_campaign(
            &study_file,
            points.as_deref(),
            study::PlanOptions { allow_large },
            histories,
        )?;
        let bar = study::progress_bar(plan.runs.len() as u64);
        let summary = study::execute(&plan, &out, &opts, &bar)?;
        bar.finish_and_clear();
        Ok(summary)
    });
    let mut interrupt = None;
    while !worker.is_finished() {
        if interrupt.is_none() {
            if let Err(e) = py.check_signals() {
                cancel.store(true, Ordering::SeqCst);
                interrupt = Some(e);
            }
        }
        py.detach(|| std::thread::sleep(Duration::from_millis(20)));
    }
    let summary = worker
        .join()
        .map_err(|_| refused("the campaign thread panicked"))?
        .map_err(refused)?;
    if let Some(e) = interrupt {
        return Err(e);
    }
    let failures: Vec<(u64, String, String)> = summary.failures.clone();
    let doc = pyo3::types::PyDict::new(py);
    doc.set_item("total", summary.total)?;
    doc.set_item("ran", summary.ran)?;
    doc.set_item("skipped", summary.skipped)?;
    doc.set_item("ok", summary.ok)?;
    doc.set_item("failed", summary.failed)?;
    doc.set_item("unchanged", summary.unchanged)?;
    doc.set_item("interrupted", summary.interrupted)?;
    doc.set_item("metrics_path", summary.metrics_path)?;
    doc.set_item("failures", failures)?;
    Ok(doc.into_any().unbind())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SlabtrackError", m.py().get_type::<SlabtrackError>())?;
    m.add("ENGINE_VERSION", ENGINE_VERSION)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(run_study, m)?)?;
    Ok(())
}
