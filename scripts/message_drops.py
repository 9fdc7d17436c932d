"""How much execution reward a policy's messages carry, over seeds: runs
``concomm eval --messages normal,zero,shuffle`` on every run folder given
and prints, per group of runs (``<variant>/<algo>``), a Markdown row of
the normal reward and the drop with the channel zeroed and shuffled
(normal minus the mode), mean ± standard deviation over the runs, with
each run's shuffle drop.

    python scripts/message_drops.py RUN [RUN ...] [--episodes 10] [--bin target/release/concomm]

Run it from the repository root: run folders trained on the Vienna map
name the map file by a path relative to it. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

MODES = ("normal", "zero", "shuffle")


def mean_std(values: list[float]) -> str:
    if len(values) < 2:
        return f"{values[0]:.2f}" if values else "-"
    return f"{statistics.fmean(values):.2f} ± {statistics.stdev(values):.2f}"


def evaluate(binary: str, run: Path, episodes: int) -> dict[str, float]:
    """Average reward per vehicle-step of each message mode."""
    cmd = [binary, "eval", "--checkpoint", str(run / "checkpoint.safetensors"), "--episodes", str(episodes)]
    cmd += ["--messages", ",".join(MODES), "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"error: {' '.join(cmd)} failed:\n{done.stderr.strip()}")
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    if len(rows) != len(MODES):
        sys.exit(f"error: expected {len(MODES)} JSON lines from {' '.join(cmd)}, got {len(rows)}")
    return {mode: row["avg_reward_per_vehicle_step"] for mode, row in zip(MODES, rows, strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders holding checkpoint.safetensors")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per run and mode (default 10)")
    parser.add_argument("--bin", default="target/release/concomm", help="the concomm binary")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    missing = [r for r in args.runs if not (r / "checkpoint.safetensors").is_file()]
    if missing:
        parser.error(f"no checkpoint.safetensors in {', '.join(map(str, missing))}")
    groups: dict[str, list[dict[str, float]]] = defaultdict(list)
    for run in args.runs:
        groups[f"{run.parent.parent.name}/{run.parent.name}"].append(evaluate(args.bin, run, args.episodes))
    print("| runs | seeds | normal | zeroed (drop) | shuffled (drop) | shuffle drop per seed |")
    print("|---|---|---|---|---|---|")
    for name, results in groups.items():
        normal = [r["normal"] for r in results]
        cells = [name, str(len(results)), mean_std(normal)]
        for mode in ("zero", "shuffle"):
            drops = [r["normal"] - r[mode] for r in results]
            cells.append(f"{mean_std([r[mode] for r in results])} ({mean_std(drops)})")
        cells.append(", ".join(f"{r['normal'] - r['shuffle']:.2f}" for r in results))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
