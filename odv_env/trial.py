"""One ILC trial on the vehicle: the `trial(u_ff) -> (error, u_fb, saturated)` callable `ilc` drives,
the feedforward bounds the vehicle's parameters imply, and many learning runs at once
(`run_ilc_batch`: the passes of one iteration of every run in one batch on all cores).

Pass i of a `Trial` draws its sensor noise from `numpy.random.default_rng([seed, i])`, so a trial
sequence is reproducible from one integer and independent of whoever else draws random numbers.
The reproduction, the trial-to-trial environment and the benchmark all run passes through this.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .kernel import SAT_WHEEL_SPEED
from .params import SimConfig
from .simulator import PassInputs, PassResult, TrajectoryLike, pass_inputs, run_batch, run_pass, simulate_batch

if TYPE_CHECKING:
    import ilc


AXES = ("x", "y", "theta_deg")
"""The ILC's axes as its environments report them (info["sigma"] keys): x, y in m, theta in degrees."""
INFO_SCALE = (1.0, 1.0, 180.0 / math.pi)
"""From σ's units (m, m, rad) to the reported ones (Table 1's: m, m, degrees)."""
MAX_POSITION_ERROR_M = 5.0
"""A pass whose x or y error exceeds this has diverged (the trial-to-trial environments' rule)."""


