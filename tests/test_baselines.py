"""MADDPG and MAPPO (baselines-py): smoke runs writing the shared run folder,
save/load, determinism, learning on a tiny world, and bad input."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

import mobile_sensing as ms
from concomm_baselines import MADDPG, MAPPO
from concomm_baselines.__main__ import main as cli_main

ROOT = Path(__file__).resolve().parent.parent
FAST = {MADDPG: dict(learning_starts=40, batch_size=32, train_freq=1), MAPPO: dict(n_steps=16, n_epochs=2)}


def tiny_world(tmp_path: Path) -> dict:
    """10 x 10, 2 vehicles, one bright corner with the station in it (as the native learning test)."""
    levels = np.zeros((24, 10, 10), np.uint8)
    levels[:, 6:10, 6:10] = 4
    path = tmp_path / "tiny_map.json"
    map_file = {
        "format_version": 1,
        "width": 10,
        "height": 10,
        "levels": levels.ravel().tolist(),
        "stations": [[7.5, 7.5]],
        "provenance": "tiny test map: one bright corner",
    }
    path.write_text(json.dumps(map_file))
    return dict(
        width=10,
        height=10,
        num_vehicles=2,
        stations=[[7.5, 7.5]],
        charge_radius=2.5,
        episode_steps=100,
        map={"source": "file", "path": str(path)},
    )


def small_env(num_envs=2):
    return ms.VectorEnv(num_envs, num_vehicles=3, width=12, height=12, stations=[[6, 6]], episode_steps=30)


def documented_columns() -> list[str]:
    text = (ROOT / "docs" / "metrics.md").read_text()
    section = text.split("## metrics.csv", 1)[1].split("##", 1)[0]
    return re.findall(r"^\| `(\w+)` \|", section, flags=re.M)


@pytest.mark.parametrize("cls", [MADDPG, MAPPO])
def test_smoke_run_writes_the_shared_run_folder(cls, tmp_path):
    model = cls(small_env(), eval_every=60, eval_steps=20, **FAST[cls])
    model.learn(120, progress_bar=False, out=tmp_path / "run")
    run = tmp_path / "run"
    for name in ("config.toml", "metrics.csv", "checkpoint.pt", "summary.json"):
        assert (run / name).exists(), name
    lines = (run / "metrics.csv").read_text().splitlines()
    assert lines[0].split(",") == documented_columns()
    # MAPPO collects whole rollouts, so it may pass the budget by less than one.
    assert len(lines) == 3 and 120 <= int(lines[2].split(",")[0]) < 120 + 2 * 16
    steps = [int(line.split(",")[0]) for line in lines[1:]]
    assert len(set(steps)) == len(steps), f"a step was evaluated twice: {steps}"
    summary = json.loads((run / "summary.json").read_text())
    for key in ("sensing_per_vehicle_step", "penalty_per_vehicle_step", "avg_reward_per_vehicle_step", "updates"):
        assert key in summary, key
    assert 0.0 <= summary["diagnostics"]["charging_share"] <= 1.0
    config = (run / "config.toml").read_text()
    assert f'algo = "{cls.algo}"' in config and "[world]" in config and "[world.comm]" in config
    assert model.updates > 0


def test_mappo_rollouts_that_pass_several_eval_points_write_one_row_each(tmp_path):
    # Regression: a 32-step rollout passed three 10-step eval points and wrote
    # the same step three times.
    model = MAPPO(small_env(), eval_every=10, eval_steps=5, **FAST[MAPPO])
    model.learn(96, progress_bar=False, out=tmp_path / "run")
    lines = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[1:]
    steps = [int(line.split(",")[0]) for line in lines]
    assert steps == [32, 64, 96]


@pytest.mark.parametrize("cls", [MADDPG, MAPPO])
def test_save_load_round_trip_gives_identical_actions(cls, tmp_path):
    model = cls(small_env(), eval_every=10_000, **FAST[cls])
    model.learn(80, progress_bar=False)
    model.save(tmp_path / "m.pt")
    loaded = cls.load(tmp_path / "m.pt", env=small_env())
    obs = small_env().reset(seed=3)
    a, h = model.predict(obs, deterministic=True)
    b, g = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(h, g)
    assert loaded.num_timesteps == model.num_timesteps
    # Loading without an env builds one from the saved world config.
    c, _ = cls.load(tmp_path / "m.pt").predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("cls", [MADDPG, MAPPO])
def test_same_seed_same_training(cls):
    def run(seed):
        model = cls(small_env(), seed=seed, eval_every=50, eval_steps=10, **FAST[cls])
        model.learn(100, progress_bar=False)
        return [p.detach().clone() for p in model.actor.parameters()], model.rows

    (pa, ra), (pb, rb) = run(4), run(4)
    assert all(torch.equal(x, y) for x, y in zip(pa, pb, strict=True))

    def strip(rows):
        # NaN marks a diagnostic that is not measured (q_mean of MAPPO); NaN != NaN.
        return [{k: ("nan" if v != v else v) for k, v in r.items() if k != "wall_time_s"} for r in rows]

    assert strip(ra) == strip(rb)
    pc, _ = run(5)
    assert not all(torch.equal(x, y) for x, y in zip(pa, pc, strict=True))


def random_baseline(model) -> float:
    """The execution protocol with uniformly random moves."""
    rng = np.random.default_rng(0)
    model.predict = lambda obs, state=None, deterministic=True: (
        rng.uniform(-1, 1, (obs.shape[0], obs.shape[1], 2)).astype(np.float32),
        None,
    )
    return model.evaluate()["avg_reward"]


@pytest.mark.parametrize(
    "cls, steps, extra",
    [
        (MADDPG, 16_000, dict(learning_starts=800, batch_size=128, train_freq=2)),
        (MAPPO, 30_000, dict(n_steps=64)),
    ],
)
def test_beats_random_moves_on_a_tiny_world(cls, steps, extra, tmp_path):
    env = ms.VectorEnv(8, config=tiny_world(tmp_path))
    model = cls(env, policy="mlp", eval_every=steps, eval_steps=100, eval_seeds=[11, 12, 13], **extra)
    model.learn(steps, progress_bar=False)
    trained = model.rows[-1]["avg_reward"]
    random = random_baseline(model)
    assert trained > random + 15.0, f"{cls.algo}: trained {trained:.2f} vs random {random:.2f} per vehicle-step"


@pytest.mark.parametrize(
    "cls, kwargs, message",
    [
        (MADDPG, dict(batch_size=0), r"batch_size must be in \[1, 65536\], got 0"),
        (MADDPG, dict(tau=0.0), r"tau must be in \(0.0, 1.0\], got 0.0"),
        (MADDPG, dict(actor_lr="fast"), "actor_lr must be a number, got 'fast'"),
        (MADDPG, dict(gamma=1.0), "gamma must be in"),
        (MADDPG, dict(policy="lstm"), "policy must be 'gru' or 'mlp', got 'lstm'"),
        (MADDPG, dict(critic_own_input="yes"), "critic_own_input must be true or false, got 'yes'"),
        (MAPPO, dict(clip_range=-1.0), "clip_range must be in"),
        (MAPPO, dict(n_steps=2.5), "n_steps must be an integer, got 2.5"),
        (MAPPO, dict(eval_seeds=[]), "eval_seeds must be a non-empty list"),
        (MAPPO, dict(learning_rate=1e-3), "unknown hyperparameter 'learning_rate'"),
    ],
)
def test_bad_hyperparameters_name_the_field(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(small_env(), **kwargs)


def test_bad_env_and_corrupted_checkpoints(tmp_path):
    with pytest.raises(TypeError, match="env must be a mobile_sensing.VectorEnv, got dict"):
        MADDPG({})
    with pytest.raises(ValueError, match="comm_dim=0"):
        MAPPO(ms.VectorEnv(1, comm_dim=2))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupted, not a checkpoint"):
        MAPPO.load(bad)
    with pytest.raises(ValueError, match="does not exist"):
        MAPPO.load(tmp_path / "missing.pt")
    model = MAPPO(small_env(), **FAST[MAPPO])
    model.save(tmp_path / "mappo.pt")
    with pytest.raises(ValueError, match="holds a mappo model, not maddpg"):
        MADDPG.load(tmp_path / "mappo.pt")


def test_maddpg_critic_reads_the_vehicles_own_observation_and_move():
    """With ``critic_own_input`` the critic's input starts with (o_i, a_i):
    changing vehicle i's own move changes Q_i through that slot as well."""
    env = small_env()
    model = MADDPG(env, **FAST[MADDPG])
    n, d = model.n, model.obs_dim
    state = torch.arange(n * d, dtype=torch.float32).reshape(1, -1)
    joint = torch.rand(1, n, 2)
    x = model._critic_input(state, joint, torch.tensor([1]))
    assert x.shape == (1, d + 2 + n * d + 2 * n + n)
    assert torch.equal(x[0, :d], state[0, d : 2 * d])
    assert torch.equal(x[0, d : d + 2], joint[0, 1])
    old = MADDPG(env, critic_own_input=False, **FAST[MADDPG])
    assert old._critic_input(state, joint, torch.tensor([1])).shape == (1, n * d + 2 * n + n)


