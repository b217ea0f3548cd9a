#!/bin/sh
# Coverage of the 95 % intervals on rig D's set-up. For each
# seed shift k = 1..N (default 50) the nine runs of rig D are regenerated with seeds
# 401+1000k ... 409+1000k into a temporary directory and fitted twice from the reference
# rig (effects at small "on" values, as `fit --select` starts them):
#   right  : the structure --select chooses on D (second-order spool, air, delay);
#   nearly : a first-order spool where the rig has a second-order one (coloured residuals).
# Prints one line per fit and at the end, per structure and for c_eta, v_h0, v_p0 and
# e_oil, how often ci95 (what FIT.json reports), ci95_white, ci95_coloured and
# ci95_between hold the truth, and the median width of ci95 against the coloured and
# white ones. Takes about 5 s (right) and 30 s (nearly: a flagged fit
# refits its nine leave-one-trace-out problems) per seed on 2 cores. Nothing under
# datasets/ is written. STRUCTURES="nearly" (or "right") runs one structure only.
# Usage: sh datasets/coverage_d.sh [N]      (needs python3)
set -eu
cd "$(dirname "$0")/.."
# PNEUHYD_BIN: a copy of the binary, so that a rebuild during the run changes nothing.
bin=${PNEUHYD_BIN:-target/release/pneuhyd}
[ -n "${PNEUHYD_BIN:-}" ] || cargo build --release --quiet
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
n=${1:-50}
structures=${STRUCTURES:-right nearly}
common="--set air_fraction=2e-4 --set sensor_delay=5e-4 --bounds air_fraction=0:0.05 --bounds sensor_delay=0:0.05"
right="--free c_eta,v_h0,v_p0,e_oil,f_c,air_fraction,sensor_delay,spool_wn,spool_zeta $common --set spool_wn=350 --set spool_zeta=0.7 --bounds spool_wn=20:1e4 --bounds spool_zeta=0.1:5"
nearly="--free c_eta,v_h0,v_p0,e_oil,f_c,air_fraction,sensor_delay,spool_tau $common --set spool_tau=2e-3 --bounds spool_tau=0:0.1"
k=1
while [ "$k" -le "$n" ]; do
  d=$work/k$k
  mkdir -p "$d/D"
  grep '^cargo run --release -- synth --rig datasets/rigs/D.toml' datasets/regenerate.sh | while read -r line; do
    args=${line#cargo run --release -- }
    seed=$(echo "$args" | sed 's/.*--seed \([0-9]*\).*/\1/')
    args=$(echo "$args" | sed "s/--seed $seed /--seed $((seed + 1000 * k)) /; s#--out datasets/#--out $d/#")
    # shellcheck disable=SC2086
    $bin $args
  done
  for s in $structures; do
    if [ "$s" = right ]; then flags=$right; else flags=$nearly; fi
    # Word splitting of the flag lists is intended.
    # shellcheck disable=SC2086
    $bin fit "$d"/D/*.csv $flags --out "$d/$s.json" > /dev/null 2>&1 || true
  done
  python3 - "$d" "$k" <<'PY'
import json, sys, os
d, k = sys.argv[1], sys.argv[2]
truth = {"c_eta": 280.0, "v_h0": 3.8e-5, "v_p0": 2.3e-5, "e_oil": 9e8}
for s in ["right", "nearly"]:
    p = os.path.join(d, s + ".json")
    if not os.path.exists(p):
        continue
    v = json.load(open(p))
    cells = []
    for name, t in truth.items():
        e = v["params"][name]
        # "-": no such interval (a trace dominates the parameter: no between-trace one).
        flags = "".join("-" if e[c][0] is None else "1" if e[c][0] <= t <= e[c][1] else "0" for c in ["ci95", "ci95_white", "ci95_coloured", "ci95_between"])
        cells.append(f"{name} {flags}")
    print(f"k {k} {s}: res.var {v['residual_variance']:.4f} " + " ".join(cells), flush=True)
PY
  k=$((k + 1))
done
python3 - "$work" <<'PY'
import json, sys, glob
truth = {"c_eta": 280.0, "v_h0": 3.8e-5, "v_p0": 2.3e-5, "e_oil": 9e8}
for s in ["right", "nearly"]:
    fits = [json.load(open(p)) for p in sorted(glob.glob(f"{sys.argv[1]}/k*/{s}.json"))]
    if not fits:
        continue
    print(f"{s}: {len(fits)} fits")
    for name, t in truth.items():
        row = []
        for c in ["ci95", "ci95_white", "ci95_coloured", "ci95_between"]:
            have = [v["params"][name][c] for v in fits if v["params"][name][c][0] is not None]
            n_in = sum(1 for lo, hi in have if lo <= t <= hi)
            row.append(f"{c} {100 * n_in / max(len(have), 1):.0f} % of {len(have)}")
        print(f"  {name}: " + ", ".join(row))
    # Widths: the reported ci95 against the coloured-residual and the white-noise ones
    # (median over the seeds), and how often a trace dominates the parameter.
    def width(e, c):
        return e[c][1] - e[c][0]
    def median(xs):
        xs = sorted(xs)
        return xs[len(xs) // 2] if len(xs) % 2 else 0.5 * (xs[len(xs) // 2 - 1] + xs[len(xs) // 2])
    every = []
    for name in sorted(fits[0]["params"]):
        es = [v["params"][name] for v in fits]
        col = [width(e, "ci95") / width(e, "ci95_coloured") for e in es]
        white = [width(e, "ci95") / width(e, "ci95_white") for e in es]
        dominated = sum(1 for e in es if e["ci95_between"][0] is None)
        every.extend(col)
        print(f"  {name}: median ci95 width {median(col):.2f} x coloured, {median(white):.1f} x white (max {max(white):.1f}); no between-trace interval in {dominated} of {len(es)}")
    print(f"  all parameters: median ci95 width {median(every):.2f} x coloured")
PY
