"""ILC update laws: each a small frozen value type with a pure ``update(u_ff, u_fb, dt)``.

All laws compute the next feedforward from the last trial's feedforward ``u_ff`` and feedback
``u_fb`` (arrays ``(n,)`` or ``(n, n_axes)``, time on axis 0) and return a new array; the inputs are
never modified. Every parameter marked "per axis" is a scalar or a sequence of length ``n_axes``.

* :class:`LSI2` -- the paper's law, eq. (1)/(4), with phase advance (Sec. 4).
* :class:`PType` -- the plain update eq. (3) (T_L = 0) that the paper says "will not work in practice".
* :class:`SingleIntegration` -- the same law with the single local integration H' (Remark 3.1).
* :class:`QFilteredPType` -- the literature's standard robust law: u_ff' = Q(u_ff + γ·advance(u_fb)),
  Q a zero-phase Butterworth low-pass.
* :class:`NormOptimal` -- norm-optimal ILC on a lifted FIR model of G_c identified from two
  recorded trials (:func:`ilc.design.identify_impulse_response`); not in the paper, a model-based
  reference point.

A law's ``gamma`` must be finite and >= 0: with integral action in the loop G_c(0) = 1, so a negative
gain gives ρ(0) = 1 + |γ| > 1 in eq. (6), i.e. divergence at DC whatever T_L is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numba
import numpy as np
import scipy.signal
import scipy.sparse.linalg
from numpy.typing import ArrayLike

from ._util import as_columns, check_choice, check_dt, check_int, check_real, frozen_param, per_axis
from .design import ImpulseModel
from .filters import EDGES, Edge, _boxcar_filtfilt_row, advance, local_integration, lsi2, samples

__all__ = ["Law", "lsi2_update", "LSI2", "PType", "SingleIntegration", "QFilteredPType", "NormOptimal", "FILTERS"]

PerAxis = float | Sequence[float]
PerAxisInt = int | Sequence[int]
FilterKind = Literal["eq4", "filtfilt"]
FILTERS: tuple[str, ...] = ("eq4", "filtfilt")


@runtime_checkable
class Law(Protocol):
    """Anything with a pure ``update(u_ff, u_fb, dt) -> next u_ff``."""

    def update(self, u_ff: ArrayLike, u_fb: ArrayLike, dt: float = 0.01) -> np.ndarray: ...


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)  # frozen dataclass: store the validated, hashable form


def _columns(u_ff: ArrayLike, u_fb: ArrayLike) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """A trial's ``u_ff`` and ``u_fb`` as (n, n_axes) columns, checked to match and to be finite;
    also their shape."""
    ff, shape = as_columns(u_ff, "u_ff")
    fb, fb_shape = as_columns(u_fb, "u_fb")
    if fb_shape != shape:
        raise ValueError(f"u_ff and u_fb must have the same shape, got {shape} and {fb_shape}")
    for name, x in (("u_ff", ff), ("u_fb", fb)):  # a NaN would spread through the filter's running sums
        if not np.isfinite(x).all():
            k, j = np.argwhere(~np.isfinite(x))[0]
            raise ValueError(f"{name} must be finite; sample {k} of axis {j} is {x[k, j]}")
    return ff, fb, shape


def default_passes(filter: str) -> int:
    """Eq. (4) is one pass; the paper's simulation applied ``filtfilt`` twice."""
    return 1 if filter == "eq4" else 2


