#!/usr/bin/env bash
# Reproducible comparison of pneuhyd's integrator with SUNDIALS CVODE on scenario S2.
# Installs Debian's libsundials-dev if missing, builds the C driver, runs both at a set
# of tolerances and prints median time, steps and the max error against a tight
# pneuhyd run (rtol 1e-11), then the same for S2 run on to 60 s (scenario S2_60s of
# `pneuhyd bench`). Usage: bash benches/cvode/run.sh [REPEAT]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$here/../.."
rep="${1:-200}"
work="$(mktemp -d)"
if [ ! -f /usr/include/cvode/cvode.h ]; then
  apt-get update -qq && apt-get install -y -qq libsundials-dev >/dev/null
fi
gcc -O2 -o "$work/s2_cvode" "$here/s2_cvode.c" -lsundials_cvode -lsundials_nvecserial -lm
cd "$root"
cargo build --release -q
bin=target/release/pneuhyd
"$bin" simulate --experiment examples/experiments/s2_positioning.toml --out "$work/ref.csv" --rtol 1e-11
errs() { # max |dy| and max |dp| of $1 against the reference ($2, default ref.csv)
  python3 - "${2:-$work/ref.csv}" "$1" <<'PY'
import csv, sys
def load(p):
    rows = [l for l in open(p) if not l.startswith('#')]
    r = list(csv.DictReader(rows))
    return [[float(x[k]) for k in ('position_m','p_h1_pa','p_h2_pa','p_p1_pa','p_p2_pa')] for x in r]
a, b = load(sys.argv[1]), load(sys.argv[2])
dy = max(abs(x[0]-y[0]) for x, y in zip(a, b))
dp = max(max(abs(x[i]-y[i]) for i in range(1,5)) for x, y in zip(a, b))
print(f"{dy:.2e} {dp:.1f}")
PY
}
printf "%-8s %-6s %10s %7s %7s %10s %9s\n" tool rtol median_us steps rhs max_dy_m max_dp_pa
for rtol in 1e-4 1e-5 1e-6 1e-7; do
  j=$("$work/s2_cvode" "$rtol" "$rep" "$work/cv.csv")
  med=$(python3 -c "import json,sys; d=json.loads(sys.argv[1]); print(d['median_us'], d['steps'], d['rhs'])" "$j")
  printf "%-8s %-6s %10s %7s %7s %s\n" cvode "$rtol" $med "$(errs "$work/cv.csv")"
  "$bin" simulate --experiment examples/experiments/s2_positioning.toml --out "$work/ph.csv" --rtol "$rtol"
  b=$("$bin" bench --json --rtol "$rtol" --repeat "$rep")
  med=$(python3 -c "import json,sys; d=[s for s in json.loads(sys.argv[1])['scenarios'] if s['name']=='S2'][0]; print(d['median_us'], d['steps'], d['rhs'])" "$b")
  printf "%-8s %-6s %10s %7s %7s %s\n" pneuhyd "$rtol" $med "$(errs "$work/ph.csv")"
done
# S2_60s: S2 run on to 60 s (57 s locked at rest), 60,001 samples.
sed 's/^t_end = .*/t_end = 60.0/' examples/experiments/s2_positioning.toml > "$work/s2_60s.toml"
"$bin" simulate --experiment "$work/s2_60s.toml" --out "$work/ref60.csv" --rtol 1e-11
rep60=$(( rep / 4 > 0 ? rep / 4 : 1 ))
echo "S2_60s ($rep60 repetitions)"
for rtol in 1e-5 1e-6 1e-7; do
  j=$("$work/s2_cvode" "$rtol" "$rep60" "$work/cv60.csv" 60)
  med=$(python3 -c "import json,sys; d=json.loads(sys.argv[1]); print(d['median_us'], d['steps'], d['rhs'])" "$j")
  printf "%-8s %-6s %10s %7s %7s %s\n" cvode "$rtol" $med "$(errs "$work/cv60.csv" "$work/ref60.csv")"
  "$bin" simulate --experiment "$work/s2_60s.toml" --out "$work/ph60.csv" --rtol "$rtol"
  b=$("$bin" bench --json --rtol "$rtol" --repeat "$rep60")
  med=$(python3 -c "import json,sys; d=[s for s in json.loads(sys.argv[1])['scenarios'] if s['name']=='S2_60s'][0]; print(d['median_us'], d['steps'], d['rhs'])" "$b")
  printf "%-8s %-6s %10s %7s %7s %s\n" pneuhyd "$rtol" $med "$(errs "$work/ph60.csv" "$work/ref60.csv")"
done
