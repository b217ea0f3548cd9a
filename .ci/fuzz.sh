#!/usr/bin/env bash
# The fuzz harnesses of tests/fuzz.rs for a bounded number of
# cases per target (FUZZ_CASES, default 300: about a minute on 2 cores; at most 5 min),
# on top of the 24 per target that `cargo test` runs. A failure prints the shrunk input.
# The targets: traces, experiments, profiles, rigs, FIT.json (design and plan), batch
# records, the binary DAQ readers (TDMS, MDF4, MAT, with binary mutations), calibrate
# job files, check's DESIGN.toml and the designs of export st/c. The DAQ target runs under an address-space limit
# (prlimit, inherited by every run of the binary), so a reader that allocates past its
# budget before refusing a file aborts and fails the property.
set -uo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
cargo test --release --test integration --no-run >"$log" 2>&1 || { cat "$log"; exit 1; }
PNEUHYD_FUZZ_CASES=${FUZZ_CASES:-300} timeout 300 \
    cargo test --release --test integration fuzz:: -- --nocapture --skip fuzz_daq >"$log" 2>&1
status=$?
# 1.5 GB of address space: the readers' budget (docs/limits.md) plus the process itself.
PNEUHYD_FUZZ_CASES=${FUZZ_CASES:-300} prlimit --as=$((1536 << 20)) timeout 300 \
    cargo test --release --test integration fuzz::fuzz_daq -- --nocapture >>"$log" 2>&1
daq=$?
[ "$daq" -eq 0 ] || status=$daq
grep -E '^fuzz |^test result' "$log"
[ "$status" -eq 0 ] || { cat "$log"; echo "fuzz.sh: failed (status $status)"; }
exit "$status"