class _AdvancedUpdate:
    """Shared skeleton: ``out_j = post_j(u_ff_j + γ_j · advance(learn_j(u_fb_j), a_j))`` per axis.

    Subclasses say what ``learn`` (the learning filter on u_fb, all axes' columns at once) and
    ``post`` (a filter on the whole new feedforward, identity by default) are. They must have ``gamma`` and ``advance``.
    """

    gamma: PerAxis
    advance: PerAxisInt

    def _learn(self, u_fb: np.ndarray, dt: float) -> np.ndarray:
        return u_fb

    def _post(self, u_next: np.ndarray, j: int, n_axes: int, dt: float) -> np.ndarray:
        return u_next

    def update(self, u_ff: ArrayLike, u_fb: ArrayLike, dt: float = 0.01) -> np.ndarray:
        """Next feedforward from this trial's ``u_ff`` and ``u_fb`` (same shape); returns a new array."""
        dt = check_dt(dt)
        ff, fb, shape = _columns(u_ff, u_fb)
        n_axes = ff.shape[1]
        gamma = per_axis(self.gamma, n_axes, "gamma")
        steps = per_axis(self.advance, n_axes, "advance").astype(int)
        learned = self._learn(fb, dt)
        if type(self)._post is _AdvancedUpdate._post and np.all(steps == steps[0]):
            # the common case in one go (the same arithmetic per element as the loop below)
            return (ff + gamma * advance(learned, int(steps[0]))).reshape(shape)
        out = np.empty_like(ff)
        for j in range(n_axes):
            out[:, j] = self._post(ff[:, j] + gamma[j] * advance(learned[:, j], int(steps[j])), j, n_axes, dt)
        return out.reshape(shape)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lsi2_stack(u_ff: np.ndarray, u_fb: np.ndarray, N: np.ndarray, gamma: np.ndarray, steps: np.ndarray,
                passes: int, fitted: bool, mask: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Eq. (1) with the filtfilt realisation on stacks, learning masked and projected:
    ``out[b, :, j] = clip(u_ff[b, :, j] + γ[b, j] · advance(filtfilt_N[b, j]^passes(mask[b] ⊙ u_fb[b, :, j]),
    steps[b, j]), lower[b, j], upper[b, j])`` for (B, n, a) stacks (mask (B, n) bool; ±inf: no bound)."""
    B, n, a = u_fb.shape
    out = np.empty((B, n, a))
    longest = 1
    for b in range(B):
        for j in range(a):
            longest = max(longest, N[b, j])
    row, learned = np.empty(n), np.empty(n)
    ext, fwd, tmp = np.empty(n + 2 * (longest - 1)), np.empty(n + longest - 1), np.empty(n)
    for b in range(B):
        for j in range(a):
            for k in range(n):
                row[k] = u_fb[b, k, j] if mask[b, k] else 0.0  # nothing learned from masked samples
            _boxcar_filtfilt_row(row, N[b, j], passes, fitted, ext, fwd, tmp, learned)
            g, s, lo, hi = gamma[b, j], steps[b, j], lower[b, j], upper[b, j]
            for k in range(n):
                v = u_ff[b, k, j] + g * learned[min(k + s, n - 1)]  # advance: hold the last sample
                if v < lo:  # the projection onto the box (a NaN stays NaN, as with np.clip)
                    v = lo
                elif v > hi:
                    v = hi
                out[b, k, j] = v
    return out


def lsi2_update(u_ff: np.ndarray, u_fb: np.ndarray, gamma: np.ndarray, t_l: np.ndarray, steps: np.ndarray,
                dt: float, filter: str = "eq4", passes: int | None = None, edge: str = "odd", *,
                mask: np.ndarray | None = None, lower: np.ndarray | None = None,
                upper: np.ndarray | None = None) -> np.ndarray:
    """The LSI² update, eq. (1)/(4), of a stack of B learning runs at once: the one home of its arithmetic.

    ``u_ff``, ``u_fb``: (B, n, a) float arrays (time on axis 1); ``gamma``, ``t_l`` [s], ``steps``
    (the phase advance in samples): (B, a). ``filter``, ``passes``, ``edge`` as in :class:`LSI2`
    (reflecting edges: "odd" or "fitted"). Optionally constrained (``ilc.constraints``): ``mask``
    (B, n) bool, True where the feedback is learned from (the rest enters the filter as 0), and the
    box ``lower``/``upper`` (B, a) that every new sample is clipped to. Run b of the result is
    exactly what ``LSI2(...).update`` (and ``ilc.Constrained`` around it) gives for run b alone
    (``LSI2.update`` is this with B = 1), so a batched learning step reproduces single runs bit
    for bit. Checks only that the filter fits in the signal (ValueError): :class:`LSI2` and
    ``ilc.Settings`` validate the settings.
    """
    t_l = np.asarray(t_l, dtype=np.float64)
    if filter == "filtfilt":
        N = np.rint(2.0 * t_l / dt).astype(np.int64) + 1  # boxcar_length, vectorised
    else:  # eq. (4) is one forward-backward pass of the length-2M+1 boxcar
        N = 2 * np.rint(t_l / dt).astype(np.int64) + 1
    B, n = np.shape(u_fb)[:2]
    if N.size and N.max() > n:  # a reflecting edge supplies at most n - 1 samples
        what = "boxcar length N" if filter == "filtfilt" else "lsi2 kernel 2M+1"
        raise ValueError(f"t_l={float(t_l.flat[int(np.argmax(N))]):g} s gives a {what} of {int(N.max())} "
                         f"samples, more than the signal's n={n}: use a smaller T_L")
    passes = default_passes(filter) if passes is None else passes
    a = N.shape[1]
    return _lsi2_stack(np.asarray(u_ff, dtype=np.float64), np.asarray(u_fb, dtype=np.float64), N,
                       np.asarray(gamma, dtype=np.float64), np.asarray(steps, dtype=np.int64), passes,
                       edge == "fitted", np.ones((B, n), dtype=np.bool_) if mask is None else mask,
                       np.full((B, a), -np.inf) if lower is None else np.asarray(lower, dtype=np.float64),
                       np.full((B, a), np.inf) if upper is None else np.asarray(upper, dtype=np.float64))


_GAMMA = dict(low=0.0)
_T_L = dict(low=0.0)
_ADVANCE = dict(low=0.0, integer=True)


@dataclass(frozen=True)
class LSI2(_AdvancedUpdate):
    """LSI²-ILC, eq. (1)/(4): ``u_ff' = u_ff + γ · advance(LSI²(u_fb), a)``.

    Parameters (per axis unless noted):
        gamma: learning gain γ, dimensionless, >= 0.
        t_l: half-width T_L of the local integration, seconds, >= 0; M = round(T_L/dt) samples.
        advance: phase advance a in samples, >= 0 (the paper: 40); the update at k uses the filtered
            feedback at k + a (the last value is held past the end).
        filter (all axes): ``"eq4"`` -- :func:`ilc.filters.lsi2`, eq. (4), applied ``passes`` times;
            ``"filtfilt"`` -- :func:`ilc.filters.boxcar_filtfilt` (the paper's realisation) with boxcar
            length N = round(2·T_L/dt) + 1, which is 2M+1 when T_L is a whole number of samples
            (one forward-backward pass of a length-2M+1 boxcar *is* eq. (4)) and also lets an even N
            be expressed: the paper's N = 60 is T_L = 29.5·dt = 0.295 s.
        passes (all axes): how many times the filter is applied; ``None`` means 1 for "eq4" (eq. (4)
            itself) and 2 for "filtfilt" (the paper's simulation). Response ≈ H(ω, T_L)^passes.
        edge (all axes): the end treatment of either filter (see :mod:`ilc.filters`): ``"odd"``
            (MATLAB's filtfilt, the paper's), ``"fitted"`` (reflection about fitted end values: no
            noise amplification at the ends), or ``"renormalise"`` (eq4 only).
    """

    gamma: PerAxis
    t_l: PerAxis
    advance: PerAxisInt = 0
    filter: FilterKind = "eq4"
    passes: int | None = None
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        _set(self, "gamma", frozen_param(self.gamma, "gamma", **_GAMMA))
        _set(self, "t_l", frozen_param(self.t_l, "t_l", **_T_L))
        _set(self, "advance", frozen_param(self.advance, "advance", **_ADVANCE))
        check_choice(self.filter, "filter", FILTERS)
        check_choice(self.edge, "edge", EDGES)
        if self.filter == "filtfilt" and self.edge == "renormalise":
            raise ValueError("edge='renormalise' exists for filter='eq4' only; filtfilt reflects ('odd' or 'fitted')")
        passes = default_passes(self.filter) if self.passes is None else self.passes
        _set(self, "passes", check_int(passes, "passes", low=1))

    def update(self, u_ff: ArrayLike, u_fb: ArrayLike, dt: float = 0.01) -> np.ndarray:
        """Next feedforward from this trial's ``u_ff`` and ``u_fb`` (same shape); returns a new array."""
        if self.edge == "renormalise":
            return super().update(u_ff, u_fb, dt)
        dt = check_dt(dt)
        ff, fb, shape = _columns(u_ff, u_fb)
        n_axes = ff.shape[1]
        t_l = per_axis(self.t_l, n_axes, "t_l")
        out = lsi2_update(ff[None], fb[None], per_axis(self.gamma, n_axes, "gamma")[None], t_l[None],
                          per_axis(self.advance, n_axes, "advance")[None], dt, self.filter, self.passes, self.edge)
        return out[0].reshape(shape)

    def _learn(self, u_fb: np.ndarray, dt: float) -> np.ndarray:
        """The renormalising edge (eq. (4) only): a truncated kernel, in ``ilc.filters.lsi2``."""
        out = np.empty_like(u_fb)
        for j, t_l in enumerate(per_axis(self.t_l, u_fb.shape[1], "t_l")):
            col = u_fb[:, j]
            for _ in range(self.passes):
                col = lsi2(col, samples(t_l, dt), edge=self.edge)
            out[:, j] = col
        return out


@dataclass(frozen=True)
class PType(_AdvancedUpdate):
    """The plain update, eq. (3) (LSI² with T_L = 0): ``u_ff' = u_ff + γ · advance(u_fb, a)``.

    gamma (per axis, >= 0) is dimensionless; advance (per axis, samples, >= 0).
    """

    gamma: PerAxis
    advance: PerAxisInt = 0

    def __post_init__(self) -> None:
        _set(self, "gamma", frozen_param(self.gamma, "gamma", **_GAMMA))
        _set(self, "advance", frozen_param(self.advance, "advance", **_ADVANCE))


@dataclass(frozen=True)
class SingleIntegration(_AdvancedUpdate):
    """The single-integration variant of Remark 3.1: ``u_ff' = u_ff + γ · advance(LSI(u_fb), a)``.

    LSI is the centred boxcar of length 2M+1, M = round(T_L/dt), response ≈ H'(ω, T_L).
    gamma (per axis, >= 0); t_l (per axis, seconds, >= 0); advance (per axis, samples, >= 0);
    edge as in :func:`ilc.filters.local_integration`.
    """

    gamma: PerAxis
    t_l: PerAxis
    advance: PerAxisInt = 0
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        _set(self, "gamma", frozen_param(self.gamma, "gamma", **_GAMMA))
        _set(self, "t_l", frozen_param(self.t_l, "t_l", **_T_L))
        _set(self, "advance", frozen_param(self.advance, "advance", **_ADVANCE))
        check_choice(self.edge, "edge", EDGES)

    def _learn(self, u_fb: np.ndarray, dt: float) -> np.ndarray:
        out = np.empty_like(u_fb)
        for j, t_l in enumerate(per_axis(self.t_l, u_fb.shape[1], "t_l")):
            out[:, j] = local_integration(u_fb[:, j], samples(t_l, dt), edge=self.edge)
        return out


@dataclass(frozen=True)
class QFilteredPType(_AdvancedUpdate):
    """Q-filtered P-type ILC: ``u_ff' = Q(u_ff + γ · advance(u_fb, a))``.

    Q is a Butterworth low-pass of ``order`` (all axes, >= 1) with cut-off ``cutoff_hz`` (per axis,
    Hz, in (0, 1/(2 dt))), applied forward and backward (``scipy.signal.sosfiltfilt``, odd padding):
    zero phase, magnitude |B(ω)|², hence -6 dB at the cut-off and roll-off of 2·order. Q acts on
    the whole new feedforward, so content above the cut-off is removed from the memory each trial
    (the usual robustness-for-accuracy trade: the fixed point is no longer the plant inverse there).
    gamma (per axis, >= 0); advance (per axis, samples, >= 0).
    """

    gamma: PerAxis
    cutoff_hz: PerAxis
    order: int = 2
    advance: PerAxisInt = 0

    def __post_init__(self) -> None:
        _set(self, "gamma", frozen_param(self.gamma, "gamma", **_GAMMA))
        _set(self, "cutoff_hz", frozen_param(self.cutoff_hz, "cutoff_hz", low=0.0, low_open=True))
        _set(self, "order", check_int(self.order, "order", low=1, high=12))
        _set(self, "advance", frozen_param(self.advance, "advance", **_ADVANCE))

    def _post(self, u_next: np.ndarray, j: int, n_axes: int, dt: float) -> np.ndarray:
        fc = per_axis(self.cutoff_hz, n_axes, "cutoff_hz")[j]
        nyquist = 0.5 / dt
        if not fc < nyquist:
            raise ValueError(f"cutoff_hz must be in (0, {nyquist:g}) Hz for dt={dt:g} s, got {fc:g}")
        sos = scipy.signal.butter(self.order, fc, btype="low", output="sos", fs=1.0 / dt)
        try:
            return scipy.signal.sosfiltfilt(sos, u_next, padtype="odd")
        except ValueError as exc:  # scipy's "padlen" message names none of this law's parameters
            raise ValueError(f"QFilteredPType(order={self.order}): a trial of {u_next.shape[0]} samples is too short "
                             f"for the Q-filter's edge padding ({exc})") from None


@dataclass(frozen=True, eq=False)
class NormOptimal:
    """Norm-optimal ILC on a lifted model: ``u_ff' = u_ff + Δ`` with Δ minimising, per axis,

        ||u_fb - G Δ||² + weight·||Δ||²,   i.e.   (GᵀG + weight·I) Δ = Gᵀ u_fb,

    where G is the lifted (lower-triangular Toeplitz) map u_ff -> -u_fb of ``model`` (eq. (9) says
    the next trial's feedback is u_fb - G_c Δ, so this is the one-step prediction of it). ``weight``
    (per axis, > 0, dimensionless because u_ff and u_fb share their unit) trades speed for
    robustness: 0 would invert the model (dead-beat if the model were exact), larger values
    learn more slowly but tolerate model error. With an exact model the feedback norm falls
    monotonically for any weight > 0.

    The system is solved matrix-free by conjugate gradients (G and Gᵀ are FFT convolutions), so
    a 3001-sample pass costs milliseconds, not a 3001² factorisation. The model's dt must match.
    """

    model: ImpulseModel
    weight: float | Sequence[float] = 1e-2
    rtol: float = 1e-8

    def __post_init__(self) -> None:
        if not isinstance(self.model, ImpulseModel):
            raise ValueError(f"model must be an ilc.design.ImpulseModel, got {type(self.model).__name__}")
        _set(self, "weight", frozen_param(self.weight, "weight", low=0.0, low_open=True))
        check_real(self.rtol, "rtol", low=0.0, high=1.0, low_open=True, high_open=True)

    def update(self, u_ff: ArrayLike, u_fb: ArrayLike, dt: float = 0.01) -> np.ndarray:
        """Next feedforward from this trial's ``u_ff`` and ``u_fb`` (same shape); returns a new array."""
        dt = check_dt(dt)
        if not np.isclose(dt, self.model.dt):
            raise ValueError(f"dt={dt:g} s differs from the model's dt={self.model.dt:g} s")
        ff, fb, shape = _columns(u_ff, u_fb)
        n, n_axes = ff.shape
        if n_axes != self.model.n_axes:
            raise ValueError(f"the model has {self.model.n_axes} axes but the signal has {n_axes}")
        weight = per_axis(self.weight, n_axes, "weight")
        out = ff.copy()
        for j in range(n_axes):
            model, w = self.model, float(weight[j])
            normal = scipy.sparse.linalg.LinearOperator(
                (n, n), matvec=lambda x, j=j, w=w: model.apply_adjoint(model.apply(np.ravel(x), j), j) + w * np.ravel(x),
                dtype=float,
            )
            rhs = model.apply_adjoint(fb[:, j], j)
            delta, info = scipy.sparse.linalg.cg(normal, rhs, rtol=self.rtol, maxiter=10 * n)
            if info != 0:
                raise RuntimeError(f"conjugate gradients did not converge on axis {j} (info={info})")
            out[:, j] += delta
        return out.reshape(shape)
