#!/usr/bin/env bash
# report.html renders in headless Chromium and makes no external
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
#    at least 1 % of its pixels non-white and at least 8 distinct colours;
# 4. legends cover nothing: in every inline SVG, inside each legend
#    box (the unfilled rect with the legend border #C8C8C8, grown by 1 px) lies no segment
#    of a data polyline, no data dot and no text but the legend's own labels (#333333;
#    a text's box is estimated from its anchor, size and rotation at 0.55 em a character).
#    python3 with the standard library only; the same check as tests/legends.rs;
# 5. printing shows every trace: Chromium prints the page to PDF,
#    pdftotext (poppler-utils, installed with apt-get if missing) reads it back, and every
#    trace figure's position panel title must be in the text — including the figures a
#    closed <details> fold hides on screen.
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

# 1b. The trace figures carry a pressure-residual panel.
grep -q 'pressure residuals (measured − simulated, sensor offsets eliminated)' "$report" || {
  echo "FAIL: $report has no pressure-residual panel" >&2
  exit 1
}
echo "ok: pressure-residual panels present"

# 2. Render.
apt_install() {
  echo "installing $1 (apt-get)..."
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$1" > /dev/null
}
browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  apt_install chromium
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
# 4. Legends cover no data and no text.
python3 - "$report" <<'PY'
import math, re, sys

BORDER, INK, MESH = "#C8C8C8", "#333333", "#E8E8E8"
ATTR = re.compile(r'([\w:-]+)="([^"]*)"')

def seg_meets(r, a, b):
    (x0, y0, x1, y1) = r
    dx, dy = b[0] - a[0], b[1] - a[1]
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, a[0] - x0), (dx, x1 - a[0]), (-dy, a[1] - y0), (dy, y1 - a[1])):
        if p == 0:
            if q < 0:
                return False
        else:
            t = q / p
            if p < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return False
    return True

def text_box(a, text):
    x, y = float(a.get("x", 0)), float(a.get("y", 0))
    fs = max(float(a.get("font-size", 1)), 1.0)
    w = 0.55 * fs * len(text)
    dx0 = {"middle": -w / 2, "end": -w}.get(a.get("text-anchor"), 0.0)
    dy0, dy1 = {"0.76em": (0, fs), "0.5ex": (-fs / 2, fs / 2), "-0.5ex": (-fs, 0)}.get(
        a.get("dy"), (-0.8 * fs, 0.2 * fs))
    m = re.match(r"rotate\(\s*([-\d.]+)", a.get("transform", ""))
    ang = math.radians(float(m.group(1))) if m else 0.0
    s, c = math.sin(ang), math.cos(ang)
    pts = [(x + dx * c - dy * s, y + dx * s + dy * c)
           for dx in (dx0, dx0 + w) for dy in (dy0, dy1)]
    return (min(p[0] for p in pts), min(p[1] for p in pts),
            max(p[0] for p in pts), max(p[1] for p in pts))

def check(doc):
    legends = data = texts = 0
    msgs = []
    for svg in doc.split("<svg")[1:]:
        svg = svg.split("</svg>")[0]
        boxes, lines, tx = [], [], []
        for piece in svg.split("<")[1:]:
            tag, _, after = piece.partition(">")
            name = tag.split(None, 1)[0] if tag.split() else ""
            a = dict(ATTR.findall(tag))
            if name == "rect" and a.get("fill") == "none" and a.get("stroke") == BORDER:
                x, y = float(a["x"]), float(a["y"])
                boxes.append((x - 1, y - 1, x + float(a["width"]) + 1, y + float(a["height"]) + 1))
            elif name == "polyline" and a.get("stroke") != MESH:
                pts = [tuple(map(float, p.split(","))) for p in a.get("points", "").split()]
                lines.append(pts)
            elif name == "circle":
                lines.append([(float(a.get("cx", 0)), float(a.get("cy", 0)))])
            elif name == "text" and a.get("fill") != INK:
                t = after.strip().replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
                if t:
                    tx.append((text_box(a, t), t))
        for r in boxes:
            legends += 1
            for pts in lines:
                segs = [(pts[0], pts[0])] if len(pts) == 1 else list(zip(pts, pts[1:]))
                if any(seg_meets(r, p, q) for p, q in segs):
                    data += 1
                    if len(msgs) < 5:
                        msgs.append(f"legend {r}: data polyline from {pts[0]}")
            for b, t in tx:
                if r[0] < b[2] and b[0] < r[2] and r[1] < b[3] and b[1] < r[3]:
                    texts += 1
                    if len(msgs) < 10:
                        msgs.append(f"legend {r}: text {t!r}")
    return legends, data, texts, msgs

legends, data, texts, msgs = check(open(sys.argv[1], encoding="utf-8").read())
if legends == 0 or data or texts:
    print("\n".join(msgs), file=sys.stderr)
    sys.exit(f"FAIL: {legends} legend boxes; {data} data series and {texts} texts overlap one")
print(f"ok: {legends} legend boxes cover no data and no text")
PY

# 5. Printed, every trace figure is there.
command -v pdftotext > /dev/null || apt_install poppler-utils
pdf="$work/report.pdf"
timeout 120 "$browser" --headless --no-sandbox --disable-gpu \
  --disable-background-networking --disable-component-update --disable-sync \
  --disable-default-apps --no-first-run --user-data-dir="$work/profile" \
  --no-pdf-header-footer --print-to-pdf="$pdf" "file://$report" > "$work/chromium-pdf.log" 2>&1 || {
  cat "$work/chromium-pdf.log" >&2
  echo "FAIL: chromium did not print the report" >&2
  exit 1
}
pdftotext "$pdf" "$work/report.txt"
title='position (light: measured, dark: simulated)'
n_html=$(grep -o -F "$title" "$report" | wc -l)
n_pdf=$(grep -o -F "$title" "$work/report.txt" | wc -l)
if [ "$n_pdf" -lt "$n_html" ]; then
  echo "FAIL: the printed report shows $n_pdf of $n_html trace figures" >&2
  exit 1
fi
echo "ok: printed, the report shows all $n_html trace figures"

echo "PASS: report renders in headless Chromium with no external references, legends cover nothing, every trace prints"
