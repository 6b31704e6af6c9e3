"""Tests of ilc.filters: eq. (4) against forward-backward boxcars, edges, zero phase, and the
measured frequency response against the exact discrete response and against H(ω, T_L)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ilc.filters import (
    H,
    H_single,
    advance,
    boxcar_filtfilt,
    boxcar_response,
    frequency_response,
    local_integration,
    lsi2,
    lsi2_kernel,
    lsi2_response,
)

DT = 0.01


def forward_backward_boxcar(u: np.ndarray, N: int) -> np.ndarray:
    """One causal boxcar pass forward, then one on the time-reversed result (no padding)."""
    b = np.ones(N) / N
    y = scipy.signal.lfilter(b, [1.0], u, axis=0)
    return scipy.signal.lfilter(b, [1.0], y[::-1], axis=0)[::-1]


@pytest.mark.parametrize("M", [1, 3, 10, 30])
def test_lsi2_is_one_forward_backward_boxcar_pass_in_the_interior(M: int) -> None:
    rng = np.random.default_rng(M)
    u = rng.normal(size=(600, 3))
    ref = forward_backward_boxcar(u, 2 * M + 1)
    out = lsi2(u, M)
    # lfilter starts from rest at each end, so only samples >= 2M from both ends compare
    interior = slice(2 * M, -2 * M)
    np.testing.assert_allclose(out[interior], ref[interior], rtol=0, atol=1e-12)


def test_lsi2_kernel_is_the_double_sum_of_eq4() -> None:
    M = 4
    n = 41
    k = 20
    u = np.zeros(n)
    weights = np.zeros(4 * M + 1)
    for j in range(-2 * M, 2 * M + 1):
        u[:] = 0.0
        u[k + j] = 1.0
        total = sum(u[k + jj] for m in range(-M, M + 1) for jj in range(m - M, m + M + 1))
        weights[j + 2 * M] = total / (2 * M + 1) ** 2
    np.testing.assert_allclose(lsi2_kernel(M), weights, atol=1e-15)
    assert lsi2_kernel(M).sum() == pytest.approx(1.0)


@pytest.mark.parametrize("M", [2, 15, 29])
def test_lsi2_equals_the_papers_filtfilt_once_everywhere_including_the_ends(M: int) -> None:
    u = np.cumsum(np.random.default_rng(1).normal(size=(300, 2)), axis=0)
    np.testing.assert_allclose(lsi2(u, M), boxcar_filtfilt(u, 2 * M + 1, passes=1), atol=1e-11)


@pytest.mark.parametrize("edge", ["odd", "renormalise"])
@pytest.mark.parametrize("M", [0, 1, 12, 49])
def test_constant_signal_stays_constant_including_the_ends(edge: str, M: int) -> None:
    u = np.full((100, 3), [1.5, -2.0, 0.0])
    np.testing.assert_allclose(lsi2(u, M, edge=edge), u, atol=1e-13)
    np.testing.assert_allclose(local_integration(u, M, edge=edge), u, atol=1e-13)


def test_odd_edges_keep_straight_lines_exactly() -> None:
    t = np.arange(3001) * DT
    u = 0.3 - 0.7 * t  # a feedback signal still sloping at the end of a 30 s pass
    np.testing.assert_allclose(lsi2(u, 30), u, atol=1e-11)
    np.testing.assert_allclose(local_integration(u, 30), u, atol=1e-11)
    np.testing.assert_allclose(boxcar_filtfilt(u, 60, passes=2), u, atol=1e-11)


def test_renormalised_edges_are_one_sided_averages() -> None:
    u = np.arange(50.0)
    out = lsi2(u, 3, edge="renormalise")
    w = lsi2_kernel(3)[6:]  # the half kernel that falls inside at the first sample
    assert out[0] == pytest.approx(np.dot(w, u[:7]) / w.sum())
    np.testing.assert_allclose(out[12:-12], u[12:-12])


def test_m_zero_returns_an_unchanged_copy() -> None:
    u = np.random.default_rng(2).normal(size=(40, 3))
    out = lsi2(u, 0)
    np.testing.assert_array_equal(out, u)
    assert out is not u


@pytest.mark.parametrize("f", [lsi2, local_integration])
def test_zero_phase_time_reversal_commutes(f) -> None:
    u = np.random.default_rng(3).normal(size=(257, 2))
    for edge in ("odd", "renormalise"):
        np.testing.assert_allclose(f(u[::-1], 9, edge=edge), f(u, 9, edge=edge)[::-1], atol=1e-13)
    np.testing.assert_allclose(boxcar_filtfilt(u[::-1], 12), boxcar_filtfilt(u, 12)[::-1], atol=1e-12)


def test_axis_argument() -> None:
    u = np.random.default_rng(4).normal(size=(3, 200))
    np.testing.assert_allclose(lsi2(u, 5, axis=1), lsi2(u.T, 5).T)
    np.testing.assert_allclose(boxcar_filtfilt(u, 7, axis=1), boxcar_filtfilt(u.T, 7).T)
    np.testing.assert_array_equal(advance(u, 3, axis=1), advance(u.T, 3).T)


# ---------------------------------------------------------------------------------------------
# frequency response
# ---------------------------------------------------------------------------------------------
def measured_gain(filt, omega: float, n: int = 4000) -> float:
    """Least-squares gain of the filter's interior output on a cosine (zero phase: no sine part)."""
    t = np.arange(n) * DT
    u = np.cos(omega * t + 0.3)
    y = filt(u)
    s = slice(400, -400)
    return float(np.dot(y[s], u[s]) / np.dot(u[s], u[s]))


