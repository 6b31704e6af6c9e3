"""The record of a learning run: one :class:`IterationRecord` per trial, gathered in a :class:`History`.

Record 0 is the feedback-only trial (u_ff = 0); record i holds the settings that produced u_ffⁱ, the
trial's signals and its metrics (:mod:`ilc.metrics`). Schedules read it, the learner writes it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import overload

import numpy as np
from numpy.typing import ArrayLike

from ._util import as_signal
from .metrics import LearningCurveMetrics, PassMetrics, learning_curve_metrics, pass_metrics
from .settings import Settings

__all__ = ["History", "IterationRecord"]


def _frozen_copy(a: ArrayLike, name: str) -> np.ndarray:
    out = as_signal(a, name).copy()  # the trial may reuse its buffers
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """One trial: the settings that produced its u_ff (None for iteration 0), its signals, metrics.

    The arrays are read-only copies. ``dt`` is the sampling period in seconds. ``saturated`` (n,)
    bool is where the trial reported actuator saturation, or None when the trial reports none.
    """

    iteration: int
    settings: Settings | None
    u_ff: np.ndarray
    u_fb: np.ndarray
    error: np.ndarray
    metrics: PassMetrics
    dt: float = 0.01
    saturated: np.ndarray | None = None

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
        saturated: ArrayLike | None = None,
    ) -> IterationRecord:
        """Build a record (copies and freezes the arrays, computes the metrics)."""
        err = _frozen_copy(error, "error")
        sat = None
        if saturated is not None:
            sat = np.array(saturated, dtype=bool, copy=True).reshape(-1)
            if sat.shape[0] != err.shape[0]:
                raise ValueError(f"saturated has {sat.shape[0]} samples but the error has {err.shape[0]}")
            sat.setflags(write=False)
        return cls(iteration, settings, _frozen_copy(u_ff, "u_ff"), _frozen_copy(u_fb, "u_fb"), err, pass_metrics(err),
                   dt, sat)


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
