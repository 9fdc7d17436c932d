"""The RLlib integration: PPO with one policy shared by every vehicle trains
through RLlib's ParallelPettingZooEnv and writes the run-folder schema, scored
by the native execution phase. RLlib pins its own Gymnasium, so it is not in
the test venv: these tests run where it is installed (``scripts/bench_external
--learners rllib`` makes such a venv, ``.venv-rllib``)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("ray.rllib", exc_type=ImportError)

from concomm_integrations import rllib as ms_rllib  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

TINY = dict(batch_env_steps=100, epochs=1, eval_every=100, eval_seeds=(1000,), eval_steps=20)


def test_wrapped_env_steps_every_vehicle():
    env = ms_rllib.make_env({"episode_steps": 5})
    obs, _ = env.reset(seed=0)
    assert len(obs) == 12 and all(o.shape == (33,) for o in obs.values())
    _, rewards, terms, truncs, _ = env.step({a: env.action_space[a].sample() for a in obs})
    assert set(rewards) == set(obs) and terms["__all__"] is False and truncs["__all__"] is False


def test_ppo_writes_a_run_folder_with_the_metrics_schema(tmp_path):
    out = tmp_path / "run"
    algo, rows = ms_rllib.train_ppo(200, seed=0, out=out, **TINY)
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    # 2 batches x 1 epoch x (100 env steps x 12 vehicles / minibatch of 100 transitions)
    assert summary["algo"] == "rllib-ppo" and summary["steps"] == 200 and summary["updates"] == 24
    assert (out / "rllib_checkpoint").is_dir()
    again = ms_rllib.evaluate(algo, ms_rllib.env_config(), eval_seeds=(1000,), eval_steps=20)
    assert again["avg_reward"] == pytest.approx(summary["avg_reward_per_vehicle_step"], abs=1e-9)
    algo.stop()


@pytest.mark.parametrize("field", ["total_steps", "batch_env_steps", "epochs", "eval_every"])
def test_bad_budget_is_a_clear_error(field):
    kwargs = {**TINY, field: 0} if field != "total_steps" else TINY
    total = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=field):
        ms_rllib.train_ppo(total, **kwargs)
