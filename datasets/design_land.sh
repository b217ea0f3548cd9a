#!/usr/bin/env bash
# End to end (docs/design.md, "End to end"): calibrate -> design -> the law on the emulated rig.
#   rig C: fit --select on datasets/C, design --robust FIT.json, then the law on synth of
#          rigs/C.toml over 50 noise seeds, measured with `pneuhyd check`;
#   rig D: fit --select on datasets/D, design --robust FIT.json --spread (effects), then
#          the law on the nominal rig D and on rigs with the spool 20 % slower, the delay
#          +0.5 ms, c_eta +-10 % and the air doubled (10 seeds each), and the settle time
#          against the same request designed on rig D without its effects.
# Usage: bash datasets/design_land.sh [OUT_DIR]   (figures in BENCHMARKS.md, "Designs that land on the rig")
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
P=target/release/pneuhyd
OUT=${1:-$(mktemp -d)}
mkdir -p "$OUT"
BASE=c_eta,v_h0,v_p0,e_oil,f_c
SEL=air,spool,spool2,delay,stribeck,leak
status=0

$P fit datasets/C/*.csv --free $BASE --select $SEL --out "$OUT/fit_c.json" > "$OUT/fit_c.log"
$P design --robust "$OUT/fit_c.json" --y0 0.02 --y-op 0.13 --tol 5e-5 --t-c 0.03 --horizon 3 \
    --monte-carlo 50 --out "$OUT/c.toml" --report "$OUT/c.json" --plot "$OUT/c.svg"
mkdir -p "$OUT/c"
for s in $(seq 1 50); do
    $P synth --experiment "$OUT/c.toml" --rig datasets/rigs/C.toml --seed "$s" --out "$OUT/c/s$s.csv" > /dev/null
done
$P check "$OUT/c.toml" "$OUT/c"/*.csv > "$OUT/check_c.txt" || status=1
tail -1 "$OUT/check_c.txt"
awk '/csv/ {print $2}' "$OUT/check_c.txt" | sort -g | sed -n '1s/^/rig C stop error min (um): /p;$s/^/rig C stop error max (um): /p'

$P fit datasets/D/*.csv --free $BASE --select $SEL --out "$OUT/fit_d.json" > "$OUT/fit_d.log"
$P design --robust "$OUT/fit_d.json" --spread spool_wn=0.2,sensor_delay=0.25,c_eta=0.1,air_fraction=1 \
    --y0 0.05 --y-op 0.2 --tol 5e-5 --t-c 0.03 --horizon 4 --monte-carlo 50 \
    --out "$OUT/d.toml" --report "$OUT/d.json" --plot "$OUT/d.svg"
NOEFF=(--set air_fraction=0 --set spool_wn=0 --set sensor_delay=0)
$P design --rig datasets/rigs/D.toml "${NOEFF[@]}" --spread c_eta=0.1 \
    --y0 0.05 --y-op 0.2 --tol 5e-5 --t-c 0.03 --horizon 4 --out "$OUT/d_noeff.toml"
for variant in nominal:"" slow_spool:"--set spool_wn=176" delay:"--set sensor_delay=0.0025" \
    c_eta_lo:"--set c_eta=252" c_eta_hi:"--set c_eta=308" air2:"--set air_fraction=0.003"; do
    name=${variant%%:*}; sets=${variant#*:}
    mkdir -p "$OUT/d_$name"
    for s in $(seq 1 10); do
        # shellcheck disable=SC2086
        $P synth --experiment "$OUT/d.toml" --rig datasets/rigs/D.toml $sets --seed "$s" \
            --out "$OUT/d_$name/s$s.csv" > /dev/null
    done
    $P check "$OUT/d.toml" "$OUT/d_$name"/*.csv > "$OUT/check_d_$name.txt" || status=1
    echo "rig D $name: $(tail -1 "$OUT/check_d_$name.txt" | cut -d'(' -f1)" \
        "stop error range (um): $(awk '/csv/ {print $2}' "$OUT/check_d_$name.txt" | sort -g | sed -n '1p;$p' | tr '\n' ' ')"
done
grep -h '^settle_time_s' "$OUT/d.toml" "$OUT/d_noeff.toml" | sed 's/^/rig D with effects, then without: /'
echo "outputs in $OUT"
exit $status
