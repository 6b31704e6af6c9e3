"""Stopping and showing work: a failed job or Ctrl-C stops a parallel map at once (not after the
running jobs), progress bars are closed on every exit and cover the long quiet phases, a bad
``--env`` factory is one line, and ``--workers`` reaches the single-split benchmark."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import pytest

from baselines import benchmark, benchmark_report, benchmark_tracks, cli, evaluate, reproduce
from baselines.episodes import TrackEpisode
from baselines.parallel import NullBar, check_stopped, map_ordered

JOB_S = 20.0
"""How long a job would run if nobody stopped it; every bound below is far under it."""
PROMPT_S = 3.0


def _loop_until_stopped(ended: list[str]) -> None:
    """A long job that checks between its 'passes', as the long ILC runs do."""
    try:
        deadline = time.monotonic() + JOB_S
        while time.monotonic() < deadline:
            check_stopped()
            time.sleep(0.01)
    finally:
        ended.append("looper")


def _sigint_main_thread_when(condition, delay: float = 0.2) -> dict[str, float]:
    """Ctrl-C as the terminal sends it (SIGINT, to the main thread), once `condition()` holds;
    the dict gets the time it was sent, under "sent"."""
    sent: dict[str, float] = {}

    def send() -> None:
        deadline = time.monotonic() + JOB_S
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(delay)
        sent["sent"] = time.monotonic()
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

    threading.Thread(target=send, daemon=True).start()
    return sent


def _jobs_running() -> bool:
    return any(t.name.startswith("odv-jobs") for t in threading.enumerate())


def _wait_for(condition, within: float = PROMPT_S) -> bool:
    deadline = time.monotonic() + within
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


# ------------------------------------------------------------------------------ the parallel map


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_a_failing_job_stops_the_map_without_waiting_for_the_running_ones(error):
    ended: list[str] = []
    started: list[int] = []

    def job(x: int) -> int:
        started.append(x)
        if x == 0:
            _loop_until_stopped(ended)
        elif x == 1:
            time.sleep(0.2)
            raise error("job 1")
        return x

    t0 = time.monotonic()
    with pytest.raises(error):
        map_ordered(job, range(8), workers=2)
    assert time.monotonic() - t0 < PROMPT_S
    assert _wait_for(lambda: ended == ["looper"])  # the running job stopped at its next check
    assert sorted(started) == [0, 1]  # the others were never started


def test_ctrl_c_in_the_caller_returns_at_once_even_from_jobs_that_never_check():
    release = threading.Event()
    started: list[int] = []

    def job(x: int) -> int:
        started.append(x)
        release.wait(JOB_S)  # a job with no check: it cannot be stopped, but need not be waited for
        return x

    sent = _sigint_main_thread_when(lambda: len(started) == 2)
    try:
        with pytest.raises(KeyboardInterrupt):
            map_ordered(job, range(6), workers=2)
        assert time.monotonic() - sent["sent"] < PROMPT_S
    finally:
        release.set()
    assert _wait_for(lambda: not _jobs_running())
    assert sorted(started) == [0, 1]


def test_check_stopped_is_a_no_op_outside_a_stopping_map():
    check_stopped()
    assert map_ordered(lambda x: (check_stopped(), x)[1], range(5), workers=2) == list(range(5))


def test_ctrl_c_stops_the_long_runs_of_the_reproduction():
    # 5000 passes per law (~10 s each): before, the two running laws were finished first
    assert _wait_for(lambda: not _jobs_running())  # the signal is for this map's threads, not another test's
    sent = _sigint_main_thread_when(_jobs_running, delay=0.3)
    with pytest.raises(KeyboardInterrupt):
        reproduce.reproduce(iterations=1, long_iterations=5000, workers=2)
    assert time.monotonic() - sent["sent"] < PROMPT_S
    assert _wait_for(lambda: not _jobs_running())  # they stopped between passes


# ------------------------------------------------------------------------------ progress bars


class RecordingBar(NullBar):
    """A bar that records being closed, and raises KeyboardInterrupt at its first step if told to."""

    made: list["RecordingBar"] = []

    def __init__(self, total: int, desc: str, enabled: bool = True, interrupt: bool = False) -> None:
        self.desc, self.interrupt, self.closed = desc, interrupt, False
        RecordingBar.made.append(self)

    def update(self, n: int = 1) -> None:
        if self.interrupt:
            raise KeyboardInterrupt

    def close(self) -> None:
        self.closed = True

    def __exit__(self, *exc: object) -> None:
        self.close()


@pytest.fixture
def interrupting_bars():
    RecordingBar.made = []

    def make(total: int, desc: str, enabled: bool = True) -> RecordingBar:
        return RecordingBar(total, desc, enabled, interrupt=True)

    return make


def test_the_reproduction_closes_its_bar_on_ctrl_c(monkeypatch, interrupting_bars):
    monkeypatch.setattr(reproduce, "progress", interrupting_bars)
    with pytest.raises(KeyboardInterrupt):
        reproduce.reproduce(iterations=1, long_iterations=2, workers=1, show_progress=True)
    assert RecordingBar.made and all(bar.closed for bar in RecordingBar.made)


def test_the_benchmark_closes_its_bar_on_ctrl_c(monkeypatch, interrupting_bars):
    monkeypatch.setattr(benchmark, "progress", interrupting_bars)
    monkeypatch.setattr(benchmark, "best_constant", lambda *a, **k: {"best": {"gamma": 0.5, "t_l": 0.295}})
    config = benchmark.BenchmarkConfig(test_scenarios=1, paper_episodes=1, iterations=1, rules_only=True,
                                       best_constant_cache=None)
    with pytest.raises(KeyboardInterrupt):
        benchmark.run_benchmark(config, workers=1, show_progress=True)
    assert RecordingBar.made and all(bar.closed for bar in RecordingBar.made)


def _episodes(tuner: str, scores: list[float], training_seed: int | None = None) -> list[TrackEpisode]:
    return [TrackEpisode(tuner, "short", "test", s, 1000 + s, 2, [[1.0, 1.0, 1.0]] * 3, [1.0, 0.5 * f + 0.5, f],
                         group="interp" if s % 2 == 0 else "extrap", training_seed=training_seed)
            for s, f in enumerate(scores)]


def _raw(reps: int = 20) -> dict:
    """A small benchmark v2 result: two rules and a learned tuner of two seeds on one track."""
    rows = [{"track": "short", "tuner": "paper", "kind": "rule", "split": "test",
             "episodes": _episodes("paper", [0.5, 0.6, 0.4, 0.7])},
            {"track": "short", "tuner": "constant", "kind": "rule", "split": "test",
             "episodes": _episodes("constant", [0.45, 0.5, 0.42, 0.6])},
            {"track": "short", "tuner": "rl-x", "kind": "learned", "split": "test",
             "episodes": _episodes("rl-x", [0.4, 0.45, 0.41, 0.5], 0) + _episodes("rl-x", [0.42, 0.5, 0.4, 0.55], 1)}]
    return {"rows": rows, "default_variant": {"tuner": "rl-x"}, "strongest_rule": {"short": "constant"},
            "rules_stale": False, "config": {"reps": reps, "tracks": ["short"]}}


def test_the_analysis_reports_each_row_with_the_estimates_of_one_call_per_track():
    from baselines import stats

    raw, done = _raw(), []
    document = benchmark_report.analyse(raw, on_row=lambda: done.append(1))
    assert len(done) == len(raw["rows"])
    matrices = {r["tuner"]: benchmark_report.score_matrix(r["episodes"]) for r in raw["rows"]}
    together = stats.interval_estimates(matrices, 20)  # the numbers row by row are those of one call
    assert {r["tuner"]: {"iqm": r["iqm"], "mean": r["mean"]} for r in document["rows"]} == together


def test_the_track_benchmark_shows_its_analysis_unless_told_not_to(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(benchmark_tracks, "run_benchmark", lambda config, log=None, show_progress=False: _raw())
    monkeypatch.setattr(benchmark_report, "write_outputs", lambda document, out: document)
    benchmark_report.run_and_write(None, tmp_path, show_progress=True)
    assert "benchmark: analysis" in capsys.readouterr().err
    benchmark_report.run_and_write(None, tmp_path, show_progress=False)
    assert "benchmark: analysis" not in capsys.readouterr().err


def test_evaluate_best_constant_shows_its_grid_search_unless_told_not_to(monkeypatch, capsys):
    monkeypatch.setattr(evaluate, "BEST_CONSTANT_GRID", {"gamma": (0.5,), "t_l": (0.295,)})
    argv = ["evaluate", "--tuner", "best-constant", "--split", "paper", "--episodes", "1", "--iterations", "1"]
    assert cli.main(argv) == 0
    assert "best constant: episodes" in capsys.readouterr().err
    for quiet in ("--no-progress", "--json"):
        assert cli.main(argv + [quiet]) == 0
        assert "best constant: episodes" not in capsys.readouterr().err


# ------------------------------------------------------------------------------ --env factories


FACTORIES = {
    "syntax": ("def make(**kwargs)\n    pass\n", "SyntaxError"),
    "none": ("def make(**kwargs):\n    return None\n", "returned NoneType, not an environment"),
    "raises": ("def make(**kwargs):\n    raise RuntimeError('plant exploded')\n", "RuntimeError: plant exploded"),
}


@pytest.mark.parametrize("command", ["evaluate", "benchmark"])
@pytest.mark.parametrize("kind", sorted(FACTORIES))
def test_a_bad_env_factory_is_one_line_naming_it(tmp_path, capsys, kind, command):
    code, problem = FACTORIES[kind]
    (tmp_path / f"{kind}.py").write_text(code)
    spec = f"{tmp_path / kind}.py:make"
    argv = {"evaluate": ["evaluate", "--tuner", "paper", "--episodes", "2", "--iterations", "1"],
            "benchmark": ["benchmark", "--rules-only", "--scenarios", "1", "--out", str(tmp_path / "out")]}[command]
    assert cli.main(argv + ["--env", spec, "--no-progress"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith(f"odv-ilc {command}: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert spec in lines[0] and problem in lines[0]
    assert " on test" not in err


def test_debug_shows_a_failing_factory_s_own_traceback(tmp_path):
    (tmp_path / "raises.py").write_text(FACTORIES["raises"][0])
    with pytest.raises(ValueError, match="plant exploded") as caught:
        cli.main(["--debug", "evaluate", "--tuner", "paper", "--env", f"{tmp_path}/raises.py:make",
                  "--episodes", "1", "--iterations", "1", "--no-progress"])
    assert isinstance(caught.value.__cause__, RuntimeError)


def test_evaluate_names_the_custom_split_of_an_env(capsys):
    plant = Path(__file__).resolve().parents[2] / "docs" / "examples" / "linear_plant.py"
    argv = ["evaluate", "--tuner", "paper", "--env", f"{plant}:make", "--episodes", "1", "--iterations", "1",
            "--no-progress"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "evaluate: paper on custom" in err and " on test" not in err


# ------------------------------------------------------------------------------ --workers


def test_workers_reach_the_single_split_benchmark(monkeypatch, tmp_path):
    seen = {}

    def run_benchmark(config, **kwargs):
        seen.update(kwargs)
        raise KeyboardInterrupt  # stop here: only the arguments are looked at

    monkeypatch.setattr(benchmark, "run_benchmark", run_benchmark)
    assert cli.main(["benchmark", "--rules-only", "--workers", "1", "--out", str(tmp_path), "--no-progress"]) == 130
    assert seen["workers"] == 1
