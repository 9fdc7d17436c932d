"""Pickling, and the vector API against separately stepped environments."""

import pickle

import numpy as np
import pytest
from conftest import random_actions

import mobile_sensing as ms


def test_pickle_round_trip_continues_identically():
    env = ms.parallel_env(comm_dim=2, comm={"dropout": 0.2})
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    for _ in range(17):
        env.step(random_actions(env, rng))
    clone = pickle.loads(pickle.dumps(env))
    assert clone.agents == env.agents
    for _ in range(30):
        acts = random_actions(env, rng)
        a = env.step(acts)
        b = clone.step(acts)
        # obs, rewards, terminations, truncations, infos: the same keys and values.
        for da, db in zip(a, b, strict=True):
            assert da.keys() == db.keys()
            for k in da:
                if isinstance(da[k], dict):
                    assert da[k] == db[k]
                else:
                    np.testing.assert_array_equal(da[k], db[k])
    # The seed sequence survives too.
    oa, _ = env.reset()
    ob, _ = clone.reset()
    np.testing.assert_array_equal(oa["vehicle_0"], ob["vehicle_0"])


def test_vector_env_matches_separately_stepped_envs():
    # Up to and including the first truncation: after it, world k's next
    # episode is seeded from its index k, which a lone env cannot share.
    m, steps = 3, 10
    v = ms.VectorEnv(m, comm_dim=2, episode_steps=10, threads=2)
    obs = v.reset(seed=8)
    assert obs.shape == (m, 12, 35) and obs.dtype == np.float32
    # The same worlds through the dict API, using the vector env's per-world seeds.
    singles = [ms.VectorEnv(1, comm_dim=2, episode_steps=10) for _ in range(m)]
    rng = np.random.default_rng(5)
    ref = [s._batch for s in singles]
    for k, s in enumerate(singles):
        s._batch.restore_json(_slice_snapshot(v, k))
    for t in range(steps):
        acts = rng.uniform(-1, 1, (m, 12, 4)).astype(np.float32)
        o, r, term, trunc, info = v.step(acts)
        for k, b in enumerate(ref):
            ok, rk, tk, trk, fk, ik = b.step(acts[k : k + 1])
            np.testing.assert_array_equal(r[k], rk[0])
            np.testing.assert_array_equal(info["final_observation"][k], fk[0])
            assert trunc[k] == trk[0] and term[k] == tk[0]
            assert trunc[k] == ((t + 1) % 10 == 0)
    assert info["battery"].shape == (m, 12)


def _slice_snapshot(v, k):
    import json

    snap = json.loads(v._batch.snapshot_json())
    kk = 2 * 12
    return json.dumps(
        {
            "batch": {
                "base_seed": snap["batch"]["base_seed"],
                "episodes": [snap["batch"]["episodes"][k]],
                "worlds": [snap["batch"]["worlds"][k]],
            },
            "received": snap["received"][k * kk : (k + 1) * kk],
        }
    )


def test_vector_env_results_do_not_depend_on_threads():
    outs = []
    for threads in (1, 2):
        v = ms.VectorEnv(4, threads=threads, episode_steps=7)
        o = v.reset(seed=1)
        rng = np.random.default_rng(0)
        trace = [o]
        for _ in range(20):
            o, r, *_ = v.step(rng.uniform(-1, 1, (4, 12, 2)))
            trace += [o, r]
        outs.append(trace)
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_vector_env_first_observation_after_auto_reset_has_no_messages():
    v = ms.VectorEnv(2, comm_dim=3, episode_steps=2)
    v.reset(seed=0)
    ones = np.ones((2, 12, 5), np.float32)
    o, *_ = v.step(ones)
    np.testing.assert_allclose(o[..., -3:], 1.0)
    o, _, _, trunc, info = v.step(ones)
    assert trunc.all()
    np.testing.assert_array_equal(o[..., -3:], 0.0)
    np.testing.assert_allclose(info["final_observation"][..., -3:], 1.0)


def test_vector_info_reports_the_last_step_of_an_episode_not_the_reset_world():
    # Regression: after an auto-reset, info["sensing"/"penalty"/"battery"] came
    # from the fresh world, so every episode's last step read as 0 sensing.
    vec = ms.VectorEnv(3, num_vehicles=4, width=12, height=12, stations=[[6, 6]], episode_steps=7)
    vec.reset(seed=1)
    rng = np.random.default_rng(0)
    truncated_steps = 0
    for _ in range(15):
        _, rewards, _, truncated, info = vec.step(rng.uniform(-1, 1, (3, 4, 2)).astype(np.float32))
        np.testing.assert_allclose(rewards, info["sensing"] - info["penalty"], rtol=1e-6, atol=1e-6)
        if truncated.any():
            truncated_steps += 1
            assert (info["sensing"][truncated].sum(axis=1) > 0).all()
            # A fresh world would report full batteries; the finished one has used some.
            assert (info["battery"][truncated] < 40).any(axis=1).all()
    assert truncated_steps == 2


@pytest.mark.parametrize("kwargs", [{}, {"depletion": "hard", "comm_dim": 2}])
def test_dict_api_returns_what_the_vector_api_returns(kwargs):
    # The dict API steps through its own fast path (Batch.step_single, plain
    # lists); it must give the vector API's numbers, agent by agent, also
    # once vehicles have stopped (hard mode) and only live agents act.
    env = ms.parallel_env("paper", **kwargs)
    obs, _ = env.reset(seed=3)
    vec = ms.VectorEnv(1, "paper", **kwargs)
    vec.reset(seed=0)
    vec._batch.restore_json(env._batch.snapshot_json())
    rng = np.random.default_rng(4)
    act_dim = env.action_space("vehicle_0").shape[0]
    steps = 0
    while env.agents:
        full = rng.uniform(-1, 1, (1, 12, act_dim)).astype(np.float32)
        live = list(env.agents)
        # A stopped vehicle takes no action in the dict API: zeros, as the env fills in.
        for i, a in enumerate(env.possible_agents):
            if a not in live:
                full[0, i] = 0.0
        o, r, term, trunc, info = env.step({a: full[0, env.possible_agents.index(a)] for a in live})
        vo, vr, vterm, vtrunc, vinfo = vec.step(full)
        for a in live:
            i = env.possible_agents.index(a)
            np.testing.assert_array_equal(o[a], vinfo["final_observation"][0, i])
            assert r[a] == float(vr[0, i])
            assert term[a] == (not bool(vinfo["alive"][0, i]))
            assert trunc[a] == bool(vtrunc[0])
            assert info[a]["battery"] == float(vinfo["battery"][0, i])
            assert info[a]["penalty"] == float(vinfo["penalty"][0, i])
            assert info[a]["team_sensing_reward"] == float(vinfo["team_sensing_reward"][0])
            assert info[a]["step"] == float(vinfo["step"][0])
        steps += 1
    assert steps > 0
