#!/usr/bin/env python3
"""Speed from Python, side by side in one invocation (BENCHMARKS.md):

1. `hive_rl.make_vec("CartPole-v1", N)` against EnvPool's N-env CartPole and Gymnasium's SyncVectorEnv:
   vector steps/s and env steps/s from a Python loop with random actions (drawn beforehand), and ratios.
2. Policy inference: `hive_rl.load(RUN).act(obs)` against the same MLP (the run's `ppo.hidden` and
   activation, separate policy and value nets as Hive's) in PyTorch, for one observation and a batch of N.

    pip install ./python envpool torch
    python3 scripts/python_vec_bench.py --run runs/cartpole-ppo-...      # the real run
    python3 scripts/python_vec_bench.py --steps 200 --repeat 1 --run RUN  # a smoke run

Without `--run`, a tiny PPO run is trained first with `hive train` (target/release/hive) into runs/.
EnvPool or torch missing: that column says so and the rest still runs. torch uses one thread, as Hive's
inference does.
"""
import argparse
import json
import os
import pathlib
import subprocess
import time
import tomllib

import numpy as np

import hive_rl

REPO = pathlib.Path(__file__).resolve().parents[1]


def best_of(repeat, fn):
    """The best of `repeat` timings of fn() (seconds)."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_envs(n, steps, repeat):
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, size=(steps, n))
    out = {}

    def loop(envs, step):
        envs.reset(seed=0)

        def run():
            for a in actions:
                step(a)
        return run

    hive = hive_rl.make_vec("CartPole-v1", n)
    out["hive"] = best_of(repeat, loop(hive, hive.step))
    import gymnasium
    sync = gymnasium.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync")
    out["gymnasium_sync"] = best_of(repeat, loop(sync, sync.step))
    try:
        import envpool
        pool = envpool.make("CartPole-v1", env_type="gymnasium", num_envs=n, seed=0)
        out["envpool"] = best_of(repeat, loop(pool, pool.step))
    except ImportError as e:
        out["envpool"] = f"not installed ({e})"
    rows = {}
    for name, t in out.items():
        rows[name] = t if isinstance(t, str) else {"env_steps_per_s": round(steps * n / t), "vector_steps_per_s": round(steps / t)}
    ratios = {f"hive_vs_{k}": round(out[k] / out["hive"], 2) for k in out if k != "hive" and not isinstance(out[k], str)}
    return {"num_envs": n, "steps": steps, "results": rows, "ratios": ratios}


def tiny_run():
    run = REPO / "runs" / f"python-bench-{os.getpid()}"
    subprocess.run([str(REPO / "target" / "release" / "hive"), "train", "configs/cartpole-ppo.toml", "--steps", "2048",
                    "--quiet", "--run-dir", str(run)], check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    return run


def torch_mlp(obs_dim, hidden, activation, actions):
    import torch
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[activation]

    def mlp(out):
        layers, width = [], obs_dim
        for h in hidden:
            layers += [torch.nn.Linear(width, h), act()]
            width = h
        return torch.nn.Sequential(*layers, torch.nn.Linear(width, out))
    return mlp(actions), mlp(1)


def bench_policy(run, n, calls, repeat):
    policy = hive_rl.load(run)
    cfg = tomllib.loads((pathlib.Path(policy.checkpoint).parents[1] / "config.toml").read_text())
    hidden, activation = cfg["ppo"]["hidden"], cfg["ppo"]["activation"]
    envs = hive_rl.make_vec(policy.env_id, n)
    batch, _ = envs.reset(seed=0)
    one = batch[0]
    out = {"run": str(run), "hidden": hidden, "activation": activation, "batch": n, "calls": calls}
    hive = {
        "one": best_of(repeat, lambda: [policy.act(one) for _ in range(calls)]),
        "batch": best_of(repeat, lambda: [policy.act(batch) for _ in range(calls)]),
    }
    out["hive_calls_per_s"] = {k: round(calls / t) for k, t in hive.items()}
    try:
        import torch
        torch.set_num_threads(1)
        pi, vf = torch_mlp(one.shape[0], hidden, activation, policy.action_space.n)

        def act(x):
            with torch.no_grad():
                t = torch.from_numpy(x)
                vf(t)  # Hive's forward computes the value too
                return pi(t).argmax(-1).numpy()
        t1, tb = one[None], batch
        times = {"one": best_of(repeat, lambda: [act(t1) for _ in range(calls)]),
                 "batch": best_of(repeat, lambda: [act(tb) for _ in range(calls)])}
        out["torch_calls_per_s"] = {k: round(calls / t) for k, t in times.items()}
        out["ratios"] = {f"hive_vs_torch_{k}": round(times[k] / hive[k], 2) for k in hive}
    except ImportError as e:
        out["torch"] = f"not installed ({e})"
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=20_000, help="vector steps per timing")
    p.add_argument("--calls", type=int, default=20_000, help="policy calls per timing")
    p.add_argument("--repeat", type=int, default=3, help="timings per contender (the best counts)")
    p.add_argument("--run", help="a PPO CartPole run directory or checkpoint (default: train a tiny one)")
    args = p.parse_args()
    print(json.dumps({"envs": bench_envs(args.num_envs, args.steps, args.repeat)}), flush=True)
    run = args.run or tiny_run()
    print(json.dumps({"policy": bench_policy(run, args.num_envs, args.calls, args.repeat)}), flush=True)


if __name__ == "__main__":
    main()
