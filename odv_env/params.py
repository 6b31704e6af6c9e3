"""Parameters of the simulated USU T1 omni-directional vehicle and its cascade control.

All defaults live here, in one place. No public source gives the T1's numbers, so every field says
whether its default is *sourced* (from the paper, Chen & Moore) or an *estimate* (chosen to be
physically plausible for a ~700 kg six-wheel platform and to reproduce the paper's iteration-0
tracking errors; see the README's calibration section).

Units are in the field names or docstrings: m, s, kg, N, rad (angles inside the simulator are
radians; the Z-command scripts use degrees).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np


def _hexagon(radius_m: float) -> tuple[tuple[float, float], ...]:
    """Six wheel contact points on a regular hexagon, the first straight ahead."""
    return tuple(
        (radius_m * math.cos(k * math.pi / 3.0), radius_m * math.sin(k * math.pi / 3.0)) for k in range(6)
    )


@dataclass(frozen=True)
class VehicleParams:
    """Chassis, wheel and motor parameters (the physical plant)."""

    mass_kg: float = 680.0
    """Chassis mass. Estimate (the T1 is a ~1500 lb platform)."""
    yaw_inertia_kg_m2: float = 450.0
    """Yaw moment of inertia about the centre. Estimate (a 2 m x 2 m slab of the mass above)."""
    wheel_positions_m: tuple[tuple[float, float], ...] = field(default_factory=lambda: _hexagon(0.85))
    """Contact points (x forward, y left) in the body frame. Estimate: six wheels on a hexagon."""
    friction_coefficient: float = 0.8
    """Tyre-ground friction coefficient; a wheel's force saturates at mu * m * g / 6. Estimate."""
    slip_stiffness_n_per_m_s: float = 5000.0
    """Ground force per unit slip velocity at each wheel, below saturation. Estimate."""
    drive_mass_kg: float = 30.0
    """Drive train inertia reflected to the rim, as an equivalent mass. Estimate."""
    drive_force_max_n: float = 400.0
    """Drive motor force saturation at the rim, per wheel. Estimate."""
    rolling_damping_n_per_m_s: float = 10.0
    """Viscous rolling resistance per wheel. Estimate."""
    wheel_speed_max_m_s: float = 2.0
    """Largest commanded rim speed; the wheel movement routine desaturates to it. Estimate."""
    steer_inertia_kg_m2: float = 0.2
    """Steering assembly inertia about the vertical axis. Estimate."""
    steer_damping_n_m_s: float = 1.0
    """Steering viscous friction. Estimate."""
    steer_torque_max_n_m: float = 60.0
    """Steering motor torque saturation. Estimate."""
    steer_rate_max_rad_s: float = 2.0 * math.pi
    """Steering rate limit (360 deg/s; DESIGN.md found 90 deg/s made corners erratic). Estimate."""
    gravity_m_s2: float = 9.81
    """Standard gravity. Sourced (physics)."""

    def __post_init__(self) -> None:
        _check_positive(self, exclude=("wheel_positions_m", "rolling_damping_n_per_m_s"))
        if self.rolling_damping_n_per_m_s < 0:
            raise ValueError(f"VehicleParams.rolling_damping_n_per_m_s must be >= 0, got {self.rolling_damping_n_per_m_s}")
        wheels = np.asarray(self.wheel_positions_m, dtype=float)
        if wheels.ndim != 2 or wheels.shape[1] != 2 or wheels.shape[0] < 3 or not np.all(np.isfinite(wheels)):
            raise ValueError(
                f"VehicleParams.wheel_positions_m must be at least three finite (x, y) pairs, got {self.wheel_positions_m!r}"
            )

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_positions_m)

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class WheelControlParams:
    """PID gains of the wheel-level loops (one steering and one drive loop on every wheel)."""

    steer_kp_n_m_per_rad: float = 80.0
    """Steering angle loop, proportional. Estimate (about 0.1 s closed-loop time constant)."""
    steer_ki_n_m_per_rad_s: float = 20.0
    """Steering angle loop, integral. Estimate."""
    steer_kd_n_m_s_per_rad: float = 8.0
    """Steering angle loop, derivative (on the measured rate). Estimate."""
    drive_kp_n_per_m_s: float = 2000.0
    """Drive speed loop, proportional. Estimate."""
    drive_ki_n_per_m: float = 4000.0
    """Drive speed loop, integral. Estimate."""
    drive_kd_n_s2_per_m: float = 0.0
    """Drive speed loop, derivative (on the measured acceleration); zero by default. Estimate."""
    cosine_scaling: bool = True
    """Scale each wheel's speed command by cos(steering error), clipped at 0, so that a wheel that is
    still turning does not push the chassis sideways (DESIGN.md: this made learning monotone)."""
    zero_speed_m_s: float = 1e-3
    """Below this commanded rim speed a wheel keeps its last steering angle. Estimate."""

    def __post_init__(self) -> None:
        _check_positive(self, exclude=("cosine_scaling", "drive_kd_n_s2_per_m", "steer_ki_n_m_per_rad_s",
                                       "steer_kd_n_m_s_per_rad", "drive_ki_n_per_m"))
        for name in ("drive_kd_n_s2_per_m", "steer_ki_n_m_per_rad_s", "steer_kd_n_m_s_per_rad", "drive_ki_n_per_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"WheelControlParams.{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class OuterLoopParams:
    """The paper's outer loop (Fig. 4): PI on the inertial x, y, theta errors plus feedforward."""

    kp_per_s: tuple[float, float, float] = (2.5, 2.5, 2.5)
    """Proportional gains on (e_x, e_y, e_theta), in (m/s)/m and (rad/s)/rad. Estimate, calibrated so
    that PI-only errors on the Z-path are of Table 1's order."""
    ki_per_s2: tuple[float, float, float] = (1.5625, 1.5625, 1.5625)
    """Integral gains; kp**2 / 4 puts the PI-plus-integrator poles together. Estimate."""
    computed_torque_ff: bool = False
    """Add the reference velocity (the inverse of the integrator the outer loop sees) at the summing
    point: the paper's non-ILC baseline (Fig. 6). The ILC runs without it, as in the paper."""
    anti_windup: bool = True
    """Stop integrating while the wheel movement routine desaturates the command (conditional
    integration). Not in the paper; without it a saturated corner winds the integrators up and the
    vehicle drifts for seconds after it. Estimate (design choice)."""

    def __post_init__(self) -> None:
        for name in ("kp_per_s", "ki_per_s2"):
            values = getattr(self, name)
            if len(values) != 3 or not all(math.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"OuterLoopParams.{name} must be three finite values >= 0, got {values!r}")


@dataclass(frozen=True)
class SensorParams:
    """Pose measurement (odometry/GPS) noise: white, Gaussian, drawn from the pass's seed."""

    position_noise_m: float = 0.005
    """Standard deviation of the x and y measurement noise. Estimate (DESIGN.md's 5 mm)."""
    orientation_noise_rad: float = math.radians(0.05)
    """Standard deviation of the orientation measurement noise. Estimate."""

    def __post_init__(self) -> None:
        for name in ("position_noise_m", "orientation_noise_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SensorParams.{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class SimConfig:
    """Everything a pass needs besides the trajectory, the feedforward and the seed."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    wheels: WheelControlParams = field(default_factory=WheelControlParams)
    outer: OuterLoopParams = field(default_factory=OuterLoopParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    substeps: int = 5
    """Physics sub-steps per 0.01 s control period (2 ms); the wheel PID loops run at this rate."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            expected = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            if isinstance(expected, type) and not isinstance(getattr(self, f.name), expected):
                raise TypeError(f"SimConfig.{f.name} must be an odv_env.{expected.__name__}, "
                                f"got {type(getattr(self, f.name)).__name__} {getattr(self, f.name)!r}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 1000):
            raise ValueError(f"SimConfig.substeps must be an integer in [1, 1000], got {self.substeps!r}")

    def replace(self, **changes: object) -> "SimConfig":
        return dataclasses.replace(self, **changes)


def _check_positive(obj: object, exclude: tuple[str, ...] = ()) -> None:
    for f in dataclasses.fields(obj):
        if f.name in exclude:
            continue
        value = getattr(obj, f.name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{f.name} must be finite and > 0, got {value!r}")
