"""DriveVectorEnv: the Rust VecEnv's trajectories bit for bit, same-step autoreset, the
single env as env 0, expert actions, errors."""

import subprocess

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ocirl
from ocirl._ocirl import OcirlError


def test_bit_identical_to_the_rust_vecenv(vec_trajectory, tmp_path):
    n, steps, seed = 4, 300, 11
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (steps, n, 2)).astype("<f4")
    actions[:, :, 1] = np.abs(actions[:, :, 1])  # mostly throttle: episodes end and reset
    (tmp_path / "actions.f32").write_bytes(actions.tobytes())
    subprocess.run(
        [vec_trajectory, "town1", str(n), str(seed), tmp_path / "actions.f32", tmp_path / "out.f32"],
        check=True,
    )
    rust = np.fromfile(tmp_path / "out.f32", dtype="<f4")

    env = ocirl.DriveVectorEnv(n, town="town1", threads=2)
    obs, _ = env.reset(seed=seed)
    mine = [obs.ravel()]
    ends = 0
    for a in actions:
        obs, rewards, terminated, truncated, _ = env.step(a)
        mine += [obs.ravel(), rewards, terminated.astype("<f4"), truncated.astype("<f4")]
        ends += int((terminated | truncated).sum())
    mine = np.concatenate(mine).astype("<f4")
    assert mine.shape == rust.shape
    assert mine.tobytes() == rust.tobytes(), "Python and Rust trajectories differ"
    assert ends > 0, "no episode ended: the autoreset path went untested"


def test_same_step_autoreset_hands_over_the_final_observation():
    env = ocirl.DriveVectorEnv(3, config={"episode": {"time_limit_s": 1.0}})
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, _ = env.reset(seed=2)
    first = obs.copy()
    hold = np.tile(np.array([0.0, -1.0], np.float32), (3, 1))
    for step in range(1, 100):
        obs, _, terminated, truncated, info = env.step(hold)
        if truncated.any():
            break
    assert step == 20 and truncated.all() and not terminated.any()
    assert info["_final_obs"].all() and info["final_obs"][0].shape == (env.facts["obs_dim"],)
    assert list(info["final_info"]["end"]) == ["time_limit"] * 3
    # The returned rows are the next episodes' first observations (new seeds, new starts).
    assert not np.array_equal(obs, first)
    assert not np.array_equal(obs[0], info["final_obs"][0])


def test_the_single_env_drives_what_env_0_of_a_vector_env_drives():
    single = gym.make("ocirl/Drive-v0", config={"episode": {"time_limit_s": 2.0}})
    vector = ocirl.DriveVectorEnv(2, config={"episode": {"time_limit_s": 2.0}})
    s, _ = single.reset(seed=4)
    v, _ = vector.reset(seed=4)
    assert np.array_equal(s, v[0])
    a = np.array([0.2, 0.6], np.float32)
    for _ in range(100):  # across two automatic resets
        s, rs, te, tr, _ = single.step(a)
        if te or tr:
            s, _ = single.reset()
        v, rv, *_ = vector.step(np.stack([a, a]))
        assert np.array_equal(s, v[0]) and np.float32(rs) == rv[0]


def test_make_vec_and_vector_info():
    env = gym.make_vec(
        "ocirl/Drive-v0", num_envs=4, vectorization_mode="vector_entry_point", town="town2"
    )
    assert env.unwrapped.facts["town"] == "town2"
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, env.unwrapped.facts["obs_dim"])
    obs, rewards, terminated, truncated, info = env.step(env.action_space.sample())
    assert rewards.shape == (4,) and terminated.dtype == np.bool_
    assert info["reward_terms"]["total"].shape == (4,) and info["_reward_terms"].all()
    assert info["end"].dtype == object and info["measurements"]["command"].shape == (4,)
    np.testing.assert_array_equal(np.float32(info["reward_terms"]["total"]), rewards)


def test_expert_actions_drive_every_env_to_its_goal():
    env = ocirl.DriveVectorEnv(4, town="town1", expert_in_info=True)
    _, info = env.reset(seed=3)
    done = np.zeros(4, bool)
    success = np.zeros(4, bool)
    for _ in range(6000):
        _, _, terminated, truncated, info = env.step(info["expert_action"])
        ended = (terminated | truncated) & ~done
        success |= ended & info["success"]
        done |= ended
        if done.all():
            break
    assert success.all(), info["end"]


def test_bad_arguments():
    env = ocirl.DriveVectorEnv(2)
    env.reset(seed=0)
    with pytest.raises(OcirlError, match=r"shape \(2, 2\)"):
        env.step(np.zeros((3, 2), np.float32))
    bad = np.zeros((2, 2), np.float32)
    bad[1, 1] = np.inf
    with pytest.raises(OcirlError, match="`throttle_brake` is inf"):
        env.step(bad)
    with pytest.raises(TypeError, match="one int"):
        env.reset(seed=[1, 2])
    with pytest.raises(OcirlError, match="num_envs"):
        ocirl.DriveVectorEnv(0)
    frames = ocirl.DriveVectorEnv(2, render_mode="rgb_array", render_size=64).render()
    assert len(frames) == 2 and frames[0].shape == (64, 64, 3)
