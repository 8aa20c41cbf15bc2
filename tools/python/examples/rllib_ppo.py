"""Ray RLlib PPO on ocirl, its env runners spread over a Ray cluster.

One machine (``ray.init()`` starts a local cluster):

    .venv/bin/python tools/python/examples/rllib_ppo.py --env-runners 2 --iterations 10

Several machines: start Ray on each (the project's .venv on every machine, same versions),

    ray start --head --port=6379                 # on the head machine
    ray start --address=HEAD_IP:6379             # on every other machine

then run the same script anywhere in the cluster with ``RAY_ADDRESS=HEAD_IP:6379`` (or pass
``--address``): RLlib places ``--env-runners`` runners, each stepping
``--envs-per-runner`` ocirl envs, across the machines.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.tune.registry import register_env

ENV_NAME = "ocirl-drive"


def make_env(env_config: dict):
    # Imported in each env runner's process: the package registers itself on import.
    import ocirl

    return ocirl.DriveEnv(**env_config)


def build(args) -> PPOConfig:
    register_env(ENV_NAME, make_env)
    env_config = {"town": args.town}
    if args.duration_s:
        env_config["config"] = {"episode": {"kind": "duration", "duration_s": args.duration_s}}
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(
            num_env_runners=args.env_runners,
            num_envs_per_env_runner=args.envs_per_runner,
            rollout_fragment_length="auto",
        )
        .training(
            train_batch_size_per_learner=args.train_batch,
            minibatch_size=min(args.train_batch, 256),
            num_epochs=args.epochs,
            lr=3e-4,
        )
        .debugging(seed=args.seed)
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--address", default=os.environ.get("RAY_ADDRESS") or None, help="Ray cluster (default: RAY_ADDRESS, else a local one)")
    p.add_argument("--env-runners", type=int, default=2)
    p.add_argument("--envs-per-runner", type=int, default=4)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--train-batch", type=int, default=4000)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--town", default="town1")
    p.add_argument("--duration-s", type=float, default=60.0, help="duration-mode episodes (0: route mode)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    ray.init(address=args.address, include_dashboard=False, log_to_driver=False)
    algo = build(args).build_algo()
    try:
        for i in range(args.iterations):
            start = time.perf_counter()
            result = algo.train()
            runners = result["env_runners"]
            print(json.dumps({
                "iteration": i + 1,
                "env_steps": result.get("num_env_steps_sampled_lifetime"),
                "episode_return_mean": runners.get("episode_return_mean"),
                "healthy_env_runners": algo.env_runner_group.num_healthy_remote_workers(),
                "seconds": round(time.perf_counter() - start, 1),
            }))
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
