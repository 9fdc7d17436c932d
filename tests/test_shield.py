"""The cost signal (1 on a depletion event, Safety-Gymnasium's convention) in
every env's infos, and the battery shield seen from Python: random moves run
vehicles dry without it and never behind it."""

from __future__ import annotations

import numpy as np

import mobile_sensing as ms


def total_cost(shield: str) -> tuple[float, float]:
    """Depletion events and penalties of 300 random-move steps of 4 worlds."""
    env = ms.VectorEnv(4, shield=shield)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    cost = penalty = 0.0
    for _ in range(300):
        actions = rng.uniform(-1, 1, size=(4, env.num_vehicles, 2)).astype(np.float32)
        _, _, _, _, infos = env.step(actions)
        assert infos["cost"].shape == (4, env.num_vehicles)
        assert set(np.unique(infos["cost"])) <= {0.0, 1.0}
        cost += float(infos["cost"].sum())
        penalty += float(infos["penalty"].sum())
    return cost, penalty


def test_random_moves_deplete_without_the_shield_and_never_behind_it():
    cost, penalty = total_cost("none")
    assert cost > 100 and penalty == cost * 40.0  # c = 40 on each event
    assert total_cost("reserve") == (0.0, 0.0)


def test_every_agents_info_has_its_cost_even_without_a_penalty():
    env = ms.parallel_env(depletion_penalty=0.0)
    env.reset(seed=0)
    seen = 0.0
    for _ in range(120):
        actions = {a: np.array([1.0, 0.0], np.float32) for a in env.agents}  # full speed, east
        _, rewards, _, _, infos = env.step(actions)
        assert all(set(ms.mobile_sensing_v1.INFO_KEYS) <= set(i) for i in infos.values())
        seen += sum(i["cost"] for i in infos.values())
        assert all(i["penalty"] == 0.0 for i in infos.values())
    assert seen > 0, "running dry is a cost whatever the penalty"
