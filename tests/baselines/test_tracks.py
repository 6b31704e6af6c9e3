"""The track environment (reward = the benchmark's score), the rule families, the statistics."""

from __future__ import annotations

import numpy as np
import pytest

from odv_env import splits
from odv_env.tracks import DIVERGED_RATIO, make_track_env

from baselines import stats
from baselines.episodes import run_track_episode
from baselines.rules import FAMILIES, untuned


def test_the_undiscounted_return_is_one_minus_the_final_score_and_k_is_drawn_in_its_range():
    env = make_track_env(horizon=(3, 6), split="train", gamma_range=(0.0, 1.4), t_l_range=(0.1, 1.0))
    ks = []
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        assert obs.shape == (27,) and env.observation_space.contains(obs) and obs[-2] == info["track_iterations"]
        total, done, steps = 0.0, False, 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
            total, done, steps = total + reward, terminated or truncated, steps + 1
        assert obs[-1] == info["track_iterations"] - steps
        assert total == pytest.approx(1.0 - info["rho"], abs=1e-12)
        ks.append(steps)
    assert all(3 <= k <= 6 for k in ks)
    again = make_track_env(horizon=(3, 6), split="train")
    assert [again.reset(seed=s)[1]["track_iterations"] for s in range(4)] == ks  # seeded


def test_a_diverged_episode_scores_the_divergence_ratio():
    from baselines.tuners import make_schedule_tuner
    from odv_env.tracks import TRACKS

    tuner = make_schedule_tuner("constant:2,0")

    for scenario in range(6):
        e = run_track_episode(tuner, TRACKS["long"], "train", scenario, 1)
        if e.diverged:
            assert e.final == DIVERGED_RATIO and e.curve()[-1] == DIVERGED_RATIO
            break
    else:
        pytest.skip("no divergence met on these scenarios")


def test_the_shift_reaches_the_running_vehicle_at_its_pass():
    event = splits.ShiftEvent(at_pass=2, kind="friction", factor=0.6)
    env = make_track_env(iterations=3, shift=event, split="train", scenario=1)
    env.reset(seed=0)
    base = env.unwrapped
    before = base.scenario.config.vehicle.friction_coefficient
    env.step(np.zeros(2, dtype=np.float32))
    assert base._trial.config.vehicle.friction_coefficient == before  # pass 1: unchanged
    env.step(np.zeros(2, dtype=np.float32))
    assert base._trial.config.vehicle.friction_coefficient == pytest.approx(0.6 * before)


def test_every_family_builds_and_plays_a_short_episode():
    for name, family in FAMILIES.items():
        if name == "norm-optimal":
            continue
        x = [(lo + hi) / 2 for lo, hi in family.bounds]
        e = run_track_episode(family.make(x), "short", "train", 0, 3)
        assert len(e.rho) == 11 or e.diverged, name
    paper = run_track_episode(untuned("paper"), "short", "train", 0, 3)
    again = run_track_episode(untuned("paper"), "short", "train", 0, 3)
    assert paper.rho == again.rho  # deterministic


def test_the_schedules_follow_their_formulas():
    from baselines.rules import GeometricRule, PhaseRule, StochasticApproximationRule

    history = [None] * 3  # update 3
    assert GeometricRule(0.8, 0.5, 0.3).next_settings(history).gamma[0] == pytest.approx(0.2)
    assert StochasticApproximationRule(2.0, 1.0, 0.3).next_settings(history).gamma[0] == pytest.approx(0.5)
    assert StochasticApproximationRule(20.0, 0.0, 0.3).next_settings(history).gamma[0] == pytest.approx(1.4)
    rule = PhaseRule(0.9, 0.1, 2, 0.25, 0.3)
    assert rule.next_settings([None] * 2).gamma[0] == 0.9 and rule.next_settings(history).gamma[0] == 0.25


# --------------------------------------------------------------------------------------- statistics


def test_the_estimates_agree_with_rliable_and_a_constant_has_a_point_interval():
    from rliable import metrics

    rng = np.random.default_rng(0)
    a = rng.random((5, 10))
    est = stats.interval_estimates({"a": a, "c": np.full((1, 10), 0.3)}, reps=200)
    assert est["a"]["iqm"]["value"] == pytest.approx(metrics.aggregate_iqm(a))
    assert est["a"]["mean"]["value"] == pytest.approx(a.mean())
    assert est["a"]["iqm"]["ci95"][0] < est["a"]["iqm"]["value"] < est["a"]["iqm"]["ci95"][1]
    assert est["c"]["mean"]["ci95"] == pytest.approx([0.3, 0.3])
    assert stats.interval_estimates({"a": a}, reps=200) == stats.interval_estimates({"a": a}, reps=200)  # seeded


