"""Shared fixtures of the Python-side tests: the CLI binary, a tiny study and a runner.

The binary is `$SLABTRACK_BIN`, else `target/release/slabtrack` of this repository (build it
with `cargo build --release`). Every run here is a 30 m track with few modes (~0.1 s a run).
"""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def binary():
    path = Path(os.environ.get("SLABTRACK_BIN", ROOT / "target" / "release" / "slabtrack"))
    if not path.exists():
        pytest.skip(f"{path} not built: run `cargo build --release` first")
    return path


def small_base():
    """The base run of the Rust tests' tiny studies (tests/study_support)."""
    return {
        "preset": "paper",
        "track": {"length_m": 30, "defects": [{"start_m": 14.5, "length_m": 1.0}]},
        "irregularity": {"source": "none"},
        "run": {
            "end_front_wheel_m": 25,
            "window_front_wheel_m": [21.5, 25],
            "modes": {"rail": 40, "slab": 4, "support": 40},
        },
    }


@pytest.fixture
def bin_path():
    return binary()


@pytest.fixture
def tiny_study(tmp_path):
    """A grid study over two speeds; `run --points` replaces its axes by a file's points."""
    path = tmp_path / "tiny.json"
    study = {
        "name": "tiny",
        "base": small_base(),
        "axes": [{"path": "run.speed_kmh", "values": [250, 350]}],
    }
    path.write_text(json.dumps(study))
    return path


def slabtrack(*args, check=True):
    """Runs the CLI; returns the completed process (stdout and stderr as text)."""
    p = subprocess.run([str(binary()), *map(str, args)], capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"slabtrack {' '.join(map(str, args))} failed:\n{p.stderr}")
    return p
