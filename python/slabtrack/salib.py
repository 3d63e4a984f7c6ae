"""SALib round trip: a SALib problem and Saltelli/Sobol' sample → a slabtrack points file whose
rows stay in SALib's order, so that after ``slabtrack run --points`` (or ``run_study(...,
points=...)``) a metric column of ``metrics.parquet`` is SALib's ``Y`` as is, and both
``SALib.analyze.sobol.analyze(problem, Y, calc_second_order=False)`` and ``slabtrack analyze``
apply.

Needs only pyarrow (not the compiled engine), so it also works next to the command line.
"""

import json

import pyarrow as pa
import pyarrow.parquet as pq


def saltelli_labels(n, d):
    """The design labels of SALib's sample order without second-order rows: for each base row
    j, ``A``, ``AB1`` … ``ABd`` (parameter i taken from B), then ``B``."""
    blocks, index = [], []
    for j in range(n):
        for b in ["A", *(f"AB{i + 1}" for i in range(d)), "B"]:
            blocks.append(b)
            index.append(j)
    return blocks, index


def write_points(problem, X, path, seed=0):
    """Writes SALib's sample ``X`` (from ``SALib.sample.sobol.sample(problem, N,
    calc_second_order=False)`` or ``saltelli.sample``, shape ``(N (d + 2), d)``) as a slabtrack
    points file: one column per ``problem["names"]`` (each a dotted slabtrack field path, such
    as ``run.speed_kmh``), the ``design_block``, ``design_index``, ``design_step`` columns and
    the ``design`` metadata that ``slabtrack analyze`` needs (uniform distributions on
    ``problem["bounds"]``; ``seed`` is recorded only). Returns N.

    A sample with second-order rows (``calc_second_order=True``, ``N (2d + 2)`` rows) is
    refused: slabtrack estimates first-order and total indices only.
    """
    names = list(problem["names"])
    d = len(names)
    if problem.get("groups"):
        raise ValueError("SALib groups are not supported: give one name per parameter")
    rows = len(X)
    if rows % (d + 2) != 0:
        hint = " (it looks like calc_second_order=True)" if rows % (2 * d + 2) == 0 else ""
        raise ValueError(
            f"{rows} rows are not N (d + 2) = N × {d + 2}{hint}: sample with "
            f"calc_second_order=False"
        )
    n = rows // (d + 2)
    bounds = problem.get("bounds")
    dists = problem.get("dists") or ["unif"] * d
    if any(dist != "unif" for dist in dists):
        raise ValueError("only uniform ('unif') SALib distributions map to slabtrack's design")
    blocks, index = saltelli_labels(n, d)
    columns = {name: pa.array([float(x[i]) for x in X], pa.float64()) for i, name in enumerate(names)}
    columns["design_block"] = pa.array(blocks, pa.string())
    columns["design_index"] = pa.array(index, pa.uint64())
    columns["design_step"] = pa.array([0] * rows, pa.uint64())
    design = {
        "method": "saltelli",
        "samples": n,
        "seed": int(seed),
        "base": "sobol",
        "parameters": [
            {"path": name, "distribution": "uniform", "low": float(lo), "high": float(hi)}
            for name, (lo, hi) in zip(names, bounds)
        ],
    }
    table = pa.table(columns).replace_schema_metadata({"design": json.dumps(design)})
    pq.write_table(table, path)
    return n
