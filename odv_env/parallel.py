"""Serial and parallel forms of one jitted kernel, and running whichever has been fastest lately.

`jit_variant` compiles one kernel's source a second time under other flags (serial and nogil for
worker threads, or with its prange loops parallel). `FasterOf` chooses between such forms by the
clock. Numba's threads pay only while the machine's other cores are free. On a quiet 2-core machine the
parallel form of the per-period vector step is 1.6-1.9x the serial one; with one other busy process
it is 2-6x *slower* (waking the second thread waits for the scheduler). No fixed choice is right,
so `FasterOf` times each candidate on a few calls out of every `period` and gives the rest of the
period to the one that was fastest. The candidates must compute the same numbers (the same
source compiled with and without ``parallel=True``, say): the choice moves the speed, never the
results, so runs stay deterministic.
"""

from __future__ import annotations

import math
import statistics
import time
import types
from typing import Any, Callable, Generic, TypeVar

from numba import njit

__all__ = ["FasterOf", "jit_variant"]

R = TypeVar("R")


_VARIANTS: dict[tuple[str, str], dict[str, Any]] = {}


def jit_variant(function: Callable[..., Any], name: str, **flags: Any) -> Any:
    """`function` (a plain Python function, or a numba dispatcher's ``py_func``) jitted with
    `flags` under its own `name`. Numba's cache names its files by a function's qualified name and
    keys their entries by its code, not its flags: two compilations of one source under one name
    would load each other's machine code, so a name given twice with other flags is refused."""
    function = getattr(function, "py_func", function)
    key = (function.__module__, name)
    if _VARIANTS.setdefault(key, flags) != flags:
        raise ValueError(f"jit_variant: {function.__module__}.{name} was compiled with {_VARIANTS[key]}; "
                         f"give flags {flags} their own name")
    copy = types.FunctionType(function.__code__, function.__globals__, name, function.__defaults__,
                              function.__closure__)
    copy.__qualname__, copy.__doc__, copy.__module__ = name, function.__doc__, function.__module__
    return njit(**flags)(copy)


class FasterOf(Generic[R]):
    """A callable that runs one of `candidates` (equivalent functions) per call, the fastest lately.

    Every `period` calls start with a probe: each candidate runs `probes` times in turn, then the
    rest of the period goes to the candidate with the lowest median time. The median, not the best:
    under load a parallel call is now and then fast (the other thread happened to be scheduled at
    once) while most take a scheduler tick. A candidate's first call ever (which loads its compiled
    code) is not timed. The machine's state changes within a period, so:

    * a candidate whose first probe call was `give_up` times slower than another's median is not
      probed again in that probe (its slots go to the fastest so far): a lost call can cost a tick;
    * when the chosen candidate's recent time (a moving average over ~10 calls, so one hiccup does
      not count) grows past `give_up` times the runner-up's median, the runner-up takes over; a
      smaller slowdown waits for the next probe.

    `clock` is for tests.
    """

    def __init__(self, *candidates: Callable[..., R], period: int = 1024, probes: int = 3, give_up: float = 2.0,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if not candidates:
            raise ValueError("FasterOf needs at least one candidate")
        if not (type(probes) is int and probes >= 2 and type(period) is int and period >= probes * len(candidates)):
            raise ValueError(f"need probes >= 2 (a candidate's first call is not timed) and period >= probes x "
                             f"candidates ({len(candidates)}), got probes={probes!r}, period={period!r}")
        if not give_up > 1.0:
            raise ValueError(f"give_up must be > 1 (a ratio of times), got {give_up!r}")
        self.candidates = candidates
        self.period, self.probes, self.give_up, self._clock = period, probes, give_up, clock
        self._calls = 0
        self._times: list[list[float]] = [[] for _ in candidates]
        self._ran = [False] * len(candidates)
        self._recent = 0.0  # the chosen candidate's moving-average time
        self.chosen = 0
        """The index of the candidate that calls outside the probes go to."""

    def _median(self, j: int) -> float:
        return statistics.median(self._times[j]) if self._times[j] else math.inf

    def _fastest(self, exclude: int = -1) -> int:
        return min((j for j in range(len(self.candidates)) if j != exclude), key=self._median)

    def __call__(self, *args: Any) -> R:
        count = len(self.candidates)
        if count == 1:
            return self.candidates[0](*args)
        phase = self._calls % self.period
        self._calls += 1
        if phase == 0:
            for times in self._times:
                times.clear()
        probing = phase < count * self.probes
        j = phase % count if probing else self.chosen
        if probing and self._times[j] and min(self._times[j]) > self.give_up * self._median(self._fastest(exclude=j)):
            j = self._fastest()
        start = self._clock()
        result = self.candidates[j](*args)
        elapsed = self._clock() - start
        if probing:
            if self._ran[j]:
                self._times[j].append(elapsed)
            self._ran[j] = True
            if phase == count * self.probes - 1:
                self.chosen = self._fastest()
                self._recent = self._median(self.chosen)
        else:
            self._recent += 0.1 * (elapsed - self._recent)
            other = self._fastest(exclude=j)
            if self._recent > self.give_up * self._median(other):
                self.chosen, self._recent = other, self._median(other)
        return result
