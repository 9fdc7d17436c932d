"""The dict API's step has two paths: Rust reads a dict of finite float32
vectors and builds the five dicts itself, and the Python wrapper checks
anything else. Both must give the same step, value for value and type for
type, and the Rust path must hand over, with no world moved, whatever it
does not take."""

import types

import numpy as np
import pytest

import mobile_sensing as ms
from mobile_sensing.mobile_sensing_v1 import INFO_KEYS

CONFIGS = [
    pytest.param({}, id="relaxed"),
    pytest.param({"comm_dim": 2}, id="messages"),
    # No charging: vehicles run out of battery one by one and leave env.agents.
    pytest.param({"depletion": "hard", "battery_capacity": 20.0, "charge_amount": 0.0}, id="deaths"),
]


def same_step(a, b):
    """Asserts two step results are equal, dict order and value types included."""
    for da, db in zip(a, b, strict=True):
        assert list(da) == list(db)
        for key in da:
            va, vb = da[key], db[key]
            assert type(va) is type(vb), key
            if isinstance(va, np.ndarray):
                assert va.dtype == vb.dtype and va.shape == vb.shape
                np.testing.assert_array_equal(va, vb)
            else:
                assert va == vb, key


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_rust_dicts_match_the_checking_path_over_whole_episodes(kwargs):
    fast = ms.parallel_env(num_vehicles=4, episode_steps=60, **kwargs)
    slow = ms.parallel_env(num_vehicles=4, episode_steps=60, **kwargs)
    checked_steps = []
    inner = fast._batch.step_single
    fast._batch.step_single = lambda batch: checked_steps.append(len(fast.agents)) or inner(batch)
    rng = np.random.default_rng(3)
    act_dim = fast.action_space("vehicle_0").shape[0]
    for episode in range(2):
        fast.reset(seed=episode)
        slow.reset(seed=episode)
        steps = 0
        while fast.agents:
            assert slow.agents == fast.agents
            rows = rng.uniform(-1.3, 1.3, (len(fast.agents), act_dim)).astype(np.float32)
            float32_dict = {a: row for a, row in zip(fast.agents, rows, strict=True)}
            # A mapping of lists is never the Rust path's case.
            lists = types.MappingProxyType({a: row.tolist() for a, row in float32_dict.items()})
            same_step(fast.step(float32_dict), slow.step(lists))
            steps += 1
        assert slow.agents == [] and steps > 0
    # The checking path ran only where some agent had left.
    assert all(live < 4 for live in checked_steps)
    if kwargs.get("depletion") == "hard":
        assert checked_steps, "no vehicle died: the test did not reach the checking path"


@pytest.mark.parametrize(
    "bad, error, message",
    [
        (np.array([np.nan, 0.0], np.float32), ValueError, "action for vehicle_1 has nan at index 0"),
        (np.array([0.0, -np.inf], np.float32), ValueError, "action for vehicle_1 has -inf at index 1"),
        (np.zeros(3, np.float32), ValueError, r"action for vehicle_1 has shape \(3,\), expected \(2,\)"),
        (np.zeros((1, 2), np.float32), ValueError, r"has shape \(1, 2\), expected \(2,\)"),
    ],
)
def test_a_float32_action_it_cannot_take_gets_the_wrappers_error(bad, error, message):
    env = ms.parallel_env(num_vehicles=3)
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    actions["vehicle_1"] = bad
    with pytest.raises(error, match=message):
        env.step(actions)
    assert env.world_state()["step"] == 0


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda a: a.pop("vehicle_2"), "missing action for agent 'vehicle_2'"),
        (lambda a: a.update(vehicle_7=np.zeros(2, np.float32)), "unknown agent 'vehicle_7'"),
        (lambda a: a.update({("not", "a name"): np.zeros(2, np.float32)}), "unknown agent"),
    ],
)
def test_a_dict_with_other_keys_gets_the_wrappers_error(mutate, message):
    env = ms.parallel_env(num_vehicles=3)
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    mutate(actions)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    assert env.world_state()["step"] == 0


def test_strided_and_read_only_float32_actions_step_like_contiguous_ones():
    a = ms.parallel_env(num_vehicles=3)
    b = ms.parallel_env(num_vehicles=3)
    a.reset(seed=5)
    b.reset(seed=5)
    wide = np.random.default_rng(0).uniform(-1, 1, (3, 4)).astype(np.float32)
    strided = {f"vehicle_{i}": wide[i, ::2] for i in range(3)}
    frozen = {k: v.copy() for k, v in strided.items()}
    for v in frozen.values():
        v.flags.writeable = False
    same_step(a.step(strided), b.step(frozen))


def test_observations_are_float32_rows_and_the_callers_dict_is_untouched():
    env = ms.parallel_env(num_vehicles=3)
    env.reset(seed=0)
    actions = {a: np.full(2, 0.5, np.float32) for a in env.agents}
    kept = {a: v.copy() for a, v in actions.items()}
    obs, rew, terms, truncs, infos = env.step(actions)
    for a in env.possible_agents:
        assert obs[a].dtype == np.float32 and obs[a].shape == env.observation_space(a).shape
        assert type(rew[a]) is float and terms[a] is False and truncs[a] is False
        assert set(infos[a]) == set(INFO_KEYS)
        np.testing.assert_array_equal(actions[a], kept[a])
    assert list(actions) == env.possible_agents
