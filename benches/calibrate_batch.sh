#!/usr/bin/env bash
# Times `pneuhyd calibrate` on a generated batch (BENCHMARKS.md, "Batch calibration"): N traces (default
# 100) of 3 s at 1 kHz in N/5 rigs of 5 traces each, fitted on JOBS threads (default 2).
#
#   benches/calibrate_batch.sh [N] [JOBS]
#
# The traces come from the rig emulator `pneuhyd synth` (S1 speed and S2 positioning laws,
# default sensor noise, offsets and quantisation; rigs that differ in c_eta and e_oil).
# The wall time printed by calibrate is the figure for BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-100}
jobs=${2:-2}
cargo build --release --quiet
bin=target/release/pneuhyd
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/data"
for ((i = 0; i < n; i++)); do
  rig=$((i / 5))
  law=s1_speed
  [ $((i % 2)) -eq 1 ] && law=s2_positioning
  c_eta=$((280 + 4 * rig))
  "$bin" synth --experiment "examples/experiments/$law.toml" --seed "$((1000 + i))" \
    --rig-name "R$(printf %02d "$rig")" --out "$work/data/trace$(printf %03d "$i").csv" \
    --set "c_eta=$c_eta" --set "e_oil=$((650 + 5 * rig))e6"
done
echo "generated $n traces in $(( (n + 4) / 5 )) rigs; $(nproc) cores"
set +e
/usr/bin/time -f "elapsed %e s, max RSS %M kB" "$bin" calibrate "$work/data" \
  --free c_eta,v_h0,v_p0,e_oil --out "$work/fits" --jobs "$jobs" | tail -2
"$bin" calibrate "$work/data" --free c_eta,v_h0,v_p0,e_oil --out "$work/fits" --jobs "$jobs" --resume | tail -1
set -e
ls -la "$work/fits/report.html" "$work/fits/summary.csv" | awk '{print $5, $9}'
