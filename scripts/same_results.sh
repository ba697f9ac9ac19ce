#!/usr/bin/env bash
# Does this tree train exactly as OLD_COMMIT did? Builds OLD_COMMIT in a git worktree (its own target
# folder, kept between calls) and this tree, runs every case below with seed 1 in both, and compares
# metrics.csv (every column but the wall-clock ones) and the final weights (the checkpoint's `weights`
# and, for DQN, `target` sections of checkpoints/final.ckpt), bit for bit. The old tree's runs are cached
# in its folder (.same-results/), so later calls run only this tree's.
#
# Usage: scripts/same_results.sh OLD_COMMIT [CASE ...]   (cases: the names below; default: all)
# Exit 0 when every case matches; 1 with the first differing column or weight otherwise.
# The base of the "one driver and four seams" work is 96c296d.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
old=${1:?usage: scripts/same_results.sh OLD_COMMIT [CASE ...]}
shift
old_tree=${HIVE_OLD_TREE:-/tmp/hive-same-results-$(git rev-parse --short "$old")}
out=$(mktemp -d)

# name | config | extra arguments
cases=(
  "cartpole-ppo-threads|configs/cartpole-ppo.toml|"
  "cartpole-ppo-2proc|configs/cartpole-ppo.toml|--actors 2 --envs-per-actor 4"
  "cartpole-dqn|configs/cartpole-dqn.toml|"
  "pendulum-ppo|configs/pendulum-ppo.toml|"
  "acrobot-ppo|configs/acrobot-ppo.toml|"
  "drone-single|configs/drone-single.toml|"
)
wanted=("$@")

if [ ! -d "$old_tree" ]; then
  git worktree add --detach "$old_tree" "$old" >/dev/null
fi
git -C "$old_tree" checkout --quiet --detach "$old"
echo "== building $old in $old_tree" >&2
(cd "$old_tree" && cargo build --release --quiet -p hive-deploy)
echo "== building this tree" >&2
cargo build --release --quiet -p hive-deploy

fail=0
for c in "${cases[@]}"; do
  IFS='|' read -r name cfg args <<<"$c"
  if [ ${#wanted[@]} -gt 0 ] && [[ ! " ${wanted[*]} " =~ " $name " ]]; then continue; fi
  # The old tree's runs are deterministic: kept in its folder and reused by later calls.
  cache="$old_tree/.same-results/$name"
  if [ ! -f "$cache/done" ]; then
    rm -rf "$cache"
    mkdir -p "$(dirname "$cache")"
    # shellcheck disable=SC2086
    (cd "$old_tree" && target/release/hive train "$cfg" --seed 1 -q --run-dir "$cache" $args \
      >"$cache.json" 2>"$cache.err") || {
      echo "$name: the old tree's run failed:" >&2
      tail -5 "$cache.err" >&2
      fail=1
      continue
    }
    touch "$cache/done"
  fi
  # shellcheck disable=SC2086
  target/release/hive train "$cfg" --seed 1 -q --run-dir "$out/new-$name" $args \
    >"$out/new-$name.json" 2>"$out/new-$name.err" || {
    echo "$name: this tree's run failed:" >&2
    tail -5 "$out/new-$name.err" >&2
    fail=1
    continue
  }
  if python3 - "$old_tree" "$root" "$cache" "$out/new-$name" <<'PY'
import csv, glob, struct, sys

old_tree, new_tree, old_run, new_run = sys.argv[1:5]
# Columns that depend on the wall clock (or on how many processes the machine scheduled when).
WALL = {"wall_s", "time_s", "charts/SPS", "sps", "steps_per_s", "elapsed_s", "timestamp"}

def rows(run):
    with open(f"{run}/metrics.csv") as f:
        r = list(csv.DictReader(f))
    return r

def sections(path):
    """The checkpoint's sections as raw bytes (the format at the top of learner/src/checkpoint*): 8 bytes
    magic, u32 version, u32 CRC, u64 length, then (u32 name length, name, u64 size, bytes) each."""
    data = open(path, "rb").read()
    if data[:8] != b"HIVECKPT":
        sys.exit(f"{path}: not a Hive checkpoint")
    out, at = {}, 24
    while at < len(data):
        (n,) = struct.unpack_from("<I", data, at)
        name = data[at + 4 : at + 4 + n].decode()
        (size,) = struct.unpack_from("<Q", data, at + 4 + n)
        start = at + 12 + n
        out[name] = data[start : start + size]
        at = start + size
    return out

a, b = rows(old_run), rows(new_run)
if len(a) != len(b):
    sys.exit(f"metrics.csv: {len(a)} rows before, {len(b)} now")
cols = [c for c in a[0] if c not in WALL and not c.endswith("_s") and "time" not in c]
for c in cols:
    if c not in b[0]:
        sys.exit(f"metrics.csv: column {c} is gone")
for i, (x, y) in enumerate(zip(a, b)):
    for c in cols:
        if x[c] != y[c]:
            sys.exit(f"metrics.csv row {i + 1}, column {c}: {x[c]} before, {y[c]} now")
old_ck = glob.glob(f"{old_run}/checkpoints/final.ckpt") + glob.glob(f"{old_run}/**/*.ckpt", recursive=True)
new_ck = glob.glob(f"{new_run}/checkpoints/final.ckpt") + glob.glob(f"{new_run}/**/*.ckpt", recursive=True)
if not old_ck or not new_ck:
    sys.exit(f"no final checkpoint (before: {old_ck[:1]}, now: {new_ck[:1]})")
sa, sb = sections(old_ck[0]), sections(new_ck[0])
compared = []
for s in ("weights", "target"):
    if s in sa:
        if s not in sb:
            sys.exit(f"checkpoint section {s} is gone")
        if sa[s] != sb[s]:
            x, y = sa[s], sb[s]
            n = sum(x[i : i + 4] != y[i : i + 4] for i in range(0, len(x), 4)) if len(x) == len(y) else -1
            sys.exit(f"final {s} differ ({n} of {len(x) // 4} values)")
        compared.append(f"{s} {len(sa[s]) // 4}")
print(f"{len(a)} metrics rows x {len(cols)} columns, final {', '.join(compared)}: identical")
PY
  then
    echo "$name: same" >&2
  else
    echo "$name: DIFFERENT (runs kept in $out)" >&2
    fail=1
  fi
done
[ $fail = 0 ] && rm -rf "$out"
exit $fail
