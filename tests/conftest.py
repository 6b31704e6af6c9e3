"""Shared test helpers.

``linear_loop`` (fixture) is a linear test loop for the ILC tests: plant G(s) = 1/(s(τs+1)) (an
integrator with a unity-gain lag, what the paper's outer loop sees), zero-order-hold discretised,
under a discrete PI controller. ``loop(u_ff, y_d) -> (error, u_fb)`` simulates one trial from rest
with ``scipy.signal.lfilter``; ``loop.G_c(omega)`` is the exact closed-loop response C G/(1 + C G) at
e^{jω dt} of the same discrete loop, so the ILC theory (eq. (6)-(11)) can be checked against
simulation without model mismatch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest
import scipy.signal


def _padd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Add two polynomials in z^-1 (coefficient 0 first)."""
    out = np.zeros(max(a.size, b.size))
    out[: a.size] += a
    out[: b.size] += b
    return out


@dataclass
class LinearLoop:
    """``loop(u_ff, y_d) -> (error, u_fb)``: one trial from rest; ``G_c``/``G`` its exact responses."""

    dt: float = 0.01
    tau: float = 0.2
    kp: float = 2.0
    ki: float = 1.0
    b_g: np.ndarray = field(init=False, repr=False)
    a_g: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        num, den, _ = scipy.signal.cont2discrete(([1.0], [self.tau, 1.0, 0.0]), self.dt, method="zoh")
        # numerator and denominator of equal length in descending powers of z = coefficients of z^-k
        self.b_g = np.atleast_1d(np.squeeze(num))
        self.a_g = np.atleast_1d(np.squeeze(den))
        assert self.b_g.size == self.a_g.size and abs(self.b_g[0]) < 1e-12  # strictly proper: no algebraic loop
        # PI, backward rectangle integral: C(z) = kp + ki·dt/(1 - z^-1)
        self.b_c = np.array([self.kp + self.ki * self.dt, -self.kp])
        self.a_c = np.array([1.0, -1.0])
        self.den = _padd(np.convolve(self.a_c, self.a_g), np.convolve(self.b_c, self.b_g))
        self.gc_num = np.convolve(self.b_c, self.b_g)  # y_d -> y and u_ff -> -u_fb
        self.gs_num = np.convolve(self.a_c, self.b_g)  # u_ff -> y: G/(1 + C G)

    def G_c(self, omega: np.ndarray) -> np.ndarray:
        _, h = scipy.signal.freqz(self.gc_num, self.den, worN=np.asarray(omega, float) * self.dt)
        return h

    def G(self, omega: np.ndarray) -> np.ndarray:
        _, h = scipy.signal.freqz(self.b_g, self.a_g, worN=np.asarray(omega, float) * self.dt)
        return h

    def __call__(self, u_ff: np.ndarray, y_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = scipy.signal.lfilter(self.gs_num, self.den, u_ff, axis=0) + scipy.signal.lfilter(
            self.gc_num, self.den, y_d, axis=0
        )
        e = y_d - y
        u_fb = scipy.signal.lfilter(self.b_c, self.a_c, e, axis=0)
        return e, u_fb

    @staticmethod
    def z_like_reference(t: np.ndarray) -> np.ndarray:
        """A Z-path-like reference on time ``t`` [s]: ramps of slope +1, -1, +1 over 0-10, 10-20, 20+ s."""
        return np.cumsum(np.where(t < 10, 1.0, np.where(t < 20, -1.0, 1.0))) * (t[1] - t[0])


@pytest.fixture
def linear_loop() -> LinearLoop:
    """A fresh :class:`LinearLoop` with the default plant and PI."""
    return LinearLoop()
