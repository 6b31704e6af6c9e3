"""Error metrics of one pass and of a learning curve: the project's one definition of each.

Per pass and axis: σ (standard deviation of the error over the pass -- Table 1's figure), RMS and
max |e|. Per learning curve (σ or RMS against iteration, normalised by iteration 0): the final
value, the area under the curve (AUC: the mean of the normalised curve over iterations 1..K), the
iterations needed to halve the error, monotonicity and a divergence flag. The evaluation, the
benchmark and the sweeps score episodes with these functions. :func:`mean_ci` gives a mean with a 95 % Student-t interval for comparisons over
scenarios and seeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.stats
from numpy.typing import ArrayLike

from ._util import as_signal, check_int, check_real

__all__ = [
    "PassMetrics",
    "pass_metrics",
    "sigma",
    "rms",
    "max_abs",
    "LearningCurveMetrics",
    "learning_curve_metrics",
    "normalised_curve",
    "auc",
    "iterations_to_half",
    "mean_ci",
]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _column_metrics(e: np.ndarray) -> np.ndarray:
    """σ, RMS and max |e| of every column of ``e`` (n, a), rows of the (3, a) result: one home of
    the three, in two sweeps over the pass and no copies (they run after every trial). NaN and
    inf propagate as in numpy's reductions."""
    n, a = e.shape
    out = np.empty((3, a))
    for j in range(a):
        total, largest, nan = 0.0, 0.0, False
        for k in range(n):
            v = e[k, j]
            total += v
            size = abs(v)
            if size > largest:
                largest = size
            elif size != size:
                nan = True
        mean = total / n
        squares, deviations = 0.0, 0.0
        for k in range(n):
            v = e[k, j]
            squares += v * v
            deviations += (v - mean) * (v - mean)
        out[0, j] = math.sqrt(deviations / n)
        out[1, j] = math.sqrt(squares / n)
        out[2, j] = math.nan if nan else largest
    return out


def _metrics(error: ArrayLike) -> np.ndarray | None:
    """:func:`_column_metrics` of a (n,) or (n, a) error, shaped (3,) or (3, a); None for other shapes."""
    e = as_signal(error, "error")
    if e.shape[0] == 0:
        raise ValueError("error must contain at least one sample (a pass of n >= 1 samples)")
    if e.ndim > 2:
        return None
    out = _column_metrics(e.reshape(e.shape[0], -1))
    return out[:, 0] if e.ndim == 1 else out


def sigma(error: ArrayLike) -> np.ndarray:
    """Standard deviation of the error over the pass (axis 0), per axis.

    Population form (ddof = 0); on a 3001-sample pass the difference to ddof = 1 is 0.02 %.
    """
    m = _metrics(error)
    return np.std(as_signal(error, "error"), axis=0) if m is None else m[0]


def rms(error: ArrayLike) -> np.ndarray:
    """Root mean square of the error over the pass, per axis (includes any mean offset, unlike σ)."""
    m = _metrics(error)
    return np.sqrt(np.mean(as_signal(error, "error") ** 2, axis=0)) if m is None else m[1]


def max_abs(error: ArrayLike) -> np.ndarray:
    """Largest |error| over the pass, per axis."""
    m = _metrics(error)
    return np.max(np.abs(as_signal(error, "error")), axis=0) if m is None else m[2]


@dataclass(frozen=True, eq=False)
class PassMetrics:
    """σ, RMS and max |e| of one pass; each of shape ``error.shape[1:]`` (per axis)."""

    sigma: np.ndarray
    rms: np.ndarray
    max_abs: np.ndarray


def pass_metrics(error: ArrayLike) -> PassMetrics:
    """σ, RMS and max |e| of the error of one pass (time on axis 0).

    An exploding pass gives inf (or NaN) quietly: that is a divergence for the caller to see, not a
    warning to print."""
    m = _metrics(error)
    if m is not None:
        return PassMetrics(sigma=m[0], rms=m[1], max_abs=m[2])
    with np.errstate(over="ignore", invalid="ignore"):
        return PassMetrics(sigma=sigma(error), rms=rms(error), max_abs=max_abs(error))


def _curve(curve: ArrayLike) -> np.ndarray:
    c = np.asarray(curve, dtype=float)
    if c.ndim not in (1, 2) or c.shape[0] == 0:
        raise ValueError(f"curve must have shape (iterations+1,) or (iterations+1, n_axes), got {c.shape}")
    return c


