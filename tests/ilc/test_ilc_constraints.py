"""Constrained learning: Bounds, the input mask, and the one learning step (ilc.Learner) on a linear plant."""

from __future__ import annotations

import numpy as np
import pytest

import ilc
from ilc import Bounds, Constrained, Divergence, Learner


def test_bounds_project_per_axis_and_check_their_input() -> None:
    b = Bounds((-1.0, -2.0), (1.0, 2.0))
    u = np.array([[3.0, -3.0], [0.5, 0.5]])
    np.testing.assert_array_equal(b(u), [[1.0, -2.0], [0.5, 0.5]])
    np.testing.assert_array_equal(Bounds(-1, 1)(np.array([2.0, -0.5])), [1.0, -0.5])
    with pytest.raises(ValueError, match="lower <= upper"):
        Bounds(1.0, -1.0)
    with pytest.raises(ValueError, match="axes"):
        Bounds((-1, -1, -1), (1, 1, 1))(np.zeros((4, 2)))


def test_constrained_update_is_feasible_and_equals_the_law_inside_the_bounds() -> None:
    law = ilc.LSI2(gamma=0.5, t_l=0.05, advance=2)
    rng = np.random.default_rng(0)
    u_ff, u_fb = 0.1 * rng.standard_normal((200, 2)), 0.1 * rng.standard_normal((200, 2))
    wide = Constrained(law, Bounds(-10, 10)).update(u_ff, u_fb)
    np.testing.assert_array_equal(wide, law.update(u_ff, u_fb))
    tight = Constrained(law, Bounds(-0.05, 0.05)).update(u_ff, 100 * u_fb)
    assert np.all(np.abs(tight) <= 0.05)
    projector = Constrained(law, lambda u: np.clip(u, 0.0, None)).update(u_ff, u_fb)
    assert np.all(projector >= 0)


def test_the_mask_takes_masked_feedback_out_of_the_laws_input() -> None:
    law = ilc.PType(gamma=1.0)
    u_fb = np.ones((10, 3))
    mask = np.ones(10, dtype=bool)
    mask[3:6] = False
    out = Constrained(law).update(np.zeros((10, 3)), u_fb, mask=mask)
    np.testing.assert_array_equal(out[:, 0], np.where(mask, 1.0, 0.0))
    with pytest.raises(ValueError, match="mask"):
        Constrained(law).update(np.zeros((10, 3)), u_fb, mask=np.ones(9, dtype=bool))


def _saturating_plant(limit: float, n: int = 300):
    """A discretised first-order plant y' = u_ff + u_fb - y under P feedback, whose input saturates at
    ``limit``; the reference asks for more than the limit in the middle, where error cannot be learned away."""
    t = np.arange(n) * 0.01
    reference = np.where((t > 1.0) & (t < 2.0), 3.0, 0.5)

    def trial(u_ff: np.ndarray):
        y, error, u_fb, saturated = 0.0, np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
        for k in range(n):
            error[k] = reference[k] - y
            u_fb[k] = 2.0 * error[k]
            command = u_fb[k] + u_ff[k]
            saturated[k] = abs(command) > limit
            y += 0.01 * 5.0 * (np.clip(command, -limit, limit) - y)
        return error, u_fb, saturated

    return trial


def test_the_unconstrained_update_winds_up_where_the_constrained_one_does_not() -> None:
    trial = _saturating_plant(limit=1.5)
    rule = ilc.ConstantRule(0.5, 0.05, advance=5, filter="filtfilt", passes=2)
    free = ilc.run(trial, rule, 60, shape=300)
    bounded = ilc.run(trial, rule, 60, shape=300,
                      learner=Learner(constraint=Bounds(-1.5, 1.5), mask_saturated=True))
    assert np.abs(free[-1].u_ff).max() > 2 * np.abs(free[20].u_ff).max()  # wind-up: it keeps growing
    assert np.abs(bounded[-1].u_ff).max() <= 1.5
    assert bounded[-1].sigma <= 1.01 * bounded[20].sigma


def test_run_loops_over_the_learning_step() -> None:
    trial = _saturating_plant(limit=10.0)
    rule = ilc.PaperRule()
    learner = Learner(constraint=Bounds(-5, 5), mask_saturated=True, divergence=Divergence(sigma_factor=3))
    history = ilc.run(trial, rule, 4, shape=300, learner=learner)
    by_hand = learner.start(trial, np.zeros(300))
    for _ in range(4):
        record = learner.step(by_hand, trial, rule.next_settings(by_hand))
        assert record is by_hand[-1]
    np.testing.assert_array_equal(history.sigma, by_hand.sigma)
    assert history[1].saturated is not None and history[1].settings == rule.next_settings(history[:1])
    with pytest.raises(ValueError, match="not both"):
        ilc.run(trial, rule, 1, shape=300, learner=learner, divergence_factor=2.0)


def test_divergence_rules_stop_the_run_and_say_why() -> None:
    trial = _saturating_plant(limit=100.0)
    h = ilc.run(trial, ilc.ConstantRule(60.0, 0.0), 5, shape=300,
                learner=Learner(divergence=Divergence(sigma_factor=2.0)))
    assert h.diverged and "σ grew past 2" in h.reason and h.diverged_at == len(h) - 1
    h = ilc.run(trial, ilc.ConstantRule(60.0, 0.0), 5, shape=300,
                learner=Learner(divergence=Divergence(max_abs_error=10.0)))
    assert h.diverged and "|error| beyond 10" in h.reason
    with pytest.raises(RuntimeError, match="diverged"):
        Learner().step(h, trial, ilc.Settings(0.5, 0.0, 0))
