"""Shared fixtures: the repository's root and the Rust programs the tests compare against.

The test command runs `cargo test --workspace` first, which builds both (the `ocirl` binary for
the CLI tests, every example). They are used as they are: a plain `cargo build` here would
resolve other features than `cargo test` did and rebuild half the workspace (minutes on 2
cores). Run alone, pytest builds what is missing.
"""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def built(path: Path, *cargo_args: str) -> Path:
    if not path.is_file():
        subprocess.run(["cargo", "build", "-q", *cargo_args], cwd=ROOT, check=True)
    return path


@pytest.fixture(scope="session")
def vec_trajectory() -> Path:
    """The Rust `VecEnv` driven from an action file (sim/examples/vec_trajectory.rs)."""
    return built(
        ROOT / "target" / "debug" / "examples" / "vec_trajectory",
        "-p", "ocirl-sim", "--example", "vec_trajectory",
    )


@pytest.fixture(scope="session")
def ocirl_cli() -> Path:
    return built(ROOT / "target" / "debug" / "ocirl", "-p", "ocirl-tools", "--bin", "ocirl")