@dataclass
class Trial:
    """Run successive passes of `trajectory` on the vehicle `config`, the noise seeded by (seed, pass).

    A call returns the measured error, the PI output u_fb and a per-sample flag of where the pass
    met the actuator limits in `saturation_flags` (`odv_env.kernel.SAT_*` bits; default: where the
    wheel movement routine had to desaturate the command, i.e. where the command itself was
    infeasible). Drive-force saturation is not in the default: it happens at every sharp corner
    while learning there still pays (σ_x on the Z-path halves more slowly by far when it masks).
    """

    trajectory: TrajectoryLike
    config: SimConfig = field(default_factory=SimConfig)
    seed: int = 0
    pass_count: int = 0
    """How many passes have run."""
    last: PassResult | None = None
    """The latest pass, for plots and diagnostics."""
    saturation_flags: int = SAT_WHEEL_SPEED
    """Which `odv_env.kernel.SAT_*` limits count as saturated in the returned flag."""

    _inputs: PassInputs | None = field(default=None, init=False, repr=False, compare=False)

    def __call__(self, u_ff: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._ran(run_pass(self.inputs, u_ff, seed=[self.seed, self.pass_count]))

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_inputs": None}  # packed again where it lands: ~4x smaller to send

    @property
    def inputs(self) -> PassInputs:
        """The trajectory and config checked and packed: made again when either attribute is
        replaced, not when a user's own trajectory arrays are changed in place (`PassInputs`)."""
        if self._inputs is None or self._inputs.trajectory is not self.trajectory or self._inputs.config is not self.config:
            self._inputs = pass_inputs(self.trajectory, self.config)
        return self._inputs

    def _noise(self) -> np.ndarray:
        """The next pass's sensor noise, as `__call__` draws it."""
        return self.inputs.noise([self.seed, self.pass_count])

    def _ran(self, result: PassResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Book pass `result` as this trial's next one; its (error, u_fb, saturated)."""
        self.last = result
        self.pass_count += 1
        return result.error, result.u_fb, (result.saturation & self.saturation_flags) != 0


def run_trials(trials: Sequence[Trial], u_ffs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The next pass of every trial at once, in one kernel call on numba's threads (all cores).

    Exactly ``[trial(u_ff) for trial, u_ff in zip(trials, u_ffs)]`` -- the same noise, the same
    numbers, the same bookkeeping (`pass_count`, `last`) -- for the trials of a batched environment.
    The trials' inputs are packed once (`Trial.inputs`), not once a pass. The noise is drawn here,
    on this thread: on a thread pool, or ahead on a background thread, it measured slower (the
    draws wait for the GIL, and for the core numba's threads spin on after a parallel call).
    """
    trials = list(trials)
    if len(u_ffs) != len(trials):
        raise ValueError(f"one feedforward per trial: {len(u_ffs)} for {len(trials)} trials")
    if not trials:
        return []
    results = run_batch([t.inputs for t in trials], list(u_ffs), [t._noise() for t in trials])
    return [trial._ran(result) for trial, result in zip(trials, results)]


def feedforward_bounds(config: SimConfig) -> "ilc.Bounds":
    """The feedforward the vehicle can realise, per inertial axis (x m/s, y m/s, theta rad/s).

    No wheel turns faster than `wheel_speed_max_m_s`, so no translation faster than that is feasible,
    and no rotation faster than that speed over the farthest wheel's radius: a feedforward beyond
    these would only be desaturated away (the wind-up the constrained update prevents). The bounds
    follow each scenario's vehicle.
    """
    import ilc  # here, not at the top: `import odv_env` for the simulator alone stays light (no scipy.signal)

    v = config.vehicle
    speed = v.wheel_speed_max_m_s
    radius = float(np.max(np.hypot(*np.asarray(v.wheel_positions_m, dtype=float).T)))
    rate = speed / radius
    return ilc.Bounds((-speed, -speed, -rate), (speed, speed, rate))


class _PassBatcher:
    """Collects one pass request from every learning run still going, then runs them in one
    `simulate_batch` call (all cores) and hands each run its result.

    Run r's pass i uses the noise seed (seeds[r], i), exactly as `Trial(seed=seeds[r])` does, so a
    batched run gives the numbers of the same run on its own.
    """

    def __init__(self, trajectory: TrajectoryLike, configs: Sequence[SimConfig], seeds: Sequence[int],
                 saturation_flags: int, on_batch: Callable[[int], None] | None) -> None:
        self.trajectory, self.configs, self.seeds = trajectory, list(configs), list(seeds)
        self.saturation_flags = saturation_flags
        self.on_batch = on_batch
        self.active = set(range(len(self.configs)))
        self.pass_counts = [0] * len(self.configs)
        self.pending: dict[int, np.ndarray] = {}
        self.results: dict[int, PassResult] = {}
        self.error: BaseException | None = None
        self.cond = threading.Condition()

    def trial(self, r: int) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
        def call(u_ff: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            with self.cond:
                self.pending[r] = np.asarray(u_ff, dtype=np.float64)
                self._maybe_run()
                while r not in self.results and self.error is None:
                    self.cond.wait()
                if self.error is not None:
                    raise RuntimeError("another learning run of the batch failed") from self.error
                result = self.results.pop(r)
            return result.error, result.u_fb, (result.saturation & self.saturation_flags) != 0
        return call

    def finished(self, r: int, error: BaseException | None = None) -> None:
        with self.cond:
            self.active.discard(r)
            if error is not None and self.error is None:
                self.error = error
            self._maybe_run()
            self.cond.notify_all()

    def _maybe_run(self) -> None:
        # called with the lock held: run when every active run has asked for its pass
        if not self.pending or len(self.pending) < len(self.active) or self.error is not None:
            return
        runs = sorted(self.pending)
        try:
            results = simulate_batch(self.trajectory, np.stack([self.pending[r] for r in runs]),
                                     [self.configs[r] for r in runs], [[self.seeds[r], self.pass_counts[r]] for r in runs])
        except BaseException as exc:  # noqa: BLE001 - handed to every waiting run
            self.error = exc
            self.cond.notify_all()
            raise
        for r, result in zip(runs, results):
            self.results[r] = result
            self.pass_counts[r] += 1
        self.pending.clear()
        if self.on_batch is not None:
            self.on_batch(len(runs))
        self.cond.notify_all()


def run_ilc_batch(trajectory: TrajectoryLike, configs: Sequence[SimConfig], schedule: "ilc.Schedule",
                  iterations: int, seeds: int | Sequence[int] = 0, learner: "ilc.Learner | None" = None,
                  saturation_flags: int = SAT_WHEEL_SPEED,
                  on_batch: Callable[[int], None] | None = None) -> list["ilc.History"]:
    """Run one ILC learning run (`ilc.run`) per config at once, on all cores; one History per config.

    Each run is exactly ``ilc.run(Trial(trajectory, config, seed), schedule, iterations,
    shape=(n, 3), dt=trajectory's, learner=learner)``, and gives the same numbers; but the passes
    of one iteration of every run are simulated together in one `simulate_batch` call (numba's
    threads), while each run's learning update (numpy) runs in its own Python thread between them.
    ``seeds``: one for all runs or one per run; ``on_batch(k)`` is called after every batch of k
    passes (a progress bar). ``schedule`` and ``learner`` must be stateless (the ``ilc`` rules and
    ``ilc.Learner`` are), as every run uses them.
    """
    import ilc  # here, not at the top: `import odv_env` for the simulator alone stays light

    configs = list(configs)
    seeds = [seeds] * len(configs) if isinstance(seeds, (int, np.integer)) else list(seeds)
    if len(seeds) != len(configs):
        raise ValueError(f"seeds must be one int or one per config: {len(seeds)} seeds for {len(configs)} configs")
    if not configs:
        return []
    batcher = _PassBatcher(trajectory, configs, seeds, saturation_flags, on_batch)
    histories: list[ilc.History | None] = [None] * len(configs)
    n = len(trajectory.t)
    dt = float(np.asarray(trajectory.t)[1] - np.asarray(trajectory.t)[0])

    def one(r: int) -> None:
        try:
            histories[r] = ilc.run(batcher.trial(r), schedule, iterations, shape=(n, 3), dt=dt, learner=learner)
        except BaseException as exc:  # noqa: BLE001 - raised in the caller below (not here: a thread's
            batcher.finished(r, exc)  # uncaught error would print its traceback besides, once per run)
            return
        batcher.finished(r)

    threads = [threading.Thread(target=one, args=(r,), daemon=True) for r in range(len(configs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if batcher.error is not None:
        raise batcher.error
    return histories  # type: ignore[return-value]
