"""AgileRL on ``mobile_sensing_v1``: its IPPO with one actor and one critic
shared by every vehicle.

AgileRL groups agents by the prefix of their names (``vehicle_0``,
``vehicle_1``, ... all belong to the group ``vehicle``) and gives each
group one actor and one critic, which is the paper's parameter sharing.
What the env needs for AgileRL: nothing but the parallel env, wrapped in
AgileRL's own single-env vectoriser (``PzDummyVecEnv``, one process, as
every integration here). The training loop below is the one AgileRL's
documentation describes for on-policy multi-agent learners (collect
``learn_step`` env steps, then ``agent.learn``), without its evolutionary
population: one agent, fixed hyperparameters, so that runs compare with
the other libraries at equal settings.

AgileRL pins PettingZoo < 1.27 and its own TensorDict, which clash with the
test venv's: install it into a venv of its own::

    python -m venv .venv-agilerl
    .venv-agilerl/bin/pip install ./py-env "./integrations-py[agilerl]"
    .venv-agilerl/bin/python -m concomm_integrations.agilerl --steps 20000 --seed 0 --out runs/agilerl-ippo/0

(``scripts/bench_external --learners agilerl`` makes such a venv, layered
over the test venv.) As a library::

    from concomm_integrations import agilerl as ms_agilerl
    agent, rows = ms_agilerl.train_ippo(20_000, seed=0)
    ms_agilerl.evaluate(agent, ms_agilerl.env_config())  # the native execution phase

Only ``depletion = "relaxed"`` (the default) is supported: AgileRL's
vectoriser hands every possible agent an action, and a vehicle that a hard
world has removed takes none, so a hard world is refused up front.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

try:
    import torch
    from agilerl.algorithms.ippo import IPPO
    from agilerl.vector.dummy_vec_env import PzDummyVecEnv
except ImportError as err:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"concomm_integrations.agilerl needs agilerl ({err}); it pins its own PettingZoo, so install it "
        'into a venv of its own: pip install ./py-env "./integrations-py[agilerl]"'
    ) from err

from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS, execution_phase
from mobile_sensing.mobile_sensing_v1 import parallel_env

from . import _cli
from ._cli import positive
from ._run import RunLog, env_config, require_relaxed

#: AgileRL's group of the vehicles (the prefix of ``vehicle_<i>``).
GROUP = "vehicle"


class SharedIPPO(IPPO):
    """AgileRL's IPPO with the group's rollout batched in one order.

    AgileRL 2.58's ``IPPO._learn_individual``, for a group of agents that
    share one actor and critic, flattens the observations and actions agent
    by agent (all of ``vehicle_0``'s steps, then ``vehicle_1``'s, ...) but
    the log-probabilities, advantages, returns and values step by step (every
    vehicle's step 0, then step 1, ...), so each sample's advantage and old
    log-probability belong to another vehicle's step and the update learns
    from noise (measured: below random moves at every setting tried). This
    subclass hands it the group's observations and actions as one array in
    step order, the order of the rest; the algorithm is otherwise AgileRL's.
    ``tests/test_integrations_agilerl.py`` checks the orders AgileRL uses, so
    a release that changes them fails there rather than here in silence.
    """

    def _learn_individual(self, agent_id: str, experiences: tuple, **kwargs: Any) -> float:
        obs, actions, *rest = experiences
        if len(obs) > 1:
            # Per agent (steps, envs, ...): side by side along the env axis is
            # (steps, agents x envs, ...), which flattens in step order.
            obs = {agent_id: np.concatenate([np.asarray(obs[a]) for a in obs], axis=1)}
            actions = {agent_id: np.concatenate([np.asarray(actions[a]) for a in actions], axis=1)}
        return super()._learn_individual(agent_id, (obs, actions, *rest), **kwargs)


def make_vec_env(env_kwargs: dict | None = None) -> PzDummyVecEnv:
    """The env in AgileRL's single-env vectoriser (``env_kwargs`` go to
    :func:`mobile_sensing.parallel_env`); it resets itself when an episode
    ends. A hard-depletion world is a ``ValueError`` (see the module doc)."""
    env = parallel_env(**dict(env_kwargs or {}))
    try:
        require_relaxed(
            env.config,
            "AgileRL",
            "AgileRL's vectoriser gives every possible agent an action, and a removed vehicle takes none",
        )
    except ValueError:
        env.close()
        raise
    return PzDummyVecEnv(env)


def fleet_policy(agent: IPPO):
    """An IPPO agent's shared actor as a policy of
    :mod:`mobile_sensing.evaluation`: every vehicle takes the mean of its
    Gaussian (no exploration), clipped to the action box as the env does."""
    actor = agent.actors[GROUP]

    def act(obs: np.ndarray, state):
        flat = torch.from_numpy(np.ascontiguousarray(obs.reshape(-1, obs.shape[-1])))
        with torch.no_grad():
            mean = actor.head_net.wrapped(actor.extract_features(flat)).numpy().astype(np.float32)
        return np.clip(mean, -1.0, 1.0).reshape(obs.shape[:-1] + (mean.shape[-1],)), state

    return act


def evaluate(
    agent: IPPO, env_config: dict, *, eval_seeds: tuple[int, ...] = EVAL_SEEDS, eval_steps: int = EVAL_STEPS
) -> dict:
    """The native execution phase of ``agent``'s shared actor on ``env_config``."""
    return execution_phase(fleet_policy(agent), env_config, eval_seeds=eval_seeds, eval_steps=eval_steps)


