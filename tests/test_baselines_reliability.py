"""Baselines runs that survive a stop: periodic checkpoints, exact resume,
an old run folder refused unless asked, no NaN written into weights, and one
clear error line for any bad checkpoint file."""

from __future__ import annotations

import pytest
import torch

import mobile_sensing as ms
from concomm_baselines import MADDPG, MAPPO
from concomm_baselines.__main__ import main as cli_main

FAST = {
    MADDPG: dict(learning_starts=40, batch_size=32, train_freq=1),
    MAPPO: dict(n_steps=16, n_epochs=2),
}
# Budgets that are whole collection rounds (MADDPG: 2 worlds a step; MAPPO: 2 x 16).
HALF, FULL = 96, 192


def small_env(num_envs=2):
    return ms.VectorEnv(num_envs, num_vehicles=3, width=12, height=12, stations=[[6, 6]], episode_steps=30)


def weights(model) -> list[torch.Tensor]:
    return [p.detach().clone() for p in model.actor.parameters()]


def rows_without_wall_time(model) -> list[dict]:
    return [{k: ("nan" if v != v else v) for k, v in r.items() if k != "wall_time_s"} for r in model.rows]


@pytest.mark.parametrize("cls", [MADDPG, MAPPO])
def test_a_resumed_run_equals_an_uninterrupted_one_bit_for_bit(cls, tmp_path):
    whole = cls(small_env(), eval_every=48, eval_steps=10, **FAST[cls])
    whole.learn(FULL, progress_bar=False, out=tmp_path / "whole")
    part = cls(small_env(), eval_every=48, eval_steps=10, **FAST[cls])
    part.learn(HALF, progress_bar=False, out=tmp_path / "part")
    resumed = cls.resume(tmp_path / "part" / "checkpoint.pt")
    assert resumed.num_timesteps == HALF
    resumed.learn(FULL, progress_bar=False, out=tmp_path / "part")
    assert all(torch.equal(a, b) for a, b in zip(weights(whole), weights(resumed), strict=True))
    assert rows_without_wall_time(whole) == rows_without_wall_time(resumed)
    assert resumed.updates == whole.updates
    metrics = (tmp_path / "part" / "metrics.csv").read_text().splitlines()
    assert len(metrics) == 1 + len(whole.rows)


def test_checkpoints_are_written_during_training_not_only_at_the_end(tmp_path):
    # Regression: a kill lost the whole run (checkpoint.pt only at the end).
    model = MAPPO(small_env(), eval_every=32, eval_steps=5, checkpoint_every=64, **FAST[MAPPO])
    seen = []

    def watch(_locals, _globals):
        path = tmp_path / "run" / "checkpoint.pt"
        if path.exists():
            seen.append(MAPPO.load(path).num_timesteps)
        return True

    model.learn(160, progress_bar=False, out=tmp_path / "run", callback=watch)
    assert 64 in seen and 128 in seen, seen


def test_cli_resumes_and_refuses_an_old_folder_without_overwrite(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "n_steps = 16\nn_epochs = 2\neval_every = 32\neval_steps = 10\n"
        "[world]\nnum_vehicles = 3\nwidth = 12\nheight = 12\nstations = [[6.0, 6.0]]\n"
    )
    out = str(tmp_path / "run")
    base = ["train", "--algo", "mappo", "--num-envs", "2", "--config", str(cfg), "--out", out, "--quiet"]
    assert cli_main([*base, "--steps", "64"]) == 0
    config_before = (tmp_path / "run" / "config.toml").read_text()
    # Regression: a retrain into an old folder mixed two runs' files.
    assert cli_main([*base, "--steps", "64", "--config", str(cfg)]) == 2
    assert (tmp_path / "run" / "config.toml").read_text() == config_before
    assert cli_main(["train", "--resume", out, "--steps", "128", "--quiet"]) == 0
    assert MAPPO.load(tmp_path / "run" / "checkpoint.pt").num_timesteps == 128
    assert cli_main(["train", "--resume", out, "--steps", "32", "--quiet"]) == 2  # below what is trained
    assert cli_main([*base, "--steps", "32", "--overwrite"]) == 0
    assert MAPPO.load(tmp_path / "run" / "checkpoint.pt").num_timesteps == 32


