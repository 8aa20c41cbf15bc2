"""Registers ``ocirl/Drive-v0`` with Gymnasium (done by ``import ocirl``)."""

import gymnasium

ENV_ID = "ocirl/Drive-v0"


def register_envs() -> None:
    """Registers the environments once; calling it again does nothing."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="ocirl.env:DriveEnv",
        vector_entry_point="ocirl.vector:DriveVectorEnv",
        # The simulator is deterministic: same seed and actions, same trajectory, bit for bit.
        nondeterministic=False,
        # Episodes end inside the simulator (route done, time limit), never by a wrapper.
        max_episode_steps=None,
    )
