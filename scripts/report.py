"""Write ``RESULTS/REPORT.md`` and its figures from the run folders alone.

    python scripts/report.py [--results results] [--budget quick] [--experiments 1,4]

``scripts/reproduce`` calls this after its runs; calling it again re-reads
every ``metrics.csv``, ``summary.json`` and ``eval.jsonl`` and rewrites the
report, so a changed run changes the report. For every experiment: the
figure (PNG and SVG), a table with the mean and standard deviation over
seeds, the paper's claim beside ours, and one sentence, computed from the
numbers, on whether the claim holds here.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import tempfile
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LAST = 10  # metrics rows averaged for "last 10 evaluations"


# ------------------------------------------------------------ reading runs


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def read_json_lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def seeds_of(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))


def variant_runs(results: Path, exp: dict, variant: dict) -> list[dict]:
    """Finished runs of one variant: {seed, rows, summary}."""
    from reproduce import run_folder

    runs = []
    for run in seeds_of(run_folder(results, exp, variant)):
        summary_path = run / "summary.json"
        if summary_path.exists():
            runs.append(
                {
                    "seed": int(run.name),
                    "path": run,
                    "rows": read_rows(run / "metrics.csv"),
                    "summary": json.loads(summary_path.read_text()),
                }
            )
    return runs


def mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if v == v]
    if not values:
        return float("nan"), float("nan")
    return statistics.fmean(values), (statistics.pstdev(values) if len(values) > 1 else 0.0)


def fmt(values: list[float]) -> str:
    m, s = mean_std(values)
    return "-" if m != m else f"{m:.2f} ± {s:.2f}"


def final(run: dict, key: str) -> float:
    return float(run["summary"].get(f"{key}_per_vehicle_step", float("nan")))


def last_mean(run: dict, key: str = "avg_reward") -> float:
    rows = run["rows"][-LAST:]
    return statistics.fmean(r[key] for r in rows) if rows else final(run, key)


def save(fig, figures: Path, name: str) -> str:
    figures.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "svg"):
        fig.savefig(figures / f"{name}.{ext}", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return f"figures/{name}.png"


# -------------------------------------------------------------- sections


def learner_table(results: Path, exp: dict, variants: list[dict]) -> tuple[str, dict]:
    lines = [
        "| variant | seeds | avg reward (final) | avg reward (last 10 evals) | sensing | penalty | steps |",
        "|---|---|---|---|---|---|---|",
    ]
    stats = {}
    for v in variants:
        runs = variant_runs(results, exp, v)
        if not runs:
            lines.append(f"| {v['label']} | 0 | - | - | - | - | - |")
            continue
        stats[v["name"]] = {
            "final": [final(r, "avg_reward") for r in runs],
            "last": [last_mean(r) for r in runs],
            "sensing": [final(r, "sensing") for r in runs],
            "penalty": [final(r, "penalty") for r in runs],
            "kind": v["kind"],
            "label": v["label"],
        }
        st = stats[v["name"]]
        last = fmt(st["last"]) if v["kind"] != "reference" else "-"
        steps = max(int(r["summary"].get("steps", 0)) for r in runs)
        lines.append(
            f"| {v['label']} | {len(runs)} | {fmt(st['final'])} | {last} | {fmt(st['sensing'])} | "
            f"{fmt(st['penalty'])} | {steps} |"
        )
    return "\n".join(lines), stats


def ranking_verdict(stats: dict, key: str, what: str) -> str:
    """Whether ConComm leads the learners on `key`, by more than the noise:
    it holds only when ConComm's mean beats every other learner's by more
    than the larger of the two standard deviations over seeds."""
    learners = {n: mean_std(s[key]) for n, s in stats.items() if s["kind"] != "reference"}
    learners = {n: ms for n, ms in learners.items() if ms[0] == ms[0]}
    if "concomm" not in learners or len(learners) < 2:
        return "No finished ConComm runs to compare: nothing to judge."
    (cm, cs) = learners["concomm"]
    others = {n: ms for n, ms in learners.items() if n != "concomm"}
    rival = max(others, key=lambda n: others[n][0])
    (rm, rs) = others[rival]
    greedy = mean_std(stats.get("greedy", {}).get("final", []))[0]
    ref = f"; the greedy heuristic reaches {greedy:.2f}" if greedy == greedy else ""
    label = stats[rival]["label"]
    if cm - rm > max(cs, rs):
        head = f"Holds: ConComm leads {what} ({cm:.2f} ± {cs:.2f}), ahead of {label} ({rm:.2f} ± {rs:.2f}) by more than the spread over seeds"
    elif cm >= rm:
        head = f"Not resolved: ConComm is highest {what} ({cm:.2f} ± {cs:.2f}) but within one standard deviation of {label} ({rm:.2f} ± {rs:.2f})"
    elif rm - cm > max(cs, rs):
        head = f"Does not hold: {label} leads {what} ({rm:.2f} ± {rs:.2f}) against ConComm's {cm:.2f} ± {cs:.2f}"
    else:
        head = (
            f"Does not hold, within noise: {label} is highest {what} ({rm:.2f} ± {rs:.2f}), ConComm {cm:.2f} ± {cs:.2f}"
        )
    return head + ref + "."


def best_learner(stats: dict, key: str = "last") -> tuple[str, float]:
    learners = {n: mean_std(s[key])[0] for n, s in stats.items() if s["kind"] != "reference"}
    learners = {n: m for n, m in learners.items() if m == m}
    if not learners:
        return "", float("nan")
    name = max(learners, key=learners.get)
    return name, learners[name]


def curve_figure(results: Path, exp: dict, variants: list[dict], figures: Path, key: str, ylabel: str, name: str):
    fig, ax = plt.subplots(figsize=(7, 4))
    for v in variants:
        runs = variant_runs(results, exp, v)
        if not runs:
            continue
        if v["kind"] == "reference":
            m, _ = mean_std([final(r, "avg_reward") for r in runs])
            ax.axhline(m, ls="--", lw=1, color="grey" if v["algo"] == "random" else "black", label=v["label"])
            continue
        n = min(len(r["rows"]) for r in runs)
        if n == 0:
            continue
        steps = np.array([row["step"] for row in runs[0]["rows"][:n]])
        ys = np.array([[row.get(key, np.nan) for row in r["rows"][:n]] for r in runs])
        m, s = ys.mean(0), ys.std(0)
        ax.plot(steps, m, label=f"{v['label']} ({len(runs)} seeds)")
        ax.fill_between(steps, m - s, m + s, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, figures, name)


def section_convergence(ctx: dict, exp: dict) -> tuple[str, str]:
    variants = exp["variants"]
    table, stats = learner_table(ctx["results"], exp, variants)
    fig = curve_figure(
        ctx["results"],
        exp,
        variants,
        ctx["figures"],
        "avg_reward",
        "execution-phase average step reward per vehicle",
        exp["name"],
    )
    verdict = ranking_verdict(stats, "last", f"over the last {LAST} evaluations")
    return f"![{exp['title']}]({fig})\n\n{table}", verdict


def section_execution(ctx: dict, exp: dict) -> tuple[str, str]:
    source = ctx["by_name"][exp["from"]]
    variants = source["variants"]
    table, stats = learner_table(ctx["results"], source, variants)
    names = [v["name"] for v in variants if v["name"] in stats]
    if not names:
        return table, "No finished runs: nothing to judge."
    path = section_bars(ctx, exp, stats, names, "fleet")
    verdict = ranking_verdict(stats, "final", "in the final execution phase")
    return f"![{exp['title']}]({path})\n\n{table}", verdict


def mean_intensity(config_toml: Path) -> tuple[np.ndarray, list] | tuple[None, list]:
    """The map's event level per cell, mean over the 24 hours, north row
    first, and its stations (x, y)."""
    try:
        import mobile_sensing._core as core
    except ImportError:
        return None, []
    with config_toml.open("rb") as f:
        world = tomllib.load(f).get("world", {})
    with tempfile.TemporaryDirectory() as tmp:
        core.save_map(json.dumps(world), str(Path(tmp) / "map.json"))
        m = json.loads((Path(tmp) / "map.json").read_text())
    levels = np.array(m["levels"], dtype=float).reshape(24, m["height"], m["width"]).mean(0)
    return levels[::-1], m["stations"]


def section_visits(ctx: dict, exp: dict) -> tuple[str, str]:
    source = ctx["by_name"][exp["from"]]
    grids, configs = [], []
    for run in seeds_of(ctx["results"] / exp["name"] / "concomm"):
        path = run / "visits.csv"
        if path.exists():
            grid = np.loadtxt(path, delimiter=",", ndmin=2)
            grids.append(grid / max(grid.sum(), 1.0))
            configs.append(ctx["results"] / source["name"] / "concomm" / run.name / "config.toml")
    if not grids:
        return "", "No heat maps were written: nothing to judge."
    visits = np.mean(grids, 0)
    intensity, stations = mean_intensity(configs[0]) if configs[0].exists() else (None, [])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), layout="constrained")
    h, w = visits.shape
    extent = (-0.5, w - 0.5, -0.5, h - 0.5)  # rows are north first: y grows upwards
    im = axes[0].imshow(visits, cmap="jet", extent=extent)
    axes[0].set_title(f"ConComm visits, {len(grids)} seeds (share of vehicle-steps)")
    fig.colorbar(im, ax=axes[0], fraction=0.046)
    corr = float("nan")
    if intensity is not None and intensity.shape == visits.shape:
        im = axes[1].imshow(intensity, cmap="jet", extent=extent)
        axes[1].set_title("mean event level over 24 h")
        fig.colorbar(im, ax=axes[1], fraction=0.046)
        corr = float(np.corrcoef(visits.ravel(), intensity.ravel())[0, 1])
    for ax in axes:
        if stations:
            ax.scatter([p[0] for p in stations], [p[1] for p in stations], marker="x", c="white", s=40, label="station")
        ax.set_xlabel("x (grid points, east)")
        ax.set_ylabel("y (grid points, north)")
    if stations:
        axes[0].legend(loc="lower right", fontsize=8)
    path = save(fig, ctx["figures"], exp["name"])
    stations = [
        r["summary"].get("diagnostics", {}).get("stations_used")
        for r in variant_runs(ctx["results"], source, {"name": "concomm"})
    ]
    stations = [s for s in stations if s is not None]
    used = f"{statistics.fmean(stations):.1f}" if stations else "?"
    top = np.sort(visits.ravel())[::-1]
    top_share = float(top[: max(1, top.size // 20)].sum())
    strength = "Holds" if corr >= 0.5 else "Holds weakly" if corr >= 0.2 else "Does not hold"
    verdict = (
        f"{strength} (r >= 0.5 holds, 0.2 to 0.5 weakly): visits correlate with the mean event "
        f"level at r = {corr:.2f}; the busiest 5% of grid points hold {100 * top_share:.0f}% of the visits, "
        f"and the fleet charges at {used} of the stations on average (x in the picture)."
    )
    table = "| quantity | value |\n|---|---|\n"
    table += f"| correlation of visits with mean event level | {corr:.3f} |\n"
    table += f"| share of visits in the busiest 5% of points | {100 * top_share:.1f}% |\n"
    table += f"| stations used (final evaluation, mean over seeds) | {used} |"
    return f"![{exp['title']}]({path})\n\n{table}", verdict


def section_bars(ctx: dict, exp: dict, stats: dict, names: list[str], xlabel: str) -> str:
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(names))
    for offset, key, color, label in (
        (-0.27, "sensing", "tab:red", "sensing"),
        (0.0, "penalty", "tab:blue", "battery penalty"),
        (0.27, "final", "tab:orange", "average reward"),
    ):
        ms = [mean_std(stats[n][key]) for n in names]
        ax.bar(x + offset, [m for m, _ in ms], 0.27, yerr=[s for _, s in ms], color=color, capsize=3, label=label)
    ax.set_xticks(x, [stats[n]["label"] for n in names], fontsize=8, rotation=15)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("per vehicle and step")
    ax.axhline(0, color="black", lw=0.5)
    ax.legend(fontsize=8)
    return save(fig, ctx["figures"], exp["name"])


def section_mi_weight(ctx: dict, exp: dict) -> tuple[str, str]:
    table, stats = learner_table(ctx["results"], exp, exp["variants"])
    names = [v["name"] for v in exp["variants"] if v["name"] in stats]
    if not names:
        return table, "No finished runs: nothing to judge."
    path = section_bars(ctx, exp, stats, names, "MI weight")
    last = {n: mean_std(stats[n]["last"]) for n in names}
    if "rho-0" not in last or "rho-1" not in last or len(last) < 3:
        return f"![{exp['title']}]({path})\n\n{table}", "Not every rho finished: nothing to judge."
    (zero, zs), (one, _) = last["rho-0"], last["rho-1"]
    middle = {n: ms for n, ms in last.items() if n not in ("rho-0", "rho-1")}
    best = max(middle, key=lambda n: middle[n][0])
    (bm, bs) = middle[best]
    collapsed = [stats[n]["label"] for n, (m, _) in last.items() if m < 0]
    if bm - zero > max(bs, zs):
        head = f"The gain holds: {stats[best]['label']} reaches {bm:.2f} ± {bs:.2f}, above rho = 0 ({zero:.2f} ± {zs:.2f}) by more than the spread"
    else:
        head = (
            f"The gain is not resolved: the best weight, {stats[best]['label']} ({bm:.2f} ± {bs:.2f}), is within the "
            f"spread of rho = 0 ({zero:.2f} ± {zs:.2f})"
        )
    tail = (
        f"; the loss at large weights holds: {', '.join(collapsed)} end below zero average reward"
        if collapsed
        else f"; rho = 1 reaches {one:.2f}"
    )
    verdict = head + tail + f" (last {LAST} evaluations)."
    return f"![{exp['title']}]({path})\n\n{table}", verdict


def section_cross_entropy(ctx: dict, exp: dict) -> tuple[str, str]:
    source = ctx["by_name"][exp["from"]]
    variants = [v for v in source["variants"] if v["name"] in ("concomm", "concomm-nomi")]
    path = curve_figure(
        ctx["results"], source, variants, ctx["figures"], "cross_entropy", "cross entropy (nats)", exp["name"]
    )
    lines = ["| variant | seeds | first evaluation with updates | last 10 evaluations |", "|---|---|---|---|"]
    ends = {}
    for v in variants:
        runs = variant_runs(ctx["results"], source, v)
        first = [
            next((r["cross_entropy"] for r in run["rows"] if r.get("updates", 0) > 0), float("nan")) for run in runs
        ]
        last = [last_mean(run, "cross_entropy") for run in runs]
        ends[v["name"]] = (mean_std(first)[0], mean_std(last)[0])
        lines.append(f"| {v['label']} | {len(runs)} | {fmt(first)} | {fmt(last)} |")
    first, last = ends.get("concomm", (float("nan"), float("nan")))
    nomi = ends.get("concomm-nomi", (float("nan"), float("nan")))[1]
    falls = last < first
    verdict = (
        f"{'The fall holds' if falls else 'Does not hold'}: ConComm's cross entropy goes from {first:.2f} to "
        f"{last:.2f} nats; but without the MI reward it ends at {nomi:.2f}, "
        f"{'lower still' if nomi < last else 'higher'}, so the fall "
        f"{'is not' if nomi < last else 'may be'} the MI reward's doing. Our variation network is a Gaussian "
        "density, so these are differential entropies (they can be negative): the paper's level of 1.0 is not "
        "comparable, only the trend."
    )
    return f"![{exp['title']}]({path})\n\n" + "\n".join(lines), verdict


def eval_stats(ctx: dict, exp: dict, variants: list[dict], mode: str = "normal") -> dict:
    stats = {}
    for v in variants:
        rows = []
        for run in seeds_of(ctx["results"] / exp["name"] / v["name"]):
            rows += [r for r in read_json_lines(run / "eval.jsonl") if r.get("messages", "normal") == mode]
        if rows:
            stats[v["name"]] = {
                "label": v["label"],
                "kind": v["kind"],
                "final": [r["avg_reward_per_vehicle_step"] for r in rows],
                "sensing": [r["sensing_per_vehicle_step"] for r in rows],
                "penalty": [r["penalty_per_vehicle_step"] for r in rows],
            }
    return stats


def eval_table(stats: dict, names: list[str], heading: str) -> str:
    lines = [f"| {heading} | seeds | sensing | penalty | avg reward |", "|---|---|---|---|---|"]
    for n in names:
        s = stats[n]
        lines.append(
            f"| {s['label']} | {len(s['final'])} | {fmt(s['sensing'])} | {fmt(s['penalty'])} | {fmt(s['final'])} |"
        )
    return "\n".join(lines)


def section_penalty(ctx: dict, exp: dict) -> tuple[str, str]:
    stats = eval_stats(ctx, exp, exp["variants"])
    names = [v["name"] for v in exp["variants"] if v["name"] in stats]
    if not names:
        return "", "No evaluations were written: nothing to judge."
    path = section_bars(ctx, exp, stats, names, "battery penalty c in training (evaluated with c = 40)")
    table = eval_table(stats, names, "trained with")
    sensing = [mean_std(stats[n]["sensing"])[0] for n in names]
    penalty = [mean_std(stats[n]["penalty"])[0] for n in names]
    falling = all(a >= b for a, b in zip(penalty, penalty[1:], strict=False))
    sensing_falls = sensing[0] >= sensing[-1]
    verdict = (
        f"From {stats[names[0]]['label']} to {stats[names[-1]]['label']} (evaluated at c = 40): the penalty goes "
        f"{penalty[0]:.2f} -> {penalty[-1]:.2f} ({'falling throughout, as claimed' if falling else 'not falling throughout'}); "
        f"sensing goes {sensing[0]:.2f} -> {sensing[-1]:.2f} "
        f"({'falling, as claimed' if sensing_falls else 'rising, against the claim'})."
    )
    return f"![{exp['title']}]({path})\n\n{table}", verdict


def section_scale(ctx: dict, exp: dict) -> tuple[str, str]:
    return section_convergence(ctx, exp)


def section_messages(ctx: dict, exp: dict) -> tuple[str, str]:
    parts, verdicts = [], []
    ablation = next((ev for ev in exp.get("evals", []) if "messages" in ev), None)
    if ablation is not None:
        v = {"name": ablation["variant"], "label": "ConComm", "kind": "native"}
        modes = ablation["messages"].split(",")
        stats = {m: eval_stats(ctx, exp, [v], m).get(v["name"]) for m in modes}
        stats = {m: s for m, s in stats.items() if s}
        if "normal" in stats:
            lines = ["| messages | seeds | avg reward | drop from normal |", "|---|---|---|---|"]
            base = stats["normal"]["final"]
            for m, s in stats.items():
                drops = [a - b for a, b in zip(base, s["final"], strict=False)]
                lines.append(f"| {m} | {len(s['final'])} | {fmt(s['final'])} | {fmt(drops)} |")
            parts.append("Execution-phase ablation of experiment 1's ConComm policies:\n\n" + "\n".join(lines))
            if "shuffle" in stats:
                drops = [a - b for a, b in zip(base, stats["shuffle"]["final"], strict=False)]
                m, s = mean_std(drops)
                verdicts.append(
                    f"shuffling the messages costs {m:.2f} ± {s:.2f} reward per vehicle-step "
                    f"({'the content matters' if m > 2 * s and m > 0.1 else 'their content carries little'})"
                )
    trained = exp.get("variants", [])
    if trained:
        table, stats = learner_table(ctx["results"], exp, trained)
        names = [v["name"] for v in trained if v["name"] in stats]
        if names:
            path = section_bars(ctx, exp, stats, names, "communication setting (training and execution)")
            parts.append(f"Training with a limited range or dropout:\n\n![{exp['title']}]({path})\n\n{table}")
            last = {n: mean_std(stats[n]["last"])[0] for n in names}
            verdicts.append(
                "over the last evaluations the communication settings span "
                f"{min(last.values()):.2f} to {max(last.values()):.2f} per vehicle-step"
            )
    verdict = ("Beyond the paper: " + "; ".join(verdicts) + ".") if verdicts else "No runs finished: nothing to judge."
    return "\n\n".join(parts), verdict


SECTIONS = {
    "convergence": section_convergence,
    "execution": section_execution,
    "visits": section_visits,
    "mi_weight": section_mi_weight,
    "cross_entropy": section_cross_entropy,
    "penalty": section_penalty,
    "scale": section_scale,
    "messages": section_messages,
}

DIFFERENCES = """\
- **Data.** The paper's Google traffic data is not available anywhere; these runs use the real
  Vienna street graph in `../shared/data/` (same 10 km box around (48.16, 16.33)), turned into
  event levels 0-4 by street class and length and a published hourly profile (docs/choices.md).
  These are our numbers on our world, never the paper's.
