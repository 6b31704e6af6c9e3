"""Tests of ilc.metrics: per-pass σ / RMS / max and learning-curve scores."""

from __future__ import annotations

import numpy as np
import pytest

from ilc.metrics import (
    auc,
    iterations_to_half,
    learning_curve_metrics,
    mean_ci,
    normalised_curve,
    pass_metrics,
)


def test_pass_metrics_per_axis() -> None:
    e = np.column_stack([np.full(100, 2.0), np.r_[np.ones(50), -np.ones(50)], np.linspace(-3, 1, 100)])
    m = pass_metrics(e)
    np.testing.assert_allclose(m.sigma, [0.0, 1.0, np.std(e[:, 2])])
    np.testing.assert_allclose(m.rms, [2.0, 1.0, np.sqrt(np.mean(e[:, 2] ** 2))])
    np.testing.assert_allclose(m.max_abs, [2.0, 1.0, 3.0])
    assert pass_metrics(e[:, 1]).sigma.shape == ()


def test_geometric_curve_scores() -> None:
    rho = 0.5
    curve = 0.2 * rho ** np.arange(6)
    m = learning_curve_metrics(curve)
    assert m.final == pytest.approx(0.2 / 32) and m.final_normalised == pytest.approx(1 / 32)
    assert m.iterations_to_half == 1 and m.monotone and not m.diverged and m.iterations == 5
    # the mean of ρ^i over i = 1..K: ρ(1 - ρ^K) / ((1 - ρ) K)
    assert m.auc == pytest.approx(rho * (1 - rho**5) / ((1 - rho) * 5))


def test_auc_is_the_mean_ratio_over_the_learning_iterations() -> None:
    assert auc([1.0, 0.5, 0.25]) == pytest.approx(0.375)  # one definition: the benchmark's too


def test_flat_and_never_halving_curve() -> None:
    curve = np.column_stack([np.ones(5), [1.0, 0.8, 0.7, 0.65, 0.6]])
    np.testing.assert_allclose(auc(curve), [1.0, np.mean([0.8, 0.7, 0.65, 0.6])])
    assert np.all(np.isnan(iterations_to_half(curve)))


def test_diverged_run_is_padded_no_better_than_not_learning() -> None:
    curve = np.array([1.0, 0.5, 0.4, np.nan])
    norm = normalised_curve(curve, iterations=6)
    np.testing.assert_allclose(norm, [1.0, 0.5, 0.4, 1.0, 1.0, 1.0, 1.0])
    m = learning_curve_metrics(curve, iterations=6)
    assert m.diverged and m.final == pytest.approx(0.4) and m.final_normalised == 1.0
    assert m.iterations_to_half == 1
    # a run that blew up above its start is padded with where it stopped
    np.testing.assert_allclose(normalised_curve([1.0, 3.0, np.inf], iterations=3), [1.0, 3.0, 3.0, 3.0])


def test_rising_curve_is_not_monotone() -> None:
    assert not learning_curve_metrics([1.0, 0.5, 0.6]).monotone


def test_mean_ci() -> None:
    m, (lo, hi) = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5
    half = 3.182446305284263 * np.std([1, 2, 3, 4], ddof=1) / 2  # t(0.975, 3)
    assert (lo, hi) == pytest.approx((2.5 - half, 2.5 + half))
    assert np.isnan(mean_ci([1.0])[1][0])
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\)"):
        mean_ci([1.0, 2.0], level=1.5)
