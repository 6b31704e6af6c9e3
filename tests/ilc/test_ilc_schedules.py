"""Tests of ilc.schedules on synthetic histories: the paper's rule, the adaptive heuristics reacting
to falling / rising / stalled errors, the design procedure, and Settings validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc.design import DEFAULT_MARGIN, dominant_frequency, gamma_optimal, lsi2_bandwidth_root
from ilc.driver import IterationRecord
from ilc.filters import H, advance, boxcar_filtfilt
from ilc.schedules import AdaptiveRule, ConstantRule, DesignRule, PaperRule, Schedule, Settings

DT = 0.01
T = np.arange(3001) * DT
UNIT = np.where(np.arange(3001) % 2 == 0, 1.0, -1.0)  # zero mean, unit σ


def record(i: int, sigma, omega=1.0, u_ff=None) -> IterationRecord:
    """A trial whose error has the given per-axis σ and whose u_fb is a sinusoid at ``omega`` rad/s."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    omega = np.broadcast_to(np.asarray(omega, dtype=float), sigma.shape)
    error = UNIT[:, None] * sigma
    u_fb = np.sin(np.outer(T, omega))
    u_ff = np.zeros_like(u_fb) if u_ff is None else u_ff
    return IterationRecord.from_trial(i, None, u_ff, u_fb, error, DT)


def history(sigmas, omega=1.0) -> list[IterationRecord]:
    return [record(i, s, omega) for i, s in enumerate(sigmas)]


def test_settings_broadcast_validate_and_make_the_law() -> None:
    s = Settings(gamma=[0.5, 0.25, 0.1], t_l=0.3, advance=40, filter="filtfilt")
    assert s.n_axes == 3 and s.passes == 2 and s.advance.dtype.kind == "i"
    np.testing.assert_array_equal(s.t_l, [0.3, 0.3, 0.3])
    with pytest.raises(ValueError):
        s.gamma[0] = 1.0  # read-only
    assert s == Settings([0.5, 0.25, 0.1], [0.3] * 3, [40] * 3, "filtfilt", 2) and hash(s)
    assert s.law().gamma == (0.5, 0.25, 0.1) and s.law().filter == "filtfilt"
    assert s.as_dict()["advance"] == [40, 40, 40]
    with pytest.raises(ValueError, match=r"gamma must be in \[0, inf\)"):
        Settings(-1.0, 0.3, 0)
    with pytest.raises(ValueError, match=r"t_l must be finite"):
        Settings(0.5, np.nan, 0)
    with pytest.raises(ValueError, match="one entry per axis"):
        Settings([0.5, 0.2], [0.3, 0.3, 0.3], 0)
    with pytest.raises(ValueError, match="advance must be an integer"):
        Settings(0.5, 0.3, 2.5)


def test_constant_rule() -> None:
    rule = ConstantRule(gamma=[0.3, 0.2, 0.1], t_l=0.25, advance=5)
    s = rule.next_settings(history([[1, 1, 1]]))
    np.testing.assert_array_equal(s.gamma, [0.3, 0.2, 0.1])
    assert isinstance(rule, Schedule) and s.filter == "eq4" and s.passes == 1
    with pytest.raises(ValueError, match="empty"):
        rule.next_settings([])


def test_paper_rule_gamma_half_then_quarter_and_exact_N() -> None:
    rule = PaperRule()
    h = history([[0.18, 0.10, 0.14], [0.11, 0.06, 0.08], [0.09, 0.05, 0.06]])
    first, later = rule.next_settings(h[:1]), rule.next_settings(h)
    np.testing.assert_array_equal(first.gamma, [0.5] * 3)
    np.testing.assert_array_equal(later.gamma, [0.25] * 3)
    assert rule.next_settings(h[:2]).gamma[0] == 0.25
    assert first.filter == "filtfilt" and first.passes == 2 and np.all(first.advance == 40)
    # the law built from these settings is exactly filtfilt(ones(60)/60) twice with a 40-step advance
    u_ff, u_fb = np.zeros((3001, 3)), h[0].u_fb
    expect = 0.5 * advance(boxcar_filtfilt(u_fb, 60, passes=2), 40)
    np.testing.assert_allclose(first.law().update(u_ff, u_fb, DT), expect, atol=1e-12)


@pytest.mark.parametrize("N", [0, 60.5, -60])
def test_paper_rule_N_range(N) -> None:
    with pytest.raises(ValueError, match=r"N must be"):
        PaperRule(N=N)
    PaperRule(N=39), PaperRule(N=40), PaperRule(N=80), PaperRule(N=81)  # "from 40 to 80 or even larger"


def test_adaptive_rule_raises_gamma_while_falling_and_lowers_it_while_rising() -> None:
    rule = AdaptiveRule(gamma0=0.25, gamma_up=1.5, gamma_down=0.5, gamma_min=0.05, gamma_max=1.0)
    # axis 0 keeps falling, axis 1 keeps rising, axis 2 stalls (1 % per iteration)
    sig = np.array([[1.0, 1.0, 1.0], [0.8, 1.1, 0.99], [0.6, 1.3, 0.98], [0.4, 1.6, 0.97], [0.3, 2.0, 0.96]])
    gammas = [rule.next_settings(history(sig[: k + 1])).gamma for k in range(sig.shape[0])]
    np.testing.assert_allclose(gammas[0], [0.25, 0.25, 0.25])  # first update: gamma0
    np.testing.assert_allclose(gammas[1], [0.375, 0.125, 0.25])
    np.testing.assert_allclose(gammas[2], [0.5625, 0.0625, 0.25])
    np.testing.assert_allclose(gammas[4], [1.0, 0.05, 0.25])  # bounded by gamma_max / gamma_min
    # the rule reacts to the latest trend: a rise after falls lowers gamma again
    turned = np.vstack([sig[:4, :1], [[0.6]]])
    assert rule.next_settings(history(turned)).gamma[0] == pytest.approx(0.5625 * 1.5 * 0.5)


