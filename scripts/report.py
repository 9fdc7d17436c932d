"""Write ``RESULTS/REPORT.md`` and its figures from the run folders alone.

    python scripts/report.py [--results results] [--budget quick] [--experiments 1,4]

``scripts/reproduce`` calls this after its runs; calling it again re-reads
every ``metrics.csv``, ``summary.json``, ``eval.jsonl`` and ``timing.json``
and rewrites the report, so a changed run changes the report. For every
experiment: the figure (PNG and SVG), a table per method with the
interquartile mean over seeds and its 95% stratified-bootstrap interval
(``scripts/stats.py``, the rliable protocol), whether its curve has levelled
off over the last 20% of its budget, the paper's claim beside ours, and one
sentence, computed from the intervals, on whether the claim holds here: it
"holds" only where the interval of the difference excludes 0. An
experiment with runs missing gets no verdict, and the report says it is
partial.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import tempfile
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import stats as rstats  # noqa: E402
from campaign import (  # noqa: E402
    CODE_OF_KIND,
    ROOT,
    code_differs,
    eval_variants,
    is_complete,
    load_budget,
    load_experiments,
    plan_trials,
    read_sittings,
    run_folder,
    select,
    status,
    trial_progress,
    write_atomically,
)

# The files of a run folder this report reads (and `campaigns/.gitignore`
# keeps in git), beside each results folder's `campaign.json`.
RUN_RECORDS = (
    "config.toml",
    "metrics.csv",
    "summary.json",
    "timing.json",
    "eval.jsonl",
    "visits.csv",
    "lagrangian.csv",
    "versions.json",
)
LAST = 10  # metrics rows averaged for "last 10 evaluations"
FLAT_SHARE = 0.2  # the share of the budget over which a curve must be flat
CMAP = "viridis"  # perceptual colour map of every heat map
BAND = "bands: 95% bootstrap interval of the mean over seeds"


# ------------------------------------------------------------ reading runs


def display_path(path: Path) -> str:
    """``path`` relative to the repository when it lies inside it."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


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
    """The figure as PNG and SVG, byte for byte the same for the same runs:
    no date in the metadata and fixed SVG element ids (matplotlib draws
    them at random), so a rewritten report changes only where a run did."""
    figures.mkdir(parents=True, exist_ok=True)
    with plt.rc_context({"svg.hashsalt": "concomm-report"}):
        fig.savefig(figures / f"{name}.png", dpi=110, bbox_inches="tight", metadata={"Software": None})
        fig.savefig(figures / f"{name}.svg", dpi=110, bbox_inches="tight", metadata={"Date": None})
    plt.close(fig)
    return f"figures/{name}.png"


# -------------------------------------------------------------- sections


def interval(values: list[float]) -> str:
    """IQM over seeds with its 95% stratified-bootstrap interval; one seed's
    number alone (a bootstrap of one value is no interval); or "-"."""
    values = [v for v in values if v == v]
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return rstats.estimate_iqm(values).text()


def curve_of(runs: list[dict], key: str = "avg_reward") -> tuple[np.ndarray, np.ndarray] | None:
    """The evaluations every seed has: (steps, one row per seed)."""
    n = min(len(r["rows"]) for r in runs) if runs else 0
    if n == 0:
        return None
    steps = np.array([row["step"] for row in runs[0]["rows"][:n]])
    ys = np.array([[row.get(key, np.nan) for row in r["rows"][:n]] for r in runs])
    return steps, ys


