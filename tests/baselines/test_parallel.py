"""Evaluation, benchmark and reproduction on every core: the same numbers as the sequential run,
and progress bars on stderr that --no-progress and --json turn off."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines import benchmark, cli, reproduce
from baselines.parallel import map_ordered


def test_map_ordered_keeps_the_order_counts_and_reraises():
    done = []
    assert map_ordered(lambda x: x * x, range(7), workers=3, on_done=lambda: done.append(1)) == [x * x for x in range(7)]
    assert len(done) == 7

    def boom(x):
        if x == 2:
            raise RuntimeError("job 2")
        return x

    with pytest.raises(RuntimeError, match="job 2"):
        map_ordered(boom, range(4), workers=2)
    with pytest.raises(ValueError, match="workers"):
        map_ordered(boom, range(4), workers=0)


def _plain(document):
    document = dict(document)
    curves, schedules = document.pop("_curves"), document.pop("_schedules")
    return json.dumps(document, sort_keys=True), {k: np.asarray(v).tolist() for k, v in curves.items()}, schedules


def test_the_benchmark_on_two_threads_equals_the_sequential_one():
    config = benchmark.BenchmarkConfig(test_scenarios=2, paper_episodes=1, iterations=2, rules_only=True,
                                       best_constant_episodes=1, best_constant_cache=None)
    sequential = benchmark.run_benchmark(config, workers=1)
    threaded = benchmark.run_benchmark(config, workers=2)
    assert _plain(sequential) == _plain(threaded)
    assert {row["tuner"] for row in threaded["rows"]} >= {"pi-only", "pi-ff", "paper", "best-constant"}


def test_the_reproduction_on_two_threads_equals_the_sequential_one():
    one = reproduce.reproduce(iterations=1, long_iterations=2, workers=1)["document"]
    two = reproduce.reproduce(iterations=1, long_iterations=2, workers=2)["document"]
    assert json.dumps(one, sort_keys=True) == json.dumps(two, sort_keys=True)


def test_evaluate_shows_a_progress_bar_unless_told_not_to(capsys):
    argv = ["evaluate", "--tuner", "paper", "--split", "paper", "--episodes", "2", "--iterations", "1"]
    assert cli.main(argv) == 0
    assert "episodes:" in capsys.readouterr().err  # the bar (the log line says "2 episodes")
    assert cli.main(argv + ["--no-progress"]) == 0
    assert "episodes:" not in capsys.readouterr().err
    assert cli.main(argv + ["--json"]) == 0
    captured = capsys.readouterr()
    assert "episodes:" not in captured.err and json.loads(captured.out)["tuner"] == "paper"


def test_tune_rules_shows_a_progress_bar_unless_told_not_to(capsys, monkeypatch, tmp_path):
    from baselines import tuning

    monkeypatch.setattr(tuning, "tune_family", lambda family, track, budget, log: {"family": family, "track": track})
    argv = ["tune-rules", "--out", str(tmp_path / "t.json"), "--tracks", "short", "--families", "constant,sa",
            "--overwrite"]
    assert cli.main(argv) == 0
    assert "tune-rules: searches" in capsys.readouterr().err
    assert cli.main(argv + ["--no-progress"]) == 0
    assert "tune-rules: searches" not in capsys.readouterr().err
    assert cli.main(argv + ["--json"]) == 0
    captured = capsys.readouterr()
    assert "tune-rules: searches" not in captured.err and set(json.loads(captured.out)["results"]) == {
        "short/constant", "short/sa"}
