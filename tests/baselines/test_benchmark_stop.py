"""The track benchmark stops promptly and cleanly: a failing job, Ctrl-C or a SIGTERM to the main
process ends every worker; bad policies and bad settings fail before any job; workers start with
one BLAS/numba thread."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from baselines import benchmark_tracks as bt
from baselines import cli
from baselines.threads import thread_variables

SHIPPED_POLICY = Path(bt.POLICIES_DIR) / "ppo-shared" / "seed0"
LINUX_PROC = Path("/proc/self/stat").exists()
SLEEP_S = 30.0
"""How long the fake jobs that should be stopped would run."""


# ----------------------------------------------------------------------------------- helpers


def _state(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process from /proc, None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def _alive(pid: int) -> bool:
    state = _state(pid)
    return state is not None and state[0] != "Z"


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (state := _state(int(entry.name))) is not None and state[1] == pid:
            found.add(int(entry.name))
    return found


def _is_worker(pid: int) -> bool:
    try:
        command = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"spawn_main" in command and b"resource_tracker" not in command


def _wait_gone(pids: set[int], within_s: float) -> set[int]:
    """The processes of ``pids`` still running after ``within_s`` seconds."""
    deadline = time.monotonic() + within_s
    while (left := {p for p in pids if _alive(p)}) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def _end(pids: set[int]) -> None:
    """After a failed check: end what this test started (and left), by pid."""
    for pid in pids:
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)


def fake_job(job: dict[str, Any]) -> Any:
    """Stands in for `run_job` in the workers: records its pid, then sleeps, fails or reports."""
    folder, role = Path(job["dir"]), job["role"]
    (folder / f"{os.getpid()}.{role}").touch()
    if role == "fail":
        deadline = time.monotonic() + 20  # fail once another worker runs a job, so that one must be stopped
        while not list(folder.glob("*.sleep")) and time.monotonic() < deadline:
            time.sleep(0.05)
        raise RuntimeError("job failed on purpose")
    if role == "threads":
        import numba

        # The environment the worker process started with (os.environ may have changed since).
        started = dict(line.split("=", 1) for line in Path("/proc/self/environ").read_text().split("\0") if "=" in line)
        return {"started_with": {k: started.get(k) for k in thread_variables()},
                "numba_threads": numba.config.NUMBA_NUM_THREADS}
    time.sleep(SLEEP_S)
    return []


def _fake_jobs(folder: Path, *roles: str) -> list[dict[str, Any]]:
    # Equal costs: submitted, and so started, in this order.
    return [{"track": "short", "kind": "rule", "scenarios": [0], "dir": str(folder), "role": r} for r in roles]


def _policies(tmp_path: Path, edit: Any) -> Path:
    """A policies folder with one copy of a shipped policy, its policy.json text changed by ``edit``."""
    folder = tmp_path / "policies" / "ppo-shared" / "seed0"
    shutil.copytree(SHIPPED_POLICY, folder)
    (folder / "policy.json").write_text(edit((folder / "policy.json").read_text()))
    return tmp_path / "policies"


# ----------------------------------------------------------------- 1: a failing job, bad policies


def _interrupt_main_thread_when_running(folder: Path, count: int) -> None:
    """Ctrl-C as a terminal delivers it (SIGINT, handled in the main thread) once ``count`` fake
    jobs sleep; nothing if they never do."""
    def send() -> None:
        deadline = time.monotonic() + 20
        while len(list(folder.glob("*.sleep"))) < count:
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

    threading.Thread(target=send, daemon=True).start()


@pytest.mark.skipif(not LINUX_PROC, reason="reads /proc")
@pytest.mark.parametrize("stop", ["a-job-fails", "ctrl-c"])
def test_a_failing_job_or_ctrl_c_stops_the_running_and_pending_jobs_at_once(tmp_path, monkeypatch, stop):
    monkeypatch.setattr(bt, "run_job", fake_job)
    if stop == "ctrl-c":
        jobs, expected = _fake_jobs(tmp_path, "sleep", "sleep", "sleep", "sleep"), KeyboardInterrupt
        _interrupt_main_thread_when_running(tmp_path, 2)
    else:
        jobs, expected = _fake_jobs(tmp_path, "sleep", "fail", "sleep", "sleep"), RuntimeError
    start = time.monotonic()
    with pytest.raises(expected):
        bt.run_jobs(jobs, 2, False)
    elapsed = time.monotonic() - start
    workers = {int(p.name.split(".")[0]) for p in tmp_path.iterdir()}
    left = _wait_gone(workers, 1.0)
    _end(left)
    assert elapsed < SLEEP_S / 2, f"run_jobs raised after {elapsed:.1f} s: the other jobs ran first"
    assert not left, f"workers {left} still running after it raised"
    import multiprocessing

    # reaped once, by the pool's own thread: a second reaper saw them as alive and killed their pids
    assert not multiprocessing.active_children(), "the stopped workers are still listed as children"
    # A worker whose job failed may take the next queued job before it is stopped, never the last one.
    assert len(list(tmp_path.glob("*.sleep"))) < 3, "the pending jobs ran after it raised"


def test_a_corrupt_policy_fails_up_front_naming_its_file(tmp_path, capsys):
    policies = _policies(tmp_path, lambda text: text[:40])
    config = bt.TrackBenchmarkConfig.quick(policies=policies, variants=("ppo-shared",))
    with pytest.raises(ValueError, match=str(policies / "ppo-shared" / "seed0" / "policy.json")):
        bt.policy_runs(config)
    # The command line: status 2 and one line, before any job (no worker, no output folder).
    out = tmp_path / "out"
    assert cli.main(["benchmark", "--quick", "--scenarios", "1", "--tracks", "short", "--policies", str(policies),
                     "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "policy.json" in err and "Traceback" not in err and not out.exists()


# ------------------------------------------------------------------------------- 2: signals


@pytest.mark.skipif(not LINUX_PROC, reason="reads /proc")
@pytest.mark.parametrize(("signum", "group"), [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)],
                         ids=["SIGTERM", "SIGINT", "Ctrl-C"])
def test_a_signal_stops_the_benchmark_and_every_worker_at_once(tmp_path, signum, group):
    """A job runner's SIGTERM or a `kill -INT` reach the main process alone; Ctrl-C in a terminal
    reaches every process of the group, workers still importing included."""
    script = Path(sys.executable).with_name("odv-ilc")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "baselines.cli"]
    # Every track: enough work after the signal that waiting for it would show (it takes no longer otherwise).
    command += ["benchmark", "--quick", "--workers", "2", "--no-progress", "--out", str(tmp_path / "out")]
    with (tmp_path / "stderr").open("w") as err:
        # Its own session: the signal goes to the main process only (not a terminal's whole group).
        child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    seen: set[int] = set()
    try:
        deadline = time.monotonic() + 60
        while len({p for p in seen if _is_worker(p)}) < 2 and child.poll() is None and time.monotonic() < deadline:
            seen |= _children(child.pid)
            time.sleep(0.05)
        time.sleep(1.0)  # the workers are importing now
        assert child.poll() is None, f"the benchmark ended before its workers started: {(tmp_path / 'stderr').read_text()}"
        os.killpg(child.pid, signum) if group else child.send_signal(signum)
        sent = time.monotonic()
        while child.poll() is None and time.monotonic() < sent + 20:
            seen |= _children(child.pid)
            time.sleep(0.02)
        took = time.monotonic() - sent
        left = _wait_gone(seen, 1.0)  # multiprocessing's resource tracker ends once its parent is gone
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
        _end(seen)
    stderr = (tmp_path / "stderr").read_text()
    assert took < 4, f"the benchmark took {took:.1f} s to stop"
    assert not left, f"processes {left} of the benchmark's outlived it"
    assert child.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "odv-ilc benchmark: interrupted" and "Traceback" not in stderr, stderr


MIDDLE = """
import os, subprocess, sys, time
worker = subprocess.Popen([sys.executable, "-c", "import sys, time; import baselines.benchmark_tracks as bt; "
                           f"bt._init_worker({os.getpid()}); print('ready', flush=True); time.sleep(60)"],
                          stdout=subprocess.PIPE, text=True)
