"""BenchMARL on ``mobile_sensing_v1``: a BenchMARL task, so that BenchMARL's
own algorithms (MAPPO, IPPO, MADDPG, MASAC, ...) train on the world.

BenchMARL's PettingZoo task builds only PettingZoo's built-in envs, so this
module adds a task of its own: :class:`MobileSensingTask` (an enum with one
task, ``MOBILE_SENSING_V1``) and its :class:`MobileSensingClass`, which
builds the env with :func:`concomm_integrations.torchrl.make_env`
(TorchRL's ``PettingZooWrapper``, every vehicle in the group ``vehicle``,
continuous actions). The task's YAML, ``benchmarl_task.yaml`` beside this
file, holds the world's keyword arguments (those of
:func:`mobile_sensing.parallel_env`)::

    from concomm_integrations import benchmarl as ms_benchmarl
    task = ms_benchmarl.MobileSensingTask.MOBILE_SENSING_V1.get_from_yaml(ms_benchmarl.TASK_YAML)
    # ... then benchmarl.experiment.Experiment(task=task, algorithm_config=..., ...), as for any task

:func:`train` runs one such experiment with BenchMARL's algorithm defaults
and the budget settings of the TorchRL integration's MAPPO (batches of
1,000 env steps, minibatches of 250, 4 passes, rate 3e-4, one world), with
BenchMARL's own evaluation and loggers off: a callback scores the policy
with the native execution phase and writes the run folder of
docs/metrics.md instead (and BenchMARL's checkpoint under
``benchmarl/``).

BenchMARL 1.5 pins TorchRL < 0.12, which clashes with the test venv's
TorchRL: install it into a venv of its own::

    python -m venv .venv-benchmarl
    .venv-benchmarl/bin/pip install ./py-env "./integrations-py[benchmarl]"
    .venv-benchmarl/bin/python -m concomm_integrations.benchmarl --algorithm mappo --steps 20000 --out runs/benchmarl-mappo/0

Only ``depletion = "relaxed"`` (the default): with the hard mode the
wrapper adds a per-vehicle mask that BenchMARL's continuous-action
algorithms do not read, so a hard world is refused up front.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

try:
    import torch
    from benchmarl.algorithms import (
        IddpgConfig,
        IppoConfig,
        IsacConfig,
        MaddpgConfig,
        MappoConfig,
        MasacConfig,
    )
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.experiment.callback import Callback
    from benchmarl.models.mlp import MlpConfig
    from torchrl.data import Composite
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"concomm_integrations.benchmarl needs benchmarl ({err}); it pins its own TorchRL, so install it "
        'into a venv of its own: pip install ./py-env "./integrations-py[benchmarl]"'
    ) from err

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS

from . import _cli
from . import torchrl as ms_torchrl
from ._cli import positive
from ._run import RunLog, env_config, require_relaxed

#: The task's YAML: the world's keyword arguments.
TASK_YAML = Path(__file__).with_name("benchmarl_task.yaml")
#: BenchMARL's continuous-action algorithms, by the name ``--algorithm`` takes.
ALGORITHMS = {
    "mappo": MappoConfig,
    "ippo": IppoConfig,
    "maddpg": MaddpgConfig,
    "iddpg": IddpgConfig,
    "masac": MasacConfig,
    "isac": IsacConfig,
}
GROUP = ms_torchrl.GROUP
NAN = float("nan")


def _world(config: dict) -> dict:
    """The resolved world config of the task's keyword arguments; a hard
    world is a ``ValueError`` (see the module doc)."""
    world = env_config(**config)
    why = "the hard mode's per-vehicle mask is not read by BenchMARL's continuous-action algorithms"
    require_relaxed(world, "BenchMARL", why)
    return world


class MobileSensingClass(TaskClass):
    """How BenchMARL builds ``mobile_sensing_v1``: one TorchRL env per world
    (BenchMARL runs several in series when it wants more), every vehicle in
    the group ``vehicle``, the observation as the only observation key, no
    global state, no action mask, no per-vehicle infos."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device):
        config = dict(self.config)
        _world(config)
        return lambda: ms_torchrl.make_env(seed=seed, infos=False, **config).to(device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env) -> int:
        return int(_world(dict(self.config))["episode_steps"])

    def has_render(self, env) -> bool:
        return False

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != "observation":
                    del spec[group][key]
        return spec

    def info_spec(self, env) -> Composite | None:
        return None

    def state_spec(self, env) -> Composite | None:
        return None

    def action_spec(self, env) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "mobile_sensing"


