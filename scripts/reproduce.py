"""Reproduce the paper's evaluation (and our additions) on Ray Tune.

    scripts/reproduce --budget smoke|quick|full|paper [--experiments 1,4,...]
                      [--address HOST:PORT|auto] [--storage PATH]
                      [--results results] [--num-cpus N] [--report-only] [--status]

Every experiment is a TOML file in ``experiments/`` (its number is the
file's prefix); ``experiments/budgets.toml`` fixes the steps and seeds of
each budget. Each training run (native ``concomm train``, MADDPG, MAPPO, an
external library's trainer, the greedy, random and map-oracle reference
fleets) is one Tune trial using 1 CPU:

* a native run is a trial that starts the ``concomm`` binary and reports
  every new ``metrics.csv`` row to Tune as it appears;
* a baseline is a trial that trains in-process (resuming from its
  ``checkpoint.pt`` when it has one) and reports each row;
* an external library's run is a trial that starts the integration's own
  command (``python -m concomm_integrations.LIB``) in that library's
  interpreter (``scripts/bench_external.py``'s venvs), on one thread;
* a reference fleet is a trial that runs ``concomm reference`` (greedy,
  random) or, for the map oracle, ``scripts/map_oracle.py`` in-process.

A local sweep starts its own Ray instance (``ray.init(address="local")``,
``--num-cpus`` caps it); ``--address`` runs the same sweep on an existing
Ray cluster, where ``--results`` must then be a path every node shares
(see docs/reproduce.md). Run folders go to
``RESULTS/<experiment>/<variant>/<seed>/`` (the learners' own run-folder
schema, docs/metrics.md), each with ``timing.json`` (wall and CPU seconds
and the commit of every sitting that trained it). An interrupted sweep
resumes: finished runs (``summary.json`` present) are skipped, a native or
baseline run with a checkpoint continues from it; a failed trial is retried
once and then reported, never dropped. An interrupt (Ctrl-C) or a failure
writes the report marked partial, without verdicts for the experiments that
miss runs, and exits non-zero. After the runs, the extra evaluations (heat
map, message ablation, re-priced penalty) run, and ``scripts/report.py``
writes ``RESULTS/REPORT.md`` and its figures from the run folders' files
alone. ``--status`` prints what is done and an estimate of the time left.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from campaign import (  # noqa: E402 (the plan and the run folders' files)
    CODE_OF_KIND,
    ONE_THREAD,
    ROOT,
    TRAINING_CODE,
    eval_variants,
    flatten,
    is_complete,
    last_step,
    load_budget,
    load_experiments,
    load_tuned,
    metrics_rows,
    only_seeds,
    pathspec,
    plan_trials,
    read_sittings,
    run_folder,
    seeds_for,
    select,
    stale_runs,
    status,
    toml_literal,
    write_atomically,
)

# ------------------------------------------------------------- the trials


def concomm_binary() -> str:
    return os.environ.get("CONCOMM_BIN", str(ROOT / "target" / "release" / "concomm"))


def git_commit(root: Path = ROOT, paths: tuple[str, ...] = TRAINING_CODE) -> str:
    """The commit the code runs at, with ``-dirty`` when tracked files of the
    training code (``paths``, all of ``TRAINING_CODE`` unless given) differ
    from it (an edit to the docs or the report while a sweep runs changes no
    run), or ``unknown`` outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *pathspec(paths)],
                               cwd=root, capture_output=True, text=True, check=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def stamp_commits(trials: list[dict]) -> None:
    """Gives each trial the commit its ``timing.json`` records: that of the
    code its kind computes with (``CODE_OF_KIND``), so an edit of one
    library's integration while native runs train leaves them clean."""
    commits = {kind: git_commit(paths=paths) for kind, paths in CODE_OF_KIND.items()}
    for t in trials:
        t["commit"] = commits[t["kind"]]


def simd_level(flags: set[str]) -> str:
    """The widest vector extension among a CPU's ``flags`` (/proc/cpuinfo):
    two instances of one model name can differ here, and with it every
    timing (the `full` campaign's last sittings ran 2 x faster on an
    "AMD EPYC" with AVX-512 than its first on one with AVX2 only)."""
    for flag, level in (("avx512f", "avx512"), ("avx2", "avx2"), ("sse4_2", "sse4.2")):
        if flag in flags:
            return level
    return "unknown"


