"""Hive's environments and trained policies from Python.

- ``hive_rl.make(env_id, **options)``: a ``gymnasium.Env`` stepped in Rust; ``options`` are the keys of
  the env's config section (``make("Fps-Basic-v0", frame_skip=4)`` is ``[fps] frame_skip = 4``).
- ``hive_rl.make_vec(env_id, num_envs, **options)``: a ``gymnasium.vector.VectorEnv`` stepping all its
  envs in one Rust call (next-step autoreset, ``info["episode"]`` as ``RecordEpisodeStatistics``).
- ``hive_rl.load(run_dir_or_checkpoint)``: a trained policy, ``policy.act(obs)``.

Every id is also registered with Gymnasium as ``hive/<id>`` (``gymnasium.make("hive/CartPole-v1")``).
Whatever Hive refuses raises ``hive_rl.HiveError`` (a ``ValueError``) with the ``hive`` command's message.
"""

from hive_rl._hive import HiveError
from hive_rl.env import HiveEnv, make
from hive_rl.policy import Policy, load
from hive_rl.registration import ids, register
from hive_rl.vector import HiveVectorEnv, make_vec

__all__ = ["HiveEnv", "HiveError", "HiveVectorEnv", "Policy", "ids", "load", "make", "make_vec", "register"]

register()
