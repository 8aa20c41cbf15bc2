"""DriveEnv: Gymnasium's contract, seeds, ends, info, errors, rendering, the expert."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ocirl
from ocirl._ocirl import OcirlError


def make(**kwargs):
    return gym.make("ocirl/Drive-v0", **kwargs)


@pytest.mark.parametrize("observation", ["vector", "dict", "raster"])
def test_gymnasiums_own_checker_passes(observation):
    env = make(town="town1", observation=observation, render_mode="rgb_array")
    # The checker reports most problems (an observation outside its space, a wrong dtype) as
    # warnings: here they fail the test.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)


def test_make_by_module_path_needs_no_import():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('ocirl:ocirl/Drive-v0')\n"
        "print(type(env.unwrapped).__module__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ocirl.env"


def test_spaces_follow_the_versioned_layout():
    env = make()
    facts = env.unwrapped.facts
    assert env.observation_space.shape == (facts["obs_dim"],)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    names = [f[0] for f in facts["obs_layout"]]
    assert names[0] == "lane_rays" and ocirl.OBS_LAYOUT_VERSION >= 1
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space


def test_same_seed_same_trajectory_and_seeds_advance_by_episode():
    def drive(seed):
        env = make()
        out = [env.reset(seed=seed)[0]]
        for _ in range(40):
            out.append(env.step(np.array([0.3, 0.8], np.float32))[0])
        out.append(env.reset()[0])  # the next episode of the same seed
        return np.stack(out)

    a, b = drive(5), drive(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[0], drive(6)[0])
    # reset() after reset(seed=5) is episode 1 of seed 5, not episode 0 again.
    assert not np.array_equal(a[0], a[-1])


def test_episode_seed_option_starts_that_exact_episode():
    env = make()
    e = ocirl.episode_seed(9, 0, 3)
    obs, info = env.reset(options={"episode_seed": e})
    assert info["seed"] == e
    env2 = make()
    env2.reset(seed=9)
    for _ in range(3):
        obs2, info2 = env2.reset()
    assert info2["seed"] == e and np.array_equal(obs, obs2)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"town": "town2"})


def test_info_carries_every_reward_term_the_measurements_and_the_end():
    env = make()
    _, info = env.reset(seed=0)
    assert set(info["reward_terms"]) == set(env.unwrapped.facts["reward_terms"])
    assert {"speed", "route_progress", "collision", "command"} <= set(info["measurements"])
    assert info["end"] is None and info["steps"] == 0
    _, reward, *_ , info = env.step(np.array([0.0, 1.0], np.float32))
    assert reward == pytest.approx(info["reward_terms"]["total"])


def test_the_expert_reaches_the_goal_terminated_with_success():
    env = make(town="town1", expert_in_info=True)
    _, info = env.reset(seed=3)
    for _ in range(20_000):
        _, _, terminated, truncated, info = env.step(info["expert_action"])
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["end"] == "goal_reached" and info["success"]
    with pytest.raises(OcirlError, match="call reset first"):
        env.step(np.zeros(2, np.float32))


def test_standing_still_is_truncated_at_the_time_limit():
    env = make(config={"episode": {"time_limit_s": 3.0}})
    env.reset(seed=1)
    for step in range(1, 1000):
        _, _, terminated, truncated, info = env.step(np.array([0.0, -1.0], np.float32))
        if terminated or truncated:
            break
    assert truncated and not terminated and info["end"] == "time_limit"
    assert step == round(3.0 / env.unwrapped.facts["control_dt"])


def test_bad_arguments_raise_the_rust_message_and_never_crash():
    env = make()
    env.reset(seed=0)
    with pytest.raises(OcirlError) as e:
        env.step(np.array([np.nan, 0.0]))
    assert str(e.value) == (
        "action component `steer` is NaN: actions must be finite "
        "(out-of-range values are clipped, NaN and infinity are errors)"
    )
    with pytest.raises(OcirlError, match="an action has 2 components .* got 3"):
        env.step(np.zeros(3))
    with pytest.raises(OcirlError, match=r"shape \(2,\)"):
        env.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="bad town spec `nosuch`"):
        make(town="nosuch")
    with pytest.raises(OcirlError, match="vehicle"):
        make(vehicle="tank")
    with pytest.raises(OcirlError, match="unknown field `episodes`"):
        make(config={"episodes": {}})
    with pytest.raises(OcirlError, match="episode.duration_s"):
        make(config={"episode": {"duration_s": -1.0}})
    with pytest.raises(OcirlError, match="cannot read the env config"):
        make(config="/nonexistent/env.toml")
    with pytest.raises(ValueError, match="render_mode"):
        ocirl.DriveEnv(render_mode="ansi")
    with pytest.raises(ValueError, match="seed must be in"):
        env.reset(seed=2**64)
    picture = ocirl.DriveEnv(render_mode="rgb_array", render_resolution=0.001)
    picture.reset(seed=0)
    with pytest.raises(OcirlError, match="resolution must be at least 0.05"):
        picture.render()
    with pytest.raises(OcirlError, match="size must be"):
        ocirl.DriveEnv(render_mode="rgb_array", render_size=0).render()
    # The env still works after every refusal.
    env.reset(seed=0)
    assert env.step(np.array([0.0, 0.5], np.float32))[0].shape == env.observation_space.shape


def test_config_file_and_overrides(tmp_path):
    path = tmp_path / "env.toml"
    path.write_text('town = "town2"\n[episode]\nkind = "duration"\nduration_s = 5.0\n')
    env = make(config=path, vehicle="van")
    assert env.unwrapped.facts["town"] == "town2" and env.unwrapped.facts["vehicle"] == "van"
    assert make(config=path, town="figure8").unwrapped.facts["town"] == "figure8"
    broken = tmp_path / "broken.toml"
    broken.write_text("[episode\n")
    with pytest.raises(OcirlError, match="broken.toml"):
        make(config=broken)


def test_rgb_array_render_is_a_top_down_picture_for_record_video():
    env = make(render_mode="rgb_array", render_size=128)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    # The car (red) is drawn at the centre column, 70% down.
    assert tuple(frame[89, 64]) == (222, 48, 40)
    assert env.metadata["render_fps"] == 20


def test_raster_observation_is_a_box_of_images():
    env = make(observation="dict")
    obs, _ = env.reset(seed=0)
    assert obs["raster"].shape == env.observation_space["raster"].shape
    assert obs["raster"].dtype == np.float32 and obs["raster"].max() == 1.0
