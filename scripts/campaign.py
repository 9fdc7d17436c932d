"""The campaign's plan and its run folders' files, read by both the driver
(scripts/reproduce.py, which runs the trials) and the report
(scripts/report.py, which reads what they wrote): the experiments and
budgets, the trials they plan and where each writes, and what a run folder
says about its progress (metrics rows, sittings, completion). Neither of
the two imports the other for these.
"""

from __future__ import annotations

import ast
import csv
import json
import re
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = ROOT / "experiments"
KINDS = ("native", "baseline", "external", "reference")
#: The external libraries' trainers (``concomm_integrations.<name>``).
LIBRARIES = ("sb3", "torchrl", "rllib", "agilerl", "benchmarl", "tianshou")
#: Threads for every Python trainer of a trial: one trial, one CPU (the
#: SB3 integration runs 24 x slower on two busy cores with torch's default).
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
#: What a run computes with: a change anywhere else (docs, experiments'
#: texts, the report) leaves runs of two commits comparable.
TRAINING_CODE = ("env-core", "learners", "py-env", "baselines-py", "integrations-py", "Cargo.toml", "Cargo.lock")
#: The part of ``TRAINING_CODE`` each kind of run computes with: a fix to one
#: library's integration changes no native run. Native runs and the reference
#: fleets train and evaluate through the `concomm` binary (the map oracle
#: through the Python env); the Python trainers through the env's extension.
CODE_OF_KIND = {
    "native": ("env-core", "learners", "Cargo.toml", "Cargo.lock"),
    "baseline": ("env-core", "py-env", "baselines-py", "Cargo.toml", "Cargo.lock"),
    "external": ("env-core", "py-env", "integrations-py", "Cargo.toml", "Cargo.lock"),
    "reference": ("env-core", "learners", "py-env", "Cargo.toml", "Cargo.lock"),
}


def pathspec(paths: tuple[str, ...]) -> tuple[str, ...]:
    """``paths`` as a git pathspec, less the crates' integration tests and
    benches, which no run executes."""
    crates = [c for c in ("env-core", "learners", "py-env") if c in paths]
    return (*paths, *(f":(exclude){crate}/{part}" for crate in crates for part in ("tests", "benches")))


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
            if v["kind"] == "external" and v["algo"] not in LIBRARIES:
                raise ValueError(
                    f"{path}: external variant {v['name']!r} has algo {v['algo']!r}; expected one of {LIBRARIES}"
                )
            if "config" in v and (v["kind"] != "native" or not (ROOT / v["config"]).is_file()):
                raise ValueError(
                    f"{path}: variant {v['name']!r}: `config` must name a file of the repository, for a native run"
                )
        if exp.get("steps", "budget") not in ("budget", "library"):
            raise ValueError(f'{path}: `steps` is {exp["steps"]!r}; expected "budget" or "library"')
        if exp.get("seeds", "main") not in ("main", "sweep"):
            raise ValueError(f'{path}: `seeds` is {exp["seeds"]!r}; expected "main" (the budget\'s seeds) or "sweep"')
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
    # By number: the files sort as text, which put 10 and 11 before 1 (in the
    # report's sections and the sweep's order).
    return dict(sorted(experiments.items()))


def run_folder(results: Path, exp: dict, variant: dict) -> Path:
    """Where a variant's seeds live: its own folder, or the one it is `same_as`
    (a run that another experiment already trains with the same config)."""
    if "same_as" in variant:
        return results / variant["same_as"]
    return results / exp["name"] / variant["name"]


