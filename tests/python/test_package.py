"""The Python package against the command line, bit for bit: `simulate` returns the histories
and metrics `slabtrack simulate` writes, `run_study` the same metrics.parquet as `slabtrack run`
(every column but the wall time, floats compared as bit patterns) with the same resume
semantics, `load` the table with its units, errors the same messages; the GIL is released
while the engine runs (another Python thread keeps running meanwhile).
"""

import json
import threading
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import slabtrack as cli
from conftest import small_base

st = pytest.importorskip("slabtrack", reason="the Python package is not installed (pip install .)")


def bits(a):
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def run_dict(speed=300):
    base = small_base()
    base["run"]["speed_kmh"] = speed
    return base


def test_simulate_matches_the_cli_bit_for_bit(tmp_path):
    run = tmp_path / "run.json"
    run.write_text(json.dumps(run_dict()))
    cli("simulate", run, "--out", tmp_path / "cli")
    table = pq.read_table(tmp_path / "cli" / "histories.parquet")
    df = st.simulate(run_dict())
    assert list(df.columns) == table.column_names
    for name in table.column_names:
        assert np.array_equal(bits(df[name]), bits(table.column(name).to_numpy())), name
    units = {f.name: f.metadata[b"unit"].decode() for f in table.schema}
    assert df.attrs["units"] == units
    assert df.attrs["units"]["contact_force"] == "N" and df.attrs["units"]["time_s"] == "s"
    doc = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    assert df.attrs["metrics"].keys() == doc["metrics"].keys()
    for k, v in doc["metrics"].items():
        assert bits(df.attrs["metrics"][k]) == bits(v), k
    assert df.attrs["params"] == doc["params"]
    arrays, attrs = st.simulate(run, as_frame=False)
    assert np.array_equal(bits(arrays["contact_force"]), bits(df["contact_force"]))


def test_errors_carry_the_cli_message(tmp_path):
    bad = run_dict()
    bad["run"]["speed_kmh"] = -5
    run = tmp_path / "bad.json"
    run.write_text(json.dumps(bad))
    p = cli("simulate", run, "--out", tmp_path / "o", check=False)
    assert p.returncode == 2
    line = [l for l in p.stderr.splitlines() if l.startswith("error: ")][0]
    with pytest.raises(st.SlabtrackError) as e:
        st.simulate(run)
    assert str(e.value) == line.removeprefix("error: ")
    with pytest.raises(st.SlabtrackError, match="speed_kmh"):
        st.simulate(bad)
    with pytest.raises(st.SlabtrackError, match="no_such.json"):
        st.run_study(tmp_path / "no_such.json", tmp_path / "o2")


def study_file(tmp_path):
    path = tmp_path / "study.json"
    path.write_text(
        json.dumps(
            {
                "name": "py",
                "base": small_base(),
                "axes": [{"path": "run.speed_kmh", "values": [250, 300, 350]}],
            }
        )
    )
    return path


def test_run_study_matches_the_cli_and_resumes(tmp_path):
    study = study_file(tmp_path)
    cli("run", study, "--out", tmp_path / "cli", "-j", "2")
    s = st.run_study(study, tmp_path / "py", jobs=2)
    assert (s["total"], s["ran"], s["ok"], s["failed"]) == (3, 3, 3, 0)
    a = pq.read_table(tmp_path / "cli" / "metrics.parquet")
    b = pq.read_table(tmp_path / "py" / "metrics.parquet")
    assert a.schema.equals(b.schema, check_metadata=True)
    for name in a.column_names:
        if name == "wall_time_s":
            continue
        x, y = a.column(name).to_pylist(), b.column(name).to_pylist()
        if a.schema.field(name).type == "double":
            x, y = [bits(v) if v is not None else None for v in x], [bits(v) if v is not None else None for v in y]
        assert x == y, name
    again = st.run_study(study, tmp_path / "py", jobs=1)
    assert (again["ran"], again["skipped"], again["unchanged"]) == (0, 3, True)

    df = st.load(tmp_path / "py")
    assert len(df) == 3 and list(df["run.speed_kmh"]) == [250.0, 300.0, 350.0]
    assert df.attrs["units"]["run.speed_kmh"] == "km/h" and df.attrs["study"] == "py"
    with pytest.raises(st.SlabtrackError, match="metrics.parquet"):
        st.load(tmp_path / "nothing")


def test_the_gil_is_released_while_running():
    """Counts this thread's ticks while another thread is inside one simulation (the paper
    preset, about 0.3 s). With the GIL held this thread could not run at all meanwhile (at
    most the tick already under way); released, it ticks about every millisecond, and even
    on a loaded machine (a tick taking 10 ms) well over 10 times."""
    inside = threading.Event()
    done = threading.Event()

    def work():
        inside.set()
        st.simulate({"preset": "paper"})
        done.set()

    t = threading.Thread(target=work)
    t.start()
    inside.wait()
    ticks, t0 = 0, time.perf_counter()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    elapsed = time.perf_counter() - t0
    t.join()
    assert elapsed > 0.05 and ticks >= 10, (ticks, elapsed)


def test_simulate_checks_the_default_budget_unless_allow_large(tmp_path):
    # Cheap to plan, large by estimate: Δt = 5e-8 s on the tiny track gives 960 001 steps and,
    # with the discrete mortar, 7.2e6 mortar points (the unit is v·Δt), about 3e13 operations:
    # above the default budget of 1e13, below the hard one of 1e14. Its irregularity file does not exist, and the engine
    # reads it first thing in the preparation, so a run that passes the budget check fails
    # there at once instead of running anything big.
    big = run_dict()
    big["irregularity"] = {"source": "csv", "csv_path": str(tmp_path / "no_profile.csv")}
    big["run"]["dt_s"] = 5e-8
    big["track"]["mortar"] = {"model": "discrete"}
    run = tmp_path / "big.json"
    run.write_text(json.dumps(big))
    refused = cli("simulate", run, "--out", tmp_path / "o", check=False)
    assert refused.returncode == 2
    line = [l for l in refused.stderr.splitlines() if l.startswith("error: ")][0]
    assert "above the budget of 2.0 GiB and 1.000e13 operations" in line, line
    with pytest.raises(st.SlabtrackError) as e:
        st.simulate(run)
    # The command line's text, and the refusal comes before the preparation (no file error).
    assert str(e.value) == line.removeprefix("error: ")
    assert "no_profile.csv" not in str(e.value)
    with pytest.raises(st.SlabtrackError) as e:
        st.simulate(run, allow_large=True)
    # Accepted by the budget: it got as far as reading the irregularity file, as the command
    # line with --allow-large does.
    accepted = cli("simulate", run, "--out", tmp_path / "o", "--allow-large", check=False)
    line = [l for l in accepted.stderr.splitlines() if l.startswith("error: ")][0]
    assert "no_profile.csv" in str(e.value) and "budget" not in str(e.value), str(e.value)
    assert str(e.value) == line.removeprefix("error: ")
