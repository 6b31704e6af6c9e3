"""Sensor-noise models (white, Gauss-Markov), the parameters' source markers, and batched learning runs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import ilc
import odv_env
from odv_env import SensorParams, SimConfig
from odv_env import params as P
from odv_env.sensors import draw_noise, gauss_markov


def test_white_noise_is_the_seeded_standard_normals_scaled():
    s = SensorParams()
    noise = draw_noise(s, 500, 0.01, [3, 1])
    expected = np.random.default_rng([3, 1]).standard_normal((500, 3)) * [s.position_noise_m, s.position_noise_m,
                                                                          s.orientation_noise_rad]
    np.testing.assert_array_equal(noise, expected)
    out = np.empty((500, 3))
    assert draw_noise(s, 500, 0.01, [3, 1], out=out) is out
    np.testing.assert_array_equal(out, expected)
    for bad in (np.empty((500, 3), dtype=np.float32), np.empty((3, 500)).T, np.empty((500, 3))[::-1]):
        with pytest.raises(ValueError, match=r"out must be a writeable, C-contiguous float64 array of shape \(500, 3\)"):
            draw_noise(s, 500, 0.01, [3, 1], out=bad)


def test_gauss_markov_noise_adds_a_stationary_exponentially_correlated_error():
    s = SensorParams(model="gauss-markov", position_noise_m=0.0, orientation_noise_rad=0.0,
                     markov_position_m=0.02, markov_orientation_rad=0.001, markov_time_constant_s=0.5)
    n, dt = 400_000, 0.01
    noise = draw_noise(s, n, dt, 7)
    phi = math.exp(-dt / 0.5)
    np.testing.assert_allclose(noise.std(axis=0), [0.02, 0.02, 0.001], rtol=0.03)  # stationary from the start
    np.testing.assert_allclose(noise[:2000].std(axis=0) / noise.std(axis=0), 1.0, rtol=0.35)
    for lag in (1, 50):  # autocorrelation phi^lag
        r = np.mean(noise[lag:] * noise[:-lag], axis=0) / noise.var(axis=0)
        np.testing.assert_allclose(r, phi ** lag, atol=0.02)
    # the white part comes first from the generator: gauss-markov = the white model's numbers + the process
    both = dataclasses.replace(s, position_noise_m=0.005, orientation_noise_rad=1e-4)
    white = dataclasses.replace(both, model="white")
    correlated = draw_noise(both, 1000, dt, 9) - draw_noise(white, 1000, dt, 9)
    rng = np.random.default_rng(9)
    rng.standard_normal((1000, 3))
    np.testing.assert_allclose(correlated, gauss_markov(rng.standard_normal((1000, 3)), dt, 0.5, [0.02, 0.02, 0.001]),
                               atol=1e-15)


def test_same_seed_same_noise_for_both_models_and_the_pass_uses_it():
    config = SimConfig(sensor=SensorParams(model="gauss-markov"))
    a = odv_env.simulate_pass(odv_env.zpath(), config=config, seed=4)
    b = odv_env.simulate_pass(odv_env.zpath(), config=config, seed=4)
    np.testing.assert_array_equal(a.error, b.error)
    np.testing.assert_allclose(a.pose - a.true_pose, draw_noise(config.sensor, a.t.size, 0.01, 4), rtol=0, atol=1e-14)


def test_bad_sensor_parameters_get_clear_errors():
    with pytest.raises(ValueError, match=r"SensorParams.model must be one of \('white', 'gauss-markov'\)"):
        SensorParams(model="pink")
    with pytest.raises(ValueError, match="markov_time_constant_s must be finite and > 0"):
        SensorParams(markov_time_constant_s=0.0)
    with pytest.raises(ValueError, match="markov_position_m must be finite and >= 0"):
        SensorParams(markov_position_m=-1.0)


def test_parameters_are_real_numbers_and_flags_are_bools():
    with pytest.raises(ValueError, match=r"VehicleParams.mass_kg must be finite and > 0 \(a real number\), got True"):
        P.VehicleParams(mass_kg=True)
    for cls, name in ((P.OuterLoopParams, "anti_windup"), (P.OuterLoopParams, "computed_torque_ff"),
                      (P.WheelControlParams, "cosine_scaling")):
        with pytest.raises(ValueError, match=f"{cls.__name__}.{name} must be True or False, got 'false'"):
            cls(**{name: "false"})
    for number in (np.float32(680.0), np.float64(680.0), np.int64(680)):  # a number: stored as Python's
        vehicle = P.VehicleParams(mass_kg=number)
        assert type(vehicle.mass_kg) in (int, float) and vehicle.mass_kg == 680.0
    with pytest.raises(ValueError, match="SimConfig.substeps must be an integer in"):
        P.SimConfig(substeps=True)
    assert type(P.SimConfig(substeps=np.int64(4)).substeps) is int
    with pytest.raises(ValueError, match="SensorParams.markov_time_constant_s must be finite and > 0"):
        P.SensorParams(markov_time_constant_s=True)
    import enum

    class Count(enum.IntEnum):
        SIX = 6

    assert type(P.VehicleParams(mass_kg=Count.SIX).mass_kg) is int  # an int subclass is stored as an int
    with pytest.raises(ValueError, match="mass_kg must be finite and > 0"):
        P.VehicleParams(mass_kg=np.longdouble(680.0))  # more than double precision: not what the kernel takes
    outer = P.OuterLoopParams(kp_per_s=(np.float32(2.0), 2, np.float64(4.5)))
    assert outer.kp_per_s == (2.0, 2, 4.5) and all(type(v) in (int, float) for v in outer.kp_per_s)
    with pytest.raises(ValueError, match="OuterLoopParams.kp_per_s must be three finite values >= 0"):
        P.OuterLoopParams(kp_per_s=(1.0, "2", 3.0))
    assert P.OuterLoopParams(anti_windup=np.bool_(False)).anti_windup is False


def test_every_parameter_is_marked_sourced_estimate_or_design():
    fields = P.parameter_fields()
    assert len(fields) > 30
    for f in fields:
        assert f.source in P.SOURCES, f.path
        if f.source == "sourced":
            assert f.ref, f.path
    estimated = P.estimated_fields()
    assert "vehicle.cornering_stiffness_n_per_rad" in estimated and "outer.kp_per_s" in estimated
    assert "vehicle.gravity_m_s2" not in estimated and "wheels.cosine_scaling" not in estimated


def test_scaling_one_parameter():
    base = SimConfig()
    c = P.scaled(base, "outer.kp_per_s", 0.8)
    assert c.outer.kp_per_s == tuple(0.8 * k for k in base.outer.kp_per_s) and c.vehicle == base.vehicle
    c = P.scaled(base, "vehicle.wheel_positions_m", 1.25)
    np.testing.assert_allclose(c.vehicle.wheel_positions_m, 1.25 * np.asarray(base.vehicle.wheel_positions_m))
    with pytest.raises(KeyError, match="'vehicle.nope' is not a SimConfig parameter"):
        P.scaled(base, "vehicle.nope", 2.0)
    with pytest.raises(TypeError, match="not numeric"):
        P.scaled(base, "sensor.model", 2.0)


def test_batched_learning_runs_equal_the_runs_on_their_own():
    traj = odv_env.zpath()
    configs = [SimConfig(), SimConfig(vehicle=SimConfig().vehicle.replace(mass_kg=800.0))]
    histories = odv_env.run_ilc_batch(traj, configs, ilc.PaperRule(), 2, seeds=[0, 5], learner=ilc.Learner())
    for config, seed, batched in zip(configs, (0, 5), histories):
        alone = ilc.run(odv_env.Trial(traj, config, seed=seed), ilc.PaperRule(), 2, shape=(traj.n, 3),
                        dt=traj.dt, learner=ilc.Learner())
        np.testing.assert_array_equal(batched.u_ff, alone.u_ff)
        np.testing.assert_array_equal(batched.error, alone.error)
        np.testing.assert_array_equal([r.saturated for r in batched], [r.saturated for r in alone])
    with pytest.raises(ValueError, match="one per config"):
        odv_env.run_ilc_batch(traj, configs, ilc.PaperRule(), 1, seeds=[0, 1, 2])


def test_a_failing_batched_run_raises_once_in_the_caller_with_no_thread_tracebacks(monkeypatch):
    import threading

    uncaught = []
    monkeypatch.setattr(threading, "excepthook", uncaught.append)  # what prints a thread's uncaught error

    class Failing:
        def next_settings(self, history):
            raise ValueError("no settings today")

    with pytest.raises(ValueError, match="no settings today"):
        odv_env.run_ilc_batch(odv_env.zpath(), [SimConfig()] * 3, Failing(), 1, learner=ilc.Learner())
    assert uncaught == []
