#!/usr/bin/env bash
# The whole chain on a rig logged by its own controller (docs/formats.md, "How a fit
# reads the throttle"): rig D's effects (second-order spool, entrained air, 2 ms sensor
# delay, Coulomb friction), six runs made by `synth --log-phase controller` (every logged
# step acts at the sample where it first appears; a stepped run and a valve-switch run
# among them); then `fit --select` with default settings, `design --robust FIT.json` with
# no force flag, and the law on the rig and on five perturbed copies (c_eta ±10 %, the
# spool 20 % slower, the delay +0.5 ms, the air doubled), measured with `pneuhyd check`.
# The fit pins the rig to a fraction of a per cent, so the design also spreads the effects
# the copies move (`--spread spool_wn=0.2,sensor_delay=0.25,c_eta=0.1,air_fraction=1`,
# as datasets/design_land.sh does for rig D): a rig that drifts after its fit is not in
# the fit's intervals.
# Prints the fit's status, residual variance, each physical parameter against the truth
# with its ci95 half-width, the wall times, and each copy's stop errors.
# Usage: [PNEUHYD=BINARY] bash datasets/chain_controller_log.sh [OUT_DIR] [SEEDS_PER_COPY]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${PNEUHYD:-}" ]; then cargo build --release --quiet; fi
P=${PNEUHYD:-$PWD/target/release/pneuhyd}
OUT=${1:-$(mktemp -d)}
N=${2:-5}
mkdir -p "$OUT/traces"
RIG=datasets/rigs/D.toml
i=0
for run in speed_u030 speed_u060 position_1 throttle_steps valve_switch retract_u060; do
    i=$((i + 1))
    $P synth --experiment "datasets/experiments/$run.toml" --rig $RIG --log-phase controller \
        --seed $((100 + i)) --out "$OUT/traces/$run.csv" > /dev/null
done
t0=$(date +%s.%N)
set +e
$P fit "$OUT"/traces/*.csv --free c_eta,v_h0,v_p0,e_oil,f_c \
    --select air,spool,spool2,delay,stribeck,leak --out "$OUT/fit.json" > "$OUT/fit.log" 2>&1
fit_exit=$?
set -e
t1=$(date +%s.%N)
echo "fit exit $fit_exit in $(echo "$t1 - $t0" | bc) s"
python3 - "$OUT/fit.json" "$RIG" <<'PY'
import json, sys, tomllib
fit = json.load(open(sys.argv[1]))
truth = tomllib.loads(open(sys.argv[2]).read())
print("status", fit["status"], "residual variance", round(fit["residual_variance"], 4))
print("selected", [r["structure"] for r in fit["selection"] if r["chosen"]])
limit = {"c_eta": 5, "v_h0": 15, "v_p0": 15, "f_c": 15, "e_oil": 30}
for name, p in sorted(fit["params"].items()):
    t = truth.get(name, 0.0 if name in ("g_leak", "spool_tau") else None)
    if t is None:
        continue
    lo, hi = p["ci95"]
    half = 100 * (hi - lo) / 2 / abs(p["value"]) if p["value"] else float("nan")
    ok = "in" if lo <= t <= hi else "OUT"
    lim = f" (limit {limit[name]} %)" if name in limit else ""
    print(f"  {name:13s} {p['value']:.5g}  ci95 [{lo:.5g}, {hi:.5g}] half-width {half:.2f} %{lim}  truth {t:g} {ok}  [{p['ci95_method']}]")
for w in fit["warnings"]:
    print("  warning:", w["kind"], w["text"][:160])
PY
t0=$(date +%s.%N)
$P design --robust "$OUT/fit.json" --spread spool_wn=0.2,sensor_delay=0.25,c_eta=0.1,air_fraction=1 \
    --y0 0.05 --y-op 0.2 --tol 5e-5 --t-c 0.03 --horizon 4 \
    --out "$OUT/d.toml" --report "$OUT/d.json" > "$OUT/design.log" 2>&1 || { echo "design failed:"; cat "$OUT/design.log"; exit 1; }
t1=$(date +%s.%N)
echo "design in $(echo "$t1 - $t0" | bc) s: $(tail -1 "$OUT/design.log" | cut -c1-200)"
status=0
for variant in nominal:"" c_eta_lo:"--set c_eta=252" c_eta_hi:"--set c_eta=308" \
    slow_spool:"--set spool_wn=176" delay:"--set sensor_delay=0.0025" air2:"--set air_fraction=0.003"; do
    name=${variant%%:*}; sets=${variant#*:}
    mkdir -p "$OUT/law_$name"
    for s in $(seq 1 "$N"); do
        # shellcheck disable=SC2086
        $P synth --experiment "$OUT/d.toml" --rig $RIG $sets --seed "$s" \
            --out "$OUT/law_$name/s$s.csv" > /dev/null
    done
    $P check "$OUT/d.toml" "$OUT/law_$name"/*.csv > "$OUT/check_$name.txt" || status=1
    echo "$name: $(tail -1 "$OUT/check_$name.txt" | cut -d'(' -f1) stop errors (um): $(awk '/csv/ {print $2}' "$OUT/check_$name.txt" | sort -g | sed -n '1p;$p' | tr '\n' ' ')"
done
echo "outputs in $OUT"
exit $status
