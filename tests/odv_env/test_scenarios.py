"""Scenarios: the paper split, the generated splits, determinism, validity, held-out ranges (the
protocol's gaps and the sealing are in tests/baselines/test_protocol.py)."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import odv_env
from odv_env import scenarios as sc
from odv_env import zcommands as zc

FIVE = {"translate", "translatewithspin", "curvewithspin", "curvewithfixedorientation", "spininplace"}
TRAIN_SAMPLE = range(200)


def _speeds(commands) -> list[float]:
    return [c.velocity for c in commands if hasattr(c, "velocity")]


def test_the_paper_split_is_the_zpath_on_the_default_vehicle():
    s = sc.make_scenario("paper")
    assert s == sc.make_scenario("paper", 0)
    assert s.name == "paper" and s.script == odv_env.ZPATH_SCRIPT and s.config == odv_env.SimConfig()
    np.testing.assert_array_equal(s.trajectory().pose, odv_env.zpath().pose)
    with pytest.raises(ValueError, match="one scenario"):
        sc.make_scenario("paper", 1)


def test_the_same_index_gives_the_same_scenario_and_another_index_another():
    a, b = sc.make_scenario("train", 12), sc.make_scenario("train", 12)
    assert a == b and a.name == "train-12"
    assert sc.make_scenario("train", 13).script != a.script
    assert sc.make_scenario("test", 0).script != sc.make_scenario("train", 0).script


def test_a_generator_picks_an_index_deterministically():
    a = sc.make_scenario("train", np.random.default_rng(5))
    b = sc.make_scenario("train", np.random.default_rng(5))
    assert a == b
    assert a == sc.make_scenario("train", a.index)  # a random scenario is still "scenario i"
    t = sc.make_scenario("test", np.random.default_rng(5))
    assert 0 <= t.index < sc.TEST_SIZE


def test_the_test_list_is_fixed_and_indexable():
    first = sc.test_scenarios(20)
    assert [s.name for s in first] == [f"test-{i}" for i in range(20)]
    assert first == [sc.make_scenario("test", i) for i in range(20)]
    assert len(sc.test_scenarios()) == sc.TEST_SIZE
    # Pinned: scenario i of test must be the same for everyone, in every release.
    digest = hashlib.sha256("".join(s.script + repr(s.factors) for s in first[:5]).encode()).hexdigest()
    assert digest[:16] == PINNED_TEST_DIGEST


PINNED_TEST_DIGEST = "f7293895bcebdb28"  # sha256 of the first five test scenarios (benchmark protocol v2: fresh entropy,
# two groups)


@pytest.mark.parametrize("split,which", [("nope", 0), ("test", sc.TEST_SIZE), ("test", -1), ("train", -3),
                                         ("train", None), ("train", 1.5), ("train", True)])
def test_bad_splits_and_indices_get_clear_errors(split, which):
    with pytest.raises(ValueError, match="split|index"):
        sc.make_scenario(split, which)


@pytest.mark.parametrize("split,indices", [("train", TRAIN_SAMPLE), ("validation", range(40)),
                                           ("test", range(sc.TEST_SIZE)), ("stress", range(40))])
def test_every_script_is_valid_uses_all_five_commands_and_keeps_to_its_split(split, indices):
    for i in indices:
        r = sc.ranges_for(split, i)
        s = sc.make_scenario(split, i)
        commands = zc.parse(s.script)
        assert {c.name for c in commands} == FIVE
        assert len(commands) in r.n_commands
        traj = s.trajectory()  # raises if invalid
        assert _within(traj.duration, r.duration_s, 0.1)
        assert all(_within(v, r.speed_m_s, 1e-3) for v in _speeds(commands))
        for name, factor in s.factors:
            if name == "sensor_noise":
                assert _within(factor, r.noise_factor)
            elif name == "markov_time_constant_s":
                assert _within(factor, r.markov_time_constant_s) and s.config.sensor.model == "gauss-markov"
                assert s.config.sensor.markov_time_constant_s == factor
            elif name == "markov_ratio":
                assert _within(factor, r.markov_ratio)
                assert s.config.sensor.markov_position_m == pytest.approx(factor * s.config.sensor.position_noise_m)
            else:
                assert _within(abs(math.log(factor)), r.factor_log, 1e-12)


def _within(value, bands, tol=0.0):
    return any(lo - tol <= value <= hi + tol for lo, hi in bands)


@pytest.mark.parametrize("group", ["test-interp", "test-extrap"])
def test_train_and_test_ranges_are_disjoint(group):
    train, test = sc.SPLIT_RANGES["train"], sc.SPLIT_RANGES[group]
    assert not set(train.n_commands) & set(test.n_commands)
    for field in ("duration_s", "speed_m_s", "corner_deg", "radius_m", "travel_spin_deg_s",
                  "spin_in_place_deg_s", "factor_log", "noise_factor", "markov_time_constant_s", "markov_ratio"):
        for lo_a, hi_a in getattr(train, field):
            for lo_b, hi_b in getattr(test, field):
                assert hi_a < lo_b or hi_b < lo_a, field
    # and so are the drawn scenarios: no train speed falls in a test band, none of test's in train's
    test_bands = test.speed_m_s
    for i in TRAIN_SAMPLE:
        assert not any(_within(v, test_bands) for v in _speeds(zc.parse(sc.make_scenario("train", i).script)))
    for s in sc.test_scenarios():
        assert not any(_within(v, train.speed_m_s) for v in _speeds(zc.parse(s.script)))


def test_train_reaches_both_sides_of_test():
    speeds = [v for i in TRAIN_SAMPLE for v in _speeds(zc.parse(sc.make_scenario("train", i).script))]
    assert min(speeds) < 1.0 and max(speeds) > 1.35


def test_the_perturbations_reach_the_vehicle():
    s = sc.make_scenario("test", 4)
    factors = dict(s.factors)
    base = odv_env.SimConfig()
    assert s.config.vehicle.mass_kg == pytest.approx(base.vehicle.mass_kg * factors["mass_kg"])
    assert s.config.vehicle.drive_mass_kg == pytest.approx(base.vehicle.drive_mass_kg * factors["drive_mass_kg"])
    assert s.config.wheels.steer_kp_n_m_per_rad == pytest.approx(
        base.wheels.steer_kp_n_m_per_rad * factors["steer_kp_n_m_per_rad"])
    assert s.config.sensor.position_noise_m == pytest.approx(base.sensor.position_noise_m * factors["sensor_noise"])
    for name in ("longitudinal_stiffness_n", "cornering_stiffness_n_per_rad"):  # one factor, the tyre's
        assert getattr(s.config.vehicle, name) == pytest.approx(getattr(base.vehicle, name) * factors["tyre_stiffness"])
    assert s.config.outer == base.outer  # the operator's loop is not part of the scenario


@pytest.mark.parametrize("split", ["train", "validation", "test", "stress"])
def test_both_noise_models_are_drawn_in_the_generated_splits(split):
    models = [sc.make_scenario(split, i).config.sensor.model for i in range(40)]
    assert 10 <= models.count("gauss-markov") <= 30 and set(models) == {"white", "gauss-markov"}
    assert sc.make_scenario("paper").config.sensor.model == "white"


@pytest.mark.parametrize("split,indices", [("train", range(40)), ("validation", range(20)),
                                           ("test", range(sc.TEST_SIZE))])
def test_the_vehicle_stays_finite_and_on_track_on_every_scenario(split, indices):
    for i in indices:
        s = sc.make_scenario(split, i)
        r = odv_env.simulate_pass(s.trajectory(), None, s.config, seed=i)
        assert np.all(np.isfinite(r.true_pose)) and np.all(np.isfinite(r.u_fb))
        assert np.max(np.abs(r.error[:, :2])) < 2.0, s.name


@settings(max_examples=40, deadline=None)
@given(st.integers(0, sc.TRAIN_SIZE - 1))
def test_any_train_index_gives_a_valid_script(index):
    s = sc.make_scenario("train", index)
    assert {c.name for c in zc.parse(s.script)} == FIVE
    assert _within(s.trajectory().duration, sc.SPLIT_RANGES["train"].duration_s, 0.1)


def test_custom_scenarios_and_episode_options():
    rng = np.random.default_rng(0)
    custom = sc.Scenario.custom("translate(5,0,1);")
    assert custom.trajectory().n == 501 and custom.config == odv_env.SimConfig()
    with pytest.raises(zc.ZCommandError):
        sc.Scenario.custom("translate(5,0);")
    with pytest.raises(TypeError):
        sc.Scenario.custom("translate(5,0,1);", config={"mass": 1})
    s = sc.episode_scenario("paper", None, None, None, {"split": "test", "scenario": 3}, rng)
    assert s.name == "test-3"
    s = sc.episode_scenario("test", 3, None, None, {"script": "translate(5,0,1);"}, rng)
    assert s.name == "test-3+custom" and s.config == sc.make_scenario("test", 3).config
    assert sc.episode_scenario("train", None, None, None, None, np.random.default_rng(1)) == \
        sc.episode_scenario("train", None, None, None, {}, np.random.default_rng(1))
    with pytest.raises(ValueError, match="unknown reset option"):
        sc.episode_scenario("paper", None, None, None, {"vehicle": 1}, rng)
    with pytest.raises(ValueError, match="split"):
        sc.episode_scenario("paper", None, None, None, {"split": "val"}, rng)
    assert sc.episode_scenario("paper", None, None, None, {"split": "validation", "scenario": 2}, rng).name == \
        "validation-2"
