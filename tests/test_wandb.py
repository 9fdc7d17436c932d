"""``--wandb PROJECT`` on the baselines' and the integrations' commands logs
every metrics row to Weights & Biases under the run folder's TensorBoard
tags, and without wandb installed it is one clear error line (wandb is not a
dependency). A stand-in ``wandb`` module records what would be sent."""

from __future__ import annotations

import sys
import types

import pytest


class FakeRun:
    def __init__(self, project, name, config):
        self.project, self.name, self.config = project, name, config
        self.logged: list[tuple[int, dict]] = []
        self.finished = False

    def log(self, values, step):
        self.logged.append((step, values))

    def finish(self):
        self.finished = True


@pytest.fixture
def fake_wandb(monkeypatch):
    runs: list[FakeRun] = []
    module = types.ModuleType("wandb")

    def init(project, name, config):
        runs.append(FakeRun(project, name, config))
        return runs[-1]

    module.init = init
    monkeypatch.setitem(sys.modules, "wandb", module)
    return runs


def test_an_integration_logs_each_row_to_wandb_under_its_tensorboard_tag(fake_wandb, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from concomm_integrations import _run, sb3

    argv = [
        "--steps",
        "1024",
        "--eval-every",
        "512",
        "--eval-steps",
        "10",
        "--out",
        str(tmp_path / "r"),
        "--wandb",
        "p",
    ]
    assert sb3.main(argv) == 0
    (run,) = fake_wandb
    assert run.project == "p" and run.finished and _run.WANDB_RUN is None
    rows = [line.split(",") for line in (tmp_path / "r" / "metrics.csv").read_text().splitlines()]
    header, values = rows[0], rows[1:]
    assert [step for step, _ in run.logged] == [int(v[0]) for v in values]
    reward = header.index("avg_reward")
    assert [logged["eval/avg_reward"] for _, logged in run.logged] == pytest.approx([float(v[reward]) for v in values])
    assert "train/critic_loss" in run.logged[0][1]


def test_a_baseline_logs_each_row_to_wandb(fake_wandb, tmp_path):
    from concomm_baselines.__main__ import main

    out = tmp_path / "m"
    config = tmp_path / "c.toml"
    config.write_text("eval_every = 64\neval_steps = 5\nn_steps = 16\nn_epochs = 1\n")
    code = main(["train", "--algo", "mappo", "--steps", "128", "--num-envs", "2", "--config", str(config),
                 "--out", str(out), "--quiet", "--wandb", "proj"])  # fmt: skip
    assert code == 0
    (run,) = fake_wandb
    assert run.finished and [step for step, _ in run.logged] == [64, 128]
    assert all("eval/avg_reward" in values for _, values in run.logged)


def test_without_wandb_the_flag_is_one_clear_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError
    from concomm_baselines.__main__ import main

    assert main(["train", "--algo", "mappo", "--steps", "64", "--out", str(tmp_path / "x"), "--wandb", "p"]) == 2
    assert "--wandb needs the wandb package (pip install wandb" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
