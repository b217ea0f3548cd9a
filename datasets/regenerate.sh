#!/bin/sh
# Regenerates every trace of datasets/ byte for byte (the dataset card is README.md).
# Run from anywhere: sh datasets/regenerate.sh
# tests/datasets.rs replays every `cargo run --release -- synth` line of this file in
# process and fails if any byte of a committed trace differs.
set -eu
cd "$(dirname "$0")/.."
cargo build --release

# Rig A: exact model; default sensors.
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/speed_u030.toml --seed 101 --out datasets/A/speed_u030.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/speed_u060.toml --seed 102 --out datasets/A/speed_u060.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/speed_u100.toml --seed 103 --out datasets/A/speed_u100.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/position_1.toml --seed 104 --out datasets/A/position_1.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/position_2.toml --seed 105 --out datasets/A/position_2.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/retract_u060.toml --seed 106 --out datasets/A/retract_u060.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/sequence_steps.toml --drop p_h1,p_h2,p_p1,p_p2 --seed 107 --out datasets/A/sequence_no_pressures.csv
cargo run --release -- synth --rig datasets/rigs/A.toml --rig-name A --experiment datasets/experiments/valve_switch.toml --seed 108 --out datasets/A/valve_switch.csv

# Rig B: exact model with Coulomb friction; default sensors.
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/speed_u030.toml --seed 201 --out datasets/B/speed_u030.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/speed_u060.toml --seed 202 --out datasets/B/speed_u060.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/speed_u100.toml --seed 203 --out datasets/B/speed_u100.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/position_1.toml --seed 204 --out datasets/B/position_1.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/position_2.toml --drop p_p1,p_p2 --seed 205 --out datasets/B/position_2_no_pneumatic.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/retract_u060.toml --seed 206 --out datasets/B/retract_u060.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/sequence_steps.toml --drop p_h1,p_h2,p_p1,p_p2 --seed 207 --out datasets/B/sequence_no_pressures.csv
cargo run --release -- synth --rig datasets/rigs/B.toml --rig-name B --experiment datasets/experiments/valve_switch.toml --seed 208 --out datasets/B/valve_switch.csv

# Rig C: entrained air 0.1 %, first-order spool lag 4 ms (rig parameters); default sensors.
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/speed_u030.toml --seed 301 --out datasets/C/speed_u030.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/speed_u060.toml --seed 302 --out datasets/C/speed_u060.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/speed_u100.toml --seed 303 --out datasets/C/speed_u100.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/position_1.toml --seed 304 --out datasets/C/position_1.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/position_2.toml --seed 305 --out datasets/C/position_2.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/retract_u060.toml --seed 306 --out datasets/C/retract_u060.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/sequence_steps.toml --drop p_h1,p_h2,p_p1,p_p2 --seed 307 --out datasets/C/sequence_no_pressures.csv
cargo run --release -- synth --rig datasets/rigs/C.toml --rig-name C --experiment datasets/experiments/valve_switch.toml --seed 308 --out datasets/C/valve_switch.csv

# Rig D: second-order spool, entrained air 0.15 %, sensor delay 2 ms, Coulomb friction (rig parameters); default sensors.
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/speed_u030.toml --seed 401 --out datasets/D/speed_u030.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/speed_u060.toml --seed 402 --out datasets/D/speed_u060.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/speed_u100.toml --seed 403 --out datasets/D/speed_u100.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/position_1.toml --seed 404 --out datasets/D/position_1.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/position_2.toml --seed 405 --out datasets/D/position_2.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/retract_u060.toml --seed 406 --out datasets/D/retract_u060.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/sequence_steps.toml --drop p_h1,p_h2,p_p1,p_p2 --seed 407 --out datasets/D/sequence_no_pressures.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/valve_switch.toml --seed 408 --out datasets/D/valve_switch.csv
cargo run --release -- synth --rig datasets/rigs/D.toml --rig-name D --experiment datasets/experiments/throttle_steps.toml --seed 409 --out datasets/D/throttle_steps.csv

# Rig E: a worn, warm rig (3 % spool overlap, a supply drooping 0.25 bar at choked flow, a leaky lock, Coulomb friction), six runs of one morning with the oil warming from 24 to 32 °C (each run's temperature in its header); the fastest speed run also logs its supply pressure (p_s_pa); default sensors.
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/speed_u030.toml --oil-temp 24.0 --seed 601 --out datasets/E/speed_u030.csv
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/speed_u060.toml --oil-temp 25.6 --seed 602 --out datasets/E/speed_u060.csv
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/speed_u100.toml --oil-temp 27.2 --log-supply --seed 603 --out datasets/E/speed_u100.csv
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/retract_u060.toml --oil-temp 28.8 --seed 604 --out datasets/E/retract_u060.csv
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/valve_switch.toml --oil-temp 30.4 --seed 605 --out datasets/E/valve_switch.csv
cargo run --release -- synth --rig datasets/rigs/E.toml --rig-name E --experiment datasets/experiments/position_hold.toml --oil-temp 32.0 --seed 606 --out datasets/E/position_hold.csv
