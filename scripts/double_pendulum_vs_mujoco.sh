#!/usr/bin/env bash
# Env speed of CartDoublePendulum-v0 (`hive env bench`) against MuJoCo's InvertedDoublePendulum-v5 in
# Gymnasium (scripts/mujoco_idp_bench.py), random actions, resets included, both pinned to one core and
# alternated ROUNDS times so both see the same machine load. Prints the medians and the ratio.
# Needs: pip install "gymnasium[mujoco]"; cargo build --release.
# Usage: scripts/double_pendulum_vs_mujoco.sh [ROUNDS] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
seconds=${2:-5}
core=${HIVE_BENCH_CORE:-1}
out=$(mktemp)
for _ in $(seq "$rounds"); do
  taskset -c "$core" target/release/hive env bench CartDoublePendulum-v0 --seconds "$seconds" --json | sed 's/^/hive /' >>"$out"
  taskset -c "$core" python3 scripts/mujoco_idp_bench.py "$seconds" | sed 's/^/mujoco /' >>"$out"
done
python3 - "$out" <<'PY'
import json, statistics, sys
sides = {"hive": [], "mujoco": []}
for line in open(sys.argv[1]):
    side, js = line.split(" ", 1)
    sides[side].append(json.loads(js)["steps_per_s"])
h, m = statistics.median(sides["hive"]), statistics.median(sides["mujoco"])
print(f"| CartDoublePendulum-v0 (hive env bench) | {h:,.0f} |")
print(f"| InvertedDoublePendulum-v5 (Gymnasium, MuJoCo) | {m:,.0f} |")
print(f"| ratio | {h / m:,.0f}x |")
PY
