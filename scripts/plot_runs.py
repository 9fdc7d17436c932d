"""Learning curves and visit maps of finished run folders, for docs/ablations.md.

    python scripts/plot_runs.py ROOT --curves VARIANT/ALGO ... [--reference NAME=VALUE ...] --out FILE.png
    python scripts/plot_runs.py --heatmap VISITS.csv --out FILE.png

``--curves`` draws the execution-phase average reward per vehicle and step
against environment steps for each ``ROOT/VARIANT/ALGO/<seed>/metrics.csv``:
the mean over seeds with a one-standard-deviation band (the paper's Fig. 5
style). ``--reference greedy=15.2`` adds a flat line. ``--heatmap`` draws a
``concomm eval --heatmap`` CSV (rows north to south) as the paper's Fig. 7.
Needs numpy and matplotlib (both in the test venv).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def curves(root: Path, names: list[str], references: list[str], out: Path, title: str, wall: bool) -> None:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name in names:
        runs = sorted(p for p in (root / name).iterdir() if (p / "metrics.csv").exists())
        if not runs:
            raise SystemExit(f"error: no run folders with metrics.csv under {root / name}")
        series, clocks = [], []
        for run in runs:
            with (run / "metrics.csv").open() as f:
                rows = list(csv.DictReader(f))
            series.append({int(r["step"]): float(r["avg_reward"]) for r in rows})
            clocks.append({int(r["step"]): float(r["wall_time_s"]) for r in rows})
        steps = sorted(set.intersection(*(set(s) for s in series)))
        values = np.array([[s[t] for t in steps] for s in series])
        mean, std = values.mean(axis=0), values.std(axis=0)
        # Against wall time: the seeds' mean clock at each evaluation step.
        x = np.array([[c[t] for t in steps] for c in clocks]).mean(axis=0) if wall else steps
        (line,) = ax.plot(x, mean, label=f"{name} ({len(runs)} seeds)")
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    for ref in references:
        label, value = ref.split("=", 1)
        ax.axhline(float(value), linestyle="--", color="gray", linewidth=1)
        ax.annotate(label, (ax.get_xlim()[0], float(value)), textcoords="offset points", xytext=(4, 3), fontsize=8)
    ax.set_xlabel("wall time (s, mean over seeds)" if wall else "environment steps")
    ax.set_ylabel("execution-phase average reward per vehicle and step")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")


def heatmap(path: Path, out: Path, title: str) -> None:
    grid = np.loadtxt(path, delimiter=",")
    fig, ax = plt.subplots(figsize=(5, 4.5))
    im = ax.imshow(grid / max(grid.max(), 1), cmap="jet", extent=(-0.5, grid.shape[1] - 0.5, -0.5, grid.shape[0] - 0.5))
    fig.colorbar(im, ax=ax, label="visits (normalised)")
    ax.set_xlabel("x (grid cells, east)")
    ax.set_ylabel("y (grid cells, north)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=Path, nargs="?", help="folder of <variant>/<algo>/<seed>/ run folders")
    ap.add_argument("--curves", nargs="+", default=[], metavar="VARIANT/ALGO", help="curves to draw")
    ap.add_argument("--reference", nargs="*", default=[], metavar="NAME=VALUE", help="flat reference lines")
    ap.add_argument("--wall", action="store_true", help="curves against wall time instead of env steps")
    ap.add_argument("--heatmap", type=Path, help="a visits CSV from concomm eval --heatmap")
    ap.add_argument("--title", default="", help="figure title")
    ap.add_argument("--out", type=Path, required=True, help="output picture (.png or .svg)")
    args = ap.parse_args(argv)
    if args.heatmap is not None:
        heatmap(args.heatmap, args.out, args.title)
    elif args.root is not None and args.curves:
        curves(args.root, args.curves, args.reference, args.out, args.title, args.wall)
    else:
        ap.error("give ROOT with --curves, or --heatmap")
    return 0


if __name__ == "__main__":
    sys.exit(main())
