"""Gymnasium spaces from the descriptions the Rust side gives (``space::describe``)."""

import numpy as np
from gymnasium import spaces


def space_from(d: dict) -> spaces.Space:
    kind = d["kind"]
    if kind == "discrete":
        return spaces.Discrete(d["n"])
    if kind == "multi_discrete":
        return spaces.MultiDiscrete(np.asarray(d["nvec"], dtype=np.int64))
    dtype = np.dtype(d["dtype"])
    shape = tuple(d["shape"])
    low = d["low"].reshape(shape).astype(dtype)
    high = d["high"].reshape(shape).astype(dtype)
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
