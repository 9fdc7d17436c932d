"""scripts/reproduce: the experiment configs and budgets, the Ray Tune sweep of
every experiment (external libraries included) at the smoke budget, resuming
an interrupted sweep (native and baseline runs), an interrupt that leaves a
partial report and a non-zero exit, `--status`, and a report that comes from
the run folders' files."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import campaign  # noqa: E402
import reproduce  # noqa: E402

ALL = ",".join(str(n) for n in reproduce.load_experiments())
# Experiment 1 at the smoke budget: ten learners (three at the best
# settings, two with the attention aggregate) and three reference fleets
# (greedy, random and the map oracle), one seed.
SMOKE_RUNS = 13


def command(results: Path, experiments: str, *extra: str) -> list[str]:
    cmd = [str(ROOT / "scripts" / "reproduce"), "--budget", "smoke", "--experiments", experiments]
    return cmd + ["--results", str(results), "--num-cpus", "2", *extra]


def sweep(results: Path, *extra: str, experiments: str = "1") -> subprocess.CompletedProcess:
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    return subprocess.run(command(results, experiments, *extra), capture_output=True, text=True, env=env, timeout=1500)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    """Every experiment, the external libraries included, at the smoke budget."""
    results = tmp_path_factory.mktemp("reproduce") / "results"
    done = sweep(results, experiments=ALL)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    planned = reproduce.plan_trials(reproduce.load_experiments(), reproduce.load_budget("smoke"), results, Path("/d"))
    assert f"{len(planned)} runs, 0 already complete" in done.stdout
    return results


def copy_of(results: Path, tmp_path: Path, experiments: tuple[str, ...] = ("convergence",)) -> Path:
    """A copy of some experiments' run folders, so each test keeps the sweep's own files."""
    copy = tmp_path / "results"
    copy.mkdir()
    for name in experiments:
        subprocess.run(["cp", "-r", str(results / name), str(copy / name)], check=True)
    return copy


def report_context(results: Path, experiments: dict) -> dict:
    """What report's sections read: the results, the figures folder and the experiments by name."""
    return {"results": results, "figures": results / "figures", "by_name": {e["name"]: e for e in experiments.values()}}


def write_eval(out: Path, avg: float, sensing: float, rate: float, episodes: int = 100, **extra) -> None:
    """One extra evaluation's eval.jsonl line (200-step episodes)."""
    out.mkdir(parents=True)
    row = {"episodes": episodes, "steps": 200, "avg_reward_per_vehicle_step": avg,
           "sensing_per_vehicle_step": sensing, "depletions_per_million_vehicle_steps": rate, **extra}  # fmt: skip
    (out / "eval.jsonl").write_text(json.dumps(row) + "\n")


def write_lagrangian_run(run: Path, penalty: float, cost_limit: float, multiplier: float, signal: str = "") -> None:
    """A finished 50,000-step Lagrangian run: 12 evaluations at `penalty` (priced at c = 40);
    `signal`, top-level config lines (the multiplier's signal and aim; the defaults without)."""
    run.mkdir(parents=True)
    (run / "config.toml").write_text(
        f"lagrangian = true\n{signal}[world]\ndepletion_penalty = 40.0\nnum_vehicles = 12\n"
    )
    rows = "step,avg_reward,sensing,penalty\n" + "".join(f"{k},20.0,20.02,{penalty}\n" for k in range(12))
    (run / "metrics.csv").write_text(rows)
    summary = {"steps": 50000, "avg_reward_per_vehicle_step": 20.0, "sensing_per_vehicle_step": 20.02,
               "penalty_per_vehicle_step": penalty, "cost_limit": cost_limit, "lagrange_multiplier": multiplier}  # fmt: skip
    (run / "summary.json").write_text(json.dumps(summary))


def test_every_experiment_config_loads_and_plans():
    experiments = reproduce.load_experiments()
    assert sorted(experiments) == list(range(1, 13))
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


def test_a_budget_without_replays_prunes_only_replay_files(tmp_path):
    trial = reproduce.plan_trials(
        reproduce.select(reproduce.load_experiments(), [1]), reproduce.load_budget("full"), tmp_path, Path("/d")
    )[0]
    assert trial["kind"] == "native" and trial["keep_replay"] is False
    assert reproduce.plan_trials(
        reproduce.select(reproduce.load_experiments(), [1]), reproduce.load_budget("smoke"), tmp_path, Path("/d")
    )[0]["keep_replay"]
    run = tmp_path / "run"
    run.mkdir()
    for name in ("replay-600.safetensors", "checkpoint.safetensors", "metrics.csv", "notes-replay.txt"):
        (run / name).write_text("x")
    assert reproduce.prune_replays(run) == ["replay-600.safetensors"]
    assert sorted(p.name for p in run.iterdir()) == ["checkpoint.safetensors", "metrics.csv", "notes-replay.txt"]


def test_a_campaign_folder_keeps_in_git_what_the_report_reads_and_nothing_heavy():
    """campaigns/ carries the `full` campaign from sitting to sitting in git:
    every record the report reads is kept, checkpoints and the rest are not."""
    import report

    def ignored(rel: str) -> bool:
        done = subprocess.run(["git", "check-ignore", "--no-index", "-q", rel], cwd=ROOT)
        assert done.returncode in (0, 1), f"git check-ignore failed on {rel}"
        return done.returncode == 0

    run = "campaigns/full/convergence/concomm/0"
    for name in report.RUN_RECORDS:
        assert not ignored(f"{run}/{name}"), f"{name}: the report reads it, so the campaign must keep it"
    assert not ignored("campaigns/full/campaign.json")
    assert not ignored("campaigns/full/equivalent.json"), "the code checks the report reads"
    heavy = ["checkpoint.safetensors", "replay-50000.safetensors", "learning_curve.png", "visits.png",
             "events.out.tfevents.1766000000.0000000000000.42.concomm", "checkpoint.pt"]  # fmt: skip
    for name in heavy:
        assert ignored(f"{run}/{name}"), name
    for rel in ["campaigns/full/convergence/concomm/0.log", "campaigns/full/REPORT.md",
                "campaigns/full/figures/convergence.png", "campaigns/full/_tune/reproduce-full/trial/metrics.csv"]:  # fmt: skip
        assert ignored(rel), rel


def test_evaluations_wait_for_their_run_and_a_recorded_one_needs_no_checkpoint(tmp_path):
    """Regression: an interrupted sweep evaluated half-trained checkpoints; and a
    campaign record keeps a run's evaluation but not its checkpoint."""
    training, recorded, lost = tmp_path / "training", tmp_path / "recorded", tmp_path / "lost"
    for run in (training, recorded, lost):
        run.mkdir()
    (training / "checkpoint.safetensors").write_text("not yet a finished run")
    (tmp_path / "recorded-eval").mkdir()
    (tmp_path / "recorded-eval" / "eval.jsonl").write_text("{}\n")
    calls = [
        {"run": training, "out": tmp_path / "training-eval", "args": ["--json"]},
        {"run": recorded, "out": tmp_path / "recorded-eval", "args": ["--json"]},
        {"run": lost, "out": tmp_path / "lost-eval", "args": ["--json"]},
    ]
    failures = reproduce.run_evals(calls, tmp_path, complete={recorded, lost})
    assert not (tmp_path / "training-eval").exists(), "a run still training is not evaluated"
    assert len(failures) == 1 and "no checkpoint" in failures[0] and "lost-eval" in failures[0]


