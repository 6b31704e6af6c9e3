"""``TrialToTrial``: ILC tuning over any per-pass environment, one inner episode per trial.

The inner environment is a *per-pass* environment: one episode is one trial of a repetitive task,
and its action at step k is the feedforward u_ff[k] at the plant's summing point. The wrapper is the
trial-to-trial environment over it: an outer step takes the next LSI² update's settings (the same
action space, observation, reward, divergence rule and info as ``ODV-ZPathILC-v0``), updates the
feedforward through ``ilc.Learner.step`` and plays one whole inner episode with it.
``ODV-ZPathILC-v0`` is this wrapper around ``ODV-ZPath-v0`` with the per-period loop replaced by
whole passes in the kernel (a test checks they give the same σ sequence).

The per-pass protocol (checked when the first trial runs; a missing piece is a ``ValueError``
that names it):

==========================  ===============================================================
inner env                   contract
==========================  ===============================================================
``action_space``            a 1-D ``Box`` of the feedforward's a axes; action = u_ff[k] /
                            ``feedforward_scale`` (per axis)
``step`` info               ``"u_fb"`` (a,): the feedback of step k; ``"error"`` (a,): the
                            measured tracking error of step k; optional ``"saturated"``
                            (bool): an actuator limit was met at step k (the learning mask)
episode end                 terminated or truncated after the trial's n steps; every trial has
                            trial 0's length (one that ends early counts as diverged)
``reset(options=...)``      ``{"trial": i}``: trial i of the same task (the same plant and
                            reference; its own noise); the wrapper's own ``reset`` options
                            reach the inner reset of trial 0
``trial_protocol()``        optional, on ``env.unwrapped``: a dict with any of ``axes`` (info
                            names), ``info_scale``, ``sigma_max`` (σ's observation bound per
                            axis), ``max_abs_error`` (divergence limit per axis), ``dt`` (s),
                            ``feedforward_scale``; the wrapper's keyword arguments override it
``feedforward_bounds()``    optional, on ``env.unwrapped``, after reset: the ``ilc.Bounds`` (or
                            projector) the constrained update keeps u_ff in; the inner action
                            space's range always applies too
==========================  ===============================================================

With ``update="paper"`` the memory is not constrained except to what the inner action space can
express (an environment cannot be handed an action outside its space).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import ilc

from .envs.trial_to_trial import (ADVANCE_RANGE, DIVERGENCE_FACTOR, FILTER, GAMMA_RANGE, HIGH_FREQUENCY_HZ,
                                  ITERATIONS, PAPER_ADVANCE, T_L_RANGE_S, UPDATES, TrialToTrialCore)

__all__ = ["TrialToTrial", "PROTOCOL_KEYS"]

PROTOCOL_KEYS = ("axes", "info_scale", "sigma_max", "max_abs_error", "dt", "feedforward_scale")
"""What an inner environment's ``trial_protocol()`` may say about its passes."""
_DEFAULTS: dict[str, Any] = {"info_scale": 1.0, "sigma_max": 1e3, "max_abs_error": math.inf, "dt": 0.01,
                             "feedforward_scale": 1.0}


