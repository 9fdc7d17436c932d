"""scripts/bench_external.py: its smoke budget trains every integrated
learner through its own command and tabulates them with the reference
fleets; a second call reuses the finished runs."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("stable_baselines3")
pytest.importorskip("torchrl")


def test_smoke_budget_compares_every_learner_and_resumes(tmp_path):
    out = tmp_path / "bench"
    cmd = [sys.executable, str(ROOT / "scripts" / "bench_external.py"), "--budget", "smoke", "--out", str(out)]
    first = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stdout + first.stderr
    table = (out / "bench_external.md").read_text().splitlines()
    rows = {line.split("|")[1].strip(): line for line in table if line.startswith("| ") and "---" not in line}
    for name in ("ConComm (native Rust)", "SB3 PPO (SuperSuit)", "TorchRL MAPPO", "greedy fleet (no learning)"):
        assert name in rows, table
    for learner in ("native", "sb3", "torchrl"):
        assert (out / learner / "0" / "summary.json").exists()
    assert (out / "bench_external.png").stat().st_size > 0
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and again.stdout.count("finished before, reused") == 3, again.stdout


def test_unknown_learner_is_a_clear_error(capsys):
    spec = importlib.util.spec_from_file_location("bench_external", ROOT / "scripts" / "bench_external.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--learners", "pymarl"])
    assert exit_info.value.code == 2
    assert (
        "unknown learner(s) ['pymarl']; expected a comma-separated subset of native,sb3,torchrl,rllib,agilerl,benchmarl,tianshou"
        in capsys.readouterr().err
    )
