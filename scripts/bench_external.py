"""Trains every learner integrated with ``mobile_sensing_v1`` on the same
world, for the same env-step budget and seeds, and compares them in one
table and one chart: env steps per second through each library, wall time,
and the execution-phase reward (docs/metrics.md) at equal env steps, next
to the native ConComm and the greedy and random fleets.

    python scripts/bench_external.py [--budget smoke|quick|full] [--out DIR] [--learners native,sb3,torchrl,rllib,agilerl,benchmarl,tianshou]

Each learner runs as its own command, the one a user would type
(``concomm train``, ``python -m concomm_integrations.sb3``,
``python -m concomm_integrations.torchrl``), one at a time, and
writes its run folder under ``DIR/<learner>/<seed>/``; the table is
``DIR/bench_external.md`` and the chart ``DIR/bench_external.png``.
"Env steps per second" is the whole run's env steps over its wall time,
evaluations included (every learner evaluates at the same cadence with the
same protocol). Finished runs (``summary.json`` present) are reused, so an
interrupted benchmark resumes.

SB3 (with SuperSuit) and TorchRL run in the interpreter that runs this
script (the test venv holds them); they are the default. A library whose
pins clash with that venv runs in a venv of its own, ``.venv-<learner>``,
made on first use (``pip install`` of its pins, so it needs PyPI once): it
is layered over the test venv (it sees the test venv's packages, the built
``mobile_sensing`` among them, and installs its own pins over them), which
makes it quick to create and keeps every library on one build of the
world. RLlib (it pins Gymnasium 1.2.2), AgileRL (it pins PettingZoo <
1.27 and TensorDict 0.13), BenchMARL (it pins TorchRL < 0.12) and Tianshou
(its extras) are such libraries: ask for them with
``--learners native,sb3,torchrl,rllib,agilerl,benchmarl,tianshou``.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import os
import statistics
import subprocess
import sys
import sysconfig
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: env steps, eval cadence, seeds, eval seeds and eval steps of each budget.
BUDGETS = {
    "smoke": {"steps": 400, "eval_every": 200, "seeds": [0], "eval_seeds": [1000], "eval_steps": 20},
    "quick": {"steps": 10_000, "eval_every": 2_000, "seeds": [0, 1], "eval_seeds": [1000, 1001, 1002], "eval_steps": 200},
    "full": {"steps": 30_000, "eval_every": 2_000, "seeds": [0, 1, 2], "eval_seeds": [1000, 1001, 1002], "eval_steps": 200},
}  # fmt: skip

LEARNERS = ("native", "sb3", "torchrl", "rllib", "agilerl", "benchmarl", "tianshou")
#: The learners that run without a venv of their own (the default).
DEFAULT_LEARNERS = ("native", "sb3", "torchrl")
LABELS = {
    "native": "ConComm (native Rust)",
    "sb3": "SB3 PPO (SuperSuit)",
    "torchrl": "TorchRL MAPPO",
    "rllib": "RLlib PPO (shared policy)",
    "agilerl": "AgileRL IPPO (shared policy)",
    "benchmarl": "BenchMARL MAPPO",
    "tianshou": "Tianshou PPO (shared policy)",
}
MODULES = {
    "sb3": "concomm_integrations.sb3",
    "torchrl": "concomm_integrations.torchrl",
    "rllib": "concomm_integrations.rllib",
    "agilerl": "concomm_integrations.agilerl",
    "benchmarl": "concomm_integrations.benchmarl",
    "tianshou": "concomm_integrations.tianshou",
}


def overlay_pins(learner: str) -> list[str] | None:
    """The pins of a library that needs a venv of its own (None: it runs in
    this interpreter). RLlib is kept at this venv's Ray, so Ray's core is
    the one the test venv has."""
    if learner == "rllib":
        return [f"ray[rllib]=={metadata.version('ray')}", "gymnasium==1.2.2"]
    if learner == "agilerl":
        # AgileRL pins PettingZoo < 1.27 and TensorDict 0.13 (the test venv has
        # TorchRL's newer one); it takes PyTorch from the test venv. Its
        # algorithms import peft, which it lists only in its LLM extra.
        return ["agilerl==2.58.0", "peft==0.21.0"]
    if learner == "benchmarl":
        # BenchMARL 1.5 pins TorchRL < 0.12 (the test venv has 0.15).
        return ["benchmarl==1.5.2", "torchrl==0.11.1"]
    if learner == "tianshou":
        # No clash, but numba, tensorboard and more that the test venv does not need.
        return ["tianshou==2.1.0"]
    return None


def python_for(learner: str) -> str:
    """The interpreter that runs ``learner``: this one, or its own venv
    ``.venv-<learner>`` layered over this one (made on first use)."""
    pins = overlay_pins(learner)
    if pins is None:
        return sys.executable
    venv_dir = ROOT / f".venv-{learner}"
    python = venv_dir / "bin" / "python"
    done = venv_dir / "installed.txt"
    if done.exists():
        return str(python)
    # Two sweep trials of one library may ask at once: one makes it, the other waits.
    with (ROOT / f".venv-{learner}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            make_overlay_venv(learner, venv_dir, pins)
    return str(python)


def make_overlay_venv(learner: str, venv_dir: Path, pins: list[str]) -> None:
    """``venv_dir`` layered over this interpreter's packages, with ``pins``
    installed over them; ``installed.txt`` marks it finished."""
    python = venv_dir / "bin" / "python"
    done = venv_dir / "installed.txt"
    print(f"making {venv_dir} for {LABELS[learner]}: pip install {' '.join(pins)} (once)", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv_dir)], check=True)
    site_of = [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
    own_site = Path(subprocess.run(site_of, check=True, capture_output=True, text=True).stdout.strip())
    base_site = sysconfig.get_paths()["purelib"]
    # After the venv's own site-packages: its own pins win over the base's.
    (own_site / "zz_base_venv.pth").write_text(f"import site; site.addsitedir({base_site!r})\n")
    installed = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-cache-dir", *pins])
    if installed.returncode != 0:
        raise RuntimeError(
            f"could not install {' '.join(pins)} into {venv_dir} (pip exit {installed.returncode}); "
            "it needs PyPI once: check the network, then run again"
        )
    done.write_text("\n".join(pins) + "\n")


def concomm_binary() -> Path:
    binary = ROOT / "target" / "release" / "concomm"
    subprocess.run(["cargo", "build", "--release", "-q", "--bin", "concomm"], cwd=ROOT, check=True)
    return binary


def eval_config(budget: dict, out: Path) -> Path:
    """A config file with the budget's evaluation protocol, for every learner."""
    seeds = ", ".join(str(s) for s in budget["eval_seeds"])
    text = f"eval_every = {budget['eval_every']}\neval_seeds = [{seeds}]\neval_steps = {budget['eval_steps']}\n"
    path = out / "eval.toml"
    path.write_text(text)
    return path


