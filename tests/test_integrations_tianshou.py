"""The Tianshou integration: PPO with one policy shared by every vehicle, each
vehicle one env of Tianshou's vectorised env, writes the run-folder schema,
scored by the native execution phase. Tianshou is not in the test venv: these
tests run where it is installed (``scripts/bench_external --learners tianshou``
makes such a venv, ``.venv-tianshou``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("tianshou.algorithm", exc_type=ImportError)

from concomm_integrations import tianshou as ms_tianshou  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

TINY = dict(batch_env_steps=100, epochs=1, eval_every=100, eval_seeds=(1000,), eval_steps=20)


def test_fleet_env_steps_every_vehicle_and_hands_over_the_last_observation():
    env = ms_tianshou.FleetVectorEnv(2, seed=0, episode_steps=3)
    assert len(env) == 24 and env.action_space[0].shape == (2,)
    obs, info = env.reset()
    assert obs.shape == (24, 33) and info[5]["env_id"] == 5
    for _ in range(3):
        last, rew, term, trunc, info = env.step(np.zeros((24, 2), np.float32))
        assert last.shape == (24, 33) and rew.shape == (24,) and not term.any()
    assert trunc.all()  # the episode of 3 steps ended for every vehicle of both worlds
    first, _ = env.reset(env_id=[0, 1])
    assert not np.array_equal(first, last[:2])  # the new episode's observation, not the last one
    with pytest.raises(ValueError, match="every vehicle steps together"):
        env.step(np.zeros((1, 2), np.float32), id=[0])
    env.step(np.zeros((24, 2), np.float32))
    with pytest.raises(ValueError, match="only the vehicles of a world whose episode ended"):
        env.reset(env_id=[3])
    env.close()


def test_ppo_writes_a_run_folder_with_the_metrics_schema(tmp_path):
    out = tmp_path / "run"
    algorithm, rows = ms_tianshou.train_ppo(200, seed=0, out=out, **TINY)
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    # 2 rollouts x 1 pass x ceil(100 env steps x 12 vehicles / minibatch of 3000 transitions)
    assert summary["algo"] == "tianshou-ppo" and summary["steps"] == 200 and summary["updates"] == 2
    assert (out / "policy.pt").is_file()
    again = ms_tianshou.evaluate(algorithm.policy, ms_tianshou.env_config(), eval_seeds=(1000,), eval_steps=20)
    assert again["avg_reward"] == pytest.approx(summary["avg_reward_per_vehicle_step"], abs=1e-9)
    assert np.isfinite(rows[-1]["critic_loss"]) and np.isfinite(rows[-1]["actor_loss"])


def test_same_seed_same_run():
    _, first = ms_tianshou.train_ppo(200, seed=3, **TINY)
    _, second = ms_tianshou.train_ppo(200, seed=3, **TINY)
    keep = [k for k in first[0] if k != "wall_time_s"]
    # Every column but the wall time, NaN equal to NaN (no critic is evaluated).
    np.testing.assert_equal([[r[k] for k in keep] for r in first], [[r[k] for k in keep] for r in second])


def test_a_hard_depletion_world_is_refused_by_name():
    with pytest.raises(ValueError, match="depletion"):
        ms_tianshou.train_ppo(100, depletion="hard", **TINY)


@pytest.mark.parametrize(
    "field", ["total_steps", "batch_env_steps", "epochs", "minibatch_agent_steps", "eval_every", "hidden"]
)
def test_bad_budget_is_a_clear_error(field):
    kwargs = {**TINY, field: 0} if field != "total_steps" else TINY
    total = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=field):
        ms_tianshou.train_ppo(total, **kwargs)