def finite_curve_of(runs: list[dict]) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`curve_of`, or None where some evaluation is missing or not finite."""
    curve = curve_of(runs)
    return curve if curve is not None and np.isfinite(curve[1]).all() else None


def flatness_of(runs: list[dict]) -> rstats.Flatness | None:
    curve = finite_curve_of(runs)
    return rstats.flatness(*curve, share=FLAT_SHARE) if curve is not None and len(runs) >= 2 else None


def dips_of(runs: list[dict]) -> rstats.Dips | None:
    curve = finite_curve_of(runs)
    return rstats.dips(*curve, skip=FLAT_SHARE) if curve is not None else None


def flat_text(f: rstats.Flatness | None) -> str:
    if f is None:
        return "-"
    return f"{f.change:+.2f} / {f.spread:.2f} ({'flat' if f.flat else 'rising' if f.change > 0 else 'falling'})"


def learner_table(results: Path, exp: dict, variants: list[dict]) -> tuple[str, dict]:
    lines = [
        "| method | seeds | avg reward, last 10 evals: IQM [95% CI] | final execution phase: IQM [95% CI] "
        "| sensing | penalty | env steps | last 20%: change / seed sd | dips: seeds (worst eval) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    table_stats = {}
    for v in variants:
        runs = variant_runs(results, exp, v)
        if not runs:
            lines.append(f"| {v['label']} | 0 | - | - | - | - | - | - | - |")
            continue
        st = table_stats[v["name"]] = {
            "final": [final(r, "avg_reward") for r in runs],
            "last": [last_mean(r) for r in runs],
            "sensing": [final(r, "sensing") for r in runs],
            "penalty": [final(r, "penalty") for r in runs],
            "kind": v["kind"],
            "label": v["label"],
            "flat": flatness_of(runs) if v["kind"] != "reference" else None,
            "dips": dips_of(runs) if v["kind"] != "reference" else None,
            "steps": max(int(r["summary"].get("steps", 0)) for r in runs),
        }
        # A reference fleet that moved the same on every seed has one evaluation, not an interval.
        st["one_number"] = v["kind"] == "reference" and len(set(st["final"])) == 1
        if st["one_number"]:
            lines.append(
                f"| {v['label']} | - | - | {rstats.mean(st['final']):.2f} | {rstats.mean(st['sensing']):.2f} | "
                f"{rstats.mean(st['penalty']):.2f} | 0 | - | - |"
            )
            continue
        last = interval(st["last"]) if v["kind"] != "reference" else "-"
        lines.append(
            f"| {v['label']} | {len(runs)} | {last} | {interval(st['final'])} | {fmt(st['sensing'])} | "
            f"{fmt(st['penalty'])} | {st['steps']:,} | {flat_text(st['flat'])} | "
            f"{st['dips'].text() if st['dips'] else '-'} |"
        )
    if any(st["one_number"] for st in table_stats.values()):
        lines += [
            "",
            "A reference fleet (no training) shown with one number moved the same on every training seed (its moves "
            "depend only on the evaluation seeds): one execution-phase evaluation, no interval.",
        ]
    return "\n".join(lines), table_stats


def table_of(ctx: dict, exp: dict, variants: list[dict]) -> tuple[str, dict]:
    """`learner_table` of an experiment's variants, computed once per report:
    experiment 1's table is also experiment 2's and a headline column, and
    each computation reads every run and draws the bootstrap again."""
    key = (exp["name"], tuple(v["name"] for v in variants))
    tables = ctx.setdefault("tables", {})
    if key not in tables:
        tables[key] = learner_table(ctx["results"], exp, variants)
    return tables[key]


def subjects_of(variants: list[dict]) -> list[str]:
    """The methods whose claim an experiment judges: the variants marked
    ``subject = true``, else the one named ``concomm``."""
    marked = [v["name"] for v in variants if v.get("subject")]
    return marked or ["concomm"]


def comparisons(table_stats: dict, key: str, subjects: list[str]) -> dict[str, dict[str, rstats.Comparison]]:
    """Each subject against every other learner (not the other subjects, not
    the reference fleets), over seeds."""
    learners = {n: s for n, s in table_stats.items() if s["kind"] != "reference" and s[key]}
    out = {}
    for subject in subjects:
        if subject not in learners:
            continue
        out[subject] = {
            other: rstats.compare(learners[subject][key], s[key])
            for other, s in learners.items()
            if other not in subjects
        }
    return out


def comparison_table(table_stats: dict, found: dict[str, dict[str, rstats.Comparison]]) -> str:
    lines = [
        "| method | against | IQM difference [95% CI] | P(method > other) [95% CI] | verdict |",
        "|---|---|---|---|---|",
    ]
    for subject, against in found.items():
        for other, c in against.items():
            lines.append(
                f"| {table_stats[subject]['label']} | {table_stats[other]['label']} | {c.difference.text()} "
                f"| {c.improvement.text()} | {c.verdict} |"
            )
    return "\n".join(lines)


def ranking_verdict(table_stats: dict, key: str, what: str, subjects: list[str] | None = None) -> tuple[str, str]:
    """Whether each subject (ConComm) leads every other learner on `key`: it
    holds only where the 95% interval of the IQM difference to every other
    learner lies above 0. Returns the sentence and the comparison table."""
    subjects = subjects or ["concomm"]
    found = comparisons(table_stats, key, subjects)
    if not found or not any(found.values()):
        return "No finished runs of the method and a rival to compare: nothing to judge.", ""
    sentences = []
    for subject, against in found.items():
        label = table_stats[subject]["label"]
        mine = rstats.estimate_iqm(table_stats[subject][key])
        reversed_ = [o for o, c in against.items() if c.verdict == "reversed"]
        open_ = [o for o, c in against.items() if c.verdict == "not resolved"]
        closest = min(against, key=lambda o: against[o].difference.value)
        c = against[closest]
        detail = (
            f"{table_stats[closest]['label']} differs by {c.difference.text()}, "
            f"P({label} > it) = {c.improvement.text()}"
        )
        if reversed_:
            names = ", ".join(table_stats[o]["label"] for o in reversed_)
            head = f"Does not hold for {label} ({mine.text()} {what}): {names} lead{'s' if len(reversed_) == 1 else ''} it beyond the interval"
        elif open_:
            names = ", ".join(table_stats[o]["label"] for o in open_)
            head = (
                f"Not resolved for {label} ({mine.text()} {what}): the interval of its difference to {names} includes 0"
            )
        else:
            head = f"Holds for {label} ({mine.text()} {what}): above every other learner, each interval of the difference above 0"
        sentences.append(f"{head}; closest: {detail}.")
        dips = table_stats[subject].get("dips")
        if dips and dips.seeds:
            sentences.append(
                f"Its training curve collapses and recovers in {dips.seeds} of {dips.judged} seeds "
                f"(an evaluation below half the final level after the first 20%, the lowest {dips.worst:.1f})."
            )
    greedy = table_stats.get("greedy", {}).get("final", [])
    tail = ""
    if greedy:
        level = rstats.mean(greedy)
        ratios = [
            f"{table_stats[s]['label']} {rstats.iqm(table_stats[s][key]) / level:.2f} x"
            for s in found
            if level > 0 and table_stats[s][key]
        ]
        tail = f" The greedy heuristic reaches {level:.2f}" + (f" ({'; '.join(ratios)} that)." if ratios else ".")
    return " ".join(sentences) + tail + oracle_share(table_stats, key), comparison_table(table_stats, found)


def oracle_share(table_stats: dict, key: str) -> str:
    """The map oracle's level and the share of it the best learner and each
    subject reach (IQMs on `key`): how far the learners are from what a
    fleet that knows the map gets. Empty without the oracle."""
    oracle = table_stats.get("oracle", {}).get("final", [])
    learners = {n: s for n, s in table_stats.items() if s["kind"] != "reference" and s[key]}
    if not oracle or not learners:
        return ""
    level = rstats.mean(oracle)
    if level <= 0:
        return f" The map oracle (privileged: it knows the map) reaches {level:.2f}."
    best = max(learners, key=lambda n: rstats.iqm(learners[n][key]))
    return (
        f" The map oracle (privileged: it knows the map) reaches {level:.2f}; the best learner here, "
        f"{learners[best]['label']}, {rstats.iqm(learners[best][key]) / level:.0%} of it."
    )


def levelling_verdict(table_stats: dict) -> str:
    """Which learners had not levelled off within the budget: those whose
    mean curve still moves over the last 20% by more than their seeds'
    spread there (the table's flatness column), named with the numbers."""
    judged = {n: s for n, s in table_stats.items() if s.get("flat") is not None}
    if not judged:
        return ""
    moving = [
        f"{s['label']} ({s['flat'].change:+.2f} against a seed sd of {s['flat'].spread:.2f})"
        for s in judged.values()
        if not s["flat"].flat
    ]
    if not moving:
        return f"Every learner here ({len(judged)}) had levelled off: flat over the last 20% of its budget."
    rising = sum(1 for s in judged.values() if not s["flat"].flat and s["flat"].change > 0)
    why = (
        " Each stands where its env steps (the env-steps column, fixed per method before the runs) left it, still "
        "improving: a verdict that names it may change with a longer budget."
        if rising == len(moving)
        else " Each method's env steps are fixed before the runs (the env-steps column); a curve still falling at its "
        "end was losing what it had learned, and a rising one would gain from more steps."
    )
    return (
        f"Not levelled off within the budget ({len(moving)} of {len(judged)}), their mean curve still moving over the "
        f"last 20% by more than the spread over seeds: {'; '.join(moving)}.{why}"
    )


def libraries_verdict(table_stats: dict) -> str:
    """Experiment 9's finding: the best external library and which did not
    learn to recharge, each native learner against that library and
    against the other natives (intervals of the IQM difference of the final
    execution phase), and the reference fleets' levels."""
    libraries = [n for n, s in table_stats.items() if s["kind"] == "external" and s["final"]]
    if not libraries:
        return "No external library finished: nothing to judge."
    best = max(libraries, key=lambda n: rstats.iqm(table_stats[n]["final"]))
    dry = [table_stats[n]["label"] for n in libraries if statistics.fmean(table_stats[n]["penalty"]) >= 1]
    verdict = (
        f"The best external library here is {table_stats[best]['label']} at "
        f"{rstats.estimate_iqm(table_stats[best]['final']).text()}; "
        + (
            f"{', '.join(dry)} did not learn to recharge (penalty >= 1)"
            if dry
            else "every library learned to recharge (penalty < 1)"
        )
    )
    natives = [n for n, s in table_stats.items() if s["kind"] == "native" and s["final"]]
    for n in natives:
        c = rstats.compare(table_stats[n]["final"], table_stats[best]["final"])
        verdict += (
            f"; {table_stats[n]['label']} against it: {c.difference.text()} (IQM difference), "
            f"P(native > library) = {c.improvement.text()}, {c.verdict}"
        )
    for i, n in enumerate(natives):
        for m in natives[i + 1 :]:
            c = rstats.compare(table_stats[n]["final"], table_stats[m]["final"])
            verdict += (
                f"; {table_stats[n]['label']} against {table_stats[m]['label']}: {c.difference.text()}, "
                f"P({table_stats[n]['label']} > {table_stats[m]['label']}) = {c.improvement.text()}, {c.verdict}"
            )
    verdict += "."
    greedy = table_stats.get("greedy", {}).get("final", [])
    if greedy and rstats.mean(greedy) > 0:
        level = rstats.mean(greedy)
        ratios = [f"{table_stats[n]['label']} {rstats.iqm(table_stats[n]['final']) / level:.2f} x" for n in natives]
        verdict += f" The greedy heuristic reaches {level:.2f}" + (f" ({'; '.join(ratios)} that)." if ratios else ".")
    return verdict + oracle_share(table_stats, "final")


def mean_band(ys: np.ndarray, reps: int = 1000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Per evaluation, the 95% bootstrap interval of the mean over seeds."""
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, ys.shape[0], size=(reps, ys.shape[0]))
    means = ys[rows].mean(1)
    return np.quantile(means, 0.025, axis=0), np.quantile(means, 0.975, axis=0)


#: How each reference fleet's level is drawn across a figure (curves and the libraries' bars).
REFERENCE_LINES = {"greedy": ("--", "black"), "random": (":", "grey"), "oracle": ("-.", "black")}


def curve_figure(results: Path, exp: dict, variants: list[dict], figures: Path, key: str, ylabel: str, name: str):
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    colours = plt.get_cmap("tab10")
    for i, v in enumerate(variants):
        runs = variant_runs(results, exp, v)
        if not runs:
            continue
        if v["kind"] == "reference":
            m = rstats.mean([final(r, "avg_reward") for r in runs])
            ls, colour = REFERENCE_LINES.get(v["algo"], ("--", "black"))
            ax.axhline(m, ls=ls, lw=1, color=colour, label=f"{v['label']} ({m:.1f})")
            continue
        curve = curve_of(runs, key)
        if curve is None:
            continue
        steps, ys = curve
        ax.plot(steps, ys.mean(0), color=colours(i % 10), label=f"{v['label']} ({len(runs)} seeds)")
        if len(runs) > 1 and np.isfinite(ys).all():
            low, high = mean_band(ys)
            ax.fill_between(steps, low, high, color=colours(i % 10), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{exp['title']}: mean over seeds; {BAND}", fontsize=9)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no finished runs yet", transform=ax.transAxes, ha="center", va="center")
    return save(fig, figures, name)


def section_convergence(ctx: dict, exp: dict) -> tuple[str, str]:
    variants = exp["variants"]
    table, stats = table_of(ctx, exp, variants)
    fig = curve_figure(
        ctx["results"],
        exp,
        variants,
        ctx["figures"],
        "avg_reward",
        "execution-phase average step reward per vehicle",
        exp["name"],
    )
    verdict, against = ranking_verdict(stats, "last", f"over the last {LAST} evaluations", subjects_of(variants))
    levelling = levelling_verdict(stats)
    body = "\n\n".join(part for part in (f"![{exp['title']}]({fig})", table, against) if part)
    return body, f"{verdict} {levelling}".strip()


def section_execution(ctx: dict, exp: dict) -> tuple[str, str]:
    source = ctx["by_name"][exp["from"]]
    variants = source["variants"]
    table, stats = table_of(ctx, source, variants)
    names = [v["name"] for v in variants if v["name"] in stats]
    if not names:
        return table, "No finished runs: nothing to judge."
    path = section_bars(ctx, exp, stats, names, "fleet")
    verdict, against = ranking_verdict(stats, "final", "in the final execution phase", subjects_of(variants))
    return "\n\n".join(part for part in (f"![{exp['title']}]({path})", table, against) if part), verdict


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
    im = axes[0].imshow(visits, cmap=CMAP, extent=extent)
    axes[0].set_title(f"ConComm visits, {len(grids)} seeds (share of vehicle-steps)")
    fig.colorbar(im, ax=axes[0], fraction=0.046)
    corr = float("nan")
    if intensity is not None and intensity.shape == visits.shape:
        im = axes[1].imshow(intensity, cmap=CMAP, extent=extent)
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


def section_bars(ctx: dict, exp: dict, table_stats: dict, names: list[str], xlabel: str) -> str:
    """Sensing, penalty and average reward per method: bars at the IQM over
    seeds, error bars its 95% stratified-bootstrap interval."""
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(names))
    for offset, key, color, label in (
        (-0.27, "sensing", "#440154", "sensing"),
        (0.0, "penalty", "#21918c", "battery penalty"),
        (0.27, "final", "#fde725", "average reward"),
    ):
        ests = [rstats.estimate_iqm(table_stats[n][key]) for n in names]
        err = np.array([[e.value - e.low for e in ests], [e.high - e.value for e in ests]])
        ax.bar(x + offset, [e.value for e in ests], 0.27, yerr=err, color=color, edgecolor="black", lw=0.4,
               capsize=3, label=label)  # fmt: skip
    ax.set_xticks(x, [table_stats[n]["label"] for n in names], fontsize=8, rotation=15)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("per vehicle and step (IQM over seeds)")
    ax.set_title("error bars: 95% stratified-bootstrap interval of the IQM over seeds", fontsize=9)
    ax.axhline(0, color="black", lw=0.5)
    ax.legend(fontsize=8)
    return save(fig, ctx["figures"], exp["name"])


def section_mi_weight(ctx: dict, exp: dict) -> tuple[str, str]:
    table, table_stats = table_of(ctx, exp, exp["variants"])
    names = [v["name"] for v in exp["variants"] if v["name"] in table_stats]
    if not names:
        return table, "No finished runs: nothing to judge."
    path = section_bars(ctx, exp, table_stats, names, "MI weight")
    last = {n: table_stats[n]["last"] for n in names}
    if "rho-0" not in last or "rho-1" not in last or len(last) < 3:
        return f"![{exp['title']}]({path})\n\n{table}", "Not every rho finished: nothing to judge."
    middle = {n: v for n, v in last.items() if n not in ("rho-0", "rho-1")}
    best = max(middle, key=lambda n: rstats.iqm(middle[n]))
    gain = rstats.compare(middle[best], last["rho-0"])
    label = table_stats[best]["label"]
    if gain.verdict == "holds":
        head = f"The gain holds: {label} is above rho = 0 by {gain.difference.text()} (IQM difference, 95% CI)"
    else:
        head = f"The gain is not resolved: the best weight, {label}, differs from rho = 0 by {gain.difference.text()}"
    head += f", P({label} > rho = 0) = {gain.improvement.text()}"
    drop = rstats.compare(last["rho-1"], middle[best])
    tail = (
        f"; the loss at rho = 1 holds: {drop.difference.text()} against {label}"
        if drop.verdict == "reversed"
        else f"; the loss at rho = 1 is not resolved ({drop.difference.text()} against {label})"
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


#: What `concomm eval --probe` predicts, in its JSON's names, and as the report says them.
PROBE_TARGETS = {
    "global_level": "map-wide event level",
    "local_level": "event level of its cell",
    "hour_cos": "hour (cos)",
    "hour_sin": "hour (sin)",
    "battery": "battery",
}


def probe_table(ctx: dict, exp: dict) -> tuple[str, str]:
    """The linear probes (`concomm eval --probe`) of each policy that learns
    messages: per target, how much held-out R² the received aggregate adds
    to the vehicle's own observation (what the messages bring that it cannot
    see), IQM over seeds with its interval."""
    rows, gains_by = [], {}
    for ev in (e for e in exp.get("evals", []) if e.get("probe")):
        label = next((v["label"] for v in eval_variants(exp, ev, ctx["by_name"])[1]), ev["variant"])
        found = []
        for run in seeds_of(ctx["results"] / exp["name"] / f"{ev['variant']}-{ev.get('tag', 'probe')}"):
            lines = [r for r in read_json_lines(run / "eval.jsonl") if "probe_r2" in r]
            found += [lines[-1]["probe_r2"]] if lines else []
        if not found:
            continue
        gains = {
            t: [p["observation+received"][t] - p["observation"][t] for p in found if t in p["observation"]]
            for t in PROBE_TARGETS
        }
        gains_by[label] = gains
        rows.append(f"| {label} | {len(found)} | " + " | ".join(interval(gains[t]) for t in PROBE_TARGETS) + " |")
    if not rows:
        return "", ""
    head = (
        "Linear probes of the messages (`concomm eval --probe`, ridge regressions fitted on the first half of 10 "
        "episodes and scored on the rest): the held-out R² that the received aggregate adds to the vehicle's own "
        "observation, per target, IQM over seeds [95% CI]. Above 0: the messages bring the vehicle something its "
        "observation does not hold.\n\n"
        "| policy | seeds | " + " | ".join(PROBE_TARGETS.values()) + " |\n|---|---|" + "---|" * len(PROBE_TARGETS)
    )
    carried = []
    for label, gains in gains_by.items():
        above = [PROBE_TARGETS[t] for t, g in gains.items() if g and rstats.estimate_iqm(g).low > 0]
        carried.append(f"{label}: {', '.join(above) if above else 'nothing resolved'}")
    verdict = "what the received messages add to the observation (probe R², interval above 0): " + "; ".join(carried)
    return head + "\n" + "\n".join(rows), verdict


def section_messages(ctx: dict, exp: dict) -> tuple[str, str]:
    parts, verdicts = [], []
    for ablation in (ev for ev in exp.get("evals", []) if "messages" in ev):
        source, chosen = eval_variants(exp, ablation, ctx["by_name"])
        label = next((w["label"] for w in chosen), "ConComm")
        v = {"name": ablation["variant"], "label": label, "kind": "native"}
        modes = ablation["messages"].split(",")
        by_mode = {m: eval_stats(ctx, exp, [v], m).get(v["name"]) for m in modes}
        by_mode = {m: s for m, s in by_mode.items() if s}
        if "normal" not in by_mode:
            continue
        lines = [
            "| messages | seeds | avg reward: IQM [95% CI] | drop from normal: IQM [95% CI] |",
            "|---|---|---|---|",
        ]
        base = by_mode["normal"]["final"]
        for m, s in by_mode.items():
            drops = [a - b for a, b in zip(base, s["final"], strict=False)]
            lines.append(f"| {m} | {len(s['final'])} | {interval(s['final'])} | {interval(drops)} |")
        parts.append(f"Execution-phase ablation of {source['name']}'s {label} policies:\n\n" + "\n".join(lines))
        if "shuffle" in by_mode:
            drops = [a - b for a, b in zip(base, by_mode["shuffle"]["final"], strict=False)]
            est = rstats.estimate_iqm(drops)
            positive = sum(d > 0 for d in drops)
            matters = "the content matters" if est.low > 0 else "no drop resolved"
            verdicts.append(
                f"shuffling {label}'s messages costs {est.text()} reward per vehicle-step "
                f"({matters}; {positive} of {len(drops)} seeds positive)"
            )
    probes, probe_verdict = probe_table(ctx, exp)
    if probes:
        parts.append(probes)
        verdicts.append(probe_verdict)
    trained = exp.get("variants", [])
    if trained:
        table, table_stats = table_of(ctx, exp, trained)
        names = [v["name"] for v in trained if v["name"] in table_stats]
        if names:
            path = section_bars(ctx, exp, table_stats, names, "communication setting (training and execution)")
            parts.append(f"Training with a limited range or dropout:\n\n![{exp['title']}]({path})\n\n{table}")
            last = {n: rstats.iqm(table_stats[n]["last"]) for n in names}
            verdicts.append(
                "over the last evaluations the communication settings span "
                f"{min(last.values()):.2f} to {max(last.values()):.2f} per vehicle-step"
            )
    verdict = ("Beyond the paper: " + "; ".join(verdicts) + ".") if verdicts else "No runs finished: nothing to judge."
    return "\n\n".join(parts), verdict


def vehicles_of(run: Path) -> int:
    """Vehicles of a run, from its config.toml (0 when unreadable)."""
    try:
        with (run / "config.toml").open("rb") as f:
            return int(tomllib.load(f)["world"]["num_vehicles"])
    except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError):
        return 0


def shield_pairs(ctx: dict, exp: dict) -> list[dict]:
    """Per policy (source experiment and variant), each seed's evaluation as
    trained (tag `free`) and behind the shield (tag `shield`), on the same
    episodes, with the vehicle-steps each covers."""
    groups = []
    for ev in exp.get("evals", []):
        if ev.get("tag") != "shield":
            continue
        if "reference" in ev:
            group = reference_pair(ctx, exp, ev)
            groups += [group] if group else []
            continue
        source, chosen = eval_variants(exp, ev, ctx["by_name"])
        for v in chosen:
            pairs = []
            for shielded in seeds_of(ctx["results"] / exp["name"] / f"{v['name']}-shield"):
                free = ctx["results"] / exp["name"] / f"{v['name']}-free" / shielded.name
                a, b = read_json_lines(free / "eval.jsonl"), read_json_lines(shielded / "eval.jsonl")
                if not (a and b):
                    continue
                n = vehicles_of(run_folder(ctx["results"], source, v) / shielded.name)
                pairs.append({"free": a[-1], "shield": b[-1], "vehicle_steps": b[-1]["episodes"] * b[-1]["steps"] * n})
            if pairs:
                groups.append({"source": source, "variant": v, "pairs": pairs})
    return groups


def reference_pair(ctx: dict, exp: dict, ev: dict) -> dict | None:
    """A reference fleet's one evaluation as trained ("free") and behind the
    shield, as a group of `shield_pairs` (its moves depend only on the
    episodes' seeds: one pair, not one per training seed)."""
    name = ev["reference"]
    free = read_json_lines(ctx["results"] / exp["name"] / f"{name}-free" / "0" / "eval.jsonl")
    shield = read_json_lines(ctx["results"] / exp["name"] / f"{name}-shield" / "0" / "eval.jsonl")
    if not (free and shield):
        return None
    row = shield[-1]
    pair = {"free": free[-1], "shield": row, "vehicle_steps": row["episodes"] * row["steps"] * row["vehicles"]}
    label = ev.get("label", name)
    return {"source": {"name": "reference"}, "variant": {"label": f"{label} ({ev['map']})"}, "pairs": [pair]}


def section_shield(ctx: dict, exp: dict) -> tuple[str, str]:
    """Each policy as trained and behind the shield: the depletion events the
    guarantee removes and the reward and sensing it costs."""
    groups = shield_pairs(ctx, exp)
    if not groups:
        return "", "No evaluations were written: nothing to judge."
    lines = [
        "| policy | seeds | avg reward as trained | behind the shield | change: IQM [95% CI] | sensing change (%) "
        "| depletion events per 10^6 vehicle-steps: as trained / shield | vehicle-steps behind the shield |",
        "|---|---|---|---|---|---|---|---|",
    ]
    events, steps, within, worst, best, policies = 0.0, 0, 0, None, None, 0
    behind = []  # policies trained behind the shield: their "as trained" runs without it
    for g in groups:
        free = [p["free"] for p in g["pairs"]]
        shield = [p["shield"] for p in g["pairs"]]
        reward_free = [r["avg_reward_per_vehicle_step"] for r in free]
        reward_shield = [r["avg_reward_per_vehicle_step"] for r in shield]
        change = [b - a for a, b in zip(reward_free, reward_shield, strict=True)]
        sensing = [
            100.0 * (b["sensing_per_vehicle_step"] - a["sensing_per_vehicle_step"]) / a["sensing_per_vehicle_step"]
            for a, b in zip(free, shield, strict=True)
        ]
        rate = lambda rows: statistics.fmean(r["depletions_per_million_vehicle_steps"] for r in rows)  # noqa: E731
        covered = sum(p["vehicle_steps"] for p in g["pairs"])
        events += sum(r["depletions_per_million_vehicle_steps"] * p["vehicle_steps"] / 1e6
                      for r, p in zip(shield, g["pairs"], strict=True))  # fmt: skip
        steps += covered
        sensing_iqm = rstats.iqm(sensing)
        trained_behind = trained_behind_shield(g["variant"])
        if trained_behind:
            behind.append((rate(free), rstats.iqm(reward_shield)))
        elif g["source"]["name"] != "reference":  # the 5% bound is on what trained policies sense
            policies += 1
            within += sensing_iqm >= -5.0
            worst = sensing_iqm if worst is None else min(worst, sensing_iqm)
            best = sensing_iqm if best is None else max(best, sensing_iqm)
        label = f"{g['source']['name']}: {g['variant']['label']}" + (" (as trained: without it)" * trained_behind)
        lines.append(
            f"| {label} | {len(change)} | {interval(reward_free)} | {interval(reward_shield)} | {interval(change)} "
            f"| {sensing_iqm:+.1f} | {rate(free):,.0f} / {rate(shield):,.0f} | {covered:,} |"
        )
    references = len(groups) - policies - len(behind)
    fleets = f"{policies + len(behind)} policies" + (
        f" and {references} reference fleet{'s' * (references > 1)}" if references else ""
    )
    verdict = f"Beyond the paper: behind the shield, {events:.0f} depletion events in {steps / 1e6:.2f} million vehicle-steps over {fleets}"
    if policies:
        # A shield can raise a policy's sensing (one that runs dry as trained keeps moving behind it):
        # the 5% bound is on what it costs, so the verdict names the largest loss and, apart, any gain.
        verdict += f"; {within} of {policies} policies lose at most 5% of the sensing they have as trained " + (
            f"(the largest loss {worst:+.1f}%" if worst < 0 else "(none loses any"
        )
        verdict += f"; the largest gain {best:+.1f}%)" if best > 5.0 else ")"
    if behind:
        # Trained behind the shield, a policy never pays for a flat battery: run without it, it shows
        # what it learned of recharging (the 5% bound does not apply: the shield is how it trained).
        verdict += (
            f"; the {len(behind)} trained behind the shield run dry on "
            + " and ".join(f"{r / 1e4:.0f}%" for r, _ in behind)
            + " of their vehicle-steps without it and reach "
            + " and ".join(f"{x:.2f}" for _, x in behind)
            + " behind it"
        )
    return "\n".join(lines), verdict + "."


def depletion_rate(run: dict) -> float:
    """Execution-phase depletion events per vehicle-step over a run's last
    10 evaluations: its penalty column over the price c it was evaluated at."""
    try:
        with (run["path"] / "config.toml").open("rb") as f:
            price = float(tomllib.load(f)["world"]["depletion_penalty"])
    except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError):
        return float("nan")
    return last_mean(run, "penalty") / price if price > 0 else float("nan")


def training_cost(run: dict) -> float:
    """The training fleet's depletion events per vehicle-step over the last
    20% of a run, exploration noise included: a Lagrangian run's
    `lagrangian.csv` rows there, any other run's `train_cost` column of
    `metrics.csv` (each row the mean since the row before); NaN for a run
    with neither (the column is newer than some runs, and the external
    libraries do not sum it)."""
    rows = read_rows(run["path"] / "lagrangian.csv") or read_rows(run["path"] / "metrics.csv")
    if not rows:
        return float("nan")
    start = 0.8 * rows[-1]["step"]
    costs = [r.get("train_cost", math.nan) for r in rows if r["step"] > start]
    return statistics.fmean(costs) if costs and all(c == c for c in costs) else float("nan")


def price_fitted_to(run: dict) -> str:
    """What a Lagrangian run's multiplier read and where it aimed (its
    `config.toml`): "training fleet, d" for the per-step ascent at the
    limit itself, "deployed policy, 0.8 d" for the execution signal aimed
    below it; "-" for a run priced by the penalty or a config that cannot
    be read."""
    try:
        with (run["path"] / "config.toml").open("rb") as f:
            cfg = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return "-"
    if not cfg.get("lagrangian", False):
        return "-"  # priced by the penalty: no multiplier
    reads = "deployed policy" if cfg.get("multiplier_signal", "training") == "execution" else "training fleet"
    aim = float(cfg.get("cost_aim", 1.0))
    return f"{reads}, {'d' if aim == 1.0 else f'{aim:g} d'}"


def trained_behind_shield(variant: dict) -> bool:
    """Whether a variant trains with `world.shield = "reserve"` (its
    evaluations "as trained" then run without the shield)."""
    return 'world.shield="reserve"' in variant.get("set", [])


def deployed_step(runs: list[dict]) -> str:
    """The mean step of the policies a variant's runs deploy (`summary.json`'s
    `deployed_step`, written under `deploy = "last-within-aim"`), or "last"."""
    steps = [r["summary"]["deployed_step"] for r in runs if "deployed_step" in r["summary"]]
    return f"{statistics.fmean(steps):,.0f}" if steps else "last"


def section_lagrangian(ctx: dict, exp: dict) -> tuple[str, str]:
    """The Lagrangian learner against its limit d: rewards priced at the
    world's c, and the execution phase's depletion rate against d, of the
    deployed policies on 100 episodes where the experiment played them."""
    table, table_stats = table_of(ctx, exp, exp["variants"])
    if not table_stats:
        return table, "No runs finished: nothing to judge."
    lines = [
        "| method | limit d | price fitted to, aimed at | policy deployed: step (mean over seeds) "
        "| depletion events per vehicle-step, deployed policy on 100 episodes: IQM [95% CI] "
        "| the same, last 10 evals: IQM [95% CI] | multiplier at the end (mean over seeds) "
        "| during training, last 20% (mean over seeds) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    verdicts = []
    # Each variant's deployed policies on the 100 episodes as trained, per vehicle-step.
    deployed_rates = {p["label"]: [x / 1e6 for x in p["depletions"]] for p in free_points(ctx, exp)}
    on_100, on_last_10 = "the deployed policy on 100 execution episodes", "the last 10 evaluations"
    reads = on_100 if any(deployed_rates.get(v["label"]) for v in exp["variants"]) else on_last_10
    for v in exp["variants"]:
        runs = variant_runs(ctx["results"], exp, v)
        if not runs:
            continue
        deployed = deployed_rates.get(v["label"])
        deployed_est = rstats.estimate_iqm(deployed) if deployed else None
        # Trained behind the shield, a policy's 100 episodes "as trained" run without it.
        without = " (without the shield)" * trained_behind_shield(v)
        rates = [depletion_rate(r) for r in runs]
        limits = {float(r["summary"]["cost_limit"]) for r in runs if "cost_limit" in r["summary"]}
        multipliers = [
            float(r["summary"]["lagrange_multiplier"]) for r in runs if "lagrange_multiplier" in r["summary"]
        ]
        d = limits.pop() if len(limits) == 1 else None
        est = rstats.estimate_iqm(rates) if all(x == x for x in rates) else None
        multiplier = f"{statistics.fmean(multipliers):.1f}" if multipliers else "-"
        training = [c for c in map(training_cost, runs) if c == c]
        during = f"{statistics.fmean(training):.5f}" if training else "-"
        limit = d if d is not None else "-"
        fitted = {price_fitted_to(r) for r in runs}
        fitted_text = fitted.pop() if len(fitted) == 1 else "mixed"
        lines.append(
            f"| {v['label']} | {limit} | {fitted_text} | {deployed_step(runs)} "
            f"| {deployed_est.text(5) + without if deployed_est else '-'} | {est.text(5) if est else '-'} "
            f"| {multiplier} | {during} |"
        )
        # The deployed policy on the 100 execution episodes where the experiment played them (the
        # policy a user runs, on episodes no choice of price or snapshot read); else the training
        # curve's last 10 evaluations.
        judged = deployed_est or est
        if d is not None and judged is not None:
            kept = "within it" if judged.high <= d else ("above it" if judged.low > d else "not resolved")
            verdicts.append(f"{v['label']}: {judged.value:.5f} against d = {d} ({kept})")
            read = on_100 if deployed_est else on_last_10
            verdicts[-1] += "" if read == reads else f" ({read})"
    verdict = (
        "Beyond the paper: the execution phase's depletion rate of each Lagrangian learner against its limit, "
        + f"{reads}: "
        + "; ".join(verdicts)
        + "."
        if verdicts
        else "No Lagrangian run finished: nothing to judge."
    )
    return table + "\n\n" + "\n".join(lines), verdict


def free_points(ctx: dict, exp: dict) -> list[dict]:
    """Per policy evaluated as trained (the evaluations tagged `free`), each
    seed's sensing and depletion events per 10^6 vehicle-steps."""
    points = []
    for ev in exp.get("evals", []):
        if ev.get("tag") != "free" or "reference" in ev:
            continue
        for v in eval_variants(exp, ev, ctx["by_name"])[1]:
            rows = [
                read_json_lines(run / "eval.jsonl")
                for run in seeds_of(ctx["results"] / exp["name"] / f"{v['name']}-free")
            ]
            rows = [r[-1] for r in rows if r]
            if rows:
                points.append({
                    "label": v["label"],
                    "lagrangian": "lagrangian=true" in v.get("set", []),
                    "sensing": [r["sensing_per_vehicle_step"] for r in rows],
                    "depletions": [r["depletions_per_million_vehicle_steps"] for r in rows],
                })  # fmt: skip
    return points


def tradeoff_figure(ctx: dict, exp: dict) -> str:
    """The analogue of Fig. 9 against the limit d: each policy's sensing
    against how often it runs dry, the penalty c's policies and the
    Lagrangian's on the same episodes (small dots: seeds; large: the mean)."""
    points = free_points(ctx, exp)
    if not points:
        return ""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    colours = plt.get_cmap(CMAP)(np.linspace(0.0, 0.9, len(points)))
    for p, colour in zip(points, colours, strict=True):
        marker = "s" if p["lagrangian"] else "o"
        ax.scatter(p["depletions"], p["sensing"], s=12, color=colour, alpha=0.5, marker=marker)
        ax.scatter([statistics.fmean(p["depletions"])], [statistics.fmean(p["sensing"])], s=70, color=colour,
                   marker=marker, edgecolor="black", lw=0.6, label=p["label"])  # fmt: skip
    ax.set_xlabel("depletion events per 10^6 vehicle-steps, as trained (execution phase)")
    ax.set_ylabel("sensing per vehicle and step")
    ax.set_title("sensing against running dry: squares learn the limit d, circles pay the penalty c\n"
                 "small marks: seeds; large: their mean (100 episodes per seed)", fontsize=9)  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, ctx["figures"], f"{exp['name']}_tradeoff")


def section_constraints(ctx: dict, exp: dict) -> tuple[str, str]:
    """Experiments 10 and 11 in one, on an experiment's own runs: the
    depletion rate of each learner against its limit, then each policy as
    trained and behind the shield, and a figure of sensing against the
    depletions of every policy evaluated as trained."""
    limits, limits_verdict = section_lagrangian(ctx, exp)
    shield, shield_verdict = section_shield(ctx, exp)
    shield_verdict = shield_verdict.removeprefix("Beyond the paper: ")
    figure = tradeoff_figure(ctx, exp)
    figure = f"![sensing against depletions: {exp['title']}]({figure})" if figure else ""
    body = "\n\n".join(part for part in (limits, shield, figure) if part)
    if not shield:
        return body, limits_verdict
    return body, f"{limits_verdict} {shield_verdict[:1].upper()}{shield_verdict[1:]}"


def run_timing(run: dict) -> tuple[float, float]:
    """(wall seconds, CPU seconds) a run took over all its sittings (timing.json)."""
    sittings = read_sittings(run["path"] / "timing.json")
    if not sittings:
        return float("nan"), float("nan")
    return sum(float(x.get("wall_s", 0)) for x in sittings), sum(float(x.get("cpu_s", 0)) for x in sittings)


def versions_line(ctx: dict, exp: dict) -> str:
    """The package versions each library's runs trained with (their
    `versions.json`), flagged where the runs of one library differ: a
    library's release is as much its code as its integration is."""
    parts, mixed = [], []
    for v in exp["variants"]:
        if v["kind"] != "external":
            continue
        found: dict[str, dict | None] = {}  # each distinct record (None: a run without one), by its JSON
        for run in variant_runs(ctx["results"], exp, v):
            try:
                record = json.loads((run["path"] / "versions.json").read_text())
            except (OSError, ValueError):
                record = None
            found[json.dumps(record, sort_keys=True)] = record
        if not found:
            continue
        if len(found) > 1:
            mixed.append(v["label"])
        shown = []
        for _, record in sorted(found.items()):
            if record is None:
                shown.append("not recorded")
                continue
            packages = ", ".join(f"{name} {ver or 'absent'}" for name, ver in record.get("packages", {}).items())
            shown.append(f"Python {record.get('python', '?')}, {packages}")
        parts.append(f"{v['label']}: {'; or '.join(shown)}")
    if not parts:
        return ""
    line = "**Versions** (each run's `versions.json`): " + ". ".join(parts) + "."
    if mixed:
        line += f" **The runs of {', '.join(mixed)} trained with more than one set of versions.**"
    return line


def section_libraries(ctx: dict, exp: dict) -> tuple[str, str]:
    """The external libraries beside the native learners at one env-step
    budget: the execution phase, whether they learned to recharge, their
    speed (env steps per second of the whole run, evaluations included) and
    wall time, and a figure with linear axes and the values on the bars."""
    variants = exp["variants"]
    table, table_stats = table_of(ctx, exp, variants)
    lines = [
        "| method | seeds | final execution phase: IQM [95% CI] | penalty | recharges (penalty < 1) "
        "| env steps | env steps/s | wall per run | CPU per run |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    speed = {}
    for v in variants:
        if v["name"] not in table_stats or v["kind"] == "reference":
            continue
        st = table_stats[v["name"]]
        runs = variant_runs(ctx["results"], exp, v)
        timing = [run_timing(r) for r in runs]
        walls = [w for w, _ in timing if w == w and w > 0]
        cpus = [c for _, c in timing if c == c and c > 0]
        rate = [
            int(r["summary"].get("steps", 0)) / w for r, (w, _) in zip(runs, timing, strict=True) if w == w and w > 0
        ]
        speed[v["name"]] = statistics.fmean(rate) if rate else float("nan")
        penalty = statistics.fmean(st["penalty"])
        lines.append(
            f"| {v['label']} | {len(runs)} | {interval(st['final'])} | {fmt(st['penalty'])} "
            f"| {'yes' if penalty < 1 else 'no'} | {st['steps']:,} "
            f"| {speed[v['name']]:.0f} | {statistics.fmean(walls) / 60 if walls else float('nan'):.1f} min "
            f"| {statistics.fmean(cpus) / 60 if cpus else float('nan'):.1f} min |"
        )
    names = [n for n in speed]
    if not names:
        return table, "No finished runs: nothing to judge."
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 0.55 * len(names) + 1.8), layout="constrained")
    labels = [table_stats[n]["label"] for n in names]
    ests = [rstats.estimate_iqm(table_stats[n]["final"]) for n in names]
    y = np.arange(len(names))
    colours = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, len(names)))
    err = np.array([[e.value - e.low for e in ests], [e.high - e.value for e in ests]])
    a.barh(y, [e.value for e in ests], xerr=err, color=colours, capsize=3)
    for i, e in enumerate(ests):
        # Beyond a positive bar's end; a negative bar's value right of 0, clear of the axis labels.
        a.text(max(e.value, 0.0), i, f" {e.value:.2f}", va="center", ha="left", fontsize=8)
    for ref, (style, colour) in REFERENCE_LINES.items():
        if ref in table_stats:
            value = rstats.mean(table_stats[ref]["final"])
            a.axvline(value, ls=style, color=colour, lw=1, label=f"{table_stats[ref]['label']} ({value:.1f})")
    a.axvline(0, color="grey", lw=0.5)
    a.set_yticks(y, labels, fontsize=8)
    a.set_xlabel("execution-phase avg reward per vehicle and step (IQM over seeds)")
    a.set_title("reward at equal env steps; error bars: 95% bootstrap interval", fontsize=9)
    if a.get_legend_handles_labels()[0]:  # no reference fleet finished: nothing to name
        a.legend(fontsize=7, loc="lower right")
    rates = [speed[n] for n in names]
    b.barh(y, rates, color=colours)
    for i, r in enumerate(rates):
        b.text(r, i, f" {r:.0f}", va="center", fontsize=8)
    b.set_yticks(y, labels, fontsize=8)
    b.set_xlabel("env steps / s through each library, evaluations included (linear)")
    b.set_title("speed, one thread per run", fontsize=9)
    path = save(fig, ctx["figures"], exp["name"])
    verdict = libraries_verdict(table_stats)
    verdict = f"{verdict} {levelling_verdict(table_stats)}".strip()
    versions = versions_line(ctx, exp)
    versions = f"\n\n{versions}" if versions else ""
    return f"![{exp['title']}]({path})\n\n" + "\n".join(lines) + f"{versions}\n\n{table}", verdict


