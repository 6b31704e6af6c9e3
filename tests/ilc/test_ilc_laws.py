"""Tests of ilc.laws: each law's update equation, per-axis parameters, purity and validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal

from ilc.filters import advance, boxcar_filtfilt, local_integration, lsi2
from ilc.laws import LSI2, Law, PType, QFilteredPType, SingleIntegration


DT = 0.01
RNG = np.random.default_rng(7)
U_FF = RNG.normal(size=(400, 3))
U_FB = np.cumsum(RNG.normal(size=(400, 3)), axis=0) * 0.1


def test_ptype_is_eq3() -> None:
    out = PType(gamma=0.3).update(U_FF, U_FB)
    np.testing.assert_allclose(out, U_FF + 0.3 * U_FB)
    out = PType(gamma=0.3, advance=5).update(U_FF, U_FB)
    np.testing.assert_allclose(out, U_FF + 0.3 * advance(U_FB, 5))


def test_lsi2_is_eq4_with_advance_and_per_axis_parameters() -> None:
    law = LSI2(gamma=[0.5, 0.25, 0.1], t_l=[0.1, 0.2, 0.3], advance=[0, 40, 7])
    out = law.update(U_FF, U_FB, dt=DT)
    for j, (g, m, a) in enumerate([(0.5, 10, 0), (0.25, 20, 40), (0.1, 30, 7)]):
        np.testing.assert_allclose(out[:, j], U_FF[:, j] + g * advance(lsi2(U_FB[:, j], m), a))


def test_lsi2_t_l_zero_is_ptype() -> None:
    np.testing.assert_allclose(LSI2(0.4, 0.0, advance=3).update(U_FF, U_FB), PType(0.4, 3).update(U_FF, U_FB))


def test_lsi2_rounds_t_l_to_samples() -> None:
    a = LSI2(0.5, 0.104).update(U_FF, U_FB, dt=DT)
    b = LSI2(0.5, 0.1).update(U_FF, U_FB, dt=DT)
    np.testing.assert_array_equal(a, b)


def test_filtfilt_variant_is_the_papers_implementation() -> None:
    # odd N = 2M+1: the same as eq. (4) applied `passes` times
    for passes in (1, 2):
        ff = LSI2(0.25, 0.2, filter="filtfilt", passes=passes).update(U_FF, U_FB, dt=DT)
        eq4 = LSI2(0.25, 0.2, filter="eq4", passes=passes).update(U_FF, U_FB, dt=DT)
        np.testing.assert_allclose(ff, eq4, atol=1e-12)
    # the paper's even N = 60 from T_L = 0.295 s; passes defaults to 2 for filtfilt, 1 for eq4
    law = LSI2(0.25, 0.295, advance=40, filter="filtfilt")
    assert law.passes == 2 and LSI2(0.25, 0.3).passes == 1
    expect = U_FF + 0.25 * advance(boxcar_filtfilt(U_FB, 60, passes=2), 40)
    np.testing.assert_allclose(law.update(U_FF, U_FB, dt=DT), expect)


def test_single_integration() -> None:
    out = SingleIntegration(0.5, 0.1, advance=2).update(U_FF, U_FB, dt=DT)
    np.testing.assert_allclose(out, U_FF + 0.5 * advance(local_integration(U_FB, 10), 2))


def test_q_filtered_ptype() -> None:
    law = QFilteredPType(gamma=0.5, cutoff_hz=2.0, order=2, advance=4)
    out = law.update(U_FF, U_FB, dt=DT)
    sos = scipy.signal.butter(2, 2.0, output="sos", fs=1 / DT)
    expect = scipy.signal.sosfiltfilt(sos, U_FF + 0.5 * advance(U_FB, 4), axis=0)
    np.testing.assert_allclose(out, expect, atol=1e-12)
    # Q keeps slow content and removes fast content
    t = np.arange(2000) * DT
    slow, fast = np.sin(0.5 * t), np.sin(2 * np.pi * 20 * t)
    q = QFilteredPType(gamma=0.0, cutoff_hz=2.0)
    assert np.abs(q.update(slow, np.zeros_like(t))[200:-200] - slow[200:-200]).max() < 1e-3
    assert np.abs(q.update(fast, np.zeros_like(t))[200:-200]).max() < 1e-3


@pytest.mark.parametrize(
    "law",
    [LSI2(0.5, 0.3, 40), PType(0.5, 3), SingleIntegration(0.5, 0.2), QFilteredPType(0.5, 3.0)],
)
def test_laws_are_pure_frozen_and_keep_shape(law: Law) -> None:
    ff, fb = U_FF.copy(), U_FB.copy()
    out = law.update(ff, fb, dt=DT)
    np.testing.assert_array_equal(ff, U_FF)
    np.testing.assert_array_equal(fb, U_FB)
    assert out.shape == ff.shape and out is not ff
    assert law.update(ff[:, 0], fb[:, 0]).shape == (400,)
    assert isinstance(law, Law)
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.gamma = 1.0  # type: ignore[misc]
    hash(law)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: LSI2(float("nan"), 0.3), r"gamma must be finite and in \[0, inf\)"),
        (lambda: LSI2(-0.1, 0.3), r"gamma must be in \[0, inf\)"),
        (lambda: LSI2(0.5, float("inf")), r"t_l must be finite and in \[0, inf\)"),
        (lambda: LSI2(0.5, -1.0), r"t_l must be in \[0, inf\)"),
        (lambda: LSI2(0.5, 0.3, advance=1.5), r"advance must be an integer in \[0, inf\)"),
        (lambda: LSI2(0.5, 0.3, advance=-2), r"advance must be in \[0, inf\)"),
        (lambda: LSI2(0.5, 0.3, filter="butter"), r"filter must be one of"),
        (lambda: LSI2(0.5, 0.3, passes=0), r"passes must be in \[1, inf\)"),
        (lambda: LSI2([0.5, np.nan], 0.3), r"gamma"),
        (lambda: PType(np.inf), r"gamma"),
        (lambda: QFilteredPType(0.5, 0.0), r"cutoff_hz must be in \(0, inf\)"),
        (lambda: QFilteredPType(0.5, 1.0, order=0), r"order must be in \[1, 12\]"),
        (lambda: SingleIntegration(0.5, np.nan), r"t_l"),
    ],
)
def test_bad_parameters_raise_with_range(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_update_time_validation() -> None:
    with pytest.raises(ValueError, match=r"cutoff_hz must be in \(0, 50\) Hz"):
        QFilteredPType(0.5, 60.0).update(U_FF, U_FB, dt=DT)
    with pytest.raises(ValueError, match="gamma has 2 entries but the signal has 3 axes"):
        LSI2([0.1, 0.2], 0.3).update(U_FF, U_FB)
    with pytest.raises(ValueError, match="same shape"):
        PType(0.1).update(U_FF, U_FB[:, :2])
    with pytest.raises(ValueError, match=r"dt must be in \(0, inf\)"):
        PType(0.1).update(U_FF, U_FB, dt=0.0)


# ---------------------------------------------------------------------------------------------
# norm-optimal ILC on an identified lifted model
# ---------------------------------------------------------------------------------------------
def _z_like_pair(loop, noise: float = 0.001):
    t = np.arange(3001) * DT
    y_d = loop.z_like_reference(t)
    rng = np.random.default_rng(5)
    _, fb0 = loop(np.zeros_like(t), y_d)
    fb0 = fb0 + noise * rng.normal(size=t.size)
    ff1 = LSI2(0.5, 0.3, advance=40).update(np.zeros_like(t), fb0, DT)
    _, fb1 = loop(ff1, y_d)
    fb1 = fb1 + noise * rng.normal(size=t.size)
    return loop, y_d, np.zeros_like(t), fb0, ff1, fb1


def test_identified_impulse_response_matches_G_c(linear_loop) -> None:
    from ilc.design import identify_impulse_response

    loop, _, ff0, fb0, ff1, fb1 = _z_like_pair(linear_loop)
    model = identify_impulse_response(ff0, fb0, ff1, fb1, DT, length=8.0)
    w = np.array([0.3, 1.0, 2.0, 3.0, 5.0])
    # an 8 s FIR covers this loop's settling (slowest pole 0.72 rad/s): measured ≤ 1.1 % error
    np.testing.assert_array_less(np.abs(model.response(w)[:, 0] / loop.G_c(w) - 1), 0.03)
    x = RNG.normal(size=3001)
    v = RNG.normal(size=3001)
    assert np.dot(model.apply(x, 0), v) == pytest.approx(np.dot(x, model.apply_adjoint(v, 0)))  # adjoint
    with pytest.raises(ValueError, match="same feedforward"):
        identify_impulse_response(ff1, fb1, ff1, fb1, DT)
    with pytest.raises(ValueError, match="length must be"):
        identify_impulse_response(ff0, fb0, ff1, fb1, DT, length=100.0)


def test_norm_optimal_learns_fast_and_monotonically_on_the_identified_model(linear_loop) -> None:
    import ilc
    from ilc.design import identify_impulse_response
    from ilc.laws import NormOptimal

    loop, y_d, ff0, fb0, ff1, fb1 = _z_like_pair(linear_loop)
    model = identify_impulse_response(ff0, fb0, ff1, fb1, DT, length=8.0)
    law = NormOptimal(model, weight=1e-2)
    h = ilc.run(lambda u: loop(u, y_d), ilc.ConstantRule(0.0, 0.0), 3, shape=3001, law=lambda s: law)
    fb_norm = np.linalg.norm(h.u_fb, axis=1)
    assert np.all(np.diff(fb_norm) < 0)
    assert h.sigma[3] < 0.03 * h.sigma[0]  # measured 0.014; the paper's rule is at 0.30 after 3
    with pytest.raises(ValueError, match=r"weight must be in \(0, inf\)"):
        NormOptimal(model, weight=0.0)
    with pytest.raises(ValueError, match="differs from the model's dt"):
        law.update(ff0, fb0, dt=0.02)
    with pytest.raises(ValueError, match="model has 1 axes"):
        law.update(U_FF, U_FB, dt=DT)
    with pytest.raises(ValueError, match="ImpulseModel"):
        NormOptimal(model=None)  # type: ignore[arg-type]
