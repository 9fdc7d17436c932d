"""One spelling per config key in each place (the README's Configuration
table): every key `concomm keys` lists is accepted by `--set` as listed, the
spellings the table refuses are refused with a suggestion, and Python's
keywords take the dict form and the one double-underscore alias."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import mobile_sensing as ms

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


@pytest.fixture(scope="module")
def keys(concomm) -> list[tuple[str, str]]:
    listed = subprocess.run([concomm, "keys"], capture_output=True, text=True, check=True).stdout
    return [tuple(part.strip() for part in line.split("=", 1)) for line in listed.splitlines()]


def run(concomm: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([concomm, "reference", "--json", *args], capture_output=True, text=True, timeout=120)


def test_every_listed_key_is_accepted_by_set_as_listed(concomm, keys):
    assert len(keys) > 60 and ("rho", "0.5") in keys and any(k == "world.comm.range" for k, _ in keys)
    # All at once: one run checks every spelling (each alone is the same parser).
    args = [a for k, v in keys for a in ("--set", f"{k}={v}")]
    done = run(concomm, *args)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize(
    "spelling, suggestion",
    [
        ("comm.range=8", "did you mean `world.comm.range`?"),
        ("num_vehicles=6", "did you mean `world.num_vehicles`?"),
        ("world.rho=0.25", "did you mean --set rho=0.25?"),
        ("world.comm.rnage=8", "did you mean `world.comm.range`?"),
    ],
)
def test_a_spelling_the_table_refuses_is_refused_with_a_suggestion(concomm, spelling, suggestion):
    done = run(concomm, "--set", spelling)
    assert done.returncode == 2 and suggestion in done.stderr, done.stderr


def test_every_world_key_without_its_prefix_is_refused_naming_the_prefixed_one(concomm, keys):
    for key, value in keys:
        if key.startswith("world."):
            done = run(concomm, "--set", f"{key[len('world.') :]}={value}")
            assert done.returncode == 2 and f"did you mean `{key}`?" in done.stderr, (key, done.stderr)


def test_a_world_table_at_a_training_files_top_level_says_where_it_goes(concomm, tmp_path):
    config = tmp_path / "run.toml"
    config.write_text("rho = 0.25\n[comm]\nrange = 8.0\n")
    done = run(concomm, "--config", str(config))
    assert done.returncode == 2 and "as the table [world.comm]" in done.stderr, done.stderr
    config.write_text("rho = 0.25\n[world.comm]\nrange = 8.0\n")
    assert run(concomm, "--config", str(config)).returncode == 0


def test_python_keywords_take_the_dict_and_the_double_underscore_and_nothing_else():
    assert ms.VectorEnv(1, comm={"range": 8.0}).config["comm"]["range"] == 8.0
    assert ms.VectorEnv(1, comm__range=8.0).config["comm"]["range"] == 8.0
    with pytest.raises(ValueError, match=r"comm__range=\.\.\. here \(or as a dict, comm=\{\.\.\.\}\)"):
        ms.VectorEnv(1, **{"comm.range": 8.0})
    with pytest.raises(ValueError, match=r"the \[world\] table belongs to concomm's training configs"):
        ms.VectorEnv(1, world={"comm": {"range": 8.0}})


def test_the_readme_lists_the_spellings_this_test_checks():
    for text in ("world.comm.range=8", "`rho=0.25`", "[world.comm]", 'comm={"range": 8.0}', "comm__range=8.0"):
        assert text in README, text