def test_a_non_finite_loss_stops_before_the_optimiser_step(tmp_path):
    # Regression: maddpg.py checked the losses after the step, so NaN weights were already written.
    model = MADDPG(small_env(), eval_every=10_000, **FAST[MADDPG])
    model.learn(60, progress_bar=False)
    with torch.no_grad():
        next(model.critic.parameters()).fill_(float("nan"))
    actor_before = weights(model)
    with pytest.raises(FloatingPointError, match="stopped before the optimiser step"):
        model.learn(120, progress_bar=False)
    assert all(torch.equal(a, b) for a, b in zip(actor_before, weights(model), strict=True))


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "corrupted, not a checkpoint"),
        (None, "corrupted, not a checkpoint"),  # the first half of a real checkpoint
        ("list", "holds a list, expected a dict"),
        ("no-world", "it lacks hyperparameters, world_config"),
        (b"\x08\x00\x00\x00\x00\x00\x00\x00{}      ", "corrupted, not a checkpoint"),  # a safetensors file
    ],
)
def test_a_bad_checkpoint_file_gives_one_error_line(content, message, tmp_path, capsys):
    # Regression: these printed Python tracebacks (PytorchStreamReader failed, EOFError, KeyError, ...).
    path = tmp_path / "bad.pt"
    if content is None:
        model = MAPPO(small_env(), **FAST[MAPPO])
        model.save(tmp_path / "good.pt")
        data = (tmp_path / "good.pt").read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif content == "list":
        torch.save([1, 2, 3], path)
    elif content == "no-world":
        torch.save({"format_version": 2, "algo": "mappo"}, path)
    else:
        path.write_bytes(content)
    assert cli_main(["eval", "--checkpoint", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err


def test_a_seed_from_the_config_file_is_kept_unless_seed_is_given(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "seed = 7\nn_steps = 16\nn_epochs = 2\neval_every = 32\neval_steps = 5\n"
        "[world]\nnum_vehicles = 3\nwidth = 12\nheight = 12\nstations = [[6.0, 6.0]]\n"
    )
    base = ["train", "--algo", "mappo", "--num-envs", "2", "--config", str(cfg), "--steps", "32", "--quiet"]
    assert cli_main([*base, "--out", str(tmp_path / "a")]) == 0
    assert "seed = 7" in (tmp_path / "a" / "config.toml").read_text()
    assert cli_main([*base, "--out", str(tmp_path / "b"), "--seed", "3"]) == 0
    assert "seed = 3" in (tmp_path / "b" / "config.toml").read_text()


def test_maddpg_checkpoints_hold_only_the_filled_replay_and_read_full_ones(tmp_path):
    """A MADDPG checkpoint stores the filled slots of its replay, not all
    400,000 transitions; checkpoints written with every slot still resume
    to the same run."""
    whole = MADDPG(small_env(), eval_every=48, eval_steps=10, **FAST[MADDPG])
    whole.learn(FULL, progress_bar=False)
    part = MADDPG(small_env(), eval_every=48, eval_steps=10, **FAST[MADDPG])
    part.learn(HALF, progress_bar=False, out=tmp_path / "part")
    path = tmp_path / "part" / "checkpoint.pt"
    blob = torch.load(path, weights_only=True)
    state = blob["training"]["algo"]
    assert state["buffer"]["obs"].shape[0] == state["size"] == HALF < len(part.buf["obs"])
    # The layout of earlier checkpoints: every slot, zeros past the filled ones.
    for k, v in state["buffer"].items():
        full = torch.zeros((len(part.buf[k]), *v.shape[1:]), dtype=v.dtype)
        full[: len(v)] = v
        state["buffer"][k] = full
    blob["format_version"] = 2  # the format of those checkpoints, which carried no checksum
    del blob["content_sha256"]
    torch.save(blob, path)
    resumed = MADDPG.resume(path)
    resumed.learn(FULL, progress_bar=False, out=tmp_path / "part")
    assert all(torch.equal(a, b) for a, b in zip(weights(whole), weights(resumed), strict=True))
