#!/bin/sh
# Is acceptance 1 of the datasets luck of the seeds? Regenerates every trace of
# regenerate.sh with each seed shifted by OFFSET (default: 1000 2000 ... 8000), runs the
# main job's calibration on each copy, and prints, for rigs A and B, whether each
# parameter's 95 % interval holds the true value of rigs/*.toml ("in" or "OUT").
# With honest intervals about 1 in 20 should miss. Nothing under datasets/ is written.
# Usage: sh datasets/other_seeds.sh [OFFSET...]      (needs python3 >= 3.11)
set -eu
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/pneuhyd
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
[ $# -gt 0 ] || set -- 1000 2000 3000 4000 5000 6000 7000 8000
for off in "$@"; do
  d=$work/s$off
  mkdir -p "$d/A" "$d/B" "$d/C" "$d/D" "$d/E"
  grep '^cargo run --release -- synth' datasets/regenerate.sh | while read -r line; do
    args=${line#cargo run --release -- }
    seed=$(echo "$args" | sed 's/.*--seed \([0-9]*\).*/\1/')
    args=$(echo "$args" | sed "s/--seed $seed /--seed $((seed + off)) /; s#--out datasets/#--out $d/#")
    # shellcheck disable=SC2086
    $bin $args
  done
  $bin calibrate "$d" --free c_eta,v_h0,v_p0,e_oil,f_c --out "$d.out" > /dev/null 2>&1 || true
  python3 - "$d.out" "$off" <<'PY'
import json, sys, tomllib
out, off = sys.argv[1], sys.argv[2]
reference = {"c_eta": 300.0, "v_h0": 4e-5, "v_p0": 2e-5, "e_oil": 7e8, "f_c": 0.0}
for rig in "AB":
    truth = tomllib.load(open(f"datasets/rigs/{rig}.toml", "rb"))
    fit = json.load(open(f"{out}/groups/{rig}/result.json"))["fit"]
    cells = []
    for p in fit["params"]:
        t = truth.get(p["name"], reference[p["name"]])
        lo, hi = p["ci95"]
        cells.append(f"{p['name']} {'in' if lo <= t <= hi else 'OUT'}")
    print(f"seeds +{off} rig {rig}: " + ", ".join(cells))
PY
done
