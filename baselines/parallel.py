"""Running independent jobs (episodes, long ILC runs) on every core, with a progress bar.

Threads, not processes: a job's time is the vehicle kernel (numba, ``nogil=True``), numpy's and
scipy's filters and FFTs, and a policy's torch inference, all of which release the GIL, and
threads share the loaded policies and the trajectory cache for free. Every job is deterministic
in its own inputs (an episode's seed, a run's seed), and results come back in submission order,
so the numbers are those of the sequential run whatever the number of workers (tested).

``progress(total, desc, enabled)`` is a tqdm bar on stderr (stdout carries the results); the CLI
turns it off with ``--no-progress`` and with ``--json``.
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Iterable, TypeVar

__all__ = ["cores", "map_ordered", "progress", "ticker", "NullBar"]

T = TypeVar("T")
R = TypeVar("R")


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
    The first exception is re-raised after the running jobs finish.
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
    with ThreadPoolExecutor(min(workers, len(items)), "odv-jobs") as pool:
        return list(pool.map(run, items))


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

