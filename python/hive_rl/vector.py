"""Many Hive envs as one ``gymnasium.vector.VectorEnv``, stepped together in Rust (``_hive.VecEnv``)."""

import time
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hive_rl import _hive
from hive_rl._hive import HiveError
from hive_rl.spaces import space_from


class HiveVectorEnv(VectorEnv):
    """``num_envs`` envs of ``env_id``, next-step autoreset (Gymnasium 1.x's default), with
    ``info["episode"]`` / ``info["_episode"]`` as ``gymnasium.wrappers.vector.RecordEpisodeStatistics``
    writes them. ``reset(seed=s)`` seeds env ``i`` with ``s + i``; a first ``reset()`` without a seed
    continues from seeds ``0 + i`` (Gymnasium's envs would draw theirs from the OS)."""

    def __init__(self, env_id: str, num_envs: int, **options: Any) -> None:
        self._v = _hive.VecEnv(env_id, num_envs, options)
        self.num_envs = num_envs
        self.single_observation_space = space_from(self._v.observation_space())
        self.single_action_space = space_from(self._v.action_space())
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
        self.render_mode = None
        self._continuous = isinstance(self.single_action_space, spaces.Box)
        self._starts = np.full(num_envs, time.perf_counter())
        self._prev_done: np.ndarray | None = None
        self.env_id = env_id

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise HiveError(f"seed must be an int (env i gets seed + i) or None, not {seed!r}")
        if options:
            raise HiveError(f"`{self.env_id}` takes no reset options (given {sorted(options)})")
        super().reset(seed=seed)
        obs = self._v.reset(None if seed is None else int(seed))
        self._starts[:] = time.perf_counter()
        self._prev_done = None
        return obs, {}

    def step(self, actions):
        dtype = np.float32 if self._continuous else np.int64
        obs, rewards, terminated, truncated, episodes = self._v.step(np.ascontiguousarray(actions, dtype=dtype))
        now = time.perf_counter()
        if self._prev_done is not None:
            self._starts[self._prev_done] = now  # those envs reset in this step
        info: dict[str, Any] = {}
        self._prev_done = None
        if episodes is not None:
            r, l, done = episodes
            t = np.where(done, np.round(now - self._starts, 6), 0.0)
            info["episode"] = {"r": r, "l": l, "t": t}
            info["_episode"] = done
            self._prev_done = done
        return obs, rewards, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        pass


def make_vec(env_id: str, num_envs: int, **options: Any) -> HiveVectorEnv:
    """``num_envs`` Hive envs of ``env_id`` as one ``gymnasium.vector.VectorEnv``."""
    return HiveVectorEnv(env_id, num_envs, **options)