def test_a_maddpg_checkpoint_from_before_the_own_input_critic_still_loads(tmp_path):
    """Checkpoints written before ``critic_own_input`` existed hold the
    critic without (o_i, a_i); they load with that critic, not a shape error."""
    from concomm_baselines.common import read_checkpoint

    model = MADDPG(small_env(), critic_own_input=False, **FAST[MADDPG])
    model.save(tmp_path / "new.pt")
    blob = read_checkpoint(tmp_path / "new.pt")
    del blob["hyperparameters"]["critic_own_input"]
    blob["format_version"] = 2  # those checkpoints carried no checksum
    torch.save(blob, tmp_path / "old.pt")
    loaded = MADDPG.load(tmp_path / "old.pt")
    assert loaded.hp["critic_own_input"] is False
    for a, b in zip(model.critic.parameters(), loaded.critic.parameters(), strict=True):
        assert torch.equal(a, b)


def test_sb3_logger_receives_every_metrics_row(tmp_path):
    from stable_baselines3.common.logger import configure

    model = MAPPO(small_env(), eval_every=32, eval_steps=5, **FAST[MAPPO])
    model.logger = configure(str(tmp_path / "log"), ["csv"])
    model.learn(96, progress_bar=False)
    logged = (tmp_path / "log" / "progress.csv").read_text().splitlines()
    assert len(logged) == 1 + len(model.rows) == 4
    assert "mappo/avg_reward" in logged[0]


