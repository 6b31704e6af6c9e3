"""The throughput benchmark's meters count what they say: transitions, not resets (a vector env's
autoreset step is a reset under Gymnasium's next-step autoreset), and Amdahl's law backwards."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_vector  # noqa: E402


def test_meters_count_transitions_not_resets():
    kwargs = {"iterations": 3}  # K = 3 updates an episode
    single, batched = bench_vector.Meter(bench_vector.ILC, None, 1.0, **kwargs), \
        bench_vector.Meter(bench_vector.ILC, 2, 1.0, **kwargs)
    # 8 steps of 2 sub-envs: episodes end at steps 3 and 7, whose next steps (4 and 8) only reset
    assert sum(single.step() for _ in range(8)) == 8
    assert [batched.step() for _ in range(8)] == [2, 2, 2, 0, 2, 2, 2, 0]
    for meter in (single, batched):
        meter.env.close()


def test_needed_speedup_is_amdahls_law_backwards():
    # 0.7 s collecting of a 1 s step, learning 0.3 s: 1.5x needs collecting in 1/1.5 - 0.3 s
    assert bench_vector.needed_speedup(1.0, 0.7, 0.3, 1.5) == pytest.approx(0.7 / (1 / 1.5 - 0.3))
    # batched learning faster than the reference's asks less of collecting
    assert bench_vector.needed_speedup(1.0, 0.7, 0.2, 1.5) < bench_vector.needed_speedup(1.0, 0.7, 0.3, 1.5)
    assert bench_vector.needed_speedup(1.0, 0.3, 0.7, 1.5) == math.inf


def test_the_json_report_has_no_infinities():
    report = {"need": math.inf, "rows": [1.0, math.nan, {"x": -math.inf}], "ok": 2}
    assert bench_vector._finite(report) == {"need": None, "rows": [1.0, None, {"x": None}], "ok": 2}


@pytest.mark.slow
def test_every_env_section_runs_and_reports(capsys):
    # the whole script but training, in short windows: every meter builds, steps and closes
    assert bench_vector.main(["--seconds", "0.3", "--repeats", "1", "--skip-train", "--json"]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert {"kernel", "ilc", "ilc_train", "track", "zpath"} <= set(report)
    assert all(row["steps_per_s"] > 0 for row in report["ilc_train"].values())
