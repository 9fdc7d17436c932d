"""Shared fixtures of the Python tests (run by scripts/test)."""

import os
import subprocess
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def concomm() -> str:
    """The release `concomm` binary, built once for the session."""
    subprocess.run(["cargo", "build", "--release", "-q", "--locked", "--bin", "concomm"], cwd=ROOT, check=True)
    return str(Path(os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))) / "release" / "concomm")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_actions(env, rng):
    """Unit-box actions for every live agent, some outside [-1, 1] to exercise clipping."""
    return {a: rng.uniform(-1.2, 1.2, env.action_space(a).shape).astype(np.float32) for a in env.agents}
