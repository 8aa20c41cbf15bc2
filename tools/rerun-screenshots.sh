#!/usr/bin/env bash
# Screenshots of the default Rerun views, for docs/rerun.md (not part of the tests or CI):
#   tools/rerun-screenshots.sh [OUT_DIR]        default OUT_DIR: tools/screenshots
#
# Records an evaluation (tools/results/full/policies/a2c-s0, two 60 s drives on town1) and a
# small A2CfDoC training (10 demonstrations, 2k pre-training updates, 20k env steps, a trust
# check every 5k), opens each in the Rerun viewer of the pinned version on a virtual X
# display, and saves what the viewer shows as it opens: the first episode tab of the
# evaluation, and the training tab and first trust check's tab of the training.
#
# Needs, besides the project's set-up: Xvfb, a Vulkan or OpenGL driver (Mesa's CPU ones do:
# lavapipe, llvmpipe), xdotool and ImageMagick's `convert`. Debian/Ubuntu:
#   apt-get install xvfb mesa-vulkan-drivers xdotool imagemagick
# The viewer (rerun-sdk==0.36.3, the version of the `rerun` crate) goes into its own virtual
# environment under target/, away from the project's .venv.
#
# The clicks are by position in a 1600x900 window (TWIN_CLICKS below): if the layout changes,
# check the trust check's screenshot and move them.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
OUT="${1:-tools/screenshots}"
WORK=target/rerun-screenshots
VIEWER_VENV=target/rerun-viewer-venv
W=1600
H=900
# Seconds from starting the viewer to the screenshot: loading, then the start-up
# notifications ("software rasterizer detected", ...) fading out.
SETTLE="${SETTLE:-25}"
# For the trust check's screenshot, in the training recording's 1600x900 window: the second
# trust check's tab, the timeline menu and its `episode_time` entry, pause, then 5 s into
# the drives (the Explorer, faster, pulling ahead of the Expert; it leaves the road at 7 s).
TWIN_CLICKS="${TWIN_CLICKS:-390,36 150,885 168,786 19,885 360,885}"
DISPLAY_NUMBER="${DISPLAY_NUMBER:-97}"
# The viewer's gRPC port: not Rerun's default 9876, so that a viewer the user has open (or
# one that `--rerun-spawn` would connect to) is left alone.
PORT="${PORT:-9897}"

need() {
  command -v "$1" >/dev/null || {
    echo "rerun-screenshots: \`$1\` not found (Debian/Ubuntu: apt-get install $2)" >&2
    exit 1
  }
}
need Xvfb xvfb
need xdotool xdotool
need convert imagemagick

if [ ! -x "$VIEWER_VENV/bin/rerun" ]; then
  python3 -m venv "$VIEWER_VENV"
  "$VIEWER_VENV/bin/pip" install --quiet rerun-sdk==0.36.3
fi

# The viewer itself (the venv's `rerun` is a Python wrapper that would outlive a kill).
RERUN_BIN="$(ls "$VIEWER_VENV"/lib/python3*/site-packages/rerun_sdk/rerun_cli/rerun)"
# Whatever is still running when the script ends, normally or not.
PIDS=()
trap 'kill "${PIDS[@]}" 2>/dev/null || true' EXIT

rm -rf "$WORK"
mkdir -p "$WORK" "$OUT"
tools/run.sh eval --policy tools/results/full/policies/a2c-s0 --town town1 --episodes 2 \
  --seed 5 --config tools/results/full/duration.toml --rerun "$WORK/eval.rrd"
tools/run.sh collect --town town1 --episodes 10 --noise -o "$WORK/demos"
tools/run.sh train --algo a2cfdoc --town town1 --demos "$WORK/demos" --out "$WORK/run" \
  --quiet --rerun "$WORK/train.rrd" \
  --set fd.pretrain_updates=2000 --set env_steps=20000 --set log.eval_episodes=2 \
  --set 'doc.trust.window={ steps = 5000 }'

# capture PNG: the viewer's own screenshot of what it shows (over its gRPC port; the X
# server's copy of a Vulkan window is black here), halved to 1600x900.
capture() {
  local big="$WORK/capture.png"
  rm -f "$big"
  "$VIEWER_VENV/bin/python" -c 'import sys
from rerun.experimental import ViewerClient
ViewerClient.connect(f"rerun+http://127.0.0.1:{sys.argv[2]}/proxy").save_screenshot(sys.argv[1])' \
    "$ROOT/$big" "$PORT"
  for _ in $(seq 60); do
    [ -s "$big" ] && break
    sleep 1
  done
  sleep 1
  convert "$big" -resize "${W}x${H}" "$1"
}

# shot RRD PNG [CLICKS PNG2]: opens RRD, saves what the viewer shows to PNG; with CLICKS
# ("x,y x,y ..."), then clicks there in turn and saves the result to PNG2.
shot() {
  local display=":$DISPLAY_NUMBER"
  # A screen larger than the window, so the pointer can rest off it (no hover tooltips).
  Xvfb "$display" -screen 0 "$((W + 100))x$((H + 100))x24" -nolisten tcp &
  local xvfb=$!
  PIDS+=("$xvfb")
  sleep 2
  # A fresh state directory: what an earlier viewer saved (view states, layouts) stays out.
  rm -rf "$WORK/viewer-state"
  DISPLAY="$display" WINIT_X11_SCALE_FACTOR=1 XDG_DATA_HOME="$ROOT/$WORK/viewer-state" \
    "$RERUN_BIN" --port "$PORT" --window-size "${W}x${H}" "$1" >"$WORK/viewer.log" 2>&1 &
  local viewer=$!
  PIDS+=("$viewer")
  sleep "$SETTLE"
  DISPLAY="$display" xdotool mousemove "$((W + 50))" "$((H + 50))"
  sleep 1
  capture "$2"
  if [ $# -ge 4 ]; then
    for xy in $3; do
      DISPLAY="$display" xdotool mousemove "${xy%,*}" "${xy#*,}" click 1
      sleep 2
    done
    DISPLAY="$display" xdotool mousemove "$((W + 50))" "$((H + 50))"
    sleep 5
    capture "$4"
  fi
  kill "$viewer" "$xvfb" 2>/dev/null || true
  wait "$viewer" "$xvfb" 2>/dev/null || true
}

shot "$WORK/eval.rrd" "$OUT/rerun-eval-episode.png"
shot "$WORK/train.rrd" "$OUT/rerun-train-curves.png" "$TWIN_CLICKS" \
  "$OUT/rerun-train-trust-check.png"
echo "screenshots in $OUT:"
ls -l "$OUT"