- **Choices the paper leaves open** (charging radius, observation layout, episode length, the MI
  estimator, the action mapping, ...) are the defaults of docs/choices.md (env `mobile_sensing_v1`).
- **Budget.** Steps per run and seeds are the budget's (above); the paper trains 50k+ steps with
  N = 12 and 600k+ with 128 vehicles.
"""


def write_report(results: Path, experiments: dict, all_experiments: dict, budget: dict, failed: list[str]) -> Path:
    results = Path(results)
    ctx = {
        "results": results,
        "figures": results / "figures",
        "by_name": {e["name"]: e for e in all_experiments.values()},
    }
    steps = f"{budget['steps']:,} env steps per run with 12 vehicles, {budget['scale_steps']:,} with 128"
    out = [
        "# ConComm experiments: report",
        "",
        f"Written by `scripts/reproduce --budget {budget['name']}` from the run folders under this folder; "
        "every number and figure below is read from the runs' `metrics.csv`, `summary.json` and "
        "`eval.jsonl` files (`python scripts/report.py` rewrites it).",
        "",
        f"- **Budget `{budget['name']}`:** {steps}; training seeds {budget['seeds']}; "
        "execution-phase evaluation on seeds 1000-1002 (docs/metrics.md), mean ± standard deviation over seeds.",
        "- **Map:** the Vienna street graph (`map = vienna`), `paper` scenario (12 vehicles, 40 x 40, 5 stations) "
        "unless an experiment says `scale` (128 vehicles, 80 x 80, 16 random stations).",
        "",
        "## Differences from the paper's setup",
        "",
        DIFFERENCES.rstrip("\n"),
        (
            f"- **Hyperparameters** are those `scripts/tune` chose, from `{budget['tuned']}`."
            if budget.get("tuned")
            else "- **Hyperparameters** are each learner's defaults (no `--tuned` file was given)."
        ),
        "",
    ]
    if failed:
        out += ["## Runs that failed", ""] + [f"- {line}" for line in failed] + [""]
    for number, exp in experiments.items():
        body, verdict = SECTIONS[exp["name"]](ctx, exp)
        out += [
            f"## {number}. {exp['title']}",
            "",
            f"*Config:* `experiments/{exp['file']}`.",
            "",
            f"**Paper's claim:** {exp['claim']}",
            "",
            f"**Here:** {verdict}",
            "",
            *([f"**What we checked:** {exp['checked']}", ""] if exp.get("checked") else []),
            body,
            "",
        ]
    path = results / "REPORT.md"
    results.mkdir(parents=True, exist_ok=True)
    from reproduce import write_atomically

    write_atomically(path, "\n".join(out))
    return path


def main(argv: list[str] | None = None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from reproduce import load_budget, load_experiments, select

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", default="results")
    p.add_argument("--budget", default="quick")
    p.add_argument("--experiments", default=None, help="comma-separated numbers (default: all)")
    a = p.parse_args(argv)
    all_experiments = load_experiments()
    wanted = [int(x) for x in a.experiments.split(",")] if a.experiments else None
    print(write_report(Path(a.results), select(all_experiments, wanted), all_experiments, load_budget(a.budget), []))
    return 0


if __name__ == "__main__":
    sys.exit(main())
