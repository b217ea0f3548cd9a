#!/bin/sh
# One law for the 40-rig acceptance fleet, checked on 200 fresh rigs of the TRUE
# population (docs/fleet.md, "One law for the fleet"; figures in BENCHMARKS.md).
# The fleet: 40 rigs x 4 traces, log-normal spreads (sd of ln) of 0.1 on c_eta, 0.2 on
# e_oil, 0.05 on v_h0, 0.15 on air_fraction and 0.2 on the spool lag and the sensor
# delay (around 4 ms and 2 ms), three planted rigs (air x10, a leak, c_eta x2).
# Then: calibrate --population, design --fleet on its population.json, and the law run
# on 200 rigs that synth draws from the spreads the fleet was drawn with (no defects,
# another seed) beside the law designed for the centre rig alone.
# Run from anywhere: sh datasets_fleet/fleet_law.sh [SEED] [WORKDIR]
set -eu
cd "$(dirname "$0")/.."
seed=${1:-40}
work=${2:-/tmp/pneuhyd-fleet-law-$seed}
cargo build --release
B=./target/release/pneuhyd
E=datasets/experiments
SPREAD=c_eta=0.1,e_oil=0.2,v_h0=0.05,air_fraction=0.15,spool_tau=0.2,sensor_delay=0.2
BASE="--set air_fraction=1e-3 --set spool_tau=4e-3 --set sensor_delay=2e-3"
rm -rf "$work"
$B synth --fleet 40 --seed "$seed" --spread $SPREAD $BASE \
    --defect 3:air_fraction*10 --defect 17:g_leak=2e-13 --defect 29:c_eta*2 \
    --experiment $E/speed_u060.toml --experiment $E/position_1.toml \
    --experiment $E/retract_u060.toml --experiment $E/valve_switch.toml \
    --out "$work/traces"
$B synth --fleet 200 --seed $((seed + 1000)) --spread $SPREAD $BASE --out "$work/fresh"
start=$(date +%s.%N)
$B calibrate "$work/traces" --free c_eta,e_oil,v_h0,air_fraction,g_leak,spool_tau,sensor_delay \
    $BASE --population --out "$work/out" | grep -v '^group' || true
echo "calibrate --population: $(echo "$(date +%s.%N) - $start" | bc) s wall"
$B design --fleet "$work/out/population.json" --y0 0.02 --y-op 0.13 --tol 5e-5 --t-c 0.03 \
    --horizon 3 --monte-carlo 200 --check-rigs "$work/fresh" --out "$work/law.toml"