def test_cli_train_and_eval(tmp_path):
    from concomm_baselines.__main__ import main

    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "n_steps = 16\neval_every = 40\neval_steps = 10\n[world]\nnum_vehicles = 3\nwidth = 12\nheight = 12\nstations = [[6.0, 6.0]]\n"
    )
    out = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--algo",
                "mappo",
                "--steps",
                "80",
                "--num-envs",
                "2",
                "--config",
                str(cfg),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    assert (out / "metrics.csv").read_text().count("\n") == 3
    assert main(["eval", "--checkpoint", str(out / "checkpoint.pt")]) == 0
    assert main(["train", "--algo", "maddpg", "--steps", "10", "--config", str(tmp_path / "none.toml")]) == 2


def test_cli_eval_json_is_concomm_evals_and_honours_the_shield_and_the_price(tmp_path, capsys):
    """The sweep's extra evaluations read a baseline's `eval --json` as they
    read `concomm eval --json` (experiment 10: the shield)."""
    from concomm_baselines import MAPPO
    from concomm_baselines.__main__ import main

    # A battery that runs dry within an episode unless the fleet recharges.
    world = {"num_vehicles": 3, "width": 12, "height": 12, "stations": [[6.0, 6.0]], "battery_capacity": 20.0}
    model = MAPPO(ms.VectorEnv(2, config=world), seed=0, n_steps=16, eval_every=40, eval_steps=60)
    model.learn(40, progress_bar=False, out=tmp_path / "run")
    ckpt = str(tmp_path / "run" / "checkpoint.pt")
    capsys.readouterr()

    def eval_json(*flags):
        assert main(["eval", "--checkpoint", ckpt, "--json", *flags]) == 0
        return json.loads(capsys.readouterr().out)

    own = eval_json()
    assert own["episodes"] == 3 and own["steps"] == 60
    plain = model.evaluate()
    assert own["avg_reward_per_vehicle_step"] == plain["avg_reward"], "the run's own episodes, as evaluate()"
    free, shielded = eval_json("--episodes", "5"), eval_json("--episodes", "5", "--shield", "reserve")
    assert free["episodes"] == shielded["episodes"] == 5
    assert free["depletions_per_million_vehicle_steps"] > 0, "a young policy runs dry on this battery"
    assert shielded["depletions_per_million_vehicle_steps"] == 0
    priced = eval_json("--episodes", "5", "--penalty", "0")
    assert (
        priced["penalty_per_vehicle_step"] == 0
        and priced["sensing_per_vehicle_step"] == free["sensing_per_vehicle_step"]
    )
    assert main(["eval", "--checkpoint", ckpt, "--episodes", "5"]) == 2
    assert "--episodes need --json" in capsys.readouterr().err


def test_cli_trains_on_one_torch_thread_unless_told(tmp_path, capsys):
    import torch

    from concomm_baselines.__main__ import main

    before = torch.get_num_threads()
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "n_steps = 16\neval_every = 40\neval_steps = 5\n[world]\nnum_vehicles = 2\nwidth = 12\nheight = 12\nstations = [[6.0, 6.0]]\n"
    )
    try:
        torch.set_num_threads(2)
        args = ["train", "--algo", "mappo", "--steps", "32", "--num-envs", "2", "--config", str(cfg), "--quiet"]
        assert main([*args, "--out", str(tmp_path / "a")]) == 0
        assert torch.get_num_threads() == 1
        assert main([*args, "--out", str(tmp_path / "b"), "--threads", "2"]) == 0
        assert torch.get_num_threads() == 2
        assert main([*args, "--out", str(tmp_path / "c"), "--threads", "0"]) == 2
        assert "--threads must be a positive integer, got 0" in capsys.readouterr().err
    finally:
        torch.set_num_threads(before)


class _CreatesAFile:
    """Unpickling this calls ``Path.touch`` on the target: a stand-in for any code in a crafted file."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (Path.touch, (self.target,))


@pytest.mark.parametrize("loader", ["api", "cli"])
def test_loading_a_crafted_pickle_runs_no_code(loader, tmp_path):
    # Regression: torch.load(weights_only=False) executed pickled payloads.
    target = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"format_version": 1, "algo": "mappo", "payload": _CreatesAFile(target)}, evil)
    if loader == "api":
        with pytest.raises(ValueError, match="refused without running it"):
            MAPPO.load(evil)
    else:
        assert cli_main(["eval", "--checkpoint", str(evil)]) == 2
    assert not target.exists(), "loading the checkpoint ran the code inside it"
