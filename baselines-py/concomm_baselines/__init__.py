"""concomm_baselines: MADDPG and MAPPO in PyTorch for the mobile-sensing world.

stable-baselines3-style API on a ``mobile_sensing.VectorEnv``::

    import mobile_sensing as ms
    from concomm_baselines import MAPPO
    model = MAPPO(ms.VectorEnv(8), seed=0)
    model.learn(20_000, out="results/mappo")
    actions, state = model.predict(obs, deterministic=True)
    model.save("mappo.pt"); model = MAPPO.load("mappo.pt")

Runs write the same files and metrics schema as the native ``concomm`` CLI
(docs/metrics.md) and are evaluated with its execution-phase protocol.
"""

from .maddpg import MADDPG
from .mappo import MAPPO

__all__ = ["MADDPG", "MAPPO"]
