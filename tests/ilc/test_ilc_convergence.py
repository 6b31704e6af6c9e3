"""Eq. (10)-(11) on a linear loop: the simulated ILC's frequency components follow the predicted
per-frequency contraction [1 - γ H G_c(jω)]^i.

Set-up: plant G(s) = 1/(s(τs+1)), ZOH at dt = 0.01 s, under a discrete PI (see tests/conftest.py);
2^14 samples (164 s). The signals are Hann-windowed cosines placed on DFT bins, so they start and
end at rest (the loop's start-up and cut-off transients are tiny) and each cosine occupies three
bins whose response is, up to those transients, the circulant one. The prediction uses the exact
response of the discrete learning filter, lsi2_response(ω, M, dt) = D(ω)², and the exact discrete
G_c(e^{jω dt}); measured agreement is ~1e-5 of |U⁰|, tolerance 1e-3.
"""

from __future__ import annotations

import numpy as np
import pytest

import ilc
from ilc.filters import H, lsi2_response

DT = 0.01
N = 2**14
T = np.arange(N) * DT
BINS = np.array([8, 24, 60, 150])  # 0.31, 0.92, 2.30, 5.75 rad/s
OMEGA = 2 * np.pi * BINS / (N * DT)


def windowed_cosines(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0, 2 * np.pi, BINS.size)
    return np.hanning(N) * np.cos(np.outer(T, OMEGA) + phases).sum(axis=1)


def predicted_factor(loop, gamma: float, M: int, advance: int) -> np.ndarray:
    """1 - γ L(ω) G_c with L the discrete LSI² response times the advance's e^{jω a dt} (eq. (10))."""
    L = lsi2_response(OMEGA, M, DT) * np.exp(1j * OMEGA * advance * DT)
    return 1 - gamma * L * loop.G_c(OMEGA)


@pytest.mark.parametrize("gamma, M, advance", [(0.5, 30, 0), (0.5, 30, 10), (1.0, 15, 40)])
def test_contraction_per_frequency_matches_eq10(linear_loop, gamma: float, M: int, advance: int) -> None:
    """y_d = 0 and u_ff⁰ ≠ 0: eq. (10) gives U_ffⁱ = [1 - γHG_c]ⁱ U_ff⁰ at every ω."""
    loop = linear_loop
    u0 = windowed_cosines(seed=M + advance)
    history = ilc.run(
        lambda u: loop(u, np.zeros(N)), ilc.ConstantRule(gamma, M * DT, advance), 6, u_ff0=u0, dt=DT
    )
    U = np.fft.rfft(history.u_ff, axis=1)[:, BINS]
    rho = predicted_factor(loop, gamma, M, advance)
    for i in range(history.iterations + 1):
        np.testing.assert_allclose(U[i] / U[0], rho**i, rtol=0, atol=1e-3)
    # the continuous H(ω, M·dt) of eq. (6) predicts the same within the discretisation error
    rho_cont = 1 - gamma * H(OMEGA, M * DT) * np.exp(1j * OMEGA * advance * DT) * loop.G_c(OMEGA)
    np.testing.assert_allclose(np.abs(U[1] / U[0]), np.abs(rho_cont), atol=0.01)  # measured <= 0.004


def test_eq11_feedforward_approaches_the_plant_inverse(linear_loop) -> None:
    """u_ff⁰ = 0 and y_d ≠ 0: eq. (11) gives U_ffⁱ = {1 - [1 - γHG_c]ⁱ} Y_d/G, → Y_d/G (eq. (5))."""
    loop = linear_loop
    gamma, M = 0.5, 20
    y_d = windowed_cosines(seed=3)
    history = ilc.run(lambda u: loop(u, y_d), ilc.ConstantRule(gamma, M * DT), 8, shape=N, dt=DT)
    rho = predicted_factor(loop, gamma, M, 0)
    target = np.fft.rfft(y_d)[BINS] / loop.G(OMEGA)
    U = np.fft.rfft(history.u_ff, axis=1)[:, BINS]
    for i in range(history.iterations + 1):
        np.testing.assert_allclose(U[i] / target, 1 - rho**i, rtol=0, atol=1e-3)
    # where |ρ| < 1 the error shrinks geometrically; at 5.75 rad/s this law diverges slowly (|ρ| > 1)
    assert np.all(np.abs(rho[:3]) < 1) and abs(rho[3]) > 1
