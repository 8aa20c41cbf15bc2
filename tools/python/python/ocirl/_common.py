"""What the single and the vector env share: config arguments, spaces, info post-processing."""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
from gymnasium import spaces

OBSERVATIONS = ("vector", "raster", "dict")


def config_kwargs(config: Any) -> dict[str, str]:
    """The native constructor's config arguments from what a user passes as ``config``:
    None (the defaults), a path to a TOML file (``str`` or ``os.PathLike``), or a dict with the
    TOML file's structure (e.g. ``{"episode": {"kind": "duration"}}``)."""
    if config is None:
        return {}
    if isinstance(config, dict):
        return {"json": json.dumps(config), "file": "config dict"}
    if isinstance(config, (str, os.PathLike)):
        path = os.fspath(config)
        try:
            with open(path, encoding="utf-8") as f:
                return {"toml": f.read(), "file": path}
        except OSError as e:
            from ocirl._ocirl import OcirlError

            raise OcirlError(f"{path}: cannot read the env config: {e.strerror}") from None
    raise TypeError(
        f"config must be None, a path to a TOML file or a dict, not {type(config).__name__}"
    )


def init_options(
    env, render_mode: str | None, observation: str, expert_in_info: bool, render_size: int,
    render_resolution: float,
) -> None:
    """Checks and stores the constructor options both envs share (before the native env is
    built, so that a bad option fails fast)."""
    modes = env.metadata["render_modes"]
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
    env.render_mode = render_mode
    env._observation = observation
    env._expert_in_info = bool(expert_in_info)
    env._render_size = int(render_size)
    env._render_resolution = float(render_resolution)


def init_facts(env, facts: dict) -> None:
    """Stores the native env's static facts and the frame rate they imply."""
    env.facts = facts
    env.metadata = {**env.metadata, "render_fps": round(1.0 / facts["control_dt"])}


def observation_space(facts: dict, observation: str) -> spaces.Space:
    """The flat vector's Box (bounds from the versioned observation layout), the raster's Box
    (C, H, W) in [0, 1], or a Dict of both."""
    dim = facts["obs_dim"]
    low = np.empty(dim, dtype=np.float32)
    high = np.empty(dim, dtype=np.float32)
    for _name, offset, length, lo, hi, _doc in facts["obs_layout"]:
        low[offset : offset + length] = lo
        high[offset : offset + length] = hi
    vector = spaces.Box(low=low, high=high, dtype=np.float32)
    if observation == "vector":
        return vector
    raster = spaces.Box(0.0, 1.0, shape=tuple(facts["raster_shape"]), dtype=np.float32)
    if observation == "raster":
        return raster
    return spaces.Dict({"vector": vector, "raster": raster})


ACTION_SPACE = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
"""``[steer, throttle_brake]``, each in [-1, 1] (out-of-range values are clipped, NaN is an
error)."""


def pick_observation(observation: str, vector: np.ndarray, raster: np.ndarray | None):
    if observation == "vector":
        return vector
    if observation == "raster":
        return raster
    return {"vector": vector, "raster": raster}
