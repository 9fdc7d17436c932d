"""Fair tuning on Ray Tune: the same search budget for every algorithm.

    scripts/tune --budget smoke|quick|full|paper [--algos concomm,ddpg,...]
                 [--out experiments/tuned.toml] [--results results/tune]
                 [--address HOST:PORT|auto] [--num-cpus N]

Every algorithm gets the same number of trials (the budget's
``tune_trials``), drawn with one fixed seed from a grid of the same size
over its comparable hyperparameters (``experiments/tune.toml``), each
trained for the same env steps (``tune_steps``) on the same tuning seeds,
on the Vienna street graph (``paper`` scenario). Tuning seeds and the
scoring evaluation seeds are apart from the experiments' training and
evaluation seeds. The score of a setting is the mean execution-phase
average reward over its last evaluations, averaged over the tuning seeds;
the best setting per algorithm goes to ``--out``, with every trial's score,
and ``scripts/reproduce --tuned FILE`` trains with it. Each tuning run is a
Tune trial like those of ``scripts/reproduce`` (same runners, same resume:
finished runs are skipped).
"""

from __future__ import annotations

import argparse
import itertools
import os
import random
import statistics
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import campaign  # noqa: E402
import reproduce  # noqa: E402

ROOT = campaign.ROOT
KIND = {
    "concomm": "native",
    "concomm-nomi": "native",
    "ddpg": "native",
    "maddpg": "baseline",
    "mappo": "baseline",
    **{library: "external" for library in campaign.LIBRARIES},
}


def load_space(path: Path = campaign.EXPERIMENTS / "tune.toml") -> dict:
    with path.open("rb") as f:
        space = tomllib.load(f)
    sizes = {}
    for algo, dims in space["space"].items():
        if algo not in KIND:
            raise ValueError(f"{path}: unknown algorithm {algo!r}; expected one of {sorted(KIND)}")
        sizes[algo] = 1
        for d in dims:
            sizes[algo] *= len(d["values"])
    if len(set(sizes.values())) != 1:
        raise ValueError(f"{path}: search spaces differ in size {sizes}: the comparison would not be fair")
    return space


def grid(dims: list[dict]) -> list[dict]:
    """Every point of the grid: one value per entry, tied keys together."""
    points = []
    for combo in itertools.product(*(d["values"] for d in dims)):
        point = {}
        for d, value in zip(dims, combo, strict=True):
            for key in d["keys"]:
                point[key] = value
        points.append(point)
    return points


def draw(points: list[dict], k: int, seed: int = 0) -> list[dict]:
    """`k` distinct points, the same draw for every algorithm of one grid size."""
    order = list(range(len(points)))
    random.Random(seed).shuffle(order)
    return [points[i] for i in order[: min(k, len(points))]]


def plan(space: dict, budget: dict, algos: list[str], results: Path, data_dir: Path) -> list[dict]:
    trials = []
    exp = {"scenario": "paper", "map": "vienna"}
    for algo in algos:
        variant = {"kind": KIND[algo], "algo": algo}
        for t, point in enumerate(draw(grid(space["space"][algo]), budget["tune_trials"])):
            for seed in space["tuning_seeds"]:
                # The scoring seeds: a config key of the native learners and the
                # baselines, a command-line flag of the external libraries.
                evals = {} if KIND[algo] == "external" else {"eval_seeds": list(space["eval_seeds"])}
                trial = campaign.make_trial(
                    f"tune/{algo}/trial-{t}/{seed}",
                    variant,
                    seed=seed,
                    steps=budget["tune_steps"]
                    if KIND[algo] != "external"
                    else budget.get("tune_library_steps", budget["tune_steps"]),
                    exp=exp,
                    budget=budget,
                    data_dir=data_dir,
                    out=results / algo / f"trial-{t}" / str(seed),
                    settings={**point, **evals},
                )
                trial["eval"]["eval_seeds"] = list(space["eval_seeds"])
                trial["point"] = point
                trials.append(trial)
    return trials


def score(trial: dict, last: int) -> float:
    rows = campaign.metrics_rows(Path(trial["out"]) / "metrics.csv")[-last:]
    return statistics.fmean(r["avg_reward"] for r in rows) if rows else float("nan")


