#!/usr/bin/env bash
# `hive play` under Xvfb, end to end: open the window on a virtual display, play it with real key
# events (xdotool), screenshot the display while it plays, let the episode end, and replay the
# recording with `hive eval --replay`: the returns must be the same.
#
#   scripts/play_under_xvfb.sh [OUT_DIR]     # OUT_DIR/screenshot-*.png, played.json, play.json, replay.json
#
# Needs (Debian): apt-get install xvfb xdotool x11-apps imagemagick libxcursor1
# HIVE names the binary (default target/release/hive: `cargo build --release` first).
set -euo pipefail
HIVE=${HIVE:-target/release/hive}
OUT=${1:-play-xvfb}
for tool in Xvfb xdotool xwd convert; do
    command -v "$tool" >/dev/null || { echo "missing $tool: apt-get install xvfb xdotool x11-apps imagemagick libxcursor1" >&2; exit 2; }
done
mkdir -p "$OUT"
# Xvfb picks a free display and writes its number once it accepts clients.
Xvfb -displayfd 3 -screen 0 800x600x24 -nolisten tcp 3>"$OUT/display" >/dev/null 2>&1 &
XVFB=$!
PLAY=
cleanup() { [ -n "$PLAY" ] && kill "$PLAY" 2>/dev/null; kill "$XVFB" 2>/dev/null || true; }
trap cleanup EXIT
for _ in $(seq 100); do [ -s "$OUT/display" ] && break; sleep 0.1; done
SCREEN=:$(cat "$OUT/display")
export DISPLAY=$SCREEN

# Basic with frame skip 4: 75 steps at most (300 tics), ~6 s at 12 steps/s while a key is held.
"$HIVE" play Fps-Basic-v0 --set fps.frame_skip=4 --seed 3 --record "$OUT/played.json" >"$OUT/play.json" &
PLAY=$!
WIN=$(timeout 30 xdotool search --sync --name "hive play") || { echo "no hive play window appeared" >&2; exit 1; }
xdotool windowfocus --sync "$WIN"
shot() { xwd -root -silent -display "$SCREEN" | convert xwd:- "$OUT/$1.png"; }
shot screenshot-start
# Walk right for a while, then left, then shoot until the episode ends (a kill or the time limit).
xdotool keydown Right; sleep 1.0; xdotool keyup Right
shot screenshot-right
xdotool keydown Left; sleep 0.5; xdotool keyup Left
xdotool keydown space
for _ in $(seq 300); do kill -0 "$PLAY" 2>/dev/null || break; sleep 0.1; done
xdotool keyup space 2>/dev/null || true
wait "$PLAY"
PLAY=
"$HIVE" eval --quiet --replay "$OUT/played.json" >"$OUT/replay.json"
python3 - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
played = json.load(open(f"{out}/play.json"))
replayed = json.loads(open(f"{out}/replay.json").read().splitlines()[-1])
assert played["episodes"] == 1, played
assert played["returns"] == replayed["returns"] and played["lengths"] == replayed["lengths"], (played, replayed)
print(f"played and replayed: return {played['returns'][0]} in {played['lengths'][0]} steps; screenshots in {out}/")
PY
