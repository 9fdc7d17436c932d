"""``mobile_sensing.gym_vector.GymVectorEnv``: the batched worlds under
Gymnasium's vector API, one sub-environment per vehicle, checked with
Gymnasium's own vector wrappers and a CleanRL-style PPO loop written only
against that API."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as vw

from mobile_sensing import VectorEnv
from mobile_sensing.gym_vector import GymVectorEnv

SMALL = dict(num_vehicles=3, width=12, height=12, stations=[[6.0, 6.0]], episode_steps=5)


def test_spaces_shapes_and_the_vector_layout_of_infos():
    envs = GymVectorEnv(2, **SMALL)
    assert envs.num_envs == 6 and envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, infos = envs.reset(seed=3)
    assert obs.shape == (6, envs.single_observation_space.shape[0]) and infos == {}
    assert envs.observation_space.contains(obs)
    actions = envs.action_space.sample()
    obs, rewards, term, trunc, infos = envs.step(actions)
    assert envs.observation_space.contains(obs)
    assert rewards.shape == term.shape == trunc.shape == (6,)
    for key in ("battery", "sensing", "penalty", "hour", "alive_vehicles"):
        assert infos[key].shape == (6,) and infos[f"_{key}"].all(), key
    # Vehicle i of world m is sub-environment m * N + i; world values repeat per vehicle.
    assert (infos["hour"][:3] == infos["hour"][0]).all()
    with pytest.raises(ValueError, match=r"expected \(num_envs, act_dim\) = \(6, 2\)"):
        envs.step(np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="unknown reset options"):
        envs.reset(options={"sead": 1})
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        GymVectorEnv(1, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match='use autoreset_mode = "same_step"'):
        GymVectorEnv(1, depletion="hard")
    assert GymVectorEnv(1, depletion="hard", autoreset_mode="same_step").num_envs == 12


def test_next_step_autoreset_returns_the_last_observation_then_the_first():
    envs = GymVectorEnv(2, **SMALL)
    plain = VectorEnv(2, **SMALL)
    envs.reset(seed=7)
    plain.reset(seed=7)
    zeros = np.zeros((6, 2), np.float32)
    for _ in range(5):
        obs, rewards, term, trunc, infos = envs.step(zeros)
        want = plain.step(zeros.reshape(2, 3, 2))
        assert np.array_equal(rewards, want[1].reshape(-1))
    assert trunc.all() and "final_obs" not in infos
    assert np.array_equal(obs, want[4]["final_observation"].reshape(6, -1)), "the episode's last observation"
    # The next step ignores its actions: the new episode's first observation, reward 0.
    obs, rewards, term, trunc, infos = envs.step(np.ones((6, 2), np.float32))
    assert np.array_equal(obs, want[0].reshape(6, -1)) and not rewards.any() and not (term | trunc).any()
    # ... and then the episodes go on as the batched worlds' do.
    obs, rewards, *_ = envs.step(zeros)
    want = plain.step(zeros.reshape(2, 3, 2))
    assert np.array_equal(obs, want[0].reshape(6, -1)) and np.array_equal(rewards, want[1].reshape(-1))


def test_same_step_autoreset_keeps_the_final_observation_in_infos():
    envs = GymVectorEnv(2, autoreset_mode="same_step", **SMALL)
    plain = VectorEnv(2, **SMALL)
    obs, _ = envs.reset(seed=7)
    expected = plain.reset(seed=7)
    assert np.array_equal(obs, expected.reshape(6, -1))
    zeros = np.zeros((6, 2), np.float32)
    for _ in range(5):
        obs, rewards, term, trunc, infos = envs.step(zeros)
        want = plain.step(zeros.reshape(2, 3, 2))
        assert np.array_equal(obs, want[0].reshape(6, -1)) and np.array_equal(rewards, want[1].reshape(-1))
    assert trunc.all() and not term.any(), "5 steps of 5: every episode is truncated"
    assert infos["_final_obs"].all()
    assert np.array_equal(infos["final_obs"], want[4]["final_observation"].reshape(6, -1))
    assert not np.array_equal(obs, infos["final_obs"]), "the returned observation is the new episode's"


def test_gymnasium_vector_wrappers_run_on_it():
    envs = vw.RecordEpisodeStatistics(GymVectorEnv(2, **SMALL))
    envs = vw.NormalizeReward(vw.NormalizeObservation(vw.ClipAction(envs)))
    envs.reset(seed=0)
    episodes = []
    for _ in range(12):
        _, _, _, _, infos = envs.step(np.full((6, 2), 2.0, np.float32))  # clipped to 1
        if "episode" in infos:
            episodes.append(infos["episode"])
    assert len(episodes) == 2, "two 5-step episodes in 12 steps (one more to start the second)"
    assert (episodes[0]["l"] == 5).all() and np.isfinite(episodes[0]["r"]).all()


def test_a_cleanrl_style_ppo_loop_written_against_the_gymnasium_api_runs_unchanged():
    """The shape of CleanRL's ppo_continuous_action.py (rollout, GAE, clipped
    surrogate), using only what Gymnasium's vector API promises."""
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    envs = GymVectorEnv(2, **SMALL)
    obs_dim = int(np.prod(envs.single_observation_space.shape))
    act_dim = int(np.prod(envs.single_action_space.shape))
    actor = torch.nn.Sequential(torch.nn.Linear(obs_dim, 16), torch.nn.Tanh(), torch.nn.Linear(16, act_dim))
    critic = torch.nn.Sequential(torch.nn.Linear(obs_dim, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
    log_std = torch.nn.Parameter(torch.zeros(act_dim))
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters(), log_std], lr=3e-3)
    steps, gamma, lam = 8, 0.9, 0.95
    next_obs = torch.tensor(envs.reset(seed=1)[0])
    next_done = torch.zeros(envs.num_envs)
    for _ in range(3):
        buf = {k: [] for k in ("obs", "act", "logp", "rew", "done", "val")}
        for _ in range(steps):
            with torch.no_grad():
                dist = torch.distributions.Normal(actor(next_obs), log_std.exp())
                action = dist.sample()
                buf["logp"].append(dist.log_prob(action).sum(-1))
                buf["val"].append(critic(next_obs).squeeze(-1))
            buf["obs"].append(next_obs)
            buf["act"].append(action)
            buf["done"].append(next_done)
            obs, reward, term, trunc, _ = envs.step(action.clamp(-1, 1).numpy())
            buf["rew"].append(torch.tensor(reward))
            next_obs, next_done = torch.tensor(obs), torch.tensor(np.logical_or(term, trunc), dtype=torch.float32)
        b = {k: torch.stack(v) for k, v in buf.items()}
        with torch.no_grad():
            adv, last = torch.zeros_like(b["rew"]), 0.0
            next_value = critic(next_obs).squeeze(-1)
            for t in reversed(range(steps)):
                nonterminal = 1.0 - (next_done if t == steps - 1 else b["done"][t + 1])
                value_next = next_value if t == steps - 1 else b["val"][t + 1]
                delta = b["rew"][t] + gamma * value_next * nonterminal - b["val"][t]
                adv[t] = last = delta + gamma * lam * nonterminal * last
            returns = adv + b["val"]
        dist = torch.distributions.Normal(actor(b["obs"]), log_std.exp())
        ratio = (dist.log_prob(b["act"]).sum(-1) - b["logp"]).exp()
        pg = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
        loss = pg + 0.5 * ((critic(b["obs"]).squeeze(-1) - returns) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        assert torch.isfinite(loss)
    assert b["obs"].shape == (steps, envs.num_envs, obs_dim)


def test_rollouts_are_deterministic_under_a_seed_whatever_the_threads():
    def rollout(threads):
        envs = GymVectorEnv(3, threads=threads, **SMALL)
        obs, _ = envs.reset(seed=11)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(7):
            out.append(envs.step(rng.uniform(-1, 1, (9, 2)).astype(np.float32))[0])
        return np.stack(out)

    assert np.array_equal(rollout(1), rollout(2))
