"""RLlib on ``mobile_sensing_v1``, through RLlib's ``ParallelPettingZooEnv``.

Every vehicle maps to one RLlib policy, ``"shared"`` (parameter sharing, as
the paper does for every learner), trained by RLlib's PPO on its new API
stack (RLModule, Learner). What the wrapper needs for this env: nothing but
the parallel env itself; RLlib reads the per-agent Box spaces. Sampling and
learning run in this process (no remote env runners or learners), so a run
needs one core and no cluster.

RLlib pins its own Gymnasium (1.2.2 for Ray 2.61), which clashes with the
test venv's: install it into a venv of its own::

    python -m venv .venv-rllib
    .venv-rllib/bin/pip install ./py-env "./integrations-py[rllib]"
    .venv-rllib/bin/python -m concomm_integrations.rllib --steps 20000 --seed 0 --out runs/rllib-ppo/0

As a library::

    from concomm_integrations import rllib as ms_rllib
    algo, rows = ms_rllib.train_ppo(20_000, seed=0)
    ms_rllib.evaluate(algo, ms_rllib.env_config(seed=0))  # the native execution phase

"Env steps" are world steps, as for every learner here: one RLlib env step
of this env moves all N vehicles (RLlib counts N agent steps for it).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

try:
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"concomm_integrations.rllib needs ray[rllib] ({err}); it pins its own Gymnasium, so install it "
        'into a venv of its own: pip install ./py-env "./integrations-py[rllib]"'
    ) from err

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS, execution_phase
from mobile_sensing.mobile_sensing_v1 import parallel_env

from . import _cli
from ._cli import positive
from ._run import RunLog, env_config

#: The RLlib policy (RLModule) every vehicle maps to.
POLICY = "shared"
#: The name the env is registered under with RLlib.
ENV_NAME = "mobile_sensing_v1"


def make_env(env_kwargs: dict | None = None) -> ParallelPettingZooEnv:
    """The env as an RLlib ``MultiAgentEnv`` (``env_kwargs`` go to
    :func:`mobile_sensing.parallel_env`; RLlib seeds each reset itself)."""
    return ParallelPettingZooEnv(parallel_env(**dict(env_kwargs or {})))


def fleet_policy(algo):
    """An RLlib algorithm's shared policy as a policy of
    :mod:`mobile_sensing.evaluation`: every vehicle acts with the mean of
    its Gaussian (no exploration), clipped to the action box as the env does."""
    module = algo.get_module(POLICY)

    def act(obs: np.ndarray, state):
        flat = torch.from_numpy(np.ascontiguousarray(obs.reshape(-1, obs.shape[-1])))
        with torch.no_grad():
            inputs = module.forward_inference({"obs": flat})["action_dist_inputs"]
        act_dim = inputs.shape[-1] // 2  # [mean, log_std] of a diagonal Gaussian
        mean = inputs[:, :act_dim].numpy().astype(np.float32)
        return np.clip(mean, -1.0, 1.0).reshape(obs.shape[:-1] + (act_dim,)), state

    return act


def evaluate(algo, env_config: dict, *, eval_seeds: tuple[int, ...] = EVAL_SEEDS, eval_steps: int = EVAL_STEPS) -> dict:
    """The native execution phase of ``algo``'s shared policy on ``env_config``."""
    return execution_phase(fleet_policy(algo), env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)


def _env_steps(result: dict) -> int:
    runners = result.get("env_runners", {})
    return int(runners.get("num_env_steps_sampled_lifetime", 0))


