#!/bin/sh
# Coverage of the 95 % intervals on rig E's set-up (a worn, warm rig: datasets/rigs/E.toml,
# the card README.md). For each seed shift k = 1..N (default 30) the six runs of rig E are
# regenerated with seeds 601+1000k ... 606+1000k into a temporary directory and selected
# over the main job's table (README.md), twice:
#   thermal : the runs as logged, each with its oil temperature;
#   drift   : the same samples without the temperature lines.
# The fastest speed run logs its supply; the fit reads it both ways and keeps the better
# (`supply_replay = auto`); SUPPLY=logged replays it on every seed instead (the earlier
# default), to compare. Prints one line per fit (the structure chosen, how the logged
# supply was read, each run's c_eta error in standard errors) and at the end, per variant,
# how often each parameter's ci95 holds the truth, how often each run's c_eta(T) does, and
# the median relative width of those intervals. About 8 s per seed on 2 cores. Nothing
# under datasets/ is written.
# Usage: sh datasets/coverage_e.sh [N]      (needs python3)
set -eu
cd "$(dirname "$0")/.."
# PNEUHYD_BIN: a copy of the binary, so that a rebuild during the run changes nothing.
bin=${PNEUHYD_BIN:-target/release/pneuhyd}
[ -n "${PNEUHYD_BIN:-}" ] || cargo build --release --quiet
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
n=${1:-30}
meta=""
[ -z "${SUPPLY:-}" ] || meta="--meta supply_replay=$SUPPLY"
select="air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal"
k=1
while [ "$k" -le "$n" ]; do
  d=$work/k$k
  mkdir -p "$d/E" "$d/notemp"
  grep '^cargo run --release -- synth --rig datasets/rigs/E.toml' datasets/regenerate.sh | while read -r line; do
    args=${line#cargo run --release -- }
    seed=$(echo "$args" | sed 's/.*--seed \([0-9]*\).*/\1/')
    args=$(echo "$args" | sed "s/--seed $seed /--seed $((seed + 1000 * k)) /; s#--out datasets/#--out $d/#")
    # shellcheck disable=SC2086
    $bin $args
  done
  for f in "$d"/E/*.csv; do
    grep -v '^# oil_temp_c' "$f" > "$d/notemp/$(basename "$f")"
  done
  # Word splitting of $meta is intended.
  # shellcheck disable=SC2086
  $bin fit "$d"/E/*.csv --free c_eta,v_h0,v_p0,e_oil,f_c --select "$select" $meta --out "$d/thermal.json" > /dev/null 2>&1 || true
  # shellcheck disable=SC2086
  $bin fit "$d"/notemp/*.csv --free c_eta,v_h0,v_p0,e_oil,f_c --select "$select" $meta --out "$d/drift.json" > /dev/null 2>&1 || true
  python3 - "$d" "$k" <<'PY'
import json, math, os, sys
d, k = sys.argv[1], sys.argv[2]
temps = {"speed_u030": 24.0, "speed_u060": 25.6, "speed_u100": 27.2,
         "retract_u060": 28.8, "valve_switch": 30.4, "position_hold": 32.0}
for s in ["thermal", "drift"]:
    p = os.path.join(d, s + ".json")
    if not os.path.exists(p):
        print(f"k {k} {s}: no FIT.json", flush=True)
        continue
    v = json.load(open(p))
    chosen = next((r["effects"] for r in v["selection"] if r["chosen"]), [])
    read = [t["supply_replay"] for t in v["traces"] if t["supply_replay"]]
    z = []
    for e in v["per_trace"].get("c_eta", {}).get("traces", []):
        run = os.path.basename(e["source"])[:-4]
        truth = 260.0 * math.exp(-0.007 * (temps[run] - 40.0))
        z.append(f"{(e['value'] - truth) / e['stderr']:+.2f}")
    print(f"k {k} {s}: {v['status']} res.var {v['residual_variance']:.4f} "
          f"{'+'.join(sorted(chosen))} supply {','.join(read)} c_eta z {' '.join(z)}", flush=True)
PY
  k=$((k + 1))
done
python3 - "$work" <<'PY'
import glob, json, math, os, sys
truth = {"c_eta": 260.0, "thermal_k_eta": 0.007, "supply_droop": 2.5e4, "e_oil": 8e8,
         "v_h0": 4.1e-5, "v_p0": 2.1e-5, "f_c": 12.0, "g_leak": 1e-13, "spool_overlap": 0.03}
temps = {"speed_u030": 24.0, "speed_u060": 25.6, "speed_u100": 27.2,
         "retract_u060": 28.8, "valve_switch": 30.4, "position_hold": 32.0}
def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if len(xs) % 2 else 0.5 * (xs[len(xs) // 2 - 1] + xs[len(xs) // 2])
for s in ["thermal", "drift"]:
    fits = [json.load(open(p)) for p in sorted(glob.glob(f"{sys.argv[1]}/k*/{s}.json"))]
    if not fits:
        continue
    ok = sum(1 for v in fits if v["status"] == "ok")
    print(f"{s}: {len(fits)} fits, {ok} ok")
    for name, t in truth.items():
        # In a drift fit `c_eta` under params is the runs' mean, not a rig truth.
        if name == "c_eta" and s == "drift":
            continue
        have = [v["params"][name] for v in fits if name in v["params"]]
        if not have:
            continue
        n_in = sum(1 for e in have if e["ci95"][0] <= t <= e["ci95"][1])
        w = median([(e["ci95"][1] - e["ci95"][0]) / abs(t) for e in have])
        print(f"  {name}: ci95 holds the truth in {n_in} of {len(have)}, median width {100 * w:.3g} % of it")
    runs = [e for v in fits for e in v["per_trace"].get("c_eta", {}).get("traces", [])]
    n_in, widths = 0, []
    for e in runs:
        c = 260.0 * math.exp(-0.007 * (temps[os.path.basename(e["source"])[:-4]] - 40.0))
        n_in += e["ci95"][0] <= c <= e["ci95"][1]
        widths.append((e["ci95"][1] - e["ci95"][0]) / c)
    if runs:
        print(f"  each run's c_eta: ci95 holds the truth in {n_in} of {len(runs)}, median width {100 * median(widths):.3g} % of it")
PY
