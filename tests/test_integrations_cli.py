"""The command line every integration shares: ``--hp KEY=VALUE`` reaches the
trainer as a keyword (or SB3's ``ppo_kwargs``), and a key the trainer does
not take, or a value that is not TOML, is one clear error; PyTorch runs on
``--threads`` threads (default 1)."""

from __future__ import annotations

import pytest

from concomm_integrations import _cli


def fake_trainer(total_steps, *, seed=0, out=None, eval_every=2000, eval_seeds=(), eval_steps=200,
                 scenario=None, config=None, lr=3e-4, epochs=4, **env_kwargs):  # fmt: skip
    fake_trainer.called = dict(lr=lr, epochs=epochs, env_kwargs=env_kwargs)
    return None, [{"avg_reward": 1.0, "sensing": 1.0, "penalty": 0.0}]


def parse(*argv: str):
    return _cli.parser("prog", "a test").parse_args(list(argv))


def test_hp_values_reach_the_trainer_as_keywords(capsys):
    assert _cli.run(fake_trainer, parse("--hp", "lr=0.001", "--hp", "epochs=10")) == 0
    assert fake_trainer.called == {"lr": 0.001, "epochs": 10, "env_kwargs": {}}
    assert "final: avg reward 1.00" in capsys.readouterr().out


def test_hp_into_gathers_them_for_one_keyword():
    seen = {}

    def sb3_like(total_steps, *, ppo_kwargs=None, **kw):
        seen.update(ppo_kwargs or {})
        return None, [{"avg_reward": 0.0, "sensing": 0.0, "penalty": 0.0}]

    assert _cli.run(sb3_like, parse("--hp", "n_epochs=2", "--hp", "gamma=0.9"), hp_into="ppo_kwargs") == 0
    assert seen == {"n_epochs": 2, "gamma": 0.9}


def test_an_unknown_hyperparameter_names_the_ones_it_takes(capsys):
    assert _cli.run(fake_trainer, parse("--hp", "lrr=0.001")) == 2
    err = capsys.readouterr().err
    assert "error: --hp lrr: not a hyperparameter of this trainer; expected one of epochs, lr" in err


def test_a_value_that_is_not_toml_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit):
        parse("--hp", "lr=fast")
    assert "lr: 'fast' is not a TOML value" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse("--hp", "no-equals")
    assert "expected KEY=VALUE such as lr=0.0003" in capsys.readouterr().err


def test_every_integration_trains_on_one_torch_thread_unless_told(capsys):
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    seen = []

    def trainer(total_steps, **kw):
        seen.append(torch.get_num_threads())
        return None, [{"avg_reward": 0.0, "sensing": 0.0, "penalty": 0.0}]

    try:
        torch.set_num_threads(2)
        assert _cli.run(trainer, parse()) == 0
        assert _cli.run(trainer, parse("--threads", "2")) == 0
        assert seen == [1, 2]
        assert _cli.run(trainer, parse("--threads", "0")) == 2
        assert "--threads must be a positive integer, got 0" in capsys.readouterr().err
        assert len(seen) == 2, "a bad --threads must stop before training"
    finally:
        torch.set_num_threads(before)
