"""The AgileRL integration: IPPO with one actor and critic shared by every
vehicle trains through AgileRL's single-env vectoriser and writes the
run-folder schema, scored by the native execution phase. AgileRL pins its own
PettingZoo and TensorDict, so it is not in the test venv: these tests run where
it is installed (``scripts/bench_external --learners agilerl`` makes such a
venv, ``.venv-agilerl``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("agilerl.algorithms.ippo", exc_type=ImportError)

from concomm_integrations import agilerl as ms_agilerl  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

TINY = dict(learn_step=100, epochs=1, eval_every=100, eval_seeds=(1000,), eval_steps=20)


def test_vectorised_env_steps_every_vehicle_with_a_batch_axis():
    env = ms_agilerl.make_vec_env({"episode_steps": 5})
    obs, _ = env.reset(seed=0)
    assert len(obs) == 12 and all(o.shape == (1, 33) for o in obs.values())
    _, rewards, terms, truncs, _ = env.step({a: np.zeros((1, 2), np.float32) for a in obs})
    assert set(rewards) == set(obs) and not any(t[0] for t in terms.values())
    env.close()


def test_ippo_writes_a_run_folder_with_the_metrics_schema(tmp_path):
    out = tmp_path / "run"
    agent, rows = ms_agilerl.train_ippo(200, seed=0, out=out, **TINY)
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    # 2 rollouts x 1 epoch x ceil(100 env steps x 12 vehicles / minibatch of 3000 transitions)
    assert summary["algo"] == "agilerl-ippo" and summary["steps"] == 200 and summary["updates"] == 2
    assert (out / "agilerl_checkpoint.pt").is_file()
    again = ms_agilerl.evaluate(agent, ms_agilerl.env_config(), eval_seeds=(1000,), eval_steps=20)
    assert again["avg_reward"] == pytest.approx(summary["avg_reward_per_vehicle_step"], abs=1e-9)


def test_same_seed_same_run():
    _, first = ms_agilerl.train_ippo(200, seed=3, **TINY)
    _, second = ms_agilerl.train_ippo(200, seed=3, **TINY)
    keep = [k for k in first[0] if k != "wall_time_s"]
    # Every column but the wall time, NaN equal to NaN (no critic is evaluated).
    np.testing.assert_equal([[r[k] for k in keep] for r in first], [[r[k] for k in keep] for r in second])
    assert np.isfinite(first[-1]["critic_loss"]) and np.isfinite(first[-1]["actor_loss"])


def _tagged_rollout(agents: list[str], steps: int) -> tuple:
    """A rollout whose every entry of vehicle a at step t holds 10 a + t, in
    the layout of ``_collect`` (per agent, a list over steps of (1, ...))."""

    def tag(a: int, t: int, *shape: int) -> np.ndarray:
        return np.full((1, *shape), 10.0 * a + t, np.float32)

    per_step = lambda *shape: {n: [tag(a, t, *shape) for t in range(steps)] for a, n in enumerate(agents)}  # noqa: E731
    states, actions, log_probs = per_step(3), per_step(2), per_step()
    rewards, dones, values = per_step(), {n: [np.zeros(1)] * steps for n in agents}, per_step()
    next_obs = {n: tag(a, steps, 3) for a, n in enumerate(agents)}
    return states, actions, log_probs, rewards, dones, values, next_obs, {n: np.zeros(1) for n in agents}


def _batches_of(cls, agents: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The flat observations and old log-probabilities that ``cls``'s update
    batches from a tagged rollout (read where it moves them to its device)."""
    from gymnasium import spaces

    seen = {}

    class Spy(cls):
        def to_device(self, *tensors):
            seen["obs"], seen["log_probs"] = tensors[0], tensors[2]
            return super().to_device(*tensors)

    box = lambda n: spaces.Box(-100.0, 100.0, (n,), np.float32)  # noqa: E731
    agent = Spy(observation_spaces=[box(3)] * len(agents), action_spaces=[box(2)] * len(agents), agent_ids=agents,
                batch_size=4, learn_step=5, update_epochs=1, device="cpu")  # fmt: skip
    agent.learn(_tagged_rollout(agents, steps=5))
    return np.asarray(seen["obs"])[:, 0], np.asarray(seen["log_probs"]).reshape(-1)


def test_agilerl_batches_a_shared_groups_observations_and_advantages_in_different_orders():
    # Regression: AgileRL IPPO stayed below random moves at every setting
    # (-23.6 to -36.3) because its update paired each vehicle's step with
    # another's advantage. If a release fixes this, SharedIPPO is not needed.
    obs, log_probs = _batches_of(ms_agilerl.IPPO, ["vehicle_0", "vehicle_1", "vehicle_2"])
    assert obs[:6].tolist() == [0, 1, 2, 3, 4, 10]  # vehicle by vehicle
    assert log_probs[:6].tolist() == [0, 10, 20, 1, 11, 21]  # step by step


def test_shared_ippo_pairs_every_observation_with_its_own_advantage():
    obs, log_probs = _batches_of(ms_agilerl.SharedIPPO, ["vehicle_0", "vehicle_1", "vehicle_2"])
    assert obs.tolist() == log_probs.tolist() and len(obs) == 15


def test_a_hard_depletion_world_is_refused_by_name():
    with pytest.raises(ValueError, match="depletion"):
        ms_agilerl.train_ippo(100, depletion="hard", **TINY)


@pytest.mark.parametrize("field", ["total_steps", "learn_step", "epochs", "minibatch_agent_steps", "eval_every"])
def test_bad_budget_is_a_clear_error(field):
    kwargs = {**TINY, field: 0} if field != "total_steps" else TINY
    total = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=field):
        ms_agilerl.train_ippo(total, **kwargs)