def test_probability_of_improvement_holm_cvar_and_the_verdict():
    low, high = np.full((3, 8), 0.2), np.full((1, 8), 0.4)
    assert stats.probability_of_improvement(low, high, reps=100)["value"] == pytest.approx(1.0)
    assert stats.probability_of_improvement(high, low, reps=100)["value"] == pytest.approx(0.0)
    assert stats.probability_of_improvement(low, low, reps=100)["value"] == pytest.approx(0.5)
    assert stats.holm([0.01, 0.04, 0.03, 0.5]) == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert stats.cvar(list(range(1, 11))) == 10 and stats.cvar(list(range(1, 21))) == 19.5
    # the same 10 % tail for 16 and 80 episodes: 1.6 of 16 (the worst, 0.6 of the next), 8 of 80
    assert stats.cvar(list(range(1, 17))) == pytest.approx((16 + 0.6 * 15) / 1.6)
    assert stats.cvar(list(range(1, 81))) == pytest.approx(np.mean(range(73, 81)))
    assert stats.cvar([3.0, 1.0, 2.0]) == 3.0  # fewer than 10 values: the worst
    assert stats.verdict(-0.02, 0.01, (-0.03, -0.011)) == "learned better"
    assert stats.verdict(0.05, 0.01, (0.03, 0.07)) == "learned worse"
    assert stats.verdict(-0.005, 0.001, (-0.008, -0.002)) == "equivalent"  # significant but within the margin
    assert stats.verdict(0.003, 0.9, (-0.002, 0.014)) == "inconclusive"  # the interval crosses the margin
    assert stats.verdict(-0.2, 0.2, (-0.5, 0.1)) == "inconclusive"
    p = stats.paired(low, high)
    assert p["mean_difference"] == pytest.approx(-0.2) and p["learned_better_share"] == 1.0 and p["p_value"] < 0.05


# ------------------------------------------------------------------------------------------ tuning


def test_a_tiny_search_tunes_within_its_bounds_and_picks_on_validation(monkeypatch):
    from baselines import tuning

    monkeypatch.setattr(tuning, "FINALISTS", 2)
    result = tuning.tune_family("constant", "short", budget=12, train_scenarios=2, validation_scenarios=1)
    (g_lo, g_hi), (t_lo, t_hi) = FAMILIES["constant"].bounds
    assert g_lo <= result["params"]["gamma"] <= g_hi and t_lo <= result["params"]["t_l"] <= t_hi
    assert result["validation_score"] == min(f["validation_score"] for f in result["finalists"])
    assert result["train_episodes"] >= 12 and result["validation_episodes"] == 2


def test_a_stale_rule_cache_warns_and_is_used_anyway(tmp_path):
    from baselines import tuning
    from baselines.io import write_json

    entry = {"family": "constant", "track": "short", "params": {"gamma": 0.5, "t_l": 0.2}, "x": [0.5, 0.2],
             "validation_score": 0.2}
    path = write_json(tmp_path / "tuned.json", {"key": {"code": "another"}, "results": {"short/constant": entry}})
    said = []
    results, stale = tuning.load_tuned(path, said.append)
    assert stale and "tune-rules" in said[0] and tuning.tuned_for(results, "stress", "constant") == entry
    write_json(path, {"key": tuning.search_key(), "results": {"short/constant": entry}})
    assert tuning.load_tuned(path, said.append)[1] is False and len(said) == 1
    with pytest.raises(FileNotFoundError, match="tune-rules"):
        tuning.load_tuned(tmp_path / "missing.json")
    with pytest.raises(KeyError, match="no entry for long/sa.*tune-rules"):  # a cache cut short names what is missing
        tuning.tuned_for(results, "long", "sa")


def test_probability_of_improvement_matches_rliables_point_and_has_a_scenario_interval():
    rng = np.random.default_rng(3)
    x, y = rng.random((5, 12)), rng.random((1, 12))
    p = stats.probability_of_improvement(x, y, reps=300)
    assert p["value"] == pytest.approx(p["per_scenario_mean"])
    assert p["ci95"][0] < p["value"] < p["ci95"][1]
