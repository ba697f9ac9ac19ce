#!/usr/bin/env bash
# Speed of this tree against OLD_COMMIT, side by side in one invocation: `hive bench --baseline` (the
# transport) and end-to-end PPO CartPole (in-process, and 2 actor processes), the old and new binaries
# alternated for ROUNDS rounds so both see the same machine load. Prints the median of each side and
# new/old. Builds OLD_COMMIT the way scripts/same_results.sh does (same worktree).
# Usage: scripts/old_new_bench.sh OLD_COMMIT [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
old=${1:?usage: scripts/old_new_bench.sh OLD_COMMIT [ROUNDS]}
rounds=${2:-5}
old_tree=${HIVE_OLD_TREE:-/tmp/hive-same-results-$(git rev-parse --short "$old")}
if [ ! -d "$old_tree" ]; then
  git worktree add --detach "$old_tree" "$old" >/dev/null
fi
git -C "$old_tree" checkout --quiet --detach "$old"
(cd "$old_tree" && cargo build --release --quiet -p hive-deploy)
cargo build --release --quiet -p hive-deploy
out=$(mktemp -d)
# name | arguments | JSON field (steps per second)
variants=(
  "hive bench --actors 2 --duration 5 (shm)|bench --actors 2 --duration 5 --baseline --json|env_steps_per_s"
  "hive bench --baseline (threads, no IPC)|bench --actors 2 --duration 5 --baseline --json|baseline_env_steps_per_s"
  "PPO CartPole 100k, in-process|train configs/cartpole-ppo.toml --seed 1 -q|steps_per_s"
  "PPO CartPole 100k, 2 processes x 4 envs|train configs/cartpole-ppo.toml --seed 1 -q --actors 2 --envs-per-actor 4|steps_per_s"
)
# The two bench rows come from one bench call: run it once per side and round.
calls=(0 2 3)
for r in $(seq "$rounds"); do
  for i in "${calls[@]}"; do
    IFS='|' read -r _ args _ <<<"${variants[$i]}"
    for side in old new; do
      if [ $side = old ]; then bin=$old_tree/target/release/hive; else bin=target/release/hive; fi
      run_dir=()
      [[ $args == train* ]] && run_dir=(--run-dir "$out/$side-$i-$r")
      # shellcheck disable=SC2086
      "$bin" $args "${run_dir[@]}" 2>/dev/null | tail -1 | sed "s/^/$side $i /" >>"$out/all.txt"
    done
  done
done
python3 - "$out/all.txt" "${variants[@]}" <<'PY'
import json, statistics, sys
rows = {}
for line in open(sys.argv[1]):
    side, i, j = line.split(" ", 2)
    rows.setdefault((side, int(i)), []).append(json.loads(j))
print("| what | old (median) | new (median) | new / old |")
print("|---|---:|---:|---:|")
for i, v in enumerate(sys.argv[2:]):
    name, _, field = v.split("|")
    src = 0 if i == 1 else i  # the baseline row is read from the bench call's JSON
    med = {s: statistics.median(r[field] for r in rows[(s, src)]) for s in ("old", "new")}
    print(f"| {name} | {med['old']:,.0f} | {med['new']:,.0f} | {med['new'] / med['old']:.3f} |")
PY
rm -rf "$out"
