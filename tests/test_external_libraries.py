"""A real external library trains against the environment: SuperSuit's
PettingZoo-to-vector-env conversion feeding stable-baselines3 PPO with one
policy shared by all vehicles (parameter sharing)."""

import numpy as np
import stable_baselines3 as sb3
import supersuit

import mobile_sensing as ms


def test_supersuit_and_sb3_ppo_train_with_parameter_sharing():
    import torch

    torch.set_num_threads(1)
    env = ms.parallel_env(num_vehicles=3, width=16, height=16, stations=[[8, 8]], episode_steps=50)
    venv = supersuit.pettingzoo_env_to_vec_env_v1(env)
    venv = supersuit.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    assert venv.num_envs == 6  # 2 copies x 3 vehicles share one policy
    # SuperSuit 3.11's SB3 wrapper lacks `seed()`, which SB3 2.9 calls when
    # given seed=...; plain SuperSuit seeds torch directly instead
    # (concomm_integrations.sb3.vec_env adds the missing seed()).
    torch.manual_seed(0)
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, verbose=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=384)
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True)), "PPO must update the policy"
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (6, 2) and np.isfinite(action).all()
    venv.close()
