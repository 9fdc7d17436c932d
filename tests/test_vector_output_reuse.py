"""VectorEnv.step reuses the output arrays of earlier steps that the caller
dropped: an array the caller still holds, in any form, is never written
again, and reuse changes no value."""

import numpy as np

import mobile_sensing as ms


def _actions(env, k):
    rng = np.random.default_rng(k)
    return rng.uniform(-1, 1, (env.num_envs, env.num_vehicles, env.act_dim)).astype(np.float32)


def _run(keep: bool, steps: int = 12, comm_dim: int = 0):
    """Observations and final observations of `steps` steps, copied as they
    come; with `keep`, the returned arrays themselves are kept too."""
    env = ms.VectorEnv(3, comm_dim=comm_dim, episode_steps=5)
    env.reset(seed=2)
    copies, kept = [], []
    for k in range(steps):
        obs, _, _, _, infos = env.step(_actions(env, k))
        copies.append((obs.copy(), infos["final_observation"].copy()))
        if keep:
            kept.append((obs, infos["final_observation"]))
    return copies, kept


def test_held_outputs_are_never_written_again():
    copies, kept = _run(keep=True)
    for (obs, fin), (obs_copy, fin_copy) in zip(kept, copies, strict=True):
        np.testing.assert_array_equal(obs, obs_copy)
        np.testing.assert_array_equal(fin, fin_copy)
    assert len({id(o) for o, _ in kept} | {id(f) for _, f in kept}) == 2 * len(kept)


def test_dropped_outputs_are_reused_with_the_same_values():
    # With messages the arrays are filled by another path (world
    # observations, then the received messages, zeros after a reset).
    for comm_dim in (0, 2):
        dropped, _ = _run(keep=False, comm_dim=comm_dim)
        held, _ = _run(keep=True, comm_dim=comm_dim)
        for (a_obs, a_fin), (b_obs, b_fin) in zip(dropped, held, strict=True):
            np.testing.assert_array_equal(a_obs, b_obs)
            np.testing.assert_array_equal(a_fin, b_fin)
    env = ms.VectorEnv(2)
    env.reset(seed=0)
    ids = set()
    for k in range(6):
        obs, *_ = env.step(_actions(env, k))
        ids.add(id(obs))
        del obs
    assert len(ids) <= 4, "dropped arrays should come back instead of new ones"


def test_views_and_tensors_keep_an_output_from_reuse():
    env = ms.VectorEnv(2)
    env.reset(seed=0)
    obs, *_ = env.step(_actions(env, 0))
    view = obs[1]
    shared = np.frombuffer(memoryview(obs), dtype=np.float32)
    before = (view.copy(), shared.copy())
    del obs
    for k in range(1, 8):
        env.step(_actions(env, k))
    np.testing.assert_array_equal(view, before[0])
    np.testing.assert_array_equal(shared, before[1])


def test_an_output_changed_in_place_before_it_was_dropped_is_not_reused():
    env = ms.VectorEnv(2)
    env.reset(seed=0)
    shape = (env.num_envs, env.num_vehicles, env.obs_dim)
    for k, change in enumerate(["reshape", "freeze", "retype"]):
        obs, *_ = env.step(_actions(env, 2 * k))
        if change == "reshape":
            obs.shape = (-1,)
        elif change == "freeze":
            obs.flags.writeable = False
        else:
            obs.dtype = np.int32
        del obs
        for j in range(3):
            obs, _, _, _, infos = env.step(_actions(env, 2 * k + 1 + j))
            for out in (obs, infos["final_observation"]):
                assert out.shape == shape and out.dtype == np.float32 and out.flags.writeable, change
            del obs, infos, out
