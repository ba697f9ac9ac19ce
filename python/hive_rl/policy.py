"""A trained Hive policy from Python: ``hive_rl.load(run_dir_or_checkpoint).act(obs)``, inference in Rust."""

import os
from typing import Any

import numpy as np

from hive_rl import _hive
from hive_rl.spaces import space_from


class Policy:
    """The checkpoint ``hive eval`` would act with: its network, after its observation normaliser."""

    def __init__(self, target: str | os.PathLike, seed: int = 0) -> None:
        self._p = _hive.Policy(os.fspath(target), seed)
        self.obs_shape = tuple(self._p.obs_shape)
        self.obs_dtype = np.dtype(self._p.obs_dtype)
        self.action_space = space_from(self._p.action_space())
        info = self._p.describe()
        self.checkpoint: str = info["checkpoint"]
        self.algo: str = info["algo"]
        self.env_id: str = info["env"]
        self.trained_env_steps: int = info["trained_env_steps"]

    def act(self, obs: Any, deterministic: bool = True):
        """The action for one observation, or ``(n,)`` / ``(n, dims)`` actions for a batch ``(n, *obs_shape)``.
        Greedy (argmax, the Gaussian mean, clipped to the bounds) unless ``deterministic=False``."""
        obs = np.ascontiguousarray(obs, dtype=self.obs_dtype)
        single = obs.shape == self.obs_shape
        actions = self._p.act_batch(obs[None] if single else obs, deterministic)
        return actions[0] if single else actions

    __call__ = act

    def __repr__(self) -> str:
        return f"Policy({self.algo} on {self.env_id}, {self.trained_env_steps} steps, {self.checkpoint})"


def load(target: str | os.PathLike, seed: int = 0) -> Policy:
    """The policy of a run directory (its newest checkpoint) or a checkpoint file; ``seed`` seeds the
    sampled actions of ``act(obs, deterministic=False)``."""
    return Policy(target, seed)
