"""``python -m concomm_baselines train|eval ...``: the baselines from the shell,
writing the same run folder as ``concomm train`` (docs/metrics.md)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib

import mobile_sensing as ms
from mobile_sensing import wandb_log
from mobile_sensing.files import CONFIG_FILE_LIMIT, read_limited

from . import MADDPG, MAPPO
from .common import read_checkpoint

ALGOS = {"maddpg": MADDPG, "mappo": MAPPO}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m concomm_baselines", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train MADDPG or MAPPO")
    t.add_argument("--algo", choices=sorted(ALGOS), help="required unless --resume")
    t.add_argument("--steps", type=int, default=30_000, help="environment steps, summed over the vector env's worlds")
    t.add_argument("--seed", type=int, default=None, help="seed of the run (default: the config file's, else 0)")
    t.add_argument("--out", default=None, help="run folder (default results/ALGO)")
    t.add_argument("--config", default=None, help="TOML file: hyperparameters, and the world under [world]")
    t.add_argument("--num-envs", type=int, default=8, help="worlds stepped together")
    t.add_argument("--tensorboard", default=None, help="also log to TensorBoard in this folder (needs tensorboard)")
    t.add_argument(
        "--wandb",
        default=None,
        metavar="PROJECT",
        help="also log every metrics row to this Weights & Biases project (needs wandb, not a dependency)",
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the run in DIR from its checkpoint.pt, exactly (--steps may raise its length)",
    )
    t.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    t.add_argument(
        "--threads",
        type=int,
        default=1,
        help="PyTorch threads (default 1, so that trials side by side get one core each; PyTorch's own default, "
        "one per core, is far slower when other work shares the cores)",
    )
    e = sub.add_parser("eval", help="execution phase of a saved model")
    e.add_argument("--checkpoint", required=True)
    e.add_argument(
        "--json",
        action="store_true",
        help="print what `concomm eval --json` prints for a native policy (the sweep's extra evaluations read it)",
    )
    e.add_argument("--episodes", type=int, default=None, help="with --json: episodes (default: the run's eval seeds)")
    e.add_argument("--steps", type=int, default=None, help="with --json: steps per episode (default: the run's)")
    e.add_argument(
        "--shield", choices=["none", "reserve"], default=None, help="with --json: the world's battery shield"
    )
    e.add_argument("--penalty", type=float, default=None, help="with --json: price depletion at this c instead")
    a = p.parse_args(argv)
    try:
        if a.command == "train":
            if a.threads < 1:
                raise ValueError(f"--threads must be a positive integer, got {a.threads}")
            import torch

            torch.set_num_threads(a.threads)
        if a.command == "train" and a.resume:
            if a.algo or a.config or a.out or a.num_envs != 8:
                raise ValueError(
                    "--resume continues a run with its own config; only --steps, --threads and --quiet may be given"
                )
            path = os.path.join(a.resume, "checkpoint.pt")
            algo = read_checkpoint(path).get("algo")
            model = ALGOS[algo].resume(path)
            if a.steps < model.num_timesteps:
                raise ValueError(f"--steps {a.steps} is below the {model.num_timesteps} steps already trained")
            print(f"resuming {a.resume} at step {model.num_timesteps} of {a.steps}", file=sys.stderr)
            model.learn(a.steps, progress_bar=not a.quiet, out=a.resume)
            print(json.dumps(model.rows[-1] if model.rows else {}, indent=2))
        elif a.command == "train":
            if a.algo is None:
                raise ValueError("--algo is required (maddpg or mappo) unless --resume")
            hp, world = {}, {}
            if a.config:
                text = read_limited(a.config, CONFIG_FILE_LIMIT, "config").decode("utf-8", errors="strict")
                tree = tomllib.loads(text)
                world = tree.pop("world", {})
                tree.pop("algo", None)
                hp = tree
            if a.seed is not None:
                hp["seed"] = a.seed  # regression: the flag's default overwrote a seed from the config file
            env = ms.VectorEnv(a.num_envs, world.pop("scenario", "paper"), config=world)
            model = ALGOS[a.algo](env, **hp)
            if a.tensorboard:
                from stable_baselines3.common.logger import configure

                model.logger = configure(a.tensorboard, ["tensorboard"])
            callback, run = None, None
            if a.wandb:
                run = wandb_log.start(a.wandb, name=f"{a.algo}-seed{model.hp.get('seed', 0)}", config=dict(model.hp))
                logged = [0]

                def callback(_locals, _globals):
                    # Each metrics row once, as the loop appends it.
                    for row in model.rows[logged[0] :]:
                        wandb_log.log_row(run, row)
                    logged[0] = len(model.rows)
                    return True

            try:
                model.learn(a.steps, callback, not a.quiet, out=a.out or f"results/{a.algo}", overwrite=a.overwrite)
            finally:
                if run is not None:
                    callback(None, None)
                    run.finish()
            print(json.dumps(model.rows[-1] if model.rows else {}, indent=2))
        else:
            algo = read_checkpoint(a.checkpoint).get("algo")
            cls = ALGOS.get(algo)
            if cls is None:
                raise ValueError(f"{a.checkpoint!r} is not a baselines checkpoint (algo {algo!r})")
            extra = {"--episodes": a.episodes, "--steps": a.steps, "--shield": a.shield, "--penalty": a.penalty}
            if not a.json and any(v is not None for v in extra.values()):
                given = [k for k, v in extra.items() if v is not None]
                raise ValueError(f"{', '.join(given)} need --json (the plain output is the run's own evaluation)")
            model = cls.load(a.checkpoint)
            if not a.json:
                print(json.dumps(model.evaluate(), indent=2))
            else:
                world = {}
                if a.shield is not None:
                    world["shield"] = a.shield
                if a.penalty is not None:
                    if not (a.penalty >= 0 and a.penalty < float("inf")):
                        raise ValueError(f"--penalty: expected a finite battery penalty >= 0, got {a.penalty}")
                    world["depletion_penalty"] = a.penalty
                print(json.dumps(model.evaluate_as_concomm(a.episodes, a.steps, world)))
    except RecursionError:
        print("error: the config is nested too deeply to read (a TOML table inside itself hundreds of times)",
              file=sys.stderr)  # fmt: skip
        return 2
    except (ValueError, TypeError, OSError, FloatingPointError, tomllib.TOMLDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
