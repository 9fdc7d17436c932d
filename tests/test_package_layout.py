"""The env package is the env: `mobile_sensing` holds the world, the vector
API, evaluation and reference code, and imports no trainer; the trainers for
external libraries are `concomm_integrations` (integrations-py/)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys


def test_the_env_package_ships_no_trainers():
    assert importlib.util.find_spec("mobile_sensing.integrations") is None
    assert importlib.util.find_spec("concomm_integrations") is not None


def test_importing_the_env_pulls_in_no_training_library():
    code = (
        "import sys, mobile_sensing\n"
        "mobile_sensing.parallel_env().reset(seed=0)\n"
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'torchrl', 'ray') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout
