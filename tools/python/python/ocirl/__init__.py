"""ocirl from Python: the Rust driving simulator as Gymnasium environments.

>>> import gymnasium as gym, ocirl
>>> env = gym.make("ocirl/Drive-v0", town="town1")
>>> obs, info = env.reset(seed=0)

- :class:`DriveEnv` (``gymnasium.make("ocirl/Drive-v0", ...)``): one env.
- :class:`DriveVectorEnv` (``gymnasium.make_vec("ocirl/Drive-v0", num_envs=64,
  vectorization_mode="vector_entry_point")``): N envs stepped by the Rust ``VecEnv`` on all
  cores with the GIL released, same-step autoreset.
- :func:`load_dataset`: a demonstration dataset written by ``ocirl collect``, as numpy arrays.
- :class:`OcirlError` (a ``ValueError``): every error of the simulator, with its Rust message.
"""

from ocirl._ocirl import OBS_LAYOUT_VERSION, OcirlError, __version__, episode_seed, town_names
from ocirl.dataset import Dataset, DatasetError, load_dataset
from ocirl.env import DriveEnv
from ocirl.registration import register_envs
from ocirl.seeds import eval_episode_seed
from ocirl.vector import DriveVectorEnv

register_envs()

__all__ = [
    "OBS_LAYOUT_VERSION",
    "Dataset",
    "DatasetError",
    "DriveEnv",
    "DriveVectorEnv",
    "OcirlError",
    "__version__",
    "episode_seed",
    "eval_episode_seed",
    "load_dataset",
    "register_envs",
    "town_names",
]
