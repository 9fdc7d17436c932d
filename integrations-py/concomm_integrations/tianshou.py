"""Tianshou on ``mobile_sensing_v1``: its PPO with one policy shared by every
vehicle, each vehicle one of Tianshou's environments.

Tianshou's own PettingZoo wrapper is AEC only (one agent acts per step, the
others' rewards arrive later), and its multi-agent policy manager fails on
continuous action spaces, so this module does not go through them. It gives
Tianshou what its collectors already handle well, a vectorised env:
:class:`FleetVectorEnv` presents M worlds of N vehicles as M x N
single-vehicle environments that step together (one batched Rust step for
all), the way SuperSuit turns the fleet into a vector env for SB3. A
vehicle's transitions are its own (observation, action, reward), so one
shared policy learns from all of them: the paper's parameter sharing.

Tianshou 2.1 installs beside the test venv's packages without clashes but
pulls its own extras (numba, tensorboard, ...), so it gets a venv of its own
like the other libraries::

    python -m venv .venv-tianshou
    .venv-tianshou/bin/pip install ./py-env "./integrations-py[tianshou]"
    .venv-tianshou/bin/python -m concomm_integrations.tianshou --steps 20000 --seed 0 --out runs/tianshou-ppo/0

As a library::

    from concomm_integrations import tianshou as ms_tianshou
    algorithm, rows = ms_tianshou.train_ppo(20_000, seed=0)
    ms_tianshou.evaluate(algorithm.policy, ms_tianshou.env_config())  # the native execution phase

Only ``depletion = "relaxed"`` (the default): a vehicle of a hard world that
stops would leave a Tianshou env with no transitions while its world runs
on, so a hard world is refused up front.
"""

from __future__ import annotations

import io
import os
from typing import Any

import numpy as np

try:
    import torch
    from tianshou.algorithm import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Batch, Collector, VectorReplayBuffer
    from tianshou.env import BaseVectorEnv
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from tianshou.utils.torch_utils import policy_within_training_step
    from torch import nn
    from torch.distributions import Independent, Normal
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        f'concomm_integrations.tianshou needs tianshou ({err}); install it with: pip install ./py-env "./integrations-py[tianshou]"'
    ) from err

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS, execution_phase, write_atomically
from mobile_sensing.vector import VectorEnv

from . import _cli
from ._cli import positive
from ._run import RunLog, env_config, require_relaxed


