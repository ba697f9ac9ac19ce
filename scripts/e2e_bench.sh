#!/usr/bin/env bash
# End-to-end PPO CartPole (rl-zoo hyper-parameters, 100k steps): the in-process run against actor
# processes over shared memory, sync and async, interleaved for ROUNDS rounds so every variant sees the
# same machine load. Prints one table row per variant: median steps/s, ratio to the in-process run,
# eval mean of every round, lost and stale batches.
# Usage: scripts/e2e_bench.sh [ROUNDS] [SEED]   (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
seed=${2:-1}
out=$(mktemp -d)
cfg=configs/cartpole-ppo.toml
variants=(
  "in-process, 1 thread x 8 envs|"
  "in-process, 2 threads x 4 envs|--set actors=2 --set num_envs=4"
  "2 processes x 4 envs, sync|--actors 2 --envs-per-actor 4"
  "2 processes x 4 envs, async|--actors 2 --envs-per-actor 4 --set ppo.mode=\"async\""
  "2 processes x 4 envs, async + V-trace|--actors 2 --envs-per-actor 4 --set ppo.mode=\"async\" --set ppo.vtrace=true"
)
for r in $(seq "$rounds"); do
  for i in "${!variants[@]}"; do
    args=${variants[$i]#*|}
    # shellcheck disable=SC2086
    target/release/hive train "$cfg" --seed "$seed" -q --run-dir "$out/v$i-r$r" $args \
      | sed "s/^/$i /" >> "$out/all.txt"
  done
done
python3 - "$out/all.txt" "${variants[@]}" <<'PY'
import json, statistics, sys
rows = {}
for line in open(sys.argv[1]):
    i, j = line.split(" ", 1)
    rows.setdefault(int(i), []).append(json.loads(j))
names = [v.split("|")[0] for v in sys.argv[2:]]
base = statistics.median(r["steps_per_s"] for r in rows[0])
print("| variant | steps/s (median) | vs in-process | eval mean per round | lost | stale |")
print("|---|---:|---:|---|---:|---:|")
for i, name in enumerate(names):
    rs = rows[i]
    sps = statistics.median(r["steps_per_s"] for r in rs)
    evals = ", ".join(f"{r['eval_return_mean']:.0f}" for r in rs)
    lost = sum(r.get("lost_batches", 0) for r in rs)
    stale = sum(r.get("stale_batches", 0) for r in rs)
    print(f"| {name} | {sps:,.0f} | {sps / base:.2f}x | {evals} | {lost} | {stale} |")
PY
