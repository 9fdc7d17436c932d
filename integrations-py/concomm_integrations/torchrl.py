"""TorchRL on ``mobile_sensing_v1``, through TorchRL's ``PettingZooWrapper``.

All vehicles form one TorchRL group, ``"vehicle"``, so a group's tensors are
``[..., N, ...]`` and one network with shared parameters acts for the whole
fleet (parameter sharing, as the paper does for every learner). What the
wrapper needs for this env:

- ``categorical_actions=False``: the actions are continuous boxes;
- ``use_mask=True`` only with ``depletion="hard"``, where stopped vehicles
  leave ``env.agents`` (the mask marks them); the relaxed default keeps
  every vehicle to the end of the episode.

:func:`train_mappo` is a short MAPPO (a centralised critic, shared
parameters, clipped PPO, GAE), written with TorchRL's own parts, current
for TorchRL 0.15 (``torchrl.collectors.Collector``, ``entropy_coeff``).
Use it as a library::

    from concomm_integrations import torchrl as ms_torchrl
    env = ms_torchrl.make_env(seed=0)               # a TorchRL EnvBase
    policy, rows = ms_torchrl.train_mappo(20_000, seed=0)
    ms_torchrl.evaluate(policy, env.config)         # the native execution phase

or train and write a run folder (docs/metrics.md) from the shell::

    python -m concomm_integrations.torchrl --steps 20000 --seed 0 --out runs/torchrl-mappo/0

"Env steps" are world steps, as for every learner here: one TorchRL frame
of this env moves all N vehicles.
"""

from __future__ import annotations

import io
import os
from typing import Any

import numpy as np

try:
    import torch
    from pettingzoo.utils.wrappers import BaseParallelWrapper
    from tensordict import TensorDict
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data.replay_buffers import ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.storages import LazyTensorStorage
    from torchrl.envs import ExplorationType, set_exploration_type
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        f'concomm_integrations.torchrl needs torchrl ({err}); install it with: pip install ./py-env "./integrations-py[torchrl]"'
    ) from err

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS, execution_phase, write_atomically
from mobile_sensing.mobile_sensing_v1 import parallel_env

from . import _cli
from ._cli import positive
from ._run import RunLog

#: The TorchRL group that holds every vehicle.
GROUP = "vehicle"


class _NoInfos(BaseParallelWrapper):
    """The env with empty per-agent info dicts: TorchRL's wrapper turns each
    info value of each agent into a tensor of its own (108 ``torch.tensor``
    calls per step for 12 vehicles), most of a wrapped step's time."""

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {a: {} for a in infos}

    def step(self, actions: dict):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return obs, rewards, terms, truncs, {a: {} for a in infos}


class MobileSensingTorchRLEnv(PettingZooWrapper):
    """TorchRL's ``PettingZooWrapper`` around ``mobile_sensing.parallel_env``
    with the settings this env needs; ``config`` is the resolved world
    config (for :func:`evaluate`). ``infos=False`` leaves the per-vehicle
    info entries (battery, sensing, penalty, ...) out of the TensorDicts,
    which makes a step several times faster (docs/performance.md)."""

    def __init__(
        self,
        scenario: str | None = None,
        *,
        config: Any = None,
        seed: int | None = None,
        infos: bool = True,
        **overrides: Any,
    ):
        par = parallel_env(scenario, config=config, **overrides)
        self.config = dict(par.config)
        super().__init__(
            par if infos else _NoInfos(par),
            group_map={GROUP: list(par.possible_agents)},
            categorical_actions=False,
            use_mask=par.config["depletion"] == "hard",
            seed=seed,
        )


def make_env(
    scenario: str | None = None, *, config: Any = None, seed: int | None = None, infos: bool = True, **overrides: Any
):
    """The world as a TorchRL env (see :class:`MobileSensingTorchRLEnv`),
    built like ``mobile_sensing.parallel_env(scenario, config=config,
    **overrides)``. Messages are off unless ``comm_dim`` is given: the
    policies here do not communicate."""
    return MobileSensingTorchRLEnv(scenario, config=config, seed=seed, infos=infos, **overrides)


def make_policy(env, hidden: int = 64) -> ProbabilisticActor:
    """A Gaussian policy squashed to [-1, 1] (tanh), one MLP shared by every
    vehicle, reading only the vehicle's own observation."""
    spec = env.full_action_spec[GROUP, "action"]
    n, act_dim = spec.shape[-2], spec.shape[-1]
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    net = nn.Sequential(
        MultiAgentMLP(
            obs_dim, 2 * act_dim, n, centralized=False, share_params=True, depth=2, num_cells=hidden,
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )  # fmt: skip
    module = TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    return ProbabilisticActor(
        module,
        spec=spec,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        log_prob_key=(GROUP, "action_log_prob"),
    )


def make_critic(env, hidden: int = 64) -> TensorDictModule:
    """MAPPO's critic: every vehicle's value from all observations
    (centralised), parameters shared."""
    n = env.full_action_spec[GROUP, "action"].shape[-2]
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    net = MultiAgentMLP(obs_dim, 1, n, centralized=True, share_params=True, depth=2, num_cells=hidden)
    return TensorDictModule(net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])