def _max_slope_of_H() -> float:
    """max over x of |d/dx (sin x / x)²|, on a fine grid (≈ 0.5402 at x ≈ 1.303)."""
    x = np.linspace(1e-6, 50.0, 500_001)
    s = np.sin(x) / x
    ds = (x * np.cos(x) - np.sin(x)) / x**2
    return float(np.abs(2 * s * ds).max()) * 1.001  # grid slack


MAX_SLOPE_H = _max_slope_of_H()


def honest_tolerance(omega: float, M: int) -> float:
    """Bound on |D(ω)² - H(ω, M·dt)|, D the exact response of a boxcar of N = 2M+1 samples.

    With φ = ω·dt/2 and s(x) = sin x / x: D = sin(Nφ)/(N sin φ) and H(ω, M·dt) = s(2Mφ)². Split
        |D² - s(2Mφ)²| <= |D² - s(Nφ)²| + |s(Nφ)² - s(2Mφ)²|.
    First term, the rectangle rule (sin φ in place of φ): |D - s(Nφ)| = |sin Nφ|·(1/sin φ - 1/φ)/N
    and |D + s(Nφ)| <= 2. Second term, N samples span (M + 1/2)·dt, not M·dt: the argument moves
    by φ, so it is at most max|(s²)'|·φ.
    """
    phi = omega * DT / 2
    N = 2 * M + 1
    rectangle = 2 * abs(np.sin(N * phi)) * (1 / np.sin(phi) - 1 / phi) / N
    return rectangle + MAX_SLOPE_H * phi


@pytest.mark.parametrize("M", [5, 20, 30])
@pytest.mark.parametrize("omega", [0.5, 2.0, 7.0, 15.0, 40.0])
def test_measured_response_matches_exact_discrete_and_H(M: int, omega: float) -> None:
    gain = measured_gain(lambda u: lsi2(u, M), omega)
    exact = (np.sin((2 * M + 1) * omega * DT / 2) / ((2 * M + 1) * np.sin(omega * DT / 2))) ** 2
    assert gain == pytest.approx(exact, abs=1e-9)
    assert lsi2_response(omega, M, DT) == pytest.approx(exact, abs=1e-12)
    assert frequency_response(lsi2_kernel(M), omega, DT).real == pytest.approx(exact, abs=1e-12)
    assert abs(gain - H(omega, M * DT)) <= honest_tolerance(omega, M)
    # N = 2M+1 samples really span (M + 1/2)·dt: with that T_L the continuous H is much closer
    assert abs(gain - H(omega, (M + 0.5) * DT)) <= abs(gain - H(omega, M * DT)) + 1e-12


@pytest.mark.parametrize("omega", [1.0, 6.0, 20.0])
def test_single_integration_and_filtfilt_responses(omega: float) -> None:
    M = 12
    assert measured_gain(lambda u: local_integration(u, M), omega) == pytest.approx(
        float(boxcar_response(omega, 2 * M + 1, DT)), abs=1e-9
    )
    assert boxcar_response(omega, 2 * M + 1, DT) == pytest.approx(
        float(H_single(omega, (M + 0.5) * DT)), abs=0.01
    )
    # the paper's two passes of filtfilt: the boxcar response to the fourth power (also for even N)
    for N in (25, 60):
        assert measured_gain(lambda u: boxcar_filtfilt(u, N, passes=2), omega) == pytest.approx(
            float(boxcar_response(omega, N, DT)) ** 4, abs=1e-9
        )


