"""mobile_sensing: the ConComm mobile-sensing world for Python MARL libraries.

- ``parallel_env(**config)``: the PettingZoo parallel environment ``mobile_sensing_v1``.
- ``env(**config)``: its AEC version.
- ``VectorEnv(num_envs, **config)``: M worlds stepped in Rust at once.
- ``GymVectorEnv(num_worlds, **config)``: the same worlds as a
  ``gymnasium.vector.VectorEnv``, one sub-environment per vehicle.

See ``help(mobile_sensing.mobile_sensing_v1)`` for the full documentation.
"""

from . import mobile_sensing_v1
from ._core import __version__
from .gym_vector import GymVectorEnv
from .mobile_sensing_v1 import MobileSensingParallelEnv, config_toml, default_config, env, parallel_env, raw_env
from .vector import VectorEnv

__all__ = [
    "GymVectorEnv",
    "MobileSensingParallelEnv",
    "VectorEnv",
    "__version__",
    "config_toml",
    "default_config",
    "env",
    "mobile_sensing_v1",
    "parallel_env",
    "raw_env",
]