def load_budget(name: str, folder: Path = EXPERIMENTS) -> dict:
    """The budget ``name`` of ``budgets.toml``, with the optional keys filled:
    ``sweep_seeds`` (default: ``seeds``), ``algo_steps`` (per algorithm, on
    the ``paper`` scenario; default: ``steps``), ``library_steps`` and
    ``library_eval_every`` (the external libraries)."""
    with (folder / "budgets.toml").open("rb") as f:
        budgets = tomllib.load(f)
    if name not in budgets:
        raise ValueError(f"--budget {name!r}: expected one of {sorted(budgets)}")
    budget = dict(budgets[name], name=name)
    for key in ("seeds", "steps", "scale_steps", "max_eval_steps"):
        if key not in budget:
            raise ValueError(f"budget {name!r} lacks `{key}`")
    budget.setdefault("sweep_seeds", budget["seeds"])
    budget.setdefault("algo_steps", {})
    budget.setdefault("library_steps", budget["steps"])
    budget.setdefault("library_eval_every", 2000)
    for key in ("seeds", "sweep_seeds"):
        if not budget[key] or not all(isinstance(x, int) and x >= 0 for x in budget[key]):
            raise ValueError(f"budget {name!r}: `{key}` must be a non-empty list of seeds, got {budget[key]!r}")
    return budget


def only_seeds(budget: dict, seeds: list[int]) -> dict:
    """The budget with only ``seeds`` of its main and sweep seeds."""
    unknown = sorted(set(seeds) - set(budget["seeds"]) - set(budget["sweep_seeds"]))
    if unknown:
        raise ValueError(f"--seeds: {unknown[0]} is not a seed of budget {budget['name']!r} ({budget['seeds']})")
    keep = dict(budget)
    for key in ("seeds", "sweep_seeds"):
        keep[key] = [s for s in budget[key] if s in seeds] or budget[key][:0]
    if not keep["seeds"]:
        raise ValueError(f"--seeds {seeds}: none of the budget's main seeds {budget['seeds']}")
    return keep


def eval_variants(exp: dict, ev: dict, by_name: dict[str, dict]) -> tuple[dict, list[dict]]:
    """The experiment an extra evaluation `ev` of `exp` reads (its `from`,
    else the experiment's own `from`, else the experiment itself) and the
    variants it evaluates there: those of its `kinds` (native runs unless it
    says), every one for `variant = "*"`, else the one named."""
    source = by_name[ev.get("from", exp.get("from", exp["name"]))]
    kinds = ev.get("kinds", ["native"])
    own = [v for v in source.get("variants", []) if v["kind"] in kinds]
    return source, own if ev["variant"] == "*" else [v for v in own if v["name"] == ev["variant"]]


def seeds_for(exp: dict, budget: dict) -> list[int]:
    """The training seeds of an experiment: the budget's main seeds, or its
    sweep seeds for an experiment marked ``seeds = "sweep"``."""
    return budget["sweep_seeds"] if exp.get("seeds", "main") == "sweep" else budget["seeds"]


def steps_for(exp: dict, variant: dict, budget: dict) -> int:
    """Env steps of one variant's runs: the scale budget at 128 vehicles, the
    library budget for an external library, an on-policy learner's own
    budget where the budget gives one, else the budget's steps."""
    if exp.get("steps") == "library" or variant["kind"] == "external":
        return budget["library_steps"]
    if exp["scenario"] == "scale":
        return budget["scale_steps"]
    return budget["algo_steps"].get(variant["algo"], budget["steps"])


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
            for seed in seeds_for(exp, budget):
                trials.append(
                    make_trial(
                        f"{exp['name']}/{v['name']}/{seed}",
                        v,
                        seed=seed,
                        steps=steps_for(exp, v, budget),
                        exp=exp,
                        budget=budget,
                        data_dir=data_dir,
                        out=results / exp["name"] / v["name"] / str(seed),
                        settings=tuned.get(v["algo"], {}),
                    )
                )
    return trials


def library_protocol(budget: dict) -> list[str]:
    """The external libraries' evaluation cadence and episode length, as
    ``--set`` items for a native run beside them."""
    return [f"eval_every={budget['library_eval_every']}", f"eval_steps={budget.get('library_eval_steps', 200)}"]


