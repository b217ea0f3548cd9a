#!/bin/sh
# The 40-rig acceptance fleet of docs/fleet.md: 40 rigs x 4 traces, log-normal spreads of
# 5-20 % on c_eta, e_oil, v_h0 and air_fraction, three planted rigs (air x10, a leak,
# c_eta x2); synth, `calibrate --population`, and the figures BENCHMARKS.md quotes (the
# population against the truth file, the flags, the wall time). One seed per argument.
# Run from anywhere: sh datasets_fleet/bench40.sh 40 41 42
set -eu
cd "$(dirname "$0")/.."
for seed in "${@:-40}"; do
    FLEET_SEED=$seed cargo test --release --test integration fleet::forty_rigs_end_to_end -- --ignored --nocapture 2>&1 \
        | grep -E '^(seed|batch|c_eta|e_oil|v_h0|air_fraction|flagged|  R|test )'
done
