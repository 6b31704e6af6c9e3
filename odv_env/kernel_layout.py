"""The kernel's data layout: where every parameter and state sits in the flat arrays that
`odv_env.kernel` takes, and how a `SimConfig` is packed into them.

The jitted kernel reads these indices as compile-time constants. numba caches compiled code per
source file, and a cache does not notice a change here: after editing this file remove the stale
caches (`find odv_env -name '*.nb[ic]' -delete`); the step-equals-whole-pass tests catch a stale one.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .params import SimConfig, VehicleParams, load_transfer_coefficients, static_wheel_loads

# Indices into the flat parameter vector.
P_DT = 0
P_SUBSTEPS = 1  # physics sub-steps per control period
P_LOOPS = 2  # wheel-loop (PID sampling) periods per control period
P_MASS = 3
P_CHASSIS_INERTIA = 4  # yaw inertia without the steering assemblies' own: J - n I_s
P_FRICTION = 5  # peak friction coefficient along the wheel
P_INV_LATERAL_RATIO2 = 6  # 1 / (lateral / longitudinal friction)^2
P_LONG_STIFFNESS = 7  # C_kappa, N per unit slip ratio
P_CORNERING_STIFFNESS = 8  # C_alpha, N/rad
P_TYRE_LOW_SPEED = 9
P_TURN_SLIP_STIFFNESS = 10
P_BORE_ARM = 11  # (2/3) contact radius: bore torque = this * mu * F_z
P_DRIVE_MASS = 12
P_DRIVE_FORCE_MAX = 13
P_DRIVE_SLOPE = 14  # stall force / no-load rim speed: the torque-speed line's slope
P_ROLLING_DAMPING = 15
P_WHEEL_SPEED_MAX = 16
P_STEER_INERTIA = 17
P_STEER_DAMPING = 18
P_STEER_TORQUE_MAX = 19
P_STEER_SLOPE = 20  # stall torque / no-load steering rate
P_STEER_KP = 21
P_STEER_KI = 22
P_STEER_KD = 23
P_DRIVE_KP = 24
P_DRIVE_KI = 25
P_DRIVE_KD = 26
P_COSINE_SCALING = 27
P_ZERO_SPEED = 28
P_OUTER_KP = 29  # three entries: x, y, theta
P_OUTER_KI = 32  # three entries
P_COMPUTED_TORQUE_FF = 35
P_ANTI_WINDUP = 36
P_WHEEL_LOADS = 37  # then per wheel i: static load [N], dF_z per a_x, dF_z per a_y [N/(m/s^2)]
N_PARAMS = 37
"""Length of the fixed part of the vector; the whole has N_PARAMS + 3 * n_wheels entries."""

# Columns of the per-wheel state. The integrated states of a steering assembly are its heading and
# yaw rate over ground (so that the chassis' yaw enters its motion only through the motor and the
# friction between them); the angle and rate relative to the chassis, which the encoders read, are
# derived from them (and written into their columns after every control period for readers
# outside the kernel).
W_ANGLE = 0  # steering angle relative to the chassis: heading - theta
W_ANGLE_RATE = 1  # its rate: yaw rate - omega
W_SPEED = 2  # rim speed
W_STEER_INTEGRAL = 3
W_DRIVE_INTEGRAL = 4
W_ANGLE_REF = 5
W_SPEED_REF = 6
W_SPEED_PREV = 7  # rim speed at the previous wheel-loop sample (the drive loop's derivative)
W_COS_REF = 8  # cos and sin of W_ANGLE_REF
W_SIN_REF = 9
W_COS = 10  # cos and sin of W_ANGLE
W_SIN = 11
W_STEER_CMD = 12  # the steering loop's torque command, held over a wheel-loop period
W_DRIVE_CMD = 13  # the drive loop's rim-force command, held likewise
W_HEADING = 14  # the assembly's heading over ground, theta + W_ANGLE (integrated)
W_YAW_RATE = 15  # its yaw rate over ground, omega + W_ANGLE_RATE (integrated)
W_COS_HEADING = 16  # cos and sin of W_HEADING, rotated with it every sub-step
W_SIN_HEADING = 17
N_WHEEL_STATE = 18

# Bit flags of the per-period saturation output.
SAT_WHEEL_SPEED = 1  # the wheel movement routine scaled the twist down to the wheel speed limit
SAT_DRIVE_FORCE = 2  # a drive motor's command exceeded its torque-speed limit at its speed
SAT_FRICTION = 4  # a tyre force reached its friction ellipse

# Entries of the chassis state: inertial pose, inertial velocity, the body-frame acceleration of
# the last sub-step (for the quasi-steady load transfer), and cos and sin of theta (set exactly at
# the start of every control period, rotated with theta in between).
B_X, B_Y, B_THETA, B_VX, B_VY, B_OMEGA, B_AX, B_AY, B_COS, B_SIN = range(10)
N_BODY_STATE = 10


def initial_wheel_state(n_wheels: int, theta: float = 0.0) -> np.ndarray:
    """Wheels at rest pointing forward on a chassis at orientation theta [rad], loops empty."""
    wheel = np.zeros((n_wheels, N_WHEEL_STATE))
    wheel[:, W_COS_REF] = 1.0
    wheel[:, W_COS] = 1.0
    wheel[:, W_HEADING] = theta
    wheel[:, W_COS_HEADING] = math.cos(theta)
    wheel[:, W_SIN_HEADING] = math.sin(theta)
    return wheel


def wheel_loops_per_period(config: SimConfig, dt: float) -> int:
    """Wheel-loop periods per control period; ValueError unless whole and dividing the sub-steps."""
    rate = config.wheels.loop_rate_hz
    loops_exact = dt * rate
    loops = int(round(loops_exact))
    if loops < 1 or abs(loops_exact - loops) > 1e-9 * max(1.0, loops_exact) or config.substeps % loops:
        raise ValueError(
            f"WheelControlParams.loop_rate_hz = {rate:g} Hz gives {loops_exact:g} wheel-loop periods per {dt:g} s "
            f"control period: it must be a whole number >= 1 that divides SimConfig.substeps = {config.substeps}")
    return loops


def pack_params(config: SimConfig, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Flatten a `SimConfig` into the kernel's parameter vector and wheel-position array (new arrays)."""
    p, wheel_pos = _packed(config, float(dt))
    return p.copy(), wheel_pos.copy()