def command(learner: str, seed: int, budget: dict, run: Path, binary: Path, cfg: Path) -> list[str]:
    steps = str(budget["steps"])
    if learner == "native":
        return [
            str(binary), "train", "--seed", str(seed), "--steps", steps, "--out", str(run), "--quiet", "--overwrite",
            "--config", str(cfg), "--set", "threads=1",
        ]  # fmt: skip
    return [
        python_for(learner), "-m", MODULES[learner], "--steps", steps, "--seed", str(seed), "--out", str(run),
        "--eval-every", str(budget["eval_every"]), "--eval-seeds", *map(str, budget["eval_seeds"]),
        "--eval-steps", str(budget["eval_steps"]),
    ]  # fmt: skip


def run_one(learner: str, seed: int, budget: dict, out: Path, binary: Path, cfg: Path, label: str) -> dict:
    run = out / learner / str(seed)
    summary = run / "summary.json"
    if not summary.exists():
        run.parent.mkdir(parents=True, exist_ok=True)
        log = run.parent / f"{seed}.log"
        print(f"{label} {LABELS[learner]}, seed {seed}, {budget['steps']} env steps (log: {log})", flush=True)
        started = time.perf_counter()
        with log.open("w") as f:
            done = subprocess.run(
                command(learner, seed, budget, run, binary, cfg),
                cwd=ROOT,
                stdout=f,
                stderr=subprocess.STDOUT,
                env={**os.environ, "OMP_NUM_THREADS": "1"},
            )
        if done.returncode != 0:
            raise SystemExit(f"{learner} seed {seed} failed (exit {done.returncode}); see {log}")
        (run / "bench_wall_s.txt").write_text(f"{time.perf_counter() - started:.3f}\n")
    else:
        print(f"{label} {LABELS[learner]}, seed {seed}: finished before, reused", flush=True)
    s = json.loads(summary.read_text())
    wall = float((run / "bench_wall_s.txt").read_text())
    return {"reward": s["avg_reward_per_vehicle_step"], "penalty": s["penalty_per_vehicle_step"],
            "steps": s["steps"], "wall": wall}  # fmt: skip