print(worker.pid, worker.stdout.readline().strip(), flush=True)
time.sleep(60)
"""
"""A process that starts a worker-like process (the worker's initializer, told its parent), then waits."""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_ends_when_its_parent_is_killed(tmp_path):
    # Not in the repository: `python -c` would import the packages from the current folder first.
    middle = subprocess.Popen([sys.executable, "-c", MIDDLE], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    worker = None
    try:
        pid, ready = (middle.stdout.readline().split() + ["", ""])[:2]
        worker = int(pid)
        assert ready == "ready", "the worker's initializer failed"
        middle.kill()  # SIGKILL: the parent cannot clean up, the kernel ends the worker
        middle.wait()
        left = _wait_gone({worker}, 3.0)
    finally:
        middle.kill()
        middle.wait()
        if worker is not None:
            _end({worker})
    assert not left, "the worker outlived its parent"


# ---------------------------------------------------------------------- 3: worker threads


@pytest.mark.skipif(not LINUX_PROC, reason="reads /proc/self/environ")
def test_workers_start_with_one_blas_and_numba_thread(tmp_path, monkeypatch):
    for name in thread_variables():
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(bt, "run_job", fake_job)
    reports = bt.run_jobs(_fake_jobs(tmp_path, "threads", "threads"), 2, False)
    assert reports == [{"started_with": thread_variables(), "numba_threads": 1}] * 2
    assert not set(thread_variables()) & set(os.environ), "this process's own settings changed"


# ------------------------------------------------------------------ 4: settings refused up front


@pytest.mark.parametrize("workers", [0, -4, 2.5, True, "2"])
def test_a_worker_count_outside_its_range_is_refused(workers):
    with pytest.raises(ValueError, match=r"workers must be None \(every core\) or an int >= 1"):
        bt.TrackBenchmarkConfig(workers=workers)
    assert bt.TrackBenchmarkConfig(workers=None).workers is None and bt.TrackBenchmarkConfig(workers=3).workers == 3


def test_a_track_given_twice_is_refused():
    with pytest.raises(ValueError, match=r"\['short'\] given more than once"):
        bt.TrackBenchmarkConfig(tracks=("short", "long", "short"))


def test_a_policy_trained_on_another_env_is_refused_naming_the_file_and_both_ids(tmp_path):
    def other_env(text: str) -> str:
        document = json.loads(text)
        document["env_id"] = "ODV-ZPathILC-v0"
        return json.dumps(document)

    policies = _policies(tmp_path, other_env)
    with pytest.raises(ValueError) as error:
        bt.policy_runs(bt.TrackBenchmarkConfig.quick(policies=policies, variants=("ppo-shared",)))
    message = str(error.value)
    assert str(policies / "ppo-shared" / "seed0" / "policy.json") in message
    assert "ODV-ZPathILC-v0" in message and "ODV-ZPathILCTrack-v0" in message
