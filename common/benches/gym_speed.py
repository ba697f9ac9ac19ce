#!/usr/bin/env python3
"""Gymnasium's own single-env speed (steps/s) for the envs Hive reimplements; prints one JSON object.

Run by `cargo bench -p hive-common --bench envs -- --gym`. Same protocol as the Rust bench:
`gym.make(id)` (with its wrappers), pre-generated random actions, reset on episode end, best of 5.
"""
import json
import time

import gymnasium as gym
import numpy as np

N = 30_000


def speed(env_id):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    if isinstance(env.action_space, gym.spaces.Discrete):
        actions = [int(a) for a in rng.integers(0, env.action_space.n, N)]
    else:
        lo, hi = env.action_space.low * 1.2, env.action_space.high * 1.2
        actions = [np.array(a, dtype=np.float32) for a in rng.uniform(lo, hi, (N, 1))]
    env.reset(seed=0)
    best = 0.0
    for _ in range(5):
        t = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        best = max(best, N / (time.perf_counter() - t))
    return best


print(json.dumps({i: speed(i) for i in ["CartPole-v1", "Acrobot-v1", "Pendulum-v1", "MountainCarContinuous-v0"]}))
