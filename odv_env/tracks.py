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

The step and reset infos are the inner env's plus ``track_iterations`` (K), ``shift`` (the event's
fields, only in an episode that has one) and, after a step, ``rho``.

``gymnasium.make("odv_env.tracks:ODV-ZPathILCTrack-v0", **kwargs)`` works in a fresh process, and
``gymnasium.make_vec(..., num_envs=N, vectorization_mode="vector_entry_point")`` gives the native
vector env (:func:`make_track_vector`: the passes of all N in one batched kernel call, as for
``ODV-ZPathILC-v0``), sub-environment i equal to the single env seeded s + i.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from .envs import TRACK_ENV_ID  # noqa: F401  (registered there with the other ids; imported from here)
from .scenarios import apply_shift
from .splits import ShiftEvent, shift_event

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


class TrackEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A track episode on ``ODV-ZPathILC-v0`` (see the module docstring)."""

    def __init__(self, env: gym.Env, iterations: int | None = None, horizon: tuple[int, int] | None = None,
                 shift: ShiftEvent | None = None, shift_probability: float = 0.0, shift_magnitudes: str = "in",
                 centre: tuple[float, float] | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(  # so that gym.make(env.spec) makes it again
            self, iterations=iterations, horizon=horizon, shift=shift, shift_probability=shift_probability,
            shift_magnitudes=shift_magnitudes, centre=centre)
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

    # reset and step are the inner env's with what the track adds before (`_reseed`, `_centred`,
    # `_apply_shift`) and after (`_begin`, `_end`) them. The same pieces serve the split reset and
    # step below, which a batched environment (`make_track_vector`) calls around one kernel call
    # for all its sub-environments' passes: the same functions, so the same numbers.

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        self._reseed(seed)
        return self._begin(*self.env.reset(seed=seed, options=options))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        inner_action = self._centred(action)  # checked before anything changes
        self._apply_shift()
        obs, _, terminated, _, info = self.env.step(inner_action)
        return self._end(obs, terminated, info)

    def _reseed(self, seed: int | None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), 0x7AC])

    def _begin(self, obs: np.ndarray, info: dict[str, Any]) -> tuple[np.ndarray, dict]:
        """The inner reset gave (obs, info): draw the episode's K and shift event."""
        lo, hi = self.horizon
        self.k = lo if lo == hi else int(self._rng.integers(lo, hi + 1))
        self.shift = self.fixed_shift
        if self.shift is None and self.shift_probability and self._rng.random() < self.shift_probability:
            self.shift = shift_event(self._rng, self.k, self.shift_magnitudes)
        self._i, self._rho = 0, 1.0
        self._sigma0 = np.asarray(list(info["sigma"].values()), dtype=float)
        return self._extend(obs), {**info, **self._track_info()}

    def _track_info(self) -> dict[str, Any]:
        """The track's info entries: K, and the shift event only in an episode that has one (a key
        present in some sub-environments' infos and not others is Gymnasium's vector convention;
        None in some and a dict in others is not)."""
        return {"track_iterations": self.k, **({} if self.shift is None else {"shift": self.shift.as_dict()})}

    def _apply_shift(self) -> None:
        """Before the shift event's pass: the running trial gets the changed vehicle."""
        if self.shift is not None and self._i + 1 == self.shift.at_pass:
            base = self.env.unwrapped
            trial = getattr(base, "_trial", None)
            if trial is None or not hasattr(trial, "config"):
                raise RuntimeError("the shift track needs ODV-ZPathILC-v0's running trial (env.unwrapped._trial)")
            trial.config = apply_shift(base.scenario.config, self.shift)

    def _centred(self, action: Any) -> Any:
        """The inner env's action for a track action (the centred map, when there is one), the
        action checked first as the inner env checks its own (shape, finite, in [-1, 1]): before
        the shift event changes the vehicle, and before the map, which would otherwise broadcast a
        wrong shape, clip a value outside the space and name a NaN by the mapped action."""
        a = self.env.unwrapped._check_action(action)
        if self._c is None:
            return action  # as given: the inner env takes it as it always did
        return np.where(a >= 0, self._c + a * (1.0 - self._c), self._c + a * (1.0 + self._c)).astype(np.float32)

    def _end(self, obs: np.ndarray, terminated: bool, info: dict[str, Any]) -> tuple[np.ndarray, float, bool, bool, dict]:
        """The inner step gave (obs, terminated, info): the track's reward, budget and observation."""
        self._i += 1
        if terminated:
            rho = DIVERGED_RATIO
        else:
            sigma = np.asarray(list(info["sigma"].values()), dtype=float)
            rho = float(np.mean(sigma / self._sigma0))
        reward, self._rho = self._rho - rho, rho
        truncated = not terminated and self._i >= self.k
        return self._extend(obs), float(reward), bool(terminated), truncated, {**info, **self._track_info(), "rho": rho}

    # the split reset and step of ``ZPathILCEnv`` (see there), for ``ZPathILCVectorEnv``

    def _reset_prepare(self, seed: int | None, options: dict[str, Any] | None) -> np.ndarray:
        self._reseed(seed)
        return self.env.unwrapped._reset_prepare(seed, options)

    def _reset_finish(self, u_ff: np.ndarray, outputs: tuple[np.ndarray, ...],
                      features: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        return self._begin(*self.env.unwrapped._reset_finish(u_ff, outputs, features))

    def _check_action(self, action: Any) -> np.ndarray:
        # the track's action space is the inner env's, and the centred map takes it onto itself:
        # checking the action given is checking the mapped one (``_centred`` checks the same first)
        return self.env.unwrapped._check_action(action)

    def _step_settings(self, action: Any) -> Any:
        return self.env.unwrapped._step_settings(self._centred(action))

    def _step_feedforward(self, settings: Any, u_ff: np.ndarray | None = None) -> np.ndarray | None:
        self._apply_shift()  # every action of the batch is checked by now, and the pass is next
        return self.env.unwrapped._step_feedforward(settings, u_ff)

    def _step_finish(self, settings: Any, u_ff: np.ndarray | None, outputs: tuple[np.ndarray, ...] | None,
                     features: np.ndarray | None = None) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, _, terminated, _, info = self.env.unwrapped._step_finish(settings, u_ff, outputs, features)
        return self._end(obs, terminated, info)


def _inner_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    if "iterations" in env_kwargs:
        raise ValueError("the inner env's iterations are K_MAX; give the track's K as iterations=")
    return {"iterations": K_MAX, **env_kwargs}


def _track_env(inner: gym.Env, iterations: int | None, horizon: tuple[int, int] | None,
               shift: ShiftEvent | dict | None, shift_probability: float, shift_magnitudes: str,
               centre: tuple[float, float] | None) -> TrackEnv:
    if isinstance(shift, dict):
        shift = ShiftEvent(**shift)
    return TrackEnv(inner, iterations, None if horizon is None else tuple(horizon), shift, shift_probability,
                    shift_magnitudes, None if centre is None else tuple(centre))


def make_track_env(iterations: int | None = None, horizon: tuple[int, int] | None = None,
                   shift: ShiftEvent | dict | None = None, shift_probability: float = 0.0,
                   shift_magnitudes: str = "in", centre: tuple[float, float] | None = None, **env_kwargs: Any
                   ) -> TrackEnv:
    """``ODV-ZPathILC-v0`` (``env_kwargs``, iterations K_MAX) in a :class:`TrackEnv`."""
    return _track_env(gym.make("ODV-ZPathILC-v0", **_inner_kwargs(env_kwargs)), iterations, horizon, shift,
                      shift_probability, shift_magnitudes, centre)


def _bare_track_env(track: dict[str, Any], inner: dict[str, Any]) -> TrackEnv:
    from .envs.zpath_ilc import ZPathILCEnv

    return _track_env(ZPathILCEnv(**inner), **track)


def make_track_vector(num_envs: int = 1, num_threads: int | None = None, workers: int = 1,
                      iterations: int | None = None, horizon: tuple[int, int] | None = None,
                      shift: ShiftEvent | dict | None = None, shift_probability: float = 0.0,
                      shift_magnitudes: str = "in", centre: tuple[float, float] | None = None,
                      **env_kwargs: Any) -> gym.vector.VectorEnv:
    """The ``vector_entry_point`` of ``ODV-ZPathILCTrack-v0``: N track envs whose passes run in one
    batched kernel call, as ``ODV-ZPathILC-v0``'s (``num_threads``, ``workers`` as there); each
    sub-environment is a :class:`TrackEnv` over a bare ``ZPathILCEnv``, and sub-environment i,
    reset with seed s + i, gives what ``gymnasium.make(TRACK_ENV_ID)`` gives reset with that seed."""
    from .envs.vector import ilc_vector_env

    track = dict(iterations=iterations, horizon=horizon, shift=shift, shift_probability=shift_probability,
                 shift_magnitudes=shift_magnitudes, centre=centre)
    return ilc_vector_env(functools.partial(_bare_track_env, track, _inner_kwargs(env_kwargs)), num_envs,
                          num_threads, workers)


def final_ratio(rho_curve: np.ndarray) -> float:
    """The final-σ score of a ρ curve (``DIVERGED_RATIO`` where it diverged)."""
    value = float(rho_curve[-1])
    return value if math.isfinite(value) else DIVERGED_RATIO