def test_the_shield_experiment_pairs_each_policy_with_itself_behind_the_shield(tmp_path):
    import report

    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "shield"]
    calls = reproduce.plan_evals({number: experiments[number]}, experiments, reproduce.load_budget("full"), tmp_path)
    by_out = {c["out"].relative_to(tmp_path).as_posix(): c for c in calls}
    free, shield = by_out["shield/concomm-free/0"], by_out["shield/concomm-shield/0"]
    assert free["run"] == shield["run"] == tmp_path / "convergence" / "concomm" / "0"
    assert shield["args"] == ["--json", "--episodes", "100", "--shield", "reserve"]
    assert free["args"] == ["--json", "--episodes", "100"]
    maddpg = by_out["shield/maddpg-shield/4"]
    assert maddpg["kind"] == "baseline" and maddpg["run"] == tmp_path / "convergence" / "maddpg" / "4"
    assert "shield/greedy-shield/0" not in by_out, "a reference fleet has no policy to evaluate"
    assert "shield/c-0-shield/0" in by_out and by_out["shield/c-0-shield/0"]["kind"] == "native"
    assert by_out["shield/c-40-shield/1"]["args"] == [
        "--json",
        "--episodes",
        "100",
        "--penalty",
        "40.0",
        "--shield",
        "reserve",
    ]
    assert by_out["shield/c-20-shield/1"]["run"] == tmp_path / "penalty" / "c-20" / "1"
    smoke = reproduce.plan_evals({number: experiments[number]}, experiments, reproduce.load_budget("smoke"), tmp_path)
    policies = [c for c in smoke if c["kind"] != "reference"]
    assert all(c["args"][1:3] == ["--episodes", "3"] for c in policies), "the smoke budget caps the episodes"

    def eval_seeds(call):
        (item,) = [a for a in call["args"] if a.startswith("eval_seeds=")]
        return json.loads(item.removeprefix("eval_seeds="))

    assert all(eval_seeds(c) == [1000, 1001, 1002] for c in smoke if c["kind"] == "reference")

    # Two seeds of experiment 1's ConComm, evaluated both ways.
    for seed, (a, b) in enumerate([(20.0, 20.5), (19.0, 19.5)]):
        run = tmp_path / "convergence" / "concomm" / str(seed)
        run.mkdir(parents=True)
        (run / "config.toml").write_text("[world]\nnum_vehicles = 12\n")
        write_eval(tmp_path / "shield" / "concomm-free" / str(seed), a, 25.0, 1000.0)
        write_eval(tmp_path / "shield" / "concomm-shield" / str(seed), b, 24.0, 0.0)
    ctx = report_context(tmp_path, experiments)
    body, verdict = report.section_shield(ctx, experiments[number])
    (row,) = [r for r in body.splitlines() if r.startswith("| convergence: ConComm |")]
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1] == "2" and cells[4].startswith("0.50 [0.50, 0.50]")
    assert cells[5:] == ["-4.0", "1,000 / 0", "480,000"]
    assert verdict == (
        "Beyond the paper: behind the shield, 0 depletion events in 0.48 million vehicle-steps over 1 policies; "
        "1 of 1 policies lose at most 5% of the sensing they have as trained (the largest loss -4.0%)."
    )

    # The random fleet: one evaluation each way, over more than 10^6 vehicle-steps.
    (random_free,) = [c for c in calls if c["out"] == tmp_path / "shield" / "random-free" / "0"]
    (random_shield,) = [c for c in calls if c["out"] == tmp_path / "shield" / "random-shield" / "0"]
    assert random_free["kind"] == random_shield["kind"] == "reference" and random_shield["run"] is None
    assert random_shield["args"][-2:] == ["--set", 'world.shield="reserve"']
    seeds = eval_seeds(random_free)
    assert seeds[:4] == [1000, 1001, 1002, 10003] and len(seeds) * 200 * 12 >= 1_000_000
    for tag, avg, sensing, rate in (("free", -16.7, 16.9, 839538.0), ("shield", 15.3, 15.3, 0.0)):
        write_eval(tmp_path / "shield" / f"random-{tag}" / "0", avg, sensing, rate, episodes=420, vehicles=12)
    body, verdict = report.section_shield(ctx, experiments[number])
    assert "| reference: random moves (vienna) | 1 |" in body and "| 839,538 / 0 | 1,008,000 |" in body
    assert verdict.startswith(
        "Beyond the paper: behind the shield, 0 depletion events in 1.49 million vehicle-steps over 1 policies "
        "and 1 reference fleet; 1 of 1 policies lose at most 5%"
    )


def test_the_probes_say_what_the_received_messages_add_to_the_observation(tmp_path):
    import report

    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "messages"]
    exp = experiments[number]
    calls = reproduce.plan_evals({number: exp}, experiments, reproduce.load_budget("full"), tmp_path)
    by_out = {c["out"].relative_to(tmp_path).as_posix(): c for c in calls}
    probe = by_out["messages/concomm-nomi-attention-probe/2"]
    assert probe["run"] == tmp_path / "convergence" / "concomm-nomi-attention" / "2"
    assert probe["args"] == ["--json", "--episodes", "10", "--probe"]

    # Two seeds of the best settings: the aggregate adds 0.05 and 0.07 of R² for
    # the map-wide level and nothing for the battery, which a vehicle sees.
    for seed, gain in ((0, 0.05), (1, 0.07)):
        r2 = {t: 0.5 for t in report.PROBE_TARGETS}
        with_received = dict(r2, global_level=0.5 + gain, battery=0.5 - gain / 10)
        out = tmp_path / "messages" / "concomm-best-probe" / str(seed)
        out.mkdir(parents=True)
        line = {"probe_r2": {"observation": r2, "observation+received": with_received}, "test_samples": 100}
        (out / "eval.jsonl").write_text(json.dumps(line) + "\n")
    table, verdict = report.probe_table(report_context(tmp_path, experiments), exp)
    (row,) = [r for r in table.splitlines() if r.startswith("| ConComm (best settings) |")]
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[1] == "2" and cells[2].startswith("0.06 [0.05, 0.07]") and cells[6].startswith("-0.01")
    assert verdict.endswith("ConComm (best settings): map-wide event level")


def test_the_random_fleet_is_evaluated_each_way_without_a_run_to_read(tmp_path):
    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "shield"]
    smoke = reproduce.plan_evals({number: experiments[number]}, experiments, reproduce.load_budget("smoke"), tmp_path)
    calls = [c for c in smoke if c["kind"] == "reference"]
    data = ROOT.parent / "shared" / "data"
    assert reproduce.run_evals(calls, data, complete=set()) == []
    rows = {c["out"].parent.name: json.loads((c["out"] / "eval.jsonl").read_text()) for c in calls}
    assert set(rows) == {"random-free", "random-shield"}
    assert rows["random-free"]["depletions_per_million_vehicle_steps"] > 0, "random moves run dry"
    assert rows["random-shield"]["depletions_per_million_vehicle_steps"] == 0
    assert rows["random-shield"]["episodes"] == 3 and rows["random-shield"]["vehicles"] == 12
    before = {c["out"]: (c["out"] / "eval.jsonl").stat().st_mtime_ns for c in calls}
    assert reproduce.run_evals(calls, data, complete=set()) == []
    assert {c["out"]: (c["out"] / "eval.jsonl").stat().st_mtime_ns for c in calls} == before, "done once"


def test_the_library_section_lists_each_librarys_versions_and_flags_runs_that_differ(tmp_path):
    import report

    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "libraries"]
    exp = experiments[number]
    ctx = report_context(tmp_path, experiments)
    assert report.versions_line(ctx, exp) == "", "no runs, no line"
    versions = {"sb3": ["2.9.2", "2.9.2"], "tianshou": ["2.1.0", "2.2.0"]}
    for algo, releases in versions.items():
        for seed, release in enumerate(releases):
            run = tmp_path / "libraries" / algo / str(seed)
            run.mkdir(parents=True)
            (run / "summary.json").write_text("{}")
            record = {"python": "3.11.7", "packages": {algo: release, "torch": "2.16.0"}}
            (run / "versions.json").write_text(json.dumps(record))
    (tmp_path / "libraries" / "agilerl" / "0").mkdir(parents=True)
    (tmp_path / "libraries" / "agilerl" / "0" / "summary.json").write_text("{}")  # a run from before the record
    line = report.versions_line(ctx, exp)
    assert "SB3 PPO (SuperSuit, shared policy): Python 3.11.7, sb3 2.9.2, torch 2.16.0." in line
    assert "tianshou 2.1.0, torch 2.16.0; or Python 3.11.7, tianshou 2.2.0" in line
    assert "AgileRL IPPO (shared policy): not recorded" in line
    assert line.endswith("**The runs of Tianshou PPO (shared policy) trained with more than one set of versions.**")


def test_the_training_depletion_rate_reads_the_metrics_column_of_a_run_without_a_multiplier(tmp_path):
    import report

    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_text("step,avg_reward,train_cost\n" + "".join(
        f"{k},19.0,{c}\n" for k, c in ((10000, 0.05), (40000, 0.05), (45000, 0.003), (50000, 0.001))
    ))  # fmt: skip
    assert report.training_cost({"path": run}) == pytest.approx(0.002), "the rows past 80% of the run"
    # A run from before the column (and an external library's, whose rows hold NaN).
    (run / "metrics.csv").write_text("step,avg_reward\n40000,19.0\n50000,19.0\n")
    assert math.isnan(report.training_cost({"path": run}))
    (run / "metrics.csv").write_text("step,avg_reward,train_cost\n40000,19.0,nan\n50000,19.0,nan\n")
    assert math.isnan(report.training_cost({"path": run}))


