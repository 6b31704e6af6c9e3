"""Kinematics of the six-wheel chassis, for callers outside the kernel (tests, plots, analysis).

The inverse kinematics (the wheel movement routine) lives in `odv_env.kernel.wheel_movement` and is
only wrapped here; the forward kinematics (wheel velocities -> body twist, a least-squares fit of the
rigid-body motion) is what odometry would compute and is used to check the inverse.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from . import kernel
from .params import VehicleParams, WheelControlParams


def wheel_setpoints(body_twist: Sequence[float], previous_angles: Sequence[float] | None = None,
                    vehicle: VehicleParams | None = None,
                    wheels: WheelControlParams | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Body twist (vx m/s, vy m/s, omega rad/s) -> (steering angles rad, rim speeds m/s, desaturation).

    `previous_angles` are the current steering targets (default zero): the shortest-turn rule and
    the keep-angle-at-zero-speed rule are relative to them.
    """
    vehicle = vehicle or VehicleParams()
    wheels = wheels or WheelControlParams()
    wheel_pos = np.asarray(vehicle.wheel_positions_m, dtype=np.float64)
    angles = np.zeros(len(wheel_pos)) if previous_angles is None else np.array(previous_angles, dtype=np.float64)
    speeds = np.zeros(len(wheel_pos))
    cosines, sines = np.cos(angles), np.sin(angles)
    vx, vy, omega = (float(v) for v in body_twist)
    scale = kernel.wheel_movement(vx, vy, omega, wheel_pos, vehicle.wheel_speed_max_m_s, wheels.zero_speed_m_s,
                                  angles, speeds, cosines, sines)
    return angles, speeds, float(scale)


def body_twist_from_wheels(angles: np.ndarray, speeds: np.ndarray, vehicle: VehicleParams | None = None) -> np.ndarray:
    """Least-squares body twist (vx, vy, omega) from each wheel's steering angle and rim speed."""
    vehicle = vehicle or VehicleParams()
    wheel_pos = np.asarray(vehicle.wheel_positions_m, dtype=np.float64)
    # Wheel i moves at (vx - omega*b_i, vy + omega*a_i): stack two rows per wheel.
    rows = np.zeros((2 * len(wheel_pos), 3))
    rows[0::2, 0] = 1.0
    rows[0::2, 2] = -wheel_pos[:, 1]
    rows[1::2, 1] = 1.0
    rows[1::2, 2] = wheel_pos[:, 0]
    velocities = np.empty(2 * len(wheel_pos))
    velocities[0::2] = np.asarray(speeds) * np.cos(angles)
    velocities[1::2] = np.asarray(speeds) * np.sin(angles)
    twist, *_ = np.linalg.lstsq(rows, velocities, rcond=None)
    return twist
