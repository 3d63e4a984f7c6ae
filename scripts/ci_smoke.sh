#!/usr/bin/env bash
# End-to-end smoke test: plan and run the bundled smoke study with histories, then read the
# Parquet it wrote with pyarrow and DuckDB (installed by the check script with pip).
set -euo pipefail
cd "$(dirname "$0")/.."
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
cargo run --release --quiet -- plan studies/smoke.json
cargo run --release --quiet -- run studies/smoke.json --out "$out/smoke" --histories
python3 scripts/check_parquet.py "$out/smoke" --histories
