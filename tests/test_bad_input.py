"""Bad input gives a typed error that names what was wrong, never a panic
and never a silent wrong result; the caller's arrays are never modified."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import mobile_sensing as ms


@pytest.fixture
def env():
    e = ms.parallel_env(num_vehicles=3)
    e.reset(seed=0)
    return e


def good(env):
    return {a: np.zeros(2, np.float32) for a in env.agents}


@pytest.mark.parametrize(
    "mutate, error, message",
    [
        (lambda a: a.pop("vehicle_1"), ValueError, "missing action for agent 'vehicle_1'"),
        (
            lambda a: a.update(vehicle_9=np.zeros(2)),
            ValueError,
            "unknown agent 'vehicle_9'; expected one of vehicle_0 ... vehicle_2",
        ),
        (lambda a: a.update(car=np.zeros(2)), ValueError, "unknown agent 'car'"),
        (
            lambda a: a.update(vehicle_0=np.array([np.nan, 0.0])),
            ValueError,
            r"action for vehicle_0 has nan at index 0, expected finite numbers in \[-1, 1\]",
        ),
        (lambda a: a.update(vehicle_2=np.array([0.0, np.inf])), ValueError, "action for vehicle_2 has inf at index 1"),
        (
            lambda a: a.update(vehicle_0=np.zeros(3)),
            ValueError,
            r"action for vehicle_0 has shape \(3,\), expected \(2,\)",
        ),
        (lambda a: a.update(vehicle_0=np.zeros((1, 2))), ValueError, r"has shape \(1, 2\), expected \(2,\)"),
        (
            lambda a: a.update(vehicle_0=np.array(["a", "b"])),
            TypeError,
            "action for vehicle_0 has dtype <U1, expected real numbers",
        ),
        (lambda a: a.update(vehicle_0=np.array([1 + 2j, 0])), TypeError, "has dtype complex128"),
        (lambda a: a.update(vehicle_0=np.array([True, False])), TypeError, "has dtype bool"),
        (
            lambda a: a.update(vehicle_0=None),
            TypeError,
            "action for vehicle_0 must be an array of 2 numbers, got NoneType",
        ),
        (lambda a: a.update(vehicle_0="fast"), TypeError, "got str"),
        (lambda a: a.update(vehicle_0=object()), TypeError, "has dtype object"),
    ],
)
def test_bad_actions_raise_typed_errors_naming_the_agent(env, mutate, error, message):
    actions = good(env)
    mutate(actions)
    before = env.world_state()
    with pytest.raises(error, match=message):
        env.step(actions)
    after = env.world_state()
    np.testing.assert_array_equal(before["positions"], after["positions"])
    assert after["step"] == before["step"]


def test_actions_not_a_dict(env):
    with pytest.raises(TypeError, match="actions must be a dict mapping agent names to arrays, got list"):
        env.step([np.zeros(2)] * 3)


def test_out_of_range_actions_are_clipped_like_gymnasium(env):
    a = ms.parallel_env(num_vehicles=3)
    b = ms.parallel_env(num_vehicles=3)
    a.reset(seed=1)
    b.reset(seed=1)
    wild = {n: np.array([5.0, -1e300]) for n in a.agents}
    clipped = {n: np.array([1.0, -1.0]) for n in b.agents}
    oa, ra, *_ = a.step(wild)
    ob, rb, *_ = b.step(clipped)
    assert ra == rb
    for n in oa:
        np.testing.assert_array_equal(oa[n], ob[n])


def test_integer_and_float64_actions_are_accepted(env):
    env.step({n: np.array([1, 0]) for n in env.agents})
    env.step({n: [0.5, -0.5] for n in env.agents})


def test_callers_arrays_are_never_modified(env):
    actions = {n: np.array([3.0, -7.0]) for n in env.agents}
    copies = {n: v.copy() for n, v in actions.items()}
    env.step(actions)
    for n in actions:
        np.testing.assert_array_equal(actions[n], copies[n])
    v = ms.VectorEnv(2, num_vehicles=3)
    v.reset(0)
    batch = np.full((2, 3, 2), 4.0, np.float32)
    keep = batch.copy()
    v.step(batch)
    np.testing.assert_array_equal(batch, keep)


def test_done_agent_must_not_act():
    env = ms.parallel_env(num_vehicles=2, depletion="hard", battery_capacity=2.0)
    env.reset(seed=0)
    while len(env.agents) == 2:
        env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    gone = "vehicle_0" if "vehicle_0" not in env.agents else "vehicle_1"
    if env.agents:
        with pytest.raises(ValueError, match=f"agent '{gone}' is done"):
            env.step({a: np.zeros(2) for a in [*env.agents, gone]})


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (dict(num_vehicels=3), ValueError, "unknown config key `num_vehicels`; did you mean `num_vehicles`"),
        (
            dict(num_vehicles=0),
            ValueError,
            r"invalid config field `num_vehicles`: expected an integer in \[1, 4096\], got 0",
        ),
        (dict(sensing_radius=-1.0), ValueError, "sensing_radius"),
        (dict(comm__dropout=1.5), ValueError, r"comm.dropout.*\[0, 1\)"),
        (dict(comm={"range": 0.0, "receivers": "range"}), ValueError, "comm.range"),
        (dict(depletion="soft"), ValueError, "unknown variant `soft`"),
        (dict(start_hour=25), ValueError, "start_hour"),
        (dict(max_speed=float("nan")), ValueError, "config values must be numbers"),
        (dict(map={"source": "street_graph", "path": "/no/such.csv"}), ValueError, "could not read street graph"),
        (dict(comm_dim=-1), ValueError, r"comm_dim must be in \[0, 64\], got -1"),
        (
            dict(comm={"aggregation": "directional"}, comm_dim=2),
            ValueError,
            r'comm.aggregation = "directional" is for the native learners only.*expected the "mean"',
        ),
        (
            dict(comm={"aggregation": "attention"}, comm_dim=6),
            ValueError,
            r'comm.aggregation = "attention" is for the native learners only.*expected the "mean"',
        ),
        (dict(comm={"attention_dim": 0}), ValueError, r"comm.attention_dim.*\[1, 64\], got 0"),
        (dict(comm_dim=2.5), TypeError, "comm_dim must be an integer, got float"),
        (dict(render_mode="video"), ValueError, "render_mode must be one of"),
        (dict(scenario="huge"), ValueError, "unknown scenario `huge`"),
        (dict(config=42), TypeError, "config must be a path or a dict, got int"),
        (dict(config="/no/such/config.toml"), ValueError, "could not read config file"),
    ],
)
def test_bad_config_names_the_field(kwargs, error, message):
    with pytest.raises(error, match=message):
        ms.parallel_env(**kwargs)


def test_config_file_is_read(tmp_path):
    p = tmp_path / "world.toml"
    p.write_text('scenario = "scale"\nnum_vehicles = 7\n[comm]\ndropout = 0.25\n')
    env = ms.parallel_env(None, config=p)
    assert len(env.possible_agents) == 7 and env.config["width"] == 80
    assert env.config["comm"]["dropout"] == 0.25


@pytest.mark.parametrize(
    "actions, error, message",
    [
        (np.zeros((2, 3)), ValueError, r"actions have shape \(2, 3\), expected \(2, 3, 2\)"),
        (np.zeros((3, 3, 2)), ValueError, "expected \\(2, 3, 2\\)"),
        (np.array([[[0, 0]] * 3] * 2, dtype=object), TypeError, "dtype object"),
        ("go", TypeError, "got str"),
    ],
)
def test_vector_env_bad_actions(actions, error, message):
    v = ms.VectorEnv(2, num_vehicles=3)
    v.reset(0)
    with pytest.raises(error, match=message):
        v.step(actions)


def test_vector_env_nan_names_env_and_vehicle():
    v = ms.VectorEnv(2, num_vehicles=3)
    v.reset(0)
    a = np.zeros((2, 3, 2), np.float32)
    a[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2, 0\] \(env 1, vehicle_2\) is nan"):
        v.step(a)


def test_vector_env_bad_constructor_arguments():
    with pytest.raises(ValueError, match="num_envs must be in"):
        ms.VectorEnv(0)
    with pytest.raises(TypeError, match="threads must be an integer"):
        ms.VectorEnv(2, threads="many")


def test_unknown_agent_space_lookup():
    env = ms.parallel_env(num_vehicles=2)
    with pytest.raises(ValueError, match="unknown agent 'vehicle_5'"):
        env.observation_space("vehicle_5")


def test_corrupted_pickle_state_is_a_clear_error():
    env = ms.parallel_env(num_vehicles=2)
    env.reset(seed=0)
    state = env.__getstate__()
    state["snapshot"] = state["snapshot"][:-10]
    fresh = ms.MobileSensingParallelEnv.__new__(ms.MobileSensingParallelEnv)
    with pytest.raises(ValueError, match="corrupted environment snapshot"):
        fresh.__setstate__(state)


@settings(max_examples=150, deadline=None)
@given(
    hnp.arrays(
        dtype=st.sampled_from([np.float32, np.float64, np.int64, np.int8, np.float16, np.bool_, np.complex64]),
        shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4),
        elements=None,
    )
)
def test_random_arrays_never_crash_step(arr):
    env = ms.parallel_env(num_vehicles=2)
    env.reset(seed=0)
    try:
        env.step({a: arr for a in env.agents})
    except (ValueError, TypeError) as e:
        assert "vehicle_" in str(e), str(e)
    else:
        assert arr.shape == (2,) and arr.dtype.kind in "fiu" and np.isfinite(arr.astype(np.float64)).all()
    v = ms.VectorEnv(1, num_vehicles=2)
    v.reset(0)
    try:
        v.step(arr)
    except (ValueError, TypeError) as e:
        assert "actions" in str(e), str(e)


def test_vector_step_before_reset_is_an_error_like_the_parallel_env():
    # Regression: VectorEnv(2).step(...) before reset() returned rewards.
    v = ms.VectorEnv(2, num_vehicles=3)
    with pytest.raises(RuntimeError, match=r"before reset\(\); call reset\(\) first"):
        v.step(np.zeros((2, 3, 2), np.float32))
    v.reset(seed=0)
    v.step(np.zeros((2, 3, 2), np.float32))


def test_a_config_files_scenario_is_kept(tmp_path):
    # Regression: parallel_env(config=FILE) with scenario = "scale" in the file built the paper world.
    path = tmp_path / "scale.toml"
    path.write_text('scenario = "scale"\nnum_vehicles = 64\n')
    assert len(ms.parallel_env(config=path).possible_agents) == 64
    assert ms.VectorEnv(1, config=path).num_vehicles == 64
    assert ms.parallel_env(config=path).config["width"] == 80
    with pytest.raises(ValueError, match='scenario `paper` was named, but the config file says scenario = "scale"'):
        ms.parallel_env("paper", config=path)


def test_aggregate_messages_checks_dim_against_the_messages_before_allocating():
    """Regression: the output was sized from ``dim`` alone, so a huge ``dim``
    from Python could ask for an allocation the process cannot survive."""
    batch = ms.parallel_env()._batch
    n = batch.num_vehicles
    out = batch.aggregate_messages(0, np.ones(n * 2, np.float32), 2)
    assert out.shape == (n * 2,)
    for dim in (3, 2**40, 2**63):
        with pytest.raises(ValueError, match=rf"messages has {n * 2} values; expected {n} vehicles x dim {dim}"):
            batch.aggregate_messages(0, np.ones(n * 2, np.float32), dim)