class TrialToTrial(TrialToTrialCore, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Trial-to-trial ILC tuning over a per-pass environment ``env`` (see the module docstring)."""

    def __init__(self, env: gym.Env, *, iterations: int = ITERATIONS, per_axis: bool = False,
                 learn_advance: bool = False, advance: int = PAPER_ADVANCE, filter: str = FILTER,
                 passes: int | None = None, gamma_range: tuple[float, float] = GAMMA_RANGE,
                 t_l_range: tuple[float, float] = T_L_RANGE_S, advance_range: tuple[int, int] = ADVANCE_RANGE,
                 high_frequency_hz: float = HIGH_FREQUENCY_HZ, divergence_factor: float = DIVERGENCE_FACTOR,
                 update: str = UPDATES[0], constraint: ilc.Bounds | Callable[[np.ndarray], np.ndarray] | None = None,
                 axes: Sequence[str] | None = None, info_scale: float | Sequence[float] | None = None,
                 sigma_max: float | Sequence[float] | None = None,
                 max_abs_error: float | Sequence[float] | None = None, dt: float | None = None,
                 feedforward_scale: float | Sequence[float] | None = None) -> None:
        # recorded so that gymnasium can rebuild the wrapper from the env's spec (check_env, make)
        gym.utils.RecordConstructorArgs.__init__(
            self, iterations=iterations, per_axis=per_axis, learn_advance=learn_advance, advance=advance,
            filter=filter, passes=passes, gamma_range=gamma_range, t_l_range=t_l_range, advance_range=advance_range,
            high_frequency_hz=high_frequency_hz, divergence_factor=divergence_factor, update=update,
            constraint=constraint, axes=axes, info_scale=info_scale, sigma_max=sigma_max,
            max_abs_error=max_abs_error, dt=dt, feedforward_scale=feedforward_scale)
        gym.Wrapper.__init__(self, env)
        inner = env.action_space
        if not (isinstance(inner, spaces.Box) and len(inner.shape) == 1 and np.all(np.isfinite(inner.low))
                and np.all(np.isfinite(inner.high))):
            raise ValueError(f"TrialToTrial needs an inner action space that is a bounded 1-D Box (the feedforward "
                             f"of each step), got {inner!r}")
        n_axes = inner.shape[0]
        given = {"axes": axes, "info_scale": info_scale, "sigma_max": sigma_max, "max_abs_error": max_abs_error,
                 "dt": dt, "feedforward_scale": feedforward_scale}
        protocol = self._inner_protocol()
        settings = {k: given[k] if given[k] is not None else protocol.get(k, _DEFAULTS.get(k)) for k in PROTOCOL_KEYS}
        if settings["axes"] is None:
            settings["axes"] = tuple(str(j) for j in range(n_axes))
        if len(settings["axes"]) != n_axes:
            raise ValueError(f"axes {settings['axes']!r} name {len(settings['axes'])} axes but the inner action "
                             f"space has {n_axes}")
        scale = np.broadcast_to(np.asarray(settings["feedforward_scale"], dtype=float), (n_axes,)).copy()
        if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
            raise ValueError(f"feedforward_scale must be finite and > 0 per axis, got {settings['feedforward_scale']!r}")
        self._scale = scale
        self._action_box = ilc.Bounds(tuple((inner.low.astype(float) * scale).tolist()),
                                      tuple((inner.high.astype(float) * scale).tolist()))
        self._constraint = constraint
        self._init_core(axes=settings["axes"], info_scale=settings["info_scale"], sigma_max=settings["sigma_max"],
                        max_abs_error=settings["max_abs_error"], dt=float(settings["dt"]), iterations=iterations,
                        per_axis=per_axis, learn_advance=learn_advance, advance=advance, filter=filter,
                        passes=passes, gamma_range=gamma_range, t_l_range=t_l_range, advance_range=advance_range,
                        high_frequency_hz=high_frequency_hz, divergence_factor=divergence_factor, update=update)
        self._trials_run = 0
        self._n_expected: int | None = None

    @property
    def unwrapped(self) -> TrialToTrial:
        """Itself: a trial-to-trial environment is a new MDP (a step is a trial), not a view of the
        per-pass one, and tuners reach its ``settings_to_action`` and ``history`` through
        ``env.unwrapped`` as on ``ODV-ZPathILC-v0``. The per-pass environment is ``self.env``."""
        return self

    @property
    def _np_random(self) -> np.random.Generator | None:
        """The per-pass environment's generator: every random number of an episode is drawn there
        (the wrapper's ``reset(seed=...)`` seeds it through trial 0's inner reset)."""
        return self.env.unwrapped._np_random

    def _inner_protocol(self) -> dict[str, Any]:
        method = getattr(self.env.unwrapped, "trial_protocol", None)
        if method is None:
            return {}
        protocol = dict(method())
        unknown = set(protocol) - set(PROTOCOL_KEYS)
        if unknown:
            raise ValueError(f"{type(self.env.unwrapped).__name__}.trial_protocol() has unknown keys "
                             f"{sorted(unknown)}; the protocol knows {PROTOCOL_KEYS}")
        return protocol

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        self._trials_run = 0
        self._n_expected = None
        self._reset_options = dict(options or {})
        first = self._play(None, seed)  # trial 0 with u_ff = 0: it also tells n
        n = first[0].shape[0]
        self._n_expected = n
        cached = [first]

        def trial(u_ff: np.ndarray) -> tuple[np.ndarray, ...]:
            if cached:  # iteration 0 has been played already (to learn n): hand its result over once
                return cached.pop()
            return self._play(u_ff, None)

        return self._core_reset(trial, n, self._learner_for_episode(), dict(self._first_info))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        return self._core_step(action)

    # ------------------------------------------------------------------ the trials

    def _learner_for_episode(self) -> ilc.Learner:
        box = self._action_box
        if self.update == "paper":
            return self._make_learner(None, paper_constraint=box)
        bounds = self._constraint
        if bounds is None:
            method = getattr(self.env.unwrapped, "feedforward_bounds", None)
            bounds = method() if method is not None else None
        return self._make_learner(_within(bounds, box))

    def _play(self, u_ff: np.ndarray | None, seed: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Play one inner episode (trial ``self._trials_run``) with feedforward ``u_ff`` (None: zero)."""
        i = self._trials_run
        options = {**self._reset_options, "trial": 0} if i == 0 else {"trial": i}
        _, info = self.env.reset(seed=seed, options=options)
        if i == 0:
            self._first_info = {k: info[k] for k in ("noise_seed", "scenario") if k in info}
        self._trials_run += 1
        n_axes = self.n_axes
        actions = None if u_ff is None else np.asarray(u_ff, dtype=float) / self._scale
        zero = np.zeros(n_axes)
        limit = self._n_expected
        errors, feedback, saturated = [], [], []
        k = 0
        while True:
            if limit is not None and k >= limit:
                raise ValueError(f"TrialToTrial: trial {i} of {type(self.env.unwrapped).__name__} ran longer than "
                                 f"trial 0's {limit} steps; every trial of a task must have the same length")
            a = zero if actions is None else actions[k]
            _, _, terminated, truncated, info = self.env.step(a)
            if k == 0:
                _check_step_info(info, n_axes, self.env)
            errors.append(info["error"])
            feedback.append(info["u_fb"])
            saturated.append(bool(info.get("saturated", False)))
            k += 1
            if terminated or truncated:
                break
        error, u_fb = np.asarray(errors, dtype=float), np.asarray(feedback, dtype=float)
        sat = np.asarray(saturated)
        if limit is not None and k < limit:  # ended early: the pass was lost, which the divergence rule sees
            pad = np.full((limit - k, n_axes), np.nan)
            error, u_fb = np.concatenate([error, pad]), np.concatenate([u_fb, pad])
            sat = np.concatenate([sat, np.zeros(limit - k, dtype=bool)])
        return error, u_fb, sat


def _check_step_info(info: dict[str, Any], n_axes: int, env: gym.Env) -> None:
    name = type(env.unwrapped).__name__
    for key in ("u_fb", "error"):
        if key not in info:
            raise ValueError(f"TrialToTrial: {name}.step's info has no {key!r}; the per-pass protocol needs the "
                             f"feedback 'u_fb' and the measured 'error' of every step (see odv_env.wrappers)")
        if np.shape(info[key]) != (n_axes,):
            raise ValueError(f"TrialToTrial: {name}.step's info[{key!r}] has shape {np.shape(info[key])}, the "
                             f"feedforward has {n_axes} axes; give one value per axis")


def _within(constraint: ilc.Bounds | Callable[[np.ndarray], np.ndarray] | None,
            box: ilc.Bounds) -> ilc.Bounds | Callable[[np.ndarray], np.ndarray]:
    """``constraint`` intersected with the action box (a box stays a box; a projector is followed by it)."""
    if constraint is None:
        return box
    if isinstance(constraint, ilc.Bounds):
        lo = np.maximum(np.asarray(constraint.lower, dtype=float), np.asarray(box.lower, dtype=float))
        hi = np.minimum(np.asarray(constraint.upper, dtype=float), np.asarray(box.upper, dtype=float))
        return ilc.Bounds(tuple(lo.tolist()), tuple(np.maximum(hi, lo).tolist()))
    return lambda u: box(constraint(u))
