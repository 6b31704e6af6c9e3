"""Pose-sensor noise models: what is added to the true pose before the outer loop sees it.

Two models, chosen per scenario by ``SensorParams.model``:

``"white"``
    Independent Gaussian noise every control period, standard deviations ``position_noise_m``
    (x and y) and ``orientation_noise_rad``.
``"gauss-markov"``
    The white noise above plus a first-order Gauss-Markov error per axis, the discrete
    exponentially correlated process ``m_k = phi m_{k-1} + sigma_m sqrt(1 - phi^2) w_k`` with
    ``phi = exp(-dt / markov_time_constant_s)``, started stationary (``m_0 = sigma_m w_0``), so its
    standard deviation is ``sigma_m`` at every sample and its autocorrelation ``phi^|lag|``: the slowly
    wandering error of a GPS fix or of odometry drift corrections. Unlike white noise, part of it
    looks like a repeatable error within one pass, but it is drawn anew every pass, so what an ILC
    learns from it is wrong the next time.

Both draw from ``numpy.random.default_rng(seed)``: first the white (n, 3) block (so the white model
gives exactly the numbers it always gave for a seed), then, for the Gauss-Markov model, a second
(n, 3) block for the correlated part. Same seed, same numbers.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

from .params import SensorParams

__all__ = ["draw_noise", "gauss_markov"]


@njit(cache=True, nogil=True)  # nogil: simulate_batch draws the passes' noise on all cores
def _gauss_markov_inplace(w: np.ndarray, phi: float, sigma: np.ndarray) -> None:
    """Turn standard normals w (n, 3) into the stationary Gauss-Markov process, in place."""
    n = w.shape[0]
    gain = math.sqrt(max(1.0 - phi * phi, 0.0))
    for j in range(w.shape[1]):
        previous = sigma[j] * w[0, j]
        w[0, j] = previous
        for k in range(1, n):
            previous = phi * previous + sigma[j] * gain * w[k, j]
            w[k, j] = previous


def gauss_markov(standard_normals: np.ndarray, dt: float, time_constant_s: float,
                 sigma: Sequence[float]) -> np.ndarray:
    """The first-order Gauss-Markov process driven by ``standard_normals`` (n, 3) (a new array).

    ``sigma`` (3,) are the stationary standard deviations per axis, ``dt`` the sample period [s].
    """
    if not (dt > 0 and time_constant_s > 0):
        raise ValueError(f"dt and time_constant_s must be > 0 (s), got {dt!r} and {time_constant_s!r}")
    w = np.array(standard_normals, dtype=np.float64, copy=True)
    _gauss_markov_inplace(w, math.exp(-dt / time_constant_s), np.asarray(sigma, dtype=np.float64))
    return w


@njit(cache=True, nogil=True)
def _draw_inplace(rng: np.random.Generator, out: np.ndarray, scale: np.ndarray, markov: bool, phi: float,
                  sigma: np.ndarray) -> None:
    """``draw_noise``'s numbers into ``out`` (n, 3): numba's Generator draws NumPy's stream, number
    for number, at half the cost of ``standard_normal(out=...)`` and the products after it (without
    the generator's lock: ``draw_noise`` makes its own from the seed)."""
    n = out.shape[0]
    for k in range(n):
        for j in range(3):
            out[k, j] = rng.standard_normal() * scale[j]
    if markov:
        correlated = np.empty((n, 3))
        for k in range(n):
            for j in range(3):
                correlated[k, j] = rng.standard_normal()
        _gauss_markov_inplace(correlated, phi, sigma)
        for k in range(n):
            for j in range(3):
                out[k, j] += correlated[k, j]


def draw_noise(sensor: SensorParams, n: int, dt: float, seed: int | Sequence[int] | None,
               out: np.ndarray | None = None) -> np.ndarray:
    """The pass's measurement noise (n, 3) in m, m, rad, drawn from ``default_rng(seed)``: the white
    block ``standard_normal((n, 3)) * (σ_x, σ_y, σ_θ)``, then, for the Gauss-Markov model, a second
    block turned into the correlated part (``gauss_markov``) and added."""
    out = np.empty((n, 3)) if out is None else out
    if not (isinstance(out, np.ndarray) and out.shape == (n, 3) and out.dtype == np.float64
            and out.flags.c_contiguous and out.flags.writeable):
        raise ValueError(f"out must be a writeable, C-contiguous float64 array of shape {(n, 3)}, got {out!r:.80}")
    markov = sensor.model == "gauss-markov"
    phi = math.exp(-dt / sensor.markov_time_constant_s) if markov else 0.0
    scale = np.array([sensor.position_noise_m, sensor.position_noise_m, sensor.orientation_noise_rad], dtype=np.float64)
    sigma = np.array([sensor.markov_position_m, sensor.markov_position_m, sensor.markov_orientation_rad],
                     dtype=np.float64)
    _draw_inplace(np.random.default_rng(seed), out, scale, markov, phi, sigma)
    return out
