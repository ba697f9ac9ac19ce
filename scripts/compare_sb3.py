#!/usr/bin/env python3
"""Side by side: Hive vs Stable-Baselines3 at rl-zoo's hyper-parameters, same machine, same invocation.

    pip install stable-baselines3 gymnasium   # torch comes with it
    cargo build --release
    python3 scripts/compare_sb3.py --task ppo-cartpole --seeds 1 2 3

For every task and seed it runs `hive train <config> --seed S -q` and the same experiment in SB3
(torch limited to one thread, as Hive uses one core for the learner), then prints one JSON line per run
and a table with the steps/s ratio. Evaluation on both sides: 10 deterministic episodes at the end.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HIVE = os.path.join(os.path.dirname(__file__), "..", "target", "release", "hive")
CONFIGS = os.path.join(os.path.dirname(__file__), "..", "configs")

TASKS = {
    # rl-baselines3-zoo hyperparams/ppo.yml and dqn.yml
    "ppo-cartpole": dict(config="cartpole-ppo.toml", env="CartPole-v1", algo="ppo", steps=100_000, n_envs=8,
                         kwargs=dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20,
                                     ent_coef=0.0, learning_rate="lin_0.001", clip_range="lin_0.2")),
    "dqn-cartpole": dict(config="cartpole-dqn.toml", env="CartPole-v1", algo="dqn", steps=50_000, n_envs=1,
                         kwargs=dict(learning_rate=2.3e-3, batch_size=64, buffer_size=100_000, learning_starts=1000,
                                     gamma=0.99, target_update_interval=10, train_freq=256, gradient_steps=128,
                                     exploration_fraction=0.16, exploration_final_eps=0.04,
                                     policy_kwargs=dict(net_arch=[256, 256]))),
    "ppo-pendulum": dict(config="pendulum-ppo.toml", env="Pendulum-v1", algo="ppo", steps=100_000, n_envs=4,
                         kwargs=dict(n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0,
                                     learning_rate=1e-3, clip_range=0.2, use_sde=True, sde_sample_freq=4)),
}


def linear(x):
    return lambda progress_remaining: progress_remaining * x


def run_hive(task, seed):
    out = subprocess.run([HIVE, "train", os.path.join(CONFIGS, task["config"]), "--seed", str(seed), "-q",
                          "--run-dir", f"/tmp/compare-hive-{task['config']}-{seed}-{os.getpid()}"],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def run_sb3(task, seed):
    import torch
    torch.set_num_threads(1)
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    kwargs = dict(task["kwargs"])
    for k, v in list(kwargs.items()):
        if isinstance(v, str) and v.startswith("lin_"):
            kwargs[k] = linear(float(v[4:]))
    env = make_vec_env(task["env"], n_envs=task["n_envs"], seed=seed)
    cls = PPO if task["algo"] == "ppo" else DQN
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=task["steps"])
    wall = time.perf_counter() - t0
    eval_env = make_vec_env(task["env"], n_envs=1, seed=seed + 100_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True)
    steps = model.num_timesteps
    return dict(env_steps=steps, wall_s=round(wall, 3), steps_per_s=round(steps / wall),
                eval_return_mean=float(mean), eval_return_std=float(std))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", choices=sorted(TASKS), action="append")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--skip-sb3", action="store_true")
    args = ap.parse_args()
    rows = []
    for name in args.task or sorted(TASKS):
        task = TASKS[name]
        for seed in args.seeds:
            h = run_hive(task, seed)
            s = None if args.skip_sb3 else run_sb3(task, seed)
            print(json.dumps(dict(task=name, seed=seed, hive=h, sb3=s)), flush=True)
            rows.append((name, seed, h, s))
    print(f"\n{'task':14} {'seed':>4} {'hive steps/s':>12} {'sb3 steps/s':>11} {'ratio':>6} "
          f"{'hive eval':>10} {'sb3 eval':>9} {'hive mean100@':>13}")
    for name, seed, h, s in rows:
        ss = s["steps_per_s"] if s else float("nan")
        se = s["eval_return_mean"] if s else float("nan")
        print(f"{name:14} {seed:>4} {h['steps_per_s']:>12.0f} {ss:>11.0f} {h['steps_per_s'] / ss:>6.1f} "
              f"{h['eval_return_mean']:>10.1f} {se:>9.1f} {str(h['first_step_mean100_at']):>13}")


if __name__ == "__main__":
    sys.exit(main())
