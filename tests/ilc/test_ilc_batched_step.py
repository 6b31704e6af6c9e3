"""The batched learning step: ``ilc.lsi2_update`` on stacks and ``ilc.next_feedforwards`` over many
runs give, bit for bit, what each run's own update gives (a batched environment relies on it)."""

from __future__ import annotations

import numpy as np
import pytest

import ilc
from ilc.laws import lsi2_update

DT = 0.01


def _record(rng: np.random.Generator, n: int, saturated: bool = False) -> ilc.History:
    history = ilc.History(dt=DT)
    sat = rng.random(n) < 0.05 if saturated else None
    out = (rng.standard_normal((n, 3)), np.cumsum(rng.standard_normal((n, 3)), axis=0) * 0.01)
    ilc.Learner().record(history, rng.standard_normal((n, 3)) * 0.1, None, out + ((sat,) if saturated else ()))
    return history


@pytest.mark.parametrize("filter, edge", [("filtfilt", "odd"), ("filtfilt", "fitted"), ("eq4", "odd"),
                                          ("eq4", "fitted")])
def test_lsi2_update_of_a_stack_is_each_runs_update(filter: str, edge: str) -> None:
    rng = np.random.default_rng(3)
    B, n = 5, 400
    u_ff, u_fb = rng.standard_normal((B, n, 3)), rng.standard_normal((B, n, 3))
    gamma = rng.uniform(0, 1.5, (B, 3))
    t_l = rng.choice([0.0, 0.01, 0.105, 0.295, 1.0], (B, 3))
    steps = rng.integers(0, 60, (B, 3))
    stacked = lsi2_update(u_ff, u_fb, gamma, t_l, steps, DT, filter, None, edge)
    for b in range(B):
        law = ilc.LSI2(tuple(gamma[b]), tuple(t_l[b]), tuple(int(s) for s in steps[b]), filter=filter, edge=edge)
        np.testing.assert_array_equal(stacked[b], law.update(u_ff[b], u_fb[b], DT))
        # and each axis on its own, through the public filters (one home for the boxcar passes)
        for j in range(3):
            if filter == "filtfilt":
                learned = ilc.boxcar_filtfilt(u_fb[b, :, j], ilc.boxcar_length(t_l[b, j], DT), edge=edge)
            else:
                learned = ilc.lsi2(u_fb[b, :, j], ilc.samples(t_l[b, j], DT), edge=edge)
            want = u_ff[b, :, j] + gamma[b, j] * ilc.advance(learned, int(steps[b, j]))
            np.testing.assert_allclose(stacked[b, :, j], want, rtol=0, atol=1e-12)


def test_lsi2_update_refuses_a_filter_longer_than_the_signal() -> None:
    with pytest.raises(ValueError, match="boxcar length N of 201 samples, more than the signal's n=100"):
        lsi2_update(np.zeros((1, 100, 3)), np.zeros((1, 100, 3)), np.ones((1, 3)), np.full((1, 3), 1.0),
                    np.zeros((1, 3), int), DT, "filtfilt")


def test_next_feedforwards_equals_every_runs_own_step() -> None:
    rng = np.random.default_rng(8)
    bounds = ilc.Bounds((-0.3, -0.2, -0.5), (0.3, 0.2, 0.5))
    learners = [ilc.Learner(), ilc.Learner(constraint=bounds, mask_saturated=True),
                ilc.Learner(constraint=ilc.Bounds(-0.1, 0.1)), ilc.Learner(law=lambda s: ilc.PType(s.gamma, s.advance)),
                ilc.Learner(constraint=lambda u: np.tanh(u), mask_saturated=True), ilc.Learner(constraint=bounds)]
    histories = [_record(rng, 300 if i != 5 else 250, saturated=True) for i in range(len(learners))]
    settings = [ilc.Settings(rng.uniform(0, 1, 3), rng.choice([0.05, 0.295], 3), rng.integers(0, 40, 3), "filtfilt",
                             edge="fitted" if i % 2 else "odd") for i in range(len(learners))]
    batched = ilc.next_feedforwards(learners, histories, settings)
    for learner, history, s, u in zip(learners, histories, settings, batched):
        np.testing.assert_array_equal(u, learner.next_feedforward(history, s))
    # the box-constrained runs are feasible
    assert np.all(np.abs(batched[2]) <= 0.1) and np.all(np.abs(batched[1]) <= np.array([0.3, 0.2, 0.5]))
    with pytest.raises(ValueError, match="one learner, history and settings per run"):
        ilc.next_feedforwards(learners[:2], histories, settings)
