"""scripts/reproduce on a two-node Ray cluster without a shared disk
(`--node-dir`): each node's trials write to their own local folder and hand
their run folders to Tune's storage; the node is killed while a baseline
(MADDPG) trial trains on it, the trial is retried on another node, and the
sweep still finishes with every run complete and the report whole. The
nodes run on loopback (`ray.cluster_utils.Cluster`), one CPU each."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import reproduce  # noqa: E402


def running_trials(node_dir: Path) -> list[Path]:
    """Run folders under one node's local folder that have begun to train."""
    return [p.parent for p in node_dir.glob("*/*/*/metrics.csv")]


@pytest.fixture
def cluster():
    """A head that runs no trial (0 CPUs) and one worker of 1 CPU: every trial
    runs on the worker until the test adds a second."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
    worker = c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c, worker
    c.shutdown()


def test_a_sweep_without_a_shared_disk_survives_a_node_lost_in_a_baseline_trial(cluster, tmp_path):
    c, first = cluster
    results, storage, nodes = tmp_path / "results", tmp_path / "storage", tmp_path / "nodes"
    cmd = [str(ROOT / "scripts" / "reproduce"), "--budget", "smoke", "--experiments", "1"]
    cmd += ["--results", str(results), "--address", c.address, "--storage", str(storage), "--node-dir", str(nodes)]
    log = (tmp_path / "driver.log").open("w")
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    driver = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    baseline = nodes / first.node_id / "convergence" / "maddpg" / "0"
    try:
        # The grid runs the native runs first, then MADDPG: kill the node
        # while MADDPG trains there (its first evaluation is written), with a
        # second node ready to take the retry and the rest.
        deadline = time.monotonic() + 600
        while not (baseline / "metrics.csv").exists() and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert (baseline / "metrics.csv").exists(), (tmp_path / "driver.log").read_text()[-3000:]
        assert not (baseline / "summary.json").exists(), "MADDPG finished before the node was lost"
        second = c.add_node(num_cpus=1)
        c.remove_node(first, allow_graceful=False)
        driver.wait(timeout=900)
    finally:
        if driver.poll() is None:
            driver.kill()
        log.close()
    out = (tmp_path / "driver.log").read_text()
    assert driver.returncode == 0, out[-4000:]

    planned = reproduce.plan_trials(
        reproduce.select(reproduce.load_experiments(), [1]), reproduce.load_budget("smoke"), results, Path("/d")
    )
    assert all(reproduce.is_complete(t) for t in planned), [t["id"] for t in planned if not reproduce.is_complete(t)]
    # Every run trained in a node's own folder, never in --results (the
    # driver's): the native runs on the first node, the rest on the second,
    # and MADDPG on both (lost on the first, retried on the second).
    trained = {d.name: {p.relative_to(d).as_posix() for p in running_trials(d)} for d in nodes.iterdir()}
    assert set(trained) == {first.node_id, second.node_id}
    assert "convergence/concomm/0" in trained[first.node_id]
    assert "convergence/maddpg/0" in trained[first.node_id] & trained[second.node_id]
    assert (nodes / second.node_id / "convergence" / "maddpg" / "0" / "summary.json").exists()
    assert {t["id"] for t in planned if t["kind"] != "reference"} <= trained[first.node_id] | trained[second.node_id]
    for t in planned:
        assert (Path(t["out"]) / "timing.json").exists(), t["id"]
    report = (results / "REPORT.md").read_text()
    assert "Partial" not in report
    assert f"collected {len(planned)} run folders" in out
