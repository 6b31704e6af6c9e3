"""The throughput benchmark's meters count what they say: transitions, not resets (a vector env's
autoreset step is a reset under Gymnasium's next-step autoreset), and its Amdahl's-law figure."""

import json
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest


BENCHMARKS = str(Path(__file__).resolve().parents[1] / "benchmarks")


def _import_bench_vector():
    """The script as a module, leaving this process as it was: importing it pins BLAS/OpenMP threads
    (environment variables) and it lives outside the packages (sys.path)."""
    environ, path = dict(os.environ), list(sys.path)
    sys.path.insert(0, BENCHMARKS)
    try:
        import bench_vector
    finally:
        os.environ.clear()
        os.environ.update(environ)
        sys.path[:] = path
    return bench_vector


bench_vector = _import_bench_vector()


def test_meters_count_transitions_not_resets():
    kwargs = {"iterations": 3}  # K = 3 updates an episode
    single = bench_vector.Meter(bench_vector.ILC, None, 1.0, **kwargs)
    batched = bench_vector.Meter(bench_vector.ILC, 2, 1.0, **kwargs)
    # 8 steps of 2 sub-envs: episodes end at steps 3 and 7, whose next steps (4 and 8) only reset
    assert [batched.step() for _ in range(8)] == [2, 2, 2, 0, 2, 2, 2, 0]
    assert sum(single.step() for _ in range(8)) == 8 and single.env.unwrapped.iteration == 2  # reset after step 6
    for meter in (single, batched):
        meter.close()


def test_per_period_env_counts_transitions_too():
    meter = bench_vector.Meter(bench_vector.ZPATH, 2, 0.2)
    counts = [meter.step() for _ in range(3002)]
    # a 3001-period pass: 3001 transitions a sub-env, then one step that only resets both
    assert counts[:3001] == [2] * 3001 and counts[3001] == 0
    meter.close()


def test_sb3_vector_envs_count_every_step(monkeypatch):
    # SB3 resets a finished sub-env within the step: every step is n transitions (SubprocMeter's rule)
    from baselines.train import make_vec_env

    class DummyMeter(bench_vector.SubprocMeter):
        def __init__(self) -> None:
            self.n, self.steps = 2, 0
            self.env = make_vec_env(bench_vector.ILC, 2, 0, {"iterations": 3}, "dummy")
            self.pool = np.zeros((16, 2) + self.env.action_space.shape, dtype=np.float32)
            self.env.reset()

    meter = DummyMeter()
    assert [meter.step() for _ in range(8)] == [2] * 8
    meter.close()


def test_needed_speedup_is_amdahls_law_backwards():
    need = bench_vector.needed_speedup
    # 0.7 s collecting of a 1 s step, learning 0.3 s: 1.5x needs collecting in 1/1.5 - 0.3 s
    assert need(1.0, 0.7, 0.3, 1.5) == pytest.approx(0.7 / (1 / 1.5 - 0.3))
    # with the reference's own learning time it is the share form, s / (1/t - (1 - s))
    for share in (0.5, 0.71, 0.95):
        assert need(2.0, 2.0 * share, 2.0 * (1 - share), 1.5) == pytest.approx(share / (1 / 1.5 - (1 - share)))
    assert need(1.0, 0.7, 0.2, 1.5) < need(1.0, 0.7, 0.3, 1.5)  # faster learning asks less of collecting
    assert need(1.0, 0.3, 0.7, 1.5) == math.inf


def test_the_training_rows_need_uses_subprocs_step_and_batcheds_learning(monkeypatch, capsys):
    # steady rates and collecting shares per kind: subproc 100 steps/s, 70 % collecting; batched
    # 125 steps/s, 76 % collecting (learning 1.92 ms a step against subproc's 3 ms)
    rates = {"batched": (125.0, 125.0, 0.76), "subproc": (100.0, 100.0, 0.70), "dummy": (90.0, 90.0, 0.75)}
    monkeypatch.setattr(bench_vector, "train_rate", lambda run, kind, steps: rates[kind])
    monkeypatch.setattr(bench_vector, "TRAINING", {"sac": bench_vector.TRAINING["sac"]})
    assert bench_vector.main(["--train-only", "--repeats", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)["train"]["sac"]
    expected = 0.007 / (0.01 / bench_vector.GOAL_X_SUBPROC - 0.24 / 125.0)
    assert report["env_needed_x_subproc"] == pytest.approx(expected)
    assert report["steady"]["batched_x_subproc"] == pytest.approx(1.25)
    rates["batched"] = (10.0, 10.0, 0.5)  # learning alone slower than 1.5x subproc's whole step: null
    assert bench_vector.main(["--train-only", "--repeats", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["train"]["sac"]["env_needed_x_subproc"] is None


def test_the_json_report_has_no_infinities():
    report = {"need": math.inf, "rows": [1.0, math.nan, {"x": -math.inf}], "ok": 2}
    assert json.loads(bench_vector.dumps(report)) == {"need": None, "rows": [1.0, None, {"x": None}], "ok": 2}


@pytest.mark.slow
def test_every_env_section_runs_and_reports(capsys, monkeypatch):
    # the whole script but training, in short windows: every meter builds, steps and closes
    monkeypatch.syspath_prepend(BENCHMARKS)  # its old-kernel meter imports bench_simulator, as a script would
    assert bench_vector.main(["--seconds", "0.3", "--repeats", "1", "--skip-train", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"kernel", "ilc", "ilc_train", "track", "zpath"} <= set(report)
    assert all(row["steps_per_s"] > 0 for row in report["ilc_train"].values())
