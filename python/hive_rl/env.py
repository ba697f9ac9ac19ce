"""One Hive env as a ``gymnasium.Env``: reset, step and render run in Rust (``_hive.Env``)."""

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from hive_rl import _hive
from hive_rl._hive import HiveError
from hive_rl.spaces import space_from


class HiveEnv(gymnasium.Env):
    """The registry env ``env_id``; ``options`` are the keys of its config section."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, env_id: str, render_mode: str | None = None, **options: Any) -> None:
        self._env = _hive.Env(env_id, options)
        self.observation_space = space_from(self._env.observation_space())
        self.action_space = space_from(self._env.action_space())
        self._continuous = isinstance(self.action_space, spaces.Box)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise HiveError(f"render_mode {render_mode!r}: Hive's envs render {self.metadata['render_modes']}")
        if render_mode is not None and not self._env.draws:
            raise HiveError(f"`{env_id}` does not draw itself (no render_mode)")
        self.render_mode = render_mode
        self.reward_range = (-float("inf"), float("inf"))

    @property
    def hive_id(self) -> str:
        return self._env.id

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise HiveError(f"`{self._env.id}` takes no reset options (given {sorted(options)})")
        return self._env.reset(seed), {}

    def step(self, action):
        if self._continuous:
            action = np.ascontiguousarray(action, dtype=np.float32).reshape(-1)
        obs, reward, terminated, truncated, success = self._env.step(action)
        info = {} if success is None else {"is_success": success}
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            return None
        return self._env.render()


def make(env_id: str, **options: Any) -> HiveEnv:
    """The Hive env ``env_id`` as a ``gymnasium.Env``; ``options`` as in ``HiveEnv`` (and
    ``render_mode="rgb_array"``)."""
    return HiveEnv(env_id, **options)
