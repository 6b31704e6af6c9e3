"""Private helpers shared by the ``ilc`` modules: parameter validation, per-axis broadcasting and
signal-shape handling. Kept in one place so that every law, filter and schedule reports a bad
parameter the same way (a ``ValueError`` naming the parameter and its allowed range)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__: list[str] = []  # private module

INF = math.inf


def _range_text(low: float, high: float, low_open: bool, high_open: bool) -> str:
    def fmt(v: float) -> str:
        if v == INF:
            return "inf"
        if v == -INF:
            return "-inf"
        return f"{v:g}"

    left = "(" if (low_open or low == -INF) else "["
    right = ")" if (high_open or high == INF) else "]"
    return f"{left}{fmt(low)}, {fmt(high)}{right}"


def check_real(
    value: Any,
    name: str,
    *,
    low: float = -INF,
    high: float = INF,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
) -> np.ndarray:
    """Return ``value`` as a float array after checking every entry is finite and in range.

    Raises ``ValueError`` whose message names ``name`` and the allowed range, so a caller who
    passed ``gamma=nan`` learns both what was wrong and what would be accepted.
    """
    fast = _check_plain(value, low, high, low_open, high_open, integer)
    if fast is not None:
        return fast
    rng = _range_text(low, high, low_open, high_open)
    kind = "integer" if integer else "real number"
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged sequences and the like
        raise ValueError(f"{name} must be a {kind} (or one per axis) in {rng}, got {value!r}") from exc
    if arr.dtype == bool or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a {kind} (or one per axis) in {rng}, got {value!r}")
    arr = arr.astype(float)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a scalar or a 1-D per-axis sequence, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite and in {rng}, got {value!r}")
    if integer and np.any(arr != np.round(arr)):
        raise ValueError(f"{name} must be an integer in {rng}, got {value!r}")
    too_low = arr <= low if low_open else arr < low
    too_high = arr >= high if high_open else arr > high
    if np.any(too_low | too_high):
        raise ValueError(f"{name} must be in {rng}, got {value!r}")
    return arr


def _check_plain(value: Any, low: float, high: float, low_open: bool, high_open: bool,
                 integer: bool) -> np.ndarray | None:
    """The hot path of :func:`check_real`: a plain float/int, or a short tuple or 1-D array of them,
    all valid.

    Returns None whenever anything is unusual (another type, a bad value), and the full check then
    runs and reports it; so this only ever accepts what the full check accepts.
    """
    if type(value) is np.ndarray:  # a short per-axis array (a Settings field, say)
        if value.ndim != 1 or value.dtype.kind not in "iuf":
            return None
        items = value.tolist()
    else:
        items = value if type(value) is tuple else (value,)
    if not items or len(items) > 8:
        return None
    for item in items:
        if type(item) not in (float, int) or abs(item) > 1e300:  # huge ints: the full check's business
            return None
        v = float(item)  # compared as the full check compares them: as the floats returned
        if not math.isfinite(v) or (integer and v != int(v)):
            return None
        if (v <= low if low_open else v < low) or (v >= high if high_open else v > high):
            return None
    return np.array(items if type(value) in (tuple, np.ndarray) else value, dtype=float)


def frozen_param(value: Any, name: str, **limits: Any) -> float | tuple[float, ...] | int | tuple[int, ...]:
    """Validate a per-axis parameter and return a hashable copy (scalar or tuple) for a frozen dataclass."""
    arr = check_real(value, name, **limits)
    cast: Callable[[float], float | int] = int if limits.get("integer") else float
    if arr.ndim == 0:
        return cast(arr.item())
    return tuple(cast(v) for v in arr.tolist())


def per_axis(value: Any, n_axes: int, name: str) -> np.ndarray:
    """Broadcast a scalar or a length-``n_axes`` sequence to an array of shape ``(n_axes,)``."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n_axes, arr.item())
    if arr.shape != (n_axes,):
        raise ValueError(f"{name} has {arr.size} entries but the signal has {n_axes} axes")
    return arr


def check_dt(dt: Any) -> float:
    """The sampling period in seconds: finite and positive."""
    return float(check_real(dt, "dt", low=0.0, low_open=True))


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def as_signal(u: ArrayLike, name: str = "u") -> np.ndarray:
    """A real float array with at least one dimension (time is axis 0 unless a caller says otherwise).

    Not a copy when ``u`` already is a float array: callers never modify it in place.
    """
    arr = np.asarray(u)
    if np.iscomplexobj(arr):
        raise ValueError(f"{name} must be real-valued")
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    arr = arr.astype(float, copy=False)
    if arr.ndim == 0:
        raise ValueError(f"{name} must have a time axis (got a scalar)")
    return arr


def as_columns(u: ArrayLike, name: str = "u") -> tuple[np.ndarray, tuple[int, ...]]:
    """View a ``(n,)`` or ``(n, n_axes)`` signal as ``(n, n_axes)``; also return the original shape."""
    arr = as_signal(u, name)
    if arr.ndim > 2:
        raise ValueError(f"{name} must have shape (n,) or (n, n_axes), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must contain at least one sample")
    return arr.reshape(arr.shape[0], -1), arr.shape


def check_int(value: Any, name: str, *, low: float = 0, high: float = INF) -> int:
    """A single integer in ``[low, high]`` (integral floats such as ``40.0`` are accepted)."""
    if np.ndim(value) != 0:
        raise ValueError(f"{name} must be a single integer, got {value!r}")
    return int(check_real(value, name, low=low, high=high, integer=True).item())


def complex_at(values: ArrayLike, omega: np.ndarray, name: str) -> np.ndarray:
    """``values`` as complex numbers broadcastable to ``omega``'s shape, or a ValueError naming them."""
    try:
        arr = np.asarray(values, dtype=complex)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers (complex or real) at omega, got {values!r}") from None
    try:
        np.broadcast_shapes(arr.shape, omega.shape)
    except ValueError:
        hint = " (one column per axis: pass omega[:, None])" if arr.ndim == 2 and omega.ndim == 1 else ""
        raise ValueError(f"{name} has shape {arr.shape}, which does not match omega's {omega.shape}{hint}") from None
    return arr
