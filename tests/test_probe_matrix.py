"""A matrix of hostile inputs to `concomm`, one case per class of the
reliability issue and more: every one must end at once with exit code 2 and
one `error:` line, never a hang (each runs under a timeout), a panic, an
abort, or a file of the user's changed."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEADER = "node_from,node_to,edgecategory,length_m,lon1,lat1,lon2,lat2\n"
GOOD_ROW = "1,2,G,91.2,16.33,48.16,16.331,48.161\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory, concomm) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("probe")
    f = {"dir": d}
    os.mkfifo(d / "pipe")
    f["pipe"] = d / "pipe"
    for name, row in {
        "huge_coord": "1,2,G,10,1e300,48.16,-1e300,48.161\n",
        "far_lon": "1,2,G,10,16.33,48.16,1e5,48.161\n",
        "long_edge": "1,2,G,1e308,16.33,48.16,16.331,48.161\n",
        "nan_length": "1,2,G,NaN,16.33,48.16,16.331,48.161\n",
    }.items():
        (d / f"{name}.csv").write_text(HEADER + GOOD_ROW + row)
        f[name] = d / f"{name}.csv"
    (d / "passwd.csv").write_text("root:x:0:0:private words\n")
    f["passwd"] = d / "passwd.csv"
    (d / "nested.toml").write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    f["nested"] = d / "nested.toml"
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00rho = 1\n")
    f["binary"] = d / "binary.toml"
    (d / "nan.toml").write_text("rho = nan\n")
    f["nan"] = d / "nan.toml"
    (d / "procedural_path.toml").write_text('[world.map]\npath = "x.csv"\n')
    f["procedural_path"] = d / "procedural_path.toml"
    stations = ", ".join("[1.0, 1.0]" for _ in range(5000))
    (d / "stations.toml").write_text(f"[world]\nstations = [{stations}]\n")
    f["stations"] = d / "stations.toml"
    run = d / "run"
    tiny = ["--set", "warmup_steps=20", "--set", "batch_size=16", "--set", "eval_every=30", "--set", "eval_steps=10"]
    done = subprocess.run([concomm, "train", "--steps", "30", "--out", str(run), "--quiet", *tiny], capture_output=True)
    assert done.returncode == 0, done.stderr
    f["ckpt"] = run / "checkpoint.safetensors"
    data = bytearray(f["ckpt"].read_bytes())
    data[len(data) // 2] ^= 0x40
    (d / "flipped.safetensors").write_bytes(bytes(data))
    f["flipped"] = d / "flipped.safetensors"
    (d / "truncated.safetensors").write_bytes(bytes(data[: len(data) // 3]))
    f["truncated"] = d / "truncated.safetensors"
    mine = d / "mine"
    mine.mkdir()
    for name in ("config.toml", "metrics.csv", "replay-notes.safetensors"):
        (mine / name).write_text("mine")
    f["mine"] = mine
    return f


CASES = {
    # unbounded work and blocking reads
    "map with a 1e300 coordinate": lambda f: ["train", "--steps", "10", "--map", str(f["huge_coord"])],
    "map with a longitude of 1e5": lambda f: ["train", "--steps", "10", "--map", str(f["far_lon"])],
    "map with a 1e308 m edge": lambda f: ["train", "--steps", "10", "--map", str(f["long_edge"])],
    "map with a NaN length": lambda f: ["train", "--steps", "10", "--map", str(f["nan_length"])],
    "a file that is no street graph": lambda f: ["train", "--steps", "10", "--map", str(f["passwd"])],
    "a pipe as config": lambda f: ["train", "--steps", "10", "--config", str(f["pipe"])],
    "a pipe as checkpoint": lambda f: ["eval", "--checkpoint", str(f["pipe"])],
    "/dev/zero as checkpoint": lambda f: ["eval", "--checkpoint", "/dev/zero"],
    "a folder as config": lambda f: ["train", "--steps", "10", "--config", str(f["dir"])],
    "5,000 stations": lambda f: ["train", "--steps", "10", "--config", str(f["stations"])],
    # eval flags
    "episodes past usize": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--episodes", "18446744073709551615"],
    "1e11 episodes": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--episodes", "100000000000"],
    "1e8 steps": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--steps", "100000000"],
    "the checkpoint as heat map": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--heatmap", str(f["ckpt"])],
    "the checkpoint as GIF": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--gif", str(f["ckpt"])],
    "a negative penalty": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--penalty", "-1"],
    "an unknown shield": lambda f: ["eval", "--checkpoint", str(f["ckpt"]), "--shield", "wall"],
    # what the user owns
    "train into the user's folder": lambda f: ["train", "--steps", "10", "--out", str(f["mine"])],
    "train into it with --overwrite": lambda f: ["train", "--steps", "10", "--out", str(f["mine"]), "--overwrite"],
    "resume past the step limit": lambda f: ["train", "--resume", str(f["ckpt"].parent), "--steps", "1099511627777"],
    # corrupted or contradictory input
    "a flipped byte in a checkpoint": lambda f: ["eval", "--checkpoint", str(f["flipped"])],
    "a truncated checkpoint": lambda f: ["eval", "--checkpoint", str(f["truncated"])],
    "a config nested 100,000 deep": lambda f: ["train", "--steps", "10", "--config", str(f["nested"])],
    "a config that is not UTF-8": lambda f: ["train", "--steps", "10", "--config", str(f["binary"])],
    "NaN in a config": lambda f: ["train", "--steps", "10", "--config", str(f["nan"])],
    "map.path with the procedural source": lambda f: ["train", "--steps", "10", "--config", str(f["procedural_path"])],
    "a --set value with a line break": lambda f: ["train", "--steps", "10", "--set", "rho=0.3\nhidden=7"],
    "a mistyped key": lambda f: ["train", "--steps", "10", "--set", "rhoo=0.3"],
    "an out-of-range value": lambda f: ["train", "--steps", "10", "--set", "gamma=1.5"],
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_input_is_one_clear_error(case, concomm, files, tmp_path):
    args = CASES[case](files)
    if args[0] == "train" and "--out" not in args and "--resume" not in args:
        args += ["--out", str(tmp_path / "out")]  # a refused config must leave no folder either
    done = subprocess.run([concomm, *args], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, f"{case}: exit {done.returncode}: {done.stderr[-800:]}"
    assert "panicked" not in done.stderr and done.stderr.startswith("error"), f"{case}: {done.stderr[-800:]}"
    assert "private words" not in done.stderr, "a file's content is not echoed"
    mine = files["mine"]
    assert sorted(p.name for p in mine.iterdir()) == ["config.toml", "metrics.csv", "replay-notes.safetensors"]
    assert all((mine / n).read_text() == "mine" for n in ("config.toml", "metrics.csv"))
    if args[0] == "train" and "--resume" not in args and "mine" not in " ".join(args):
        assert not (tmp_path / "out").exists(), f"{case}: a refused run left a folder"
