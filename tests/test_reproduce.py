"""scripts/reproduce: the experiment configs, the Ray Tune sweep at the smoke
budget, resuming an interrupted sweep, and a report that comes from the run
folders' files."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import reproduce  # noqa: E402

SMOKE_RUNS = 7  # experiment 1: five learners and two reference fleets, one seed


def sweep(results: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    cmd = [str(ROOT / "scripts" / "reproduce"), "--budget", "smoke", "--experiments", "1"]
    cmd += ["--results", str(results), "--num-cpus", "2", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    results = tmp_path_factory.mktemp("reproduce") / "results"
    done = sweep(results)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert f"{SMOKE_RUNS} runs, 0 already complete" in done.stdout
    return results


def test_every_experiment_config_loads_and_plans():
    experiments = reproduce.load_experiments()
    assert sorted(experiments) == list(range(1, 9))
    budget = reproduce.load_budget("quick")
    trials = reproduce.plan_trials(experiments, budget, Path("/r"), Path("/d"))
    ids = [t["id"] for t in trials]
    assert len(ids) == len(set(ids)), "two trials would share a run folder"
    # Runs that are the default config are trained once, by experiment 1.
    assert "mi_weight/rho-0.5/0" not in ids and "convergence/concomm/0" in ids
    assert {t["seed"] for t in trials} == {0, 1, 2}
    scale = [t for t in trials if t["scenario"] == "scale"]
    assert scale and all(t["steps"] == budget["scale_steps"] for t in scale)


def test_selecting_an_experiment_brings_the_runs_it_reads():
    experiments = reproduce.load_experiments()
    names = [e["name"] for e in reproduce.select(experiments, [3]).values()]
    assert names == ["convergence", "visits"]
    names = [e["name"] for e in reproduce.select(experiments, [4]).values()]
    assert names == ["convergence", "mi_weight"], "rho = 0.5 is experiment 1's ConComm"
    with pytest.raises(ValueError, match="no experiment 42"):
        reproduce.select(experiments, [42])


def test_world_overrides_become_set_arguments():
    assert reproduce.flatten("world.", {"comm": {"receivers": "range", "range": 4.0}}) == [
        'world.comm.receivers="range"',
        "world.comm.range=4.0",
    ]


def test_bad_arguments_give_a_clear_error(tmp_path):
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--budget", "huge", "--results", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert "--budget 'huge': expected one of ['paper', 'quick', 'smoke']" in done.stderr
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--experiments", "one"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "expected comma-separated numbers" in done.stderr


def test_smoke_sweep_writes_every_run_and_the_report(smoke):
    for variant in ("concomm", "concomm-nomi", "ddpg", "maddpg", "mappo", "greedy", "random"):
        summary = json.loads((smoke / "convergence" / variant / "0" / "summary.json").read_text())
        assert summary["avg_reward_per_vehicle_step"] == pytest.approx(
            summary["sensing_per_vehicle_step"] - summary["penalty_per_vehicle_step"], abs=1e-6
        )
    report = (smoke / "REPORT.md").read_text()
    assert "## 1. Convergence of training (Fig. 5)" in report
    assert "**Paper's claim:**" in report and "**Here:**" in report
    for ext in ("png", "svg"):
        assert (smoke / "figures" / f"convergence.{ext}").stat().st_size > 1000
    native = json.loads((smoke / "convergence" / "ddpg" / "0" / "summary.json").read_text())
    assert f"| DDPG | 1 | {native['avg_reward_per_vehicle_step']:.2f} ± 0.00 |" in report


def test_report_changes_when_a_run_changes(smoke, tmp_path):
    # Work on a copy, so the other tests keep the sweep's own files.
    copy = tmp_path / "results"
    subprocess.run(["cp", "-r", str(smoke), str(copy)], check=True)
    run = copy / "convergence" / "concomm" / "0"
    summary = json.loads((run / "summary.json").read_text())
    summary["avg_reward_per_vehicle_step"] = 123.456
    (run / "summary.json").write_text(json.dumps(summary))
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["avg_reward"] = "77.0"
    with (run / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    done = sweep(copy, "--report-only")
    assert done.returncode == 0, done.stderr
    report = (copy / "REPORT.md").read_text()
    assert "| ConComm | 1 | 123.46 ± 0.00 | 77.00 ± 0.00 |" in report
    assert "Holds: ConComm leads over the last 10 evaluations (77.00 ± 0.00)" in report


def test_interrupted_sweep_resumes_without_rerunning_finished_trials(smoke, tmp_path):
    copy = tmp_path / "results"
    subprocess.run(["cp", "-r", str(smoke), str(copy)], check=True)
    # One run never started; one stopped after its checkpoint (no summary yet).
    subprocess.run(["rm", "-r", str(copy / "convergence" / "ddpg" / "0")], check=True)
    (copy / "convergence" / "concomm-nomi" / "0" / "summary.json").unlink()
    untouched = copy / "convergence" / "concomm" / "0"
    before = {p.name: p.stat().st_mtime_ns for p in untouched.iterdir()}
    done = sweep(copy)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert f"{SMOKE_RUNS} runs, {SMOKE_RUNS - 2} already complete (skipped), 2 to run" in done.stdout
    assert {p.name: p.stat().st_mtime_ns for p in untouched.iterdir()} == before
    for variant in ("ddpg", "concomm-nomi"):
        assert (copy / "convergence" / variant / "0" / "summary.json").exists()
    log = (copy / "convergence" / "concomm-nomi" / "0.log").read_text()
    assert "--resume" in log, "a run with a checkpoint continues from it"


def test_tuned_settings_reach_the_runs_under_the_variants_own(tmp_path):
    tuned_file = tmp_path / "tuned.toml"
    tuned_file.write_text(
        "[algo.concomm]\nsettings = { actor_lr = 0.003, rho = 0.9 }\n[algo.mappo]\nsettings = { lr = 0.0015 }\n"
    )
    tuned = reproduce.load_tuned(tuned_file)
    experiments = reproduce.select(reproduce.load_experiments(), [1, 4])
    trials = {
        t["id"]: t
        for t in reproduce.plan_trials(experiments, reproduce.load_budget("quick"), Path("/r"), Path("/d"), tuned)
    }
    assert "actor_lr=0.003" in trials["convergence/concomm/0"]["native_set"]
    assert trials["convergence/mappo/0"]["hp"]["lr"] == 0.0015
    # A variant's own value wins: rho-0.25 sets rho after the tuned settings.
    native_set = trials["mi_weight/rho-0.25/0"]["native_set"]
    assert native_set.index("rho=0.25") > native_set.index("rho=0.9")
    assert "actor_lr=0.003" not in trials["convergence/ddpg/0"]["native_set"]


def test_tuning_gives_every_algorithm_the_same_budget_and_writes_the_choice(tmp_path):
    import tune

    space = tune.load_space()
    budget = reproduce.load_budget("quick")
    trials = tune.plan(space, budget, list(tune.KIND), tmp_path, Path("/d"))
    per_algo = {a: sum(t["algo"] == a for t in trials) for a in tune.KIND}
    assert set(per_algo.values()) == {budget["tune_trials"] * len(space["tuning_seeds"])}, per_algo
    assert not {t["seed"] for t in trials} & {0, 1, 2}, "tuning seeds must differ from the experiments' seeds"
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    out = tmp_path / "tuned.toml"
    cmd = [str(ROOT / "scripts" / "tune"), "--budget", "smoke", "--algos", "ddpg", "--out", str(out)]
    done = subprocess.run(
        [*cmd, "--results", str(tmp_path / "runs"), "--num-cpus", "2"], capture_output=True, text=True, env=env
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    chosen = reproduce.load_tuned(out)
    assert set(chosen) == {"ddpg"} and set(chosen["ddpg"]) == {"actor_lr", "critic_lr", "exploration_std"}
    assert "trial-0" in out.read_text() and "trial-1" in out.read_text(), "every trial's score is recorded"
