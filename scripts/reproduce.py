"""Reproduce the paper's evaluation (and our additions) on Ray Tune.

    scripts/reproduce --budget smoke|quick|paper [--experiments 1,4,...]
                      [--address HOST:PORT|auto] [--storage PATH]
                      [--results results] [--num-cpus N] [--report-only]

Every experiment is a TOML file in ``experiments/`` (its number is the
file's prefix); ``experiments/budgets.toml`` fixes the steps and seeds of
each budget. Each training run (native ``concomm train``, MADDPG, MAPPO, the
greedy and random reference fleets) is one Tune trial using 1 CPU:

* a native run is a trial that starts the ``concomm`` binary and reports
  every new ``metrics.csv`` row to Tune as it appears;
* a baseline is a trial that trains in-process and reports each row;
* a reference fleet is a trial that runs ``concomm reference``.

By default ``ray.init()`` starts a local cluster (``--num-cpus`` caps it);
``--address`` runs the same sweep on an existing Ray cluster, where
``--results`` and ``--storage`` must then be paths every node shares.
Run folders go to ``RESULTS/<experiment>/<variant>/<seed>/`` (the
learners' own run-folder schema, docs/metrics.md). An interrupted sweep
resumes: finished runs (``summary.json`` present) are skipped, a native run
with a checkpoint continues from it (``--resume``); a failed trial is
retried once and then reported, never dropped. After the runs, the extra
evaluations (heat map, message ablation, re-priced penalty) run, and
``scripts/report.py`` writes ``RESULTS/REPORT.md`` and its figures from the
run folders' files alone.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = ROOT / "experiments"
KINDS = ("native", "baseline", "reference")


# ---------------------------------------------------------------- the plan


def load_experiments(folder: Path = EXPERIMENTS) -> dict[int, dict]:
    """Every ``N_name.toml`` in ``folder``, keyed by N, validated."""
    experiments = {}
    for path in sorted(folder.glob("[0-9]*_*.toml")):
        number = int(path.name.split("_", 1)[0])
        with path.open("rb") as f:
            exp = tomllib.load(f)
        exp["number"], exp["file"] = number, path.name
        for key in ("name", "title", "claim"):
            if not isinstance(exp.get(key), str):
                raise ValueError(f"{path}: `{key}` must be a string")
        for v in exp.get("variants", []):
            if v.get("kind") not in KINDS:
                raise ValueError(
                    f"{path}: variant {v.get('name')!r} has kind {v.get('kind')!r}; expected one of {KINDS}"
                )
            for key in ("name", "label", "algo"):
                if not isinstance(v.get(key), str):
                    raise ValueError(f"{path}: every variant needs a string `{key}`")
        if exp.get("variants") and not {"scenario", "map"} <= set(exp):
            raise ValueError(f"{path}: an experiment with variants needs `scenario` and `map`")
        experiments[number] = exp
    by_name = {e["name"]: e for e in experiments.values()}
    for exp in experiments.values():
        source = exp.get("from")
        if source is not None and source not in by_name:
            raise ValueError(f"{exp['file']}: `from = {source!r}` names no experiment")
        for v in exp.get("variants", []):
            if "same_as" in v:
                other, _, name = v["same_as"].partition("/")
                names = [w["name"] for w in by_name.get(other, {}).get("variants", [])]
                if name not in names:
                    raise ValueError(
                        f"{exp['file']}: variant {v['name']!r} has same_as {v['same_as']!r}, which names no variant"
                    )
    return experiments


def run_folder(results: Path, exp: dict, variant: dict) -> Path:
    """Where a variant's seeds live: its own folder, or the one it is `same_as`
    (a run that another experiment already trains with the same config)."""
    if "same_as" in variant:
        return results / variant["same_as"]
    return results / exp["name"] / variant["name"]


def load_budget(name: str, folder: Path = EXPERIMENTS) -> dict:
    with (folder / "budgets.toml").open("rb") as f:
        budgets = tomllib.load(f)
    if name not in budgets:
        raise ValueError(f"--budget {name!r}: expected one of {sorted(budgets)}")
    budget = dict(budgets[name], name=name)
    for key in ("seeds", "steps", "scale_steps", "max_eval_steps"):
        if key not in budget:
            raise ValueError(f"budget {name!r} lacks `{key}`")
    return budget


def select(experiments: dict[int, dict], wanted: list[int] | None) -> dict[int, dict]:
    """The chosen experiments plus every experiment they take runs `from`."""
    if wanted is None:
        return dict(experiments)
    unknown = sorted(set(wanted) - set(experiments))
    if unknown:
        raise ValueError(f"--experiments: no experiment {unknown[0]}; expected some of {sorted(experiments)}")
    chosen = {n: experiments[n] for n in wanted}
    by_name = {e["name"]: n for n, e in experiments.items()}
    for exp in list(chosen.values()):
        sources = [exp.get("from")] + [ev.get("from") for ev in exp.get("evals", [])]
        sources += [v["same_as"].split("/")[0] for v in exp.get("variants", []) if "same_as" in v]
        for source in filter(None, sources):
            chosen.setdefault(by_name[source], experiments[by_name[source]])
    return dict(sorted(chosen.items()))


def toml_literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def flatten(prefix: str, tree: dict) -> list[str]:
    """``{"comm": {"range": 4.0}}`` -> ``["world.comm.range=4.0"]``."""
    out = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out += flatten(f"{prefix}{key}.", value)
        else:
            out.append(f"{prefix}{key}={toml_literal(value)}")
    return out


def load_tuned(path: Path | None) -> dict[str, dict]:
    """Per algorithm, the settings `scripts/tune` chose (`[algo.settings]` of
    its output file), or nothing without a file."""
    if path is None:
        return {}
    with Path(path).open("rb") as f:
        tree = tomllib.load(f)
    return {algo: dict(entry.get("settings", {})) for algo, entry in tree.get("algo", {}).items()}


def plan_trials(
    experiments: dict[int, dict], budget: dict, results: Path, data_dir: Path, tuned: dict[str, dict] | None = None
) -> list[dict]:
    """One dict per training run: everything its trial needs, JSON-able.
    `tuned` settings apply under the variant's own `set`/`hp` (a variant that
    sets a field keeps its value)."""
    tuned = tuned or {}
    trials = []
    for exp in experiments.values():
        for v in exp.get("variants", []):
            if "same_as" in v:
                continue  # trained once, by the experiment it names
            steps = budget["scale_steps"] if exp["scenario"] == "scale" else budget["steps"]
            for seed in budget["seeds"]:
                trials.append(
                    {
                        "id": f"{exp['name']}/{v['name']}/{seed}",
                        "kind": v["kind"],
                        "algo": v["algo"],
                        "seed": seed,
                        "steps": steps,
                        "scenario": exp["scenario"],
                        "map": exp["map"],
                        "data_dir": str(data_dir),
                        "native_set": list(budget.get("native_set", []))
                        + (flatten("", tuned.get(v["algo"], {})) if v["kind"] == "native" else [])
                        + list(v.get("set", [])),
                        "world": v.get("world", {}),
                        "hp": {
                            **budget.get("baseline_hp", {}).get(v["algo"], {}),
                            **(tuned.get(v["algo"], {}) if v["kind"] == "baseline" else {}),
                            **v.get("hp", {}),
                        },
                        "out": str(results / exp["name"] / v["name"] / str(seed)),
                    }
                )
    return trials


def is_complete(trial: dict) -> bool:
    """A run is complete when its summary.json says it reached its steps."""
    path = Path(trial["out"]) / "summary.json"
    if not path.exists():
        return False
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return trial["kind"] == "reference" or summary.get("steps", 0) >= trial["steps"]


# ------------------------------------------------------------- the trials


def metrics_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in rows]


def concomm_binary() -> str:
    return os.environ.get("CONCOMM_BIN", str(ROOT / "target" / "release" / "concomm"))


def native_world_args(trial: dict) -> list[str]:
    args = ["--scenario", trial["scenario"], "--map", trial["map"]]
    for item in trial["native_set"] + flatten("world.", trial["world"]):
        args += ["--set", item]
    return args


def run_native(trial: dict, report) -> None:
    """``concomm train`` as a child process; each new metrics row goes to Tune."""
    out = Path(trial["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, CONCOMM_DATA_DIR=trial["data_dir"])
    if (out / "checkpoint.safetensors").exists():
        cmd = [concomm_binary(), "train", "--resume", str(out), "--steps", str(trial["steps"]), "--quiet"]
    else:
        cmd = [concomm_binary(), "train", "--algo", trial["algo"], "--seed", str(trial["seed"])]
        cmd += ["--steps", str(trial["steps"]), "--out", str(out), "--quiet", "--overwrite", "--set", "threads=1"]
        cmd += native_world_args(trial)
    log = out.parent / f"{out.name}.log"
    sent = 0
    with log.open("a") as log_file:
        log_file.write(f"$ {' '.join(cmd)}\n")
        log_file.flush()
        child = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env)
        while True:
            done = child.poll() is not None
            rows = metrics_rows(out / "metrics.csv")
            for row in rows[sent:]:
                report(row)
            sent = max(sent, len(rows))
            if done:
                break
            time.sleep(1.0)
    if child.returncode != 0:
        tail = log.read_text().splitlines()[-5:]
        raise RuntimeError(f"{trial['id']}: concomm exited with {child.returncode}; log {log}:\n" + "\n".join(tail))


def run_baseline(trial: dict, report) -> None:
    """MADDPG or MAPPO in this process; each new metrics row goes to Tune."""
    import mobile_sensing as ms
    from concomm_baselines import MADDPG, MAPPO

    cls = {"maddpg": MADDPG, "mappo": MAPPO}[trial["algo"]]
    world = json.loads(json.dumps(trial["world"]))
    if trial["map"] == "vienna":
        world.setdefault("map", {}).update(
            source="street_graph", path=str(Path(trial["data_dir"]) / "vienna_street_edges.csv")
        )
    elif trial["map"] != "procedural":
        raise ValueError(f"{trial['id']}: baselines take map `vienna` or `procedural`, not {trial['map']!r}")
    env = ms.VectorEnv(8, trial["scenario"], config=world)
    model = cls(env, seed=trial["seed"], **trial["hp"])
    sent = [0]

    def forward_rows(_locals, _globals) -> bool:
        for row in model.rows[sent[0] :]:
            report({k: float(v) for k, v in row.items()})
        sent[0] = len(model.rows)
        return True

    model.learn(trial["steps"], callback=forward_rows, progress_bar=False, out=trial["out"])
    forward_rows(None, None)


def run_reference(trial: dict, report) -> None:
    """``concomm reference``: its result is the run's summary.json."""
    out = Path(trial["out"])
    cmd = [concomm_binary(), "reference", "--fleet", trial["algo"], "--json", "--set", "threads=1"]
    cmd += native_world_args(trial)
    done = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CONCOMM_DATA_DIR=trial["data_dir"]))
    if done.returncode != 0:
        raise RuntimeError(f"{trial['id']}: concomm reference failed: {done.stderr.strip()}")
    summary = json.loads(done.stdout.splitlines()[-1])
    summary.update(steps=0, seed=trial["seed"])
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(out / "summary.json", json.dumps(summary, indent=2))
    report({"avg_reward": summary["avg_reward_per_vehicle_step"], "step": 0.0})


