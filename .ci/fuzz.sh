#!/usr/bin/env bash
# Issue 15, acceptance 2: the fuzz harnesses of tests/fuzz.rs for a bounded number of
# cases per target (FUZZ_CASES, default 300: about a minute on 2 cores), on top of the
# 24 per target that `cargo test` runs. Any failure prints the shrunk input.
set -euo pipefail
cd "$(dirname "$0")/.."
cases=${FUZZ_CASES:-300}
PNEUHYD_FUZZ_CASES=$cases timeout 300 cargo test --release --test fuzz -- --nocapture 2>&1 |
    grep -E '^(fuzz |test |thread|test result)|panicked|property' || true
# grep's status is not the test's: run the verdict from the test binary's status.
test "${PIPESTATUS[0]}" -eq 0
