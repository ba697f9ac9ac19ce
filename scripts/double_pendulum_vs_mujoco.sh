#!/usr/bin/env bash
# Env speed of CartDoublePendulum-v0 (`hive env bench`) against MuJoCo's InvertedDoublePendulum-v5 in
# Gymnasium (scripts/mujoco_idp_bench.py), random actions, resets included, one core, alternated.
# Needs: pip install "gymnasium[mujoco]"; cargo build --release.
# Usage: scripts/double_pendulum_vs_mujoco.sh [ROUNDS] [SECONDS]
exec "$(dirname "$0")/side_by_side.sh" CartDoublePendulum-v0 scripts/mujoco_idp_bench.py steps_per_s "${1:-3}" "${2:-5}"
