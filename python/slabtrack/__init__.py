"""slabtrack from Python: the vehicle – CRTS II slab-track dynamics engine of the command line,
with the same results bit for bit and the same error messages.

- ``simulate(run, allow_large=False)``: one run (a run-file dict, or the path of a run file) → its time histories
  as a pandas DataFrame, SI units in ``df.attrs["units"]``; metrics, run info and resolved
  parameters in ``df.attrs`` too.
- ``run_study(study, out, jobs=None, ...)``: ``slabtrack run`` (resumable: finished runs are
  skipped; Ctrl-C / KeyboardInterrupt stops cleanly and the same call resumes).
- ``load(dir)``: a results directory's ``metrics.parquet`` → DataFrame with units in attrs.
- ``salib``: SALib problems and samples in and out (``slabtrack.salib.write_points``).

Refused inputs and failed runs raise ``SlabtrackError`` with the command line's message.
The GIL is released while the engine runs.
"""

import json
import os
from pathlib import Path

import numpy as np

from ._native import ENGINE_VERSION, SlabtrackError
from ._native import run_study as _run_study
from ._native import simulate as _simulate

__all__ = ["ENGINE_VERSION", "SlabtrackError", "simulate", "run_study", "load", "units"]
__version__ = ENGINE_VERSION


def _run_text(run):
    """(JSON text, origin named in errors) of a run given as a dict or a run-file path."""
    if isinstance(run, (str, os.PathLike)):
        path = Path(run)
        try:
            return path.read_text(), str(run)
        except OSError as e:
            raise SlabtrackError(f"{run}: {e.strerror or e}") from None
    if isinstance(run, dict):
        return json.dumps(run), "<dict>"
    raise TypeError(f"run must be a dict of run parameters or a run-file path, not {type(run).__name__}")


def simulate(run, as_frame=True, allow_large=False):
    """Runs one simulation, as ``slabtrack simulate``.

    ``run``: a run-file dict (``{"preset": "paper", "run": {"speed_kmh": 300}}``) or the path of
    a run file. Returns a pandas DataFrame with one column per history (``time_s``,
    ``front_wheel_m`` and every channel, float64, bit-identical to histories.parquet) and in
    ``attrs``: ``units`` (column → SI unit), ``metrics``, ``run_info``, ``params`` (the resolved
    parameters) and ``engine_version``. ``as_frame=False`` returns a dict of numpy arrays and
    the same ``attrs`` as a second value. A run above the default budget (2 GiB of memory,
    1e13 operations by its estimate) raises ``SlabtrackError`` before anything is prepared,
    unless ``allow_large=True`` (as ``--allow-large``: up to 64 GiB and 1e14 operations).
    """
    text, origin = _run_text(run)
    columns, metrics, info, params = _simulate(text, origin, allow_large)
    arrays = {name: np.frombuffer(data, dtype=np.float64) for name, _, data in columns}
    attrs = {
        "units": {name: unit for name, unit, _ in columns},
        "metrics": json.loads(metrics),
        "run_info": json.loads(info),
        "params": json.loads(params),
        "engine_version": ENGINE_VERSION,
    }
    if not as_frame:
        return arrays, attrs
    import pandas as pd

    df = pd.DataFrame(arrays, copy=False)
    df.attrs.update(attrs)
    return df


def run_study(study, out, jobs=None, points=None, histories=False, retry_failed=False, allow_large=False):
    """Runs every point of a study file into ``out``, as ``slabtrack run`` (the same files, the
    same resume semantics: finished runs are skipped; failed runs are recorded with their
    reason and do not raise). ``points``: a points file (``run --points``). Returns the summary
    dict (``total``, ``ran``, ``skipped``, ``ok``, ``failed``, ``failures``, ``metrics_path``,
    ``unchanged``, ``interrupted``). A KeyboardInterrupt finishes the runs in progress, keeps
    their rows and is raised again; the same call then resumes. ``histories=True`` above 20 GiB
    of histories, like a run above the default budget, is refused unless ``allow_large=True``.
    """
    return _run_study(
        os.fspath(study),
        os.fspath(out),
        jobs,
        None if points is None else os.fspath(points),
        histories,
        retry_failed,
        allow_large,
    )


def units(path):
    """The ``units`` map (column → unit) of a Parquet file slabtrack wrote, from its key-value
    metadata."""
    import pyarrow.parquet as pq

    meta = pq.read_metadata(path).metadata or {}
    return json.loads(meta.get(b"units", b"{}"))


def load(directory):
    """A results directory (of ``run_study`` or ``slabtrack run``) → its ``metrics.parquet`` as
    a pandas DataFrame, one row per run in plan order; ``attrs`` holds ``units`` (column →
    unit) and the file's other metadata (``engine_version``, ``study``, ``base_params``, …)."""
    import pandas as pd
    import pyarrow.parquet as pq

    path = Path(directory) / "metrics.parquet"
    if not path.exists():
        raise SlabtrackError(
            f"{path}: no such file; run the study first (run_study or `slabtrack run`), or "
            f"merge its shards (`slabtrack merge {directory}`)"
        )
    table = pq.read_table(path)
    df = table.to_pandas()
    meta = {k.decode(): v.decode() for k, v in (pq.read_metadata(path).metadata or {}).items()}
    meta.pop("ARROW:schema", None)
    for key in ("units", "base_params", "design"):
        if key in meta:
            meta[key] = json.loads(meta[key])
    df.attrs.update(meta)
    return df