def normalised_curve(curve: ArrayLike, iterations: int | None = None) -> np.ndarray:
    """Curve divided by its iteration-0 value, per axis, optionally padded to ``iterations + 1`` points.

    A run that stopped early (diverged) is padded with ``max(last finite value, 1)``: after
    divergence a tuner is scored as no better than not learning at all, and never better than where
    it was when it stopped. Non-finite entries count as stopped. An axis whose iteration-0 value is 0
    is left as 1 (nothing to learn).
    """
    c = _curve(curve)
    c0 = c[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = np.where(c0 > 0, c / np.where(c0 > 0, c0, 1.0), 1.0)
    finite_rows = np.all(np.isfinite(norm.reshape(norm.shape[0], -1)), axis=1)
    stop = int(np.argmin(finite_rows)) if not finite_rows.all() else norm.shape[0]
    length = norm.shape[0] if iterations is None else check_int(iterations, "iterations", low=0) + 1
    if length < stop:
        return norm[:length]
    pad_value = np.maximum(norm[stop - 1], 1.0) if stop > 0 else np.ones(norm.shape[1:])
    out = np.empty((length,) + norm.shape[1:])
    out[:stop] = norm[:stop]
    out[stop:] = pad_value
    return out


def auc(curve: ArrayLike, iterations: int | None = None) -> np.ndarray:
    """Area under the normalised learning curve: the mean of σ_i/σ_0 over iterations i = 1..K.

    Each learning pass counts once (iteration 0 is 1 by definition and says nothing about the
    tuner): 1 means no improvement (or immediate divergence), 0 means the error vanished at once;
    for a geometric curve ρ^i it is ρ(1 - ρ^K)/((1 - ρ)K). For [1, 0.5, 0.25] it is 0.375.
    """
    norm = normalised_curve(curve, iterations)
    if norm.shape[0] < 2:
        return np.ones(norm.shape[1:])
    return np.mean(norm[1:], axis=0)


def iterations_to_half(curve: ArrayLike) -> np.ndarray:
    """First iteration at which the curve is at or below half its iteration-0 value, per axis.

    NaN where it never gets there within the curve (censored: the run was too short or diverged).
    """
    norm = normalised_curve(curve)
    hit = norm <= 0.5
    first = np.argmax(hit, axis=0).astype(float)
    return np.where(hit.any(axis=0), first, np.nan)


@dataclass(frozen=True, eq=False)
class LearningCurveMetrics:
    """Summary of a learning curve (per axis where the curve has axes).

    Attributes:
        final: last finite value of the raw curve (same unit as the curve).
        final_normalised: final / iteration-0 value (padded value if the run stopped early).
        auc: area under the normalised curve per iteration (see :func:`auc`).
        iterations_to_half: see :func:`iterations_to_half` (NaN: never halved).
        monotone: True when the curve never rose from one iteration to the next.
        diverged: the run was stopped for divergence (as reported by the caller or seen as NaN/inf).
        iterations: K, the number of learning iterations the curve was scored over.
    """

    final: np.ndarray
    final_normalised: np.ndarray
    auc: np.ndarray
    iterations_to_half: np.ndarray
    monotone: np.ndarray
    diverged: bool
    iterations: int


def learning_curve_metrics(
    curve: ArrayLike, *, iterations: int | None = None, diverged: bool = False
) -> LearningCurveMetrics:
    """Score a curve of σ (or RMS) per iteration, shape ``(K+1,)`` or ``(K+1, n_axes)``.

    ``iterations`` is the intended K (a diverged run's curve is shorter; it is padded as in
    :func:`normalised_curve`); by default the curve's own length.
    """
    c = _curve(curve)
    finite = np.all(np.isfinite(c.reshape(c.shape[0], -1)), axis=1)
    diverged = bool(diverged or not finite.all())
    stop = int(np.argmin(finite)) if not finite.all() else c.shape[0]
    k = c.shape[0] - 1 if iterations is None else check_int(iterations, "iterations", low=0)
    norm = normalised_curve(c, k)
    last = c[max(stop - 1, 0)]
    steps = np.diff(c[:stop], axis=0)
    monotone = np.all(steps <= 0, axis=0) if stop > 1 else np.ones(c.shape[1:], dtype=bool)
    return LearningCurveMetrics(
        final=last,
        final_normalised=norm[-1],
        auc=auc(c, k),
        iterations_to_half=iterations_to_half(norm),
        monotone=np.asarray(monotone),
        diverged=diverged,
        iterations=k,
    )


def mean_ci(values: ArrayLike, level: float = 0.95) -> tuple[float, tuple[float, float]]:
    """Mean and a two-sided Student-t confidence interval of independent values (NaNs dropped).

    With fewer than two values the interval is ``(nan, nan)``: one run says nothing about spread.
    """
    level = float(check_real(level, "level", low=0.0, high=1.0, low_open=True, high_open=True))
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), (float("nan"), float("nan"))
    m = float(v.mean())
    if v.size < 2:
        return m, (float("nan"), float("nan"))
    half = float(scipy.stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return m, (m - half, m + half)
