"""The vehicle simulator: kinematics identities, the closed loop's behaviour, determinism, drivers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import curve_fit

import odv_env
from odv_env import zcommands as zc
from odv_env.kinematics import body_twist_from_wheels, wheel_setpoints
from odv_env.params import OuterLoopParams, SensorParams, SimConfig, VehicleParams, WheelControlParams

QUIET = SimConfig(sensor=SensorParams(position_noise_m=0.0, orientation_noise_rad=0.0))

# ------------------------------------------------------------------ kinematics

twists = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.6, 0.6))  # inside the 2 m/s limit


@settings(deadline=None)  # the first example may load or compile the numba kernel
@given(twists)
def test_inverse_then_forward_kinematics_recovers_the_twist(twist):
    # Exactly up to the zero-speed band, where a wheel keeps its angle and realises only the
    # command's component along it: within 2e-3 for a 1 mm/s band, within the band for the default.
    fine = WheelControlParams(zero_speed_m_s=1e-3)
    angles, speeds, scale = wheel_setpoints(twist, wheels=fine)
    assert scale == 1.0  # inside the speed limit
    np.testing.assert_allclose(body_twist_from_wheels(angles, speeds), twist, atol=2e-3)
    angles, speeds, _ = wheel_setpoints(twist)
    band = WheelControlParams().zero_speed_m_s
    error = body_twist_from_wheels(angles, speeds) - np.asarray(twist)
    assert np.all(np.abs(error[:2]) <= band) and abs(error[2]) <= band / 0.85


def test_the_exact_twist_is_recovered_when_every_wheel_moves():
    twist = (0.7, -0.4, 0.3)
    angles, speeds, _ = wheel_setpoints(twist)
    assert np.all(np.abs(speeds) > 0.1)
    np.testing.assert_allclose(body_twist_from_wheels(angles, speeds), twist, atol=1e-12)


def test_a_steering_change_past_90_degrees_flips_the_wheel_and_reverses_its_speed():
    angles, speeds, _ = wheel_setpoints((1.0, 0.0, 0.0))
    np.testing.assert_allclose(angles, 0.0)
    np.testing.assert_allclose(speeds, 1.0)
    # Now ask for motion at 135 degrees: the shortest turn is -45 degrees with the speed reversed.
    direction = math.radians(135.0)
    flipped, reversed_speeds, _ = wheel_setpoints((math.cos(direction), math.sin(direction), 0.0), angles)
    np.testing.assert_allclose(flipped, math.radians(-45.0), atol=1e-12)
    np.testing.assert_allclose(reversed_speeds, -1.0, atol=1e-12)
    # A change under 90 degrees turns without flipping.
    direction = math.radians(60.0)
    turned, forward, _ = wheel_setpoints((math.cos(direction), math.sin(direction), 0.0), angles)
    np.testing.assert_allclose(turned, direction, atol=1e-12)
    np.testing.assert_allclose(forward, 1.0, atol=1e-12)


def test_a_wheel_keeps_its_angle_at_zero_speed():
    previous = np.linspace(-1.0, 1.0, 6)
    angles, speeds, _ = wheel_setpoints((0.0, 0.0, 0.0), previous)
    np.testing.assert_array_equal(angles, previous)
    np.testing.assert_array_equal(speeds, 0.0)
    # below the zero-speed band it keeps its angle and drives the command's component along it
    slow = (0.03, 0.02, 0.0)
    angles, speeds, _ = wheel_setpoints(slow, previous)
    np.testing.assert_array_equal(angles, previous)
    np.testing.assert_allclose(speeds, 0.03 * np.cos(previous) + 0.02 * np.sin(previous), atol=1e-15)


@settings(deadline=None)
@given(st.tuples(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.floats(-4.0, 4.0)).filter(
    lambda t: math.hypot(t[0], t[1]) + abs(t[2]) * 0.85 > 2.5))
def test_desaturation_keeps_the_direction_of_motion(twist):
    # with a 1 mm/s zero-speed band: a wheel near the instantaneous centre of rotation that falls in
    # the default 5 cm/s band realises only its command's component along its angle (tested above)
    vehicle = VehicleParams()
    angles, speeds, scale = wheel_setpoints(twist, vehicle=vehicle, wheels=WheelControlParams(zero_speed_m_s=1e-3))
    assert scale < 1.0
    assert np.max(np.abs(speeds)) == pytest.approx(vehicle.wheel_speed_max_m_s)
    np.testing.assert_allclose(body_twist_from_wheels(angles, speeds), scale * np.asarray(twist), atol=1e-9)


# ------------------------------------------------------------------ closed loop


def test_pi_loop_error_goes_to_zero_on_a_long_straight_ramp():
    # The paper chose PI "to achieve zero steady-state error for ramp inputs".
    ramp = zc.trajectory("translate(40, 0, 1);")
    result = odv_env.simulate_pass(ramp, config=QUIET)
    late = result.t > result.t[-1] - 5.0
    assert np.max(np.abs(result.error[:-1][late[:-1]]), axis=0)[0] < 1e-3
    # ... while a P-only loop keeps a steady lag of v / kp on the same ramp.
    p_only = QUIET.replace(outer=OuterLoopParams(kp_per_s=(2.5,) * 3, ki_per_s2=(0.0,) * 3))
    lagging = odv_env.simulate_pass(ramp, config=p_only)
    assert np.mean(lagging.error[-400:-1, 0]) == pytest.approx(1.0 / 2.5, rel=0.05)


def _integrator_with_lag(t, gain, tau):
    """Step response of gain / (s (tau s + 1)) to a unit velocity command."""
    return gain * (t - tau * (1.0 - np.exp(-t / tau)))


@pytest.mark.parametrize("axis, size", [(0, 0.5), (1, 0.5), (2, 0.3)])
def test_open_loop_response_is_an_integrator_with_a_unity_gain_low_pass(axis, size):
    # The paper: "the open-loop system seen by the outer-loop controller looks like a single
    # integrator with a unity-gain low-pass filter". Open the loop and command a velocity step.
    hold = zc.trajectory("spininplace(90, 10);")  # the reference is ignored: the loop is open
    open_loop = QUIET.replace(outer=OuterLoopParams(kp_per_s=(0.0,) * 3, ki_per_s2=(0.0,) * 3))
    u_ff = np.zeros((hold.n, 3))
    u_ff[:, axis] = size
    result = odv_env.simulate_pass(hold, u_ff, config=open_loop)
    t, x = result.t[:400], result.true_pose[:400, axis] - result.true_pose[0, axis]
    (gain, tau), _ = curve_fit(_integrator_with_lag, t, x / size, p0=(1.0, 0.1))
    residual = x / size - _integrator_with_lag(t, gain, tau)
    assert gain == pytest.approx(1.0, abs=0.03)  # unity gain
    assert 0.02 < tau < 0.4  # a real but short lag (seconds)
    assert np.sqrt(np.mean(residual ** 2)) < 0.02 * np.max(np.abs(x / size))


def test_pi_only_zpath_errors_are_of_the_order_of_table_1():
    sigma = odv_env.simulate_pass(odv_env.zpath()).sigma()
    paper = {"x": 0.1852, "y": 0.1057, "theta_deg": 0.1436}
    for axis, value in paper.items():
        assert 0.5 < sigma[axis] / value < 2.0, (axis, sigma[axis])


def test_with_the_computed_torque_feedforward_the_largest_errors_sit_at_the_corners():
    config = SimConfig(outer=OuterLoopParams(computed_torque_ff=True))
    result = odv_env.simulate_pass(odv_env.zpath(), config=config)
    for axis in range(2):
        t_max = result.t[np.argmax(np.abs(result.error[:, axis]))]
        assert min(abs(t_max - 10.0), abs(t_max - 20.0)) < 2.0


# (the sub-step convergence and the wheel loops' sampling rate: tests/odv_env/test_vehicle_physics.py)


# ------------------------------------------------------------------ robustness and determinism


def _random_script(rng: np.random.Generator, n_commands: int) -> list:
    commands = []
    for _ in range(n_commands):
        kind = rng.integers(5)
        x, y = rng.uniform(-20, 20, 2)
        v = rng.uniform(0.2, 2.5)
        heading = rng.uniform(-360, 360)
        sweep = rng.choice([-1, 1]) * rng.uniform(10, 270)
        commands.append([
            zc.Translate(x, y, v), zc.TranslateWithSpin(x, y, v, heading),
            zc.CurveWithSpin(x, y, sweep, v, heading), zc.CurveWithFixedOrientation(x, y, sweep, v),
            zc.SpinInPlace(heading, rng.uniform(5, 90)),
        ][kind])
    return commands


def _walkable(commands):
    try:
        return zc.trajectory(commands)
    except zc.ZCommandError:  # a random command that happens to go nowhere
        return None


def test_no_nan_over_long_random_command_sequences():
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 4:
        trajectory = _walkable(_random_script(rng, 8))
        if trajectory is None or trajectory.n > 20000:
            continue
        u_ff = rng.normal(0.0, 0.5, (trajectory.n, 3))  # an erratic learner must not break it either
        result = odv_env.simulate_pass(trajectory, u_ff, seed=checked)
        for name in ("pose", "true_pose", "error", "u_fb", "command", "wheel_angle", "wheel_speed"):
            assert np.all(np.isfinite(getattr(result, name))), name
        checked += 1


def test_same_seed_same_numbers_other_seed_other_noise():
    a = odv_env.simulate_pass(odv_env.zpath(), seed=7)
    b = odv_env.simulate_pass(odv_env.zpath(), seed=7)
    c = odv_env.simulate_pass(odv_env.zpath(), seed=8)
    np.testing.assert_array_equal(a.error, b.error)
    assert not np.array_equal(a.error, c.error)


def test_stepping_through_a_pass_gives_the_numbers_of_the_whole_pass():
    trajectory = odv_env.zpath()
    u_ff = np.random.default_rng(3).normal(0.0, 0.05, (trajectory.n, 3))
    whole = odv_env.simulate_pass(trajectory, u_ff, seed=5)
    stepper = odv_env.PassStepper(trajectory, seed=5)
    for k in range(trajectory.n):
        row = stepper.step(u_ff[k])
        np.testing.assert_array_equal(row["error"], whole.error[k])
    stepped = stepper.result()
    for name in ("pose", "true_pose", "error", "u_fb", "command", "wheel_angle", "wheel_speed"):
        np.testing.assert_array_equal(getattr(stepped, name), getattr(whole, name))


def test_batched_passes_equal_single_passes():
    trajectory = odv_env.zpath()
    rng = np.random.default_rng(4)
    u_ff = rng.normal(0.0, 0.05, (3, trajectory.n, 3))
    configs = [SimConfig(), SimConfig(vehicle=VehicleParams(mass_kg=800.0)),
               SimConfig(outer=OuterLoopParams(computed_torque_ff=True))]
    seeds = [11, 12, 13]
    batch = odv_env.simulate_batch(trajectory, u_ff, configs, seeds)
    for i in range(3):
        single = odv_env.simulate_pass(trajectory, u_ff[i], configs[i], seeds[i])
        np.testing.assert_array_equal(batch[i].error, single.error)
        np.testing.assert_array_equal(batch[i].wheel_speed, single.wheel_speed)


def test_bad_inputs_get_clear_errors():
    trajectory = odv_env.zpath()
    with pytest.raises(ValueError, match=r"u_ff must have shape \(3001, 3\)"):
        odv_env.simulate_pass(trajectory, np.zeros((10, 3)))
    u_ff = np.zeros((trajectory.n, 3))
    u_ff[17, 1] = np.nan
    with pytest.raises(ValueError, match=r"index \(17, 1\)"):
        odv_env.simulate_pass(trajectory, u_ff)
    with pytest.raises(ValueError, match="mass_kg must be finite and > 0"):
        VehicleParams(mass_kg=-1.0)
    with pytest.raises(ValueError, match=r"substeps must be an integer in \[1, 1000\]"):
        SimConfig(substeps=0)
    with pytest.raises(ValueError, match="three finite numbers"):
        odv_env.PassStepper(trajectory).step([0.0, math.inf, 0.0])


@settings(max_examples=20, deadline=None)
@given(st.floats(400.0, 1000.0), st.floats(0.5, 1.0), st.floats(0.0, 0.02))
def test_perturbed_vehicles_stay_finite_on_the_zpath(mass, friction, noise):
    config = SimConfig(vehicle=VehicleParams(mass_kg=mass, friction_coefficient=friction),
                       sensor=SensorParams(position_noise_m=noise))
    result = odv_env.simulate_pass(odv_env.zpath(), config=config)
    assert np.all(np.isfinite(result.error))
    assert np.max(np.abs(result.error[:, :2])) < 3.0


def test_the_rotated_steering_cosines_stay_those_of_the_steering_angles():
    # The kernel rotates each wheel's heading (cos, sin) pair, and the chassis', instead of
    # recomputing them (speed); over a long pass with two full turns of the wheels they must not
    # drift from the angles, and the relative columns must be those of heading - theta.
    from odv_env import kernel

    trajectory = zc.trajectory("curvewithspin(0, 5, 1440, 1.5, 720);")
    stepper = odv_env.PassStepper(trajectory)
    stepper.run(np.zeros((trajectory.n, 3)))
    wheel, body = stepper.wheel, stepper.body
    assert np.min(np.abs(wheel[:, kernel.W_HEADING])) > 2 * np.pi
    np.testing.assert_allclose(wheel[:, kernel.W_COS_HEADING], np.cos(wheel[:, kernel.W_HEADING]), atol=1e-10)
    np.testing.assert_allclose(wheel[:, kernel.W_SIN_HEADING], np.sin(wheel[:, kernel.W_HEADING]), atol=1e-10)
    np.testing.assert_allclose(wheel[:, kernel.W_ANGLE], wheel[:, kernel.W_HEADING] - body[kernel.B_THETA], atol=1e-12)
    np.testing.assert_allclose(wheel[:, kernel.W_COS], np.cos(wheel[:, kernel.W_ANGLE]), atol=1e-10)
    np.testing.assert_allclose(wheel[:, kernel.W_SIN], np.sin(wheel[:, kernel.W_ANGLE]), atol=1e-10)
    np.testing.assert_allclose(body[[kernel.B_COS, kernel.B_SIN]],
                               [np.cos(body[kernel.B_THETA]), np.sin(body[kernel.B_THETA])], atol=1e-10)
