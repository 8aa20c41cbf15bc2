"""External learners train on ocirl: Stable-Baselines3 PPO learns, RLlib PPO runs on a local
Ray cluster with two env runners. Small budgets; docs/python.md's numbers come from the examples."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import ocirl

EXAMPLES = os.path.join(os.path.dirname(__file__), "..", "examples")
SHORT = {"episode": {"kind": "duration", "duration_s": 10.0}}


def deterministic_return(model, episodes=6):
    env = gym.make("ocirl/Drive-v0", config=SHORT)
    total = []
    for i in range(episodes):
        obs, _ = env.reset(options={"episode_seed": ocirl.eval_episode_seed(1, i)})
        ret = 0.0
        while True:
            obs, r, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            ret += r
            if terminated or truncated:
                break
        total.append(ret)
    return float(np.mean(total))


def test_sb3_ppo_learns_to_drive_forward():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    env = make_vec_env("ocirl/Drive-v0", n_envs=4, seed=0, env_kwargs={"config": SHORT})
    model = sb3.PPO(
        "MlpPolicy", env, n_steps=256, batch_size=256, n_epochs=5, learning_rate=1e-3,
        seed=0, device="cpu",
    )
    before = deterministic_return(model)
    model.learn(8192)
    after = deterministic_return(model)
    # An untrained policy stands still (about -6 over 10 s); PPO learns to drive (~+200 and up).
    assert after > before + 100, (before, after)


def test_rllib_ppo_runs_two_iterations_with_two_env_runners():
    pytest.importorskip("ray.rllib")
    out = subprocess.run(
        [sys.executable, os.path.join(EXAMPLES, "rllib_ppo.py"), "--env-runners", "2",
         "--envs-per-runner", "1", "--iterations", "2", "--train-batch", "400", "--epochs", "1",
         "--duration-s", "10"],
        capture_output=True, text=True, timeout=300,
        # A local cluster of its own, whatever the caller's environment points at.
        env={k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"},
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    assert [r["iteration"] for r in rows] == [1, 2]
    assert rows[-1]["env_steps"] >= 800 and rows[-1]["healthy_env_runners"] == 2