def write_atomically(path: Path, text: str) -> None:
    """The baselines' atomic write (temp file in the folder, fsync, rename), for text."""
    from concomm_baselines.common import write_atomically as write_bytes

    write_bytes(Path(path), text.encode())


RUNNERS = {"native": run_native, "baseline": run_baseline, "reference": run_reference}


def trial_main(config: dict) -> None:
    """The Tune trainable: one run, its rows reported as they appear."""
    from ray import tune

    trial = config["trial"]
    if is_complete(trial):
        for row in metrics_rows(Path(trial["out"]) / "metrics.csv") or [{"step": 0.0}]:
            tune.report(row)
        return
    RUNNERS[trial["kind"]](trial, tune.report)


# ------------------------------------------------------- extra evaluations


def plan_evals(experiments: dict[int, dict], all_experiments: dict[int, dict], budget: dict, results: Path):
    """``concomm eval`` calls on finished native runs, one per (eval, seed)."""
    by_name = {e["name"]: e for e in all_experiments.values()}
    calls = []
    for exp in experiments.values():
        for ev in exp.get("evals", []):
            source = by_name[ev.get("from", exp.get("from", exp["name"]))]
            natives = [v for v in source.get("variants", []) if v["kind"] == "native"]
            variants = natives if ev["variant"] == "*" else [v for v in natives if v["name"] == ev["variant"]]
            for variant in variants:
                for seed in budget["seeds"]:
                    run = run_folder(results, source, variant) / str(seed)
                    out = results / exp["name"] / variant["name"] / str(seed)
                    args = ["--json"]
                    if "steps" in ev:
                        args += ["--steps", str(min(ev["steps"], budget["max_eval_steps"]))]
                    if "episodes" in ev:
                        args += ["--episodes", str(ev["episodes"])]
                    if "messages" in ev:
                        args += ["--messages", ev["messages"]]
                    if "penalty" in ev:
                        args += ["--penalty", str(ev["penalty"])]
                    if ev.get("heatmap"):
                        args += ["--heatmap", str(out / "visits.csv")]
                    calls.append({"run": run, "out": out, "args": args})
    return calls


