"""Constrained learning: keep the feedforward feasible, and learn only where the plant could follow.

Where the reference asks for more than the actuators give (a start at speed from rest, a sharp
reversal), the tracking error cannot be learned away, but the plain update keeps integrating it:
the feedforward winds up without bound while the error stays flat. Constrained ILC (textbook
practice) prevents that in two ways, both here and both optional:

* **Projection** onto the feasible set after every update, ``u_ff' = P(u_ff + Δ)``: :class:`Bounds`
  (per-axis box, the common case: an actuator's range) or any callable ``projector(u_ff) -> u_ff``.
* **A learning mask**: the feedback of the samples where ``mask[k]`` is False -- e.g. where the last
  trial saturated an actuator (the plant reports them; see :class:`ilc.driver.Learner`) -- is taken
  out of the law's input (set to 0) before the law filters it: nothing is learned *from* what the
  plant could not follow. For a filtering law (LSI²) the increment then fades out smoothly around
  the masked samples; masking the increment itself instead would put a step into the memory at
  every edge of the mask, every trial, and that high-frequency content accumulates (on the
  vehicle's Z-path the orientation σ doubles over 500 iterations that way and stays flat with the
  mask on the input; ``scripts/constrained_update_study.py`` in the repository measures it).

:class:`Constrained` wraps any law with either or both; its ``update`` returns a feasible
feedforward. Which one a loop uses by default is the caller's decision (``odv_env`` documents its
own, with the measurements that decided it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ._util import as_columns, check_dt
from .laws import Law

__all__ = ["Bounds", "Projector", "Constrained", "project", "mask_feedback"]

Projector = Callable[[np.ndarray], np.ndarray]
"""Any map of a feedforward (n, n_axes) onto the feasible set (must be idempotent)."""


@dataclass(frozen=True)
class Bounds:
    """Per-axis box ``lower <= u_ff <= upper`` (scalars or one value per axis; ±inf for no bound)."""

    lower: float | Sequence[float]
    upper: float | Sequence[float]

    def __post_init__(self) -> None:
        lo = np.atleast_1d(np.asarray(self.lower, dtype=float))
        hi = np.atleast_1d(np.asarray(self.upper, dtype=float))
        if lo.ndim != 1 or hi.ndim != 1 or np.isnan(lo).any() or np.isnan(hi).any():
            raise ValueError(f"Bounds need one number or one per axis, not NaN; got {self.lower!r}, {self.upper!r}")
        try:
            lo, hi = np.broadcast_arrays(lo, hi)
        except ValueError:
            raise ValueError(f"Bounds.lower and .upper have {lo.size} and {hi.size} entries: give one each or "
                             "one per axis") from None
        if np.any(lo > hi):
            raise ValueError(f"Bounds need lower <= upper on every axis, got {self.lower!r} and {self.upper!r}")
        if np.any(lo == np.inf) or np.any(hi == -np.inf):
            raise ValueError(f"Bounds must admit a finite feedforward on every axis (lower < inf, upper > -inf), "
                             f"got {self.lower!r} and {self.upper!r}")
        object.__setattr__(self, "lower", tuple(lo.tolist()) if lo.size > 1 else float(lo[0]))
        object.__setattr__(self, "upper", tuple(hi.tolist()) if hi.size > 1 else float(hi[0]))

    def __call__(self, u_ff: ArrayLike) -> np.ndarray:
        """The nearest feasible feedforward (Euclidean projection onto the box: a clip per axis)."""
        u, shape = as_columns(u_ff, "u_ff")
        lo, hi = np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)
        if lo.size > 1 and lo.size != u.shape[1]:
            raise ValueError(f"Bounds have {lo.size} axes but the feedforward has {u.shape[1]}")
        out = np.maximum(u, lo)  # two in-place passes: cheaper than np.clip's broadcasting path
        np.minimum(out, hi, out=out)
        return out.reshape(shape)


def project(u_ff: np.ndarray, constraint: Bounds | Projector | None) -> np.ndarray:
    """``u_ff`` projected onto ``constraint`` (unchanged when None), checked for shape."""
    if constraint is None:
        return u_ff
    out = np.asarray(constraint(u_ff), dtype=float)
    if out.shape != u_ff.shape:
        raise ValueError(f"the constraint's projector returned shape {out.shape} for a feedforward of {u_ff.shape}")
    return out


@dataclass(frozen=True, eq=False)
class Constrained:
    """``law`` made feasible: ``u_ff' = P(law.update(u_ff, m ⊙ u_fb))``.

    ``constraint``: :class:`Bounds`, any projector callable, or None (no projection). The mask ``m``
    is given per update (``update(..., mask=...)``): shape ``(n,)`` (all axes) or like ``u_ff``;
    True where the feedback is learned from. Without a mask every sample counts.
    """

    law: Law
    constraint: Bounds | Projector | None = None

    def update(self, u_ff: ArrayLike, u_fb: ArrayLike, dt: float = 0.01, mask: ArrayLike | None = None) -> np.ndarray:
        """Next feedforward from this trial's ``u_ff`` and ``u_fb``; feasible under ``constraint``."""
        dt = check_dt(dt)
        u_ff = np.asarray(u_ff, dtype=float)
        u_fb = np.asarray(u_fb, dtype=float)
        if mask is not None:
            u_fb = mask_feedback(u_fb, mask)
        return project(np.asarray(self.law.update(u_ff, u_fb, dt=dt), dtype=float), self.constraint)


def mask_feedback(u_fb: np.ndarray, mask: ArrayLike) -> np.ndarray:
    """``u_fb`` with the samples where ``mask`` is False set to 0 (a new array).

    ``mask``: shape ``(n,)`` (all axes) or ``u_fb``'s; True where the feedback is learned from.
    """
    raw = np.asarray(mask)
    if raw.dtype != bool and (raw.dtype.kind not in "iuf" or not np.isin(raw, (0, 1)).all()):
        raise ValueError(f"mask must be boolean (or 0/1): True where the feedback is learned from; got dtype "
                         f"{raw.dtype} with values other than 0 and 1")
    m = raw.astype(bool)
    if m.shape == u_fb.shape[:1] and u_fb.ndim == 2:
        m = m[:, None]
    elif m.shape != u_fb.shape:
        raise ValueError(f"mask must have shape {u_fb.shape[:1]} or {u_fb.shape}, got {m.shape}")
    return np.where(m, u_fb, 0.0)