def make_trial(
    trial_id: str, v: dict, *, seed: int, steps: int, exp: dict, budget: dict, data_dir: Path, out: Path, settings
) -> dict:
    """One run's trial: the variant `v` of `exp` at `seed`, with `settings`
    (tuned or tried) under the variant's own `set`/`hp`."""
    kind = v["kind"]
    return {
        "id": trial_id,
        "kind": kind,
        "algo": v["algo"],
        "seed": seed,
        "steps": steps,
        "scenario": exp["scenario"],
        "map": exp["map"],
        "data_dir": str(data_dir),
        "config": str(ROOT / v["config"]) if "config" in v else None,
        "native_set": list(budget.get("native_set", []))
        + (list(budget.get("scale_set", [])) if kind == "native" and exp["scenario"] == "scale" else [])
        # At the library budget every method evaluates at the libraries' cadence.
        + (library_protocol(budget) if kind == "native" and exp.get("steps") == "library" else [])
        + (flatten("", settings) if kind == "native" else [])
        + list(v.get("set", [])),
        "world": v.get("world", {}),
        "hp": {
            **budget.get("baseline_hp", {}).get(v["algo"], {}),
            **(settings if kind in ("baseline", "external") else {}),
            **v.get("hp", {}),
        },
        "keep_replay": bool(budget.get("keep_replays", True)),
        "eval": {
            "eval_every": budget["library_eval_every"],
            "eval_steps": budget.get("library_eval_steps", 200),
        },
        "out": str(out),
    }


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


def _setting_value(text: str):
    """A ``--set`` value as TOML reads it (a bare word is a string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _same(trained, asked) -> bool:
    numbers = (int, float)
    if isinstance(trained, numbers) and isinstance(asked, numbers) and not isinstance(trained, bool):
        return float(trained) == float(asked)
    if isinstance(trained, list) and isinstance(asked, list):
        return len(trained) == len(asked) and all(_same(a, b) for a, b in zip(trained, asked, strict=True))
    return trained == asked


def _dotted(tree: dict, prefix: str = "") -> dict:
    """``{"world": {"comm": {"range": 4}}}`` -> ``{"world.comm.range": 4}``."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def asked_settings(trial: dict) -> dict:
    """The settings a trial names, by dotted key: a native run's config
    file, then the budget's, tuned and variant's ``--set`` items and its
    world; a Python trainer's hyperparameters."""
    if trial["kind"] != "native":
        return dict(trial["hp"])
    asked = {}
    if trial.get("config"):
        with open(trial["config"], "rb") as f:
            asked.update(_dotted(tomllib.load(f)))
    for item in trial["native_set"] + flatten("world.", trial["world"]):
        key, _, value = item.partition("=")
        asked[key.strip()] = _setting_value(value.strip())
    return asked


def settings_mismatch(trial: dict) -> list[str]:
    """Where the run folder's ``config.toml`` says the run trained with
    other settings than the trial now names (an experiment's ``set`` edited
    after its runs, another ``--tuned`` file): one ``key: trained X, now Y``
    per setting; a key the run's config lacks counts (it predates the key).
    Empty for a folder that has not started and for the reference fleets."""
    path = Path(trial["out"]) / "config.toml"
    if trial["kind"] == "reference" or not path.exists():
        return []
    text = path.read_text()
    if trial["kind"] == "external":
        # The library's settings are comments, `# PREFIX.KEY = repr(value)`.
        trained = {}
        for line in text.splitlines():
            found = re.match(r"# [\w-]+\.(\w+) = (.*)$", line)
            if found:
                try:
                    trained[found.group(1)] = ast.literal_eval(found.group(2))
                except (ValueError, SyntaxError):
                    trained[found.group(1)] = found.group(2)
    else:
        try:
            trained = _dotted(tomllib.loads(text))
        except tomllib.TOMLDecodeError as err:
            return [f"config.toml: not TOML ({err})"]
    missing = object()
    return [
        f"{key}: trained {'without it' if trained.get(key, missing) is missing else repr(trained[key])}, now {value!r}"
        for key, value in asked_settings(trial).items()
        if not _same(trained.get(key, missing), value)
    ]


def stale_runs(trials: list[dict]) -> dict[str, list[str]]:
    """Per trial id, the `settings_mismatch` of each run folder that holds a
    run trained with other settings than its trial names (the driver and
    `scripts/tune` refuse to go on past them)."""
    return {t["id"]: found for t in trials if (found := settings_mismatch(t))}


def metrics_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in rows]


def last_step(out: Path) -> int:
    rows = metrics_rows(out / "metrics.csv")
    return int(rows[-1]["step"]) if rows else 0


