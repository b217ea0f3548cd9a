#!/usr/bin/env bash
# The Python package, the FMU and the PLC/C exports, tested from Python with
# third-party tools (pytest, FMPy, blark, gcc). Installs what it needs itself; called by
# one line of .ci/run after `cargo test --release`, so the workspace members below reuse
# the root target/ (only pyo3/numpy and the two member crates are compiled here).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m pip install --quiet --disable-pip-version-check \
    "maturin==1.16.0" numpy pytest "fmpy==0.3.32" "blark==0.8.3" matplotlib
command -v gcc >/dev/null || { apt-get update -qq && apt-get install -y -qq gcc; }
# The CLI the tests compare against, and the FMU library `pneuhyd export fmu` packs.
cargo build --release -p pneuhyd -p pneuhyd-fmu
# README: the install command (maturin is the build backend).
python3 -m pip install --quiet --disable-pip-version-check --no-build-isolation ./python
python3 -m pytest -q python/tests
# The notebook-style example runs as a script (headless matplotlib).
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
MPLBACKEND=Agg python3 python/examples/fit_dataset_a.py >"$out/example.log"
mv fit_dataset_a.png "$out/"
tail -n 1 "$out/example.log"