def machine() -> dict:
    """What ran it: CPU model and vector extension, logical cores, memory
    and OS, from /proc where there is one."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    # The first core's lines stand for all: every core of a VM reports the same.
    field = lambda name: next((x.split(":", 1)[1] for x in lines if x.startswith(name)), None)  # noqa: E731
    model = (field("model name") or platform.processor() or platform.machine()).strip()
    flags = set((field("flags") or "").split())
    try:
        mem_kb = next(
            int(x.split()[1]) for x in Path("/proc/meminfo").read_text().splitlines() if x.startswith("MemTotal")
        )
        memory = f"{mem_kb / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        memory = "unknown"
    return {"cpu": model, "simd": simd_level(flags), "cores": os.cpu_count(), "memory": memory,
            "os": f"{platform.system()} {platform.release()}", "host": platform.node()}  # fmt: skip


def cpu_seconds() -> float:
    """CPU seconds of this process and of its waited-for children so far."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def record_sitting(trial: dict, started: float, cpu_before: float, steps_before: int) -> None:
    """Appends this sitting (wall and CPU seconds, steps, commit, host) to the
    run folder's ``timing.json``: a resumed run keeps every sitting."""
    out = Path(trial["out"])
    path = out / "timing.json"
    sittings = read_sittings(path)
    sittings.append(
        {
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)),
            "wall_s": round(time.time() - started, 3),
            "cpu_s": round(cpu_seconds() - cpu_before, 3),
            "steps_before": steps_before,
            "steps_after": last_step(out),
            "commit": trial.get("commit", "unknown"),
            "host": platform.node(),
        }
    )
    timing = {"kind": trial["kind"], "algo": trial["algo"], "steps": trial["steps"], "sittings": sittings}
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(path, json.dumps(timing, indent=2))


