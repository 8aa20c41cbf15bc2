"""Success rates of any Python policy on ocirl towns, scored as ``ocirl eval`` scores them."""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

from ocirl.seeds import eval_episode_seed

# The paper's test task (§6.3), as Table 1 drives it: 60 s along a sampled route with turns;
# success = the time elapsed without a blocking collision or another failure.
DURATION_TASK = {"episode": {"kind": "duration", "duration_s": 60.0, "route_kind": "Navigation"}}


def success_rate(
    policy: Callable[[np.ndarray], np.ndarray],
    town: str,
    episodes: int = 20,
    seed: int = 1,
    config: dict | None = None,
    vehicle: str | None = None,
) -> dict:
    """Drives ``episodes`` evaluation episodes of evaluation seed ``seed`` on ``town`` with
    ``policy(obs) -> action``; returns the success rate, the mean speed (km/h) and the ends."""
    env = gym.make("ocirl/Drive-v0", town=town, vehicle=vehicle, config=config or DURATION_TASK)
    successes, speeds, ends = 0, [], {}
    for i in range(episodes):
        obs, info = env.reset(options={"episode_seed": eval_episode_seed(seed, i)})
        while True:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            speeds.append(info["measurements"]["speed"])
            if terminated or truncated:
                break
        successes += bool(info["success"])
        ends[info["end"]] = ends.get(info["end"], 0) + 1
    return {
        "town": town,
        "episodes": episodes,
        "success": successes / episodes,
        "mean_speed_kmh": 3.6 * float(np.mean(speeds)),
        "ends": ends,
    }
