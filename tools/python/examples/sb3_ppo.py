"""Stable-Baselines3 PPO on ocirl: trains on town1 and scores the policy on town1 and the held-out
town2 in the paper's test task (60 s drives, evaluation seeds), as ``ocirl eval`` scores them.

    .venv/bin/python tools/python/examples/sb3_ppo.py --timesteps 1000000 --out runs/sb3-ppo

It writes ``model.zip`` and ``results.json`` into ``--out``. Training episodes are the same
60 s drives in duration mode (the task Table 1 tests), on training seeds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import ocirl  # noqa: F401  (registers ocirl/Drive-v0)
from ocirl.evaluate import DURATION_TASK, success_rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--timesteps", type=int, default=1_000_000)
    p.add_argument("--town", default="town1")
    p.add_argument("--test-towns", default="town1,town2")
    p.add_argument("--n-envs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--eval-seed", type=int, default=1, help="evaluation seed (a development one)")
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--out", type=Path, default=Path("runs/sb3-ppo"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    env = make_vec_env(
        "ocirl/Drive-v0",
        n_envs=args.n_envs,
        seed=args.seed,
        env_kwargs={"town": args.town, "config": DURATION_TASK},
    )
    model = PPO("MlpPolicy", env, seed=args.seed, verbose=1, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, progress_bar=False)
    train_s = time.perf_counter() - start
    model.save(args.out / "model.zip")

    def policy(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    results = {
        "algorithm": "SB3 PPO (MlpPolicy, defaults)",
        "timesteps": args.timesteps,
        "train_town": args.town,
        "seed": args.seed,
        "train_seconds": round(train_s, 1),
        "eval": [
            success_rate(policy, town, args.eval_episodes, args.eval_seed)
            for town in args.test_towns.split(",")
        ],
    }
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    for r in results["eval"]:
        print(f"{r['town']}: success {100 * r['success']:.0f}% over {r['episodes']} drives, "
              f"{r['mean_speed_kmh']:.1f} km/h, ends {r['ends']}")


if __name__ == "__main__":
    main()