def die_with_parent() -> None:
    """In a trial's child: be killed when the trial's thread goes (a lost
    node or a stopped actor leaves no trainer running under init)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the child outlives a killed actor, as before


def native_world_args(trial: dict) -> list[str]:
    args = ["--scenario", trial["scenario"], "--map", trial["map"]]
    if trial.get("config"):
        args += ["--config", trial["config"]]
    for item in trial["native_set"] + flatten("world.", trial["world"]):
        args += ["--set", item]
    return args


def run_child(trial: dict, cmd: list[str], env: dict, report) -> None:
    """Runs ``cmd`` with its output in ``<seed>.log`` beside the run folder,
    sending each new ``metrics.csv`` row to Tune as it appears."""
    out = Path(trial["out"])
    log = out.parent / f"{out.name}.log"
    sent = 0
    with log.open("a") as log_file:
        log_file.write(f"$ {' '.join(cmd)}\n")
        log_file.flush()
        child = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env, preexec_fn=die_with_parent)
        while True:
            done = child.poll() is not None
            rows = metrics_rows(out / "metrics.csv")
            for row in rows[sent:]:
                report(row)
            sent = max(sent, len(rows))
            if done:
                break
            time.sleep(1.0)
    if child.returncode != 0:
        tail = log.read_text().splitlines()[-5:]
        raise RuntimeError(
            f"{trial['id']}: {Path(cmd[0]).name} exited with {child.returncode}; log {log}:\n" + "\n".join(tail)
        )


def run_native(trial: dict, report) -> None:
    """``concomm train`` as a child process, continuing from its checkpoint."""
    out = Path(trial["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, CONCOMM_DATA_DIR=trial["data_dir"])
    if (out / "checkpoint.safetensors").exists():
        cmd = [concomm_binary(), "train", "--resume", str(out), "--steps", str(trial["steps"]), "--quiet"]
    else:
        cmd = [concomm_binary(), "train", "--algo", trial["algo"], "--seed", str(trial["seed"])]
        cmd += ["--steps", str(trial["steps"]), "--out", str(out), "--quiet", "--overwrite"]
        cmd += native_world_args(trial) + ["--set", "threads=1"]
    run_child(trial, cmd, env, report)
    if not trial.get("keep_replay", True) and is_complete(trial):
        prune_replays(out)


def prune_replays(out: Path) -> list[str]:
    """Deletes a finished native run's replay files (``replay-*.safetensors``,
    0.6 GB each at the default capacity), which only a resume needs; returns
    their names. Budgets with ``keep_replays = false`` do it: a pruned run
    can no longer be continued to more steps (delete its folder to train it
    again)."""
    gone = []
    for path in sorted(Path(out).glob("replay*.safetensors")):
        path.unlink()
        gone.append(path.name)
    return gone


def baseline_world(trial: dict) -> dict:
    """The world config of a Python trainer: the variant's overrides and the
    map (named as on the command line: env_core::config::named_map resolves it)."""
    from mobile_sensing import _core

    world = json.loads(json.dumps(trial["world"]))
    try:
        source, path = _core.named_map(trial["map"], trial["data_dir"])
    except ValueError as err:
        raise ValueError(f"{trial['id']}: {err}") from None
    world.setdefault("map", {}).update(source=source, **({"path": path} if path else {}))
    return world


def run_baseline(trial: dict, report) -> None:
    """MADDPG or MAPPO in this process, resumed from its ``checkpoint.pt``
    when it has one; each new metrics row goes to Tune."""
    import torch

    import mobile_sensing as ms
    from concomm_baselines import MADDPG, MAPPO

    torch.set_num_threads(1)
    cls = {"maddpg": MADDPG, "mappo": MAPPO}[trial["algo"]]
    checkpoint = Path(trial["out"]) / "checkpoint.pt"
    if checkpoint.exists():
        model = cls.resume(checkpoint)
    else:
        import shutil

        # The folder is this trial's own: a run that died before its first
        # checkpoint starts again from nothing.
        shutil.rmtree(trial["out"], ignore_errors=True)
        env = ms.VectorEnv(8, trial["scenario"], config=baseline_world(trial))
        model = cls(env, seed=trial["seed"], **trial["hp"])
    sent = [0]

    def forward_rows(_locals, _globals) -> bool:
        for row in model.rows[sent[0] :]:
            report({k: float(v) for k, v in row.items()})
        sent[0] = len(model.rows)
        return True

    model.learn(trial["steps"], callback=forward_rows, progress_bar=False, out=trial["out"], overwrite=True)
    forward_rows(None, None)


def library_python(library: str) -> str:
    """The interpreter of an external library (``bench_external``'s venvs)."""
    if str(ROOT / "scripts") not in sys.path:
        sys.path.insert(0, str(ROOT / "scripts"))  # a Ray worker starts without it
    import bench_external

    return bench_external.python_for(library)


def hp_args(hp: dict) -> list[str]:
    return [arg for key, value in hp.items() for arg in ("--hp", f"{key}={toml_literal(value)}")]


def run_external(trial: dict, report) -> None:
    """An external library's own training command, in its interpreter, on one
    thread; a run that was interrupted starts again (the integrations do not
    resume), in its own folder."""
    import shutil

    out = Path(trial["out"])
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    world_file = out.parent / f"{out.name}.world.json"
    write_atomically(world_file, json.dumps(baseline_world(trial)))
    ev = trial["eval"]
    cmd = [library_python(trial["algo"]), "-m", f"concomm_integrations.{trial['algo']}"]
    cmd += ["--steps", str(trial["steps"]), "--seed", str(trial["seed"]), "--out", str(out)]
    cmd += ["--scenario", trial["scenario"], "--config", str(world_file)]
    cmd += ["--eval-every", str(ev["eval_every"]), "--eval-steps", str(ev["eval_steps"])]
    if ev.get("eval_seeds"):
        cmd += ["--eval-seeds", *map(str, ev["eval_seeds"])]
    cmd += hp_args(trial["hp"])
    run_child(trial, cmd, dict(os.environ, **ONE_THREAD), report)


def oracle_summary(trial: dict) -> dict:
    """The map oracle (scripts/map_oracle.py, privileged: it reads the map)
    through the execution phase of the trial's world, as `concomm
    reference --json` writes a fleet's summary."""
    if str(ROOT / "scripts") not in sys.path:
        sys.path.insert(0, str(ROOT / "scripts"))  # a Ray worker starts without it
    import map_oracle

    import mobile_sensing as ms

    # The execution phase's length is the budget's (`eval_steps` of native_set), as for `concomm reference`.
    steps = [int(item.split("=", 1)[1]) for item in trial["native_set"] if item.startswith("eval_steps=")]
    eval_steps = steps[-1] if steps else map_oracle.EVAL_STEPS
    try:
        stats = map_oracle.evaluate(ms.parallel_env(trial["scenario"], **baseline_world(trial)), eval_steps=eval_steps)
    except ValueError as err:
        raise RuntimeError(f"{trial['id']}: the map oracle cannot run here: {err}") from None
    return {
        "algo": "oracle",
        "avg_reward_per_vehicle_step": stats["avg_reward"],
        "sensing_per_vehicle_step": stats["sensing"],
        "penalty_per_vehicle_step": stats["penalty"],
        "coverage": stats["coverage"],
        "depletions_per_million_vehicle_steps": stats["depletions_per_million"],
        "episodes": len(map_oracle.EVAL_SEEDS),
        "steps": eval_steps,
    }


def run_reference(trial: dict, report) -> None:
    """``concomm reference`` (the greedy and random fleets) or the map oracle:
    its result is the run's summary.json."""
    out = Path(trial["out"])
    if trial["algo"] == "oracle":
        summary = oracle_summary(trial)
    else:
        cmd = [concomm_binary(), "reference", "--fleet", trial["algo"], "--json", "--set", "threads=1"]
        cmd += native_world_args(trial)
        env = dict(os.environ, CONCOMM_DATA_DIR=trial["data_dir"])
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            raise RuntimeError(f"{trial['id']}: concomm reference failed: {done.stderr.strip()}")
        summary = json.loads(done.stdout.splitlines()[-1])
    summary.update(steps=0, seed=trial["seed"])
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(out / "summary.json", json.dumps(summary, indent=2))
    report({"avg_reward": summary["avg_reward_per_vehicle_step"], "step": 0.0})


RUNNERS = {"native": run_native, "baseline": run_baseline, "external": run_external, "reference": run_reference}


def trial_main(config: dict) -> None:
    """The Tune trainable: one run, its rows reported as they appear, its
    sitting's wall and CPU time recorded in the run folder. With
    ``node_dir`` (a cluster without a shared disk) the run folder lives on
    the trial's node and travels through Tune's storage (``Handoff``)."""
    from ray import tune

    trial = config["trial"]
    handoff = Handoff.start(trial, config["node_dir"]) if config.get("node_dir") else None
    if handoff is not None:
        trial = handoff.trial
    report = handoff.report if handoff is not None else tune.report
    if is_complete(trial):
        for row in metrics_rows(Path(trial["out"]) / "metrics.csv") or [{"step": 0.0}]:
            report(row)
        if handoff is not None:
            handoff.hand_off()
        return
    started, cpu_before = time.time(), cpu_seconds()
    steps_before = last_step(Path(trial["out"]))
    try:
        RUNNERS[trial["kind"]](trial, report)
    finally:
        if Path(trial["out"]).exists():
            record_sitting(trial, started, cpu_before, steps_before)
    if handoff is not None:
        handoff.hand_off()


# Names in a handed-off folder: the run folder and its trainer's log.
HANDOFF_RUN, HANDOFF_LOG = "run", "run.log"


class Handoff:
    """A run folder on its trial's own node, for a cluster without a shared
    disk: it lives under ``NODE_DIR/<node id>/<trial id>`` and goes to Tune's
    storage (``--storage``, which every node reaches) as the trial's
    checkpoint each time the run writes a checkpoint of its own, and at the
    end. A trial retried on another node after a node loss starts from its
    last hand-off (a native or baseline run then resumes from its
    checkpoint); the driver copies each trial's last hand-off into
    ``--results`` (``collect_handoffs``)."""

    def __init__(self, trial: dict, out: Path):
        self.trial = dict(trial, out=str(out))
        self.out = out
        self.log = out.parent / f"{out.name}.log"
        self.stamp = self.checkpoint_stamp()
        self.last_row: dict = {"step": 0.0}

    @classmethod
    def start(cls, trial: dict, node_dir: str) -> Handoff:
        """The node-local folder of ``trial``, restored from its last hand-off
        when Tune has one (a retry) and otherwise empty."""
        import shutil

        import ray
        from ray import tune

        out = Path(node_dir) / ray.get_runtime_context().get_node_id() / trial["id"]
        shutil.rmtree(out, ignore_errors=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        checkpoint = tune.get_checkpoint()
        if checkpoint is not None:
            with checkpoint.as_directory() as folder:
                unpack_handoff(Path(folder), out)
        return cls(trial, out)

    def checkpoint_stamp(self) -> tuple:
        files = [self.out / "checkpoint.safetensors", self.out / "checkpoint.pt"]
        return tuple(f.stat().st_mtime_ns if f.exists() else 0 for f in files)

    def report(self, row: dict) -> None:
        """Tune's report, with a hand-off when the run wrote a new checkpoint."""
        from ray import tune

        self.last_row = row
        stamp = self.checkpoint_stamp()
        if stamp != self.stamp:
            self.stamp = stamp
            self.hand_off()
        else:
            tune.report(row)

    def hand_off(self) -> None:
        """Reports the last row with the run folder as Tune's checkpoint. The
        files are linked, not copied, into the folder Tune uploads: every
        writer replaces its files by rename, so the links stay a consistent
        snapshot."""
        import tempfile

        from ray import tune

        with tempfile.TemporaryDirectory(dir=self.out.parent) as staging:
            staged = Path(staging)
            if self.out.exists():
                link_tree(self.out, staged / HANDOFF_RUN)
            if self.log.exists():
                (staged / HANDOFF_LOG).write_bytes(self.log.read_bytes())
            tune.report(self.last_row, checkpoint=tune.Checkpoint.from_directory(staging))


def link_tree(source: Path, target: Path) -> None:
    import shutil

    def link(src: str, dst: str) -> None:
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    shutil.copytree(source, target, copy_function=link)


def unpack_handoff(folder: Path, out: Path, log: Path | None = None) -> None:
    """A hand-off's run folder into ``out`` (replacing what was there) and its
    log beside it."""
    import shutil

    shutil.rmtree(out, ignore_errors=True)
    if (folder / HANDOFF_RUN).is_dir():
        shutil.copytree(folder / HANDOFF_RUN, out)
    if (folder / HANDOFF_LOG).exists():
        log = log or out.parent / f"{out.name}.log"
        shutil.copyfile(folder / HANDOFF_LOG, log)


def collect_handoffs(grid) -> int:
    """The driver's side: each trial's last hand-off into its run folder under
    ``--results``; returns how many were collected."""
    collected = 0
    for result in grid:
        if result.checkpoint is None:
            continue
        out = Path(result.config["trial"]["out"])
        out.parent.mkdir(parents=True, exist_ok=True)
        with result.checkpoint.as_directory() as folder:
            unpack_handoff(Path(folder), out)
        collected += 1
    return collected


# ------------------------------------------------------- extra evaluations


def plan_evals(experiments: dict[int, dict], all_experiments: dict[int, dict], budget: dict, results: Path):
    """``concomm eval`` calls on finished native runs, one per (eval, seed)."""
    by_name = {e["name"]: e for e in all_experiments.values()}
    calls = []
    for exp in experiments.values():
        for ev in exp.get("evals", []):
            if "reference" in ev:
                calls.append(reference_eval(exp, ev, budget, results))
                continue
            # Native runs by default; `kinds` adds the Python baselines (their
            # `eval --json` prints what concomm's does).
            source, variants = eval_variants(exp, ev, by_name)
            for variant in variants:
                for seed in seeds_for(source, budget):
                    run = run_folder(results, source, variant) / str(seed)
                    # `tag` keeps two evaluations of one run apart (with and without the shield).
                    folder = variant["name"] + (f"-{ev['tag']}" if ev.get("tag") else "")
                    out = results / exp["name"] / folder / str(seed)
                    args = ["--json"]
                    if "steps" in ev:
                        args += ["--steps", str(min(ev["steps"], budget["max_eval_steps"]))]
                    if "episodes" in ev:
                        args += [
                            "--episodes",
                            str(min(ev["episodes"], budget.get("max_eval_episodes", ev["episodes"]))),
                        ]
                    if "messages" in ev:
                        args += ["--messages", ev["messages"]]
                    if ev.get("probe"):
                        args += ["--probe"]
                    if "penalty" in ev:
                        args += ["--penalty", str(ev["penalty"])]
                    if "shield" in ev:
                        args += ["--shield", ev["shield"]]
                    if ev.get("heatmap"):
                        args += ["--heatmap", str(out / "visits.csv")]
                    calls.append({"run": run, "out": out, "args": args, "kind": variant["kind"]})
    return calls


def episode_seeds(episodes: int) -> list[int]:
    """The seeds of `concomm eval --episodes N`'s episodes: the default eval
    seeds, then 10000 + i for the i-th episode (learners/src/main.rs)."""
    first = [1000, 1001, 1002]
    return first[:episodes] + [10_000 + i for i in range(len(first), episodes)]


def reference_eval(exp: dict, ev: dict, budget: dict, results: Path) -> dict:
    """A reference fleet's evaluation (`concomm reference`): no run to read,
    and one result, since its moves depend only on each episode's seed."""
    episodes = min(ev["episodes"], budget.get("max_eval_episodes", ev["episodes"]))
    seeds = ", ".join(str(s) for s in episode_seeds(episodes))
    args = ["--json", "--scenario", ev["scenario"], "--map", ev["map"], "--set", "threads=1"]
    args += ["--set", f"eval_seeds=[{seeds}]"]
    if "shield" in ev:
        args += ["--set", f'world.shield="{ev["shield"]}"']
    folder = ev["reference"] + (f"-{ev['tag']}" if ev.get("tag") else "")
    return {
        "run": None,
        "out": results / exp["name"] / folder / "0",
        "args": args,
        "kind": "reference",
        "fleet": ev["reference"],
        "scenario": ev["scenario"],
    }


def run_reference_eval(call: dict, data_dir: Path) -> str | None:
    """Runs one reference fleet's evaluation into its eval.jsonl, with the
    fleet's vehicle count (the report counts vehicle-steps); returns a
    failure or None."""
    import mobile_sensing

    cmd = [concomm_binary(), "reference", "--fleet", call["fleet"], *call["args"]]
    env = dict(os.environ, CONCOMM_DATA_DIR=str(data_dir), **ONE_THREAD)
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        return f"{call['out']}: {' '.join(cmd)} failed: {done.stderr.strip()}"
    row = json.loads(done.stdout.splitlines()[-1])
    row["vehicles"] = len(mobile_sensing.parallel_env(call["scenario"]).possible_agents)
    call["out"].mkdir(parents=True, exist_ok=True)
    write_atomically(call["out"] / "eval.jsonl", json.dumps(row) + "\n")
    return None


def run_evals(calls: list[dict], data_dir: Path, complete: set[Path]) -> list[str]:
    """Runs the planned evaluations of the runs in ``complete`` that have none
    yet, or none since their last checkpoint; returns the failures. A run
    still training waits for a later sitting (regression: an interrupted
    sweep evaluated half-trained checkpoints). A campaign record
    (``campaigns/``) keeps a run's evaluation but not its checkpoint, so an
    evaluation without a checkpoint beside it is done, not a failure."""
    failures = []
    for call in calls:
        target = call["out"] / "eval.jsonl"
        if call.get("kind") == "reference":
            failure = None if target.exists() else run_reference_eval(call, data_dir)
            failures += [failure] if failure else []
            continue
        if call["run"] not in complete:
            continue
        baseline = call.get("kind") == "baseline"
        checkpoint = call["run"] / ("checkpoint.pt" if baseline else "checkpoint.safetensors")
        if target.exists() and (not checkpoint.exists() or target.stat().st_mtime >= checkpoint.stat().st_mtime):
            continue  # done after the run's last checkpoint: nothing new to evaluate
        if not checkpoint.exists():
            failures.append(f"{call['out']}: no checkpoint in {call['run']} (its training run failed?)")
            continue
        call["out"].mkdir(parents=True, exist_ok=True)
        evaluator = [sys.executable, "-m", "concomm_baselines"] if baseline else [concomm_binary()]
        cmd = [*evaluator, "eval", "--checkpoint", str(checkpoint), *call["args"]]
        env = dict(os.environ, CONCOMM_DATA_DIR=str(data_dir), **ONE_THREAD)
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            failures.append(f"{call['out']}: {' '.join(cmd)} failed: {done.stderr.strip()}")
            continue
        write_atomically(target, done.stdout)
    return failures


# ---------------------------------------------------------------- campaign


def campaign_file(results: Path) -> Path:
    return results / "campaign.json"


def record_campaign(results: Path, budget: str, started: float, cpu_before: float, outcome: str) -> None:
    """Appends this sitting of ``scripts/reproduce`` (its wall time, the CPU
    time of its trials, commit, machine, outcome) to ``RESULTS/campaign.json``,
    which the report sums up."""
    path = campaign_file(results)
    sittings = read_sittings(path)
    sittings.append(
        {
            "budget": budget,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(started)),
            "wall_s": round(time.time() - started, 1),
            "driver_cpu_s": round(cpu_seconds() - cpu_before, 1),
            "commit": git_commit(),
            "machine": machine(),
            "outcome": outcome,
        }
    )
    results.mkdir(parents=True, exist_ok=True)
    write_atomically(path, json.dumps({"sittings": sittings}, indent=2))


# ------------------------------------------------------------------ driver


def parse_args(argv: list[str] | None):
    p = argparse.ArgumentParser(
        prog="scripts/reproduce", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--budget", default="quick", help="smoke, quick, full or paper (experiments/budgets.toml); default quick"
    )
    p.add_argument("--experiments", default=None, help="comma-separated numbers, e.g. 1,4 (default: all)")
    p.add_argument("--results", default="results", help="folder of the run folders and REPORT.md (default results)")
    p.add_argument(
        "--address", default=None, help="an existing Ray cluster: HOST:PORT or auto (default: start a local one)"
    )
    p.add_argument(
        "--storage",
        default=None,
        help="Tune's own state, a path or a pyarrow URI such as s3://bucket/path (default RESULTS/_tune); "
        "with --node-dir, every node must reach it",
    )
    p.add_argument(
        "--node-dir",
        default=None,
        help="a cluster without a shared disk: each node writes its run folders under this local folder and "
        "hands them to --storage, from which the driver copies them into --results (docs/reproduce.md)",
    )
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray cluster (default: all)")
    p.add_argument("--data-dir", default=None, help="folder of vienna_street_edges.csv (default ../shared/data)")
    p.add_argument(
        "--seeds",
        default=None,
        help="comma-separated: train only these of the budget's seeds (a first look at a budget; "
        "the report then has fewer seeds)",
    )
    p.add_argument("--report-only", action="store_true", help="only rewrite REPORT.md and the figures")
    p.add_argument(
        "--evals-only",
        action="store_true",
        help="train nothing: run the extra evaluations of the runs that are complete, then write the report",
    )
    p.add_argument(
        "--status",
        action="store_true",
        help="print what is done, the CPU time per trial kind and the time left, then exit (runs nothing)",
    )
    p.add_argument(
        "--tuned",
        default=None,
        help="settings chosen by scripts/tune (e.g. experiments/tuned.toml); default: each learner's defaults. "
        "Runs already in --results that trained with other settings stop the driver: use a fresh --results",
    )
    a = p.parse_args(argv)
    if a.experiments is not None:
        try:
            a.experiments = [int(x) for x in a.experiments.split(",") if x.strip()]
        except ValueError:
            p.error(f"--experiments {a.experiments!r}: expected comma-separated numbers such as 1,4")
    if a.seeds is not None:
        try:
            a.seeds = [int(x) for x in a.seeds.split(",") if x.strip()]
        except ValueError:
            p.error(f"--seeds {a.seeds!r}: expected comma-separated seeds such as 0,1")
    if a.num_cpus is not None and a.num_cpus < 1:
        p.error(f"--num-cpus {a.num_cpus}: expected at least 1")
    return a


def run_sweep(
    trials: list[dict], name: str, address: str | None, num_cpus: int | None, storage: str, node_dir: str | None = None
) -> list[str]:
    """All trials on Ray Tune (one CPU each); returns the ids of the trials
    that failed twice (each is retried once). Without ``address`` it starts a
    Ray instance of its own, never one already running on the machine. With
    ``node_dir`` the run folders are written on each trial's node and reach
    ``--results`` through Tune's storage (``Handoff``)."""
    # No usage reports from a research sweep (and none possible offline).
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray
    from ray import tune

    # What a trial needs from the driver's environment, on every node.
    keep = ("CONCOMM_BIN", "CONCOMM_DATA_DIR", "CONCOMM_VENV", "RAY_USAGE_STATS_ENABLED")
    env_vars = {k: os.environ[k] for k in keep if k in os.environ}
    env_vars.update(ONE_THREAD)
    ray.init(
        address=address or "local",
        num_cpus=None if address else num_cpus,
        include_dashboard=False,
        runtime_env={"env_vars": env_vars},
    )
    if "://" not in storage:
        storage = str(Path(storage).resolve())
    tuner = tune.Tuner(
        tune.with_resources(trial_main, {"cpu": 1}),
        param_space={"trial": tune.grid_search(trials), "node_dir": node_dir},
        tune_config=tune.TuneConfig(
            trial_name_creator=lambda t: t.config["trial"]["id"].replace("/", "-"),
            trial_dirname_creator=lambda t: t.config["trial"]["id"].replace("/", "-"),
        ),
        run_config=tune.RunConfig(
            name=name,
            storage_path=storage,
            failure_config=tune.FailureConfig(max_failures=1),
            # A hand-off is a whole run folder: only the last one is needed.
            checkpoint_config=tune.CheckpointConfig(num_to_keep=1) if node_dir else None,
            verbose=1,
        ),
    )
    try:
        grid = tuner.fit()
        if node_dir:
            print(f"collected {collect_handoffs(grid)} run folders from Tune's storage ({storage})")
        failed = []
        for result in grid:
            if result.error is not None:
                failed.append(f"{result.config['trial']['id']}: {str(result.error).strip().splitlines()[-1]}")
    finally:
        ray.shutdown()
    return failed


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    try:
        all_experiments = load_experiments()
        budget = load_budget(a.budget)
        if a.seeds is not None:
            budget = only_seeds(budget, a.seeds)
        experiments = select(all_experiments, a.experiments)
    except (ValueError, OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    results = Path(a.results).resolve()
    data_dir = Path(a.data_dir or os.environ.get("CONCOMM_DATA_DIR") or ROOT.parent / "shared" / "data").resolve()
    try:
        tuned = load_tuned(a.tuned)
    except (OSError, tomllib.TOMLDecodeError) as err:
        print(f"error: --tuned {a.tuned}: {err}", file=sys.stderr)
        return 2
    trials = plan_trials(experiments, budget, results, data_dir, tuned)
    parallel = a.num_cpus or os.cpu_count() or 1
    # A finished run is skipped, so one trained with other settings than its
    # experiment now names would stand in the report for a run never made.
    stale = stale_runs(trials)
    stale_lines = [f"  {results / tid}: {'; '.join(found)}" for tid, found in stale.items()]
    if a.status:
        print(f"budget {a.budget}, results {results}")
        print(status(trials, parallel, budget.get("prior_cpu_s_per_1k", {}))[0])
        if stale:
            print(f"{len(stale)} runs trained with other settings than their experiment now names:")
            print("\n".join(stale_lines))
        return 0
    if stale:
        print(
            f"error: {len(stale)} run folders hold runs trained with other settings than their experiment now "
            "names (delete them to train them again, or give a fresh --results):\n" + "\n".join(stale_lines),
            file=sys.stderr,
        )
        return 2
    if any(t["map"] == "vienna" for t in trials) and not (data_dir / "vienna_street_edges.csv").exists():
        print(f"error: {data_dir / 'vienna_street_edges.csv'} not found (give --data-dir)", file=sys.stderr)
        return 2
    stamp_commits(trials)
    failed: list[str] = []
    interrupted = False
    if not a.report_only:
        started, cpu_before = time.time(), cpu_seconds()
        todo = [t for t in trials if not is_complete(t)]
        names = ", ".join(f"{n} {e['name']}" for n, e in experiments.items())
        print(f"budget {a.budget}: experiments {names}")
        print(
            f"{len(trials)} runs, {len(trials) - len(todo)} already complete (skipped), "
            + ("none trained (--evals-only)" if a.evals_only else f"{len(todo)} to run")
        )
        outcome = "finished"
        try:
            if todo and not a.evals_only:
                storage = a.storage or str(results / "_tune")
                failed = run_sweep(todo, f"reproduce-{a.budget}", a.address, a.num_cpus, storage, a.node_dir)
            missing = [t["id"] for t in trials if not is_complete(t)]
            if missing and not failed and not a.evals_only:
                # Ray Tune stops gracefully on Ctrl-C and returns: the files say what finished.
                interrupted = True
            # The runs the evaluations read may belong to experiments not selected.
            sources = plan_trials(all_experiments, budget, results, data_dir, tuned)
            complete = {Path(t["out"]) for t in sources if is_complete(t)}
            failed += run_evals(plan_evals(experiments, all_experiments, budget, results), data_dir, complete)
        except KeyboardInterrupt:
            interrupted = True
        if interrupted:
            outcome = "interrupted"
        elif failed:
            outcome = "failed"
        record_campaign(results, a.budget, started, cpu_before, outcome)
    from report import write_report

    report_path = write_report(results, experiments, all_experiments, dict(budget, tuned=a.tuned), failed)
    print(f"report: {report_path}")
    for line in failed:
        print(f"FAILED {line}", file=sys.stderr)
    missing = [t["id"] for t in trials if not is_complete(t)]
    if missing:
        print(
            f"{len(missing)} of {len(trials)} runs are not complete (the report is marked partial); "
            "run the same command again to resume",
            file=sys.stderr,
        )
    if interrupted:
        return 130
    return 1 if failed or missing else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