def test_the_lagrangian_experiment_judges_each_limit_by_the_execution_phase_depletion_rate(tmp_path):
    import report

    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "lagrangian"]
    exp = experiments[number]
    trials = reproduce.plan_trials({number: exp}, reproduce.load_budget("full"), tmp_path, Path("/d"))
    # The variant's own settings, after the budget's (its replay holds the whole run).
    budget_set = reproduce.load_budget("full")["native_set"]
    sets = {t["id"]: t["native_set"][len(budget_set) :] for t in trials}
    # The multiplier reads the deployed policy on 10 episodes, from the world's price, aimed at 0.6 d,
    # by the mean over the last 10 evaluations, and deploys the last evaluation's policy that met the aim.
    seeds = "constraint_seeds=[2000, 2001, 2002, 2003, 2004, 2005, 2006, 2007, 2008, 2009]"
    signal = [
        'multiplier_signal="execution"',
        "multiplier_init=40",
        "cost_aim=0.6",
        seeds,
        "multiplier_window=10",
        'deploy="last-within-aim"',
    ]
    assert sets["lagrangian/concomm-d-0.003/2"] == ["lagrangian=true", "cost_limit=0.003", *signal]
    assert sets["lagrangian/ddpg-d-0.001/0"] == ["lagrangian=true", *signal]
    assert all(t["native_set"][: len(budget_set)] == budget_set for t in trials)
    assert not any(t["id"].startswith("lagrangian/concomm-c-40") for t in trials), "experiment 1's runs"

    # d = 0.001 kept (0.0005 per vehicle-step: penalty 0.02 at c = 40); d = 0.0003 broken (0.001).
    for variant, penalty, d in (("concomm-d-0.001", 0.02, 0.001), ("concomm-d-0.0003", 0.04, 0.0003)):
        for seed in (0, 1):
            run = tmp_path / "lagrangian" / variant / str(seed)
            signal = 'multiplier_signal = "execution"\ncost_aim = 0.8\n' if variant == "concomm-d-0.001" else ""
            write_lagrangian_run(run, penalty, d, 50.0 + seed, signal)
            if variant == "concomm-d-0.001":
                # The training fleet's cost: 0.01 per vehicle-step early on, 0.002
                # and 0.0006 in the last 20% (steps above 40,000).
                costs = [(10000, 0.01), (40000, 0.01), (45000, 0.002), (50000, 0.0006)]
                (run / "lagrangian.csv").write_text(
                    "step,multiplier,train_cost,eval_cost\n" + "".join(f"{k},50.0,{c},0.0005\n" for k, c in costs)
                )
    ctx = report_context(tmp_path, experiments)
    body, verdict = report.section_lagrangian(ctx, exp)
    fitted = "deployed policy, 0.8 d"
    # No 100-episode evaluation yet: the training curve's last 10 evaluations judge.
    last10 = "0.00050 [0.00050, 0.00050]"
    assert f"| ConComm, d = 0.001 (default) | 0.001 | {fitted} | last | - | {last10} | 50.5 | 0.00130 |" in body
    assert (
        "| ConComm, d = 0.0003 | 0.0003 | training fleet, d | last | - | 0.00100 [0.00100, 0.00100] | 50.5 | - |"
        in body
    )
    assert verdict.startswith("Beyond the paper: the execution phase's depletion rate of each Lagrangian learner")
    assert "against its limit, the last 10 evaluations: " in verdict
    assert "ConComm, d = 0.001 (default): 0.00050 against d = 0.001 (within it)" in verdict
    penalty_run = tmp_path / "penalty-run"
    penalty_run.mkdir()
    (penalty_run / "config.toml").write_text('multiplier_signal = "execution"\n[world]\ndepletion_penalty = 40.0\n')
    assert report.price_fitted_to({"path": penalty_run}) == "-", "no multiplier without lagrangian = true"
    assert "ConComm, d = 0.0003: 0.00100 against d = 0.0003 (above it)" in verdict

    # Its figure: each policy evaluated as trained, experiment 6's c = 0 beside the limits. The
    # deployed policies of d = 0.001 run dry 400 and 1,200 times per million on 100 episodes.
    for folder, sensing, rates in (("concomm-d-0.001-free", 19.0, (400.0, 1200.0)), ("c-0-free", 21.0, (9e4, 9e4))):
        for seed, rate in enumerate(rates):
            write_eval(tmp_path / "lagrangian" / folder / str(seed), sensing - rate * 40 / 1e6, sensing + seed, rate)
    points = {p["label"]: p for p in report.free_points(ctx, exp)}
    assert set(points) == {"ConComm, d = 0.001 (default)", "c = 0"}
    assert points["c = 0"]["sensing"] == [21.0, 22.0] and not points["c = 0"]["lagrangian"]
    assert points["ConComm, d = 0.001 (default)"]["lagrangian"]
    # Each run of d = 0.001 deployed an earlier snapshot (`deploy = "last-within-aim"`).
    for seed, step in ((0, 46000), (1, 48000)):
        summary_file = tmp_path / "lagrangian" / "concomm-d-0.001" / str(seed) / "summary.json"
        summary = json.loads(summary_file.read_text())
        summary_file.write_text(json.dumps({**summary, "deployed_step": step}))
    body, verdict = report.section_constraints(report_context(tmp_path, experiments), exp)
    assert "(figures/lagrangian_tradeoff.png)" in body and (tmp_path / "figures" / "lagrangian_tradeoff.png").exists()
    # Where the experiment played the deployed policies on 100 episodes, they judge: the last 10
    # evaluations sat at half of d, the deployed policies at 0.8 d on average, an interval that holds d.
    deployed = "0.00080 [0.00040, 0.00120]"
    assert f"| ConComm, d = 0.001 (default) | 0.001 | {fitted} | 47,000 | {deployed} | {last10} | 50.5 |" in body
    assert "against its limit, the deployed policy on 100 execution episodes: " in verdict
    assert "ConComm, d = 0.001 (default): 0.00080 against d = 0.001 (not resolved)" in verdict
    # d = 0.0003 has no such evaluation here: its verdict says what it read instead.
    assert "ConComm, d = 0.0003: 0.00100 against d = 0.0003 (above it) (the last 10 evaluations)" in verdict


def test_the_constraints_on_the_procedural_map_train_and_judge_their_own_runs_both_ways(tmp_path):
    """Issue 30 asks for both maps: experiment 12 trains on the procedural map
    and evaluates its own policies as trained and behind the shield."""
    import report

    experiments = reproduce.load_experiments()
    (number,) = [n for n, e in experiments.items() if e["name"] == "constraints_procedural"]
    exp = experiments[number]
    full = reproduce.load_budget("full")
    trials = reproduce.plan_trials({number: exp}, full, tmp_path, Path("/d"))
    assert {t["map"] for t in trials} == {"procedural"} and len(trials) == 6 * len(full["sweep_seeds"])
    by_id = {t["id"]: t for t in trials}
    assert "lagrangian=true" in by_id["constraints_procedural/ddpg-d-0.001/2"]["native_set"]
    assert "lagrangian=true" not in by_id["constraints_procedural/concomm/0"]["native_set"]
    calls = reproduce.plan_evals({number: exp}, experiments, full, tmp_path)
    by_out = {c["out"].relative_to(tmp_path).as_posix(): c for c in calls}
    assert len(calls) == 2 * len(trials)
    shielded = by_out["constraints_procedural/concomm-d-0.001-shield/1"]
    assert shielded["run"] == tmp_path / "constraints_procedural" / "concomm-d-0.001" / "1"
    assert shielded["args"] == ["--json", "--episodes", "100", "--shield", "reserve"]
    # A policy trained behind the shield is evaluated without it "as trained", and behind it.
    assert by_id["constraints_procedural/ddpg-shielded/0"]["native_set"][-1] == 'world.shield="reserve"'
    unshielded = by_out["constraints_procedural/ddpg-shielded-free/0"]
    assert unshielded["run"] == tmp_path / "constraints_procedural" / "ddpg-shielded" / "0"
    assert unshielded["args"] == ["--json", "--episodes", "100", "--shield", "none"]
    assert by_out["constraints_procedural/ddpg-shielded-shield/0"]["args"][-2:] == ["--shield", "reserve"]

    # One seed of the Lagrangian ConComm: 0.0005 events per vehicle-step at
    # c = 40 (within d = 0.001), then none behind the shield.
    write_lagrangian_run(tmp_path / "constraints_procedural" / "concomm-d-0.001" / "0", 0.02, 0.001, 7.0)
    for tag, avg, sensing, rate in (("free", 20.0, 20.02, 500.0), ("shield", 20.1, 20.1, 0.0)):
        write_eval(tmp_path / "constraints_procedural" / f"concomm-d-0.001-{tag}" / "0", avg, sensing, rate)
    # DDPG trained behind the shield: without it (its "as trained") it runs dry on 90% of its steps.
    shielded = tmp_path / "constraints_procedural" / "ddpg-shielded" / "0"
    shielded.mkdir(parents=True)
    (shielded / "config.toml").write_text('[world]\nshield = "reserve"\nnum_vehicles = 12\n')
    write_eval(tmp_path / "constraints_procedural" / "ddpg-shielded-free" / "0", -20.0, 16.0, 900_000.0)
    write_eval(tmp_path / "constraints_procedural" / "ddpg-shielded-shield" / "0", 20.5, 20.5, 0.0)
    body, verdict = report.section_constraints(report_context(tmp_path, experiments), exp)
    assert (
        "| constraints_procedural: DDPG, penalty c = 40, trained behind the shield (as trained: without it) |" in body
    )
    rate = "0.00050 [0.00050, 0.00050]"
    assert f"| ConComm, d = 0.001 | 0.001 | training fleet, d | last | {rate} | {rate} | 7.0 |" in body
    assert "| constraints_procedural: ConComm, d = 0.001 | 1 |" in body
    assert "ConComm, d = 0.001: 0.00050 against d = 0.001 (within it)" in verdict
    # The 5% bound counts the policies trained without the shield; the other is named apart.
    assert verdict.endswith(
        "Behind the shield, 0 depletion events in 0.48 million vehicle-steps over 2 policies; "
        "1 of 1 policies lose at most 5% of the sensing they have as trained (none loses any); "
        "the 1 trained behind the shield run dry on 90% of their vehicle-steps without it and reach 20.50 behind it."
    )


