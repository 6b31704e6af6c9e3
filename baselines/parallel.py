"""Running independent jobs (episodes, long ILC runs) on every core, with a progress bar.

Threads, not processes: a job's time is the vehicle kernel (numba, ``nogil=True``), numpy's and
scipy's filters and FFTs, and a policy's torch inference, all of which release the GIL, and
threads share the loaded policies and the trajectory cache for free. Every job is deterministic
in its own inputs (an episode's seed, a run's seed), and results come back in submission order,
so the numbers are those of the sequential run whatever the number of workers (tested).

A failed job or Ctrl-C stops a map at once: the jobs not started are cancelled, and the running
ones (a thread cannot be killed, and the interpreter waits for them at exit) stop at their next
`check_stopped()`, which long jobs call between passes.

``progress(total, desc, enabled)`` is a tqdm bar on stderr (stdout carries the results); the CLI
turns it off with ``--no-progress`` and with ``--json``.
"""

from __future__ import annotations

import os
import sys
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from typing import Any, Callable, Iterable, TypeVar

__all__ = ["cores", "map_ordered", "check_stopped", "Stopped", "progress", "ticker", "NullBar"]

T = TypeVar("T")
R = TypeVar("R")

_job = threading.local()
"""`stops`: the stop events of the maps whose job this thread is running (a nested map's and its outer ones')."""


class Stopped(BaseException):
    """Raised by `check_stopped` in a job of a map that has given up. A BaseException, like
    KeyboardInterrupt, so that no ``except Exception`` in the job's code absorbs it."""


def check_stopped() -> None:
    """Raise `Stopped` when the `map_ordered` running this job has stopped (another job failed, or
    Ctrl-C); a no-op anywhere else, and always when nothing fails (the results do not change)."""
    if any(stop.is_set() for stop in getattr(_job, "stops", ())):
        raise Stopped


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def map_ordered(fn: Callable[[T], R], items: Iterable[T], workers: int | None = None,
                on_done: Callable[[], Any] | None = None) -> list[R]:
    """[fn(x) for x in items], on `workers` threads (None: the cores; 1: in this thread), in order.

    `on_done` is called once per finished item (from the worker thread: a tqdm update is safe).
    The first job to fail, or a KeyboardInterrupt here, stops the map without waiting for the
    running jobs (see the module's docstring); the exception is re-raised.
    """
    items = list(items)
    workers = cores() if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1 or None (the cores), got {workers!r}")

    def run(item: T) -> R:
        result = fn(item)
        if on_done is not None:
            on_done()
        return result

    if workers == 1 or len(items) < 2:
        return [run(item) for item in items]
    stop = threading.Event()
    stops = (*getattr(_job, "stops", ()), stop)  # a job that maps again stops with this map too
    failures: list[BaseException] = []

    def job(item: T) -> R:
        _job.stops = stops  # the pool's threads are this map's alone
        check_stopped()  # taken from the queue after a failure: not started
        try:
            return run(item)
        except Stopped:
            raise
        except BaseException as exc:
            failures.append(exc)  # before `stop`: a job that stops then never hides the failure
            stop.set()  # now, not when the caller wakes: the other jobs stop, the queued ones do not start
            raise

    # Not `with` and `pool.map`: leaving either waits for the running jobs.
    pool = ThreadPoolExecutor(min(workers, len(items)), "odv-jobs")
    try:
        futures = [pool.submit(job, item) for item in items]
        wait(futures, return_when=FIRST_EXCEPTION)
        if failures:
            raise failures[0]
        results = [future.result() for future in futures]
    except BaseException:
        stop.set()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return results


class NullBar:
    """What `progress` gives when it is off: the tqdm calls the callers make, doing nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def set_description(self, desc: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> "NullBar":
        return self

    def __exit__(self, *exc: Any) -> None:
        pass


def progress(total: int, desc: str, enabled: bool = True) -> Any:
    """A progress bar of `total` steps on stderr, or a `NullBar` when not `enabled`."""
    if not enabled:
        return NullBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, unit="ep" if "episode" in desc else "it",
                dynamic_ncols=True, leave=False)


def ticker(bar: Any) -> Callable[[], None]:
    """A callable that advances `bar` by one (for `map_ordered`'s `on_done`)."""
    return lambda: bar.update(1)
