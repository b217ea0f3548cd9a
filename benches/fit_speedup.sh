#!/usr/bin/env bash
# The 2-thread speed-up of one fit (BENCHMARKS.md), measured against this machine's own 2-core
# ceiling in the same minute.
#
#   benches/fit_speedup.sh [ROUNDS] [OTHER_BINARY]
#
# Each round runs, one after the other: rig A's 4-trace, 4-parameter fit on 1 thread
# (RAYON_NUM_THREADS=1), the same fit on 2 threads, and two 1-thread fits at once. The
# last pair says what two cores give in that minute to work that shares nothing: the
# ceiling is 2 × (1-thread time alone) / (1-thread time with the other core busy). On a
# shared virtual machine it moves between about 1.4 and 2.0 from one minute to the next
# (the host's other guests, its clock boost with one or two busy cores), and the raw
# speed-up with it; the speed-up divided by the ceiling of the same round is the fit's
# own parallel efficiency, which moves far less. With OTHER_BINARY (an older build, say),
# its 1- and 2-thread fits run in every round too, interleaved, so both see the same
# minutes. Medians over the rounds (default 15) and the range of the per-round figures.
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-15}
other=${2:-}
cargo build --release --quiet
bin=$PWD/target/release/pneuhyd
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd datasets/A
fit=(fit speed_u030.csv speed_u060.csv position_1.csv valve_switch.csv
  --free c_eta,v_h0,v_p0,e_oil)
# Wall time of one command in microseconds.
wall() {
  local s
  s=$(date +%s%N)
  "$@" >/dev/null 2>&1
  echo $((($(date +%s%N) - s) / 1000))
}
# The other build's 1- and 2-thread fits, into $o1 and $o2.
run_other() {
  o1=$(RAYON_NUM_THREADS=1 wall "$other" "${fit[@]}" --out "$work/e.json")
  o2=$(RAYON_NUM_THREADS=2 wall "$other" "${fit[@]}" --out "$work/f.json")
}
for ((r = 0; r < rounds; r++)); do
  # Every other round the other build goes first: a build's place in the round moved
  # its times by a few per cent in trials.
  if [ -n "$other" ] && ((r % 2 == 1)); then run_other; fi
  one=$(RAYON_NUM_THREADS=1 wall "$bin" "${fit[@]}" --out "$work/a.json")
  two=$(RAYON_NUM_THREADS=2 wall "$bin" "${fit[@]}" --out "$work/b.json")
  (RAYON_NUM_THREADS=1 wall "$bin" "${fit[@]}" --out "$work/c.json" >"$work/pa") &
  (RAYON_NUM_THREADS=1 wall "$bin" "${fit[@]}" --out "$work/d.json" >"$work/pb") &
  wait
  pair=$((($(cat "$work/pa") + $(cat "$work/pb")) / 2))
  line="$one $two $pair"
  if [ -n "$other" ]; then
    if ((r % 2 == 0)); then run_other; fi
    line="$line $o1 $o2"
  fi
  echo "$line" >>"$work/rounds"
done
cmp -s "$work/a.json" "$work/b.json" || echo "warning: FIT.json differs between 1 and 2 threads"
echo "$(nproc) cores, $rounds rounds ending $(date -u +%Y-%m-%dT%H:%MZ)"
python3 - "$work/rounds" "$other" <<'PY'
import statistics, sys
rows = [[int(v) / 1e3 for v in line.split()] for line in open(sys.argv[1])]
med = statistics.median
def span(v):
    return f"{min(v):.2f}–{max(v):.2f}"
one, two, pair = ([r[i] for r in rows] for i in range(3))
speedup = [a / b for a, b in zip(one, two)]
ceiling = [2 * a / p for a, p in zip(one, pair)]
eff = [s / c for s, c in zip(speedup, ceiling)]
print(f"1 thread {med(one):.1f} ms, 2 threads {med(two):.1f} ms, two 1-thread fits at once {med(pair):.1f} ms")
print(f"speed-up: ratio of the medians {med(one) / med(two):.3f}; per round median {med(speedup):.3f} ({span(speedup)})")
print(f"machine ceiling per round: median {med(ceiling):.3f} ({span(ceiling)})")
print(f"speed-up / ceiling per round: median {med(eff):.3f} ({span(eff)})")
if sys.argv[2]:
    o1, o2 = [r[3] for r in rows], [r[4] for r in rows]
    print(f"{sys.argv[2]}: 1 thread {med(o1):.1f} ms, 2 threads {med(o2):.1f} ms, speed-up {med(o1) / med(o2):.3f}; "
          f"this build / it, per round: 1 thread {med([a / b for a, b in zip(one, o1)]):.3f}, 2 threads {med([a / b for a, b in zip(two, o2)]):.3f}")
PY