def test_a_sitting_records_the_cpu_s_vector_extension_and_the_report_shows_it(tmp_path):
    """Regression: the `full` campaign's last sittings ran on an "AMD EPYC"
    with AVX-512, 2 x faster than the "AMD EPYC" with AVX2 of its first, and
    the record could not tell the two apart."""
    import report

    assert reproduce.simd_level({"fpu", "sse4_2", "avx2", "avx512f", "avx512bw"}) == "avx512"
    assert reproduce.simd_level({"fpu", "sse4_2", "avx2"}) == "avx2"
    assert reproduce.simd_level({"fpu", "sse4_2"}) == "sse4.2"
    assert reproduce.simd_level(set()) == "unknown"
    assert reproduce.machine()["simd"] in {"avx512", "avx2", "sse4.2", "unknown"}
    old = {"cpu": "AMD EPYC", "cores": 2, "memory": "24 GiB", "os": "Linux"}
    sittings = [{"wall_s": 60.0, "outcome": "finished", "machine": m} for m in (old, dict(old, simd="avx512"))]
    (tmp_path / "campaign.json").write_text(json.dumps({"sittings": sittings}))
    lines = [x for x in report.campaign_lines(tmp_path, []) if x.startswith("- **Machine:**")]
    assert sorted(lines) == [
        "- **Machine:** AMD EPYC (avx512), 2 logical cores, 24 GiB, Linux.",
        "- **Machine:** AMD EPYC, 2 logical cores, 24 GiB, Linux.",
    ], "a record from before the field shows none"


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
    assert "--budget 'huge': expected one of ['full', 'paper', 'quick', 'smoke']" in done.stderr
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--experiments", "one"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "expected comma-separated numbers" in done.stderr


def test_smoke_sweep_writes_every_run_and_the_report(smoke):
    for variant in ("concomm", "concomm-nomi", "ddpg", "concomm-best", "maddpg", "mappo", "greedy", "random"):
        summary = json.loads((smoke / "convergence" / variant / "0" / "summary.json").read_text())
        assert summary["avg_reward_per_vehicle_step"] == pytest.approx(
            summary["sensing_per_vehicle_step"] - summary["penalty_per_vehicle_step"], abs=1e-6
        )
    report = (smoke / "REPORT.md").read_text()
    assert "Partial" not in report
    for number in range(1, 12):
        assert f"## {number}. " in report
    assert "**Paper's claim:**" in report and "**Here:**" in report
    for ext in ("png", "svg"):
        assert (smoke / "figures" / f"convergence.{ext}").stat().st_size > 1000
    native = json.loads((smoke / "convergence" / "ddpg" / "0" / "summary.json").read_text())
    value = native["avg_reward_per_vehicle_step"]
    # One seed: its number, no interval (the final execution phase column).
    assert f"| {value:.2f} |" in report.split("| DDPG | 1 |")[1].splitlines()[0] + "|"
    assert "| method | against | IQM difference [95% CI] | P(method > other) [95% CI] | verdict |" in report
    config = (smoke / "convergence" / "concomm-best" / "0" / "config.toml").read_text()
    assert 'aggregation = "directional"' in config, "the best-settings rows train with configs/directional.toml"


def test_the_headline_has_every_method_of_experiments_1_7_and_9_and_the_docs_can_copy_it(smoke, tmp_path):
    import sync_docs
    from report import HEADLINE_BEGIN

    report = (smoke / "REPORT.md").read_text()
    table = report.split(HEADLINE_BEGIN)[1].split("<!-- /headline -->")[0]
    header = table.strip().splitlines()[0]
    assert "vienna, 12 vehicles, 600 steps" in header and "vienna, 128 vehicles, 300 steps" in header
    assert "procedural, 12 vehicles, 400 steps" in header and "partial" not in header
    # Experiment 1's ConComm (best settings) and experiment 9's "ConComm (native,
    # best settings)" train the same thing: one row, a cell in every column.
    (best,) = [line for line in table.splitlines() if line.startswith("| ConComm (best settings) |")]
    cells = [c.strip() for c in best.split("|")[2:-1]]
    assert len(cells) == 3 and "-" not in cells and "ConComm (native" not in table
    (sb3,) = [line for line in table.splitlines() if line.startswith("| SB3 PPO")]
    assert sb3.split(" | ")[1:3] == ["-", "-"]
    # The headline's cell is section 1's: DDPG's last-10 IQM [CI].
    (ddpg,) = [line for line in table.splitlines() if line.startswith("| DDPG |")]
    section = report.split("## 1. ")[1].split("| DDPG | 1 | ")[1].split(" | ")[0]
    assert ddpg.split(" | ")[1] == section
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{HEADLINE_BEGIN}\n<!-- /headline -->\n")
    assert sync_docs.main(["--report", str(smoke / "REPORT.md"), str(readme)]) == 0
    copied = readme.read_text()
    assert ddpg in copied and "REPORT.md#1-convergence-of-training-fig-5)" in copied


def test_every_run_records_its_time_and_commit_and_the_report_sums_them(smoke):
    timing = json.loads((smoke / "convergence" / "concomm" / "0" / "timing.json").read_text())
    (sitting,) = timing["sittings"]
    assert sitting["cpu_s"] > 0 and sitting["wall_s"] > 0 and sitting["steps_after"] == 600
    assert sitting["commit"] == reproduce.git_commit()
    campaign = json.loads((smoke / "campaign.json").read_text())
    assert campaign["sittings"][-1]["outcome"] == "finished"
    report = (smoke / "REPORT.md").read_text()
    assert f"trained at commit `{sitting['commit'][:12]}" in report
    assert "CPU-hours in the training runs" in report and "- **Machine:** " in report
    # Where the time went: the status tables, every run complete, nothing left.
    time = report.split("## Where the time went")[1]
    planned = reproduce.plan_trials(reproduce.load_experiments(), reproduce.load_budget("smoke"), smoke, Path("/d"))
    assert f"{len(planned)} of {len(planned)} runs complete" in time
    assert "| native:concomm:paper |" in time and "| convergence |" in time and "time left: about 0.0 CPU-hours" in time


def test_external_libraries_are_an_experiment_of_the_report(smoke):
    report = (smoke / "REPORT.md").read_text()
    section = report.split("## 9. ")[1]
    for label in ("SB3 PPO", "TorchRL MAPPO", "RLlib PPO", "AgileRL IPPO", "BenchMARL MAPPO", "Tianshou PPO"):
        assert f"| {label}" in section, label
    assert "| env steps/s |" in section and "recharges (penalty < 1)" in section
    assert (smoke / "figures" / "libraries.png").stat().st_size > 1000
    for library in ("sb3", "torchrl", "rllib", "agilerl", "benchmarl", "tianshou"):
        run = smoke / "libraries" / library / "0"
        assert json.loads((run / "summary.json").read_text())["steps"] >= 400
        log = (smoke / "libraries" / library / "0.log").read_text()
        assert f"concomm_integrations.{library}" in log


