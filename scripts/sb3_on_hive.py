#!/usr/bin/env python3
"""Stable-Baselines3's PPO with rl-zoo's CartPole settings on Hive's `hive/CartPole-v1` and on Gymnasium's
`CartPole-v1`, same seeds, same invocation: the final evaluation of each (target: 500 at 100k steps, as
on Gymnasium) and the wall time.

    pip install ./python stable-baselines3     # torch comes with SB3
    python3 scripts/sb3_on_hive.py --seeds 1 2 3              # the real run (100k steps each)
    python3 scripts/sb3_on_hive.py --steps 512 --seeds 1      # a smoke run

torch is limited to one thread; evaluation is SB3's `evaluate_policy`, 10 deterministic episodes on a
fresh env of the same id. Prints one JSON line per run, then a table.
"""
import argparse
import json
import time

import gymnasium

import hive_rl  # noqa: F401  (registers hive/<id> with Gymnasium)

# rl-baselines3-zoo hyperparams/ppo.yml, CartPole-v1
N_ENVS = 8
KWARGS = dict(n_steps=32, batch_size=256, gae_lambda=0.8, gamma=0.98, n_epochs=20, ent_coef=0.0)
LR, CLIP = 0.001, 0.2


def linear(x):
    return lambda progress_remaining: progress_remaining * x


def run(env_id, seed, steps, eval_episodes):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    torch.set_num_threads(1)
    env = make_vec_env(env_id, n_envs=N_ENVS, seed=seed)
    model = PPO("MlpPolicy", env, seed=seed, verbose=0, learning_rate=linear(LR), clip_range=linear(CLIP), **KWARGS)
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - start
    eval_env = gymnasium.make(env_id)
    eval_env.reset(seed=seed + 100_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=True)
    return dict(env=env_id, seed=seed, steps=steps, eval_mean=float(mean), eval_std=float(std),
                wall_s=round(wall, 2), steps_per_s=round(steps / wall, 1))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--eval-episodes", type=int, default=10)
    args = p.parse_args()
    rows = []
    for seed in args.seeds:
        for env_id in ["hive/CartPole-v1", "CartPole-v1"]:
            r = run(env_id, seed, args.steps, args.eval_episodes)
            print(json.dumps(r), flush=True)
            rows.append(r)
    print(f"\n{'env':<18} {'seed':>4} {'eval':>14} {'steps/s':>9}")
    for r in rows:
        print(f"{r['env']:<18} {r['seed']:>4} {r['eval_mean']:>8.1f} ±{r['eval_std']:<5.1f} {r['steps_per_s']:>9.1f}")


if __name__ == "__main__":
    main()
