"""Summarise finished run folders as a Markdown table: mean and standard
deviation over seeds of the execution-phase results.

    python scripts/summarize_runs.py ROOT [--last 10]

ROOT holds ``<variant>/<algo>/<seed>/`` run folders (``concomm train
--out ...``, or the baselines' ``python -m concomm_baselines train``). Each
row is one variant and algorithm; columns are the final ``summary.json``
(average reward, sensing, penalty), the mean average reward over the last
``--last`` metrics rows (smoother than one evaluation), diagnostics of the
final evaluation, the seeds found, steps, updates and wall time. Standard
library only, so it runs anywhere.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
from pathlib import Path


def mean_std(values: list[float]) -> str:
    values = [v for v in values if v == v]
    if not values:
        return "-"
    m = statistics.fmean(values)
    s = statistics.pstdev(values) if len(values) > 1 else 0.0
    return f"{m:.2f} ± {s:.2f}"


def run_row(run: Path, last: int) -> dict | None:
    summary_path, metrics_path = run / "summary.json", run / "metrics.csv"
    if not summary_path.exists() or not metrics_path.exists():
        return None
    summary = json.loads(summary_path.read_text())
    with metrics_path.open() as f:
        rows = list(csv.DictReader(f))
    tail = rows[-last:]
    diag = summary.get("diagnostics", {})
    return {
        "avg": summary["avg_reward_per_vehicle_step"],
        "sensing": summary["sensing_per_vehicle_step"],
        "penalty": summary["penalty_per_vehicle_step"],
        "avg_last": statistics.fmean(float(r["avg_reward"]) for r in tail),
        "stations": float(diag.get("stations_used", math.nan)),
        "charging": float(diag.get("charging_share", math.nan)),
        "coverage": float(summary.get("coverage", math.nan)),
        "steps": int(summary["steps"]),
        "updates": int(summary.get("updates", rows[-1].get("updates", 0))),
        "wall": float(rows[-1]["wall_time_s"]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=Path, help="folder of <variant>/<algo>/<seed>/ run folders")
    ap.add_argument("--last", type=int, default=10, help="metrics rows averaged for the 'last' column (default 10)")
    args = ap.parse_args(argv)
    if not args.root.is_dir():
        print(f"error: {args.root} is not a folder", file=sys.stderr)
        return 2
    print(
        "| variant | algo | seeds | avg reward (final) | avg reward (last rows) | sensing | penalty "
        "| stations used | charging | coverage | steps | updates | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for variant in sorted(p for p in args.root.iterdir() if p.is_dir()):
        for algo in sorted(p for p in variant.iterdir() if p.is_dir()):
            runs = [r for r in (run_row(s, args.last) for s in sorted(algo.iterdir()) if s.is_dir()) if r]
            if not runs:
                continue

            def col(key: str, runs: list[dict] = runs) -> str:
                return mean_std([r[key] for r in runs])

            print(
                f"| {variant.name} | {algo.name} | {len(runs)} | {col('avg')} | {col('avg_last')} | {col('sensing')} "
                f"| {col('penalty')} | {col('stations')} | {col('charging')} | {col('coverage')} "
                f"| {runs[0]['steps']} | {runs[0]['updates']} | {col('wall')} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
