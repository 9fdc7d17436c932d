"""The report's statistics (scripts/stats.py) against the `rliable` package
itself, on a campaign's runs.

    python scripts/crosscheck_rliable.py --results campaigns/full --experiment convergence

scripts/stats.py writes the rliable protocol from its definitions (the IQM,
stratified-bootstrap intervals, the probability of improvement), so the test
command needs no rliable. This script is the check that the two agree on
real runs: for each learner of one experiment it prints our IQM and 95%
interval of the last-10 evaluations beside rliable's, and the same for each
subject's IQM difference and P(X > Y) against every other learner. Point
estimates must be equal; intervals agree up to the bootstrap's own noise
(both resample the same few seeds, with different random streams).

rliable is not in the test venv (it pins `arch`, whose builds tie it to a
pandas and a numpy): run this from a venv of its own, for example

    python -m venv /tmp/rliable && /tmp/rliable/bin/pip install rliable "arch>=7,<8" "pandas<2.3"
    /tmp/rliable/bin/python scripts/crosscheck_rliable.py --results campaigns/full

It reads the runs through the report's own code (scripts/report.py: the
same folders, the same last-10 means, the same subjects), so the two can
only differ in the statistics; that needs numpy, matplotlib and rliable,
nothing compiled of the project.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import campaign  # noqa: E402
import report  # noqa: E402
import stats  # noqa: E402

#: Largest difference between our interval bounds and rliable's that is
#: still bootstrap noise at 5 seeds (a few hundredths of a reward unit).
TOLERANCE = 0.1


def learners(results: Path, experiment: str) -> tuple[dict[str, np.ndarray], list[str]]:
    """Per trained variant of ``experiment``, its seeds' last-10 means (the
    report's numbers); and the subjects among them (the report's rule)."""
    by_name = {e["name"]: e for e in campaign.load_experiments().values()}
    if experiment not in by_name:
        raise SystemExit(f"error: no experiments/*.toml has name = {experiment!r}; expected one of {sorted(by_name)}")
    exp = by_name[experiment]
    scores = {}
    for v in exp.get("variants", []):
        if v["kind"] == "reference":
            continue
        values = [report.last_mean(run) for run in report.variant_runs(results, exp, v)]
        values = [x for x in values if x == x]
        if values:
            scores[v["name"]] = np.array(values)
    if not scores:
        raise SystemExit(f"error: no finished runs of {experiment!r} under {results}")
    return scores, [s for s in report.subjects_of(exp.get("variants", [])) if s in scores]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default="campaigns/full", help="a campaign's results folder")
    parser.add_argument("--experiment", default="convergence", help="an experiment's name (default: %(default)s)")
    parser.add_argument(
        "--reps",
        type=int,
        default=2000,
        help="rliable's bootstrap repetitions (a Python loop: 2,000 take about a minute for experiment 1)",
    )
    a = parser.parse_args(argv)
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError as e:
        raise SystemExit(f"error: rliable is not importable here ({e}); see this script's --help") from e
    scores, subjects = learners(Path(a.results), a.experiment)
    table = {k: v.reshape(-1, 1) for k, v in scores.items()}
    point, ci = rly.get_interval_estimates(table, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=a.reps)
    worst = 0.0
    print("| learner | seeds | ours: IQM [95% CI] | rliable: IQM [95% CI] |\n|---|---|---|---|")
    for k, v in scores.items():
        e = stats.estimate_iqm(v)
        theirs = stats.Estimate(float(point[k][0]), float(ci[k][0][0]), float(ci[k][1][0]), len(v))
        if abs(e.value - theirs.value) > 1e-9:
            print(f"error: {k}: IQM {e.value} against rliable's {theirs.value}", file=sys.stderr)
            return 1
        worst = max(worst, abs(e.low - theirs.low), abs(e.high - theirs.high))
        print(f"| {k} | {len(v)} | {e.text()} | {theirs.text()} |")

    def iqm_difference(x, y):
        return metrics.aggregate_iqm(x) - metrics.aggregate_iqm(y)

    print("\n| subject | against | ours: difference; P(X > Y) | rliable: difference; P(X > Y) |\n|---|---|---|---|")
    for s in subjects:
        for k in scores:
            if k in subjects:
                continue
            ours = stats.compare(scores[s], scores[k])
            pair = {"pair": (table[s], table[k])}
            row = []
            for fn in (iqm_difference, metrics.probability_of_improvement):
                p, c = rly.get_interval_estimates(pair, fn, reps=a.reps)
                row.append(stats.Estimate(float(np.ravel(p["pair"])[0]), *map(float, np.ravel(c["pair"])[:2]), 0))
            for mine, theirs in zip((ours.difference, ours.improvement), row, strict=True):
                if abs(mine.value - theirs.value) > 1e-9:
                    print(f"error: {s} against {k}: {mine.value} against rliable's {theirs.value}", file=sys.stderr)
                    return 1
                worst = max(worst, abs(mine.low - theirs.low), abs(mine.high - theirs.high))
            print(
                f"| {s} | {k} | {ours.difference.text()}; {ours.improvement.text()} "
                f"| {row[0].text()}; {row[1].text()} |"
            )
    print(f"\npoint estimates equal; largest gap between interval bounds: {worst:.3f}")
    if worst > TOLERANCE:
        print(f"error: an interval bound differs by more than {TOLERANCE}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
