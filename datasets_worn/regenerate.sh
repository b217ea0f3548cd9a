#!/bin/sh
# Regenerates the worn, warm rig E of datasets_worn/ byte for byte (the dataset card is
# README.md): six runs of one morning, the oil warming from 24 to 32 °C, each run's
# temperature in its header. It lies outside datasets/ so that the main job
# (`calibrate datasets ...`) does not find it and fits/ does not change.
# tests/worn_rig.rs replays every `cargo run --release -- synth` line of this file in
# process and fails if any byte of a committed trace differs.
# Run from anywhere: sh datasets_worn/regenerate.sh
set -eu
cd "$(dirname "$0")/.."
cargo build --release

cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets/experiments/speed_u030.toml --oil-temp 24.0 --seed 601 --out datasets_worn/E/speed_u030.csv
cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets/experiments/speed_u060.toml --oil-temp 25.6 --seed 602 --out datasets_worn/E/speed_u060.csv
cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets/experiments/speed_u100.toml --oil-temp 27.2 --seed 603 --out datasets_worn/E/speed_u100.csv
cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets/experiments/retract_u060.toml --oil-temp 28.8 --seed 604 --out datasets_worn/E/retract_u060.csv
cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets/experiments/valve_switch.toml --oil-temp 30.4 --seed 605 --out datasets_worn/E/valve_switch.csv
cargo run --release -- synth --rig datasets_worn/E.toml --rig-name E --experiment datasets_worn/position_hold.toml --oil-temp 32.0 --seed 606 --out datasets_worn/E/position_hold.csv