class MobileSensingTask(Task):
    """BenchMARL's enum of this env's tasks: one, the world of
    ``mobile_sensing_v1`` with the keyword arguments of its YAML."""

    MOBILE_SENSING_V1 = None

    @staticmethod
    def associated_class():
        return MobileSensingClass


def task(**env_kwargs: Any) -> MobileSensingClass:
    """The task from ``benchmarl_task.yaml`` with ``env_kwargs`` over it
    (BenchMARL warns that a task outside its package has no config
    dataclass to type-check against; the world checks its own keys)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="TaskConfig python dataclass not found")
        loaded = MobileSensingTask.MOBILE_SENSING_V1.get_from_yaml(str(TASK_YAML))
    loaded.config.update(env_kwargs)
    _world(dict(loaded.config))
    return loaded


class _ExecutionPhase(Callback):
    """Scores the policy with the native execution phase every
    ``eval_every`` env steps (after that batch's training) and at the end,
    counts the updates, and writes the run folder's rows."""

    def __init__(self, log: RunLog, world: dict, eval_every: int, eval_seeds: tuple[int, ...], eval_steps: int):
        super().__init__()
        self.log, self.world = log, world
        self.eval_every, self.eval_seeds, self.eval_steps = eval_every, eval_seeds, eval_steps
        self.next_eval, self.updates, self.train_reward = eval_every, 0, float("nan")
        self.losses: dict[str, float] = {}

    def on_batch_collected(self, batch) -> None:
        self.train_reward = float(batch["next", GROUP, "reward"].mean())

    def on_train_step(self, batch, group: str):
        self.updates += 1
        return None

    def on_train_end(self, training_td, group: str) -> None:
        self.losses = {k: float(training_td[k].mean()) for k in training_td.keys() if str(k).startswith("loss")}
        steps = self.experiment.total_frames
        if steps >= self.next_eval or steps >= self.experiment.config.max_n_frames:
            self.row(steps)
            self.next_eval = (steps // self.eval_every + 1) * self.eval_every

    def evaluate(self) -> dict:
        return ms_torchrl.evaluate(
            self.experiment.policy, self.world, eval_seeds=self.eval_seeds, eval_steps=self.eval_steps
        )

    def row(self, steps: int) -> None:
        # TorchRL's loss names: PPO's critic/objective, DDPG's value/actor, SAC's qvalue/actor.
        critic = next((self.losses[k] for k in ("loss_critic", "loss_value", "loss_qvalue") if k in self.losses), NAN)
        actor = next((self.losses[k] for k in ("loss_objective", "loss_actor") if k in self.losses), NAN)
        self.log.row(
            steps, self.evaluate(), train_reward=self.train_reward, critic_loss=critic, actor_loss=actor,
            updates=self.updates,
        )  # fmt: skip


def experiment_config(total_steps: int, *, batch_env_steps: int, epochs: int, minibatch: int, lr: float, gamma: float):
    """BenchMARL's default experiment config with this project's budget:
    one world on the CPU, the TorchRL MAPPO's batch, minibatch, passes, rate
    and discount for on-policy algorithms, one update of ``minibatch`` per
    env step for off-policy ones (the native learners' ratio), and
    BenchMARL's own evaluation, loggers, rendering and periodic checkpoints
    off."""
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.max_n_frames, config.max_n_iters = total_steps, None
    config.gamma, config.lr = gamma, lr
    config.on_policy_collected_frames_per_batch = batch_env_steps
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_n_minibatch_iters = epochs
    config.on_policy_minibatch_size = minibatch
    config.off_policy_collected_frames_per_batch = batch_env_steps
    config.off_policy_n_envs_per_worker = 1
    config.off_policy_n_optimizer_steps = batch_env_steps
    config.off_policy_train_batch_size = minibatch
    config.evaluation, config.render, config.loggers, config.create_json = False, False, [], False
    config.checkpoint_interval, config.checkpoint_at_end = 0, True
    return config


def train(
    total_steps: int,
    *,
    algorithm: str = "mappo",
    seed: int = 0,
    out: str | os.PathLike | None = None,
    batch_env_steps: int = 1000,
    epochs: int = 4,
    minibatch: int = 250,
    lr: float = 3e-4,
    gamma: float = 0.99,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    **env_kwargs: Any,
):
    """Trains BenchMARL's ``algorithm`` (its YAML defaults, an MLP of
    BenchMARL's default size, parameters shared by every vehicle) on the
    task for ``total_steps`` env steps and returns the experiment and its
    metrics rows; with ``out``, writes the run folder (and BenchMARL's
    checkpoint under ``out/benchmarl/``). ``total_steps`` is rounded up to
    whole batches by BenchMARL's collector."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    total_steps = positive("total_steps", total_steps)
    batch_env_steps = positive("batch_env_steps", batch_env_steps)
    epochs, minibatch = positive("epochs", epochs), positive("minibatch", minibatch)
    eval_every = positive("eval_every", eval_every)
    the_task = task(**env_kwargs)
    world = _world(dict(the_task.config))
    config = experiment_config(
        total_steps, batch_env_steps=batch_env_steps, epochs=epochs, minibatch=minibatch, lr=lr, gamma=gamma
    )
    hyper = dict(algorithm=algorithm, batch_env_steps=batch_env_steps, epochs=epochs, minibatch=minibatch, lr=lr,
                 gamma=gamma)  # fmt: skip
    log = RunLog(
        out, algo=f"benchmarl-{algorithm}", seed=seed, total_steps=total_steps, hyper=hyper, world_config=world
    )
    scorer = _ExecutionPhase(log, world, eval_every, tuple(eval_seeds), eval_steps)
    # BenchMARL always writes an experiment folder (into the working
    # directory when given none): without ``out`` it goes to a temporary one.
    scratch = None
    if log.out is not None:
        config.save_folder = str((log.out / "benchmarl").resolve())
        Path(config.save_folder).mkdir(parents=True, exist_ok=True)
    else:
        scratch = tempfile.TemporaryDirectory(prefix="benchmarl-")
        config.save_folder, config.checkpoint_at_end = scratch.name, False
    torch.manual_seed(seed)
    try:
        experiment = Experiment(
            task=the_task,
            algorithm_config=ALGORITHMS[algorithm].get_from_yaml(),
            model_config=MlpConfig.get_from_yaml(),
            seed=seed,
            config=config,
            callbacks=[scorer],
        )
        experiment.run()
    finally:
        if scratch is not None:
            scratch.cleanup()
    steps = experiment.total_frames
    if not log.rows or log.rows[-1]["step"] != steps:
        scorer.row(steps)
    log.finish(steps=steps, updates=scorer.updates, eval_seeds=tuple(eval_seeds), result=scorer.evaluate())
    return experiment, log.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.benchmarl",
        "Train one of BenchMARL's algorithms on mobile_sensing_v1 (a BenchMARL task of this package) and write a "
        "run folder scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument(
        "--algorithm", choices=sorted(ALGORITHMS), default="mappo", help="BenchMARL algorithm (default mappo)"
    )
    ap.add_argument("--batch-env-steps", type=int, default=1000, help="env steps per collected batch (default 1000)")
    args = ap.parse_args(argv)
    return _cli.run(train, args, algorithm=args.algorithm, batch_env_steps=args.batch_env_steps)


if __name__ == "__main__":
    raise SystemExit(main())
