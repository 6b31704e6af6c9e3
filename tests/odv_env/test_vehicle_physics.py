"""The vehicle model's physics pinned against analytic results: angular momentum with the steering
reaction, a free-rolling wheel, the friction ellipse, the motors' torque-speed line, load transfer,
scrub torque; the integration's convergence and the wheel loops' own sampling rate."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import odv_env
from odv_env import kernel
from odv_env import zcommands as zc
from odv_env.params import SensorParams, SimConfig, VehicleParams, WheelControlParams, load_transfer_coefficients, \
    static_wheel_loads

QUIET = SimConfig(sensor=SensorParams(position_noise_m=0.0, orientation_noise_rad=0.0))


def _state(config: SimConfig, dt: float = 0.01):
    """Parameter vector and a chassis at rest at the origin with its wheels forward and at rest."""
    p, wheel_pos = kernel.pack_params(config, dt)
    body = np.zeros(kernel.N_BODY_STATE)
    body[kernel.B_COS] = 1.0
    wheel = kernel.initial_wheel_state(len(wheel_pos))
    return p, wheel_pos, body, wheel


def _substeps(p, wheel_pos, body, wheel, count: int) -> int:
    h = p[kernel.P_DT] / p[kernel.P_SUBSTEPS]
    flags = 0
    for _ in range(count):
        flags |= kernel._physics_substep(h, p, wheel_pos, body, wheel)
    return flags


# ------------------------------------------------------------------ momentum and the steering reaction


def test_angular_momentum_is_conserved_without_ground_forces():
    # The vehicle lifted off the ground (friction 0: no tyre force, no scrub torque), following the
    # Z-path's commands: the steering motors turn the wheels through the corners, and their torque
    # reacts on the chassis. The total angular momentum J_c omega + I_s sum(omega + rate_i) about the
    # vertical stays at its initial zero to round-off, so the chassis counter-rotates.
    v = VehicleParams(friction_coefficient=0.0)
    config = QUIET.replace(vehicle=v)
    traj = odv_env.zpath()
    stepper = odv_env.PassStepper(traj, config)
    j_chassis = v.yaw_inertia_kg_m2 - v.n_wheels * v.steer_inertia_kg_m2
    momentum, omega, steering, turned = [], [], [], 0.0
    last = stepper.wheel[:, kernel.W_ANGLE].copy()
    for _ in range(traj.n):
        stepper.step(np.zeros(3))
        w = stepper.wheel
        total = j_chassis * stepper.body[kernel.B_OMEGA] + v.steer_inertia_kg_m2 * np.sum(w[:, kernel.W_YAW_RATE])
        # the same from the encoders' relative rates: J omega + I_s sum(rate_i)
        relative = v.yaw_inertia_kg_m2 * stepper.body[kernel.B_OMEGA] + v.steer_inertia_kg_m2 * np.sum(
            w[:, kernel.W_ANGLE_RATE])
        momentum.append((total, relative))
        omega.append(stepper.body[kernel.B_OMEGA])
        steering.append(v.steer_inertia_kg_m2 * np.sum(w[:, kernel.W_ANGLE_RATE]))
        turned += np.sum(np.abs(w[:, kernel.W_ANGLE] - last))
        last = w[:, kernel.W_ANGLE].copy()
    momentum = np.array(momentum)
    assert turned > 4 * math.pi  # the wheels did steer (several turns in all),
    assert np.max(np.abs(steering)) > 0.1  # their angular momentum relative to the chassis (kg m^2/s),
    assert np.max(np.abs(omega)) > 1e-4  # and the chassis turned the other way (0 without the reaction)
    assert np.max(np.abs(momentum)) < 1e-12 * traj.n, np.max(np.abs(momentum))


def test_steering_against_a_lifted_chassis_reaches_the_motors_loaded_speed():
    # All six steering motors at full command, the chassis free to turn: the relative rate r obeys
    # r' = (T (1 - r / r0) - c r) (1/I_s + 6/J_c), so it settles at T / (T / r0 + c), and the
    # chassis turns the other way with omega = -6 I_s r / J (zero total momentum).
    v = VehicleParams(friction_coefficient=0.0)
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    wheel[:, kernel.W_STEER_CMD] = 1e6
    _substeps(p, wheel_pos, body, wheel, 4000)  # 10 s
    t, r0, c = v.steer_torque_max_n_m, v.steer_no_load_rate_rad_s, v.steer_damping_n_m_s
    rate = wheel[:, kernel.W_YAW_RATE] - body[kernel.B_OMEGA]
    np.testing.assert_allclose(rate, t / (t / r0 + c), rtol=1e-9)
    assert body[kernel.B_OMEGA] == pytest.approx(-6 * v.steer_inertia_kg_m2 * rate[0] / v.yaw_inertia_kg_m2, rel=1e-9)


# ------------------------------------------------------------------ tyre


def test_a_free_rolling_wheel_takes_the_chassis_speed_and_keeps_momentum():
    # Coasting straight ahead with the drives off, no rolling resistance, wheels still: the tyres
    # spin the rims up until nothing slips. Rims and chassis only push on each other, so
    # m v + m_drive sum(u) is conserved and the common final speed is m v0 / (m + 6 m_drive).
    v = VehicleParams(rolling_damping_n_per_m_s=0.0)
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    body[kernel.B_VX] = 1.0
    _substeps(p, wheel_pos, body, wheel, 2000)
    final = v.mass_kg * 1.0 / (v.mass_kg + 6 * v.drive_mass_kg)
    np.testing.assert_allclose(wheel[:, kernel.W_SPEED], final, rtol=1e-9)
    assert body[kernel.B_VX] == pytest.approx(final, rel=1e-9)
    assert abs(body[kernel.B_VY]) < 1e-12 and abs(body[kernel.B_OMEGA]) < 1e-12
    # and rolling on, free, it keeps that speed: no slip, no force
    _substeps(p, wheel_pos, body, wheel, 400)
    assert body[kernel.B_VX] == pytest.approx(final, rel=1e-12)


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 60.0, 90.0, 135.0, 200.0, 300.0])
def test_a_sliding_tyre_force_lies_on_the_friction_ellipse(direction_deg):
    # The chassis sliding at 3 m/s in some direction over wheels that point forward and do not
    # turn: every tyre saturates, its force (F_long, F_lat) on the ellipse
    # (F_long / mu F_z)^2 + (F_lat / (r mu F_z))^2 = 1, in the direction of its unsaturated force.
    v = VehicleParams(cg_height_m=0.0, lateral_friction_ratio=0.7)
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    d = math.radians(direction_deg)
    body[kernel.B_VX], body[kernel.B_VY] = 3.0 * math.cos(d), 3.0 * math.sin(d)
    flags = _substeps(p, wheel_pos, body, wheel, 1)
    assert flags & kernel.SAT_FRICTION
    f_long, f_lat = v.mass_kg * body[kernel.B_AX] / 6, v.mass_kg * body[kernel.B_AY] / 6  # per wheel
    cap = v.friction_coefficient * v.mass_kg * v.gravity_m_s2 / 6
    assert (f_long / cap) ** 2 + (f_lat / (v.lateral_friction_ratio * cap)) ** 2 == pytest.approx(1.0, abs=1e-12)
    # unsaturated: F_long = C_kappa (0 - v_long) / D, F_lat = -C_alpha v_lat / D with D = max(|v_long|, v_low)
    v_long, v_lat = 3.0 * math.cos(d), 3.0 * math.sin(d)
    denominator = max(abs(v_long), v.tyre_low_speed_m_s)
    linear = np.array([-v.longitudinal_stiffness_n * v_long, -v.cornering_stiffness_n_per_rad * v_lat]) / denominator
    assert f_long * linear[1] - f_lat * linear[0] == pytest.approx(0.0, abs=1e-9 * cap * np.linalg.norm(linear))
    assert np.dot([f_long, f_lat], linear) > 0


def test_below_saturation_the_slip_forces_are_linear_in_slip_ratio_and_angle():
    v = VehicleParams(cg_height_m=0.0)
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    body[kernel.B_VX], body[kernel.B_VY] = 1.5, 0.03  # slip angle 0.02 rad
    wheel[:, kernel.W_SPEED] = 1.5 * 1.01  # slip ratio 0.01 / 1.01 (over the rim speed)
    flags = _substeps(p, wheel_pos, body, wheel, 1)
    assert not flags & kernel.SAT_FRICTION
    f_long, f_lat = v.mass_kg * body[kernel.B_AX] / 6, v.mass_kg * body[kernel.B_AY] / 6
    assert f_long == pytest.approx(v.longitudinal_stiffness_n * 0.015 / 1.515, rel=1e-12)
    assert f_lat == pytest.approx(-v.cornering_stiffness_n_per_rad * 0.03 / 1.515, rel=1e-12)


def test_static_loads_and_load_transfer_balance_the_vehicle():
    v = VehicleParams()
    loads = static_wheel_loads(v)
    np.testing.assert_allclose(loads, v.mass_kg * v.gravity_m_s2 / 6)  # symmetric hexagon
    per_a = load_transfer_coefficients(v)
    xy = np.asarray(v.wheel_positions_m)
    mh = v.mass_kg * v.cg_height_m
    # the loads' moments balance the inertial force -m a at the centre of mass's height; no net load
    np.testing.assert_allclose(per_a.sum(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(xy.T @ per_a, [[-mh, 0.0], [0.0, -mh]], atol=1e-9)
    # on the hexagon of radius R: dF_z,i = -m h (a_x x_i + a_y y_i) / (3 R^2)
    np.testing.assert_allclose(per_a, -mh * xy / (3 * 0.85 ** 2), atol=1e-9)
    np.testing.assert_allclose(load_transfer_coefficients(v.replace(cg_height_m=0.0)), 0.0)


def test_a_tyre_saturates_at_its_transferred_load():
    # Only the front wheel slips (its rim spinning at 5 m/s on a chassis at rest), the chassis
    # accelerating forward: the front wheel is unloaded, and its force saturates at mu F_z(a).
    v = VehicleParams()
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    body[kernel.B_AX] = 3.0
    wheel[0, kernel.W_SPEED] = 5.0
    _substeps(p, wheel_pos, body, wheel, 1)
    load = v.mass_kg * v.gravity_m_s2 / 6 - v.mass_kg * v.cg_height_m * 3.0 * 0.85 / (3 * 0.85 ** 2)
    assert v.mass_kg * body[kernel.B_AX] == pytest.approx(v.friction_coefficient * load, rel=1e-12)


def test_scrub_torque_of_a_wheel_turning_in_place_and_rolling():
    # A wheel turning at yaw rate psi over the ground feels -C_phi psi / D, capped at the bore
    # torque (2/3) mu F_z a of its contact patch: at standstill (D = the low-speed regularisation)
    # a fast turn saturates, a slow one does not; rolling at V, the torque fades as 1/V.
    v = VehicleParams(cg_height_m=0.0)
    bore = 2.0 / 3.0 * v.friction_coefficient * v.mass_kg * v.gravity_m_s2 / 6 * v.contact_radius_m
    h = 0.01 / SimConfig().substeps

    def scrub(psi: float, speed: float) -> float:
        p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
        body[kernel.B_VX] = speed
        wheel[:, kernel.W_SPEED] = speed
        wheel[0, kernel.W_YAW_RATE] = psi  # the motor command is 0; its friction -c psi acts too
        _substeps(p, wheel_pos, body, wheel, 1)
        return v.steer_inertia_kg_m2 * (wheel[0, kernel.W_YAW_RATE] - psi) / h + v.steer_damping_n_m_s * psi

    assert scrub(0.05, 0.0) == pytest.approx(-v.turn_slip_stiffness_n_m2 * 0.05 / v.tyre_low_speed_m_s, rel=1e-12)
    assert scrub(6.0, 0.0) == pytest.approx(-bore, rel=1e-12)
    assert scrub(-6.0, 0.0) == pytest.approx(bore, rel=1e-12)
    assert scrub(1.0, 2.0) == pytest.approx(-v.turn_slip_stiffness_n_m2 * 1.0 / 2.0, rel=1e-12)


def test_a_lifted_vehicle_has_no_ground_forces():
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=VehicleParams(friction_coefficient=0.0)))
    body[kernel.B_VX] = 1.0
    wheel[:, kernel.W_YAW_RATE] = 3.0
    wheel[:, kernel.W_SPEED] = -2.0
    _substeps(p, wheel_pos, body, wheel, 1)
    assert body[kernel.B_AX] == 0.0 and body[kernel.B_AY] == 0.0 and body[kernel.B_VX] == 1.0


# ------------------------------------------------------------------ motors


@pytest.mark.parametrize("x, lo, hi", [(0.0, -1.0, 1.0), (0.5, -1.0, 0.5), (1.0, -1.0, 0.0), (1.5, -1.0, -0.5),
                                       (-0.5, -0.5, 1.0), (-1.0, 0.0, 1.0)])
def test_the_torque_speed_line(x, lo, hi):
    # T (1 - s/s0) driving, the stall value braking: the drive gives nothing at the no-load speed
    stall, no_load = 60.0, 8.0
    assert kernel.motor_limits(stall, stall / no_load, x * no_load) == pytest.approx((lo * stall, hi * stall))


def test_a_free_drive_runs_up_the_torque_speed_line_to_its_no_load_speed():
    # Lifted, no rolling resistance, full command: m u' = F (1 - u / u0). The semi-implicit Euler
    # step gives u_n = u0 (1 - (1 - h F / (m u0))^n) exactly, within 0.3 % (its first-order error) of
    # u0 (1 - exp(-F t / (m u0))).
    v = VehicleParams(friction_coefficient=0.0, rolling_damping_n_per_m_s=0.0)
    p, wheel_pos, body, wheel = _state(QUIET.replace(vehicle=v))
    wheel[:, kernel.W_DRIVE_CMD] = 1e6
    n = 200
    flags = _substeps(p, wheel_pos, body, wheel, n)
    assert flags & kernel.SAT_DRIVE_FORCE  # the command is beyond the motor: flagged
    h, f, m, u0 = 0.01 / SimConfig().substeps, v.drive_force_max_n, v.drive_mass_kg, v.drive_no_load_speed_m_s
    np.testing.assert_allclose(wheel[:, kernel.W_SPEED], u0 * (1 - (1 - h * f / (m * u0)) ** n), rtol=1e-12)
    np.testing.assert_allclose(wheel[:, kernel.W_SPEED], u0 * (1 - math.exp(-f * n * h / (m * u0))), rtol=3e-3)


# ------------------------------------------------------------------ integration and sampling


def _sigma(configs: list[SimConfig], seeds: list[int]) -> np.ndarray:
    """σ per axis of one Z-path pass per (config, seed), as (len(configs), len(seeds), 3)."""
    runs = odv_env.simulate_batch(odv_env.zpath(), None, [c for c in configs for _ in seeds], seeds * len(configs))
    return np.array([r.error.std(axis=0) for r in runs]).reshape(len(configs), len(seeds), 3)


SEEDS = [0, 1, 2, 3]


def test_substep_convergence_sigma_within_one_percent_of_a_20_times_finer_integration():
    # The integration error is what the mean over noise seeds keeps: within 1 % (measured: x, y
    # -0.1 %, θ -0.4 %). A single pass's σ_θ also moves by up to about 1 % either way, from the
    # discrete events at the corners (which way a wheel turns, when a tyre saturates) that a
    # different rounding can shift: each seed within 2 %.
    base = SimConfig()
    coarse, fine = _sigma([base, base.replace(substeps=20 * base.substeps)], SEEDS)
    np.testing.assert_allclose(coarse.mean(axis=0), fine.mean(axis=0), rtol=0.01)
    np.testing.assert_allclose(coarse, fine, rtol=0.02)


def test_the_wheel_loops_sample_at_their_own_rate_whatever_the_substeps():
    # At 100 Hz the wheel loops sample once per control period, at its start, however finely the
    # physics is integrated: the drive integrator grows by exactly (command - rim speed at that
    # instant) * 0.01 s per period, the command being the period's set-point scaled by
    # cos(set-point angle - angle at that instant).
    traj = zc.trajectory("translatewithspin(5, 5, 1, 45);")
    wheels = dataclasses.replace(WheelControlParams(), loop_rate_hz=100.0)
    for substeps in (4, 40):
        stepper = odv_env.PassStepper(traj, QUIET.replace(wheels=wheels, substeps=substeps))
        w = stepper.wheel
        integral = np.zeros(6)
        for _ in range(30):
            speed, angle = w[:, kernel.W_SPEED].copy(), w[:, kernel.W_ANGLE].copy()
            stepper.step(np.zeros(3))  # sets this period's set-points, then samples at its start
            command = w[:, kernel.W_SPEED_REF] * np.maximum(np.cos(w[:, kernel.W_ANGLE_REF] - angle), 0.0)
            integral += (command - speed) * 0.01
            np.testing.assert_allclose(w[:, kernel.W_DRIVE_INTEGRAL], integral, rtol=1e-9, atol=1e-15)
        assert np.all(integral > 0.0) and np.any(w[:, kernel.W_SPEED] > 0.1)  # it did drive


def test_sigma_hardly_depends_on_the_wheel_loop_rate():
    # The default 200 Hz against 1 kHz, the physics integrated finely for both: the mean over the
    # seeds within 1 % (measured: x, y -0.2 %, θ +0.45 %), each seed within 2 % (θ, as above).
    fine = SimConfig().replace(substeps=40)
    at_200, at_1k = _sigma([fine, fine.replace(wheels=dataclasses.replace(fine.wheels, loop_rate_hz=1000.0))], SEEDS)
    np.testing.assert_allclose(at_200.mean(axis=0), at_1k.mean(axis=0), rtol=0.01)
    np.testing.assert_allclose(at_200, at_1k, rtol=0.02)


def test_a_wheel_loop_rate_that_does_not_divide_the_substeps_is_refused():
    traj = odv_env.zpath()
    wheels = dataclasses.replace(WheelControlParams(), loop_rate_hz=300.0)
    with pytest.raises(ValueError, match=r"loop_rate_hz = 300 Hz gives 3 wheel-loop periods .* SimConfig.substeps = 4"):
        odv_env.simulate_pass(traj, config=SimConfig(wheels=wheels))
    with pytest.raises(ValueError, match="loop_rate_hz"):
        odv_env.simulate_pass(traj, config=SimConfig(wheels=dataclasses.replace(wheels, loop_rate_hz=150.0)))
    odv_env.simulate_pass(traj, config=SimConfig(wheels=wheels, substeps=6))  # 3 divides 6


def test_bad_vehicle_parameters_get_clear_errors():
    with pytest.raises(ValueError, match="yaw_inertia_kg_m2 .* must exceed n_wheels x steer_inertia_kg_m2"):
        VehicleParams(yaw_inertia_kg_m2=1.0)
    with pytest.raises(ValueError, match="friction_coefficient must be finite and >= 0"):
        VehicleParams(friction_coefficient=-0.1)
    with pytest.raises(ValueError, match="one line"):
        VehicleParams(wheel_positions_m=((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)))
    with pytest.raises(ValueError, match="support polygon"):
        VehicleParams(wheel_positions_m=((1.0, 0.0), (2.0, 1.0), (2.0, -1.0)))
    with pytest.raises(ValueError, match="cornering_stiffness_n_per_rad must be finite and > 0"):
        VehicleParams(cornering_stiffness_n_per_rad=0.0)
    with pytest.raises(ValueError, match="loop_rate_hz must be finite and > 0"):
        WheelControlParams(loop_rate_hz=-1.0)