class FleetVectorEnv(BaseVectorEnv):
    """``FleetVectorEnv(num_worlds=1, seed=0, **env_kwargs)``: ``num_worlds``
    worlds of ``mobile_sensing_v1`` (``env_kwargs`` as for
    :class:`mobile_sensing.VectorEnv`) as Tianshou's vectorised env of
    ``num_worlds x N`` single-vehicle environments, env ``w * N + v`` being
    vehicle ``v`` of world ``w``.

    Every step moves every vehicle of every world (Tianshou's synchronous
    collectors always step all ready envs; a step of a subset is a
    ``ValueError``). A world's episode ends for all its vehicles at once; it
    resets itself, the step returns its last observation (so that
    truncated episodes bootstrap from it) and ``reset(env_id=...)`` of its
    vehicles returns the new episode's first. A full ``reset()`` reseeds:
    the k-th from ``seed + k``, so a run repeats under its seed."""

    def __init__(self, num_worlds: int = 1, seed: int = 0, **env_kwargs: Any) -> None:
        # No worker per env: one batched Rust VectorEnv steps them all.
        self._worlds = VectorEnv(num_worlds, threads=1, **env_kwargs)
        try:
            require_relaxed(
                self._worlds.config, "Tianshou", "a stopped vehicle would leave its Tianshou env without transitions"
            )
        except ValueError:
            self._worlds.close()
            raise
        self._n = self._worlds.num_vehicles
        self.env_num = num_worlds * self._n
        self.wait_num, self.timeout, self.is_async = self.env_num, None, False
        self.waiting_id: list[int] = []
        self.ready_id = list(range(self.env_num))
        self.is_closed = False
        self._seed, self._resets = int(seed), 0
        self._obs: np.ndarray | None = None
        self._ended = np.zeros(num_worlds, dtype=bool)

    def get_env_attr(self, key: str, id: Any = None) -> list[Any]:
        ids = self._wrap_id(id)
        spaces = {"action_space": self._worlds.action_space, "observation_space": self._worlds.observation_space}
        return [spaces.get(key)] * len(ids)

    def set_env_attr(self, key: str, value: Any, id: Any = None) -> None:
        raise NotImplementedError("FleetVectorEnv's vehicles share their worlds: set attributes on the world config")

    def seed(self, seed: int | list[int] | None = None) -> list[list[int] | None]:
        if seed is not None:
            self._seed, self._resets = int(np.ravel(seed)[0]), 0
        return [[self._seed]] * self.env_num

    def reset(self, env_id: Any = None, **kwargs: Any) -> tuple[np.ndarray, np.ndarray]:
        ids = np.asarray(self._wrap_id(env_id), dtype=int)
        if self._obs is None or len(ids) == self.env_num:
            self._obs = self._worlds.reset(seed=self._seed + self._resets).reshape(self.env_num, -1)
            self._resets += 1
            self._ended[:] = False
        elif not self._ended[ids // self._n].all():
            raise ValueError(
                "only the vehicles of a world whose episode ended can be reset alone (a world's vehicles share it); "
                f"got env ids {ids.tolist()}"
            )
        return self._obs[ids], np.array([{"env_id": int(i)} for i in ids], dtype=object)

    def step(self, action: Any, id: Any = None):
        ids = np.asarray(self._wrap_id(id), dtype=int)
        if len(ids) != self.env_num or not (np.sort(ids) == np.arange(self.env_num)).all():
            raise ValueError(f"every vehicle steps together: expected all {self.env_num} env ids, got {len(ids)}")
        act = np.empty((self.env_num, self._worlds.act_dim), np.float32)
        act[ids] = np.asarray(action, dtype=np.float32).reshape(len(ids), -1)
        obs, rewards, term, trunc, infos = self._worlds.step(act.reshape(-1, self._n, self._worlds.act_dim))
        self._ended = term | trunc
        self._obs = obs.reshape(self.env_num, -1)
        last = np.where(self._ended[:, None, None], infos["final_observation"], obs).reshape(self.env_num, -1)
        per_vehicle = lambda a: np.repeat(a, self._n)  # noqa: E731 - per world -> per vehicle
        info = np.array([{"env_id": int(i)} for i in ids], dtype=object)
        return last[ids], rewards.reshape(-1)[ids], per_vehicle(term)[ids], per_vehicle(trunc)[ids], info

    def render(self, **kwargs: Any) -> list[Any]:
        raise NotImplementedError("FleetVectorEnv does not render; use mobile_sensing.parallel_env(render_mode=...)")

    def close(self) -> None:
        if not self.is_closed:
            self._worlds.close()
            self.is_closed = True


def make_ppo(obs_dim: int, act_dim: int, action_space, *, hidden: int, lr: float, gamma: float, ent_coef: float):
    """Tianshou's PPO with a Gaussian policy (state-independent standard
    deviation, mean clipped to the action box) and a critic, each an MLP
    of two ``hidden``-unit tanh layers, shared by every vehicle."""
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_dim, hidden_sizes=(hidden, hidden), activation=nn.Tanh),
        action_shape=act_dim,
        unbounded=True,
    )
    critic = ContinuousCritic(
        preprocess_net=Net(state_shape=obs_dim, hidden_sizes=(hidden, hidden), activation=nn.Tanh)
    )
    policy = ProbabilisticActorPolicy(
        actor=actor,
        dist_fn=lambda loc_scale: Independent(Normal(*loc_scale), 1),
        deterministic_eval=True,
        action_space=action_space,
        action_scaling=False,
        action_bound_method="clip",
    )
    return PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=lr), gamma=gamma, ent_coef=ent_coef)


def fleet_policy(policy: ProbabilisticActorPolicy):
    """A Tianshou policy as a policy of :mod:`mobile_sensing.evaluation`:
    every vehicle takes the mean of its Gaussian (``deterministic_eval``,
    outside a training step), clipped to the action box."""

    def act(obs: np.ndarray, state):
        flat = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]))
        with torch.no_grad():
            out = policy(Batch(obs=flat, info={}))
        actions = policy.map_action(out.act.numpy()).astype(np.float32)
        return actions.reshape(obs.shape[:-1] + (actions.shape[-1],)), state

    return act


def evaluate(
    policy: ProbabilisticActorPolicy,
    env_config: dict,
    *,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
) -> dict:
    """The native execution phase of ``policy`` on ``env_config``."""
    policy.eval()
    return execution_phase(fleet_policy(policy), env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)