@functools.lru_cache(maxsize=256)
def _packed(config: SimConfig, dt: float) -> tuple[np.ndarray, np.ndarray]:
    # a trial packs its config for every pass: once per (config, dt) is enough (configs are frozen)
    v, w, o = config.vehicle, config.wheels, config.outer
    n = v.n_wheels
    p = np.zeros(N_PARAMS + 3 * n)
    p[P_DT] = dt
    p[P_SUBSTEPS] = config.substeps
    p[P_LOOPS] = wheel_loops_per_period(config, dt)
    p[P_MASS] = v.mass_kg
    p[P_CHASSIS_INERTIA] = v.yaw_inertia_kg_m2 - n * v.steer_inertia_kg_m2
    p[P_FRICTION] = v.friction_coefficient
    p[P_INV_LATERAL_RATIO2] = 1.0 / v.lateral_friction_ratio ** 2
    p[P_LONG_STIFFNESS] = v.longitudinal_stiffness_n
    p[P_CORNERING_STIFFNESS] = v.cornering_stiffness_n_per_rad
    p[P_TYRE_LOW_SPEED] = v.tyre_low_speed_m_s
    p[P_TURN_SLIP_STIFFNESS] = v.turn_slip_stiffness_n_m2
    p[P_BORE_ARM] = 2.0 / 3.0 * v.contact_radius_m
    p[P_DRIVE_MASS] = v.drive_mass_kg
    p[P_DRIVE_FORCE_MAX] = v.drive_force_max_n
    p[P_DRIVE_SLOPE] = v.drive_force_max_n / v.drive_no_load_speed_m_s
    p[P_ROLLING_DAMPING] = v.rolling_damping_n_per_m_s
    p[P_WHEEL_SPEED_MAX] = v.wheel_speed_max_m_s
    p[P_STEER_INERTIA] = v.steer_inertia_kg_m2
    p[P_STEER_DAMPING] = v.steer_damping_n_m_s
    p[P_STEER_TORQUE_MAX] = v.steer_torque_max_n_m
    p[P_STEER_SLOPE] = v.steer_torque_max_n_m / v.steer_no_load_rate_rad_s
    p[P_STEER_KP] = w.steer_kp_n_m_per_rad
    p[P_STEER_KI] = w.steer_ki_n_m_per_rad_s
    p[P_STEER_KD] = w.steer_kd_n_m_s_per_rad
    p[P_DRIVE_KP] = w.drive_kp_n_per_m_s
    p[P_DRIVE_KI] = w.drive_ki_n_per_m
    p[P_DRIVE_KD] = w.drive_kd_n_s2_per_m
    p[P_COSINE_SCALING] = 1.0 if w.cosine_scaling else 0.0
    p[P_ZERO_SPEED] = w.zero_speed_m_s
    p[P_OUTER_KP:P_OUTER_KP + 3] = o.kp_per_s
    p[P_OUTER_KI:P_OUTER_KI + 3] = o.ki_per_s2
    p[P_COMPUTED_TORQUE_FF] = 1.0 if o.computed_torque_ff else 0.0
    p[P_ANTI_WINDUP] = 1.0 if o.anti_windup else 0.0
    p[P_WHEEL_LOADS:] = _wheel_load_table(v)
    return p, np.asarray(v.wheel_positions_m, dtype=np.float64)


@functools.lru_cache(maxsize=256)
def _wheel_load_table(vehicle: VehicleParams) -> np.ndarray:
    """Per wheel: static load, load per a_x, load per a_y, flattened (cached: passes repeat vehicles)."""
    table = np.column_stack([static_wheel_loads(vehicle), load_transfer_coefficients(vehicle)]).ravel()
    table.setflags(write=False)
    return table
