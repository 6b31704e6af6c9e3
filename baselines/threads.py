"""One thread per process for BLAS, OpenMP, numba and torch, where processes are the parallelism.

Training's subprocess envs, a sweep's Ray trials and the benchmark scripts run several processes
on a few cores; a thread pool inside each would only oversubscribe them (and idle pool threads that
spin steal the other core). The environment variables take effect only in libraries that have not
started yet: numpy's BLAS before numpy is imported, numba's pool before its first parallel call,
and any process spawned afterwards; so call :func:`pin_threads` first thing.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

__all__ = ["BLAS_VARIABLES", "NUMBA_VARIABLE", "thread_variables", "pin_threads", "pinned_for_children",
           "pin_torch_threads"]

BLAS_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""The variables that size BLAS's and OpenMP's thread pools."""
NUMBA_VARIABLE = "NUMBA_NUM_THREADS"


def thread_variables(numba: bool = True) -> dict[str, str]:
    """The variables :func:`pin_threads` sets, each to "1" (with numba's when ``numba``)."""
    return {name: "1" for name in BLAS_VARIABLES + ((NUMBA_VARIABLE,) if numba else ())}


def pin_threads(numba: bool = True) -> None:
    """One thread for BLAS/OpenMP (and numba when ``numba``), unless the user set a count already."""
    for name, value in thread_variables(numba).items():
        os.environ.setdefault(name, value)


@contextlib.contextmanager
def pinned_for_children(numba: bool = True) -> Iterator[None]:
    """Within the block, the variables of :func:`pin_threads` (unless the user set them) for the
    processes started in it; this process's environment as it was afterwards. Numba re-reads the
    environment at every compile and refuses a thread count other than its running pool's, so a
    process that keeps ``NUMBA_NUM_THREADS=1`` after starting its workers would fail at its next
    compile. The environment is the process's: keep the block to the processes' start (another
    thread compiling or starting a process meanwhile would see the pinned values too)."""
    added = {name: value for name, value in thread_variables(numba).items() if name not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


def pin_torch_threads() -> None:
    """One torch intra-op thread: the policies are tiny networks, and several threads reduce in a
    thread-dependent order (results would differ from run to run in the last digits)."""
    import torch

    torch.set_num_threads(1)