def train_ppo(
    total_steps: int,
    *,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    batch_env_steps: int = 1000,
    epochs: int = 4,
    minibatch_agent_steps: int | None = None,
    lr: float = 3e-4,
    gamma: float = 0.99,
    entropy_coeff: float = 1e-3,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    **env_kwargs: Any,
):
    """Trains RLlib PPO (one policy shared by every vehicle) for
    ``total_steps`` env steps, in batches of ``batch_env_steps`` env steps
    (``epochs`` passes of minibatches of ``minibatch_agent_steps`` vehicle
    transitions), and returns the algorithm and its metrics rows; with
    ``out``, writes the run folder (``config.toml``, ``metrics.csv``,
    ``summary.json``, and the algorithm's own checkpoint under
    ``rllib_checkpoint/``). Learning rate, discount, entropy bonus, batch
    and epochs are those of the TorchRL integration's MAPPO. RLlib counts
    a minibatch in agent steps (transitions of one module) but its
    validation requires it to be at most the batch counted in env steps, so
    the default minibatch is ``batch_env_steps`` transitions, the largest it
    accepts (N times smaller than TorchRL's, so N times more updates)."""
    total_steps = positive("total_steps", total_steps)
    batch_env_steps = positive("batch_env_steps", batch_env_steps)
    if minibatch_agent_steps is None:
        minibatch_agent_steps = batch_env_steps
    minibatch_agent_steps = min(positive("minibatch_agent_steps", minibatch_agent_steps), batch_env_steps)
    epochs, eval_every = positive("epochs", epochs), positive("eval_every", eval_every)
    scored_on = env_config(**env_kwargs)
    n = scored_on["num_vehicles"]
    register_env(ENV_NAME, make_env)
    if not ray.is_initialized():
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=dict(env_kwargs))
        .env_runners(num_env_runners=0, rollout_fragment_length="auto")
        .learners(num_learners=0)
        .multi_agent(policies={POLICY}, policy_mapping_fn=lambda agent_id, *args, **kwargs: POLICY)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY: RLModuleSpec()}))
        .training(
            train_batch_size_per_learner=batch_env_steps,
            minibatch_size=minibatch_agent_steps,
            num_epochs=epochs,
            lr=lr,
            gamma=gamma,
            entropy_coeff=entropy_coeff,
        )
        .debugging(seed=seed)
    )
    algo = config.build_algo()
    hyper = dict(batch_env_steps=batch_env_steps, epochs=epochs, minibatch_agent_steps=minibatch_agent_steps, lr=lr,
                 gamma=gamma, entropy_coeff=entropy_coeff)  # fmt: skip
    log = RunLog(out, algo="rllib-ppo", seed=seed, total_steps=total_steps, hyper=hyper, world_config=scored_on)
    steps, updates, next_eval = 0, 0, eval_every
    while steps < total_steps:
        result = algo.train()
        sampled = _env_steps(result) - steps
        steps += sampled
        # RLlib's minibatch loop: epochs passes over the batch's N x sampled transitions.
        updates += epochs * -(-sampled * n // minibatch_agent_steps)
        if steps >= next_eval or steps >= total_steps:
            learner = result.get("learners", {}).get(POLICY, {})
            episode_return = result.get("env_runners", {}).get("episode_return_mean", float("nan"))
            log.row(
                steps,
                evaluate(algo, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps),
                train_reward=float(episode_return) / max(n * scored_on["episode_steps"], 1),
                critic_loss=float(learner.get("vf_loss", float("nan"))),
                actor_loss=float(learner.get("policy_loss", float("nan"))),
                updates=updates,
            )
            next_eval = (steps // eval_every + 1) * eval_every
    if log.out is not None:
        algo.save_to_path(str((log.out / "rllib_checkpoint").resolve()))
        final = evaluate(algo, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps)
        log.finish(steps=steps, updates=updates, eval_seeds=eval_seeds, result=final)
    return algo, log.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.rllib",
        "Train RLlib PPO (one policy shared by every vehicle) on mobile_sensing_v1 and write a run folder "
        "scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument("--batch-env-steps", type=int, default=1000, help="env steps per PPO batch (default 1000)")
    args = ap.parse_args(argv)
    return _cli.run(train_ppo, args, batch_env_steps=args.batch_env_steps)


if __name__ == "__main__":
    raise SystemExit(main())
