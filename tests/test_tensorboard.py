"""A `concomm train` run opens in TensorBoard with every metrics column, read
by TensorBoard's own reader (through tbparse), and a run killed after an
evaluation its checkpoint does not hold, then resumed, shows each step once."""

from __future__ import annotations

import csv
import os
import subprocess
from pathlib import Path

import pytest

tbparse = pytest.importorskip("tbparse")

ROOT = Path(__file__).resolve().parent.parent
TINY = [
    "warmup_steps=20",
    "batch_size=16",
    "eval_every=30",
    "checkpoint_every=60",
    "replay_capacity=2000",
    "eval_steps=20",
]


def test_a_killed_and_resumed_run_opens_in_tensorboard_with_every_column_once(concomm, tmp_path):
    run = tmp_path / "run"
    sets = [arg for kv in TINY for arg in ("--set", kv)]
    killed = subprocess.run(
        [concomm, "train", "--steps", "90", "--out", str(run), "--quiet", *sets],
        env=dict(os.environ, CONCOMM_FAILPOINT="before_replay@90"),
        capture_output=True,
        text=True,
    )
    assert killed.returncode != 0, "the failpoint aborts the save of step 90, after its evaluation was logged"
    done = subprocess.run([concomm, "train", "--resume", str(run), "--quiet"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert len(list(run.glob("events.out.tfevents.*.concomm"))) == 2, "one file per sitting"

    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    columns = list(rows[0])
    # tbparse reads every file (each on its own: it does not apply TensorBoard's restart purge).
    scalars = tbparse.SummaryReader(str(run)).scalars
    tags = {c: next(t for t in scalars["tag"].unique() if t.split("/", 1)[1] == c) for c in columns}
    assert len(set(tags.values())) == len(columns) == 21
    # TensorBoard's own reader over the folder, as `tensorboard --logdir` shows it: the
    # resumed sitting's START drops the killed sitting's step 90, so each step is there once.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    shown = EventAccumulator(str(run), size_guidance={"scalars": 0})
    shown.Reload()
    for column, tag in tags.items():
        seen = shown.Scalars(tag)
        assert [e.step for e in seen] == [30, 60, 90], f"{tag}: each step once"
        if column != "wall_time_s":  # the resumed sitting's clock differs from the killed one's
            want = [float(r[column]) for r in rows]
            assert [e.value for e in seen] == pytest.approx(want, rel=1e-6, abs=1e-6), tag


def test_an_integrations_run_opens_in_tensorboard_with_its_metrics(tmp_path):
    # The integrations write their rows through the Rust writer concomm
    # train uses (_core.EventWriter), so their runs open the same way.
    pytest.importorskip("stable_baselines3")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from concomm_integrations.sb3 import train_ppo
    from mobile_sensing.evaluation import METRICS_COLUMNS

    run = tmp_path / "sb3"
    _, rows = train_ppo(1024, seed=0, out=run, eval_every=512, eval_steps=10)
    steps = [r["step"] for r in rows]
    assert len(steps) >= 2
    shown = EventAccumulator(str(run), size_guidance={"scalars": 0})
    shown.Reload()
    tags = shown.Tags()["scalars"]
    assert len(tags) == len(METRICS_COLUMNS)
    reward = shown.Scalars("eval/avg_reward")
    assert [e.step for e in reward] == steps
    assert [e.value for e in reward] == pytest.approx([r["avg_reward"] for r in rows], rel=1e-6)
    assert [e.value for e in shown.Scalars("train/updates")] == [float(r["updates"]) for r in rows]


def test_a_resumed_baseline_run_opens_in_tensorboard_with_each_step_once(tmp_path):
    # MADDPG and MAPPO write their rows through the same writer; a resumed
    # sitting's file starts past the checkpoint, so no step shows twice.
    pytest.importorskip("concomm_baselines")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    import mobile_sensing as ms
    from concomm_baselines import MAPPO

    def env():
        return ms.VectorEnv(2, num_vehicles=3, width=12, height=12, stations=[[6, 6]], episode_steps=30)

    run = tmp_path / "mappo"
    MAPPO(env(), eval_every=48, eval_steps=10, n_steps=16, n_epochs=2).learn(96, progress_bar=False, out=run)
    resumed = MAPPO.resume(run / "checkpoint.pt")
    resumed.learn(192, progress_bar=False, out=run)
    assert len(list(run.glob("events.out.tfevents.*.concomm"))) == 2  # one file per sitting
    shown = EventAccumulator(str(run), size_guidance={"scalars": 0})
    shown.Reload()
    reward = shown.Scalars("eval/avg_reward")
    assert [e.step for e in reward] == [r["step"] for r in resumed.rows]
    assert [e.value for e in reward] == pytest.approx([r["avg_reward"] for r in resumed.rows], rel=1e-6)
