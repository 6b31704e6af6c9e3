"""A small per-pass environment of the kind a user brings to ``odv_env.wrappers.TrialToTrial``.

Two decoupled first-order plants (y' = (u - y)/τ, discretised at dt) under PI feedback track a
smooth reference over one pass of n samples; the action is the feedforward u_ff[k] at the PI's
summing point, the input saturates at ``u_max``, the measurement is noisy. It follows the
per-pass protocol: step info carries ``u_fb``, ``error`` and ``saturated``; ``reset(options=
{"trial": i})`` replays the same pass with trial i's noise. Not a registered id: the docs page
(docs/trial_to_trial.md) walks through it, ``tests/odv_env/test_wrappers.py`` runs it, and
``odv-ilc evaluate --env docs/examples/linear_plant.py:make --tuner paper --episodes 2`` tunes it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class LinearPlantPass(gym.Env):
    """One pass of two PI-controlled first-order plants; the action is the feedforward of each step."""

    metadata = {"render_modes": []}

    def __init__(self, n: int = 200, dt: float = 0.01, tau_s: float = 0.1, noise: float = 1e-3,
                 u_max: float = 4.0) -> None:
        self.n, self.dt, self.tau_s, self.noise, self.u_max = n, dt, tau_s, noise, u_max
        self.kp, self.ki = 3.0, 2.0
        t = np.arange(n) * dt
        self.reference = np.stack([np.sin(2 * np.pi * t / (n * dt)), 0.5 * (1 - np.cos(2 * np.pi * t / (n * dt)))], 1)
        self.action_space = spaces.Box(-u_max, u_max, (2,), dtype=np.float32)
        self.observation_space = spaces.Box(-100.0, 100.0, (2,), dtype=np.float32)
        self._noise_seed = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        trial = (options or {}).get("trial", 0)
        if trial == 0:
            self._noise_seed = int(self.np_random.integers(2**31))
        self._noise = np.random.default_rng([self._noise_seed, trial]).standard_normal((self.n, 2)) * self.noise
        self._y = np.zeros(2)
        self._integral = np.zeros(2)
        self._k = 0
        return np.zeros(2, dtype=np.float32), {"noise_seed": self._noise_seed}

    def step(self, action):
        k = self._k
        error = self.reference[k] - (self._y + self._noise[k])
        self._integral += error * self.dt
        u_fb = self.kp * error + self.ki * self._integral
        u = u_fb + np.asarray(action, dtype=float)
        saturated = bool(np.any(np.abs(u) > self.u_max))
        self._y = self._y + self.dt * (np.clip(u, -self.u_max, self.u_max) - self._y) / self.tau_s
        self._k += 1
        obs = np.clip(error, -100, 100).astype(np.float32)
        return obs, -float(error @ error), self._k >= self.n, False, {"u_fb": u_fb, "error": error,
                                                                       "saturated": saturated}

    def trial_protocol(self) -> dict[str, Any]:
        return {"axes": ("a", "b"), "dt": self.dt, "sigma_max": 10.0}


def make(**kwargs: Any) -> gym.Env:
    """The trial-to-trial environment over this plant: what ``--env docs/examples/linear_plant.py:make``
    calls (keyword arguments go to ``TrialToTrial``).

    ``advance=5`` (samples, for this plant's lag) is only the default for actions that give no
    advance of their own (``learn_advance=False``). The rule tuners (``--tuner paper`` etc.) run with
    ``learn_advance=True`` and carry the paper's 40 samples in their own settings, so
    ``odv-ilc evaluate --env docs/examples/linear_plant.py:make --tuner paper`` reports
    ``"advance": [40, 40]``."""
    from odv_env.wrappers import TrialToTrial

    return TrialToTrial(LinearPlantPass(), **{"advance": 5, **kwargs})
