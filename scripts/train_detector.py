#!/usr/bin/env python3
"""Proof that a `slabtrack dataset` table is usable: loads DIR/onboard and DIR/wayside as Hive
datasets, splits by irregularity seed (the highest third of the seeds is held out), trains two
classifiers on the feature columns to predict `defect_present` and prints their test accuracy
next to the majority-class baseline: a logistic regression on standardised features (linear)
and scikit-learn's histogram gradient boosting (non-linear, fixed random_state), on the same
split. Not a detector to tune: a check that the table loads, splits and learns, and how much a
non-linear model finds that a linear one misses.

usage: python3 scripts/train_detector.py DIR [--no-install]

Installs pyarrow, pandas and scikit-learn (>= 1.0 for HistGradientBoostingClassifier) with pip
(--quiet, --user fallback) unless they import already.
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path

PACKAGES = [("pyarrow", "pyarrow"), ("pandas", "pandas"), ("sklearn", "scikit-learn")]


def ensure(module, package, install):
    try:
        return __import__(module)
    except ImportError:
        if not install:
            sys.exit(f"train_detector: {package} is not installed (drop --no-install)")
    env = dict(os.environ, PIP_ROOT_USER_ACTION="ignore", PIP_DISABLE_PIP_VERSION_CHECK="1")
    for extra in ([], ["--user"], ["--break-system-packages"]):
        cmd = [sys.executable, "-m", "pip", "install", "--quiet", *extra, package]
        if subprocess.run(cmd, stdout=subprocess.DEVNULL, env=env).returncode == 0:
            break
    try:
        return __import__(module)
    except ImportError:
        sys.exit(f"train_detector: cannot install {package} with pip")


def load(table_dir):
    """The table as a pandas frame, and its feature columns (field metadata role = feature)."""
    import pyarrow.dataset as pads

    data = pads.dataset(str(table_dir), format="parquet", partitioning="hive")
    # Partition keys (speed_kmh, seed) are read from the directories; the same values are in
    # the files as `run.speed_kmh`, `irregularity.seed`, which the split uses.
    features = [
        f.name
        for f in data.schema
        if f.metadata and f.metadata.get(b"role") == b"feature" and not f.name.endswith("_samples")
    ]
    return data, data.to_table().to_pandas(), features


def models():
    """The classifiers compared, by name; each fitted on the same training rows."""
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    return {
        "logistic regression": make_pipeline(StandardScaler(), LogisticRegression(max_iter=5000)),
        "gradient boosting": HistGradientBoostingClassifier(random_state=0),
    }


def train(name, table_dir):
    """Fits every classifier of `models()` on the training seeds; their test accuracies."""
    data, df, features = load(table_dir)
    seeds = sorted(df["irregularity.seed"].unique())
    held = seeds[len(seeds) - max(1, len(seeds) // 3):]
    test = df["irregularity.seed"].isin(held)
    x = df[features].fillna(0.0).to_numpy()
    y = df["defect_present"].to_numpy()
    majority = max(y[test].mean(), 1 - y[test].mean())
    print(
        f"{name}: {len(df)} windows ({y.mean():.1%} with a defect), {len(features)} features; "
        f"train seeds {[int(s) for s in seeds if s not in held]}, test seeds {[int(s) for s in held]}"
    )
    scores = {}
    for label, model in models().items():
        model.fit(x[~test], y[~test])
        pred = model.predict(x[test])
        scores[label] = (pred == y[test]).mean()
        print(f"{name}: {label} test accuracy {scores[label]:.3f} (majority class {majority:.3f})")
        for speed in sorted(df["run.speed_kmh"].unique()):
            at = (df["run.speed_kmh"] == speed)[test].to_numpy()
            print(f"{name}:   {speed:g} km/h: {(pred[at] == y[test][at]).mean():.3f}")
    # One speed at a time, as a reader filtering on the partition key would.
    import pyarrow.dataset as pads

    one = data.to_table(filter=pads.field("speed_kmh") == int(df["run.speed_kmh"].iloc[0]))
    print(f"{name}: partition speed_kmh={df['run.speed_kmh'].iloc[0]:g} alone: {one.num_rows} rows")
    return scores


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="output directory of `slabtrack dataset`")
    ap.add_argument("--no-install", action="store_true", help="do not pip-install missing packages")
    args = ap.parse_args()
    for module, package in PACKAGES:
        ensure(module, package, not args.no_install)
    tables = [t for t in ("onboard", "wayside") if (args.dir / t).is_dir()]
    if not tables:
        sys.exit(f"train_detector: no onboard/ or wayside/ table in {args.dir}")
    for t in tables:
        train(t, args.dir / t)


if __name__ == "__main__":
    main()
