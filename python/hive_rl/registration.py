"""Every Hive env registered with Gymnasium as ``hive/<id>``, with a vector entry point, so
``gymnasium.make("hive/CartPole-v1")`` and ``gymnasium.make_vec("hive/CartPole-v1", 8,
vectorization_mode="vector_entry_point")`` build Hive's envs."""

import gymnasium

from hive_rl import _hive

NAMESPACE = "hive"


def ids() -> list[str]:
    """Every registered Hive id, in the order ``hive env list`` prints them."""
    return [entry[0] for entry in _hive.registry()]


def register() -> None:
    """Register every id (again is harmless). No ``max_episode_steps``: each env applies its own time
    limit, so Gymnasium adds no ``TimeLimit`` on top."""
    for env_id in ids():
        name = f"{NAMESPACE}/{env_id}"
        if name in gymnasium.registry:
            continue
        gymnasium.register(
            id=name,
            entry_point="hive_rl.env:HiveEnv",
            vector_entry_point="hive_rl.vector:HiveVectorEnv",
            kwargs={"env_id": env_id},
        )
