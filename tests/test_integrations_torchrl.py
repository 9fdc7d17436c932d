"""The TorchRL integration: the wrapped env passes TorchRL's own spec check,
MAPPO trains through it and writes the run-folder schema, and a seed
repeats a run."""

from __future__ import annotations

import json
import warnings

import pytest

pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from concomm_integrations import torchrl as ms_torchrl  # noqa: E402
from mobile_sensing.evaluation import METRICS_COLUMNS  # noqa: E402

warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")


@pytest.mark.parametrize("kwargs", [{}, {"depletion": "hard"}])
def test_wrapped_env_passes_torchrl_spec_check(kwargs):
    env = ms_torchrl.make_env(seed=0, episode_steps=20, **kwargs)
    check_env_specs(env)
    td = env.rollout(5)
    assert td[ms_torchrl.GROUP, "observation"].shape == (5, 12, 33)
    assert td["next", ms_torchrl.GROUP, "reward"].shape == (5, 12, 1)


def test_infos_false_leaves_the_info_entries_out():
    with_infos = ms_torchrl.make_env(seed=0, episode_steps=20)
    without = ms_torchrl.make_env(seed=0, episode_steps=20, infos=False)
    check_env_specs(without)
    assert (ms_torchrl.GROUP, "info", "battery") in with_infos.observation_spec.keys(True, True)
    assert not any("info" in key for key in without.observation_spec.keys(True, True) if isinstance(key, tuple))
    # The same world underneath: the same observations after the same seed.
    with_infos.set_seed(5)
    without.set_seed(5)
    a, b = with_infos.reset(), without.reset()
    assert (a[ms_torchrl.GROUP, "observation"] == b[ms_torchrl.GROUP, "observation"]).all()


def test_mappo_writes_a_run_folder_with_the_metrics_schema(tmp_path):
    out = tmp_path / "run"
    _, rows = ms_torchrl.train_mappo(
        200, seed=0, out=out, frames_per_batch=100, minibatch=50, epochs=1, eval_every=100, eval_seeds=(1000,),
        eval_steps=20,
    )  # fmt: skip
    assert [r["step"] for r in rows] == [100, 200]
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == METRICS_COLUMNS
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "torchrl-mappo" and summary["steps"] == 200 and summary["updates"] == 4
    import torch

    state = torch.load(out / "policy.pt")
    fresh = ms_torchrl.make_policy(ms_torchrl.make_env(seed=0))
    fresh.load_state_dict(state)  # the saved policy loads into a new one, every tensor by name
    assert all(torch.equal(state[k], v) for k, v in fresh.state_dict().items())
    assert 'algo = "torchrl-mappo"' in (out / "config.toml").read_text()


def test_same_seed_repeats_the_run():
    kw = dict(frames_per_batch=100, minibatch=50, epochs=1, eval_every=100, eval_seeds=(1000,), eval_steps=20)
    _, a = ms_torchrl.train_mappo(100, seed=3, **kw)
    _, b = ms_torchrl.train_mappo(100, seed=3, **kw)
    keys = ("avg_reward", "critic_loss", "actor_loss", "train_reward")
    assert [tuple(r[k] for k in keys) for r in a] == [tuple(r[k] for k in keys) for r in b]


@pytest.mark.parametrize("field", ["total_steps", "frames_per_batch", "epochs", "eval_every"])
def test_bad_budget_is_a_clear_error(field):
    kwargs = {"frames_per_batch": 100} | ({} if field == "total_steps" else {field: 0})
    steps = 0 if field == "total_steps" else 100
    with pytest.raises(ValueError, match=f"{field} must be a positive integer, got 0"):
        ms_torchrl.train_mappo(steps, **kwargs)
