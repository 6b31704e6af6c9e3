"""The constrained learning loop on the vehicle (the ILC-core acceptance): no wind-up over 500
iterations of the Z-path, no false divergence on a fast, heavy, sharp-reversal path, short paths,
and the saturation flags the kernel reports."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import odv_env
from odv_env import SimConfig, VehicleParams, kernel

ILC = "ODV-ZPathILC-v0"
_STUDY = Path(__file__).resolve().parents[2] / "scripts" / "constrained_update_study.py"
_spec = importlib.util.spec_from_file_location("constrained_update_study", _STUDY)
study = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study)
fast_reversal_script = study.fast_reversal_script  # the README's study and this test share one path
PAPER_T_L = 0.295


def test_the_papers_settings_do_not_wind_up_over_500_iterations():
    env = gym.make(ILC, iterations=500)
    env.reset(seed=0)
    u = env.unwrapped
    first, later = u.settings_to_action(0.5, PAPER_T_L), u.settings_to_action(0.25, PAPER_T_L)
    for i in range(500):
        obs, reward, terminated, truncated, info = env.step(first if i == 0 else later)
        assert not terminated, info["reason"]
    sigma = u.history.sigma
    # σ of one pass fluctuates by about ±3 % with the sensor noise, so compare 20-pass means
    # (iterations 41-60 against 481-500); x and y still improve, θ stays within 2 %
    assert np.all(sigma[481:].mean(axis=0) <= 1.05 * sigma[41:61].mean(axis=0)), (sigma[50], sigma[500])
    u_max = [float(np.max(np.abs(u.history[i].u_ff))) for i in (100, 500)]
    assert u_max[1] <= 1.10 * u_max[0], u_max
    bounds = odv_env.feedforward_bounds(u.scenario.config)
    assert np.all(np.abs(u.history[-1].u_ff) <= np.asarray(bounds.upper))


def test_a_constant_setting_on_a_fast_heavy_reversing_path_learns_without_terminating():
    v = VehicleParams()
    heavy = SimConfig(vehicle=v.replace(mass_kg=1.6 * v.mass_kg, yaw_inertia_kg_m2=1.6 * v.yaw_inertia_kg_m2))
    env = gym.make(ILC, script=fast_reversal_script(), config=heavy, iterations=50)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    action = u.settings_to_action(0.7, 0.145)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(action)
        assert not terminated, info["reason"]
    sigma = u.history.sigma
    assert np.all(sigma[-1] < sigma[0]), sigma[[0, -1]]
    # the paper's unconstrained update winds the feedforward up far past anything the wheels can do
    paper = gym.make(ILC, script=fast_reversal_script(), config=heavy, iterations=20, update="paper")
    paper.reset(seed=0)
    for _ in range(20):
        paper.step(action)
    assert np.max(np.abs(paper.unwrapped.history[-1].u_ff)) > 5.0


def test_a_path_shorter_than_the_filter_caps_t_l():
    env = gym.make(ILC, script="translate(1.99,0,1);", iterations=2)
    env.reset(seed=0)
    n = env.unwrapped.trajectory.n
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.settings_to_action(0.5, 1.0))
    assert not terminated
    applied = info["settings"]["t_l"][0]
    assert applied < 1.0 and 2 * applied / 0.01 + 1 == pytest.approx(n)


def test_passes_report_where_the_actuators_saturated():
    traj = odv_env.zpath()
    calm = odv_env.simulate_pass(traj, config=SimConfig(), seed=0)
    # the start from rest at speed saturates the drive motors; the command rarely asks for more than
    # 2 m/s (1.4 % of the periods: with the calibrated 2.5 cm sensor noise the command jitters by
    # about 5 cm/s, so at the first corner, where it peaks near the limit, scattered periods touch it)
    assert np.any(calm.saturation[:50] & kernel.SAT_DRIVE_FORCE)
    assert np.mean(calm.saturation & kernel.SAT_WHEEL_SPEED) < 0.02
    pushed = np.zeros((traj.n, 3))
    pushed[:100, 0] = 3.0  # a feedforward beyond the wheel speed limit must be desaturated
    result = odv_env.simulate_pass(traj, pushed, config=SimConfig(), seed=0)
    assert np.all(result.saturation[5:100] & kernel.SAT_WHEEL_SPEED) and result.saturated[5:100].all()
    slippery = SimConfig(vehicle=VehicleParams(friction_coefficient=0.05))
    assert np.any(odv_env.simulate_pass(traj, config=slippery, seed=0).saturation & kernel.SAT_FRICTION)
    batch = odv_env.simulate_batch(traj, pushed[None], seeds=[0])
    np.testing.assert_array_equal(batch[0].saturation, result.saturation)


def test_feedforward_bounds_follow_the_vehicle():
    b = odv_env.feedforward_bounds(SimConfig(vehicle=VehicleParams(wheel_speed_max_m_s=1.5)))
    assert b.upper[0] == b.upper[1] == 1.5 and b.upper[2] == pytest.approx(1.5 / 0.85)
