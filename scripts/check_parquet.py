#!/usr/bin/env python3
"""Reads a study's output with pyarrow (and DuckDB when it installs) to prove other tools read it
as is: checks the row count, the columns' presence and types, units, and that ok rows have finite
metrics; prints a short summary. Exits non-zero on any failure.

usage: python3 scripts/check_parquet.py DIR [--runs N] [--histories] [--same-as DIR2] [--no-install]

--same-as DIR2 also checks that DIR/metrics.parquet equals DIR2/metrics.parquet: the same schema
(names, types, field and schema metadata) and every column except wall_time_s (the one column
that is not reproducible) equal value for value, floats compared as bit patterns.

Installs pyarrow and duckdb with pip (--quiet, --user fallback) unless they import already.
"""

import argparse
import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path


def ensure(module, required):
    try:
        return __import__(module)
    except ImportError:
        pass
    for extra in ([], ["--user"], ["--break-system-packages"]):
        cmd = [sys.executable, "-m", "pip", "install", "--quiet", *extra, module]
        env = dict(os.environ, PIP_ROOT_USER_ACTION="ignore", PIP_DISABLE_PIP_VERSION_CHECK="1")
        if subprocess.run(cmd, stdout=subprocess.DEVNULL, env=env).returncode == 0:
            break
    try:
        return __import__(module)
    except ImportError:
        if required:
            sys.exit(f"check_parquet: cannot install {module} with pip")
        print(f"check_parquet: {module} not available, skipping its check")
        return None


FAILURES = []


def check(cond, what):
    if not cond:
        FAILURES.append(what)
        print(f"FAIL: {what}")


def bits(values):
    """Float64 values as their IEEE bit patterns (None stays None), so -0.0 != 0.0 and NaN == NaN."""
    return [None if v is None else struct.unpack("<Q", struct.pack("<d", v))[0] for v in values]


def same_as(table, other_path, pq, pa):
    other = pq.read_table(other_path)
    print(f"  comparing with {other_path}: {other.num_rows} rows")
    check(table.schema.equals(other.schema, check_metadata=True),
          f"schema (names, types, metadata) equals that of {other_path}")
    check(table.num_rows == other.num_rows, f"row count equals that of {other_path}")
    if FAILURES:
        return
    compared = 0
    for name in table.schema.names:
        if name == "wall_time_s":
            continue
        a, b = table.column(name).to_pylist(), other.column(name).to_pylist()
        if table.schema.field(name).type == pa.float64():
            a, b = bits(a), bits(b)
        check(a == b, f"column {name} equal bit for bit")
        compared += 1
    print(f"  {compared} columns equal bit for bit (all but wall_time_s)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir", type=Path)
    ap.add_argument("--runs", type=int, help="expected number of rows (default: from study.json)")
    ap.add_argument("--histories", action="store_true", help="also check DIR/histories")
    ap.add_argument("--same-as", type=Path, metavar="DIR2",
                    help="also require DIR2/metrics.parquet to be equal except wall_time_s")
    ap.add_argument("--no-install", action="store_true", help="do not pip install")
    args = ap.parse_args()

    if args.no_install:
        import pyarrow  # noqa: F401
    else:
        ensure("pyarrow", required=True)
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    path = args.dir / "metrics.parquet"
    check(path.is_file(), f"{path} exists")
    if FAILURES:
        sys.exit(1)
    manifest = json.loads((args.dir / "study.json").read_text())
    expected = args.runs if args.runs is not None else manifest["runs"]
    axes = [a["path"] for a in manifest["study"]["axes"]]

    table = pq.read_table(path)
    schema = table.schema
    print(f"{path}: {table.num_rows} rows, {table.num_columns} columns, "
          f"compression {pq.ParquetFile(path).metadata.row_group(0).column(0).compression}")
    check(table.num_rows == expected, f"row count {table.num_rows} == {expected}")

    fixed = {
        "run_id": pa.string(),
        "plan_index": pa.uint64(),
        "status": pa.string(),
        "reason": pa.string(),
        "wall_time_s": pa.float64(),
        "engine_version": pa.string(),
        "params_json": pa.string(),
    }
    for name, typ in fixed.items():
        check(name in schema.names, f"column {name} present")
        if name in schema.names:
            check(schema.field(name).type == typ, f"column {name} is {typ}")
    for a in axes:
        check(a in schema.names, f"axis column {a} present")
        if a in schema.names:
            t = schema.field(a).type
            check(t in (pa.float64(), pa.uint64(), pa.string()), f"axis {a} type {t}")

    ids = table.column("run_id").to_pylist()
    check(len(set(ids)) == len(ids), "run ids unique")
    check(all(len(i) == 16 for i in ids), "run ids are 16 hex digits")
    idx = table.column("plan_index").to_pylist()
    check(idx == sorted(idx), "rows sorted by plan_index")
    check(set(table.column("status").to_pylist()) <= {"ok", "failed"}, "status is ok|failed")
    for p in table.column("params_json").to_pylist()[:5]:
        json.loads(p)

    metrics = [f for f in schema if (f.metadata or {}).get(b"role") == b"metric"]
    check(len(metrics) > 0, "some metric columns")
    for f in metrics:
        check(f.type == pa.float64(), f"metric {f.name} is float64")
        check(b"unit" in (f.metadata or {}), f"metric {f.name} has a unit")
    for name in ("contact_force_peak", "contact_force_dynamic_factor",
                 "contact_force_unloading_rate", "car_body_acc_rms", "rail_disp_at_mid_max"):
        check(name in schema.names, f"metric {name} present")
    unit = schema.field("contact_force_peak").metadata.get(b"unit") if "contact_force_peak" in schema.names else None
    check(unit == b"N", "contact_force_peak unit is N")

    ok = table.filter(pc.equal(table.column("status"), "ok"))
    for f in metrics:
        vals = ok.column(f.name).to_pylist()
        check(all(v is not None and math.isfinite(v) for v in vals),
              f"ok rows have finite {f.name}")
    failed = table.num_rows - ok.num_rows
    print(f"  {ok.num_rows} ok, {failed} failed; axes {axes}")
    if "contact_force_dynamic_factor" in schema.names and ok.num_rows:
        col = ok.column("contact_force_dynamic_factor")
        print(f"  contact_force_dynamic_factor: {pc.min(col).as_py():.4f} .. {pc.max(col).as_py():.4f}")

    duckdb = None if args.no_install else ensure("duckdb", required=False)
    if duckdb is not None:
        con = duckdb.connect()
        n, nid = con.execute(
            f"SELECT count(*), count(DISTINCT run_id) FROM read_parquet('{path}')").fetchone()
        check(n == expected and nid == expected, f"duckdb reads {n} rows, {nid} distinct ids")
        print(f"  duckdb: {n} rows")

    if args.histories:
        hist = args.dir / "histories"
        ds = pq.ParquetDataset(hist, partitioning="hive")
        ht = ds.read()
        check("run_id" in ht.schema.names, "histories keyed by run_id")
        check("time_s" in ht.schema.names, "histories have time_s")
        n_ok = len(set(ht.column("run_id").to_pylist()))
        check(n_ok == ok.num_rows, f"histories for every ok run ({n_ok} == {ok.num_rows})")
        print(f"  histories: {ht.num_rows} samples of {n_ok} runs")

    if args.same_as is not None:
        same_as(table, args.same_as / "metrics.parquet", pq, pa)

    if FAILURES:
        print(f"check_parquet: {len(FAILURES)} check(s) failed")
        sys.exit(1)
    print("check_parquet: ok")


if __name__ == "__main__":
    main()