def read_sittings(path: Path) -> list[dict]:
    """The ``sittings`` list of a ``timing.json`` or ``campaign.json``; empty
    when the file is missing or unreadable (a sitting is then not counted,
    never a crash)."""
    try:
        sittings = json.loads(Path(path).read_text()).get("sittings", [])
    except (OSError, json.JSONDecodeError, AttributeError):
        return []
    return [x for x in sittings if isinstance(x, dict)] if isinstance(sittings, list) else []


def trial_progress(trial: dict) -> tuple[int, float, float]:
    """(steps done, wall seconds, CPU seconds) of a run so far, from its files."""
    out = Path(trial["out"])
    done = trial["steps"] if is_complete(trial) else last_step(out)
    sittings = read_sittings(out / "timing.json")
    wall = sum(float(s.get("wall_s", 0.0)) for s in sittings)
    cpu = sum(float(s.get("cpu_s", 0.0)) for s in sittings)
    if not is_complete(trial) and done > 0:
        # A sitting in progress has no timing.json entry yet: its metrics'
        # own clock (one thread, so about its CPU time) stands in.
        rows = metrics_rows(out / "metrics.csv")
        running = rows[-1].get("wall_time_s", 0.0) - (wall if sittings else 0.0)
        if running > 0:
            wall, cpu = wall + running, cpu + running
    return done, wall, cpu


def write_atomically(path: Path, text: str) -> None:
    """A text file written atomically (mobile_sensing.files: temp file in the
    folder, fsync, rename), so a killed sweep leaves the old file or the new."""
    # Imported here, not at the top: scripts/crosscheck_rliable.py reads runs
    # through this module from a venv of its own, which has no mobile_sensing.
    from mobile_sensing.files import write_atomically as write_bytes_atomically

    write_bytes_atomically(Path(path), text.encode())


def code_differs(commits: list[str], root: Path = ROOT, paths: tuple[str, ...] = TRAINING_CODE) -> bool | None:
    """Whether the training code (``paths``, all of ``TRAINING_CODE`` unless
    given) differs between the first of ``commits`` and any other: False when
    git shows no change there, None when it cannot tell (a ``-dirty`` or
    ``unknown`` commit, one this clone does not have, or no git)."""
    if any(c.endswith("-dirty") or c == "unknown" for c in commits):
        return None
    first, *others = commits
    for other in others:
        try:
            done = subprocess.run(
                ["git", "diff", "--quiet", first, other, "--", *pathspec(paths)], cwd=root, capture_output=True
            )
        except OSError:
            return None
        if done.returncode == 1:
            return True
        if done.returncode != 0:
            return None
    return False


# ------------------------------------------------------------------ status


def rate_key(trial: dict) -> str:
    """Trials whose CPU time per env step is alike: same runner, algorithm and scenario."""
    return f"{trial['kind']}:{trial['algo']}:{trial['scenario']}"


