"""`odv_env.parallel`: `FasterOf` runs the fastest of equivalent forms by the clock (a fake clock
here, so the choice is exact), and `jit_variant` compiles one source under other flags and its
own name (numba's cache would otherwise mix the forms)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import prange

from odv_env.parallel import FasterOf, jit_variant


class FakeClock:
    """Time moves only when a candidate runs: each adds its cost."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def candidates(clock: FakeClock, costs: list[float], calls: list[int]):
    def make(j):
        def run(x):
            calls.append(j)
            clock.now += costs[j]
            return x * 2
        return run
    return [make(j) for j in range(len(costs))]


def test_probes_each_candidate_then_runs_the_one_with_the_lowest_median():
    clock, calls = FakeClock(), []
    costs = [3.0, 1.0]
    faster = FasterOf(*candidates(clock, costs, calls), period=10, probes=2, give_up=100.0, clock=clock)
    assert [faster(k) for k in range(10)] == [2 * k for k in range(10)]  # every call gives the result
    assert calls[:4] == [0, 1, 0, 1] and calls[4:] == [1] * 6 and faster.chosen == 1
    costs[:] = [1.0, 3.0]  # the machine changed: the next probe finds it
    for k in range(10):
        faster(k)
    assert calls[10:14] == [0, 1, 0, 1] and calls[14:] == [0] * 6 and faster.chosen == 0


def test_a_first_call_that_loads_code_is_not_timed():
    clock, calls = FakeClock(), []
    costs = [2.0, 1.0]
    faster = FasterOf(*candidates(clock, costs, calls), period=1000, probes=3, give_up=3.0, clock=clock)
    costs[1] = 50.0  # the parallel form's first call loads its code
    faster(0)
    faster(0)
    costs[1] = 1.0
    for _ in range(4):
        faster(0)
    assert calls == [0, 1, 0, 1, 0, 1] and faster.chosen == 1


def test_a_hiccup_does_not_switch_but_a_slow_spell_does():
    clock, calls = FakeClock(), []
    costs = [2.0, 1.0]
    faster = FasterOf(*candidates(clock, costs, calls), period=1000, probes=3, give_up=3.0, clock=clock)
    for _ in range(6):
        faster(0)
    assert faster.chosen == 1
    costs[1] = 20.0  # one slow call: the moving average (~10 calls) absorbs it
    faster(0)
    costs[1] = 1.0
    assert faster.chosen == 1
    for _ in range(20):
        faster(0)
    assert faster.chosen == 1
    costs[1] = 1.5  # a hiccup-sized change does not switch
    for _ in range(20):
        faster(0)
    assert faster.chosen == 1
    costs[1] = 40.0  # a slow spell (another process took the core): the moving average hands over
    for _ in range(3):
        faster(0)
    assert faster.chosen == 0


def test_a_hopeless_candidate_is_not_probed_again_within_a_probe():
    clock, calls = FakeClock(), []
    faster = FasterOf(*candidates(clock, [1.0, 100.0], calls), period=50, probes=3, clock=clock)
    for _ in range(6):  # the first probe: first calls untimed
        faster(0)
    for _ in range(44):
        faster(0)
    calls.clear()
    for _ in range(6):  # the second probe: candidate 1's first 100 gives its other slots away
        faster(0)
    assert calls == [0, 1, 0, 0, 0, 0] and faster.chosen == 0


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="at least one"):
        FasterOf()
    with pytest.raises(ValueError, match="period"):
        FasterOf(abs, abs, period=3, probes=2)
    with pytest.raises(ValueError, match="give_up"):
        FasterOf(abs, give_up=1.0)
    for probes in (1, True):  # one probe would leave only the untimed first call
        with pytest.raises(ValueError, match="probes >= 2"):
            FasterOf(abs, abs, probes=probes)


def _row_sums(x, out):
    for i in prange(x.shape[0]):
        out[i] = x[i].sum()


def test_jit_variant_compiles_one_source_serial_and_parallel_under_their_own_names():
    serial = jit_variant(_row_sums, "_row_sums_serial", nogil=True)
    parallel = jit_variant(_row_sums, "_row_sums_parallel", parallel=True)
    x = np.random.default_rng(0).standard_normal((64, 5))
    a, b = np.empty(64), np.empty(64)
    serial(x, a)
    parallel(x, b)
    np.testing.assert_array_equal(a, x.sum(axis=1))
    np.testing.assert_array_equal(a, b)
    assert serial.py_func.__qualname__ == "_row_sums_serial" and parallel.py_func.__qualname__ == "_row_sums_parallel"
    assert not serial.targetoptions.get("parallel") and parallel.targetoptions.get("parallel")
    jit_variant(_row_sums, "_row_sums_serial", nogil=True)  # the same name and flags again: fine
    with pytest.raises(ValueError, match="_row_sums_serial was compiled with"):
        jit_variant(_row_sums, "_row_sums_serial", parallel=True)  # would share the cache entries
