"""The settings of one LSI² update (γ, T_L, advance, filter, passes, edge), per axis: eq. (4)'s knobs.

A :class:`Settings` is what a schedule (:mod:`ilc.schedules`) hands the learner (:mod:`ilc.driver`)
for the next update and what a trial's record (:mod:`ilc.history`) keeps; it lives in a module of
its own so that both can import it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._util import check_choice, check_int, check_real
from .filters import EDGES, Edge
from .laws import FILTERS, LSI2, FilterKind, default_passes

__all__ = ["Settings"]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)  # own copy
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Settings:
    """One LSI² update's settings, per axis (arrays of shape ``(n_axes,)``).

    Attributes:
        gamma: learning gain γ (dimensionless, >= 0).
        t_l: half-width T_L of the local integration, seconds (>= 0).
        advance: phase advance in samples (integer >= 0).
        filter: ``"eq4"`` or ``"filtfilt"``, as in :class:`ilc.laws.LSI2`.
        passes: filter passes (>= 1); ``None`` resolves to 1 for "eq4", 2 for "filtfilt".
        edge: the filter's end treatment, as in :class:`ilc.laws.LSI2` (default ``"odd"``, the paper's).

    Scalars and length-1 sequences broadcast against the other fields; the arrays are read-only.
    """

    gamma: np.ndarray
    t_l: np.ndarray
    advance: np.ndarray
    filter: FilterKind = "eq4"
    passes: int | None = None
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        gamma = np.atleast_1d(check_real(self.gamma, "gamma", low=0.0))
        t_l = np.atleast_1d(check_real(self.t_l, "t_l", low=0.0))
        adv = np.atleast_1d(check_real(self.advance, "advance", low=0.0, integer=True))
        try:
            gamma, t_l, adv = np.broadcast_arrays(gamma, t_l, adv)
        except ValueError:
            raise ValueError(
                f"gamma, t_l and advance must have one entry per axis (or one for all); got "
                f"{gamma.size}, {t_l.size} and {adv.size}"
            ) from None
        object.__setattr__(self, "gamma", _readonly(gamma.astype(float)))
        object.__setattr__(self, "t_l", _readonly(t_l.astype(float)))
        object.__setattr__(self, "advance", _readonly(adv.astype(int)))
        check_choice(self.filter, "filter", FILTERS)
        passes = default_passes(self.filter) if self.passes is None else self.passes
        object.__setattr__(self, "passes", check_int(passes, "passes", low=1))
        check_choice(self.edge, "edge", EDGES)
        if self.filter == "filtfilt" and self.edge == "renormalise":  # LSI2's rule, before the first update
            raise ValueError("edge='renormalise' exists for filter='eq4' only; filtfilt reflects ('odd' or 'fitted')")

    @property
    def n_axes(self) -> int:
        return int(self.gamma.size)

    def law(self) -> LSI2:
        """The LSI² law these settings describe."""
        return LSI2(
            gamma=tuple(self.gamma.tolist()),
            t_l=tuple(self.t_l.tolist()),
            advance=tuple(self.advance.tolist()),
            filter=self.filter,
            passes=self.passes,
            edge=self.edge,
        )

    def replace(self, **changes: Any) -> Settings:
        """A copy with some fields changed (validated)."""
        fields = {"gamma": self.gamma, "t_l": self.t_l, "advance": self.advance, "filter": self.filter,
                  "passes": self.passes, "edge": self.edge}
        return Settings(**{**fields, **changes})

    def as_dict(self) -> dict[str, Any]:
        """Plain Python values (lists, str, int), e.g. for JSON logs."""
        return {
            "gamma": self.gamma.tolist(),
            "t_l": self.t_l.tolist(),
            "advance": self.advance.tolist(),
            "filter": self.filter,
            "passes": self.passes,
            "edge": self.edge,
        }

    def _key(self) -> tuple:
        return (tuple(self.gamma.tolist()), tuple(self.t_l.tolist()), tuple(self.advance.tolist()), self.filter,
                self.passes, self.edge)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Settings) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())