def reference(binary: Path, fleet: str, cfg: Path) -> float:
    out = subprocess.run(
        [str(binary), "reference", "--fleet", fleet, "--config", str(cfg), "--json"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)["avg_reward_per_vehicle_step"]


def mean_std(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.fmean(values):.2f} ± {statistics.pstdev(values):.2f}"


def chart(rows: list[tuple[str, list[dict]]], refs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [LABELS[k] for k, _ in rows]
    rewards = [statistics.fmean(r["reward"] for r in runs) for _, runs in rows]
    rates = [statistics.fmean(r["steps"] / r["wall"] for r in runs) for _, runs in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.barh(names, rewards, color="tab:blue")
    for (name, value), style in zip(refs.items(), ("--", ":"), strict=False):
        a.axvline(value, ls=style, color="black", label=f"{name} fleet ({value:.1f})")
    a.legend(loc="lower left", fontsize=8)
    a.set_xlabel("execution-phase avg reward per vehicle and step")
    a.set_title("reward at equal env steps")
    b.barh(names, rates, color="tab:orange")
    b.set_xscale("log")
    b.set_xlabel("env steps / s, evaluations included (log)")
    b.set_title("speed through each library")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="quick", help="env steps and seeds (default quick)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_external"), help="folder for runs, table and chart")
    ap.add_argument(
        "--learners",
        default=",".join(DEFAULT_LEARNERS),
        help=f"comma-separated subset of {','.join(LEARNERS)} (default {','.join(DEFAULT_LEARNERS)}; "
        "rllib, agilerl, benchmarl and tianshou run in venvs of their own, made on first use)",
    )
    args = ap.parse_args(argv)
    learners = [x for x in args.learners.split(",") if x]
    unknown = [x for x in learners if x not in LEARNERS]
    if unknown or not learners:
        ap.error(f"unknown learner(s) {unknown}; expected a comma-separated subset of {','.join(LEARNERS)}")
    budget = BUDGETS[args.budget]
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    binary = concomm_binary()
    cfg = eval_config(budget, out)
    jobs = [(k, s) for k in learners for s in budget["seeds"]]
    results: dict[str, list[dict]] = {k: [] for k in learners}
    for i, (k, s) in enumerate(jobs, 1):
        try:
            results[k].append(run_one(k, s, budget, out, binary, cfg, f"[{i}/{len(jobs)}]"))
        except RuntimeError as err:  # a library's venv could not be made
            print(f"error: {err}", file=sys.stderr)
            return 2
    refs = {fleet: reference(binary, fleet, cfg) for fleet in ("greedy", "random")}
    lines = [
        f"`scripts/bench_external.py --budget {args.budget}`: `paper`, procedural map, {budget['steps']} env steps, "
        f"seeds {budget['seeds']}, eval seeds {budget['eval_seeds']} x {budget['eval_steps']} steps.",
        "",
        "| learner | avg reward (final) | penalty | env steps/s | wall s |",
        "|---|---|---|---|---|",
    ]
    rows = [(k, results[k]) for k in learners]
    for k, runs in rows:
        rate = [r["steps"] / r["wall"] for r in runs]
        lines.append(
            f"| {LABELS[k]} | {mean_std([r['reward'] for r in runs])} | {mean_std([r['penalty'] for r in runs])} "
            f"| {mean_std(rate)} | {mean_std([r['wall'] for r in runs])} |"
        )
    for fleet, value in refs.items():
        lines.append(f"| {fleet} fleet (no learning) | {value:.2f} | - | - | - |")
    table = "\n".join(lines) + "\n"
    (out / "bench_external.md").write_text(table)
    chart(rows, refs, out / "bench_external.png")
    print("\n" + table + f"\ntable: {out / 'bench_external.md'}, chart: {out / 'bench_external.png'}")
    bad = [k for k, runs in rows for r in runs if not math.isfinite(r["reward"])]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