def fleet_policy(policy):
    """A TorchRL policy as a policy of :mod:`mobile_sensing.evaluation`:
    every vehicle of every world acts with the distribution's
    deterministic action (no exploration)."""

    def act(obs: np.ndarray, state):
        td = TensorDict(
            {GROUP: {"observation": torch.from_numpy(np.ascontiguousarray(obs))}}, batch_size=[obs.shape[0]]
        )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = policy(td)
        return out[GROUP, "action"].numpy().astype(np.float32), state

    return act


def evaluate(
    policy, env_config: dict, *, eval_seeds: tuple[int, ...] = EVAL_SEEDS, eval_steps: int = EVAL_STEPS
) -> dict:
    """The native execution phase of ``policy`` on the world ``env_config``."""
    return execution_phase(fleet_policy(policy), env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)


def train_mappo(
    total_steps: int,
    *,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    frames_per_batch: int = 1000,
    epochs: int = 4,
    minibatch: int = 250,
    lr: float = 3e-4,
    gamma: float = 0.99,
    entropy_coeff: float = 1e-3,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    **env_kwargs: Any,
) -> tuple[ProbabilisticActor, list[dict]]:
    """Trains MAPPO with TorchRL for ``total_steps`` env steps in batches of
    ``frames_per_batch`` env steps (``epochs`` passes of minibatches of
    ``minibatch`` env steps each) and returns the policy and its metrics
    rows; with ``out``, writes the run folder: ``config.toml``,
    ``metrics.csv``, ``summary.json`` and ``policy.pt`` (the policy's
    ``state_dict``). ``env_kwargs`` go to :func:`make_env`."""
    total_steps = positive("total_steps", total_steps)
    frames_per_batch = positive("frames_per_batch", frames_per_batch)
    minibatch = min(positive("minibatch", minibatch), frames_per_batch)
    epochs, eval_every = positive("epochs", epochs), positive("eval_every", eval_every)
    torch.manual_seed(seed)
    # MAPPO reads no info entries: leaving them out makes its steps faster.
    env = make_env(seed=seed, infos=False, **env_kwargs)
    policy, critic = make_policy(env), make_critic(env)
    # The policy is a feed-forward MLP: it needs none of the transforms
    # (InitTracker) that TorchRL 0.15 offers to add for recurrent ones.
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * -(-total_steps // frames_per_batch),
        auto_register_policy_transforms=False,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(), batch_size=minibatch
    )
    loss = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2, entropy_coeff=entropy_coeff)
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "action_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr)
    hyper = dict(frames_per_batch=frames_per_batch, epochs=epochs, minibatch=minibatch, lr=lr, gamma=gamma,
                 entropy_coeff=entropy_coeff)  # fmt: skip
    log = RunLog(out, algo="torchrl-mappo", seed=seed, total_steps=total_steps, hyper=hyper, world_config=env.config)
    steps, updates, next_eval = 0, 0, eval_every
    for data in collector:
        with torch.no_grad():
            loss.value_estimator(
                data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
            )
        buffer.extend(data.reshape(-1))
        for _ in range(epochs):
            for _ in range(frames_per_batch // minibatch):
                parts = loss(buffer.sample())
                total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                optim.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optim.step()
                updates += 1
        collector.update_policy_weights_()
        steps += data.numel()
        if steps >= next_eval or steps >= total_steps:
            log.row(
                steps,
                evaluate(policy, env.config, eval_seeds=eval_seeds, eval_steps=eval_steps),
                train_reward=float(data["next", GROUP, "reward"].mean()),
                critic_loss=parts["loss_critic"].item(),
                actor_loss=parts["loss_objective"].item(),
                updates=updates,
            )
            next_eval = (steps // eval_every + 1) * eval_every
    collector.shutdown()
    if log.out is not None:
        saved = io.BytesIO()
        torch.save(policy.state_dict(), saved)
        write_atomically(log.out / "policy.pt", saved.getvalue())
        final = evaluate(policy, env.config, eval_seeds=eval_seeds, eval_steps=eval_steps)
        log.finish(steps=steps, updates=updates, eval_seeds=eval_seeds, result=final)
    env.close()
    return policy, log.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.torchrl",
        "Train TorchRL MAPPO (one policy shared by every vehicle, a centralised critic) on "
        "mobile_sensing_v1 and write a run folder scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument("--frames-per-batch", type=int, default=1000, help="env steps per PPO batch (default 1000)")
    args = ap.parse_args(argv)
    return _cli.run(train_mappo, args, frames_per_batch=args.frames_per_batch)


if __name__ == "__main__":
    raise SystemExit(main())
