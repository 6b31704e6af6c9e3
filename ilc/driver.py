"""The iteration loop: one learning step, and a driver that runs any schedule on any trial.

``trial(u_ff) -> (error, u_fb)`` -- or ``(error, u_fb, saturated)`` -- runs one pass with the given
feedforward and returns the tracking error, the feedback signal (arrays with time on axis 0;
``u_fb`` has ``u_ff``'s shape) and, optionally, a per-sample flag (n,) of where the plant's actuators
saturated. The loop is the one of Fig. 1:

    iteration 0: run with u_ff⁰ (zeros unless given) -- feedback only       (Learner.start)
    iteration i = 1..K: settings = schedule.next_settings(history)
                        u_ffⁱ = law(settings).update(u_ffⁱ⁻¹, u_fbⁱ⁻¹, dt)  (Learner.step)
                        projected / masked when the learner is constrained
                        run the trial with u_ffⁱ, check divergence

:class:`Learner` owns the step -- the law factory, the input constraint, the learning mask and the
divergence rule -- so that :func:`run`, the trial-to-trial environment and anything else that learns
pass after pass do it the same way, and keep the same :class:`History`.

Divergence (:class:`Divergence`): a non-finite feedforward, error or feedback always ends the run;
optionally, σ of any axis beyond ``sigma_factor`` × its iteration-0 value, or |error| beyond
``max_abs_error`` (per axis) anywhere in a trial.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._util import as_signal, check_dt, check_int, check_real, per_axis
from .constraints import Bounds, Constrained, Projector
from .history import History, IterationRecord  # re-exported: their home is ilc.history
from .laws import Law, lsi2_update
from .schedules import Schedule
from .settings import Settings  # re-exported: its home is ilc.settings

__all__ = ["run", "next_feedforwards", "History", "IterationRecord", "Learner", "Divergence", "TrialFunction", "LawFactory"]

TrialFunction = Callable[[np.ndarray], tuple[ArrayLike, ...]]
"""``trial(u_ff) -> (error, u_fb)`` or ``(error, u_fb, saturated)``: one pass of the plant."""
LawFactory = Callable[[Settings], Law]


def _finite(*arrays: np.ndarray) -> bool:
    return all(bool(np.all(np.isfinite(a))) for a in arrays)


@dataclass(frozen=True)
class Divergence:
    """When a learning run has diverged, checked after every trial (a non-finite signal always counts).

    sigma_factor: any axis's σ beyond this factor (> 1) times its iteration-0 σ; None: not checked.
    max_abs_error: per-axis limit on |error| anywhere in a trial (inf: that axis unchecked); None:
        not checked.
    """

    sigma_factor: float | None = None
    max_abs_error: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.sigma_factor is not None:
            object.__setattr__(self, "sigma_factor",
                               float(check_real(self.sigma_factor, "sigma_factor", low=1.0, low_open=True)))
        if self.max_abs_error is not None:
            limit = np.atleast_1d(np.asarray(self.max_abs_error, dtype=float))
            if limit.ndim != 1 or np.isnan(limit).any() or np.any(limit <= 0):
                raise ValueError(f"max_abs_error must be > 0 (one value or one per axis), got {self.max_abs_error!r}")
            object.__setattr__(self, "max_abs_error", tuple(limit.tolist()) if limit.size > 1 else float(limit[0]))

    def reason(self, history: History, record: IterationRecord) -> str:
        """Why ``record`` (about to join ``history``) counts as diverged; "" when it does not."""
        if not _finite(record.error, record.u_fb):
            return "non-finite error or feedback"
        if self.max_abs_error is not None:
            n_axes = 1 if record.error.ndim == 1 else record.error.shape[1]
            limit = per_axis(self.max_abs_error, n_axes, "max_abs_error")
            if np.any(np.atleast_1d(record.max_abs) > limit):
                return f"|error| beyond {_fmt(self.max_abs_error)}"
        if self.sigma_factor is not None and len(history) > 0:
            s0, si = np.atleast_1d(history[0].sigma), np.atleast_1d(record.sigma)
            if np.any((s0 > 0) & (si > self.sigma_factor * s0)):
                return f"σ grew past {self.sigma_factor:g}× its iteration-0 value"
        return ""


def _fmt(value: float | tuple[float, ...]) -> str:
    return f"{value:g}" if isinstance(value, float) else "(" + ", ".join(f"{v:g}" for v in value) + ")"


@dataclass(frozen=True, eq=False)
class Learner:
    """How a learning loop turns settings into the next trial: the one learning step.

    law: ``settings -> law`` (e.g. ``lambda s: PType(s.gamma, s.advance)``); None: ``settings.law()``,
        the LSI² law of eq. (1)/(4).
    constraint: :class:`ilc.constraints.Bounds` or any projector; every new feedforward is projected
        onto it (None: unconstrained, the paper's update).
    mask_saturated: learn nothing at the samples where the previous trial reported saturation (its
        ``saturated`` flags; ignored for trials that report none).
    divergence: the :class:`Divergence` rule (default: non-finite signals only).
    """

    law: LawFactory | None = None
    constraint: Bounds | Projector | None = None
    mask_saturated: bool = False
    divergence: Divergence = field(default_factory=Divergence)

    @property
    def constrained(self) -> bool:
        return self.constraint is not None or self.mask_saturated

    def start(self, trial: TrialFunction, u_ff0: ArrayLike, dt: float = 0.01) -> History:
        """Iteration 0: run ``trial`` with ``u_ff0`` (zeros for the paper's feedback-only run)."""
        dt = check_dt(dt)
        u_ff = as_signal(u_ff0, "u_ff0").copy()
        if u_ff.ndim not in (1, 2) or u_ff.shape[0] < 1:
            raise ValueError(f"u_ff must have shape (n,) or (n, n_axes), got {u_ff.shape}")
        history = History(dt=dt)
        self._run_trial(history, trial, u_ff, None)
        return history

    def next_feedforward(self, history: History, settings: Settings) -> np.ndarray:
        """The feedforward the update with ``settings`` gives after the latest record."""
        return next_feedforwards([self], [history], [settings])[0]

    def _mask(self, record: IterationRecord) -> np.ndarray | None:
        """Where the update learns from ``record``'s feedback (None: everywhere)."""
        return None if not (self.mask_saturated and record.saturated is not None) else ~record.saturated

    def step(self, history: History, trial: TrialFunction, settings: Settings) -> IterationRecord | None:
        """One learning iteration: update with ``settings``, run the trial, append its record.

        Returns the new record (also ``history[-1]``), or None when the update itself was not finite
        (no trial is run then). ``history.diverged`` says whether the run must stop.
        """
        u_ff = self.next_feedforward(history, settings)
        if not self.accept(history, u_ff):
            return None
        return self.record(history, u_ff, settings, trial(u_ff.copy()))

    def accept(self, history: History, u_ff: np.ndarray) -> bool:
        """Whether a new feedforward may be tried; a non-finite one ends the run (``history.diverged``)."""
        if not _finite(u_ff):
            history.diverged, history.diverged_at, history.reason = True, len(history), "non-finite feedforward"
            return False
        return True

    def record(self, history: History, u_ff: np.ndarray, settings: Settings | None,
               outputs: Sequence[ArrayLike]) -> IterationRecord:
        """Append the trial run with ``u_ff`` (its ``outputs``: ``(error, u_fb[, saturated])``) to ``history``
        and apply the divergence rule: the second half of :meth:`step`, for callers that run the
        trials of many learning runs themselves (in one batch)."""
        out = tuple(outputs)
        if len(out) not in (2, 3):
            raise ValueError(f"trial must return (error, u_fb) or (error, u_fb, saturated), got {len(out)} values")
        record = IterationRecord.from_trial(len(history), settings, u_ff, out[1], out[0], history.dt,
                                            out[2] if len(out) == 3 else None)
        if record.u_fb.shape != u_ff.shape or record.error.shape[0] != u_ff.shape[0]:
            raise ValueError(
                f"trial returned error {record.error.shape} and u_fb {record.u_fb.shape} for u_ff {u_ff.shape}: "
                "u_fb must match u_ff and error must have the same number of samples"
            )
        reason = self.divergence.reason(history, record)
        history.records.append(record)
        if reason:
            history.diverged, history.diverged_at, history.reason = True, record.iteration, reason
        return record

    def _run_trial(self, history: History, trial: TrialFunction, u_ff: np.ndarray,
                   settings: Settings | None) -> IterationRecord:
        return self.record(history, u_ff, settings, trial(u_ff.copy()))


def next_feedforwards(learners: Sequence[Learner], histories: Sequence[History],
                      settings: Sequence[Settings]) -> list[np.ndarray]:
    """The next feedforward of several learning runs at once: run i is ``learners[i]`` after
    ``histories[i]`` with ``settings[i]``.

    Runs with the default LSI² law (``law=None``, a reflecting edge) and a :class:`Bounds` constraint
    (or none) are updated together, one vectorised :func:`ilc.laws.lsi2_update` per group of equal
    filter, passes, edge and signal shape; any other run on its own. Each result is bit for bit
    what the run's own :meth:`Learner.next_feedforward` gives (that method *is* this with one run).
    """
    if not len(learners) == len(histories) == len(settings):
        raise ValueError(f"one learner, history and settings per run: got {len(learners)}, {len(histories)} and "
                         f"{len(settings)}")
    out: list[np.ndarray | None] = [None] * len(learners)
    groups: dict[tuple, list[int]] = {}
    for i, (learner, history, s) in enumerate(zip(learners, histories, settings)):
        if history.diverged:
            raise RuntimeError(f"the run diverged at iteration {history.diverged_at} ({history.reason}): "
                               "no further step")
        if not isinstance(s, Settings):
            raise TypeError(f"settings must be ilc.Settings, got {type(s).__name__}")
        prev = history[-1]
        if learner.law is None and s.edge != "renormalise" and (learner.constraint is None
                                                                 or isinstance(learner.constraint, Bounds)):
            groups.setdefault((s.filter, s.passes, s.edge, prev.u_ff.shape, history.dt), []).append(i)
            continue
        law = (learner.law or Settings.law)(s)
        if not learner.constrained:
            out[i] = np.asarray(law.update(prev.u_ff, prev.u_fb, dt=history.dt), dtype=float)
        else:
            out[i] = Constrained(law, learner.constraint).update(prev.u_ff, prev.u_fb, dt=history.dt,
                                                                 mask=learner._mask(prev))
    for (filter, passes, edge, shape, dt), runs in groups.items():
        for i, u_ff in zip(runs, _lsi2_group([learners[i] for i in runs], [histories[i][-1] for i in runs],
                                             [settings[i] for i in runs], filter, passes, edge, shape, dt)):
            out[i] = u_ff
    return out  # type: ignore[return-value]


def _lsi2_group(learners: list[Learner], records: list[IterationRecord], settings: list[Settings], filter: str,
                passes: int, edge: str, shape: tuple[int, ...], dt: float) -> list[np.ndarray]:
    """The masked, projected LSI² update of runs that share the filter and the signal's shape."""
    n, a = (shape[0], 1) if len(shape) == 1 else shape
    B = len(records)
    u_ff = np.stack([r.u_ff for r in records]).reshape(B, n, a)
    u_fb = np.stack([r.u_fb for r in records]).reshape(B, n, a)
    mask = np.ones((B, n), dtype=bool)
    lower, upper = np.full((B, a), -np.inf), np.full((B, a), np.inf)
    for b, (learner, record) in enumerate(zip(learners, records)):
        m = learner._mask(record)
        if m is not None:
            mask[b] = m
        if learner.constraint is not None:
            bounds = learner.constraint
            if np.size(bounds.lower) not in (1, a):
                raise ValueError(f"Bounds have {np.size(bounds.lower)} axes but the feedforward has {a}")
            lower[b], upper[b] = bounds.lower, bounds.upper

    def per_run(name: str) -> np.ndarray:
        rows = []
        for s in settings:
            value = getattr(s, name)
            if value.size not in (1, a):
                per_axis(value, a, name)  # raises the per-law path's error, naming the parameter
            rows.append(np.broadcast_to(value, (a,)))
        return np.stack(rows)

    new = lsi2_update(u_ff, u_fb, per_run("gamma"), per_run("t_l"), per_run("advance"), dt, filter, passes, edge,
                      mask=mask, lower=lower, upper=upper)
    return [new[b].reshape(shape) for b in range(B)]


def run(
    trial: TrialFunction,
    schedule: Schedule,
    iterations: int,
    u_ff0: ArrayLike | None = None,
    law: LawFactory | None = None,
    *,
    shape: int | tuple[int, ...] | None = None,
    dt: float = 0.01,
    divergence_factor: float | None = None,
    learner: Learner | None = None,
) -> History:
    """Run ``iterations`` ILC updates after a first trial with ``u_ff0``; return the :class:`History`.

    Args:
        trial: ``trial(u_ff) -> (error, u_fb)`` or ``(error, u_fb, saturated)``; ``u_fb`` must have
            ``u_ff``'s shape, ``error`` the same number of samples.
        schedule: picks each update's :class:`Settings` from the history so far.
        iterations: number K of learning updates (and trials after the first), >= 0.
        u_ff0: the first trial's feedforward; ``None`` means zeros of ``shape`` (the paper's
            feedback-only first run). One of the two is required: the driver never guesses the
            signal length.
        law: shortcut for ``Learner(law=law)``: a factory ``settings -> law``.
        shape: ``n`` or ``(n, n_axes)`` when ``u_ff0`` is None.
        dt: sampling period in seconds, passed to the law and recorded.
        divergence_factor: shortcut for ``Learner(divergence=Divergence(sigma_factor=...))``.
        learner: the whole learning step (law, constraint, mask, divergence); excludes the two
            shortcuts.
    """
    iterations = check_int(iterations, "iterations", low=0)
    if learner is None:
        learner = Learner(law=law, divergence=Divergence(sigma_factor=divergence_factor))
    elif law is not None or divergence_factor is not None:
        raise ValueError("give either learner= or the law=/divergence_factor= shortcuts, not both")
    if u_ff0 is None:
        if shape is None:
            raise ValueError("pass u_ff0 or shape=(n,) / (n, n_axes) so the first feedforward can be zeros")
        u_ff0 = np.zeros(shape, dtype=float)
    elif shape is not None and np.shape(u_ff0) != tuple(np.atleast_1d(shape)):
        raise ValueError(f"u_ff0 has shape {np.shape(u_ff0)} but shape={shape} was given")
    history = learner.start(trial, u_ff0, dt)
    for _ in range(iterations):
        if history.diverged:
            break
        settings = schedule.next_settings(history)
        if not isinstance(settings, Settings):
            raise TypeError(f"schedule.next_settings must return Settings, got {type(settings).__name__}")
        learner.step(history, trial, settings)
    return history
