#!/usr/bin/env bash
# Acceptance 3 of issue 6: report.html renders in headless Chromium and makes no external
# request. Run separately from `cargo test` (it may install a system package):
#
#   tests/render_report.sh [REPORT.html]
#
# Without an argument it builds a small batch with the release binary (simulated traces,
# plus a corrupt and an empty file) and renders its report. Steps:
# 1. static check: the HTML contains no URL scheme, no src= attribute, no CSS url()/@import,
#    so there is nothing a browser could fetch;
# 2. Chromium (Debian's `chromium`, installed with apt-get if missing) renders the page
#    headless with networking features off and takes a screenshot;
# 3. the PNG is decoded (python3 + zlib, no other module) and must be a real picture:
#    at least 1 % of its pixels non-white and at least 8 distinct colours.
# Exit 0 when all hold; non-zero with a message otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

if [ $# -ge 1 ]; then
  report=$(realpath "$1")
else
  cargo build --release --quiet
  bin=target/release/pneuhyd
  mkdir -p "$work/data"
  for r in A B C; do
    for law in s1_speed s2_positioning; do
      set_args=()
      [ "$r" = C ] && set_args=(--set c_eta=360)
      "$bin" simulate --experiment "examples/experiments/$law.toml" \
        --out "$work/data/$r-$law.csv" "${set_args[@]}"
      sed -i "1i # rig = $r" "$work/data/$r-$law.csv"
    done
  done
  printf 'time_s,throttle_u,position_m\n0,0,abc\n' > "$work/data/corrupt.csv"
  : > "$work/data/empty.csv"
  set +e
  "$bin" calibrate "$work/data" --free c_eta,e_oil --out "$work/fits" --jobs 2 > "$work/log.txt"
  rc=$?
  set -e
  if [ "$rc" -ne 3 ]; then
    cat "$work/log.txt"
    echo "FAIL: calibrate exited $rc, expected 3 (two broken files)" >&2
    exit 1
  fi
  report="$work/fits/report.html"
fi
[ -s "$report" ] || { echo "FAIL: $report missing or empty" >&2; exit 1; }

# 1. Nothing to fetch.
if grep -n -i -E 'https?://|src=|url\(|@import|<script|<link|<iframe|<object|<embed' "$report" | head -5 | grep -q .; then
  grep -n -i -E 'https?://|src=|url\(|@import|<script|<link|<iframe|<object|<embed' "$report" | head -5 >&2
  echo "FAIL: $report references external resources" >&2
  exit 1
fi
echo "ok: no external references in $(basename "$report") ($(wc -c < "$report") bytes)"

# 1b. The trace figures carry a pressure-residual panel (issue 12, item 7).
grep -q 'pressure residuals (measured − simulated, sensor offsets eliminated)' "$report" || {
  echo "FAIL: $report has no pressure-residual panel" >&2
  exit 1
}
echo "ok: pressure-residual panels present"

# 2. Render.
browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  echo "installing chromium (apt-get)..."
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium > /dev/null
  browser=$(command -v chromium || command -v chromium-browser)
fi
png="$work/report.png"
timeout 120 "$browser" --headless --no-sandbox --disable-gpu \
  --disable-background-networking --disable-component-update --disable-sync \
  --disable-default-apps --no-first-run --user-data-dir="$work/profile" \
  --screenshot="$png" --window-size=1200,2000 "file://$report" > "$work/chromium.log" 2>&1 || {
  cat "$work/chromium.log" >&2
  echo "FAIL: chromium did not render the report" >&2
  exit 1
}
[ -s "$png" ] || { cat "$work/chromium.log" >&2; echo "FAIL: no screenshot" >&2; exit 1; }

# 3. Non-blank screenshot.
python3 - "$png" <<'PY'
import struct, sys, zlib

def pixels(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, ctype, _, _, interlace = ihdr
    assert depth == 8 and ctype in (2, 6) and interlace == 0, f"unsupported PNG {ihdr}"
    bpp = 3 if ctype == 2 else 4
    raw = zlib.decompress(idat)
    stride = w * bpp
    prev = bytearray(stride)
    rows = []
    i = 0
    for _ in range(h):
        f = raw[i]; line = bytearray(raw[i + 1:i + 1 + stride]); i += 1 + stride
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 1: line[x] = (line[x] + a) & 255
            elif f == 2: line[x] = (line[x] + b) & 255
            elif f == 3: line[x] = (line[x] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[x] = (line[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(bytes(line)); prev = line
    return w, h, bpp, rows

w, h, bpp, rows = pixels(sys.argv[1])
colors, ink = set(), 0
for r in rows:
    for x in range(0, w * bpp, bpp):
        px = r[x:x + 3]
        colors.add(px)
        if px != b"\xff\xff\xff":
            ink += 1
frac = ink / (w * h)
print(f"ok: screenshot {w}x{h}, {len(colors)} colours, {100 * frac:.1f} % non-white pixels")
if frac < 0.01 or len(colors) < 8:
    sys.exit("FAIL: the screenshot is blank")
PY
echo "PASS: report renders in headless Chromium with no external references"
