#!/usr/bin/env bash
# BENCHMARKS.md "DQN over shared memory", "Ape-X initial priorities": cartpole-dqn with prioritized
# replay over 2 actor processes, new transitions at the actors' |TD error| ("actor") or at the largest
# priority so far ("max"), alternating per seed so machine load hits both alike; then a table with wall
# time, steps/s, eval, the best mean-100 training return and the mean initial priority.
# Usage: scripts/dqn_apex_priorities_bench.sh [SEEDS...] [-- EXTRA hive train ARGS]
# (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=()
while [[ $# -gt 0 && $1 != "--" ]]; do seeds+=("$1"); shift; done
[[ ${1:-} == "--" ]] && shift
[[ ${#seeds[@]} -eq 0 ]] && seeds=(1 2 3)
out=$(mktemp -d)
for s in "${seeds[@]}"; do
  for p in actor max; do
    t0=$(date +%s.%N)
    target/release/hive train configs/cartpole-dqn.toml --actors 2 --set replay.kind=prioritized \
      --set replay.initial_priority=$p --seed "$s" "$@" -q --run-dir "$out/$p-$s" >/dev/null
    echo "$(date +%s.%N) - $t0" | bc > "$out/$p-$s/command_s"
  done
done
python3 - "$out" "${seeds[@]}" <<'PY'
import csv, json, sys
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | initial priority | command s | train s | steps/s | eval mean ± std | best mean-100 | mean initial / final max priority | lost |")
print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
for s in seeds:
    for p in ["actor", "max"]:
        d = f"{out}/{p}-{s}"
        j = json.load(open(f"{d}/summary.json"))
        rows = list(csv.DictReader(open(f"{d}/metrics.csv")))
        peak = max(float(r["charts/episodic_return"]) for r in rows if r["charts/episodic_return"])
        init = [float(r["replay/initial_priority"]) for r in rows if r.get("replay/initial_priority")]
        mx = float(rows[-1]["replay/max_priority"])
        init_s = f"{sum(init) / len(init):.2f}" if init else "(max)"
        cmd = float(open(f"{d}/command_s").read())
        print(f"| {s} | {p} | {cmd:.1f} | {j['wall_s']:.1f} | {j['steps_per_s']:.0f} | "
              f"{j['eval_return_mean']:.1f} ± {j['eval_return_std']:.1f} | {peak:.0f} | "
              f"{init_s} / {mx:.1f} | {j.get('lost_batches', '-')} |")
PY
