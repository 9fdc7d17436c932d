"""scripts/bench_peers.py: the peers are optional; where one is missing the
script names it and goes on (the test venv has none of them)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load():
    spec = importlib.util.spec_from_file_location("bench_peers", SCRIPTS / "bench_peers.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_peers"] = module
    spec.loader.exec_module(module)
    return module


def test_missing_peers_are_named_and_skipped(capsys):
    bench = load()
    # Each peer's import chain, in order: the first missing module is named.
    chains = {"mpe2": ["mpe2"], "VMAS": ["torch", "vmas"], "JaxMARL": ["jax", "jaxmarl"]}
    missing = {
        peer: next(m for m in chain if importlib.util.find_spec(m) is None)
        for peer, chain in chains.items()
        if any(importlib.util.find_spec(m) is None for m in chain)
    }
    if not missing:
        pytest.skip("every peer is installed here; the skip path cannot be seen")
    assert bench.main(["--rounds", "1", "--seconds", "0.05", "--only", "zzz-no-such-peer"]) == 0
    assert bench.main(["--rounds", "1", "--seconds", "0.05"]) == 0
    out = capsys.readouterr().out
    for peer, module in missing.items():
        assert f"skipped {peer}" in out and f"{module} is not installed" in out, out
    assert "| peer | ours |" in out


def test_bad_arguments_are_refused():
    bench = load()
    with pytest.raises(SystemExit) as e:
        bench.main(["--rounds", "0"])
    assert e.value.code == 2
