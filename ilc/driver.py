"""The iteration loop: run any ILC schedule and law on any "run one trial" callable.

``trial(u_ff) -> (error, u_fb)`` runs one pass with the given feedforward and returns the tracking
error and the feedback signal (arrays with time on axis 0; ``u_fb`` has ``u_ff``'s shape). The loop
is the one of Fig. 1:

    iteration 0: run with u_ff⁰ (zeros unless given) -- feedback only
    iteration i = 1..K: settings = schedule.next_settings(history)
                        u_ffⁱ = law(settings).update(u_ffⁱ⁻¹, u_fbⁱ⁻¹, dt)
                        run the trial with u_ffⁱ

and the whole :class:`History` comes back. A non-finite error, feedback or feedforward stops the
loop and marks the history as diverged, as does (optionally) σ growing past a factor of σ⁰.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import overload

import numpy as np
from numpy.typing import ArrayLike

from ._util import as_signal, check_dt, check_int, check_real
from .laws import Law
from .metrics import LearningCurveMetrics, PassMetrics, learning_curve_metrics, pass_metrics
from .schedules import Schedule, Settings

__all__ = ["run", "History", "IterationRecord", "Trial", "LawFactory"]

Trial = Callable[[np.ndarray], tuple[ArrayLike, ArrayLike]]
LawFactory = Callable[[Settings], Law]


def _frozen_copy(a: ArrayLike, name: str) -> np.ndarray:
    out = np.array(as_signal(a, name), dtype=float, copy=True)  # the trial may reuse its buffers
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """One trial: the settings that produced its u_ff (None for iteration 0), its signals, metrics.

    The arrays are read-only copies. ``dt`` is the sampling period in seconds.
    """

    iteration: int
    settings: Settings | None
    u_ff: np.ndarray
    u_fb: np.ndarray
    error: np.ndarray
    metrics: PassMetrics
    dt: float = 0.01

    @property
    def sigma(self) -> np.ndarray:
        return self.metrics.sigma

    @property
    def rms(self) -> np.ndarray:
        return self.metrics.rms

    @property
    def max_abs(self) -> np.ndarray:
        return self.metrics.max_abs

    @classmethod
    def from_trial(
        cls,
        iteration: int,
        settings: Settings | None,
        u_ff: ArrayLike,
        u_fb: ArrayLike,
        error: ArrayLike,
        dt: float = 0.01,
    ) -> IterationRecord:
        """Build a record (copies and freezes the arrays, computes the metrics)."""
        err = _frozen_copy(error, "error")
        return cls(iteration, settings, _frozen_copy(u_ff, "u_ff"), _frozen_copy(u_fb, "u_fb"), err, pass_metrics(err), dt)


@dataclass
class History(Sequence[IterationRecord]):
    """All trials of a run, iteration 0 first; a sequence of :class:`IterationRecord`.

    Stacked accessors: ``sigma``, ``rms``, ``max_abs`` -> ``(len, n_axes)``; ``u_ff``, ``u_fb``,
    ``error`` -> ``(len, n, n_axes)``; ``settings`` -> list (None first). ``diverged`` says the run
    was stopped at iteration ``diverged_at`` (whose record is kept when a trial was run).
    """

    dt: float = 0.01
    records: list[IterationRecord] = field(default_factory=list)
    diverged: bool = False
    diverged_at: int | None = None
    reason: str = ""

    @overload
    def __getitem__(self, i: int) -> IterationRecord: ...
    @overload
    def __getitem__(self, i: slice) -> list[IterationRecord]: ...
    def __getitem__(self, i):
        return self.records[i]

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[IterationRecord]:
        return iter(self.records)

    @property
    def iterations(self) -> int:
        """Learning iterations completed (records minus the feedback-only one)."""
        return max(len(self.records) - 1, 0)

    def _stack(self, name: str) -> np.ndarray:
        return np.stack([getattr(r, name) for r in self.records]) if self.records else np.empty((0,))

    @property
    def sigma(self) -> np.ndarray:
        return self._stack("sigma")

    @property
    def rms(self) -> np.ndarray:
        return self._stack("rms")

    @property
    def max_abs(self) -> np.ndarray:
        return self._stack("max_abs")

    @property
    def u_ff(self) -> np.ndarray:
        return self._stack("u_ff")

    @property
    def u_fb(self) -> np.ndarray:
        return self._stack("u_fb")

    @property
    def error(self) -> np.ndarray:
        return self._stack("error")

    @property
    def settings(self) -> list[Settings | None]:
        return [r.settings for r in self.records]

    def learning_curve_metrics(self, metric: str = "sigma", iterations: int | None = None) -> LearningCurveMetrics:
        """Score the σ (or ``"rms"``, ``"max_abs"``) curve; ``iterations`` = intended K (pads a stopped run)."""
        if metric not in ("sigma", "rms", "max_abs"):
            raise ValueError(f"metric must be one of ('sigma', 'rms', 'max_abs'), got {metric!r}")
        return learning_curve_metrics(getattr(self, metric), iterations=iterations, diverged=self.diverged)


def _finite(*arrays: np.ndarray) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


def run(
    trial: Trial,
    schedule: Schedule,
    iterations: int,
    u_ff0: ArrayLike | None = None,
    law: LawFactory | None = None,
    *,
    shape: int | tuple[int, ...] | None = None,
    dt: float = 0.01,
    divergence_factor: float | None = None,
) -> History:
    """Run ``iterations`` ILC updates after a first trial with ``u_ff0``; return the :class:`History`.

    Args:
        trial: ``trial(u_ff) -> (error, u_fb)``; ``u_fb`` must have ``u_ff``'s shape, ``error`` the
            same number of samples.
        schedule: picks each update's :class:`Settings` from the history so far.
        iterations: number K of learning updates (and trials after the first), >= 0.
        u_ff0: the first trial's feedforward; ``None`` means zeros of ``shape`` (the paper's
            feedback-only first run). One of the two is required: the driver never guesses the
            signal length.
        law: a factory ``settings -> law`` (e.g. ``lambda s: PType(s.gamma, s.advance)``); ``None``
            uses ``settings.law()``, the LSI² law of eq. (1)/(4).
        shape: ``n`` or ``(n, n_axes)`` when ``u_ff0`` is None.
        dt: sampling period in seconds, passed to the law and recorded.
        divergence_factor: if given (> 1), also stop as diverged when any axis's σ exceeds this
            factor times its iteration-0 σ.
    """
    iterations = check_int(iterations, "iterations", low=0)
    dt = check_dt(dt)
    if divergence_factor is not None:
        divergence_factor = float(check_real(divergence_factor, "divergence_factor", low=1.0, low_open=True))
    if u_ff0 is None:
        if shape is None:
            raise ValueError("pass u_ff0 or shape=(n,) / (n, n_axes) so the first feedforward can be zeros")
        u_ff = np.zeros(shape, dtype=float)
    else:
        if shape is not None and np.shape(u_ff0) != tuple(np.atleast_1d(shape)):
            raise ValueError(f"u_ff0 has shape {np.shape(u_ff0)} but shape={shape} was given")
        u_ff = as_signal(u_ff0, "u_ff0").copy()
    if u_ff.ndim not in (1, 2) or u_ff.shape[0] < 1:
        raise ValueError(f"u_ff must have shape (n,) or (n, n_axes), got {u_ff.shape}")
    make_law: LawFactory = law if law is not None else Settings.law

    history = History(dt=dt)
    settings: Settings | None = None
    for i in range(iterations + 1):
        if i > 0:
            settings = schedule.next_settings(history)
            if not isinstance(settings, Settings):
                raise TypeError(f"schedule.next_settings must return Settings, got {type(settings).__name__}")
            prev = history[-1]
            u_ff = np.asarray(make_law(settings).update(prev.u_ff, prev.u_fb, dt=dt), dtype=float)
            if not _finite(u_ff):
                history.diverged, history.diverged_at, history.reason = True, i, "non-finite feedforward"
                break
        error, u_fb = trial(u_ff.copy())
        record = IterationRecord.from_trial(i, settings, u_ff, u_fb, error, dt)
        if record.u_fb.shape != u_ff.shape or record.error.shape[0] != u_ff.shape[0]:
            raise ValueError(
                f"trial returned error {record.error.shape} and u_fb {record.u_fb.shape} for u_ff {u_ff.shape}: "
                "u_fb must match u_ff and error must have the same number of samples"
            )
        history.records.append(record)
        if not _finite(record.error, record.u_fb):
            history.diverged, history.diverged_at, history.reason = True, i, "non-finite error or feedback"
            break
        if divergence_factor is not None and i > 0:
            s0, si = np.atleast_1d(history[0].sigma), np.atleast_1d(record.sigma)
            if np.any((s0 > 0) & (si > divergence_factor * s0)):
                history.diverged, history.diverged_at = True, i
                history.reason = f"σ grew past {divergence_factor:g}× its iteration-0 value"
                break
    return history
