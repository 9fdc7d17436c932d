"""Whether runs trained at an older commit would come out the same at this one.

    python scripts/verify_code.py --results campaigns/full --budget full \
        --tuned experiments/tuned-full.toml [--steps 4000] [--kinds native,reference]

A campaign spans sittings, and the code goes on changing between them (a new
option, a faster kernel, a metrics column). The report compares the runs of
each kind by the code they trained with (`campaign.CODE_OF_KIND`): runs from
two commits whose code differs are "not from one code", even where the
change leaves every number of them as it was. This command checks that
claim instead of assuming it: for each variant with finished runs from an
older commit of a kind's code, it trains the first seed again at HEAD (a
native run for its first ``--steps`` env steps, or on to its first
evaluation where that comes later, steps which do not depend on the run's
length; a reference fleet whole) into a temporary folder and compares
its files with the recorded ones, every value, bit for bit as written (the
columns in both files; wall time aside). Only when every one matches does
it append the check to ``RESULTS/equivalent.json``, which the report reads:
those commits then count as one code for that kind, and the report says
why. A mismatch is printed and recorded nowhere.

HEAD's code of the kind must be committed (no ``-dirty``): the record names
the commit.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from campaign import (  # noqa: E402
    CODE_OF_KIND,
    ROOT,
    code_differs,
    is_complete,
    load_budget,
    load_experiments,
    load_tuned,
    plan_trials,
    read_sittings,
    write_atomically,
)

#: The kinds this command can retrain without the Python trainers'
#: nondeterminism across library versions: the native learners (bit for bit
#: by design, whatever the thread count) and the reference fleets.
KINDS = ("native", "reference")
#: Columns that differ between two runs of one code (time), or that a newer
#: build adds (a column the older file lacks is not compared).
UNCOMPARED = {"wall_time_s"}
EQUIVALENT_FILE = "equivalent.json"


def last_commit(trial: dict) -> str:
    """The commit of the sitting that finished a run (its `timing.json`)."""
    sittings = read_sittings(Path(trial["out"]) / "timing.json")
    return sittings[-1].get("commit", "unknown") if sittings else "unknown"


def rows_of(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def same_rows(recorded: list[dict[str, str]], again: list[dict[str, str]]) -> list[str]:
    """Where two metrics files differ at the steps both evaluated (the run
    again is shorter, and its last row may fall between the recorded
    run's): one ``step S, column: recorded X, again Y`` per value, compared
    as the text written, so equal means equal bits."""
    by_step = {row.get("step"): row for row in recorded}
    common = [(by_step[row.get("step")], row) for row in again if row.get("step") in by_step]
    if not common:
        return ["no evaluation step in common with the recorded run"]
    found = []
    for old, new in common:
        for column in sorted(old.keys() & new.keys() - UNCOMPARED):
            if old[column] != new[column]:
                found.append(f"step {old.get('step')}, {column}: recorded {old[column]}, again {new[column]}")
    return found


def same_summary(recorded: dict, again: dict) -> list[str]:
    """Where two reference fleets' `summary.json` differ (their numbers)."""
    found = []
    for key in recorded.keys() & again.keys():
        a, b = recorded[key], again[key]
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            continue
        if a != b:
            found.append(f"{key}: recorded {a!r}, again {b!r}")
    return found


def steps_again(recorded: list[dict[str, str]], steps: int, total: int) -> int:
    """How far a native run is trained again: ``steps``, or on to its first
    recorded evaluation where that comes later (experiment 9's runs evaluate
    every 5,000 steps: at 4,000 there is nothing to compare), never past the
    run's own length."""
    first = min((int(float(r["step"])) for r in recorded if r.get("step")), default=steps)
    return min(total, max(steps, first))


def retrain(trial: dict, steps: int, folder: Path) -> tuple[list[str], int | None]:
    """Trains ``trial`` again at HEAD into ``folder``; returns where it
    differs from its recorded run (empty: the same) and the env steps it
    trained (None for a reference fleet, run whole)."""
    import reproduce

    again = dict(trial, out=str(folder / "run"))
    recorded = Path(trial["out"])
    if trial["kind"] == "native":
        rows = rows_of(recorded / "metrics.csv")
        again["steps"] = steps_again(rows, steps, trial["steps"])
        reproduce.run_native(again, report=lambda row: None)
        return same_rows(rows, rows_of(Path(again["out"]) / "metrics.csv")), again["steps"]
    reproduce.run_reference(again, report=lambda row: None)
    found = same_summary(
        json.loads((recorded / "summary.json").read_text()),
        json.loads((Path(again["out"]) / "summary.json").read_text()),
    )
    return found, None


def candidates(trials: list[dict], kind: str, head: str) -> list[dict]:
    """Per variant, the first finished seed trained at a commit whose code of
    ``kind`` differs from HEAD's."""
    chosen: dict[str, dict] = {}
    for t in sorted(trials, key=lambda t: t["seed"]):
        variant = t["id"].rsplit("/", 1)[0]
        if t["kind"] != kind or variant in chosen or not is_complete(t):
            continue
        commit = last_commit(t)
        if commit != head and code_differs([commit, head], paths=CODE_OF_KIND[kind]) is not False:
            chosen[variant] = dict(t, recorded_commit=commit)
    return list(chosen.values())


def record(results: Path, check: dict) -> None:
    path = results / EQUIVALENT_FILE
    checks = json.loads(path.read_text())["checks"] if path.exists() else []
    checks.append(check)
    write_atomically(path, json.dumps({"checks": checks}, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="scripts/verify_code.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--results", required=True, help="the campaign's results folder (e.g. campaigns/full)")
    p.add_argument("--budget", default="full", help="the campaign's budget (default full)")
    p.add_argument("--tuned", default=None, help="the campaign's --tuned file")
    p.add_argument("--data-dir", default=None, help="folder of vienna_street_edges.csv (default ../shared/data)")
    p.add_argument(
        "--steps",
        type=int,
        default=4000,
        help="env steps each native run is trained again for, or to its first evaluation if later (default 4000)",
    )
    p.add_argument("--kinds", default=",".join(KINDS), help=f"comma-separated, some of {','.join(KINDS)}")
    a = p.parse_args(argv)
    import reproduce

    kinds = [k.strip() for k in a.kinds.split(",") if k.strip()]
    if not kinds or any(k not in KINDS for k in kinds):
        print(f"error: --kinds {a.kinds!r}: expected some of {','.join(KINDS)}", file=sys.stderr)
        return 2
    if a.steps < 1:
        print(f"error: --steps {a.steps}: expected at least 1", file=sys.stderr)
        return 2
    try:
        budget = load_budget(a.budget)
        tuned = load_tuned(Path(a.tuned) if a.tuned else None)
    except (ValueError, OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = Path(a.results).resolve()
    data_dir = Path(a.data_dir or os.environ.get("CONCOMM_DATA_DIR") or ROOT.parent / "shared" / "data").resolve()
    trials = plan_trials(load_experiments(), budget, results, data_dir, tuned)
    subprocess.run(["cargo", "build", "--release", "-q", "--bin", "concomm"], cwd=ROOT, check=True)
    failed = False
    for kind in kinds:
        head = reproduce.git_commit(paths=CODE_OF_KIND[kind])
        if head.endswith("-dirty") or head == "unknown":
            print(f"error: the {kind} code at HEAD is {head}: commit it first (the record names the commit)")
            return 2
        todo = candidates(trials, kind, head)
        if not todo:
            print(f"{kind}: every finished run's code is HEAD's: nothing to check")
            continue
        matched, differing = [], {}
        for i, t in enumerate(todo, 1):
            started = time.time()
            with tempfile.TemporaryDirectory(prefix="verify-") as folder:
                found, trained = retrain(t, a.steps, Path(folder))
            t["steps_again"] = trained
            print(f"[{i}/{len(todo)}] {t['id']} (trained at {t['recorded_commit'][:12]}): "
                  f"{'the same' if not found else f'{len(found)} differences'} ({time.time() - started:.0f} s)",
                  flush=True)  # fmt: skip
            if found:
                differing[t["id"]] = found
            else:
                matched.append(t)
        if differing:
            failed = True
            for tid, found in differing.items():
                print(f"{tid}: " + "; ".join(found[:5]), file=sys.stderr)
            continue
        for commit in sorted({t["recorded_commit"] for t in matched}):
            same = [t for t in matched if t["recorded_commit"] == commit]
            runs = [t["id"] for t in same]
            # The fewest env steps any of them was trained again for.
            record(results, {"kind": kind, "from": commit, "to": head, "runs": runs,
                             "steps": min(t["steps_again"] for t in same) if kind == "native" else None,
                             "checked": time.strftime("%Y-%m-%d")})  # fmt: skip
        print(f"{kind}: {len(matched)} runs the same at {head[:12]}; recorded in {results / EQUIVALENT_FILE}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
