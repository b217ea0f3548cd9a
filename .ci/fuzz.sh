#!/usr/bin/env bash
# Issue 15, acceptance 2: the fuzz harnesses of tests/fuzz.rs for a bounded number of
# cases per target (FUZZ_CASES, default 300: about a minute on 2 cores; at most 5 min),
# on top of the 24 per target that `cargo test` runs. A failure prints the shrunk input.
set -uo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
PNEUHYD_FUZZ_CASES=${FUZZ_CASES:-300} timeout 300 \
    cargo test --release --test integration fuzz:: -- --nocapture >"$log" 2>&1
status=$?
grep -E '^fuzz |^test result' "$log"
[ "$status" -eq 0 ] || { cat "$log"; echo "fuzz.sh: failed (status $status)"; }
exit "$status"
