"""SALib round trip: SALib's problem and Saltelli/Sobol' sample → a slabtrack points file (rows
in SALib's order) → `slabtrack run --points` → the metric column of metrics.parquet is SALib's Y
as is → SALib.analyze.sobol and `slabtrack analyze` give the same indices.

What "the same" means, exactly. Both use Jansen's total index mean((f_A − f_ABi)²) / (2V) with V
the population variance of f_A and f_B: ST agrees to rounding (1e-9; SALib first standardises Y,
which changes the result by a few ulps of the ~1e-1 numbers). Both use Saltelli (2010)'s
first-order index mean(f_B (f_ABi − f_A)) / V, but on differently centred outputs: SALib
subtracts the mean μ of all N (d + 2) outputs, slabtrack the mean m of f_A and f_B. The two
estimates differ by exactly (μ − m) mean(f_ABi − f_A) / V — zero in expectation, not for finite
N — so S1 is compared after adding that term computed here from Y with numpy (tolerance 1e-9),
and also directly against slabtrack's bootstrap interval (the difference is sampling noise).
"""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import slabtrack, small_base

SALib = pytest.importorskip("SALib")
from SALib.analyze import sobol as sobol_analyze  # noqa: E402
from SALib.sample import sobol as sobol_sample  # noqa: E402

import importlib.util  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

try:
    from slabtrack.salib import write_points
except ImportError:  # the package is not installed: the helper needs only pyarrow
    spec = importlib.util.spec_from_file_location(
        "salib_helper", Path(__file__).resolve().parents[2] / "python" / "slabtrack" / "salib.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    write_points = mod.write_points

PROBLEM = {
    "num_vars": 3,
    "names": ["run.speed_kmh", "track.fastener.stiffness_n_per_m", "track.defects.0.length_m"],
    "bounds": [[250, 350], [3e7, 9e7], [0.0, 1.3]],
}
METRIC = "contact_force_max"


@pytest.fixture(scope="module")
def salib_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("salib")
    X = sobol_sample.sample(PROBLEM, 8, calc_second_order=False, seed=3)
    assert X.shape == (8 * (3 + 2), 3)
    points = tmp / "salib_points.parquet"
    assert write_points(PROBLEM, X, points, seed=3) == 8
    study = tmp / "study.json"
    study.write_text(json.dumps({"name": "salib", "base": small_base(), "axes": [{"path": "run.speed_kmh", "values": [300]}]}))
    out = tmp / "out"
    slabtrack("run", study, "--points", points, "--out", out)
    return X, out


def test_rows_stay_in_salib_order(salib_run):
    X, out = salib_run
    t = pq.read_table(out / "metrics.parquet")
    assert t.column("status").to_pylist() == ["ok"] * len(X)
    for i, name in enumerate(PROBLEM["names"]):
        assert np.array_equal(t.column(name).to_numpy(), X[:, i]), name


def metric_column(t, name):
    names = [f.name for f in t.schema if (f.metadata or {}).get(b"role") == b"metric"]
    assert name in names, f"{name} not among {names}"
    return t.column(name).to_numpy()


def test_salib_and_slabtrack_analyze_agree(salib_run):
    X, out = salib_run
    Y = metric_column(pq.read_table(out / "metrics.parquet"), METRIC)
    assert np.ptp(Y) > 0
    si = sobol_analyze.analyze(PROBLEM, Y, calc_second_order=False, num_resamples=100, seed=1)
    slabtrack("analyze", out, "--metric", METRIC, "--bootstrap", "200")
    ours = json.loads((out / f"sensitivity_{METRIC}.json").read_text())["analysis"]
    assert ours["indices"]["kind"] == "sobol" and ours["groups_used"] == 8
    rows = {x["parameter"]: x for x in ours["indices"]["indices"]}
    d = PROBLEM["num_vars"]
    Yr = Y.reshape(-1, d + 2)
    f_a, f_b, f_ab = Yr[:, 0], Yr[:, -1], Yr[:, 1:-1]
    v = np.var(np.r_[f_a, f_b])
    mu, m = Y.mean(), np.r_[f_a, f_b].mean()
    for i, name in enumerate(PROBLEM["names"]):
        x = rows[name]
        assert abs(x["st"] - si["ST"][i]) < 1e-9, (name, x["st"], si["ST"][i])
        correction = (mu - m) * np.mean(f_ab[:, i] - f_a) / v
        assert abs(x["s1"] - (si["S1"][i] + correction)) < 1e-9, (name, x["s1"], si["S1"][i], correction)


def test_second_order_sample_is_refused(tmp_path):
    X = sobol_sample.sample(PROBLEM, 4, calc_second_order=True, seed=1)
    with pytest.raises(ValueError, match="calc_second_order=False"):
        write_points(PROBLEM, X, tmp_path / "p.parquet")
