# Steps per second of MuJoCo's InvertedDoublePendulum-v5 in Gymnasium, random actions, resets included,
# one core. Prints one JSON line like `hive env bench`.
import json, sys, time
import gymnasium as gym
import numpy as np
seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
env = gym.make("InvertedDoublePendulum-v5")
rng = np.random.default_rng(0)
env.reset(seed=0)
low, high = env.action_space.low, env.action_space.high
steps, t0 = 0, time.perf_counter()
while True:
    for _ in range(1000):
        _, _, term, trunc, _ = env.step(rng.uniform(low, high).astype(np.float32))
        if term or trunc:
            env.reset()
    steps += 1000
    el = time.perf_counter() - t0
    if el >= seconds:
        break
print(json.dumps({"env": "InvertedDoublePendulum-v5", "steps_per_s": steps / el}))