def run_evals(calls: list[dict], data_dir: Path) -> list[str]:
    failures = []
    for call in calls:
        target = call["out"] / "eval.jsonl"
        checkpoint = call["run"] / "checkpoint.safetensors"
        if not checkpoint.exists():
            failures.append(f"{call['out']}: no checkpoint in {call['run']} (its training run failed?)")
            continue
        if target.exists() and target.stat().st_mtime >= checkpoint.stat().st_mtime:
            continue  # done after the run's last checkpoint: nothing new to evaluate
        call["out"].mkdir(parents=True, exist_ok=True)
        cmd = [concomm_binary(), "eval", "--checkpoint", str(checkpoint), *call["args"]]
        done = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, CONCOMM_DATA_DIR=str(data_dir)))
        if done.returncode != 0:
            failures.append(f"{call['out']}: {' '.join(cmd)} failed: {done.stderr.strip()}")
            continue
        write_atomically(target, done.stdout)
    return failures


# ------------------------------------------------------------------ driver


def parse_args(argv: list[str] | None):
    p = argparse.ArgumentParser(
        prog="scripts/reproduce", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--budget", default="quick", help="smoke, quick or paper (experiments/budgets.toml); default quick")
    p.add_argument("--experiments", default=None, help="comma-separated numbers, e.g. 1,4 (default: all)")
    p.add_argument("--results", default="results", help="folder of the run folders and REPORT.md (default results)")
    p.add_argument("--address", default=None, help="an existing Ray cluster: HOST:PORT or auto (default: start one)")
    p.add_argument("--storage", default=None, help="Tune's own state (default RESULTS/_tune)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray cluster (default: all)")
    p.add_argument("--data-dir", default=None, help="folder of vienna_street_edges.csv (default ../shared/data)")
    p.add_argument("--report-only", action="store_true", help="only rewrite REPORT.md and the figures")
    p.add_argument(
        "--tuned",
        default=None,
        help="settings chosen by scripts/tune (e.g. experiments/tuned.toml); default: each learner's defaults. "
        "Use a fresh --results: finished runs of another setting would be skipped",
    )
    a = p.parse_args(argv)
    if a.experiments is not None:
        try:
            a.experiments = [int(x) for x in a.experiments.split(",") if x.strip()]
        except ValueError:
            p.error(f"--experiments {a.experiments!r}: expected comma-separated numbers such as 1,4")
    if a.num_cpus is not None and a.num_cpus < 1:
        p.error(f"--num-cpus {a.num_cpus}: expected at least 1")
    return a


def run_sweep(trials: list[dict], name: str, address: str | None, num_cpus: int | None, storage: str) -> list[str]:
    """All trials on Ray Tune (one CPU each); returns the ids of the trials
    that failed twice (each is retried once)."""
    # No usage reports from a research sweep (and none possible offline).
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray
    from ray import tune

    ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False)
    if "://" not in storage:
        storage = str(Path(storage).resolve())
    tuner = tune.Tuner(
        tune.with_resources(trial_main, {"cpu": 1}),
        param_space={"trial": tune.grid_search(trials)},
        tune_config=tune.TuneConfig(
            trial_name_creator=lambda t: t.config["trial"]["id"].replace("/", "-"),
            trial_dirname_creator=lambda t: t.config["trial"]["id"].replace("/", "-"),
        ),
        run_config=tune.RunConfig(
            name=name,
            storage_path=storage,
            failure_config=tune.FailureConfig(max_failures=1),
            verbose=1,
        ),
    )
    grid = tuner.fit()
    failed = []
    for result in grid:
        if result.error is not None:
            failed.append(f"{result.config['trial']['id']}: {str(result.error).strip().splitlines()[-1]}")
    ray.shutdown()
    return failed


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        all_experiments = load_experiments()
        budget = load_budget(a.budget)
        experiments = select(all_experiments, a.experiments)
    except (ValueError, OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = Path(a.results).resolve()
    data_dir = Path(a.data_dir or os.environ.get("CONCOMM_DATA_DIR") or ROOT.parent / "shared" / "data").resolve()
    try:
        tuned = load_tuned(a.tuned)
    except (OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: --tuned {a.tuned}: {err}", file=sys.stderr)
        return 2
    trials = plan_trials(experiments, budget, results, data_dir, tuned)
    if any(t["map"] == "vienna" for t in trials) and not (data_dir / "vienna_street_edges.csv").exists():
        print(f"error: {data_dir / 'vienna_street_edges.csv'} not found (give --data-dir)", file=sys.stderr)
        return 2
    failed: list[str] = []
    if not a.report_only:
        todo = [t for t in trials if not is_complete(t)]
        names = ", ".join(f"{n} {e['name']}" for n, e in experiments.items())
        print(f"budget {a.budget}: experiments {names}")
        print(f"{len(trials)} runs, {len(trials) - len(todo)} already complete (skipped), {len(todo)} to run")
        if todo:
            storage = a.storage or str(results / "_tune")
            failed = run_sweep(todo, f"reproduce-{a.budget}", a.address, a.num_cpus, storage)
        failed += run_evals(plan_evals(experiments, all_experiments, budget, results), data_dir)
    from report import write_report

    report_path = write_report(results, experiments, all_experiments, dict(budget, tuned=a.tuned), failed)
    print(f"report: {report_path}")
    for line in failed:
        print(f"FAILED {line}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