def status(trials: list[dict], parallel: int, priors: dict[str, float] | None = None) -> tuple[str, dict]:
    """What is done, the measured CPU seconds per 1,000 env steps of each trial
    kind, and the time left at ``parallel`` trials at once. A kind with no
    measured sitting yet takes its rate from ``priors`` (the budget's
    ``prior_cpu_s_per_1k``, CPU seconds per 1,000 env steps measured on an
    earlier campaign), marked as such, so a sweep not yet started has an
    estimate too; a kind without either is counted as unknown."""
    priors = priors or {}
    per_key: dict[str, list[float]] = {}
    totals = {"runs": len(trials), "complete": 0, "started": 0, "cpu_s": 0.0, "wall_s": 0.0}
    progress, spent = {}, {}
    for t in trials:
        done, wall, cpu = trial_progress(t)
        progress[t["id"]] = done
        spent[t["id"]] = cpu
        totals["cpu_s"] += cpu
        totals["wall_s"] += wall
        if is_complete(t):
            totals["complete"] += 1
        elif done > 0:
            totals["started"] += 1
        if done > 0 and cpu > 0 and t["kind"] != "reference":
            per_key.setdefault(rate_key(t), []).append(cpu / done)
    rates = {k: sorted(v)[len(v) // 2] for k, v in per_key.items()}
    # Each unfinished trial's CPU seconds still to come (None: no rate known).
    left: dict[str, float | None] = {}
    left_cpu, from_priors, unknown = 0.0, 0.0, set()
    for t in trials:
        if is_complete(t) or t["kind"] == "reference":
            continue
        key = rate_key(t)
        rate = rates.get(key)
        if rate is None and key in priors:
            cost = priors[key] / 1000 * (t["steps"] - progress[t["id"]])
            left[t["id"]] = cost
            left_cpu, from_priors = left_cpu + cost, from_priors + cost
            continue
        if rate is None:
            left[t["id"]] = None
            unknown.add(key)
            continue
        left[t["id"]] = rate * (t["steps"] - progress[t["id"]])
        left_cpu += left[t["id"]]
    lines = [
        f"{totals['complete']} of {totals['runs']} runs complete, {totals['started']} part-trained; "
        f"{totals['cpu_s'] / 3600:.2f} CPU-hours spent so far",
        "",
        "| trials | runs | complete | env steps done / planned | CPU s per 1,000 env steps |",
        "|---|---|---|---|---|",
    ]
    for key in sorted({rate_key(t) for t in trials}):
        group = [t for t in trials if rate_key(t) == key]
        complete = sum(is_complete(t) for t in group)
        if group[0]["kind"] == "reference":
            lines.append(f"| {key} | {len(group)} | {complete} | - | - |")
            continue
        done = sum(progress[t["id"]] for t in group)
        planned = sum(t["steps"] for t in group)
        if key in rates:
            rate = f"{1000 * rates[key]:.1f}"
        elif key in priors:
            rate = f"about {priors[key]:.1f} (prior, not measured here yet)"
        else:
            rate = "not measured yet"
        lines.append(f"| {key} | {len(group)} | {complete} | {done:,} / {planned:,} | {rate} |")
    lines += ["", *experiment_table(trials, spent, left, parallel)]
    hours = left_cpu / 3600
    lines += [
        "",
        f"time left: about {hours:.1f} CPU-hours, {hours / max(parallel, 1):.1f} h of wall time at {parallel} trials at once"
        + (f" ({from_priors / 3600:.1f} CPU-hours of it from prior rates)" if from_priors else "")
        + (
            f" (plus the trials of {len(unknown)} kinds not measured yet: {', '.join(sorted(unknown))})"
            if unknown
            else ""
        ),
    ]
    totals.update(left_cpu_s=left_cpu, prior_cpu_s=from_priors, unknown=sorted(unknown), rates=rates)
    return "\n".join(lines), totals


def experiment_table(
    trials: list[dict], spent: dict[str, float], left: dict[str, float | None], parallel: int
) -> list[str]:
    """The budget's CPU time by experiment (a trial belongs to the experiment
    its id starts with): spent so far, still to come at the measured or
    prior rates, and the whole, with its wall time at ``parallel`` trials at
    once. Reference fleets train nothing and count as 0; an experiment with
    trials of an unmeasured kind is marked "+ ?"."""
    rows: dict[str, dict] = {}
    for t in trials:
        r = rows.setdefault(t["id"].split("/")[0], {"runs": 0, "complete": 0, "spent": 0.0, "left": 0.0, "open": 0})
        r["runs"] += 1
        r["complete"] += is_complete(t)
        r["spent"] += spent.get(t["id"], 0.0)
        cost = left.get(t["id"], 0.0)
        if cost is None:
            r["open"] += 1
        else:
            r["left"] += cost
    lines = [
        "| experiment | runs | complete | CPU-h spent | CPU-h to come | CPU-h in all | wall h in all |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        mark = " + ?" if r["open"] else ""
        whole = (r["spent"] + r["left"]) / 3600
        lines.append(
            f"| {name} | {r['runs']} | {r['complete']} | {r['spent'] / 3600:.2f} | {r['left'] / 3600:.2f}{mark} "
            f"| {whole:.2f}{mark} | {whole / max(parallel, 1):.2f}{mark} |"
        )
    return lines
