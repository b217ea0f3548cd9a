#!/bin/sh
# The many-seed acceptance checks of `pneuhyd plan` (docs/plan.md; figures in BENCHMARKS.md,
# "Planning the next experiment"). From the repository root, after
# `cargo build --release`:
#
#   sh tests/plan_acceptance.sh [SEEDS]        (default 20)
#
# 1. Fit rig A's four settled-start runs (c_eta, v_h0, v_p0, e_oil free), plan one run for
#    v_p0, synth it on the true rig A with SEEDS noise seeds, refit the five traces each
#    time: v_p0's relative stderr, the coverage of every ci95, and predicted / achieved
#    stderr of every free parameter.
# 2. Same total logged seconds: the datasets' other four hand-made runs of rig A
#    (speed_u100, position_2, sequence_no_pressures, valve_switch; 8 s) against four
#    planned runs (D-optimal on the four parameters; 8 s), both added to the four settled
#    runs: det of the covariance of c_eta, v_h0, v_p0, e_oil.
# Needs python3 for the summary. Leaves nothing behind (a temporary directory).
set -eu
P=${PNEUHYD:-target/release/pneuhyd}
N=${1:-20}
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
A=datasets/A
FOUR="$A/speed_u030.csv $A/speed_u060.csv $A/position_1.csv $A/retract_u060.csv"
FREE=c_eta,v_h0,v_p0,e_oil
$P fit $FOUR --free $FREE --out "$T/fit4.json" >/dev/null 2>&1
start=$(date +%s.%N)
$P plan --fit "$T/fit4.json" --traces $FOUR --target v_p0 --out "$T/NEXT.toml" \
    --report "$T/PLAN.json" >"$T/plan.txt" 2>&1
end=$(date +%s.%N)
echo "plan --target v_p0: $(echo "$end - $start" | bc) s wall"
cat "$T/plan.txt"
for s in $(seq 1 "$N"); do
    $P synth --rig datasets/rigs/A.toml --rig-name A --experiment "$T/NEXT.toml" \
        --seed $((18000 + s)) --out "$T/next_$s.csv" >/dev/null
    $P fit $FOUR "$T/next_$s.csv" --free $FREE --out "$T/fit5_$s.json" >/dev/null 2>&1
done
# 2: hand-made against planned, same seconds.
$P fit $FOUR $A/speed_u100.csv $A/position_2.csv $A/sequence_no_pressures.csv \
    $A/valve_switch.csv --free $FREE --out "$T/fit_hand.json" >/dev/null 2>&1
start=$(date +%s.%N)
$P plan --fit "$T/fit4.json" --traces $FOUR --criterion d --target $FREE --runs 4 \
    --out "$T/D.toml" --report "$T/PLAN_D.json" >"$T/plan_d.txt" 2>&1
end=$(date +%s.%N)
echo "plan --criterion d --runs 4: $(echo "$end - $start" | bc) s wall"
cat "$T/plan_d.txt"
DS=""
for k in 1 2 3 4; do
    $P synth --rig datasets/rigs/A.toml --rig-name A --experiment "$T/D-$k.toml" \
        --seed $((18100 + k)) --out "$T/d_$k.csv" >/dev/null
    DS="$DS $T/d_$k.csv"
done
$P fit $FOUR $DS --free $FREE --out "$T/fit_planned.json" >/dev/null 2>&1
python3 - "$T" "$N" <<'PY'
import json, math, sys
t, n = sys.argv[1], int(sys.argv[2])
truth = {"c_eta": 260.0, "v_h0": 3.5e-5, "v_p0": 2.2e-5, "e_oil": 8e8}
plan = json.load(open(f"{t}/PLAN.json"))["runs"][0]
print("planned run:", {k: plan[k] for k in ("chambers", "valve", "y0_m", "t_open_s", "u_open", "travel_m", "duration_s")})
cover = {k: 0 for k in truth}
ratios = {k: [] for k in truth}
rel = []
for s in range(1, n + 1):
    f = json.load(open(f"{t}/fit5_{s}.json"))
    for k, v in truth.items():
        e = f["params"][k]
        cover[k] += e["ci95"][0] <= v <= e["ci95"][1]
        ratios[k].append(plan["predicted"][k]["stderr_after"] / e["stderr"])
    e = f["params"]["v_p0"]
    rel.append(e["stderr"] / e["value"])
print(f"v_p0 relative stderr over {n} seeds: max {100*max(rel):.4f} %, median {100*sorted(rel)[n//2]:.4f} %")
for k in truth:
    r = ratios[k]
    print(f"{k:6s} ci95 coverage {cover[k]}/{n}; predicted/achieved stderr min {min(r):.3f} max {max(r):.3f}")
def det(path):
    f = json.load(open(path))
    names = f["correlation"]["names"]
    se = [f["params"][k]["stderr"] for k in names]
    m = [[f["correlation"]["matrix"][i][j] * se[i] * se[j] for j in range(4)] for i in range(4)]
    # determinant by elimination
    d = 1.0
    for i in range(4):
        p = m[i][i]
        d *= p
        for r in range(i + 1, 4):
            q = m[r][i] / p
            for c in range(i, 4):
                m[r][c] -= q * m[i][c]
    return d
dh, dp = det(f"{t}/fit_hand.json"), det(f"{t}/fit_planned.json")
pd = json.load(open(f"{t}/PLAN_D.json"))["runs"]
print(f"det cov (c_eta, v_h0, v_p0, e_oil): hand-made {dh:.4e}, planned {dp:.4e}, ratio planned/hand {dp/dh:.4e}")
for name in ("fit_hand", "fit_planned"):
    f = json.load(open(f"{t}/{name}.json"))
    print(name, {k: f"{100*f['params'][k]['stderr']/f['params'][k]['value']:.4f} %" for k in truth})
print("planned D runs:", [(r["chambers"], r["valve"], round(r["y0_m"], 4), round(r["u_open"], 3), round(r["travel_m"], 4)) for r in pd])
PY
