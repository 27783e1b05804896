#!/usr/bin/env bash
# Regenerates docs/viewer.png: the native Rerun viewer (rerun-sdk 0.36.3 from .venv, see scripts/setup.sh) under
# Xvfb showing a failing golden scene recorded by `s2sim view`.
#
#   bash scripts/screenshot.sh [SCENE.json] [OUT.png]
#
# Defaults: ../shared/golden/navsim-v1.1/lead_vehicle_000.json (at-fault collision at 2.4 s) → docs/viewer.png.
# Needs: a `--features viewer` build (built here if $S2SIM is not set and the binary is missing), .venv with
# rerun-sdk (scripts/setup.sh), and the X/Vulkan packages below (installed with apt-get when missing; root).
# The viewer renders with Vulkan llvmpipe; it exits non-zero (a panic after saving) even when the PNG is written,
# so success is judged by the file. The viewer opens looping 0.1 s around $S2SIM_FOCUS_TIME (default 2.4 s, the
# collision); the exact frame still depends on playback, so the image is not a golden one.
set -euo pipefail
cd "$(dirname "$0")/.."
SCENE="${1:-../shared/golden/navsim-v1.1/lead_vehicle_000.json}"
OUT="${2:-docs/viewer.png}"
DISPLAY_NUM="${S2SIM_XVFB_DISPLAY:-97}"
PORT="${S2SIM_RERUN_PORT:-9878}"
SIZE="${S2SIM_WINDOW_SIZE:-1280x800}"
FOCUS="${S2SIM_FOCUS_TIME:-2.4}"   # scene time the viewer opens at (lead_vehicle_000: the collision)

# 1. System packages (Xvfb, Mesa's software Vulkan, fonts).
PKGS="xvfb xauth mesa-vulkan-drivers libgl1-mesa-dri libegl1 libgl1 libvulkan1 fonts-dejavu-core"
missing=""
for p in $PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "screenshot: installing$missing"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing
fi

# 2. The viewer binary itself (not the Python wrapper .venv/bin/rerun, which leaves its child running if killed).
VIEWER="$(.venv/bin/python -c 'import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), "rerun"))' 2>/dev/null || true)"
if [ ! -x "$VIEWER" ]; then
  echo "screenshot: no rerun viewer in .venv; run scripts/setup.sh first" >&2
  exit 1
fi
"$VIEWER" analytics disable >/dev/null 2>&1 || true

# 3. The recording (building s2sim with the feature when the binary lacks it).
S2SIM="${S2SIM:-${CARGO_TARGET_DIR:-target}/release/s2sim}"
TMP="$(mktemp -d)"
XVFB_PID=""
cleanup() {
  if [ -n "$XVFB_PID" ]; then kill "$XVFB_PID" 2>/dev/null || true; fi
  rm -rf "$TMP"
}
trap cleanup EXIT
if ! "$S2SIM" view "$SCENE" --out "$TMP/scene.rrd" --focus-time "$FOCUS"; then
  echo "screenshot: building s2sim with --features viewer"
  cargo build --release --features viewer
  "$S2SIM" view "$SCENE" --out "$TMP/scene.rrd" --focus-time "$FOCUS"
fi

# 4. Xvfb and the viewer; --bind keeps its gRPC port local.
Xvfb ":$DISPLAY_NUM" -screen 0 "${SIZE}x24" -nolisten tcp >/dev/null 2>&1 &
XVFB_PID=$!
sleep 1
mkdir -p "$(dirname "$OUT")"
rm -f "$OUT"
DISPLAY=":$DISPLAY_NUM" timeout 120 "$VIEWER" "$TMP/scene.rrd" --bind 127.0.0.1 --port "$PORT" \
  --hide-welcome-screen --window-size "$SIZE" --screenshot-to "$OUT" >"$TMP/viewer.log" 2>&1 || true
if [ ! -s "$OUT" ]; then
  echo "screenshot: the viewer wrote no image; its log:" >&2
  cat "$TMP/viewer.log" >&2
  exit 1
fi
echo "screenshot: wrote $OUT"