def _collect(agent: IPPO, env: PzDummyVecEnv, obs: dict, info: dict, steps: int):
    """``steps`` env steps with the exploring policy: the rollout in the
    layout ``IPPO.learn`` reads (per-agent lists over time), the next
    observation and info, and the mean reward per vehicle-step."""
    names = list(obs)
    fields = [{a: [] for a in names} for _ in range(6)]  # states, actions, log_probs, rewards, dones, values
    done = {a: np.zeros(1) for a in names}
    reward_sum = 0.0
    for _ in range(steps):
        action, log_prob, _entropy, value = agent.get_action(obs=obs, infos=info)
        clipped = {a: np.clip(act, -1.0, 1.0) for a, act in action.items()}
        next_obs, reward, term, trunc, info = env.step(clipped)
        for a in names:
            for field, item in zip(fields, (obs, action, log_prob, reward, done, value), strict=True):
                field[a].append(item[a])
        reward_sum += float(np.mean([reward[a][0] for a in names]))
        done = {a: np.logical_or(term[a], trunc[a]).astype(float) for a in names}
        obs = next_obs
    return (*fields, obs, done), obs, info, reward_sum / steps


def train_ippo(
    total_steps: int,
    *,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    learn_step: int = 1000,
    epochs: int = 4,
    minibatch_agent_steps: int = 3000,
    lr: float = 3e-4,
    gamma: float = 0.99,
    ent_coef: float = 1e-3,
    eval_every: int = 2000,
    eval_seeds: tuple[int, ...] = EVAL_SEEDS,
    eval_steps: int = EVAL_STEPS,
    **env_kwargs: Any,
) -> tuple[IPPO, list[dict]]:
    """Trains AgileRL's IPPO (one actor and critic shared by every vehicle)
    for ``total_steps`` env steps in rollouts of ``learn_step`` env steps
    (``epochs`` passes of minibatches of ``minibatch_agent_steps`` vehicle
    transitions each) and returns the agent and its metrics rows; with
    ``out``, writes the run folder (``config.toml``, ``metrics.csv``,
    ``summary.json`` and ``agilerl_checkpoint.pt``, AgileRL's own save).
    Learning rate, discount, entropy bonus, rollout, minibatch and epochs
    are those of the TorchRL integration's MAPPO (its minibatch of 250 env
    steps is 3,000 transitions of 12 vehicles)."""
    total_steps = positive("total_steps", total_steps)
    learn_step = positive("learn_step", learn_step)
    epochs = positive("epochs", epochs)
    minibatch_agent_steps = positive("minibatch_agent_steps", minibatch_agent_steps)
    eval_every = positive("eval_every", eval_every)
    scored_on = env_config(**env_kwargs)
    env = make_vec_env(env_kwargs)
    n = scored_on["num_vehicles"]
    torch.manual_seed(seed)
    # IPPO shuffles its minibatches with NumPy's global generator.
    np.random.seed(seed)  # noqa: NPY002 - the global generator is the one IPPO reads
    agent = SharedIPPO(
        observation_spaces=[env.single_observation_space(a) for a in env.agents],
        action_spaces=[env.single_action_space(a) for a in env.agents],
        agent_ids=list(env.agents),
        batch_size=minibatch_agent_steps,
        lr=lr,
        learn_step=learn_step,
        gamma=gamma,
        ent_coef=ent_coef,
        update_epochs=epochs,
        device="cpu",
    )
    hyper = dict(learn_step=learn_step, epochs=epochs, minibatch_agent_steps=minibatch_agent_steps, lr=lr,
                 gamma=gamma, ent_coef=ent_coef)  # fmt: skip
    log = RunLog(out, algo="agilerl-ippo", seed=seed, total_steps=total_steps, hyper=hyper, world_config=scored_on)
    obs, info = env.reset(seed=seed)
    steps, updates, next_eval = 0, 0, eval_every
    while steps < total_steps:
        rollout = min(learn_step, total_steps - steps)
        agent.set_training_mode(True)
        experiences, obs, info, train_reward = _collect(agent, env, obs, info, rollout)
        agent.metrics.clear()  # so that the means below are this update's
        agent.learn(experiences)
        steps += rollout
        updates += epochs * -(-rollout * n // minibatch_agent_steps)
        if steps >= next_eval or steps >= total_steps:
            agent.set_training_mode(False)
            log.row(
                steps,
                evaluate(agent, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps),
                train_reward=train_reward,
                critic_loss=agent.metrics.get_mean("value_loss", GROUP),
                actor_loss=agent.metrics.get_mean("policy_loss", GROUP),
                updates=updates,
            )
            next_eval = (steps // eval_every + 1) * eval_every
    env.close()
    if log.out is not None:
        agent.save_checkpoint(str(log.out / "agilerl_checkpoint.pt"))
        final = evaluate(agent, scored_on, eval_seeds=eval_seeds, eval_steps=eval_steps)
        log.finish(steps=steps, updates=updates, eval_seeds=eval_seeds, result=final)
    return agent, log.rows


def main(argv: list[str] | None = None) -> int:
    ap = _cli.parser(
        "python -m concomm_integrations.agilerl",
        "Train AgileRL's IPPO (one actor and critic shared by every vehicle) on mobile_sensing_v1 and write a run "
        "folder scored with the native execution phase (docs/metrics.md).",
    )
    ap.add_argument("--learn-step", type=int, default=1000, help="env steps per rollout (default 1000)")
    args = ap.parse_args(argv)
    return _cli.run(train_ippo, args, learn_step=args.learn_step)


if __name__ == "__main__":
    raise SystemExit(main())
