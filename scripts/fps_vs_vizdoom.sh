#!/usr/bin/env bash
# Frames per second of Hive's Fps-DefendTheCenter-v0 (`hive env bench`, frame skip 1, every frame
# rendered at 160x100) against ViZDoom's defend_the_center at 160x120 GRAY8 with one tic per action and
# get_state() every step (scripts/vizdoom_bench.py), both pinned to one core and alternated ROUNDS
# times. Prints the medians and the ratio (issue 12's target: >= 20x).
# Needs: pip install vizdoom; cargo build --release.
# Usage: scripts/fps_vs_vizdoom.sh [ROUNDS] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
seconds=${2:-5}
core=${HIVE_BENCH_CORE:-1}
out=$(mktemp)
for _ in $(seq "$rounds"); do
  taskset -c "$core" target/release/hive env bench Fps-DefendTheCenter-v0 --seconds "$seconds" --json | sed 's/^/hive /' >>"$out"
  taskset -c "$core" python3 scripts/vizdoom_bench.py "$seconds" | sed 's/^/vizdoom /' >>"$out"
done
python3 - "$out" <<'PY'
import json, statistics, sys
sides = {"hive": [], "vizdoom": []}
for line in open(sys.argv[1]):
    side, js = line.split(" ", 1)
    sides[side].append(json.loads(js)["frames_per_s"])
h, v = statistics.median(sides["hive"]), statistics.median(sides["vizdoom"])
print(f"| Fps-DefendTheCenter-v0 (hive env bench, 160x100) | {h:,.0f} |")
print(f"| ViZDoom defend_the_center (160x120 GRAY8, 1 tic, get_state) | {v:,.0f} |")
print(f"| ratio | {h / v:.1f}x |")
PY
