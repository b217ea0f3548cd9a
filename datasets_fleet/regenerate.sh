#!/bin/sh
# Regenerates the small fleet of datasets_fleet/ byte for byte (12 rigs x 4 traces, the
# dataset card is README.md). It lies outside datasets/ so that the main job
# (`calibrate datasets ...`) does not find it and fits/ does not change.
# Run from anywhere: sh datasets_fleet/regenerate.sh
set -eu
cd "$(dirname "$0")/.."
cargo build --release
E=datasets/experiments
./target/release/pneuhyd synth --fleet 12 --seed 12 \
    --spread c_eta=0.1,e_oil=0.2,v_h0=0.05,air_fraction=0.15 --set air_fraction=1e-3 \
    --defect 4:air_fraction*10 --defect 9:g_leak=2e-13 --defect 11:c_eta*3 \
    --experiment $E/speed_u060.toml --experiment $E/position_1.toml \
    --experiment $E/retract_u060.toml --experiment $E/valve_switch.toml \
    --out datasets_fleet/line1