def test_status_prints_what_is_done_and_the_time_left(smoke, tmp_path):
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    done = subprocess.run(command(smoke, "1", "--status"), capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"{SMOKE_RUNS} of {SMOKE_RUNS} runs complete" in done.stdout
    # ConComm at the paper's settings, the best and with attention: three runs of one kind.
    assert "| native:concomm:paper | 3 | 3 | 1,800 / 1,800 |" in done.stdout
    assert "time left: about 0.0 CPU-hours" in done.stdout
    copy = copy_of(smoke, tmp_path)
    for variant in ("concomm", "ddpg"):
        subprocess.run(["rm", "-r", str(copy / "convergence" / variant / "0")], check=True)
    done = subprocess.run(command(copy, "1", "--status"), capture_output=True, text=True, env=env, timeout=120)
    assert f"{SMOKE_RUNS - 2} of {SMOKE_RUNS} runs complete" in done.stdout
    assert "| native:concomm:paper | 3 | 2 | 1,200 / 1,800 |" in done.stdout
    assert "time left: about 0.0 CPU-hours" in done.stdout and "kinds not measured yet" not in done.stdout


def test_status_estimates_a_sweep_not_started_from_the_budgets_prior_rates(tmp_path):
    # Regression: `--status` on a fresh results folder said "about 0.0
    # CPU-hours" left, because no kind had a measured rate yet.
    experiments = reproduce.select(reproduce.load_experiments(), [1])
    trials = reproduce.plan_trials(experiments, reproduce.load_budget("smoke"), tmp_path / "results", Path("/d"))
    native = [t for t in trials if campaign.rate_key(t) == "native:concomm:paper"]
    assert native
    text, totals = reproduce.status(trials, 2, {"native:concomm:paper": 9.0})
    expected = 9.0 / 1000 * sum(t["steps"] for t in native)
    assert totals["left_cpu_s"] == pytest.approx(expected)
    assert totals["prior_cpu_s"] == pytest.approx(expected)
    assert "about 9.0 (prior, not measured here yet)" in text
    assert "native:ddpg:paper" in totals["unknown"]  # no prior given: still unknown
    assert "native:concomm:paper" not in totals["unknown"]
    # The full budget carries a prior for every native kind it plans.
    full = reproduce.load_budget("full")
    planned = reproduce.plan_trials(reproduce.load_experiments(), full, tmp_path / "r", Path("/d"))
    for key in {campaign.rate_key(t) for t in planned if t["kind"] == "native"}:
        assert key in full["prior_cpu_s_per_1k"], key


def test_status_splits_the_budgets_cpu_time_by_experiment(tmp_path):
    experiments = reproduce.select(reproduce.load_experiments(), [1, 2])
    trials = reproduce.plan_trials(experiments, reproduce.load_budget("smoke"), tmp_path / "results", Path("/d"))
    priors = {campaign.rate_key(t): 10.0 for t in trials if t["kind"] == "native"}
    text, totals = reproduce.status(trials, 2, priors)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # A row per experiment that trains (the execution phase only evaluates experiment 1's runs).
    training = {t["id"].split("/")[0] for t in trials}
    assert experiments[1]["name"] in training and experiments[2]["name"] not in training
    for name in training:
        assert name in rows, name
    # The native trials' CPU time to come, by experiment, adds up to the total;
    # the baselines have no prior here, so their experiment is marked open.
    native_left = {
        name: 10.0 / 1000 * sum(t["steps"] for t in trials if t["kind"] == "native" and t["id"].startswith(name + "/"))
        for name in training
    }
    assert sum(native_left.values()) == pytest.approx(totals["left_cpu_s"])
    for name, cost in native_left.items():
        cells = rows[name].strip("| ").split(" | ")
        assert cells[4].startswith(f"{cost / 3600:.2f}"), rows[name]
    convergence = experiments[1]["name"]
    assert rows[convergence].count("+ ?") == 3, rows[convergence]


def test_report_changes_when_a_run_changes(smoke, tmp_path):
    copy = copy_of(smoke, tmp_path)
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
    assert "| ConComm | 1 | 77.00 | 123.46 |" in report  # one seed: its number, no interval
    assert "Holds for ConComm (77.00 [77.00, 77.00] over the last 10 evaluations)" in report


def test_a_figure_saved_twice_from_the_same_numbers_is_byte_for_byte_the_same(tmp_path):
    # Regression: matplotlib stamps SVGs with the date and random element ids, so
    # every rewrite of a committed campaign's report changed all its figures.
    import report

    files = {}
    for attempt in ("first", "second"):
        fig, ax = report.plt.subplots()
        ax.fill_between([0, 1, 2], [0, 1, 0], [1, 2, 1])
        ax.plot([0, 1, 2], [0.5, 1.5, 0.5], label="mean")
        ax.legend()
        assert report.save(fig, tmp_path / attempt, "curve") == "figures/curve.png"
        files[attempt] = {p.name: p.read_bytes() for p in (tmp_path / attempt).iterdir()}
    assert sorted(files["first"]) == ["curve.png", "curve.svg"]
    assert files["first"] == files["second"]


def test_a_missing_run_makes_the_report_partial_without_verdicts(smoke, tmp_path):
    copy = copy_of(smoke, tmp_path)
    subprocess.run(["rm", "-r", str(copy / "convergence" / "mappo" / "0")], check=True)
    done = sweep(copy, "--report-only")
    assert done.returncode == 1, "an incomplete sweep is not a success"
    report = (copy / "REPORT.md").read_text()
    assert f"> **Partial:** {SMOKE_RUNS - 1} of {SMOKE_RUNS} runs are complete." in report
    assert (
        f"**Here:** Partial: {SMOKE_RUNS - 1} of {SMOKE_RUNS} runs finished (missing: convergence/mappo/0); no verdict"
        in report
    )
    assert "Holds for" not in report and "Does not hold" not in report


def test_an_experiment_waits_only_for_the_runs_it_reads():
    """Regression: experiment 11 reads experiment 1's ConComm (`same_as`), yet
    it waited for all of experiment 1, its attention rows included, before
    giving a verdict."""
    import report

    experiments = reproduce.load_experiments()
    full = reproduce.load_budget("full")
    by_name = {e["name"]: e for e in experiments.values()}

    def reads(name):
        return {t["id"] for t in report.planned_runs(Path("/r"), by_name[name], experiments, full)}

    lagrangian = reads("lagrangian")
    assert {i for i in lagrangian if i.startswith("convergence/")} == {
        f"convergence/concomm/{s}" for s in full["seeds"]
    }
    assert "lagrangian/ddpg-d-0.001/2" in lagrangian
    # An experiment that takes runs `from` another reads all of them.
    assert reads("execution") == reads("convergence")
    assert {"convergence/maddpg/0", "penalty/c-20/1"} <= reads("shield")


def test_interrupted_sweep_resumes_without_rerunning_finished_trials(smoke, tmp_path):
    copy = copy_of(smoke, tmp_path)
    # One run never started; one native and one baseline run stopped after
    # their checkpoint (no summary yet).
    subprocess.run(["rm", "-r", str(copy / "convergence" / "ddpg" / "0")], check=True)
    (copy / "convergence" / "concomm-nomi" / "0" / "summary.json").unlink()
    (copy / "convergence" / "maddpg" / "0" / "summary.json").unlink()
    untouched = copy / "convergence" / "concomm" / "0"
    before = {p.name: p.stat().st_mtime_ns for p in untouched.iterdir()}
    done = sweep(copy)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert f"{SMOKE_RUNS} runs, {SMOKE_RUNS - 3} already complete (skipped), 3 to run" in done.stdout
    assert {p.name: p.stat().st_mtime_ns for p in untouched.iterdir()} == before
    for variant in ("ddpg", "concomm-nomi", "maddpg"):
        assert (copy / "convergence" / variant / "0" / "summary.json").exists()
    log = (copy / "convergence" / "concomm-nomi" / "0.log").read_text()
    assert "--resume" in log, "a run with a checkpoint continues from it"
    # Regression: a baseline trial with a checkpoint failed with "already holds a run".
    timing = json.loads((copy / "convergence" / "maddpg" / "0" / "timing.json").read_text())
    assert len(timing["sittings"]) == 2 and timing["sittings"][1]["steps_before"] == 600


def test_ctrl_c_stops_the_sweep_non_zero_with_a_partial_report(tmp_path):
    results = tmp_path / "results"
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    child = subprocess.Popen(
        command(results, "1"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    deadline = time.monotonic() + 300
    while not list(results.glob("convergence/*/0/summary.json")) and time.monotonic() < deadline:
        time.sleep(0.5)
    # The Python driver (not the bash launcher, which exec's it: one process).
    child.send_signal(signal.SIGINT)
    out, _ = child.communicate(timeout=300)
    assert child.returncode == 130, out[-3000:]
    report = (results / "REPORT.md").read_text()
    assert "> **Partial:**" in report
    assert json.loads((results / "campaign.json").read_text())["sittings"][-1]["outcome"] == "interrupted"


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


def test_the_full_budget_evaluates_128_vehicle_runs_less_often_and_tunes_libraries_at_their_length():
    budget = reproduce.load_budget("full")
    experiments = reproduce.select(reproduce.load_experiments(), [1, 7])
    trials = {t["id"]: t for t in reproduce.plan_trials(experiments, budget, Path("/r"), Path("/d"))}
    assert "eval_every=500" in trials["scale/concomm/0"]["native_set"]
    assert "eval_every=500" not in trials["convergence/concomm/0"]["native_set"]
    assert budget["tune_library_steps"] == budget["library_steps"]


def test_the_full_budgets_replay_holds_a_whole_12_vehicle_run_for_every_off_policy_learner():
    """Regression: at the learners' default of 400,000 transitions the replay
    wrapped at 33,333 of the 50,000 steps, and ConComm at the paper's
    settings then collapsed and recovered in every seed."""
    budget = reproduce.load_budget("full")
    experiments = reproduce.select(reproduce.load_experiments(), [1, 7])
    trials = {t["id"]: t for t in reproduce.plan_trials(experiments, budget, Path("/r"), Path("/d"))}
    whole_run = 12 * budget["steps"]

    def capacity(trial):  # the last --set of a key wins
        return [int(s.split("=")[1]) for s in trial["native_set"] if s.startswith("replay_capacity=")][-1]

    for name in ("concomm", "concomm-nomi", "ddpg", "concomm-best"):
        assert capacity(trials[f"convergence/{name}/0"]) >= whole_run, name
    assert trials["convergence/maddpg/0"]["hp"]["buffer_size"] == capacity(trials["convergence/concomm/0"])
    # 128 vehicles keep the learners' default: no replay this machine affords holds their run.
    assert capacity(trials["scale/concomm/0"]) == 400_000


def test_an_interrupted_tuning_chooses_nothing_for_an_algorithm_with_unfinished_runs(tmp_path):
    import tune

    space = tune.load_space()
    budget = dict(reproduce.load_budget("smoke"), name="smoke")
    trials = tune.plan(space, budget, ["ddpg", "sb3"], tmp_path, Path("/d"))
    for i, t in enumerate(trials):
        out = Path(t["out"])
        out.mkdir(parents=True)
        (out / "metrics.csv").write_text(f"step,avg_reward\n{t['steps']},{float(i)}\n")
        # Every ddpg run finished; one sb3 run stopped half-way.
        steps = t["steps"] // 2 if t["algo"] == "sb3" and i == len(trials) - 1 else t["steps"]
        (out / "summary.json").write_text(json.dumps({"steps": steps}))
    chosen = tune.write_choice(tmp_path / "tuned.toml", trials, space, budget)
    assert set(chosen) == {"ddpg"}
    text = (tmp_path / "tuned.toml").read_text()
    assert "# sb3: not chosen, 3 of 4 tuning runs complete" in text and "[algo.sb3]" not in text


def test_a_tuning_run_of_settings_the_space_no_longer_gives_stops_the_tuning(tmp_path, capsys):
    import tune

    space = tune.load_space()
    budget = reproduce.load_budget("smoke")
    first = tune.plan(space, budget, ["sb3"], tmp_path, Path("/d"))[0]
    Path(first["out"]).mkdir(parents=True)
    (Path(first["out"]) / "config.toml").write_text('algo = "sb3-ppo"\n# ppo.learning_rate = 123.0\n')
    argv = ["--budget", "smoke", "--algos", "sb3", "--results", str(tmp_path), "--out", str(tmp_path / "t.toml")]
    assert tune.main(argv) == 2
    err = capsys.readouterr().err
    assert "1 tuning runs" in err and f"learning_rate: trained 123.0, now {first['hp']['learning_rate']!r}" in err
    assert not (tmp_path / "t.toml").exists()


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
    # Regression: tuning runs recorded their commit as "unknown".
    run = tmp_path / "runs" / "ddpg" / "trial-0" / str(space["tuning_seeds"][0])
    (sitting,) = json.loads((run / "timing.json").read_text())["sittings"]
    assert sitting["commit"] == reproduce.git_commit(paths=reproduce.CODE_OF_KIND["native"])


def test_the_verdict_says_when_the_subjects_curve_collapsed_and_recovered():
    """Regression: ConComm's Vienna runs fell to -10 to -36 for a few thousand
    steps and recovered; the last-20% rule called the curve flat, because the
    collapse widened the seed spread, and the verdict said nothing of it."""
    import report
    import stats as rstats

    def learner(label, scores, dips):
        return {"last": scores, "final": scores, "kind": "native", "label": label, "dips": dips}

    table = {
        "concomm": learner("ConComm", [18.0, 18.5, 19.0], rstats.Dips(2, 3, -35.8)),
        "ddpg": learner("DDPG", [19.5, 20.0, 20.5], rstats.Dips(0, 3, 14.4)),
    }
    verdict, _ = report.ranking_verdict(table, "last", "over the last 10 evaluations")
    assert "collapses and recovers in 2 of 3 seeds" in verdict and "-35.8" in verdict
    table["concomm"]["dips"] = rstats.Dips(0, 3, 16.0)
    verdict, _ = report.ranking_verdict(table, "last", "over the last 10 evaluations")
    assert "collapses" not in verdict


def test_the_verdict_gives_the_best_learners_share_of_the_map_oracle_which_is_no_rival():
    import report
    import stats as rstats

    def fleet(label, scores, kind="native"):
        return {"last": scores, "final": scores, "kind": kind, "label": label, "dips": rstats.Dips(0, 3, 0.0)}

    table = {
        "concomm": fleet("ConComm", [18.0, 18.5, 19.0]),
        "ddpg": fleet("DDPG", [19.5, 20.0, 20.5]),
        "oracle": fleet("map oracle", [25.0, 25.0, 25.0], kind="reference"),
    }
    table["greedy"] = fleet("greedy heuristic", [16.0, 16.0, 16.0], kind="reference")
    verdict, against = report.ranking_verdict(table, "last", "over the last 10 evaluations")
    assert "The greedy heuristic reaches 16.00 (ConComm 1.16 x that)." in verdict
    assert verdict.endswith("reaches 25.00; the best learner here, DDPG, 80% of it.")
    assert "map oracle" not in against, "a privileged fleet is not compared as a learner"
    del table["oracle"]
    assert "oracle" not in report.ranking_verdict(table, "last", "over the last 10 evaluations")[0]


def test_the_report_names_each_learner_that_had_not_levelled_off():
    import report
    import stats as rstats

    def learner(label, change, spread):
        return {"label": label, "flat": rstats.Flatness(change, spread, (40000.0, 50000.0))}

    table = {"a": learner("ConComm", 0.21, 0.42), "b": learner("ConComm (best settings)", 0.22, 0.19)}
    table["greedy"] = {"label": "greedy heuristic", "flat": None}
    assert report.levelling_verdict(table) == (
        "Not levelled off within the budget (1 of 2), their mean curve still moving over the last 20% by more than "
        "the spread over seeds: ConComm (best settings) (+0.22 against a seed sd of 0.19). Each stands where its "
        "env steps (the env-steps column, fixed per method before the runs) left it, still improving: a verdict "
        "that names it may change with a longer budget."
    )
    table["b"] = learner("ConComm (best settings)", -0.1, 0.19)
    assert report.levelling_verdict(table).startswith("Every learner here (2) had levelled off")
    assert report.levelling_verdict({"greedy": table["greedy"]}) == ""
    table["a"] = learner("ConComm", -0.9, 0.42)
    assert "a curve still falling at its end" in report.levelling_verdict(table)


def test_the_libraries_finding_compares_the_natives_with_the_best_library_and_with_each_other():
    import report

    def row(label, kind, final, penalty=0.2):
        return {"label": label, "kind": kind, "final": final, "penalty": [penalty] * len(final)}

    table = {
        "concomm": row("ConComm", "native", [21.5, 21.6, 21.7, 21.4, 21.5]),
        "ddpg": row("DDPG", "native", [20.4, 20.5, 20.6, 20.3, 20.5]),
        "sb3": row("SB3 PPO", "external", [18.9, 19.0, 18.8, 19.1, 18.9]),
        "agilerl": row("AgileRL IPPO", "external", [16.0, 16.2, 16.4, 16.1, 16.3], penalty=1.5),
        "tianshou": row("Tianshou PPO", "external", []),  # none finished: not judged
        "greedy": row("greedy heuristic", "reference", [15.0] * 5, penalty=0.0),
    }
    verdict = report.libraries_verdict(table)
    # IQMs of five: the middle three, 21.533, 20.467 and 18.933
    assert verdict.startswith("The best external library here is SB3 PPO at 18.93 [")
    assert "AgileRL IPPO did not learn to recharge (penalty >= 1)" in verdict
    assert "ConComm against it: 2.60 [" in verdict and "DDPG against it: 1.53 [" in verdict
    assert "; ConComm against DDPG: 1.07 [" in verdict and "P(ConComm > DDPG) = 1.00" in verdict
    assert verdict.endswith("The greedy heuristic reaches 15.00 (ConComm 1.44 x; DDPG 1.36 x that).")
    assert report.libraries_verdict({"ddpg": table["ddpg"]}) == "No external library finished: nothing to judge."


def test_an_experiment_that_reads_others_runs_names_their_map_and_scenario():
    # Regression: experiments 2, 3, 5 and 10 read "map `-`, scenario `-`".
    import report

    experiments = reproduce.load_experiments()
    by_name = {e["name"]: e for e in experiments.values()}
    assert report.config_line(by_name["execution"], by_name).endswith(
        "reads the runs of experiment 1 (`convergence`): map `vienna`, scenario `paper`."
    )
    assert "experiments 1 (`convergence`) and 6 (`penalty`)" in report.config_line(by_name["shield"], by_name)
    assert report.config_line(by_name["scale"], by_name).endswith("map `vienna`, scenario `scale`.")


def test_a_reference_fleet_that_moved_the_same_on_every_seed_gets_one_number_not_an_interval(tmp_path):
    # Regression: "greedy heuristic | 5 | - | 16.64 [16.64, 16.64]" read as five runs' agreement.
    import report

    exp = {"name": "e", "variants": [{"name": "greedy", "label": "greedy heuristic", "kind": "reference"}]}

    def reference_runs(values):
        for seed, value in enumerate(values):
            run = tmp_path / "e" / "greedy" / str(seed)
            run.mkdir(parents=True, exist_ok=True)
            summary = {"steps": 0, "avg_reward_per_vehicle_step": value, "sensing_per_vehicle_step": value,
                       "penalty_per_vehicle_step": 0.0}  # fmt: skip
            (run / "summary.json").write_text(json.dumps(summary))

    reference_runs([16.64] * 3)
    table, _ = report.learner_table(tmp_path, exp, exp["variants"])
    assert "| greedy heuristic | - | - | 16.64 | 16.64 | 0.00 | 0 | - | - |" in table
    assert "one execution-phase evaluation, no interval" in table
    reference_runs([16.0, 17.0, 18.0])  # a fleet whose moves did depend on the seed keeps its interval
    table, _ = report.learner_table(tmp_path, exp, exp["variants"])
    assert "| greedy heuristic | 3 | - | 17.00 [" in table and "no interval" not in table


def test_one_seed_gets_its_number_and_no_interval():
    # Regression: the shield table's random fleet (one evaluation) read "-16.79 [-16.79, -16.79]".
    import report

    assert report.interval([-16.79]) == "-16.79"
    assert report.interval([float("nan"), 3.0]) == "3.00"
    assert report.interval([]) == "-"
    assert report.interval([1.0, 2.0, 3.0]).startswith("2.00 [")


def test_the_docs_budget_table_is_the_budgets_own():
    # Regression: docs/reproduce.md said 205 runs for `full` after experiments
    # 11 and 12 had made it 215.
    def short(n: int) -> str:
        return f"{n // 1000}k" if n >= 1000 else str(n)

    experiments = reproduce.load_experiments()
    text = (ROOT / "docs" / "reproduce.md").read_text()
    for name in ("smoke", "quick", "full", "paper"):
        budget = reproduce.load_budget(name)
        (row,) = [line for line in text.splitlines() if line.startswith(f"| `{name}` |")]
        runs = len(reproduce.plan_trials(experiments, budget, Path("/r"), Path("/d")))
        mappo = budget["algo_steps"].get("mappo", budget["steps"])
        expected = (
            f"| `{name}` | {len(budget['seeds'])} | {len(budget['sweep_seeds'])} | "
            f"{short(budget['steps'])} / {short(budget['scale_steps'])} | {short(mappo)} | "
            f"{short(budget.get('library_steps', budget['steps']))} | {runs} |"
        )
        assert row == expected


def test_experiments_come_in_the_order_of_their_numbers():
    # Regression: the files sort as text, so the report began with 10 and 11.
    numbers = list(reproduce.load_experiments())
    assert numbers == sorted(numbers) and numbers[:2] == [1, 2]


def git_repo(folder: Path):
    """A fresh git repository in ``folder`` and a function that runs git there
    (returning its stripped output)."""

    def git(*args):
        return subprocess.run(["git", *args], cwd=folder, check=True, capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    git("config", "user.email", "t@example.com")
    git("config", "user.name", "t")
    return git


def test_runs_of_commits_that_differ_only_outside_the_training_code_count_as_one_code(tmp_path):
    """Regression: a docs-only commit between two sittings made the report say
    the runs were "not from one code"."""
    from campaign import code_differs

    git = git_repo(tmp_path)
    (tmp_path / "learners").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "learners" / "a.rs").write_text("1")
    (tmp_path / "docs" / "a.md").write_text("1")
    git("add", "-A")
    git("commit", "-q", "-m", "a")
    first = git("rev-parse", "HEAD")
    (tmp_path / "docs" / "a.md").write_text("2")
    git("commit", "-q", "-am", "docs")
    docs = git("rev-parse", "HEAD")
    (tmp_path / "learners" / "a.rs").write_text("2")
    git("commit", "-q", "-am", "code")
    code = git("rev-parse", "HEAD")
    assert code_differs([first, docs], tmp_path) is False
    (tmp_path / "learners" / "tests").mkdir()
    (tmp_path / "learners" / "tests" / "t.rs").write_text("a test no run executes")
    git("add", "-A")
    git("commit", "-q", "-m", "test")
    test = git("rev-parse", "HEAD")
    assert code_differs([code, test], tmp_path) is False  # only a test no run executes
    assert code_differs([first, docs, code], tmp_path) is True
    assert code_differs([first, docs + "-dirty"], tmp_path) is None
    assert code_differs([first, "0" * 40], tmp_path) is None  # a commit this clone lacks
    # A sitting records a commit as dirty only for an edit of the training code.
    (tmp_path / "docs" / "a.md").write_text("an edit while a sweep runs")
    (tmp_path / "learners" / "tests" / "t.rs").write_text("and of a test")
    assert reproduce.git_commit(tmp_path) == test
    (tmp_path / "learners" / "a.rs").write_text("3")
    assert reproduce.git_commit(tmp_path) == test + "-dirty"


def test_a_fix_to_one_librarys_integration_leaves_the_native_runs_one_code(tmp_path):
    """The AgileRL fix (integrations-py) came after every native run of the
    `full` campaign and before any library's run: the report must not call the
    native runs "not from one code" for it, and must for the library runs."""
    import report
    from campaign import CODE_OF_KIND, code_differs

    git = git_repo(tmp_path)
    for path in ("learners/a.rs", "integrations-py/agilerl.py"):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text("1")
    git("add", "-A")
    git("commit", "-q", "-m", "a")
    before = git("rev-parse", "HEAD")
    (tmp_path / "integrations-py" / "agilerl.py").write_text("2")
    git("commit", "-q", "-am", "the fix")
    after = git("rev-parse", "HEAD")
    assert code_differs([before, after], tmp_path, paths=CODE_OF_KIND["native"]) is False
    assert code_differs([before, after], tmp_path, paths=CODE_OF_KIND["external"]) is True
    assert code_differs([before, after], tmp_path) is True  # all of the training code
    (tmp_path / "integrations-py" / "agilerl.py").write_text("an edit while native runs train")
    assert reproduce.git_commit(tmp_path, paths=CODE_OF_KIND["native"]) == after
    assert reproduce.git_commit(tmp_path, paths=CODE_OF_KIND["external"]) == after + "-dirty"
    # The report's line on the commits: a kind trained at one commit is one code;
    # one whose commits include an unknown one is unknown, never "different".
    assert "is the same at all of them" in report.code_warning({"native": {"eecd20fd71b1"}})
    assert "not from one code" not in report.code_warning({"native": {"unknown", "eecd20fd71b1"}})
    assert "whether their code differs is unknown" in report.code_warning({"native": {"unknown", "eecd20fd71b1"}})


def test_a_rerun_of_whole_experiments_at_new_code_is_named_where_a_comparison_spans_two_codes(tmp_path, monkeypatch):
    """Experiments 11 and 12 rerun after a change to the Lagrangian learner:
    12's runs are all new, while 11 compares its new runs with experiment 1's
    ConComm (`same_as`), trained before the change."""
    import report

    experiments = reproduce.load_experiments()
    budget = reproduce.load_budget("smoke")
    by_name = {e["name"]: n for n, e in experiments.items()}
    chosen = {
        by_name[name]: experiments[by_name[name]] for name in ("convergence", "lagrangian", "constraints_procedural")
    }
    trials = reproduce.plan_trials(chosen, budget, tmp_path, Path("."))
    for t in trials:
        commit = "old" if t["id"].startswith("convergence/") else "new"
        Path(t["out"]).mkdir(parents=True)
        (Path(t["out"]) / "timing.json").write_text(json.dumps({"sittings": [{"commit": commit}]}))
    monkeypatch.setattr(report, "code_differs", lambda commits, paths=(): set(commits) == {"new", "old"})
    assert report.experiments_of_mixed_code(tmp_path, chosen, experiments, budget) == [
        f"{by_name['lagrangian']} (lagrangian)"
    ]
    (line,) = [x for x in report.campaign_lines(tmp_path, trials, chosen, experiments, budget) if "**Code:**" in x]
    assert "not from one code.** Experiments 11 (lagrangian) hold runs of more than one code" in line
    # Rerunning experiment 1's ConComm too moves the mix into experiment 1.
    for t in trials:
        if t["id"].startswith("convergence/concomm/"):
            (Path(t["out"]) / "timing.json").write_text(json.dumps({"sittings": [{"commit": "new"}]}))
    assert report.experiments_of_mixed_code(tmp_path, chosen, experiments, budget) == [
        f"{by_name['convergence']} (convergence)"
    ]
    # Experiment 12 reads no other experiment's runs: two codes in the campaign, one in each experiment.
    apart = {n: e for n, e in chosen.items() if e["name"] != "lagrangian"}
    for t in trials:
        if t["id"].startswith("convergence/"):
            (Path(t["out"]) / "timing.json").write_text(json.dumps({"sittings": [{"commit": "old"}]}))
    kept = reproduce.plan_trials(apart, budget, tmp_path, Path("."))
    assert report.experiments_of_mixed_code(tmp_path, apart, experiments, budget) == []
    (line,) = [x for x in report.campaign_lines(tmp_path, kept, apart, experiments, budget) if "**Code:**" in x]
    assert "not from one code.** Within each experiment" in line and "every comparison below is within one code" in line


def test_a_commit_checked_equivalent_to_a_later_one_is_one_code_with_every_commit_of_the_later_s_code(monkeypatch):
    """Regression: the report joined the commits of a recorded check, then
    compared each group by its smallest hash, so an older commit checked
    against HEAD ("a" to "c") was compared with a sitting at HEAD's code but
    another commit ("b") by the older one's code, and the native runs of the
    campaign read "not from one code" after every check passed."""
    import report

    code = {"a": 1, "b": 2, "c": 2, "d": 3}  # the native code at each commit
    monkeypatch.setattr(report, "code_differs", lambda commits, paths=(): len({code[c] for c in commits}) > 1)
    check = [{"kind": "native", "from": "a", "to": "c"}]
    assert report.kind_differs("native", {"a", "b", "c"}, check) is False
    assert report.kind_differs("native", {"a", "b", "c"}) is True, "without the check, two codes"
    assert report.kind_differs("native", {"a", "b", "c", "d"}, check) is True, "d's code was never checked"
    assert report.kind_differs("reference", {"a", "b", "c"}, check) is True, "a check holds for its own kind"


def test_a_check_whose_later_commit_trained_no_run_still_joins_the_commits_of_that_code(monkeypatch):
    """Regression: a check names the HEAD it ran at ("c"); once the runs
    trained there were trained again at a later commit of the same code
    ("e"), no run's commit was "c", the check joined nothing, and the
    campaign's native runs read "not from one code" (experiments 11 and 12
    trained again after verify_code at 24e3fae)."""
    import report

    code = {"a": 1, "c": 2, "e": 2, "f": 3, "x": 4}
    monkeypatch.setattr(
        report,
        "code_differs",
        lambda commits, paths=(): None if "x" in commits else len({code[c] for c in commits}) > 1,
    )
    check = [{"kind": "native", "from": "a", "to": "c"}]
    assert report.kind_differs("native", {"a", "e"}, check) is False
    assert report.kind_differs("native", {"a", "e"}) is True, "without the check, two codes"
    assert report.kind_differs("native", {"a", "e", "f"}, check) is True, "f's code was never checked"
    # A check's commit this clone cannot read says nothing, and does not make the runs' code unknown.
    unreadable = check + [{"kind": "native", "from": "a", "to": "x"}]
    assert report.kind_differs("native", {"a", "e"}, unreadable) is False


def test_a_finished_run_of_other_settings_than_its_experiment_names_stops_the_driver(tmp_path, capsys):
    """Regression guard: a finished run is skipped, so after an edit of an
    experiment's `set` its old runs would have stood in the report for the
    new ones (the Lagrangian rows of experiments 11 and 12, rerun with the
    multiplier's execution signal)."""
    from campaign import settings_mismatch

    run = tmp_path / "lagrangian" / "concomm-d-0.003" / "0"
    run.mkdir(parents=True)
    (run / "config.toml").write_text("lagrangian = true\ncost_limit = 0.001\nreplay_capacity = 600000\n[world]\n")
    (run / "summary.json").write_text('{"steps": 50000}')
    argv = ["--budget", "full", "--experiments", "11", "--results", str(tmp_path)]
    assert reproduce.main(argv) == 2
    err = capsys.readouterr().err
    assert "1 run folders hold runs trained with other settings" in err
    assert f"{run}: cost_limit: trained 0.001, now 0.003" in err
    assert reproduce.main([*argv, "--status"]) == 0
    assert "cost_limit: trained 0.001, now 0.003" in capsys.readouterr().out
    # The settings it names, as the run recorded them: no mismatch.
    signal = 'multiplier_signal = "execution"\nmultiplier_init = 40.0\ncost_aim = 0.6\n'
    signal += f'constraint_seeds = {list(range(2000, 2010))}\nmultiplier_window = 10\ndeploy = "last-within-aim"\n'
    (run / "config.toml").write_text(
        f"lagrangian = true\ncost_limit = 0.003\n{signal}replay_capacity = 600000\n[world]\n"
    )
    (trial,) = [
        t
        for t in reproduce.plan_trials(reproduce.load_experiments(), reproduce.load_budget("full"), tmp_path, Path("."))
        if Path(t["out"]) == run
    ]
    assert settings_mismatch(trial) == []
    # A key the run's config lacks predates it; a library's settings are read from its comments.
    (run / "config.toml").write_text(f"cost_limit = 0.003\n{signal}replay_capacity = 600000\n")
    assert settings_mismatch(trial) == ["lagrangian: trained without it, now True"]
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "config.toml").write_text('algo = "benchmarl-mappo"\n# mappo.lr = 0.0001\n# mappo.epochs = 2\n')
    assert settings_mismatch({"kind": "external", "out": str(lib), "hp": {"lr": 1e-4, "epochs": 2}}) == []
    assert settings_mismatch({"kind": "external", "out": str(lib), "hp": {"lr": 1e-3}}) == [
        "lr: trained 0.0001, now 0.001"
    ]


def test_a_run_trained_again_at_head_that_matches_is_recorded_and_joins_its_commit_to_heads(smoke, tmp_path):
    """scripts/verify_code.py on the smoke sweep's experiment 1, its runs made
    to look older: they train again the same, and the report then counts the
    two commits as one code."""
    import report
    import verify_code

    copy = copy_of(smoke, tmp_path)
    old = "0" * 40  # a commit this clone lacks: whether its code differs is unknown
    for timing in copy.glob("convergence/*/*/timing.json"):
        record = json.loads(timing.read_text())
        for sitting in record["sittings"]:
            sitting["commit"] = old
        timing.write_text(json.dumps(record))
    argv = ["--results", str(copy), "--budget", "smoke", "--steps", "400"]  # 2 of its 3 evaluations
    assert verify_code.main([*argv, "--kinds", "native"]) == 0
    (check,) = json.loads((copy / "equivalent.json").read_text())["checks"]
    head = reproduce.git_commit(paths=reproduce.CODE_OF_KIND["native"])
    assert check["kind"] == "native" and check["from"] == old and check["to"] == head and check["steps"] == 400
    assert {"convergence/concomm/0", "convergence/ddpg/0"} <= set(check["runs"])
    by_kind = {"native": {old, head}}
    assert "whether their code differs is unknown" in report.code_warning(by_kind)
    line = report.code_warning(by_kind, report.read_equivalent(copy))
    assert "is the same at all of them, or, where the code changed, gives the same runs: native" in line
    # A run whose recorded numbers no longer come out is named, and nothing is recorded.
    metrics = copy / "convergence" / "ddpg" / "0" / "metrics.csv"
    rows = metrics.read_text().splitlines()
    cells = rows[1].split(",")
    cells[4] = "123.0"  # avg_reward at step 200
    metrics.write_text("\n".join([rows[0], ",".join(cells), *rows[2:]]) + "\n")
    (copy / "equivalent.json").unlink()
    assert verify_code.main([*argv, "--kinds", "native"]) == 1
    assert not (copy / "equivalent.json").exists()


def test_a_run_that_evaluates_later_than_the_check_s_length_is_trained_again_to_its_first_evaluation():
    """Regression: experiment 9's native runs evaluate every 5,000 steps, and
    trained again for the default 4,000 they had no step to compare."""
    from verify_code import steps_again

    every_5000 = [{"step": "5000"}, {"step": "10000"}]
    assert steps_again(every_5000, 4000, 100_000) == 5000
    assert steps_again(every_5000, 12_000, 100_000) == 12_000
    assert steps_again([{"step": "200"}, {"step": "400"}], 4000, 100_000) == 4000
    assert steps_again(every_5000, 4000, 3000) == 3000, "never past the run's own length"


def test_two_metrics_files_are_the_same_only_value_for_value_over_the_new_ones_rows():
    from verify_code import same_rows, same_summary

    old = [{"step": "200", "avg_reward": "1.5", "wall_time_s": "3.0"}, {"step": "400", "avg_reward": "2.0"}]
    assert same_rows(old, [{"step": "200", "avg_reward": "1.5", "wall_time_s": "9.9", "train_cost": "0.1"}]) == []
    assert same_rows(old, [{"step": "200", "avg_reward": "1.50000001"}]) == [
        "step 200, avg_reward: recorded 1.5, again 1.50000001"
    ]
    # The shorter run's last evaluation (step 300) falls between the recorded ones.
    assert same_rows(old, [{"step": "200", "avg_reward": "1.5"}, {"step": "300", "avg_reward": "7.0"}]) == []
    assert same_rows(old, []) == ["no evaluation step in common with the recorded run"]
    assert same_rows(old, [{"step": "300", "avg_reward": "7.0"}]) == [
        "no evaluation step in common with the recorded run"
    ]
    assert same_summary({"a": 1.0, "q": math.nan}, {"a": 1.0, "q": math.nan, "new": 2}) == []
    assert same_summary({"a": 1.0}, {"a": 1.1}) == ["a: recorded 1.0, again 1.1"]
