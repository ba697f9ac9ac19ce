#!/usr/bin/env bash
# One Hive env against a reference (a Python script printing one JSON line like `hive env bench`),
# both pinned to one core and alternated ROUNDS times so both see the same machine load; prints the
# medians of FIELD and the ratio. Used by scripts/double_pendulum_vs_mujoco.sh and fps_vs_vizdoom.sh.
# Usage: scripts/side_by_side.sh HIVE_ENV_ID REFERENCE_SCRIPT FIELD ROUNDS SECONDS
set -euo pipefail
cd "$(dirname "$0")/.."
env_id=$1 reference=$2 field=$3 rounds=$4 seconds=$5
core=${HIVE_BENCH_CORE:-1}
out=$(mktemp)
for _ in $(seq "$rounds"); do
  taskset -c "$core" target/release/hive env bench "$env_id" --seconds "$seconds" --json | sed 's/^/hive /' >>"$out"
  taskset -c "$core" python3 "$reference" "$seconds" | sed 's/^/reference /' >>"$out"
done
python3 - "$out" "$field" <<'PY'
import json, statistics, sys
path, field = sys.argv[1], sys.argv[2]
sides, names = {"hive": [], "reference": []}, {}
for line in open(path):
    side, js = line.split(" ", 1)
    row = json.loads(js)
    sides[side].append(row[field])
    names[side] = row["env"]
h, r = statistics.median(sides["hive"]), statistics.median(sides["reference"])
print(f"| {names['hive']} (hive env bench) | {h:,.0f} |")
print(f"| {names['reference']} | {r:,.0f} |")
print(f"| ratio | {h / r:,.1f}x |")
PY
