"""Glue for external MARL libraries: the few lines each needs to train on
``mobile_sensing_v1``, scored with the project's execution-phase protocol
(:mod:`mobile_sensing.evaluation`) and written as a run folder
(docs/metrics.md), so their numbers sit beside the native learners'.

- :mod:`concomm_integrations.sb3`: stable-baselines3 through
  SuperSuit, one policy shared by every vehicle; fixes SuperSuit's missing
  ``seed()`` and its hard-mode episodes that never end.
  ``python -m concomm_integrations.sb3 --help``.
- :mod:`concomm_integrations.torchrl`: TorchRL's PettingZoo wrapper
  with every vehicle in one group, and a short MAPPO built from TorchRL's
  parts (collector, clipped PPO loss, GAE).
  ``python -m concomm_integrations.torchrl --help``.
- :mod:`concomm_integrations.rllib`: RLlib's PPO (new API stack)
  through its ``ParallelPettingZooEnv``, every vehicle mapped to one shared
  policy, in one process. RLlib pins its own Gymnasium: a venv of its own.
  ``python -m concomm_integrations.rllib --help``.
- :mod:`concomm_integrations.agilerl`: AgileRL's IPPO with one actor
  and critic shared by every vehicle (AgileRL's agent groups), in AgileRL's
  single-env vectoriser. AgileRL pins its own PettingZoo: a venv of its own.
  ``python -m concomm_integrations.agilerl --help``.
- :mod:`concomm_integrations.benchmarl`: a BenchMARL task of this
  env (``MobileSensingTask`` and its YAML), so that BenchMARL's own
  algorithms (MAPPO, IPPO, MADDPG, MASAC, ...) train on it. BenchMARL pins
  TorchRL < 0.12: a venv of its own.
  ``python -m concomm_integrations.benchmarl --help``.
- :mod:`concomm_integrations.tianshou`: Tianshou's PPO with one
  policy shared by every vehicle, each vehicle one env of a Tianshou
  vectorised env (``FleetVectorEnv``; Tianshou's own PettingZoo wrapper is
  AEC only). ``python -m concomm_integrations.tianshou --help``.

Each integration imports its library only when it is used; install it with
the matching extra, e.g. ``pip install ./py-env "./integrations-py[sb3]"``.
"""
