#!/usr/bin/env bash
# Remote actors over Zenoh against the same count of local ones, side by side (issue 14):
#   scripts/remote_bench.sh [ACTORS_PER_HOST] [STEPS]
# Two network namespaces joined by a veth pair (made here, removed on exit): the learner in one, the
# actors' host in the other. Runs `hive train` (CartPole PPO, seed 1) twice with 1 local actor plus
# ACTORS_PER_HOST remote ones, then with 1 + ACTORS_PER_HOST local ones, and prints steps/s and the
# transport counts of each. Needs root, `ip` and a hive built with `--features zenoh`.
# What it does not measure yet: MB/s and latency percentiles per batch, and weights fan-out to N hosts
# (`hive bench` has no remote mode); see docs/research/zenoh.md.
set -euo pipefail
cd "$(dirname "$0")/.."
per_host=${1:-2}
steps=${2:-20000}
hive=target/release/hive
[ -x "$hive" ] || { echo "build first: cargo build --release --features hive-deploy/zenoh" >&2; exit 1; }
id=$$
l=hvb${id}l a=hvb${id}a
out=$(mktemp -d /tmp/hive-remote-bench-XXXX)
cleanup() { ip netns delete "$a" 2>/dev/null || true; ip netns delete "$l" 2>/dev/null || true; rm -rf "$out"; }
trap cleanup EXIT
ip netns add "$l"; ip netns add "$a"
ip -n "$l" link set lo up; ip -n "$a" link set lo up
ip link add "${l}0" netns "$l" type veth peer name "${a}0" netns "$a"
ip -n "$l" addr add 10.250.0.1/24 dev "${l}0"; ip -n "$a" addr add 10.250.0.2/24 dev "${a}0"
ip -n "$l" link set "${l}0" up; ip -n "$a" link set "${a}0" up
port=$((7447 + id % 1000))
cfg=configs/cartpole-ppo.toml

ip netns exec "$l" "$hive" train "$cfg" --seed 1 --steps "$steps" --actors 1 \
    --listen "tcp/0.0.0.0:$port" --remote-actors "$per_host" -q --run-dir "$out/remote" > "$out/remote.json" &
learner=$!
ip netns exec "$a" "$hive" actors --connect "tcp/10.250.0.1:$port" --count "$per_host" --host bench 2> "$out/host.err" &
host=$!
wait "$learner"; wait "$host" || true
ip netns exec "$l" "$hive" train "$cfg" --seed 1 --steps "$steps" --actors $((1 + per_host)) \
    -q --run-dir "$out/local" > "$out/local.json"

python3 - "$out" "$per_host" <<'PY'
import json, sys
out, n = sys.argv[1], sys.argv[2]
r = json.loads(open(f"{out}/remote.json").read().strip().splitlines()[-1])
l = json.loads(open(f"{out}/local.json").read().strip().splitlines()[-1])
print(f"{'':24}{'1 local + ' + n + ' remote':>22}{'1 + ' + n + ' local':>16}")
for k in ["steps_per_s", "wall_s", "lost_batches", "stale_batches", "rejected_batches", "eval_return_mean"]:
    print(f"{k:24}{str(r.get(k)):>22}{str(l.get(k)):>16}")
print(f"{'remote_actors / hosts':24}{str(r.get('remote_actors')) + ' / ' + str(r.get('remote_hosts')):>22}")
print(f"remote/local steps/s: {r['steps_per_s'] / max(l['steps_per_s'], 1):.2f}")
PY