def test_adaptive_rule_t_l_from_latest_dft_cautious_then_shrinks_on_stall() -> None:
    rule = AdaptiveRule(t_l_scale0=2.0, t_l_shrink=0.5, t_l_scale_min=1.0)
    x = lsi2_bandwidth_root()
    sig = np.array([[1.0, 1.0], [0.5, 0.99], [0.25, 0.985]])  # axis 0 falling, axis 1 stalled
    h = history(sig, omega=[1.0, 1.0])
    peak = float(dominant_frequency(h[-1].u_fb[:, 0], DT))
    design = x / (DEFAULT_MARGIN * peak)
    s0 = rule.next_settings(h[:1])
    np.testing.assert_allclose(s0.t_l, [2.0 * design] * 2, rtol=1e-12)  # cautious start: 2 × eq. (14)
    s2 = rule.next_settings(h)
    np.testing.assert_allclose(s2.t_l, [2.0 * design, 1.0 * design], rtol=1e-12)  # shrunk on stall, floored
    # re-evaluated from the latest u_fb: a faster latest feedback gives a proportionally shorter T_L
    faster = h[:-1] + [record(2, sig[-1], omega=[2.0, 2.0])]
    s_fast = rule.next_settings(faster)
    peak_fast = float(dominant_frequency(faster[-1].u_fb[:, 0], DT))
    np.testing.assert_allclose(s_fast.t_l, s2.t_l * peak / peak_fast, rtol=1e-12)
    # a rise moves the scale back up towards the cautious value
    rising = history(np.array([[1.0], [0.99], [1.2]]))
    assert rule.state(rising)[1][0] == pytest.approx(2.0)
    assert rule.state(rising[:2])[1][0] == pytest.approx(1.0)


def test_adaptive_rule_clips_t_l_and_validates() -> None:
    rule = AdaptiveRule(t_l_max=0.5)
    s = rule.next_settings(history([[1.0]], omega=0.3))
    assert s.t_l[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match=r"gamma_up must be in \[1, inf\)"):
        AdaptiveRule(gamma_up=0.9)
    with pytest.raises(ValueError, match=r"gamma_down must be in \(0, 1\]"):
        AdaptiveRule(gamma_down=0.0)
    with pytest.raises(ValueError, match=r"gamma0 must be in \[0.05, 1.41421\]"):
        AdaptiveRule(gamma0=2.0)
    with pytest.raises(ValueError, match=r"margin must be in \[1, inf\)"):
        AdaptiveRule(margin=0.9)


def test_design_rule_t_l_from_first_feedback_and_gamma_from_estimated_G_c(linear_loop) -> None:
    loop = linear_loop
    y_d = loop.z_like_reference(T)
    rule = DesignRule()
    e0, fb0 = loop(np.zeros_like(T), y_d)
    h = [IterationRecord.from_trial(0, None, np.zeros_like(T), fb0, e0, DT)]
    s1 = rule.next_settings(h)
    omega_c = DEFAULT_MARGIN * float(dominant_frequency(fb0, DT))
    assert s1.t_l[0] == pytest.approx(lsi2_bandwidth_root() / omega_c)  # eq. (14)
    assert s1.gamma[0] == rule.gamma_initial  # no G_c estimate yet: conservative
    ff1 = s1.law().update(np.zeros_like(T), fb0, DT)
    e1, fb1 = loop(ff1, y_d)
    h.append(IterationRecord.from_trial(1, s1, ff1, fb1, e1, DT))
    s2 = rule.next_settings(h)
    np.testing.assert_allclose(s2.t_l, s1.t_l)  # T_L stays the u_fb⁰ design
    ideal = float(gamma_optimal(loop.G_c(np.array([omega_c]))[0], H(omega_c, s1.t_l[0])))
    assert 0 < s2.gamma[0] <= math.sqrt(2)
    assert s2.gamma[0] == pytest.approx(min(ideal, math.sqrt(2)), rel=0.1)


def test_design_rule_clips_to_sqrt2_and_falls_back() -> None:
    h = history([[1.0], [0.5]], omega=1.0)
    # identical u_ff in both records: no pair to estimate from -> conservative gamma
    s = DesignRule(gamma_initial=0.3).next_settings(h)
    assert s.gamma[0] == 0.3
    # a static loop G_c = 0.5 (u_fb changes by -0.5 Δu_ff): eq. (17) asks γ = 1/(0.5 H) > √2 -> clipped
    ff1 = 0.4 * h[0].u_fb
    h2 = [h[0], IterationRecord.from_trial(1, None, ff1, h[0].u_fb - 0.5 * ff1, UNIT[:, None] * 0.5, DT)]
    assert DesignRule().next_settings(h2).gamma[0] == pytest.approx(math.sqrt(2))
    with pytest.raises(ValueError, match="gamma_initial"):
        DesignRule(gamma_initial=2.0)
