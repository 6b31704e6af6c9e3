"""Benchmark tracks and the track environment ``ODV-ZPathILCTrack-v0`` (benchmark protocol v2).

A *track* fixes what an episode is: its budget K of learning updates, whether the vehicle or the
sensor changes within it (a :class:`odv_env.splits.ShiftEvent`, not observed) and the split its
test episodes come from:

=========  ===  =====================================  ==========================================
track      K    within the episode                     test episodes
=========  ===  =====================================  ==========================================
short      10   nothing changes                        ``test`` (interp and extrap groups)
long       50   nothing changes                        ``test``
shift      20   one shift at a pass in the middle       ``test``, shift magnitudes beyond train's
                half (payload, friction, noise level
                or noise model)
stress     10   nothing changes                        ``stress`` (beyond every training range)
=========  ===  =====================================  ==========================================

:class:`TrackEnv` wraps ``ODV-ZPathILC-v0`` (built with ``iterations = K_MAX``, so its observation
keeps one scale whatever the track) and

* ends the episode after K updates (K fixed, or drawn per episode from ``horizon``: training
  randomises it so one policy serves every K), and appends [K, K - i] to the observation (27
  entries): a tuner may know its budget, as an operator does;
* applies the episode's shift event (fixed, or drawn with ``shift_probability`` in training) by
  giving the running trial the changed vehicle before the event's pass;
* optionally centres the action map (``centre=(γ, T_L)``): action 0 then means those settings on
  every axis (the paper's advance), -1 and +1 still the ends of the ranges (piecewise affine per
  entry), so a policy starts from a sensible constant and learns departures from it;
* pays the reward the benchmark scores: with ρ_i = mean_axes σ_i/σ_0 (ρ_0 = 1) and ρ_i =
  ``DIVERGED_RATIO`` from a divergent pass on, the step reward is ρ_{i-1} - ρ_i, so the undiscounted
  return is 1 - ρ_K: exactly one minus the benchmark's final-σ score. Train with discount 1.

``gymnasium.make("odv_env.tracks:ODV-ZPathILCTrack-v0", **kwargs)`` works in a fresh process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register, registry

from .scenarios import apply_shift
from .splits import ShiftEvent, shift_event

TRACK_ENV_ID = "ODV-ZPathILCTrack-v0"
K_MAX = 60
"""The inner environment's iteration budget (the largest K a track episode may have)."""
DIVERGED_RATIO = 5.0
"""ρ of a diverged episode from its divergent pass on: the divergence threshold on σ (5 σ_0)."""
TRACK_KWARGS = ("iterations", "horizon", "shift", "shift_probability", "shift_magnitudes", "centre")
"""Keyword arguments of :func:`make_track_env` that belong to the wrapper (the rest: the inner env's)."""


@dataclass(frozen=True)
class Track:
    """A benchmark track: ``iterations`` K per episode, a shift event per episode or not, and the
    split of its test episodes (``test`` or ``stress``)."""

    name: str
    iterations: int
    shift: bool
    test_split: str


TRACKS: dict[str, Track] = {
    "short": Track("short", 10, False, "test"),
    "long": Track("long", 50, False, "test"),
    "shift": Track("shift", 20, True, "test"),
    "stress": Track("stress", 10, False, "stress"),
}


