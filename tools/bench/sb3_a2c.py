"""Stable-Baselines3's A2C on ocirl's default network, batch and thread count, on an env that
costs nothing: the reference `ocirl bench train` is compared with (tools/bench/sb3-reference.sh).

The network is ocirl's default A2C network: a shared trunk of two 256-wide ReLU layers on the
48-wide observation, then one 256-wide layer per head (SB3's features extractor + net_arch
pi=[256], vf=[256]); a diagonal Gaussian over 2 actions with a state-independent log-std.
ocirl's trunk ends in batch norm, which in A2C's evaluation mode is one affine op: not
counted here. The env returns a fixed observation and reward (a few microseconds per step in
Python), so the time is SB3's learner: acting, rollout buffer, loss, backward, optimiser.

Prints one JSON object: {"env_steps_per_s": ..., "updates_per_s": ..., ...}.
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import A2C
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv


class FreeEnv(gym.Env):
    """Box(obs_dim) observations, Box(2) actions in [-1, 1]; episodes of `horizon` steps."""

    def __init__(self, obs_dim: int, horizon: int):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.obs = np.linspace(-1.0, 1.0, obs_dim, dtype=np.float32)
        self.horizon = horizon
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.obs, {}

    def step(self, action):
        self.t += 1
        return self.obs, 1.0, False, self.t >= self.horizon, {}


class Trunk(BaseFeaturesExtractor):
    """ocirl's shared MLP trunk (two ReLU layers)."""

    def __init__(self, observation_space, width: int):
        super().__init__(observation_space, features_dim=width)
        n = observation_space.shape[0]
        self.net = torch.nn.Sequential(
            torch.nn.Linear(n, width), torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU()
        )

    def forward(self, obs):
        return self.net(obs)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=40_000, help="env steps to time (after a warm-up)")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--n-steps", type=int, default=5)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--obs-dim", type=int, default=48)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    venv = DummyVecEnv([lambda: FreeEnv(a.obs_dim, 1000) for _ in range(a.num_envs)])
    model = A2C(
        "MlpPolicy",
        venv,
        n_steps=a.n_steps,
        policy_kwargs=dict(
            features_extractor_class=Trunk,
            features_extractor_kwargs=dict(width=a.width),
            net_arch=dict(pi=[a.width], vf=[a.width]),
        ),
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=a.num_envs * a.n_steps * 50)  # warm-up
    start = time.perf_counter()
    model.learn(total_timesteps=a.steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    batch = a.num_envs * a.n_steps
    print(
        json.dumps(
            {
                "learner": "sb3-a2c",
                "sb3_version": __import__("stable_baselines3").__version__,
                "torch_version": torch.__version__,
                "threads": a.threads,
                "num_envs": a.num_envs,
                "n_steps": a.n_steps,
                "width": a.width,
                "obs_dim": a.obs_dim,
                "env_steps": a.steps,
                "wall_s": wall,
                "env_steps_per_s": a.steps / wall,
                "updates_per_s": a.steps / batch / wall,
            }
        )
    )


if __name__ == "__main__":
    main()
