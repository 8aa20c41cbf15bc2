"""``DriveVectorEnv``: N ocirl envs stepped together by the Rust ``VecEnv``."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ocirl import _ocirl
from ocirl._common import (
    ACTION_SPACE,
    config_kwargs,
    init_facts,
    init_options,
    observation_space,
    pick_observation,
)


class DriveVectorEnv(VectorEnv):
    """``num_envs`` ocirl envs on one shared town, stepped in parallel in Rust (rayon, the GIL
    released), observations handed over as one array per step.

    Arguments as :class:`ocirl.DriveEnv`, plus ``num_envs`` and ``threads`` (0 = one per core,
    at most one per env).

    **Autoreset: same step** (``metadata["autoreset_mode"] == AutoresetMode.SAME_STEP``). An env
    that ends is reset within the step: its row of the returned observation is the next
    episode's first, the episode's last observation is in ``info["final_obs"]`` (an object array,
    set where ``info["_final_obs"]``), and ``info["final_info"]`` holds the last step's info.
    One difference from Gymnasium's ``SyncVectorEnv``: ``info`` itself is the step's info for
    every env, so for an env that ended it is its last step's (as ``final_info``), not the
    reset's (the simulator resets inside the step and keeps the step's measurements).

    **Seeds.** ``reset(seed=s)`` resets env ``i`` with ``episode_seed(s, i, 0)`` and its k-th
    automatic reset with ``episode_seed(s, i, k)``: the Rust ``VecEnv``'s sequence, so the same
    seed and actions give the Rust API's trajectories bit for bit. ``seed`` is one int (a list of
    per-env seeds is refused: the envs' seeds derive from one).

    Rewards are ``float32`` (the ``VecEnv``'s buffer).
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        town: str | None = None,
        vehicle: str | None = None,
        config: Any = None,
        render_mode: str | None = None,
        observation: str = "vector",
        threads: int = 0,
        expert_in_info: bool = False,
        render_size: int = 256,
        render_resolution: float = 0.25,
    ):
        init_options(self, render_mode, observation, expert_in_info, render_size, render_resolution)
        self._sim = _ocirl.SimVec(
            int(num_envs),
            threads=int(threads),
            town=town,
            vehicle=vehicle,
            raster=observation != "vector",
            **config_kwargs(config),
        )
        init_facts(self, self._sim.describe())
        self.num_envs = int(num_envs)
        self.single_observation_space = observation_space(self.facts, observation)
        self.single_action_space = ACTION_SPACE
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"DriveVectorEnv.reset takes no options, got {sorted(options)}")
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(
                "DriveVectorEnv.reset(seed=...) takes one int: env i's episodes derive from it "
                f"(episode_seed(seed, i, k)); got {type(seed).__name__}"
            )
        if seed is not None and not 0 <= int(seed) < 2**64:
            raise ValueError(f"seed must be in 0..2**64, got {seed}")
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**62))
        vector, raster, info = self._sim.reset(int(seed))
        self._fix_info(info)
        if self._expert_in_info:
            info["expert_action"] = self._sim.expert_actions()
            info["_expert_action"] = np.ones(self.num_envs, dtype=np.bool_)
        return pick_observation(self._observation, vector, raster), info

    def step(self, actions):
        (vector, raster, rewards, terminated, truncated, info, final_vector, final_raster) = (
            self._sim.step(np.ascontiguousarray(actions, dtype=np.float32))
        )
        self._fix_info(info)
        if final_vector is not None:
            done = terminated | truncated
            final = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final[i] = pick_observation(
                    self._observation,
                    final_vector[i],
                    None if final_raster is None else final_raster[i],
                )
            info["final_info"] = _masked(info, done)
            info["_final_info"] = done
            info["final_obs"] = final
            info["_final_obs"] = done
        if self._expert_in_info:
            # For the envs that ended: the next episode's first state (as the observation).
            info["expert_action"] = self._sim.expert_actions()
            info["_expert_action"] = np.ones(self.num_envs, dtype=np.bool_)
        obs = pick_observation(self._observation, vector, raster)
        return obs, rewards, terminated, truncated, info

    def expert_actions(self) -> np.ndarray:
        """The autopilot's noise-free actions for every env's state, ``(num_envs, 2)`` (each env
        has its own autopilot, which keeps controller state: call once per step)."""
        return self._sim.expert_actions()

    def render(self):
        if self.render_mode is None:
            return None
        return tuple(
            self._sim.render(i, self._render_size, self._render_resolution)
            for i in range(self.num_envs)
        )

    @staticmethod
    def _fix_info(info: dict) -> None:
        """Strings (the end reason, the command) as object arrays, as Gymnasium batches them."""
        info["end"] = np.array(info["end"], dtype=object)
        m = info["measurements"]
        m["command"] = np.array(m["command"], dtype=object)


def _masked(info: dict, mask: np.ndarray) -> dict:
    """A copy of a vector info whose ``_key`` masks are ``mask`` (the envs that ended)."""
    out = {}
    for key, value in info.items():
        if key.startswith("_"):
            out[key] = mask.copy()
        elif isinstance(value, dict):
            out[key] = _masked(value, mask)
        else:
            out[key] = value
    return out