class TrackEnv(gym.Wrapper):
    """A track episode on ``ODV-ZPathILC-v0`` (see the module docstring)."""

    def __init__(self, env: gym.Env, iterations: int | None = None, horizon: tuple[int, int] | None = None,
                 shift: ShiftEvent | None = None, shift_probability: float = 0.0, shift_magnitudes: str = "in",
                 centre: tuple[float, float] | None = None) -> None:
        super().__init__(env)
        base = self.env.unwrapped
        self.centre = None if centre is None else tuple(float(v) for v in centre)
        self._c = (None if centre is None else
                   np.clip(base.settings_to_action(centre[0], centre[1], base.advance), -1.0, 1.0).astype(np.float64))
        if (iterations is None) == (horizon is None):
            raise ValueError("give a track episode either iterations=K or horizon=(K_lo, K_hi), not both or neither")
        inner_k = int(self.env.unwrapped.iterations)
        lo, hi = (iterations, iterations) if horizon is None else (int(horizon[0]), int(horizon[1]))
        if not 1 <= lo <= hi <= inner_k:
            raise ValueError(f"track K must be in [1, {inner_k}] (the inner env's iterations), got {lo}..{hi}")
        if not 0.0 <= shift_probability <= 1.0 or (shift is not None and shift_probability):
            raise ValueError("shift_probability must be in [0, 1], and 0 with a fixed shift event")
        self.horizon = (lo, hi)
        self.fixed_shift, self.shift_probability, self.shift_magnitudes = shift, float(shift_probability), shift_magnitudes
        inner = env.observation_space
        self.observation_space = gym.spaces.Box(np.concatenate([inner.low, [0.0, 0.0]]).astype(np.float32),
                                                np.concatenate([inner.high, [inner_k, inner_k]]).astype(np.float32),
                                                dtype=np.float32)
        self._rng = np.random.default_rng()
        self.k = lo
        self.shift: ShiftEvent | None = None
        self._i, self._rho, self._sigma0 = 0, 1.0, None

    def _extend(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, [self.k, self.k - self._i]]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), 0x7AC])
        obs, info = self.env.reset(seed=seed, options=options)
        lo, hi = self.horizon
        self.k = lo if lo == hi else int(self._rng.integers(lo, hi + 1))
        self.shift = self.fixed_shift
        if self.shift is None and self.shift_probability and self._rng.random() < self.shift_probability:
            self.shift = shift_event(self._rng, self.k, self.shift_magnitudes)
        self._i, self._rho = 0, 1.0
        self._sigma0 = np.asarray(list(info["sigma"].values()), dtype=float)
        return self._extend(obs), {**info, "track_iterations": self.k, "shift": self._shift_info()}

    def _shift_info(self) -> dict[str, Any] | None:
        return None if self.shift is None else self.shift.as_dict()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.shift is not None and self._i + 1 == self.shift.at_pass:
            base = self.env.unwrapped
            trial = getattr(base, "_trial", None)
            if trial is None or not hasattr(trial, "config"):
                raise RuntimeError("the shift track needs ODV-ZPathILC-v0's running trial (env.unwrapped._trial)")
            trial.config = apply_shift(base.scenario.config, self.shift)
        if self._c is not None:
            a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            action = np.where(a >= 0, self._c + a * (1.0 - self._c), self._c + a * (1.0 + self._c)).astype(np.float32)
        obs, _, terminated, _, info = self.env.step(action)
        self._i += 1
        if terminated:
            rho = DIVERGED_RATIO
        else:
            sigma = np.asarray(list(info["sigma"].values()), dtype=float)
            rho = float(np.mean(sigma / self._sigma0))
        reward, self._rho = self._rho - rho, rho
        truncated = not terminated and self._i >= self.k
        return self._extend(obs), float(reward), bool(terminated), truncated, {
            **info, "track_iterations": self.k, "shift": self._shift_info(), "rho": rho}


def make_track_env(iterations: int | None = None, horizon: tuple[int, int] | None = None,
                   shift: ShiftEvent | dict | None = None, shift_probability: float = 0.0,
                   shift_magnitudes: str = "in", centre: tuple[float, float] | None = None, **env_kwargs: Any
                   ) -> TrackEnv:
    """``ODV-ZPathILC-v0`` (``env_kwargs``, iterations K_MAX) in a :class:`TrackEnv`."""
    if isinstance(shift, dict):
        shift = ShiftEvent(**shift)
    if "iterations" in env_kwargs:
        raise ValueError("the inner env's iterations are K_MAX; give the track's K as iterations=")
    inner = gym.make("ODV-ZPathILC-v0", iterations=K_MAX, **env_kwargs)
    return TrackEnv(inner, iterations, None if horizon is None else tuple(horizon), shift, shift_probability,
                    shift_magnitudes, None if centre is None else tuple(centre))


def final_ratio(rho_curve: np.ndarray) -> float:
    """The final-σ score of a ρ curve (``DIVERGED_RATIO`` where it diverged)."""
    value = float(rho_curve[-1])
    return value if math.isfinite(value) else DIVERGED_RATIO


if TRACK_ENV_ID not in registry:
    register(id=TRACK_ENV_ID, entry_point="odv_env.tracks:make_track_env")
