"""What do the messages carry? Linear probes of trained ConComm policies, as
one table and one figure.

    python scripts/probe_messages.py RUN [RUN ...] [--episodes 10] [--out probes]

Each RUN is a run folder of ``concomm train`` (its ``checkpoint.safetensors``)
and may be given as ``LABEL=RUN``. For each, ``concomm eval --probe`` fits
ridge regressions from the vehicle's observation, the message it sends and
the aggregate it receives to its position, battery, the event level of its
cell, the map-wide event level and the hour, on the first half of the
episodes, and scores them (held-out R²) on the rest. Where
``observation+received`` beats ``observation``, the messages bring a vehicle
something it cannot see. Writes ``OUT/probes.md`` (a table per run),
``OUT/probes.json`` and ``OUT/probes.png`` (viridis, one panel per run).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The order of `concomm eval --probe`'s text table (its JSON keys are sorted).
TARGETS = ("x", "y", "battery", "local_level", "global_level", "hour_sin", "hour_cos")
FEATURES = ("observation", "message", "received", "observation+received")


def concomm_binary() -> str:
    return os.environ.get("CONCOMM_BIN", str(ROOT / "target" / "release" / "concomm"))


def probe(run: Path, episodes: int) -> dict:
    checkpoint = run / "checkpoint.safetensors"
    cmd = [concomm_binary(), "eval", "--checkpoint", str(checkpoint), "--probe", "--json", "--episodes", str(episodes)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"error: {' '.join(cmd)} failed: {done.stderr.strip()}")
    return json.loads(done.stdout.splitlines()[-1])


def table(label: str, result: dict) -> str:
    rows = {f: result["probe_r2"][f] for f in FEATURES}
    targets = TARGETS
    lines = [f"**{label}** ({result['train_samples']:,} vehicle-steps fitted, {result['test_samples']:,} scored)", ""]
    lines += ["| features | " + " | ".join(targets) + " |", "|---|" + "---|" * len(targets)]
    for features, cells in rows.items():
        values = ["-" if cells[t] is None else f"{cells[t]:.3f}" for t in targets]
        lines.append(f"| {features} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def figure(results: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(len(results), 1, figsize=(10, 3.2 * len(results)), squeeze=False, layout="constrained")
    for ax, (label, result) in zip(axes[:, 0], results.items(), strict=True):
        rows = {f: result["probe_r2"][f] for f in FEATURES}
        targets = TARGETS
        x = np.arange(len(targets))
        width = 0.8 / len(rows)
        colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(rows)))
        for i, (features, cells) in enumerate(rows.items()):
            values = [np.nan if cells[t] is None else cells[t] for t in targets]
            ax.bar(x + (i - (len(rows) - 1) / 2) * width, values, width, label=features, color=colours[i])
        ax.set_xticks(x, targets)
        ax.set_ylim(-0.2, 1.05)
        ax.axhline(0, color="black", lw=0.5)
        ax.set_ylabel("held-out R²")
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7, ncol=4, loc="lower right")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run folders of concomm train, optionally LABEL=RUN")
    ap.add_argument("--episodes", type=int, default=10, help="episodes (half fit, half score; default 10)")
    ap.add_argument("--out", type=Path, default=Path("probes"), help="folder for the table and figure")
    a = ap.parse_args(argv)
    if a.episodes < 2:
        ap.error(f"--episodes {a.episodes}: expected at least 2 (half to fit, half to score)")
    results = {}
    for item in a.runs:
        label, _, path = item.rpartition("=")
        run = Path(path)
        if not (run / "checkpoint.safetensors").exists():
            ap.error(f"{run}: no checkpoint.safetensors (expected a run folder of concomm train)")
        results[label or str(run)] = probe(run, a.episodes)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "probes.json").write_text(json.dumps(results, indent=2))
    text = "\n\n".join(table(label, r) for label, r in results.items()) + "\n"
    (a.out / "probes.md").write_text(text)
    figure(results, a.out / "probes.png")
    print(text + f"\ntable {a.out / 'probes.md'}, figure {a.out / 'probes.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
