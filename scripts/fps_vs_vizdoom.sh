#!/usr/bin/env bash
# Frames per second of Fps-DefendTheCenter-v0 (`hive env bench`, frame skip 1, every frame rendered at
# 160x100) against ViZDoom's defend_the_center at 160x120 GRAY8 with one tic per action and
# get_state() every step (scripts/vizdoom_bench.py), one core, alternated (issue 12's target: >= 20x).
# Needs: pip install vizdoom; cargo build --release.
# Usage: scripts/fps_vs_vizdoom.sh [ROUNDS] [SECONDS]
exec "$(dirname "$0")/side_by_side.sh" Fps-DefendTheCenter-v0 scripts/vizdoom_bench.py frames_per_s "${1:-3}" "${2:-5}"
