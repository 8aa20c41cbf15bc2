"""`python -m ocirl.reproduce --ray`: the study's stages as Ray tasks on a local 2-CPU cluster
give the one-machine run's table1.json byte for byte, with a killed stage retried; a stage that
keeps failing stops the study with its log, and --resume finishes it."""

import os
import subprocess
import sys

import pytest

pytest.importorskip("ray")

PROFILE = """
algos = ["bc", "a2c"]
seeds = [0]
jobs = 2
[collect]
episodes = 2
[train]
common = ["env_steps=1000", "a2c.env_threads=1", "log.eval_episodes=0"]
[train.per_algo]
bc = ["bc.updates=100"]
[eval]
towns = ["town2"]
episodes = 2
navigation_episodes = 1
generated_count = 1
generated_episodes = 1
duration_s = 4.0
navigation = true
[sweep]
seeds = []
[bootstrap]
resamples = 200
"""


def driver(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "ocirl.reproduce", "--ray", "--num-cpus", "2", *map(str, args)],
        capture_output=True, text=True, timeout=600,
        env={k: v for k, v in {**os.environ, **(env or {})}.items() if k != "RAY_ADDRESS"},
    )


def test_ray_driver_gives_the_one_machine_table_and_retries_a_killed_stage(ocirl_cli, tmp_path):
    profile = tmp_path / "profile.toml"
    profile.write_text(PROFILE)
    one = tmp_path / "one"
    subprocess.run([ocirl_cli, "reproduce", "--config", profile, "--out", one, "--quiet"],
                   check=True, capture_output=True)
    ray_out = tmp_path / "ray"
    run = driver("--config", profile, "--out", ray_out, "--ocirl", ocirl_cli,
                 env={"OCIRL_REPRODUCE_KILL_ONCE": "train/bc-s0"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "[15/15]" in run.stderr
    assert (ray_out / "logs" / "train%2Fbc-s0.log.killed").exists(), "the hook killed a worker"
    assert (ray_out / "table1.json").read_bytes() == (one / "table1.json").read_bytes()
    # A finished folder is not run again without --resume.
    again = driver("--config", profile, "--out", ray_out, "--ocirl", ocirl_cli)
    assert again.returncode != 0 and "--resume" in again.stderr


def test_a_stage_that_keeps_failing_stops_the_study_and_resume_finishes_it(ocirl_cli, tmp_path):
    profile = tmp_path / "profile.toml"
    profile.write_text(PROFILE)
    broken = tmp_path / "ocirl-broken"
    broken.write_text(
        "#!/bin/sh\n"
        'case "$*" in *"--stage train/a2c-s0"*) echo "simulated failure" >&2; exit 3;; esac\n'
        f'exec "{ocirl_cli}" "$@"\n'
    )
    broken.chmod(0o755)
    out = tmp_path / "study"
    run = driver("--config", profile, "--out", out, "--ocirl", broken)
    assert run.returncode == 1
    assert "stage `train/a2c-s0` failed after 1 retry" in run.stderr, run.stderr[-3000:]
    assert "simulated failure" in (out / "logs" / "train%2Fa2c-s0.log").read_text()
    assert "--resume" in run.stderr
    done = driver("--config", profile, "--out", out, "--ocirl", ocirl_cli, "--resume")
    assert done.returncode == 0, done.stderr[-3000:]
    assert (out / "table1.json").exists()


@pytest.mark.skipif(
    os.environ.get("OCIRL_SLOW_TESTS") != "1",
    reason="the quick profile twice takes ~7 min on 2 cores: OCIRL_SLOW_TESTS=1 runs it",
)
def test_quick_profile_on_ray_equals_one_machine(ocirl_cli, tmp_path):
    one = tmp_path / "one"
    subprocess.run([ocirl_cli, "reproduce", "--profile", "quick", "--out", one, "--quiet"],
                   check=True, capture_output=True)
    run = driver("--profile", "quick", "--out", tmp_path / "ray", "--ocirl", ocirl_cli,
                 env={"OCIRL_REPRODUCE_KILL_ONCE": "train/a2cfdoc-s1"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "ray" / "table1.json").read_bytes() == (one / "table1.json").read_bytes()
