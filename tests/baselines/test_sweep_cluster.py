"""Sweeps on a real Ray cluster: two nodes on this machine (`ray.cluster_utils.Cluster`, each its own
raylet and object store, one CPU each), joined with `--address` as a user joins theirs; then the
worker node is killed while a trial runs on it, and the trial must be rerun on the node left,
continue from its run's checkpoint, and the table come out complete.

Marked `cluster` (CI runs it: the default markers deselect only `slow` and `benchmark`); deselect
with `-m "not cluster"`. It keeps to about a minute on two cores: tiny trials, one CPU per node.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
ray = pytest.importorskip("ray")
pytest.importorskip("ray.tune")

from baselines import cli, train  # noqa: E402

pytestmark = pytest.mark.cluster

TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
EVALUATION = {"splits": {"test": 1, "paper": 1}, "iterations": 2, "seed": 1000, "every": 10_000, "episodes": 1,
              "split": "test"}
HEAD_CONFIG = {"health_check_initial_delay_ms": 0, "health_check_period_ms": 500, "health_check_failure_threshold": 4}
"""Notice a dead node within about 2 s instead of Ray's default half a minute."""


def _sweep_file(folder: Path, name: str, total: int) -> Path:
    data = {"kind": "matrix", "name": name, "algos": ["ppo"], "seeds": [0, 1], "rules": [], "total_timesteps": total,
            "n_envs": 1, "checkpoint_freq": 64, "hyperparams": {"ppo": TINY_PPO}, "evaluation": EVALUATION,
            "max_failures": 2}
    path = folder / f"{name}.yml"
    path.write_text(json.dumps(data))  # JSON is YAML
    return path


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    assert not ray.is_initialized(), "another test left Ray running"
    cluster = Cluster(initialize_head=True, enable_token_auth=False,
                      head_node_args={"num_cpus": 1, "include_dashboard": False, "_system_config": HEAD_CONFIG})
    worker = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        yield cluster, worker
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()


def _check_complete(document: dict) -> None:
    assert document["complete"] and not document["errors"] and not document["unfinished"], document["trials"]
    assert sorted(t["trial"] for t in document["trials"]) == ["rl-ppo/seed0", "rl-ppo/seed1"]
    assert all(t["status"] == "finished" for t in document["trials"])
    rows = {(r["split"], r["tuner"]): r for r in document["rows"]}
    assert set(rows) == {("test", "rl-ppo"), ("paper", "rl-ppo")}
    assert all(r["seeds"] == 2 and r["final_sigma"]["mean"] is not None for r in rows.values())


def test_a_sweep_runs_on_a_two_node_cluster_and_survives_losing_a_node(cluster, tmp_path, capsys):
    cluster, worker = cluster
    out = tmp_path / "tiny"
    code = cli.main(["sweep", str(_sweep_file(tmp_path, "tiny", 64)), "--out", str(out), "--address", cluster.address,
                     "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    _check_complete(json.loads(captured.out))
    assert not ray.is_initialized()  # the sweep left the cluster as it found it, running
    assert len([n for n in cluster.list_all_nodes()]) == 2

    # Both trials start, one on each node (one CPU each); once both have a checkpoint, the worker
    # node dies. Its trial fails, Tune reruns it on the head, and the rerun resumes its run.
    out = tmp_path / "lossy"
    runs = [out / "runs" / "ppo" / f"seed{s}" for s in (0, 1)]
    killed = threading.Event()

    def kill_the_worker_node() -> None:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and not all(train.checkpoint_folders(run) for run in runs):
            time.sleep(0.1)
        if all(train.checkpoint_folders(run) for run in runs):
            cluster.remove_node(worker, allow_graceful=False)
            killed.set()

    killer = threading.Thread(target=kill_the_worker_node, daemon=True)
    killer.start()
    code = cli.main(["sweep", str(_sweep_file(tmp_path, "lossy", 1024)), "--out", str(out), "--address",
                     cluster.address, "--json"])
    captured = capsys.readouterr()
    killer.join(timeout=10)
    assert killed.is_set(), "the trials never both reached a checkpoint"
    assert code == 0, captured.err
    document = json.loads(captured.out)
    _check_complete(document)
    # Exactly one trial failed (Tune recorded its error) and was rerun to the end, from its checkpoint.
    failed = [t for t in ("rl-ppo_seed0", "rl-ppo_seed1") if (out / "tune" / t / "error.txt").exists()]
    assert len(failed) == 1, failed
    summaries = {run.name: json.loads((run / "summary.json").read_text()) for run in runs}
    assert all(s["num_timesteps"] == 1024 for s in summaries.values())
    rerun = summaries[failed[0].split("_")[1]]
    assert rerun["resumed_from"] is not None and rerun["resumed_from"] >= 64, rerun