def write_choice(path: Path, trials: list[dict], space: dict, budget: dict) -> dict:
    by_setting: dict[tuple[str, str], list[float]] = {}
    points: dict[tuple[str, str], dict] = {}
    for t in trials:
        key = (t["algo"], t["id"].split("/")[2])
        by_setting.setdefault(key, []).append(score(t, space["last_evals"]))
        points[key] = t["point"]
    lines = [
        f"# Written by `scripts/tune --budget {budget['name']}`: {budget['tune_trials']} trials per algorithm,",
        f"# {budget['tune_steps']} env steps each on tuning seeds {space['tuning_seeds']}, scored on eval seeds",
        f"# {space['eval_seeds']} (mean average reward over the last {space['last_evals']} evaluations).",
        *(
            [f"# External libraries: {budget['tune_library_steps']} env steps each."]
            if "tune_library_steps" in budget
            else []
        ),
        "# `scripts/reproduce --tuned THIS_FILE` trains with [algo.X.settings].",
        "",
    ]
    chosen = {}
    for algo in dict.fromkeys(t["algo"] for t in trials):
        runs = [t for t in trials if t["algo"] == algo]
        done = sum(campaign.is_complete(t) for t in runs)
        if done < len(runs):
            # Regression: an interrupted tuning chose from the settings that had finished.
            lines += [f"# {algo}: not chosen, {done} of {len(runs)} tuning runs complete", ""]
            continue
        settings = {k: v for k, v in by_setting.items() if k[0] == algo}
        means = {k: statistics.fmean(v) for k, v in settings.items() if all(x == x for x in v)}
        if not means:
            continue
        best = max(means, key=means.get)
        chosen[algo] = points[best]
        lines.append(f"[algo.{algo}]")
        lines.append(f"score = {means[best]:.4f}")
        lines.append(f"settings = {{ {', '.join(f'{k} = {v!r}' for k, v in points[best].items())} }}")
        for k in sorted(settings, key=lambda k: -means.get(k, float("-inf"))):
            scores = ", ".join(f"{x:.2f}" for x in settings[k])
            lines.append(f"# {k[1]}: {points[k]} -> {means.get(k, float('nan')):.2f} (seeds: {scores})")
        lines.append("")
    path.parent.mkdir(parents=True, exist_ok=True)
    campaign.write_atomically(path, "\n".join(lines))
    return chosen


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="scripts/tune", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--budget", default="quick", help="smoke, quick, full or paper (experiments/budgets.toml); default quick"
    )
    p.add_argument("--algos", default=",".join(KIND), help=f"comma-separated, default {','.join(KIND)}")
    p.add_argument("--out", default="experiments/tuned.toml", help="where the chosen settings go")
    p.add_argument("--results", default="results/tune", help="folder of the tuning runs")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start one)")
    p.add_argument("--storage", default=None, help="Tune's own state (default RESULTS/_tune)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray cluster (default: all)")
    p.add_argument("--data-dir", default=None, help="folder of vienna_street_edges.csv (default ../shared/data)")
    a = p.parse_args(argv)
    algos = [x.strip() for x in a.algos.split(",") if x.strip()]
    try:
        unknown = [x for x in algos if x not in KIND]
        if unknown:
            raise ValueError(f"--algos: unknown {unknown[0]!r}; expected some of {sorted(KIND)}")
        space = load_space()
        budget = campaign.load_budget(a.budget)
    except (ValueError, OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = Path(a.results).resolve()
    data_dir = Path(a.data_dir or os.environ.get("CONCOMM_DATA_DIR") or ROOT.parent / "shared" / "data").resolve()
    trials = plan(space, budget, algos, results, data_dir)
    stale = campaign.stale_runs(trials)
    if stale:
        lines = "\n".join(f"  {t}: {'; '.join(found)}" for t, found in stale.items())
        print(
            f"error: {len(stale)} tuning runs in {results} trained with other settings than the search space now "
            f"gives them (delete them to train them again, or give a fresh --results):\n{lines}",
            file=sys.stderr,
        )
        return 2
    todo = [t for t in trials if not campaign.is_complete(t)]
    print(f"tuning {', '.join(algos)}: {budget['tune_trials']} settings x {len(space['tuning_seeds'])} seeds each")
    print(f"{len(trials)} runs, {len(trials) - len(todo)} already complete (skipped), {len(todo)} to run")
    failed = []
    if todo:
        reproduce.stamp_commits(todo)
        storage = a.storage or str(results / "_tune")
        failed = reproduce.run_sweep(todo, f"tune-{a.budget}", a.address, a.num_cpus, storage)
    chosen = write_choice(Path(a.out), trials, space, budget)
    for algo, settings in chosen.items():
        print(f"{algo}: {settings}")
    print(f"chosen settings: {a.out}")
    for line in failed:
        print(f"FAILED {line}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
