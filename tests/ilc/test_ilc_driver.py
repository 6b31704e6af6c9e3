"""Tests of ilc.run / History: convergence to the plant inverse on a static plant (eq. (5)),
divergence handling, accessors, law factories, and the package boundary (no vehicle imports)."""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest

import ilc
from ilc import ConstantRule, History, PaperRule, PType, Settings, run

DT = 0.01
N = 1000
T = np.arange(N) * DT
Y_D = np.column_stack([np.sin(2 * np.pi * T / 10), 0.5 * (1 - np.cos(2 * np.pi * T / 10)), 0.2 * T])


def static_loop(g=(2.0, 1.0, 0.5), k=(1.5, 3.0, 2.0), y_d=Y_D):
    """y = g·u, u = u_ff + u_fb, u_fb = k·e, e = y_d - y (solved algebraically). G_c = gk/(1+gk)."""
    g, k = np.asarray(g), np.asarray(k)

    def trial(u_ff):
        e = (y_d - g * u_ff) / (1 + g * k)
        return e, k * e

    return trial, g, k


def test_static_plant_converges_to_the_plant_inverse_eq5() -> None:
    trial, g, k = static_loop()
    h = run(trial, ConstantRule(gamma=1.0, t_l=0.0), 30, shape=Y_D.shape)
    np.testing.assert_allclose(h[-1].u_ff, Y_D / g, atol=1e-9)
    # eq. (6) with H = 1 (T_L = 0): σ shrinks by exactly ρ = |1 - G_c| = 1/(1+gk) each iteration
    ratio = h.sigma[1:11] / h.sigma[:10]  # (later σ's reach rounding level)
    np.testing.assert_allclose(ratio, np.broadcast_to(1 / (1 + g * k), ratio.shape), rtol=1e-6)


def test_static_plant_with_lsi2_learns_the_smooth_inverse() -> None:
    trial, g, _ = static_loop()
    h = run(trial, ConstantRule(gamma=0.8, t_l=0.2), 40, shape=Y_D.shape)
    # y_d is slow next to H's band (T_L = 0.2 s): the fixed point is the inverse up to tiny residue
    np.testing.assert_allclose(h[-1].u_ff, Y_D / g, atol=2e-3)
    assert np.all(h.sigma[-1] < 1e-2 * h.sigma[0])
    assert h.learning_curve_metrics().monotone.all()


def test_history_records_and_accessors() -> None:
    trial, _, _ = static_loop()
    h = run(trial, PaperRule(), 5, shape=Y_D.shape)
    assert isinstance(h, History) and len(h) == 6 and h.iterations == 5 and not h.diverged
    assert h.sigma.shape == (6, 3) and h.rms.shape == (6, 3) and h.max_abs.shape == (6, 3)
    assert h.u_ff.shape == (6, N, 3) and h.u_fb.shape == (6, N, 3) and h.error.shape == (6, N, 3)
    assert h.settings[0] is None and all(isinstance(s, Settings) for s in h.settings[1:])
    assert h.settings[1].gamma[0] == 0.5 and h.settings[2].gamma[0] == 0.25
    assert [r.iteration for r in h] == list(range(6)) and h[0].dt == DT
    np.testing.assert_array_equal(h[0].u_ff, 0.0)  # feedback-only first trial
    np.testing.assert_allclose(h.sigma[3], np.std(h[3].error, axis=0))
    with pytest.raises(ValueError):
        h[2].u_ff[0, 0] = 1.0  # records are read-only
    m = h.learning_curve_metrics("rms", iterations=5)
    assert m.auc.shape == (3,) and not m.diverged


def test_law_factory_and_explicit_u_ff0() -> None:
    trial, g, k = static_loop()
    u0 = 0.5 * Y_D / g
    h = run(trial, ConstantRule(gamma=0.7, t_l=0.3), 3, u_ff0=u0, law=lambda s: PType(s.gamma, s.advance))
    np.testing.assert_array_equal(h[0].u_ff, u0)
    np.testing.assert_allclose(h[1].u_ff, u0 + 0.7 * h[0].u_fb)  # t_l ignored by the P-type law


def test_one_dimensional_signals() -> None:
    trial, g, _ = static_loop(g=2.0, k=1.0, y_d=Y_D[:, 0])
    h = run(trial, ConstantRule(1.0, 0.05), 20, shape=N)
    assert h.sigma.shape == (21,) and h.u_ff.shape == (21, N)
    assert h.sigma[-1] < 1e-3 * h.sigma[0]


def test_non_finite_error_stops_and_marks_divergence() -> None:
    calls = []

    def trial(u_ff):
        calls.append(1)
        e = np.full_like(u_ff, np.nan if len(calls) == 3 else 0.1)
        return e, e

    h = run(trial, ConstantRule(0.5, 0.0), 10, shape=(50, 2))
    assert h.diverged and h.diverged_at == 2 and len(h) == 3 and len(calls) == 3
    assert "non-finite" in h.reason
    m = h.learning_curve_metrics(iterations=10)
    assert m.diverged and m.iterations == 10


def test_divergence_factor() -> None:
    trial, _, _ = static_loop()
    # γ = 5 with G_c ≈ 0.75..0.86 gives ρ ≈ 2.8..3.3: σ triples each iteration
    h = run(trial, ConstantRule(5.0, 0.0), 20, shape=Y_D.shape, divergence_factor=10.0)
    assert h.diverged and h.diverged_at == 3 and len(h) == 4 and "10×" in h.reason


def test_driver_validation() -> None:
    trial, _, _ = static_loop()
    with pytest.raises(ValueError, match="pass u_ff0 or shape"):
        run(trial, ConstantRule(0.5, 0.1), 2)
    with pytest.raises(ValueError, match=r"iterations must be in \[0, inf\)"):
        run(trial, ConstantRule(0.5, 0.1), -1, shape=Y_D.shape)
    with pytest.raises(ValueError, match="u_fb must match u_ff"):
        run(lambda u: (u, u[:, :2]), ConstantRule(0.5, 0.1), 1, shape=Y_D.shape)
    with pytest.raises(TypeError, match="must return Settings"):
        run(trial, type("Bad", (), {"next_settings": lambda self, h: 0.5})(), 1, shape=Y_D.shape)
    assert len(run(trial, ConstantRule(0.5, 0.1), 0, shape=Y_D.shape)) == 1


def test_ilc_never_imports_the_vehicle_or_the_baselines() -> None:
    root = pathlib.Path(ilc.__file__).parent
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            for name in names:
                top = name.split(".")[0]
                assert top in {"numpy", "scipy", "numba", "__future__", "math", "collections", "dataclasses", "typing", "functools"}, (
                    f"{path.name} imports {name}"
                )
