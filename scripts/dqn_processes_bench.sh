#!/usr/bin/env bash
# BENCHMARKS.md "DQN over shared memory": cartpole-dqn in-process (one actor thread) and with 2 actor
# processes, alternating per seed so machine load hits both alike; then a table with steps/s, eval,
# the best mean-100 training return and the policy lag. Usage: scripts/dqn_processes_bench.sh [SEEDS...]
# [-- EXTRA hive train ARGS]   (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=()
while [[ $# -gt 0 && $1 != "--" ]]; do seeds+=("$1"); shift; done
[[ ${1:-} == "--" ]] && shift
[[ ${#seeds[@]} -eq 0 ]] && seeds=(1 2 3)
out=$(mktemp -d)
for s in "${seeds[@]}"; do
  target/release/hive train configs/cartpole-dqn.toml --seed "$s" "$@" -q --run-dir "$out/threads-$s" >/dev/null
  target/release/hive train configs/cartpole-dqn.toml --actors 2 --seed "$s" "$@" -q --run-dir "$out/processes-$s" >/dev/null
done
python3 - "$out" "${seeds[@]}" <<'PY'
import csv, json, sys
out, seeds = sys.argv[1], sys.argv[2:]
print("| seed | transport | steps/s | ratio | eval mean ± std | best mean-100 | lag mean / max | lost |")
print("|---:|---|---:|---:|---:|---:|---:|---:|")
for s in seeds:
    base = None
    for t in ["threads", "processes"]:
        d = f"{out}/{t}-{s}"
        j = json.load(open(f"{d}/summary.json"))
        rows = list(csv.DictReader(open(f"{d}/metrics.csv")))
        peak = max(float(r["charts/episodic_return"]) for r in rows if r["charts/episodic_return"])
        lag = [float(r["charts/policy_lag"]) for r in rows if r["charts/policy_lag"]]
        lmax = max(float(r["charts/policy_lag_max"]) for r in rows if r["charts/policy_lag_max"])
        base = base or j["steps_per_s"]
        print(f"| {s} | {t} | {j['steps_per_s']:.0f} | {j['steps_per_s'] / base:.2f} | "
              f"{j['eval_return_mean']:.1f} ± {j['eval_return_std']:.1f} | {peak:.0f} | "
              f"{sum(lag) / len(lag):.2f} / {lmax:.0f} | {j.get('lost_batches', '-')} |")
PY
