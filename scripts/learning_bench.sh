#!/usr/bin/env bash
# The learning benchmarks of BENCHMARKS.md: every shipped config, seeds 1-3, one JSON summary per run,
# then a table. Usage: scripts/learning_bench.sh [SEEDS...]   (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("${@:-1 2 3}")
out=$(mktemp -d)
for cfg in cartpole-ppo cartpole-dqn pendulum-ppo acrobot-ppo; do
  for s in ${seeds[@]}; do
    target/release/hive train "configs/$cfg.toml" --seed "$s" -q --run-dir "$out/$cfg-$s" | tee -a "$out/all.jsonl"
  done
done
# two actor processes of 4 envs each: the same PPO CartPole run over shared memory
for s in ${seeds[@]}; do
  target/release/hive train configs/cartpole-ppo.toml --actors 2 --envs-per-actor 4 --seed "$s" -q \
    --run-dir "$out/cartpole-ppo-2proc-$s" | tee -a "$out/all.jsonl"
done
python3 - "$out/all.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
print(f"\n| env | algo | transport | seed | eval mean ± std | mean-100 reached threshold at | steps/s |")
print("|---|---|---|---:|---:|---:|---:|")
for r in rows:
    print(f"| {r['env']} | {r['algo']} | {r.get('transport','threads')} x{r.get('actors',1)} | {r['seed']} | "
          f"{r['eval_return_mean']:.1f} ± {r['eval_return_std']:.1f} | {r['first_step_mean100_at']} | {r['steps_per_s']:.0f} |")
PY