def test_H_limits_and_vectorisation() -> None:
    assert H(0.0, 0.3) == 1.0 and H_single(0.0, 0.3) == 1.0 and H(5.0, 0.0) == 1.0
    omega = np.linspace(-20, 20, 41)
    t_l = np.array([[0.0], [0.1], [0.3]])
    out = H(omega, t_l)
    assert out.shape == (3, 41)
    np.testing.assert_allclose(out, H_single(omega, t_l) ** 2)
    x = 1.3
    assert H(x / 0.2, 0.2) == pytest.approx((np.sin(x) / x) ** 2)
    assert H_single(np.pi / 0.25, 0.25) == pytest.approx(0.0, abs=1e-15)
    # Remark 3.1: at low frequency H lies between H'(ω, 2T_L) and H'(ω, T_L)
    w = np.linspace(0.1, 1.5, 20) / 0.3
    assert np.all(H_single(w, 0.6) <= H(w, 0.3)) and np.all(H(w, 0.3) <= H_single(w, 0.3))


def test_advance_holds_the_last_value() -> None:
    u = np.arange(10.0)
    np.testing.assert_array_equal(advance(u, 3), [3, 4, 5, 6, 7, 8, 9, 9, 9, 9])
    np.testing.assert_array_equal(advance(u, 0), u)
    np.testing.assert_array_equal(advance(u, 40), np.full(10, 9.0))
    np.testing.assert_array_equal(advance(u, -2), [0, 0, 0, 1, 2, 3, 4, 5, 6, 7])


# ---------------------------------------------------------------------------------------------
# properties
# ---------------------------------------------------------------------------------------------
signals = hnp.arrays(
    np.float64,
    st.tuples(st.integers(9, 80), st.integers(1, 3)),
    elements=st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=60, deadline=None)
@given(u=signals, v_scale=st.floats(-3, 3), M=st.integers(0, 4), edge=st.sampled_from(["odd", "renormalise"]))
def test_lsi2_is_linear(u: np.ndarray, v_scale: float, M: int, edge: str) -> None:
    v = np.roll(u, 1, axis=0) * 0.5 + 1.0
    lhs = lsi2(u + v_scale * v, M, edge=edge)
    rhs = lsi2(u, M, edge=edge) + v_scale * lsi2(v, M, edge=edge)
    np.testing.assert_allclose(lhs, rhs, atol=1e-9 * (1 + np.abs(u).max()))


@settings(max_examples=60, deadline=None)
@given(u=signals, M=st.integers(0, 30))
def test_renormalised_lsi2_is_a_convex_average(u: np.ndarray, M: int) -> None:
    out = lsi2(u, M, edge="renormalise")
    tol = 1e-9 * (1 + np.abs(u).max())
    assert np.all(out <= u.max(axis=0) + tol) and np.all(out >= u.min(axis=0) - tol)


@settings(max_examples=60, deadline=None)
@given(u=signals, M=st.integers(0, 4))
def test_odd_lsi2_is_bounded_by_three_max_abs(u: np.ndarray, M: int) -> None:
    # the reflected samples 2u(0) - u(j) are at most 3·max|u|; interior samples at most max|u|
    out = lsi2(u, M)
    bound = np.abs(u).max(axis=0)
    assert np.all(np.abs(out) <= 3 * bound + 1e-9 * (1 + bound))
    if u.shape[0] > 4 * M:
        inner = out[2 * M : u.shape[0] - 2 * M]
        assert np.all(np.abs(inner) <= bound + 1e-9 * (1 + bound))


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("M", [-1, 1.5, np.nan, np.inf, "3", [1, 2]])
def test_bad_M_raises_with_range(M) -> None:
    with pytest.raises(ValueError, match=r"M"):
        lsi2(np.zeros(20), M)


@pytest.mark.parametrize("t_l", [-1.0, np.nan, np.inf])
def test_a_bad_t_l_in_samples_and_boxcar_length_raises_naming_it(t_l) -> None:
    from ilc.filters import boxcar_length, samples

    for convert in (samples, boxcar_length):
        with pytest.raises(ValueError, match=r"t_l must be .*in \[0, inf\)"):
            convert(t_l)


def test_too_large_M_for_odd_reflection() -> None:
    with pytest.raises(ValueError, match="n-1=19"):
        lsi2(np.zeros(20), 10)
    assert lsi2(np.zeros(20), 9).shape == (20,)
    assert lsi2(np.ones(20), 10, edge="renormalise") == pytest.approx(np.ones(20))
    with pytest.raises(ValueError, match="edge"):
        lsi2(np.zeros(20), 2, edge="zero")


