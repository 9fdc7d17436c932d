"""The Python trainers' run folders follow concomm train's rules: only a new,
empty or run folder is written, one writer at a time (a lock two real
processes contend for), files are read only when regular and bounded, and a
baseline checkpoint with a flipped byte is refused."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import mobile_sensing as ms
from concomm_baselines import MAPPO
from concomm_baselines.__main__ import main as cli_main
from concomm_integrations._run import RunLog
from mobile_sensing.files import read_limited
from mobile_sensing.run_folder import MARKER_FILE, RunFolderBusy, RunFolderError, claim

SMALL_WORLD = "[world]\nnum_vehicles = 3\nwidth = 12\nheight = 12\nstations = [[6.0, 6.0]]\nepisode_steps = 30\n"


def small_config(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("n_steps = 16\nn_epochs = 2\neval_every = 32\neval_steps = 10\n" + SMALL_WORLD)
    return cfg


def users_folder(tmp_path):
    """A folder of someone's own files, with names a run also writes."""
    own = tmp_path / "mine"
    own.mkdir()
    for name in ("config.toml", "metrics.csv", "replay-notes.safetensors"):
        (own / name).write_text(f"my {name}")
    return own


def unchanged(folder) -> bool:
    names = sorted(p.name for p in folder.iterdir())
    wanted = ["config.toml", "metrics.csv", "replay-notes.safetensors"]
    return names == wanted and all((folder / n).read_text() == f"my {n}" for n in wanted)


def test_a_baseline_refuses_a_folder_of_the_users_files_and_touches_none(tmp_path, capsys):
    # Regression (the native learner's, found again here): train --out on the
    # user's folder overwrote two of its files and deleted the third.
    own = users_folder(tmp_path)
    base = ["train", "--algo", "mappo", "--num-envs", "2", "--config", str(small_config(tmp_path)), "--quiet"]
    for extra in ([], ["--overwrite"]):
        assert cli_main([*base, "--steps", "32", "--out", str(own), *extra]) == 2
        assert "not a concomm run" in capsys.readouterr().err
        assert unchanged(own)
    assert cli_main([*base, "--steps", "32", "--out", str(tmp_path / "new")]) == 0
    assert (tmp_path / "new" / MARKER_FILE).is_file()


def test_an_integration_refuses_a_folder_of_the_users_files(tmp_path):
    own = users_folder(tmp_path)
    with pytest.raises(RunFolderError, match="not a concomm run"):
        RunLog(own, algo="x-ppo", seed=0, total_steps=1, hyper={}, world_config=ms.VectorEnv(1).config)
    assert unchanged(own)


HOLD = """
import sys, time
from mobile_sensing.run_folder import claim
lock = claim(sys.argv[1])
print("held", flush=True)
time.sleep(60)
"""


def test_a_second_writer_is_refused_naming_the_holders_pid(tmp_path, capsys):
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderBusy, match=f"pid {holder.pid}"):
            claim(out)
        base = ["train", "--algo", "mappo", "--num-envs", "2", "--config", str(small_config(tmp_path)), "--quiet"]
        assert cli_main([*base, "--steps", "32", "--out", str(out)]) == 2
        assert f"being written by another process (pid {holder.pid})" in capsys.readouterr().err
    finally:
        holder.kill()
        holder.wait()
    # The operating system released the killed holder's lock: no stale lock.
    claim(out).release()


def test_special_and_oversized_files_are_refused_before_reading(tmp_path, capsys):
    fifo = tmp_path / "pipe.pt"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero"):
        # Regression: a FIFO as checkpoint blocked forever, /dev/zero read until memory ran out.
        assert cli_main(["eval", "--checkpoint", str(path)]) == 2
        err = capsys.readouterr().err
        assert "not a regular file" in err, err
        with pytest.raises(ValueError, match="not a regular file"):
            ms.VectorEnv(1, config=str(path))
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * 101)
    with pytest.raises(OSError, match="101 bytes, above the 100 allowed"):
        read_limited(big, 100, "config")


def test_a_flipped_byte_in_a_baseline_checkpoints_weights_is_refused(tmp_path):
    # Regression: a bit flipped in checkpoint.pt's weights loaded without a word.
    env = ms.VectorEnv(1, num_vehicles=3, width=12, height=12, stations=[[6, 6]], episode_steps=30)
    model = MAPPO(env, n_steps=16, n_epochs=2)
    path = tmp_path / "mappo.pt"
    model.save(path)
    MAPPO.load(path)
    data = bytearray(path.read_bytes())
    weight = next(model.actor.parameters()).detach().contiguous().numpy().tobytes()
    at = data.find(weight[:64])
    assert at > 0, "the weight's bytes are stored as they are (uncompressed zip records)"
    data[at + 5] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupted: its contents do not match the checksum"):
        MAPPO.load(path)


def test_a_replay_larger_than_memory_is_refused_before_allocating(monkeypatch):
    # Regression: the native learners checked this, the baselines allocated
    # lazily and were killed for memory later.
    import mobile_sensing.files as files
    from concomm_baselines import MADDPG

    monkeypatch.setattr(files, "memory_limit", lambda: 10**7)
    env = ms.VectorEnv(1, num_vehicles=3, width=12, height=12, stations=[[6, 6]], episode_steps=30)
    with pytest.raises(ValueError, match="buffer_size: needs .* GB for the replay buffer.*lower buffer_size"):
        MADDPG(env, buffer_size=100_000)
    with pytest.raises(ValueError, match="n_steps: needs .* for the rollout buffers"):
        MAPPO(env, n_steps=100_000)
    MADDPG(env, buffer_size=1_000)


def test_a_run_log_holding_its_lock_can_be_pickled_and_copied(tmp_path):
    # Regression: BenchMARL pickles its callbacks (which hold the RunLog) and
    # failed with "cannot pickle '_io.BufferedRandom' object".
    import copy
    import pickle

    log = RunLog(tmp_path / "run", algo="x-ppo", seed=0, total_steps=1, hyper={}, world_config=ms.VectorEnv(1).config)
    again = pickle.loads(pickle.dumps(log))
    assert again.out == log.out
    copy.deepcopy(log).lock.release()  # a copy holds nothing to release
    with pytest.raises(RunFolderBusy):
        claim(tmp_path / "run")  # the original still holds the folder
    log.lock.release()
    claim(tmp_path / "run").release()


def test_a_library_run_records_the_versions_it_trained_with(tmp_path):
    import json
    from importlib import metadata

    log = RunLog(tmp_path / "run", algo="sb3-ppo", seed=0, total_steps=1, hyper={}, world_config=ms.VectorEnv(1).config)
    log.lock.release()
    record = json.loads((tmp_path / "run" / "versions.json").read_text())
    assert record["packages"]["stable-baselines3"] == metadata.version("stable-baselines3")
    assert record["packages"]["torch"] == metadata.version("torch")
    assert set(record["packages"]) >= {"supersuit", "numpy", "pettingzoo"} and record["python"].count(".") == 2
    # A library this venv lacks is recorded as absent, not guessed.
    other = RunLog(tmp_path / "other", algo="benchmarl-mappo", seed=0, total_steps=1, hyper={},
                   world_config=ms.VectorEnv(1).config)  # fmt: skip
    other.lock.release()
    packages = json.loads((tmp_path / "other" / "versions.json").read_text())["packages"]
    try:
        installed = metadata.version("benchmarl")
    except metadata.PackageNotFoundError:
        installed = None  # the test venv's case: BenchMARL lives in a venv of its own
    assert "benchmarl" in packages and packages["benchmarl"] == installed
    assert packages["torchrl"] == metadata.version("torchrl")