def train_ppo(
    total_steps: int,
    *,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    batch_env_steps: int = 1000,
    epochs: int = 4,
    minibatch_agent_steps: int = 3000,
    lr: float = 3e-4,
    gamma: float = 0.99,
    ent_coef: float = 1e-3,
    hidden: int = 64,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    **env_kwargs: Any,
):
    """Trains Tianshou's PPO (one policy shared by every vehicle) for
    ``total_steps`` env steps in rollouts of ``batch_env_steps`` env steps
    (``epochs`` passes of minibatches of ``minibatch_agent_steps`` vehicle
    transitions) and returns the algorithm and its metrics rows; with
    ``out``, writes the run folder (``config.toml``, ``metrics.csv``,
    ``summary.json`` and ``policy.pt``, the algorithm's ``state_dict``).
    Rate, discount, entropy bonus, rollout, minibatch, passes and width are
    those of the TorchRL integration's MAPPO (its minibatch of 250 env
    steps is 3,000 transitions of 12 vehicles)."""
    total_steps = positive("total_steps", total_steps)
    batch_env_steps = positive("batch_env_steps", batch_env_steps)
    epochs = positive("epochs", epochs)
    minibatch_agent_steps = positive("minibatch_agent_steps", minibatch_agent_steps)
    eval_every, hidden = positive("eval_every", eval_every), positive("hidden", hidden)
    env = FleetVectorEnv(1, seed=seed, **env_kwargs)
    scored_on, n = env_config(**env_kwargs), env.env_num
    torch.manual_seed(seed)
    # Tianshou shuffles its minibatches with NumPy's global generator.
    np.random.seed(seed)  # noqa: NPY002 - the global generator is the one Tianshou reads
    space = env.get_env_attr("action_space", 0)[0]
    algorithm = make_ppo(
        env.get_env_attr("observation_space", 0)[0].shape[0], space.shape[0], space,
        hidden=hidden, lr=lr, gamma=gamma, ent_coef=ent_coef,
    )  # fmt: skip
    collector = Collector(algorithm, env, VectorReplayBuffer(batch_env_steps * n, n))
    collector.reset()
    hyper = dict(batch_env_steps=batch_env_steps, epochs=epochs, minibatch_agent_steps=minibatch_agent_steps, lr=lr,
                 gamma=gamma, ent_coef=ent_coef, hidden=hidden)  # fmt: skip
    log = RunLog(out, algo="tianshou-ppo", seed=seed, total_steps=total_steps, hyper=hyper, world_config=scored_on)
    steps, updates, next_eval = 0, 0, eval_every
    while steps < total_steps:
        rollout = min(batch_env_steps, total_steps - steps)
        with policy_within_training_step(algorithm.policy):
            collector.collect(n_step=rollout * n)
            train_reward = float(collector.buffer.sample(0)[0].rew.mean())
            stats = algorithm.update(buffer=collector.buffer, batch_size=minibatch_agent_steps, repeat=epochs)
            collector.reset_buffer(keep_statistics=True)
        steps += rollout
        updates += int(stats.gradient_steps)
        if steps >= next_eval or steps >= total_steps:
            log.row(
                steps,
                evaluate(algorithm.policy, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps),
                train_reward=train_reward,
                critic_loss=float(stats.vf_loss.mean),
                actor_loss=float(stats.actor_loss.mean),
                updates=updates,
            )
            next_eval = (steps // eval_every + 1) * eval_every
    env.close()
    if log.out is not None:
        buffer = io.BytesIO()
        torch.save(algorithm.state_dict(), buffer)
        write_atomically(log.out / "policy.pt", buffer.getvalue())
        final = evaluate(algorithm.policy, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps)
        log.finish(steps=steps, updates=updates, eval_seeds=eval_seeds, result=final)
    return algorithm, log.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.tianshou",
        "Train Tianshou's PPO (one policy shared by every vehicle, each vehicle one Tianshou env) on "
        "mobile_sensing_v1 and write a run folder scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument("--batch-env-steps", type=int, default=1000, help="env steps per PPO rollout (default 1000)")
    args = ap.parse_args(argv)
    return _cli.run(train_ppo, args, batch_env_steps=args.batch_env_steps)


if __name__ == "__main__":
    raise SystemExit(main())