def test_boxcar_filtfilt_validation() -> None:
    with pytest.raises(ValueError, match=r"N must be in \[1, inf\)"):
        boxcar_filtfilt(np.zeros(20), 0)
    with pytest.raises(ValueError, match="at most the number of samples"):
        boxcar_filtfilt(np.zeros(20), 21)
    with pytest.raises(ValueError, match="passes"):
        boxcar_filtfilt(np.zeros(20), 3, passes=-1)
    np.testing.assert_array_equal(boxcar_filtfilt(np.arange(5.0), 1), np.arange(5.0))
    with pytest.raises(ValueError, match="real"):
        lsi2(np.ones(5) * 1j, 1)
    with pytest.raises(ValueError, match="t_l"):
        H(1.0, -0.1)


# ------------------------------------------------------------------ the O(n) filter and the ends


def _scipy_boxcar_filtfilt(u: np.ndarray, N: int, passes: int) -> np.ndarray:
    """The reference: MATLAB-style filtfilt with scipy (padtype odd, padlen 3(N-1) cut to n-1)."""
    import scipy.signal

    x = np.asarray(u, dtype=float)
    if N == 1:
        return x.copy()
    for _ in range(passes):
        x = scipy.signal.filtfilt(np.ones(N) / N, [1.0], x, axis=0, padtype="odd", padlen=min(3 * (N - 1), len(x) - 1))
    return x


@settings(max_examples=150, deadline=None)
@given(n=st.integers(1, 400), data=st.data(), passes=st.integers(0, 3), scale=st.floats(0.01, 10.0),
       offset=st.floats(-10.0, 10.0), seed=st.integers(0, 2**31))
def test_boxcar_filtfilt_equals_scipy_filtfilt_for_every_length(n, data, passes, scale, offset, seed) -> None:
    N = data.draw(st.integers(1, n))
    u = offset + scale * np.random.default_rng(seed).standard_normal((n, 2))
    # 1e-12 for signals of unit size; rounding of both methods scales with the signal (for |u| ~ 30,
    # cumulative sums over a few hundred samples differ from scipy's by ~1e-12 absolute, ~1e-14 relative)
    np.testing.assert_allclose(boxcar_filtfilt(u, N, passes=passes), _scipy_boxcar_filtfilt(u, N, passes),
                               rtol=0, atol=1e-12 * max(1.0, float(np.abs(u).max())))


def _noise_gains(N: int, passes: int, advance_steps: int, edge: str, n: int = 800) -> np.ndarray:
    """Per-sample noise gain of the learning increment advance(filter(u_fb)): the row norms of its matrix."""
    identity = np.eye(n)
    rows = advance(boxcar_filtfilt(identity, N, passes=passes, edge=edge), advance_steps)
    return np.sqrt(np.sum(rows**2, axis=1))


@pytest.mark.parametrize("N, passes", [(60, 2), (30, 2), (200, 2), (61, 1)])
def test_fitted_ends_keep_every_samples_noise_gain_within_twice_the_interiors(N, passes) -> None:
    odd = _noise_gains(N, passes, 40, "odd")
    fitted = _noise_gains(N, passes, 40, "fitted")
    interior = fitted[len(fitted) // 2]
    assert odd.max() > 5 * interior  # the paper's ends: the end sample passes its noise unattenuated
    assert fitted.max() <= 2 * interior, (fitted.max(), interior)


@pytest.mark.parametrize("f", [lambda u: lsi2(u, 5, edge="fitted"), lambda u: local_integration(u, 5, edge="fitted"),
                               lambda u: boxcar_filtfilt(u, 11, edge="fitted")])
def test_fitted_ends_keep_constants_and_straight_lines(f) -> None:
    u = 1.0 + 0.3 * np.arange(50.0)
    np.testing.assert_allclose(f(u), u, atol=1e-12)


def test_filter_cost_does_not_grow_with_the_length() -> None:
    """O(n): the work is the same cumulative sums whatever N (checked by operation count, not time)."""
    from ilc import filters

    calls = []
    original = np.cumsum

    def counting(*args, **kwargs):
        calls.append(np.shape(args[0]))
        return original(*args, **kwargs)

    u = np.random.default_rng(0).standard_normal((3001, 3))
    sizes = {}
    for N in (21, 201):
        calls.clear()
        filters.np.cumsum = counting
        try:
            boxcar_filtfilt(u, N)
        finally:
            filters.np.cumsum = original
        sizes[N] = sum(np.prod(s) for s in calls)
    assert sizes[201] <= 1.2 * sizes[21]


def test_t_l_and_boxcar_length_convert_both_ways() -> None:
    from ilc import boxcar_length, boxcar_t_l, samples

    assert boxcar_length(0.295) == 60 and boxcar_t_l(60) == pytest.approx(0.295)
    assert all(boxcar_length(boxcar_t_l(N)) == N for N in range(1, 202))
    assert samples(0.3) == 30 and samples(0.1) == 10
