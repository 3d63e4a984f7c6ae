"""The metadata of every Parquet file slabtrack writes is where the tools look: file-level
key-value metadata (not only inside the embedded Arrow schema) holding the engine version,
the study, the resolved parameters and `units` (column → unit), read here by pyarrow's
FileMetaData, DuckDB's parquet_kv_metadata and polars' read_parquet_metadata.

Independent checks: the units match the conventions (speed in km/h, time in s, displacement
in m); the parameters are those of the study file (speed, track length); every metric column
has a unit.
"""

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from conftest import slabtrack, small_base


def kv_pyarrow(path):
    return {k.decode(): v.decode() for k, v in pq.read_metadata(path).metadata.items()}


def kv_duckdb(path):
    duckdb = pytest.importorskip("duckdb")
    rows = duckdb.sql(f"SELECT key, value FROM parquet_kv_metadata('{path}')").fetchall()
    return {k.decode(): v.decode() for k, v in rows}


def kv_polars(path):
    pl = pytest.importorskip("polars")
    return pl.read_parquet_metadata(path)


def check_every_reader(path, keys):
    """The three readers see the same key-value metadata with at least `keys`; returns it."""
    a = kv_pyarrow(path)
    assert a == kv_duckdb(path) == {k: v for k, v in kv_polars(path).items()}
    missing = set(keys) - set(a)
    assert not missing, f"{path}: no {missing} in the file's key-value metadata ({sorted(a)})"
    return a


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("meta")
    study = tmp / "meta.json"
    study.write_text(
        json.dumps(
            {
                "name": "meta",
                "base": small_base(),
                "axes": [{"path": "run.speed_kmh", "values": [250, 350]}],
            }
        )
    )
    out = tmp / "out"
    slabtrack("run", study, "--out", out, "--histories", "-j", "1")
    return out


def test_metrics_file_metadata(study_dir):
    path = study_dir / "metrics.parquet"
    kv = check_every_reader(path, ["engine_version", "study", "base_params", "units"])
    assert kv["study"] == "meta"
    base = json.loads(kv["base_params"])
    assert base["track"]["length_m"] == 30 and base["run"]["end_front_wheel_m"] == 25
    units = json.loads(kv["units"])
    assert units["run.speed_kmh"] == "km/h" and units["wall_time_s"] == "s"
    schema = pq.read_schema(path)
    metrics = [f.name for f in schema if (f.metadata or {}).get(b"role") == b"metric"]
    assert metrics and all(m in units for m in metrics)
    # The units map is the field metadata (the same information, visible to every tool).
    for f in schema:
        if f.metadata and b"unit" in f.metadata:
            assert units[f.name] == f.metadata[b"unit"].decode()


def test_histories_file_metadata(study_dir):
    files = sorted(Path(study_dir, "histories").rglob("*.parquet"))
    assert len(files) == 2
    for path in files:
        kv = check_every_reader(path, ["engine_version", "params", "run_id", "units"])
        assert json.loads(kv["params"])["run"]["speed_kmh"] in (250, 250.0, 350, 350.0)
        units = json.loads(kv["units"])
        assert units["time_s"] == "s" and units["front_wheel_m"] == "m"
        assert set(units) == set(pq.read_schema(path).names)


def test_duckdb_reads_units_with_sql(study_dir):
    """The query the docs show: one unit out of the JSON map, with DuckDB alone."""
    duckdb = pytest.importorskip("duckdb")
    path = study_dir / "metrics.parquet"
    unit = duckdb.sql(
        f"""SELECT json_extract_string(decode(value), '$."run.speed_kmh"')
            FROM parquet_kv_metadata('{path}') WHERE decode(key) = 'units'"""
    ).fetchone()[0]
    assert unit == "km/h"


def test_dataset_table_metadata(tmp_path):
    """The dataset test study of tests/dataset_table.rs, one run (~0.2 s)."""
    study = tmp_path / "ds.json"
    study.write_text(
        json.dumps(
            {
                "name": "ds-meta",
                "base": {
                    "preset": "paper",
                    "track": {"length_m": 90, "defects": [{"start_m": 38, "length_m": 1.3}]},
                    "irregularity": {"source": "german_low"},
                    "run": {
                        "end_front_wheel_m": 86,
                        "window_front_wheel_m": [30, 86],
                        "dt_s": 1e-4,
                        "modes": {"rail": 60, "slab": 4, "support": 60},
                    },
                },
                "axes": [{"path": "run.speed_kmh", "values": [300]}],
                "dataset": {"onboard": {}, "wayside": {"positions_m": [35.475]}},
            }
        )
    )
    out = tmp_path / "ds"
    slabtrack("dataset", study, "--out", out, "-j", "1")
    files = sorted(out.rglob("run-*.parquet"))
    assert {f.relative_to(out).parts[0] for f in files} == {"onboard", "wayside"}
    for path in files:
        kv = check_every_reader(path, ["engine_version", "study", "params", "units", "table"])
        assert kv["study"] == "ds-meta"
        assert json.loads(kv["params"])["run"]["speed_kmh"] in (300, 300.0)
        assert set(json.loads(kv["units"])) <= set(pq.read_schema(path).names)
    kv = check_every_reader(out / "runs.parquet", ["engine_version", "study", "units"])
    assert json.loads(kv["units"])["run.speed_kmh"] == "km/h"
