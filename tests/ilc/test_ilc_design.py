"""Tests of ilc.design: eq. (6), (13)-(14), (16)-(18), (20), the DFT design procedure, G_c estimation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc.design import (
    DEFAULT_MARGIN,
    convergence_rate,
    dominant_frequency,
    estimate_G_c,
    gamma_bound,
    gamma_optimal,
    lsi2_bandwidth_root,
    omega_c_from_feedback,
    speed_limit,
    t_l_from_bandwidth,
)
from ilc.filters import H, lsi2_response
from ilc.laws import LSI2

DT = 0.01


def test_eq13_root() -> None:
    x = lsi2_bandwidth_root()
    assert round(x, 4) == 1.0019
    assert H(x, 1.0) == pytest.approx(math.sqrt(2) / 2, abs=1e-12)  # eq. (12)
    assert round(x, 3) == 1.002  # the paper's rounding
    x2 = lsi2_bandwidth_root(passes=2)
    assert H(x2, 1.0) ** 2 == pytest.approx(math.sqrt(2) / 2, abs=1e-12) and x2 < x


def test_t_l_from_bandwidth_eq14() -> None:
    x = lsi2_bandwidth_root()
    np.testing.assert_allclose(t_l_from_bandwidth([1.0, 2.0, 4.0]), [x, x / 2, x / 4])
    assert H(3.0, float(t_l_from_bandwidth(3.0))) == pytest.approx(math.sqrt(2) / 2)
    with pytest.raises(ValueError, match=r"omega must be in \(0, inf\)"):
        t_l_from_bandwidth(0.0)


def test_convergence_rate_eq6_by_hand() -> None:
    # γ = 0.5, T_L = 0.3 s, ω = 2 rad/s, G_c = 0.9 e^{-j0.4}
    g = 0.9 * np.exp(-0.4j)
    h = (math.sin(0.6) / 0.6) ** 2
    expect = abs(1 - 0.5 * h * g)
    assert convergence_rate(2.0, 0.5, 0.3, g) == pytest.approx(expect)
    assert convergence_rate(2.0, 0.5, 0.3, lambda w: 0.9 * np.exp(-0.2j * w)) == pytest.approx(expect)
    # advance a multiplies the learning filter by e^{jω a dt}: 20 steps at 2 rad/s cancel the 0.4 rad lag
    assert convergence_rate(2.0, 0.5, 0.3, g, advance=20, dt=DT) == pytest.approx(abs(1 - 0.5 * h * 0.9))
    w = np.linspace(0.1, 10, 7)
    rho = convergence_rate(w, 0.5, 0.3, np.ones(7), response=lambda om: lsi2_response(om, 30, DT))
    np.testing.assert_allclose(rho, np.abs(1 - 0.5 * lsi2_response(w, 30, DT)))


def test_gamma_optimal_eq16_17_and_speed_limit_eq20_by_hand() -> None:
    g = 0.8 * np.exp(-1j * math.pi / 6)
    gamma = gamma_optimal(g, 0.5)
    assert gamma == pytest.approx(math.cos(math.pi / 6) / (0.5 * 0.8))  # 2.16506...
    assert gamma == pytest.approx(2.1650635094610964)
    assert speed_limit(g) == pytest.approx(0.5)
    # the optimal γ reaches the speed limit ρ* = |sin θ| (eq. (19)-(20)), and nothing beats it
    rho = float(np.abs(1 - gamma * 0.5 * g))
    assert rho == pytest.approx(0.5)
    others = np.abs(1 - np.linspace(0, 5, 501) * 0.5 * g)
    assert others.min() >= rho - 1e-12
    # cos θ < 0 gives a negative optimal gain (the paper's remark)
    assert gamma_optimal(np.exp(2.0j), 1.0) < 0
    with pytest.raises(ValueError, match="nonzero"):
        gamma_optimal(0.0, 1.0)


def test_gamma_bound_eq18_is_eq17_at_the_design_frequency() -> None:
    assert gamma_bound() == pytest.approx(math.sqrt(2))
    x = lsi2_bandwidth_root()
    omega_d = 0.5
    t_l = float(t_l_from_bandwidth(omega_d))
    assert gamma_optimal(1.0, H(omega_d, t_l)) == pytest.approx(gamma_bound())
    assert convergence_rate(0.0, gamma_bound(), t_l, 1.0) == pytest.approx(math.sqrt(2) - 1)
    assert x == pytest.approx(omega_d * t_l)


def test_dominant_frequency_ignores_dc_and_finds_the_peak() -> None:
    t = np.arange(3001) * DT
    u = np.column_stack([5.0 + np.sin(2.0 * t), 0.3 * np.cos(6.0 * t) + 0.1 * np.sin(1.0 * t), np.zeros_like(t)])
    w = dominant_frequency(u, DT)
    assert w.shape == (3,)
    assert w[0] == pytest.approx(2.0, rel=0.01)  # the offset 5 does not win
    assert w[1] == pytest.approx(6.0, rel=0.01)
    assert np.isnan(w[2])  # no variation, no peak
    assert dominant_frequency(u[:, 0], DT).shape == ()
    for single in (False, True):  # time along the rows: the same numbers
        np.testing.assert_array_equal(dominant_frequency(u.T.copy(), DT, axis=1, single=single),
                                      dominant_frequency(u, DT, single=single))
    with pytest.raises(ValueError, match=r"axis must be 0 \(time along the columns\) or 1"):
        dominant_frequency(u, DT, axis=2)
    with pytest.raises(ValueError, match=r"shape \(n_axes, n\) with axis=1"):
        dominant_frequency(u[:, 0], DT, axis=1)
    np.testing.assert_allclose(omega_c_from_feedback(u[:, :2], DT), DEFAULT_MARGIN * w[:2])
    np.testing.assert_allclose(omega_c_from_feedback(u[:, :2], DT, margin=1.2), 1.2 * w[:2])
    with pytest.raises(ValueError, match=r"margin must be in \[1, inf\)"):
        omega_c_from_feedback(u, DT, margin=0.5)
    # zero-padding resolves the peak between the 2π/30 s DFT bins
    w_off = dominant_frequency(np.sin(0.5 * t), DT)
    assert abs(w_off - 0.5) < 0.02 < 2 * np.pi / 30 / 2


def z_like_trials(loop, noise: float = 0.0, seed: int = 0):
    """Two 30 s trials on the linear loop with a Z-path-like (piecewise ramp) reference."""
    t = np.arange(3001) * DT
    y_d = loop.z_like_reference(t)
    rng = np.random.default_rng(seed)
    _, fb0 = loop(np.zeros_like(t), y_d)
    ff1 = LSI2(0.5, 0.3, advance=40).update(np.zeros_like(t), fb0, DT)
    _, fb1 = loop(ff1, y_d)
    fb0 = fb0 + noise * rng.normal(size=t.size)
    fb1 = fb1 + noise * rng.normal(size=t.size)
    return loop, np.zeros_like(t), fb0, ff1, fb1


def test_estimate_G_c_from_two_trials_on_a_linear_loop(linear_loop) -> None:
    loop, ff0, fb0, ff1, fb1 = z_like_trials(linear_loop, noise=0.002)
    est = estimate_G_c(ff0, fb0, ff1, fb1, DT)
    assert est.value.shape == (1501, 1) and est.omega[1] == pytest.approx(2 * np.pi / 30.01)
    w = np.array([0.3, 0.6, 1.0, 2.0, 3.0, 5.0])
    got = est.at(w)[:, 0]
    true = loop.G_c(w)
    # finite-record (transient) error of a 30 s pass: measured ≤ 8 % here
    np.testing.assert_array_less(np.abs(got / true - 1), 0.10)
    # single frequency, several axes
    est2 = estimate_G_c(np.c_[ff0, ff0], np.c_[fb0, fb0], np.c_[ff1, 2 * ff1], np.c_[fb1, 2 * fb1 - fb0], DT)
    np.testing.assert_allclose(est2.at(1.0)[0], est2.at(1.0)[1], rtol=1e-9)


def test_estimate_G_c_masks_unexcited_bins(linear_loop) -> None:
    loop = linear_loop
    t = np.arange(4096) * DT
    window = np.hanning(t.size)
    ff1 = window * np.sin(2.0 * t)  # excites only around 2 rad/s
    _, fb0 = loop(np.zeros_like(t), np.zeros_like(t))
    _, fb1 = loop(ff1, np.zeros_like(t))
    est = estimate_G_c(np.zeros_like(t), fb0, ff1, fb1, DT)
    assert est.at(2.0)[0] == pytest.approx(loop.G_c(np.array([2.0]))[0], rel=0.02)
    assert np.isnan(est.at(20.0)[0])
    # identical feedforward: nothing to estimate from
    assert np.all(np.isnan(estimate_G_c(ff1, fb1, ff1, fb1, DT).value))
    with pytest.raises(ValueError, match="same shape"):
        estimate_G_c(ff1, fb1, ff1[:-1], fb1[:-1], DT)
    with pytest.raises(ValueError, match="smooth_bins must be an odd integer"):
        estimate_G_c(ff1, fb1, ff1, fb1, DT, smooth_bins=4)
