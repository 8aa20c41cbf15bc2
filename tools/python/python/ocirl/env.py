"""``DriveEnv``: one ocirl env with Gymnasium 1.x's contract."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ocirl import _ocirl
from ocirl._common import (
    ACTION_SPACE,
    config_kwargs,
    init_facts,
    init_options,
    observation_space,
    pick_observation,
)

RESET_OPTIONS = ("episode_seed",)


class DriveEnv(gym.Env):
    """A car on a Rapier-simulated town, driven by ``[steer, throttle_brake]``.

    Args:
        town: ``"town1"`` (training), ``"town2"`` (held out), ``"figure8"``,
            ``"carla:Town01"``, ``"carla:Town02"``, ``"seed:N"`` (generated) or a layout
            (``.toml``) / OpenDRIVE (``.xodr``) file; overrides the config's ``town``.
        vehicle: ``"sedan"``, ``"van"`` or a ``.urdf`` file; overrides the config's.
        config: None, a path to an env TOML file (as ``ocirl``'s ``--env-config``) or a dict
            of the same structure.
        render_mode: None or ``"rgb_array"`` (a top-down picture, the car pointing up).
        observation: ``"vector"`` (the versioned flat vector: ray sensors and scalars),
            ``"raster"`` (the bird's-eye raster, C x H x W) or ``"dict"`` (both).
        expert_in_info: add ``info["expert_action"]``, the autopilot's noise-free action for
            the new state, to every reset and every step but an episode's last (for BC and
            DAgger).
        render_size, render_resolution: the picture's side in pixels and metres per pixel.

    **Seeds.** ``reset(seed=s)`` starts episode 0 of seed ``s``; each later ``reset()`` the
    next episode, with the Rust ``episode_seed(s, 0, k)``, so this env drives exactly what env 0
    of a vector env reset with ``s`` drives. ``reset(options={"episode_seed": e})`` starts the
    episode of that raw seed (e.g. an evaluation seed of ``ocirl eval``).

    **Ends.** ``terminated``: collision, off road, backwards, off the route, or the goal reached;
    ``truncated``: the time limit (in duration mode, the end of the drive). ``info["end"]`` names
    it and ``info["success"]`` says whether it counts as a success (paper §6.3).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        town: str | None = None,
        vehicle: str | None = None,
        config: Any = None,
        render_mode: str | None = None,
        observation: str = "vector",
        expert_in_info: bool = False,
        render_size: int = 256,
        render_resolution: float = 0.25,
    ):
        init_options(self, render_mode, observation, expert_in_info, render_size, render_resolution)
        self._sim = _ocirl.Sim(
            town=town, vehicle=vehicle, raster=observation != "vector", **config_kwargs(config)
        )
        # Static facts: `obs_layout` (name, offset, len, low, high, description per field),
        # `obs_dim`, `raster_shape`, `control_dt`, `town`, `vehicle`, `reward_terms`,
        # `config_toml` (the full config in effect).
        init_facts(self, self._sim.describe())
        self.observation_space = observation_space(self.facts, observation)
        self.action_space = ACTION_SPACE
        self._seed: int | None = None
        self._episode = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        episode_seed = None
        if options:
            unknown = sorted(set(options) - set(RESET_OPTIONS))
            if unknown:
                raise ValueError(
                    f"unknown reset option(s) {unknown}; the options are {list(RESET_OPTIONS)}"
                )
            episode_seed = options.get("episode_seed")
            if episode_seed is not None and not 0 <= int(episode_seed) < 2**64:
                raise ValueError(f"options['episode_seed'] must be in 0..2**64, got {episode_seed}")
        if episode_seed is None:
            if seed is not None:
                if not 0 <= int(seed) < 2**64:
                    raise ValueError(f"seed must be in 0..2**64, got {seed}")
                self._seed, self._episode = int(seed), 0
            elif self._seed is None:
                self._seed, self._episode = int(self.np_random.integers(2**62)), 0
            else:
                self._episode += 1
            episode_seed = _ocirl.episode_seed(self._seed, 0, self._episode)
        vector, raster, info = self._sim.reset(int(episode_seed))
        if self._expert_in_info:
            info["expert_action"] = self._sim.expert_action()
        return pick_observation(self._observation, vector, raster), info

    def step(self, action):
        vector, raster, reward, terminated, truncated, info = self._sim.step(
            np.ascontiguousarray(action, dtype=np.float32)
        )
        if self._expert_in_info and not (terminated or truncated):
            info["expert_action"] = self._sim.expert_action()
        return pick_observation(self._observation, vector, raster), reward, terminated, truncated, info

    def expert_action(self) -> np.ndarray:
        """The autopilot's noise-free ``[steer, throttle_brake]`` for the current state. It
        keeps its speed controller's state between calls: call it once per step."""
        return self._sim.expert_action()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "DriveEnv.render() without a render_mode: make the env with render_mode='rgb_array'"
            )
            return None
        return self._sim.render(self._render_size, self._render_resolution)
