"""The `odv-ilc` console script and `python -m baselines`: `baselines.cli.main`, in a process whose
BLAS/OpenMP run one thread.

The pinning happens here, before `baselines.cli` (and with it numpy) is imported, and not in that
module: importing the command line from one's own code leaves the process's threads alone. The
command's jobs (threads, processes) are its parallelism, and a BLAS reduction's order follows its
thread count, so without it the norm-optimal reference gave other last digits with `--workers 1`
(in this process) than in the benchmark's workers, and on machines with other core counts.
"""

from __future__ import annotations

from .threads import pin_threads

__all__ = ["main"]


def main() -> int:
    """Pin BLAS/OpenMP to one thread (unless set), then run the command line."""
    pin_threads(numba=False)
    from .cli import main as cli_main

    return cli_main()
