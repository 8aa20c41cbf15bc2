"""Steps per second through the Python API, beside Gymnasium's CarRacing-v3 and highway-env's
highway-fast-v0 in the same run, all on random actions.

    .venv/bin/python -m ocirl.bench [--seconds 5] [--envs 64] [--town town1] [--json FILE]

Random actions are drawn up front (drawing them is not what is measured); an env that ends is
reset and its reset counts in the time. CarRacing needs ``box2d`` and ``pygame-ce``, highway-env
``highway-env`` (``tools/bench/python-bench.sh`` installs them, pinned); a missing one is
reported as not installed, not an error.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import gymnasium as gym
import numpy as np

import ocirl


def _random_actions(space, rng) -> list:
    """4096 random actions of ``space`` (a Box or a Discrete), drawn before the clock starts."""
    if hasattr(space, "n"):
        return [int(a) for a in rng.integers(0, space.n, 4096)]
    low = np.broadcast_to(space.low, space.shape)
    high = np.broadcast_to(space.high, space.shape)
    return list(rng.uniform(low, high, (4096, *space.shape)).astype(space.dtype))


def _drive_single(env, seconds: float, rng) -> tuple[int, float, int]:
    actions = _random_actions(env.action_space, rng)
    env.reset(seed=0)
    steps, episodes = 0, 0
    start = time.perf_counter()
    while True:
        for _ in range(64):  # the clock is read every 64 steps
            _, _, terminated, truncated, _ = env.step(actions[steps % len(actions)])
            steps += 1
            if terminated or truncated:
                env.reset()
                episodes += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps, elapsed, episodes


def _drive_vector(env, seconds: float, rng) -> tuple[int, float, int]:
    actions = rng.uniform(-1.0, 1.0, (64, env.num_envs, 2)).astype(np.float32)
    env.reset(seed=0)
    steps, episodes = 0, 0
    start = time.perf_counter()
    while True:
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            steps += env.num_envs
            episodes += int((terminated | truncated).sum())
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return steps, elapsed, episodes


def run(seconds: float, envs: int, town: str) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []

    def add(name: str, note: str, make, drive):
        try:
            env = make()
        except Exception as e:  # a comparison env that is not installed
            rows.append({"env": name, "note": f"not available: {type(e).__name__}: {e}"[:160]})
            return
        steps, elapsed, episodes = drive(env, seconds, rng)
        env.close()
        rows.append({
            "env": name,
            "note": note,
            "steps": steps,
            "episodes": episodes,
            "seconds": round(elapsed, 3),
            "steps_per_s": round(steps / elapsed, 1),
        })

    add(f"ocirl/Drive-v0 ({town}, single, gymnasium.make)", "ray sensors, vector obs",
        lambda: gym.make("ocirl/Drive-v0", town=town), _drive_single)
    add(f"ocirl DriveVectorEnv ({town}, {envs} envs)", "Rust VecEnv, GIL released",
        lambda: ocirl.DriveVectorEnv(envs, town=town), _drive_vector)
    add("CarRacing-v3 (gymnasium)", "Box2D, 96x96 pixel obs",
        lambda: gym.make("CarRacing-v3"), _drive_single)

    def highway():
        import highway_env  # noqa: F401  (registers highway-fast-v0)

        return gym.make("highway-fast-v0")

    add("highway-fast-v0 (highway-env)", "kinematics obs, discrete meta-actions", highway,
        _drive_single)
    base = next((r["steps_per_s"] for r in rows if r["env"].startswith("CarRacing") and "steps_per_s" in r), None)
    for r in rows:
        if base and "steps_per_s" in r:
            r["x_carracing"] = round(r["steps_per_s"] / base, 1)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=5.0, help="time per env (default 5)")
    p.add_argument("--envs", type=int, default=64, help="envs in the vector env (default 64)")
    p.add_argument("--town", default="town1")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = p.parse_args()
    rows = run(args.seconds, args.envs, args.town)
    print(f"{'env':<48} {'steps/s':>10} {'x CarRacing':>12}  note")
    for r in rows:
        if "steps_per_s" in r:
            x = r.get("x_carracing")
            print(f"{r['env']:<48} {r['steps_per_s']:>10.0f} {'' if x is None else x:>12}  {r['note']}")
        else:
            print(f"{r['env']:<48} {'-':>10} {'':>12}  {r['note']}")
    if args.json:
        meta = {"cpu_count": os.cpu_count(), "machine": platform.machine(), "python": platform.python_version()}
        tmp = args.json + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
