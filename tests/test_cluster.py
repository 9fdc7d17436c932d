"""scripts/reproduce on a two-node Ray cluster without a shared disk
(`--node-dir`): each node's trials write to their own local folder and hand
their run folders to Tune's storage; a node is killed mid-trial, its trial
is retried on the other node, and the sweep still finishes with every run
complete and the report whole. Both nodes run on loopback
(`ray.cluster_utils.Cluster`), one CPU each."""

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
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    worker = c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c, worker
    c.shutdown()


def test_a_sweep_without_a_shared_disk_survives_a_lost_node(cluster, tmp_path):
    c, worker = cluster
    results, storage, nodes = tmp_path / "results", tmp_path / "storage", tmp_path / "nodes"
    cmd = [str(ROOT / "scripts" / "reproduce"), "--budget", "smoke", "--experiments", "1"]
    cmd += ["--results", str(results), "--address", c.address, "--storage", str(storage), "--node-dir", str(nodes)]
    log = (tmp_path / "driver.log").open("w")
    env = dict(os.environ, CONCOMM_VENV=sys.prefix)
    driver = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        # Kill the worker node while one of its trials trains.
        deadline = time.monotonic() + 600
        worker_dir = nodes / worker.node_id
        while not running_trials(worker_dir) and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        killed = running_trials(worker_dir)
        assert killed, "no trial ran on the worker node: " + (tmp_path / "driver.log").read_text()[-3000:]
        c.remove_node(worker, allow_graceful=False)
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
    # Every run trained on a node's own folder, never in --results (the
    # driver's), and both nodes trained some.
    head_dirs = [d for d in nodes.iterdir() if d.name != worker.node_id]
    assert len(head_dirs) == 1 and running_trials(head_dirs[0])
    trained_where = {p.relative_to(d).as_posix() for d in nodes.iterdir() for p in running_trials(d)}
    assert {t["id"] for t in planned if t["kind"] != "reference"} <= trained_where
    # The trial on the lost node finished on the other one.
    for run in killed:
        trial_id = run.relative_to(worker_dir).as_posix()
        assert (head_dirs[0] / trial_id / "summary.json").exists(), trial_id
    for t in planned:
        assert (Path(t["out"]) / "timing.json").exists(), t["id"]
    report = (results / "REPORT.md").read_text()
    assert "Partial" not in report
    assert f"collected {len(planned)} run folders" in out
