"""Edges of the ``ilc`` library as a direct user meets them: non-finite and empty signals, complex
responses, per-axis mismatches on the batched path, settings refused where they are made, and the
half-sample between eq. (4)'s discrete filter and the T_L the design formulas use."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

import ilc
from ilc.design import ImpulseModel

DT = 0.01


def _history(n: int = 300, axes: int = 3) -> ilc.History:
    rng = np.random.default_rng(0)
    history = ilc.History(dt=DT)
    ilc.Learner().record(history, np.zeros((n, axes)), None,
                         (rng.standard_normal((n, axes)), rng.standard_normal((n, axes)) * 0.1))
    return history


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_sample_has_no_dominant_frequency(bad: float) -> None:
    t = np.arange(300)
    clean = np.sin(0.05 * t)
    x = np.column_stack([clean, clean.copy()])
    x[10, 1] = bad
    peak = ilc.dominant_frequency(x, DT)
    assert peak[0] == pytest.approx(5.0, rel=0.05) and np.isnan(peak[1])  # the other axis keeps its peak
    assert np.isnan(ilc.omega_c_from_feedback(x[:, 1], DT))


def test_convergence_rate_keeps_a_complex_responses_phase() -> None:
    omega = np.array([2.0, 5.0])
    g_c = 1.0 / (1.0 + 0.2j * omega)
    response = ilc.frequency_response(np.r_[np.zeros(40), ilc.lsi2_kernel(10)], omega, DT)  # delayed: complex
    assert np.abs(response.imag).max() > 0.1
    got = ilc.convergence_rate(omega, 0.5, 0.1, g_c, response=response, dt=DT)
    np.testing.assert_allclose(got, np.abs(1.0 - 0.5 * response * g_c), rtol=1e-14)
    with pytest.raises(ValueError, match="gamma"):
        ilc.convergence_rate(1.0, np.nan, 0.1, 1.0)
    with pytest.raises(ValueError, match=r"G_c has shape \(3,\).*omega's \(2,\)"):
        ilc.convergence_rate(omega, 0.5, 0.1, np.ones(3))


def test_convergence_rate_takes_one_gamma_per_axis() -> None:
    omega = np.linspace(0.1, 10.0, 50)
    g_c = np.stack([k / (1.0 + 1j * omega) for k in (1.0, 2.0, 3.0)], axis=1)  # (n_freq, n_axes), as estimated
    gammas = np.array([0.5, 0.6, 0.7])
    got = ilc.convergence_rate(omega[:, None], gammas, 0.2, g_c)
    for k, gamma in enumerate(gammas):  # each column as the scalar call gives it
        np.testing.assert_array_equal(got[:, k], ilc.convergence_rate(omega, gamma, 0.2, g_c[:, k]))
    with pytest.raises(ValueError, match=r"pass omega\[:, None\]"):
        ilc.convergence_rate(omega, 0.5, 0.2, g_c)
    with pytest.raises(ValueError, match=r"gamma has shape \(3,\)"):
        ilc.convergence_rate(omega, gammas, 0.2, g_c[:, 0])
    with pytest.raises(ValueError, match="G_c must be numbers"):
        ilc.convergence_rate(omega, 0.5, 0.2, "abc")


@pytest.mark.parametrize("law", [ilc.LSI2(0.5, 0.1), ilc.PType(0.5), ilc.LSI2(0.5, 0.1, edge="renormalise")])
def test_laws_refuse_a_non_finite_signal_and_name_the_sample(law: ilc.Law) -> None:
    u_fb = np.zeros((300, 2))
    u_fb[150, 1] = np.nan
    with pytest.raises(ValueError, match="u_fb must be finite; sample 150 of axis 1 is nan"):
        law.update(np.zeros((300, 2)), u_fb, DT)


def test_the_batched_step_names_a_per_axis_mismatch_as_the_per_law_step_does() -> None:
    history = _history(axes=3)
    settings = ilc.Settings((0.5, 0.5), 0.05, 0)
    with pytest.raises(ValueError, match="(gamma|t_l) has 2 entries but the signal has 3 axes"):
        ilc.Learner().next_feedforward(history, settings)
    with pytest.raises(ValueError, match="(gamma|t_l) has 2 entries but the signal has 3 axes"):
        ilc.Learner(law=lambda s: s.law()).next_feedforward(history, settings)
    with pytest.raises(ValueError, match="Bounds have 2 axes but the feedforward has 3"):
        ilc.Learner(constraint=ilc.Bounds((0, 0), (1, 1))).next_feedforward(history, ilc.Settings(0.5, 0.05, 0))


def test_settings_refuse_filtfilt_with_the_renormalising_edge_when_made() -> None:
    with pytest.raises(ValueError, match="edge='renormalise' exists for filter='eq4' only"):
        ilc.Settings(0.5, 0.1, 0, "filtfilt", edge="renormalise")
    ilc.Settings(0.5, 0.1, 0, "eq4", edge="renormalise")  # the combination that exists


@pytest.mark.parametrize("call", [lambda u: ilc.advance(u, 2), lambda u: ilc.local_integration(u, 1),
                                  lambda u: ilc.lsi2(u, 1), lambda u: ilc.boxcar_filtfilt(u, 3),
                                  lambda u: ilc.sigma(u), lambda u: ilc.pass_metrics(u)])
def test_empty_signals_are_refused_with_a_clear_error(call) -> None:
    with pytest.raises(ValueError, match="no samples|at least one sample"):
        call(np.array([]))


def test_an_axis_out_of_range_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="axis=5 is out of range for a signal of 1 dimension"):
        ilc.lsi2(np.ones(50), 1, axis=5)
    with pytest.raises(ValueError, match="axis=2 is out of range"):
        ilc.advance(np.ones((50, 2)), 1, axis=2)


def test_a_trial_too_short_for_the_q_filter_names_the_law() -> None:
    with pytest.raises(ValueError, match=r"QFilteredPType\(order=4\): a trial of 10 samples is too short"):
        ilc.QFilteredPType(0.3, 5.0, order=4).update(np.zeros(10), np.ones(10), DT)


@pytest.mark.parametrize("impulse, dt, match", [(np.ones(5), DT, "shape"), (np.ones((5, 1)), -1.0, "dt"),
                                                (np.full((5, 1), np.nan), DT, "finite"), (np.ones((0, 1)), DT, "shape")])
def test_impulse_models_are_checked_when_made(impulse: np.ndarray, dt: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ImpulseModel(impulse, dt)


@pytest.mark.parametrize("mask", [np.full(100, 0.5), np.full(100, np.nan), np.array(["yes"] * 100)])
def test_a_mask_is_boolean(mask: np.ndarray) -> None:
    law = ilc.Constrained(ilc.PType(0.5))
    with pytest.raises(ValueError, match="mask must be boolean"):
        law.update(np.zeros(100), np.ones(100), DT, mask=mask)
    ones = np.r_[np.ones(50, dtype=int), np.zeros(50, dtype=int)]  # 0/1 numbers are a mask too
    np.testing.assert_array_equal(law.update(np.zeros(100), np.ones(100), DT, mask=ones), np.r_[np.full(50, 0.5),
                                                                                                 np.zeros(50)])


@pytest.mark.parametrize("lower, upper", [(-np.inf, -np.inf), (np.inf, np.inf), ((0.0, np.inf), (1.0, np.inf))])
def test_bounds_must_admit_a_finite_feedforward(lower, upper) -> None:
    with pytest.raises(ValueError, match="admit a finite feedforward"):
        ilc.Bounds(lower, upper)
    ilc.Bounds(-np.inf, np.inf)  # no bound at all is fine


def test_the_paper_rule_takes_a_boxcar_longer_than_80() -> None:
    settings = ilc.PaperRule(N=100).next_settings(_history(axes=1))  # "from 40 to 80 or even larger"
    assert ilc.boxcar_length(float(settings.t_l[0]), DT) == 100


def test_a_half_sample_tie_rounds_to_the_even_sample_count() -> None:
    assert [ilc.samples(t, DT) for t in (0.005, 0.025, 0.1)] == [0, 2, 10]


@pytest.mark.parametrize("M, ratio", [(1, 0.70), (5, 0.91), (30, 0.98)])
def test_eq4s_half_energy_point_sits_at_m_over_m_plus_a_half_of_the_designed_one(M: int, ratio: float) -> None:
    """The docstring of ``lsi2_response``: the 2M+1-sample boxcar is half a sample wider than T_L = M dt."""
    designed = ilc.t_l_from_bandwidth(1.0) / (M * DT)  # ω at which H(ω, M dt) is at half energy
    actual = scipy.optimize.brentq(lambda w: ilc.lsi2_response(w, M, DT) - np.sqrt(0.5), 1e-6, designed)
    assert actual / designed == pytest.approx(ratio, abs=0.005)
    assert actual / designed == pytest.approx(M / (M + 0.5), abs=0.04)  # "about": 0.70 against 0.67 for M = 1