SECTIONS = {
    "convergence": section_convergence,
    "execution": section_execution,
    "visits": section_visits,
    "mi_weight": section_mi_weight,
    "cross_entropy": section_cross_entropy,
    "penalty": section_penalty,
    "scale": section_scale,
    "messages": section_messages,
    "libraries": section_libraries,
    "shield": section_shield,
    "lagrangian": section_constraints,
    "constraints_procedural": section_constraints,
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


#: The experiments whose tables make the report's headline, with the
#: measure each one's verdict reads: (name, stats key, what it is).
HEADLINE = (
    ("convergence", "last", f"last {LAST} evaluations"),
    ("scale", "last", f"last {LAST} evaluations"),
    ("libraries", "final", "final execution phase"),
)
#: The markers around the headline table, in the report and in every doc
#: that repeats it (README.md, docs/results.md: `scripts/sync_docs.py`).
HEADLINE_BEGIN = "<!-- headline: written by scripts/report.py; scripts/sync_docs.py copies it -->"
HEADLINE_END = "<!-- /headline -->"
SCENARIO_VEHICLES = {"paper": 12, "scale": 128}


def variant_identity(v: dict) -> tuple:
    """What a run trains, whatever the experiment calls it: one headline row
    per identity, so experiment 9's "ConComm (native, best settings)" is
    experiment 1's "ConComm (best settings)"."""
    return (v["kind"], v["algo"], v.get("config", ""), tuple(v.get("set", ())))


def headline_section(ctx: dict, experiments: dict, complete: dict[str, bool]) -> list[str]:
    """One table of every method on the experiments that compare them all
    (`HEADLINE`): a row per method, a column per experiment, each cell the
    IQM [95% CI] over seeds of the measure that experiment's verdict reads
    (a reference fleet's one number). The README and docs/results.md carry
    a copy of it (`scripts/sync_docs.py`), so their numbers are these."""
    selected = {e["name"]: e for e in experiments.values()}
    columns, rows = [], {}
    for name, key, what in HEADLINE:
        exp = selected.get(name)
        if exp is None:
            continue
        _, table_stats = table_of(ctx, exp, exp["variants"])
        steps = [st["steps"] for st in table_stats.values() if st["kind"] != "reference"]
        place = f"{exp.get('map', '-')}, {SCENARIO_VEHICLES.get(exp.get('scenario', ''), '?')} vehicles"
        header = (
            place
            + (f", {min(steps):,} steps" if steps else "")
            + f" ([{exp['number']}](#{exp['number']}-{slug(exp['title'])}))"
            + ("" if complete.get(name, False) else ", partial")
        )
        columns.append((name, header, f"{place}: the {what}"))
        for v in exp["variants"]:
            row = rows.setdefault(variant_identity(v), {"label": v["label"], "cells": {}})
            st = table_stats.get(v["name"])
            if st is None:
                continue
            values = st["final"] if v["kind"] == "reference" else st[key]
            row["cells"][name] = f"{rstats.mean(values):.2f}" if st["one_number"] else interval(values)
    if not columns:
        return []
    lines = [
        "## Headline",
        "",
        "Every method on the experiments that compare them all, IQM over seeds [95% CI] of the measure each "
        "experiment's verdict reads: "
        + "; ".join(what for _, _, what in columns)
        + ". Reference fleets (no learning): their one evaluation. On-policy learners get more steps where they "
        "need them (their section's env-steps column); the sections below have the intervals of the differences "
        "and the verdicts.",
        "",
        HEADLINE_BEGIN,
        "| method | " + " | ".join(header for _, header, _ in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for row in rows.values():
        lines.append(f"| {row['label']} | " + " | ".join(row["cells"].get(name, "-") for name, _, _ in columns) + " |")
    lines += [HEADLINE_END, ""]
    return lines


def slug(title: str) -> str:
    """GitHub's anchor of a heading's text (lower case, punctuation dropped,
    spaces to hyphens)."""
    kept = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return kept.replace(" ", "-")


def planned_runs(results: Path, exp: dict, all_experiments: dict, budget: dict) -> list[dict]:
    """The runs an experiment's section reads, as reproduce plans them: its
    own variants', every run of an experiment it takes `from` (its own or an
    evaluation's), and only the named run of each `same_as`. (Regression: a
    `same_as` used to bring the whole experiment it names, so experiment 11,
    which reads experiment 1's ConComm, waited for experiment 1's attention
    rows before giving a verdict.)"""
    by_name = {e["name"]: e for e in all_experiments.values()}
    sources = {exp["name"], exp.get("from")} | {ev.get("from") for ev in exp.get("evals", [])}
    whole = [by_name[name] for name in sorted(sources - {None})]
    trials = plan_trials(dict(enumerate(whole)), budget, results, Path("."))
    for v in exp.get("variants", []):
        if "same_as" in v:
            other = by_name[v["same_as"].partition("/")[0]]
            folder = run_folder(results, exp, v)
            trials += [
                t for t in plan_trials({0: other}, budget, results, Path(".")) if Path(t["out"]).parent == folder
            ]
    unique = {t["id"]: t for t in trials}
    return list(unique.values())


def read_equivalent(results: Path) -> list[dict]:
    """The checks of `scripts/verify_code.py` (`RESULTS/equivalent.json`):
    commits whose code of a kind differs but whose runs came out the same."""
    path = Path(results) / "equivalent.json"
    try:
        return json.loads(path.read_text())["checks"] if path.exists() else []
    except (OSError, ValueError, KeyError, TypeError):
        return []


def kind_differs(kind: str, commits: set[str], equivalent: list[dict] | None = None) -> bool | None:
    """Whether the code of ``kind`` differs among ``commits`` (None: unknown).
    Commits are one code where git shows no change of that kind's code
    between them, or where a recorded check found them to give the same runs
    (`equivalent.json`); both join, so an older commit checked against a
    later one is one code with every commit of the later's code, whether or
    not any run was trained at the later commit itself (a check names the
    HEAD it ran at, which later sittings move past)."""
    checks = [c for c in equivalent or [] if c.get("kind") == kind and c.get("from") and c.get("to")]
    ends = {c[e] for c in checks for e in ("from", "to")} - set(commits)
    groups = {c: {c} for c in set(commits) | ends}

    def join(a: str, b: str) -> None:
        if groups[a] is not groups[b]:
            joined = groups[a] | groups[b]
            for c in joined:
                groups[c] = joined

    for check in checks:
        join(check["from"], check["to"])
    unknown = False
    ordered = sorted(groups)
    for i, a in enumerate(ordered):
        for b in ordered[i + 1 :]:
            if groups[a] is groups[b]:
                continue
            found = code_differs([a, b], paths=CODE_OF_KIND[kind])
            if found is False:
                join(a, b)
            elif found is None and a in commits and b in commits:
                unknown = True
    if len({id(groups[c]) for c in commits}) <= 1:
        return False
    return None if unknown else True


def code_warning(by_kind: dict[str, set[str]], equivalent: list[dict] | None = None) -> str:
    """Whether the runs of each kind come from one code: the part of the
    training code that kind computes with (`CODE_OF_KIND`) compared across
    the commits that trained it, commits that `scripts/verify_code.py`
    found to give the same runs counted as one."""
    found = {kind: kind_differs(kind, commits, equivalent) for kind, commits in sorted(by_kind.items())}
    differ = [kind for kind, d in found.items() if d is True]
    if differ:
        return f" **More than one commit trained the {', '.join(differ)} runs: they are not from one code.**"
    unknown = [kind for kind, d in found.items() if d is None]
    if unknown:
        return (
            f" **More than one commit trained the {', '.join(unknown)} runs, and whether their code differs is "
            "unknown.**"
        )
    parts = "; ".join(f"{kind} runs: {', '.join(CODE_OF_KIND[kind])}" for kind in found)
    text = (
        f" The training code of each kind of run ({parts}; less the crates' tests and benches) is the same at all "
        "of them"
    )
    # A check's later commit may have no runs of its own (a later sitting of
    # its code trained them again); its older one is a run commit.
    used = [c for c in equivalent or [] if c.get("kind") in by_kind and c.get("from") in by_kind[c["kind"]]]
    if not used:
        return text + "."
    shown = "; ".join(
        f"{c['kind']} `{str(c['from'])[:12]}` and `{str(c['to'])[:12]}`: {len(c.get('runs', []))} runs "
        + (f"trained again for {c['steps']:,} env steps or more" if c.get("steps") else "run again")
        + f" at the later gave the same files ({c.get('checked', '?')})"
        for c in used
    )
    return (
        text + ", or, where the code changed, gives the same runs: " + shown + " (`equivalent.json`, "
        "`scripts/verify_code.py`)."
    )


def commits_by_kind(trials: list[dict]) -> dict[str, set[str]]:
    """The commits that trained each kind of run among ``trials`` (their
    sittings' `timing.json`)."""
    by_kind: dict[str, set[str]] = {}
    for t in trials:
        for x in read_sittings(Path(t["out"]) / "timing.json"):
            by_kind.setdefault(t["kind"], set()).add(x.get("commit", "unknown"))
    return by_kind


def experiments_of_mixed_code(results: Path, experiments: dict, all_experiments: dict, budget: dict) -> list[str]:
    """The experiments whose runs (their own and those their sections read)
    of some kind come from more than one code, or from commits whose code
    cannot be compared: where a comparison inside one experiment is not
    within one code."""
    mixed = []
    equivalent = read_equivalent(results)
    for n, exp in experiments.items():
        by_kind = commits_by_kind(planned_runs(results, exp, all_experiments, budget))
        found = [kind_differs(kind, commits, equivalent) for kind, commits in by_kind.items() if len(commits) > 1]
        if any(d is not False for d in found):
            mixed.append(f"{n} ({exp['name']})")
    return mixed


def campaign_lines(
    results: Path,
    trials: list[dict],
    experiments: dict | None = None,
    all_experiments: dict | None = None,
    budget: dict | None = None,
) -> list[str]:
    """Commit, machine, wall time and CPU time of the runs the report reads;
    with the experiments, where the code of a kind differs across commits,
    which experiments hold runs of more than one code."""
    commits, cpu, hosts = {}, 0.0, {}
    by_kind = commits_by_kind(trials)
    for t in trials:
        for x in read_sittings(Path(t["out"]) / "timing.json"):
            commit = x.get("commit", "unknown")
            commits[commit] = commits.get(commit, 0) + 1
            hosts[x.get("host", "?")] = hosts.get(x.get("host", "?"), 0) + 1
        cpu += trial_progress(t)[2]
    sittings = read_sittings(results / "campaign.json")
    wall = sum(float(x.get("wall_s", 0)) for x in sittings)
    machines = {json.dumps(x.get("machine", {}), sort_keys=True) for x in sittings}
    lines = []
    if commits:
        shown = ", ".join(
            f"`{c[:12]}{'-dirty' if c.endswith('-dirty') else ''}` ({n} sittings)" for c, n in commits.items()
        )
        warn = ""
        if len(commits) > 1:
            warn = code_warning(by_kind, read_equivalent(results))
            if "not from one code" in warn and experiments is not None and budget is not None:
                mixed = experiments_of_mixed_code(results, experiments, all_experiments or experiments, budget)
                warn += (
                    f" Experiments {', '.join(mixed)} hold runs of more than one code: their comparisons are not "
                    "within one code."
                    if mixed
                    else " Within each experiment (its own runs and those it reads) each kind's runs are from one "
                    "code, so every comparison below is within one code."
                )
        lines.append(f"- **Code:** trained at commit {shown}.{warn}")
    if len(hosts) > 1:
        lines.append("- **Hosts:** " + ", ".join(f"{h} ({n} sittings)" for h, n in sorted(hosts.items())) + ".")
    for m in sorted(machines):
        m = json.loads(m)
        if m:
            # The vector extension, where the sitting recorded it: one CPU model name covers instances
            # whose timings differ by 2 x.
            simd = f" ({m['simd']})" if m.get("simd") else ""
            lines.append(
                f"- **Machine:** {m.get('cpu')}{simd}, {m.get('cores')} logical cores, {m.get('memory')}, {m.get('os')}."
            )
    if sittings:
        outcomes = ", ".join(x.get("outcome", "?") for x in sittings)
        lines.append(
            f"- **Time:** {wall / 3600:.2f} h of wall time over {len(sittings)} sittings of `scripts/reproduce` "
            f"({outcomes}); {cpu / 3600:.2f} CPU-hours in the training runs (their `timing.json`)."
        )
    return lines


def write_report(
    results: Path, experiments: dict, all_experiments: dict, budget: dict, failed: list[str], out: Path | None = None
) -> Path:
    """Writes ``OUT/REPORT.md`` and ``OUT/figures/`` (OUT: ``results`` unless
    given) from the run folders under ``results``; returns the report's path."""
    results = Path(results)
    out_dir = Path(out) if out is not None else results
    ctx = {
        "results": results,
        "figures": out_dir / "figures",
        "by_name": {e["name"]: e for e in all_experiments.values()},
    }
    trials = plan_trials(experiments, budget, results, Path("."))
    missing = [t["id"] for t in trials if not is_complete(t)]
    steps = f"{budget['steps']:,} env steps per run with 12 vehicles, {budget['scale_steps']:,} with 128"
    if budget.get("algo_steps"):
        steps += "; " + ", ".join(f"{a}: {n:,}" for a, n in budget["algo_steps"].items())
    if budget.get("library_steps", budget["steps"]) != budget["steps"]:
        steps += f"; external libraries {budget['library_steps']:,}"
    out = [
        "# ConComm experiments: report",
        "",
    ]
    if missing:
        out += [
            f"> **Partial:** {len(trials) - len(missing)} of {len(trials)} runs are complete. Experiments with runs "
            "missing show what has finished and give no verdict; run the same `scripts/reproduce` command again to "
            "resume.",
            "",
        ]
    out += [
        f"Written by `scripts/reproduce --budget {budget['name']}` from the run folders under "
        f"{'this folder' if out_dir == results else '`' + display_path(results) + '`'}; "
        "every number and figure below is read from the runs' `metrics.csv`, `summary.json`, `eval.jsonl` and "
        "`timing.json` files (`python scripts/report.py` rewrites it).",
        "",
        f"- **Budget `{budget['name']}`:** {steps}; training seeds {budget['seeds']} for the main comparisons, "
        f"{budget['sweep_seeds']} for the sweeps; execution-phase evaluation on seeds 1000-1002 (docs/metrics.md).",
        "- **Statistics:** per method the interquartile mean (IQM) over seeds with its 95% stratified-bootstrap "
        "interval, and the probability of improvement P(X > Y) with its interval (the rliable protocol, computed by "
        "`scripts/stats.py` from its definitions). A claim *holds* only where the interval of the IQM difference "
        "excludes 0. *Last 20%: change / seed sd* is the rise of the mean curve over the last 20% of the budget "
        "against the spread over seeds of their means there: *flat* when within it. A curve that collapses and "
        "recovers can be *flat* by that rule with a wide spread, so the last column (*dips*) counts the seeds with an "
        "evaluation after the first 20% of the budget below half their final level (the mean of their last 10), "
        "and gives the lowest such evaluation.",
        "- **Map:** as each experiment says: `paper` scenario (12 vehicles, 40 x 40, 5 stations) or `scale` "
        "(128 vehicles, 80 x 80, 16 random stations); `vienna` is the street graph, `procedural` the embedded city.",
        *campaign_lines(results, trials, experiments, all_experiments, budget),
        "",
    ]
    complete = {
        exp["name"]: all(is_complete(t) for t in planned_runs(results, exp, all_experiments, budget))
        for exp in experiments.values()
    }
    out += headline_section(ctx, experiments, complete)
    out += [
        "## Differences from the paper's setup",
        "",
        DIFFERENCES.rstrip("\n"),
        (
            f"- **Hyperparameters** are those `scripts/tune` chose, from `{budget['tuned']}`."
            if budget.get("tuned")
            else "- **Hyperparameters** are each learner's defaults (no `--tuned` file was given); rows marked "
            "*best settings* train with `configs/directional.toml`."
        ),
        "",
    ]
    if failed:
        out += ["## Runs that failed", ""] + [f"- {line}" for line in failed] + [""]
    for number, exp in experiments.items():
        body, verdict = SECTIONS[exp["name"]](ctx, exp)
        own = planned_runs(results, exp, all_experiments, budget)
        absent = [t["id"] for t in own if not is_complete(t)]
        if absent:
            verdict = (
                f"Partial: {len(own) - len(absent)} of {len(own)} runs finished (missing: {', '.join(absent[:4])}"
                f"{', ...' if len(absent) > 4 else ''}); no verdict until they do."
            )
        out += [
            f"## {number}. {exp['title']}",
            "",
            config_line(exp, ctx["by_name"]),
            "",
            f"**Paper's claim:** {exp['claim']}",
            "",
            f"**Here:** {verdict}",
            "",
            *([f"**What we checked:** {exp['checked']}", ""] if exp.get("checked") else []),
            body,
            "",
        ]
    out += time_section(results, trials, budget)
    path = out_dir / "REPORT.md"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomically(path, "\n".join(out))
    return path


def config_line(exp: dict, by_name: dict) -> str:
    """The experiment's file and where its runs trained. An experiment that
    trains nothing of its own (`from`, and its evaluations' `from`) names
    the experiments whose runs it reads, with their maps and scenarios,
    instead of a bare `-`."""
    head = f"*Config:* `experiments/{exp['file']}`; "
    if "map" in exp or "scenario" in exp:
        return head + f"map `{exp.get('map', '-')}`, scenario `{exp.get('scenario', '-')}`."
    names = [exp.get("from")] + [ev.get("from") for ev in exp.get("evals", [])]
    sources = [by_name[n] for n in dict.fromkeys(n for n in names if n in by_name)]
    if not sources:
        return head + "trains nothing of its own."
    places = [(s.get("map", "-"), s.get("scenario", "-")) for s in sources]
    places += [(ev["map"], ev.get("scenario", "-")) for ev in exp.get("evals", []) if "map" in ev]
    read = " and ".join(f"{s['number']} (`{s['name']}`)" for s in sources)
    where = "; ".join(f"map `{m}`, scenario `{sc}`" for m, sc in dict.fromkeys(places))
    return head + f"reads the runs of experiment{'s' if len(sources) > 1 else ''} {read}: {where}."


def time_section(results: Path, trials: list[dict], budget: dict) -> list[str]:
    """Where the CPU time went: `scripts/reproduce --status`'s tables (CPU
    seconds per 1,000 env steps by trial kind, CPU and wall hours by
    experiment) from the runs' `timing.json`, at as many trials at once as
    the last sitting's machine had cores."""
    sittings = read_sittings(results / "campaign.json")
    cores = int(sittings[-1].get("machine", {}).get("cores", 1) or 1) if sittings else 1
    text, _ = status(trials, cores, budget.get("prior_cpu_s_per_1k", {}))
    return [
        "## Where the time went",
        "",
        f"The training runs' CPU time from their `timing.json` (the extra evaluations and the driver not included), "
        f"by trial kind and by experiment; wall hours at {cores} trials at once, one per core of the last sitting's "
        "machine (`scripts/reproduce --status` prints the same tables while a campaign runs).",
        "",
        text,
        "",
    ]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--results", default="results")
    p.add_argument("--budget", default="quick")
    p.add_argument("--experiments", default=None, help="comma-separated numbers (default: all)")
    p.add_argument("--out", default=None, help="folder of REPORT.md and its figures (default: --results)")
    p.add_argument("--tuned", default=None, help="the --tuned file the runs trained with, named in the report")
    a = p.parse_args(argv)
    all_experiments = load_experiments()
    wanted = [int(x) for x in a.experiments.split(",")] if a.experiments else None
    budget = dict(load_budget(a.budget), tuned=a.tuned)
    experiments = select(all_experiments, wanted)
    print(write_report(Path(a.results), experiments, all_experiments, budget, [], Path(a.out) if a.out else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
