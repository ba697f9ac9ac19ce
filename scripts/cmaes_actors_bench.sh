#!/usr/bin/env bash
# BENCHMARKS.md "CMA-ES over actor processes": a CMA-ES config over 1, 2 and 4 actor processes (and
# one actor thread for reference), with the same seed: generations per second, env steps per second,
# the evaluations told, the batches lost on the way (must be 0) and the scores dropped (a candidate
# scored twice: the work-stealing's cost), and whether every run is the same run (its per-generation
# fitnesses, step sizes and final evaluation equal across actor counts, as they must be).
# Usage: scripts/cmaes_actors_bench.sh [CONFIG] [-- EXTRA hive train ARGS]
#   e.g. scripts/cmaes_actors_bench.sh configs/double-pendulum-cmaes.toml -- --steps 300000
#   a smoke run: scripts/cmaes_actors_bench.sh configs/pendulum-cmaes.toml -- --steps 20000
# (needs `cargo build --release` first)
set -euo pipefail
cd "$(dirname "$0")/.."
config=configs/double-pendulum-cmaes.toml
if [[ $# -gt 0 && $1 != "--" ]]; then config=$1; shift; fi
[[ ${1:-} == "--" ]] && shift
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
target/release/hive train "$config" --set transport=threads --set actors=1 "$@" -q \
  --run-dir "$out/threads-1" >/dev/null
for n in 1 2 4; do
  target/release/hive train "$config" --actors "$n" "$@" -q --run-dir "$out/processes-$n" >/dev/null
done
python3 - "$out" "$config" <<'PY'
import csv, json, sys
out, config = sys.argv[1], sys.argv[2]
learned = ["cmaes/best_fitness", "cmaes/mean_fitness", "cmaes/sigma", "cmaes/evaluations"]
def run(name):
    d = f"{out}/{name}"
    j = json.load(open(f"{d}/summary.json"))
    rows = list(csv.DictReader(open(f"{d}/metrics.csv")))
    return j, rows
ref_j, ref_rows = run("threads-1")
print(f"{config}: {len(ref_rows)} generations, {ref_j['env_steps']} env steps, popsize "
      f"{ref_rows[-1]['cmaes/popsize']}")
print("| actors | wall s | generations/s | env steps/s | evaluations | lost | scores dropped | same run |")
print("|---|---:|---:|---:|---:|---:|---:|---|")
for name in ["threads-1", "processes-1", "processes-2", "processes-4"]:
    j, rows = run(name)
    same = [[r[k] for k in learned] for r in rows] == [[r[k] for k in learned] for r in ref_rows] \
        and j["eval_return_mean"] == ref_j["eval_return_mean"]
    kind, n = name.split("-")
    print(f"| {n} {'thread' if kind == 'threads' else 'process'}{'es' if n != '1' else ''} | "
          f"{j['wall_s']:.2f} | {len(rows) / j['wall_s']:.2f} | {j['steps_per_s']:.0f} | "
          f"{rows[-1]['cmaes/evaluations']} | {j.get('lost_batches', 0)} | {j.get('stale_batches', 0)} | "
          f"{'yes' if same else 'NO'} |")
PY
