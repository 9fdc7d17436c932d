"""The Rust world against the pure-NumPy reference (mobile_sensing.reference),
step by step over many random steps: movement, battery, charging, depletion,
sensing, rewards, observations and messages."""

import numpy as np
import pytest

import mobile_sensing as ms
from mobile_sensing.reference import ReferenceWorld

CASES = {
    "paper": dict(scenario="paper"),
    "scale": dict(scenario="scale"),
    # Many stations, so that random walkers both charge and run dry.
    "hard": dict(
        scenario="paper",
        depletion="hard",
        battery_capacity=12.0,
        charge_radius=1.5,
        stations=[[x, y] for x in range(2, 40, 6) for y in range(2, 40, 6)],
    ),
    "comm_range": dict(scenario="paper", comm={"receivers": "range", "range": 6.0}),
    "position_features": dict(scenario="paper", position_features=3, agent_id=True),
    # Episodes of 300 steps cross 30 hours (10 steps an hour).
    "hour_features": dict(scenario="paper", agent_id=True, hour_features=True),
    "battery_slack": dict(scenario="paper", hour_features=True, battery_slack=True),
    "battery_slack_scale": dict(scenario="scale", battery_slack=True),
    # A 3 x 3 cut of the 40 x 40 map (cells of 13 or 14 points), behind
    # the slack, and an uneven 7 x 7 one of the 80 x 80 map.
    "seen_map": dict(scenario="paper", battery_slack=True, seen_map=3),
    "seen_map_scale": dict(scenario="scale", seen_map=7),
    # Four steps back behind a seen map, and one on the larger map: at an
    # episode's start the missing steps are the start position.
    "recent_path": dict(scenario="paper", seen_map=2, recent_path=4),
    "recent_path_scale": dict(scenario="scale", recent_path=1),
    # Uniform actions in [-1.3, 1.3]^2 fall inside a 0.4 zone about 1 time in 10.
    "action_deadzone": dict(scenario="paper", action_deadzone=0.4),
    "action_deadzone_polar": dict(scenario="paper", action_deadzone=0.4, action_mapping="polar"),
    # v0's dynamics and observations, still a config away.
    "v0_options": dict(scenario="paper", action_mapping="polar", station_offset_cells=0.0, patch_values="intensity"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rust_world_matches_numpy_reference(case):
    kwargs = dict(CASES[case])
    scenario = kwargs.pop("scenario")
    k = 3
    steps = 60 if scenario == "scale" else 300
    env = ms.parallel_env(scenario, comm_dim=k, episode_steps=10_000, **kwargs)
    ref = ReferenceWorld(env.config, env.event_levels(), env.world_state()["stations"])
    rng = np.random.default_rng(11)
    env.reset(seed=5)
    n = len(env.possible_agents)
    checked_penalty = checked_charge = 0
    for t in range(steps):
        before = env.world_state()
        live = list(env.agents)
        unit = rng.uniform(-1.3, 1.3, (n, 2 + k)).astype(np.float32)
        obs, rew, term, _, _ = env.step({a: unit[i] for i, a in enumerate(env.possible_agents) if a in live})
        after = env.world_state()
        alive0 = before["alive"]
        phys = ref.unit_to_physical(unit[:, :2])
        # Movement: x += v sin(phi), y += v cos(phi), clamped.
        np.testing.assert_allclose(ref.move(before["positions"], phys, alive0), after["positions"], atol=2e-5)
        # Battery, charging, depletion (at the world's new positions).
        bat, penalty, alive1 = ref.battery(before["batteries"], phys, after["positions"], alive0)
        np.testing.assert_allclose(bat, after["batteries"], atol=1e-4)
        np.testing.assert_array_equal(alive1, after["alive"])
        checked_penalty += int((penalty > 0).sum())
        checked_charge += int((after["batteries"] > before["batteries"]).sum())
        # Sensing rewards with the world's intensities at the new step.
        r, team, covered = ref.rewards(after["positions"], after["alive"], after["intensities"], penalty)
        got = np.array([rew.get(a, np.nan) for a in env.possible_agents])
        np.testing.assert_allclose(
            got[[a in live for a in env.possible_agents]],
            r[[a in live for a in env.possible_agents]],
            rtol=1e-4,
            atol=1e-3,
        )
        for a in live:
            assert term[a] == (not after["alive"][env.possible_agents.index(a)])
        # The recent path: the start position after a reset, then one step more each step.
        if t == 0:
            start = np.broadcast_to(before["positions"][:, None, :], before["recent_path"].shape)
            np.testing.assert_array_equal(before["recent_path"], start)
        trail = ref.shift_trail(before["recent_path"], before["positions"])
        np.testing.assert_array_equal(after["recent_path"], trail)
        # Observations: world part and the message part (sent before moving).
        want = ref.observe(
            after["positions"],
            after["batteries"],
            after["alive"],
            after["last_actions"],
            after["intensities"],
            after["hour"],
            before["seen_map"],
            trail,
        )
        msgs = ref.aggregate(before["positions"], alive0, np.clip(unit[:, 2:], -1, 1))
        for i, a in enumerate(env.possible_agents):
            if a in obs:
                np.testing.assert_allclose(obs[a][:-k], want[i], atol=2e-5, err_msg=f"step {t} {a}")
                np.testing.assert_allclose(obs[a][-k:], msgs[i], atol=1e-5, err_msg=f"step {t} {a} messages")
        if not env.agents:
            break
    assert checked_charge > 0, "the rollout should include charging"
    if case != "scale":
        assert checked_penalty > 0, "the rollout should include depleted batteries"


def test_noise_is_uniform_zero_one_and_fresh_every_step():
    env = ms.parallel_env(noise_scale=1.0)
    env.reset(seed=0)
    draws = []
    prev = None
    for _ in range(30):
        ws = env.world_state()
        noise = ws["intensities"] - ws["levels"]
        assert (noise >= 0).all() and (noise < 1).all()
        if prev is not None:
            assert not np.array_equal(noise, prev)
        prev = noise
        draws.append(noise.ravel())
        env.step({a: np.zeros(2) for a in env.agents})
    draws = np.concatenate(draws)
    assert abs(draws.mean() - 0.5) < 0.01 and abs(draws.var() - 1 / 12) < 0.005
