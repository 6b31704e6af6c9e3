"""Schedules: who picks (γ, T_L, advance) for the next LSI² update, from what has been measured.

A :class:`Schedule` is anything with ``next_settings(history) -> Settings``. ``history`` is the
driver's record of the trials so far (a sequence of :class:`ilc.driver.IterationRecord`; record 0 is
the feedback-only trial with u_ff = 0), so ``len(history)`` is the number of the update about to be
made. Schedules see only what an operator could measure: errors, feedback and feedforward
signals, their spectra and the settings used before.

* :class:`ConstantRule` -- the same settings every iteration.
* :class:`PaperRule` -- Sec. 4's fixed rule: γ = 0.5 after the first run, then 0.25; ``filtfilt``
  twice with a boxcar of N = 60 (40..80); phase advance of 40 steps.
* :class:`AdaptiveRule` -- the heuristics at the end of Sec. 3: γ up while the error falls, down
  while it rises; T_L re-evaluated from the DFT of the latest u_fb; a cautious large T_L at first,
  shrunk once improvement stalls.
* :class:`DesignRule` -- the design procedure of Sec. 3: T_L from the DFT of u_fb⁰ (eq. (14)),
  γ from eq. (16)/(17) with G_c(jω_c') estimated from recorded trials, clipped to (0, √2].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ._util import check_choice, check_int, check_real, frozen_param, per_axis
from .design import (
    DEFAULT_MARGIN,
    estimate_G_c,
    gamma_optimal,
    omega_c_from_feedback,
    t_l_from_bandwidth,
)
from .filters import Edge, H, boxcar_t_l
from .history import IterationRecord
from .laws import FilterKind, default_passes
from .settings import Settings  # re-exported: its home is ilc.settings

__all__ = ["Settings", "Schedule", "ConstantRule", "PaperRule", "AdaptiveRule", "DesignRule"]


@runtime_checkable
class Schedule(Protocol):
    """Chooses the settings of the next update from the history so far (at least record 0)."""

    def next_settings(self, history: Sequence[IterationRecord]) -> Settings: ...


# ------------------------------------------------------------------------------------------------
# helpers shared by the rules
# ------------------------------------------------------------------------------------------------
def _latest(history: Sequence[IterationRecord]) -> IterationRecord:
    if len(history) == 0:
        raise ValueError("history is empty: a schedule needs at least the feedback-only trial (record 0)")
    return history[-1]


def _n_axes(signal: np.ndarray) -> int:
    return 1 if np.ndim(signal) == 1 else int(np.shape(signal)[1])


def _sigmas(history: Sequence[IterationRecord]) -> np.ndarray:
    """σ per iteration and axis, shape (len(history), n_axes)."""
    return np.array([np.atleast_1d(r.metrics.sigma) for r in history], dtype=float)


def _t_l_limit(n: int, dt: float) -> float:
    """Largest T_L whose eq. (4) kernel (4M+1 samples) still fits in the pass."""
    return ((n - 1) // 4) * dt


def _design_t_l(u_fb: np.ndarray, dt: float, margin: float, passes: int, fallback: float) -> np.ndarray:
    """eq. (14) from the DFT peak of ``u_fb``: T_L = x*/(margin·ω_peak), per axis (fallback if no peak)."""
    omega_c = np.atleast_1d(omega_c_from_feedback(u_fb, dt, margin=margin))
    ok = np.isfinite(omega_c) & (omega_c > 0)
    t_l = np.full(omega_c.shape, float(fallback))
    t_l[ok] = t_l_from_bandwidth(omega_c[ok], passes=passes)
    return t_l


def _trend(ratio: np.ndarray, fall_tol: float, rise_tol: float) -> np.ndarray:
    """-1 falling, +1 rising, 0 stalled, per axis, from σ_i/σ_{i-1} (NaN counts as rising)."""
    out = np.zeros(ratio.shape, dtype=int)
    out[ratio <= 1.0 - fall_tol] = -1
    out[~(ratio < 1.0 + rise_tol)] = 1  # also catches NaN
    return out


# ------------------------------------------------------------------------------------------------
# rules
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ConstantRule:
    """The same settings every iteration. gamma, t_l [s], advance [samples]: per axis."""

    gamma: float | Sequence[float]
    t_l: float | Sequence[float]
    advance: int | Sequence[int] = 0
    filter: FilterKind = "eq4"
    passes: int | None = None
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        object.__setattr__(self, "gamma", frozen_param(self.gamma, "gamma", low=0.0))
        object.__setattr__(self, "t_l", frozen_param(self.t_l, "t_l", low=0.0))
        object.__setattr__(self, "advance", frozen_param(self.advance, "advance", low=0.0, integer=True))
        Settings(self.gamma, self.t_l, self.advance, self.filter, self.passes, self.edge)  # validate the rest

    def next_settings(self, history: Sequence[IterationRecord]) -> Settings:
        n_axes = _n_axes(_latest(history).u_fb)
        return Settings(
            per_axis(self.gamma, n_axes, "gamma"),
            per_axis(self.t_l, n_axes, "t_l"),
            per_axis(self.advance, n_axes, "advance"),
            self.filter,
            self.passes,
            self.edge,
        )


@dataclass(frozen=True)
class PaperRule:
    """Sec. 4's rule: γ = ``gamma_first`` for the first update (after the feedback-only run), then
    ``gamma_later``; MATLAB ``filtfilt`` with a boxcar of ``N`` samples applied ``passes`` times;
    phase advance ``advance`` samples. All axes alike.

    N is a whole number of samples, >= 1 (the paper: "from 40 to 80 or even larger"); it becomes
    T_L = (N-1)·dt/2, which :class:`ilc.laws.LSI2` turns back into exactly N (even N included).
    """

    gamma_first: float = 0.5
    gamma_later: float = 0.25
    N: int = 60
    advance: int = 40
    passes: int = 2
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        check_real(self.gamma_first, "gamma_first", low=0.0)
        check_real(self.gamma_later, "gamma_later", low=0.0)
        check_int(self.N, "N", low=1)
        check_int(self.advance, "advance", low=0)
        check_int(self.passes, "passes", low=1)
        check_choice(self.edge, "edge", ("odd", "fitted"))

    def next_settings(self, history: Sequence[IterationRecord]) -> Settings:
        last = _latest(history)
        gamma = self.gamma_first if len(history) == 1 else self.gamma_later
        t_l = boxcar_t_l(self.N, last.dt)
        n_axes = _n_axes(last.u_fb)
        return Settings(np.full(n_axes, gamma), np.full(n_axes, t_l), np.full(n_axes, self.advance), "filtfilt",
                        self.passes, self.edge)


@dataclass(frozen=True)
class AdaptiveRule:
    """The rule-based ideas at the end of Sec. 3, per axis, from the per-axis σ of the error.

    Each pair of consecutive trials (σ_{i-1}, σ_i) is classified per axis:
    *falling* if σ_i <= (1 - ``fall_tol``)·σ_{i-1}, *rising* if σ_i >= (1 + ``rise_tol``)·σ_{i-1}
    (or not finite), *stalled* otherwise. Replaying all pairs from γ = ``gamma0`` and scale =
    ``t_l_scale0``:

    * γ: falling -> γ·``gamma_up`` (at most ``gamma_max``, default √2 of eq. (18)); rising ->
      γ·``gamma_down`` (at least ``gamma_min``); stalled -> unchanged.
    * T_L scale: stalled -> scale·``t_l_shrink`` (at least ``t_l_scale_min``); rising -> scale /
      ``t_l_shrink`` (at most ``t_l_scale0``: back towards the cautious value -- the paper blames late
      divergence on high-frequency accumulation, which a larger T_L suppresses); falling -> unchanged.
    * T_L = scale · x*/(``margin``·ω_peak) with ω_peak the DFT peak of the *latest* u_fb (eq. (14),
      re-evaluated every iteration), clipped to [``t_l_min``, ``t_l_max``] s and to the pass length
      (4M+1 <= n).

    ``advance`` (samples, per axis), ``filter`` and ``passes`` go into the settings unchanged; with
    ``passes`` > 1 eq. (14) uses the root of H^passes = √2/2 (:func:`ilc.design.lsi2_bandwidth_root`).

    The rule keeps no state: it is a function of the recorded σ's and the latest u_fb, so it can be
    resumed, replayed, or compared with another tuner on the same history.
    """

    gamma0: float = 0.25
    gamma_up: float = 1.25
    gamma_down: float = 0.5
    gamma_min: float = 0.05
    gamma_max: float = math.sqrt(2.0)
    fall_tol: float = 0.05
    rise_tol: float = 0.02
    margin: float = DEFAULT_MARGIN
    t_l_scale0: float = 2.0
    t_l_shrink: float = 0.7
    t_l_scale_min: float = 1.0
    t_l_min: float = 0.05
    t_l_max: float = 5.0
    advance: int | Sequence[int] = 0
    filter: FilterKind = "eq4"
    passes: int | None = None
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        check_real(self.gamma_min, "gamma_min", low=0.0, low_open=True)
        check_real(self.gamma_max, "gamma_max", low=self.gamma_min)
        check_real(self.gamma0, "gamma0", low=self.gamma_min, high=self.gamma_max)
        check_real(self.gamma_up, "gamma_up", low=1.0)
        check_real(self.gamma_down, "gamma_down", low=0.0, high=1.0, low_open=True)
        check_real(self.fall_tol, "fall_tol", low=0.0, high=1.0, high_open=True)
        check_real(self.rise_tol, "rise_tol", low=0.0)
        check_real(self.margin, "margin", low=1.0)
        check_real(self.t_l_scale_min, "t_l_scale_min", low=0.0, low_open=True)
        check_real(self.t_l_scale0, "t_l_scale0", low=self.t_l_scale_min)
        check_real(self.t_l_shrink, "t_l_shrink", low=0.0, high=1.0, low_open=True)
        check_real(self.t_l_min, "t_l_min", low=0.0)
        check_real(self.t_l_max, "t_l_max", low=self.t_l_min)
        object.__setattr__(self, "advance", frozen_param(self.advance, "advance", low=0.0, integer=True))
        Settings(1.0, 0.0, self.advance, self.filter, self.passes, self.edge)

    def state(self, history: Sequence[IterationRecord]) -> tuple[np.ndarray, np.ndarray]:
        """(γ, T_L scale) per axis after replaying the σ history (see the class docstring)."""
        s = _sigmas(history)
        n_axes = s.shape[1]
        gamma = np.full(n_axes, float(self.gamma0))
        scale = np.full(n_axes, float(self.t_l_scale0))
        for i in range(1, s.shape[0]):
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(s[i - 1] > 0, s[i] / s[i - 1], np.where(s[i] > 0, np.inf, 1.0))
            trend = _trend(ratio, self.fall_tol, self.rise_tol)
            gamma = np.where(trend < 0, gamma * self.gamma_up, np.where(trend > 0, gamma * self.gamma_down, gamma))
            gamma = np.clip(gamma, self.gamma_min, self.gamma_max)
            scale = np.where(trend == 0, scale * self.t_l_shrink, np.where(trend > 0, scale / self.t_l_shrink, scale))
            scale = np.clip(scale, self.t_l_scale_min, self.t_l_scale0)
        return gamma, scale

    def next_settings(self, history: Sequence[IterationRecord]) -> Settings:
        last = _latest(history)
        gamma, scale = self.state(history)
        passes = default_passes(self.filter) if self.passes is None else self.passes
        t_l = scale * _design_t_l(last.u_fb, last.dt, self.margin, passes, fallback=self.t_l_max)
        hi = min(self.t_l_max, _t_l_limit(np.shape(last.u_fb)[0], last.dt))
        t_l = np.clip(t_l, min(self.t_l_min, hi), hi)
        return Settings(gamma, t_l, per_axis(self.advance, gamma.size, "advance"), self.filter, self.passes, self.edge)


@dataclass(frozen=True)
class DesignRule:
    """The design procedure of Sec. 3, per axis.

    * T_L: from the DFT of the feedback-only trial's u_fb⁰: ω_c' = ``margin`` × its magnitude peak,
      T_L = x*/ω_c' (eq. (14)); kept for all iterations; clipped to the pass length.
    * γ: eq. (16)/(17) at ω_c', γ = cos θ/(H A) with A e^{jθ} = G_c(jω_c')·e^{jω_c'·advance·dt} (the
      phase advance is part of the learning filter) and H = H(ω_c', T_L)^passes, with G_c estimated by
      :func:`ilc.design.estimate_G_c` from the two most recent trials whose u_ff differ. Until such a
      pair exists (the first update), or where the estimate is missing or gives γ <= 0, the
      conservative ``gamma_initial`` is used. The result is clipped to (0, ``gamma_max``], default
      √2 (eq. (18)).

    ``advance`` (samples, per axis), ``filter`` and ``passes`` go into the settings unchanged;
    ``t_l_fallback`` (s) is used for an axis whose u_fb⁰ has no spectral peak (no feedback at all).
    """

    margin: float = DEFAULT_MARGIN
    gamma_initial: float = 0.25
    gamma_max: float = math.sqrt(2.0)
    advance: int | Sequence[int] = 0
    filter: FilterKind = "eq4"
    passes: int | None = None
    t_l_fallback: float = 1.0
    edge: Edge = "odd"

    def __post_init__(self) -> None:
        check_real(self.margin, "margin", low=1.0)
        check_real(self.gamma_max, "gamma_max", low=0.0, low_open=True)
        check_real(self.gamma_initial, "gamma_initial", low=0.0, high=self.gamma_max, low_open=True)
        check_real(self.t_l_fallback, "t_l_fallback", low=0.0)
        object.__setattr__(self, "advance", frozen_param(self.advance, "advance", low=0.0, integer=True))
        Settings(1.0, 0.0, self.advance, self.filter, self.passes, self.edge)

    def _passes(self) -> int:
        return default_passes(self.filter) if self.passes is None else self.passes

    def design_t_l(self, history: Sequence[IterationRecord]) -> np.ndarray:
        """T_L per axis from u_fb⁰ (eq. (14)), clipped so that the eq. (4) kernel fits in the pass."""
        first = history[0]
        t_l = _design_t_l(first.u_fb, first.dt, self.margin, self._passes(), fallback=self.t_l_fallback)
        return np.minimum(t_l, _t_l_limit(np.shape(first.u_fb)[0], first.dt))

    def omega_c(self, history: Sequence[IterationRecord]) -> np.ndarray:
        """ω_c' per axis (rad/s): ``margin`` × the DFT peak of u_fb⁰."""
        first = history[0]
        return np.atleast_1d(omega_c_from_feedback(first.u_fb, first.dt, margin=self.margin))

    def design_gamma(self, history: Sequence[IterationRecord], t_l: np.ndarray) -> np.ndarray:
        """γ per axis from eq. (17) with the latest G_c estimate (``gamma_initial`` where none)."""
        n_axes = t_l.size
        gamma = np.full(n_axes, float(self.gamma_initial))
        pair = _latest_pair(history)
        if pair is None:
            return gamma
        a, b = pair
        dt = b.dt
        est = estimate_G_c(a.u_ff, a.u_fb, b.u_ff, b.u_fb, dt)
        omega_c = self.omega_c(history)
        adv = per_axis(self.advance, n_axes, "advance")
        for j in range(n_axes):
            w = omega_c[j]
            if not (np.isfinite(w) and w > 0):
                continue
            g = est.at(w)[j] * np.exp(1j * w * adv[j] * dt)
            h = float(H(w, t_l[j])) ** self._passes()
            if not (np.isfinite(g) and abs(g) > 0 and h > 0):
                continue
            gj = float(gamma_optimal(g, h))
            if gj > 0:
                gamma[j] = min(gj, self.gamma_max)
        return gamma

    def next_settings(self, history: Sequence[IterationRecord]) -> Settings:
        _latest(history)
        t_l = self.design_t_l(history)
        gamma = self.design_gamma(history, t_l)
        return Settings(gamma, t_l, per_axis(self.advance, t_l.size, "advance"), self.filter, self.passes, self.edge)


def _latest_pair(history: Sequence[IterationRecord]) -> tuple[IterationRecord, IterationRecord] | None:
    """The most recent trial b and the latest earlier trial a whose u_ff differs from b's."""
    if len(history) < 2:
        return None
    b = history[-1]
    for a in reversed(history[:-1]):
        if not np.array_equal(a.u_ff, b.u_ff):
            return a, b
    return None
