"""Parameters of the simulated USU T1 omni-directional vehicle, its cascade control and its sensors.

All defaults live here, in one place. No public source gives the T1's numbers, so every field
carries a marker in its ``dataclasses.field`` metadata, ``metadata["source"]``:

* ``"sourced"``: taken from a source, named in ``metadata["ref"]`` (the paper, Chen & Moore, or
  physics);
* ``"estimate"``: chosen to be physically plausible for a ~700 kg six-wheel platform on small
  industrial tyres; the free ones among them were fitted to the paper's Table 1
  (``scripts/calibrate.py``, docs/model.md "Calibration"). The sensitivity study
  (``odv-ilc sensitivity``) varies every one of them;
* ``"design"``: a choice of the controller's or the simulator's design (a switch, a numerical
  regularisation), not a property of the T1.

:func:`parameter_fields` lists them with their markers; :func:`scaled` makes a copy of a
``SimConfig`` with one numeric field multiplied (the sensitivity study's one-at-a-time variation).

Units are in the field names or docstrings: m, s, kg, N, rad (angles inside the simulator are
radians; the Z-command scripts use degrees).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SOURCES = ("sourced", "estimate", "design")
"""The values of a field's ``metadata["source"]``."""

NOISE_MODELS = ("white", "gauss-markov")
"""The sensor-noise models of :class:`SensorParams` (``model``)."""


def _estimate(default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING) -> Any:
    return field(default=default, default_factory=factory, metadata={"source": "estimate"})


def _design(default: Any) -> Any:
    return field(default=default, metadata={"source": "design"})


def _sourced(default: Any, ref: str) -> Any:
    return field(default=default, metadata={"source": "sourced", "ref": ref})


def _hexagon(radius_m: float) -> tuple[tuple[float, float], ...]:
    """Six wheel contact points on a regular hexagon, the first straight ahead."""
    return tuple(
        (radius_m * math.cos(k * math.pi / 3.0), radius_m * math.sin(k * math.pi / 3.0)) for k in range(6)
    )


@dataclass(frozen=True)
class VehicleParams:
    """Chassis, tyre and motor parameters (the physical plant).

    The tyre (one per smart wheel; the steering axis passes through the contact point) makes its
    longitudinal force from the slip ratio and its lateral force from the slip angle, both over a
    regularised speed ``max(|rim speed|, |contact speed along the wheel|, tyre_low_speed_m_s)``,
    saturating together on the friction ellipse; it resists being twisted with the scrub torque of
    a turning wheel. Each motor (steering and drive) has a linear torque-speed characteristic:
    its largest torque falls linearly from the stall value at zero speed to zero at the no-load
    speed (and the braking torque is capped at the stall value).
    """

    mass_kg: float = _estimate(680.0)
    """Vehicle mass. Estimate (the T1 is a ~1500 lb platform)."""
    yaw_inertia_kg_m2: float = _estimate(450.0)
    """Yaw moment of inertia of the whole vehicle about its centre with the steering locked (the
    steering assemblies included). Estimate (a 2 m x 2 m slab of the mass above)."""
    wheel_positions_m: tuple[tuple[float, float], ...] = _estimate(factory=lambda: _hexagon(0.85))
    """Contact points (x forward, y left) in the body frame, the centre of mass at the origin.
    Estimate: six wheels on a hexagon of radius 0.85 m."""
    friction_coefficient: float = _estimate(0.8)
    """Peak tyre-ground friction coefficient along the wheel (the friction ellipse's longitudinal
    semi-axis is this times the wheel load). 0 lifts the vehicle off the ground. Estimate (dry
    concrete or asphalt)."""
    lateral_friction_ratio: float = _estimate(0.9)
    """Lateral over longitudinal peak friction (the ellipse's aspect ratio). Estimate."""
    longitudinal_stiffness_n: float = _estimate(8000.0)
    """Longitudinal slip stiffness C_kappa: force per unit slip ratio, below saturation. Estimate
    (C_kappa / F_z ~ 7 at the static wheel load, below car tyres' 10-20: a small, hard wheel)."""
    cornering_stiffness_n_per_rad: float = _estimate(6000.0)
    """Cornering stiffness C_alpha: lateral force per radian of slip angle, below saturation.
    Estimate (C_alpha / F_z ~ 5 per rad at the static wheel load, the low end of car tyres'
    range)."""
    tyre_low_speed_m_s: float = _design(0.5)
    """Speed below which the slip ratio and angle are taken over this speed instead (the usual
    low-speed regularisation: there the tyre acts as a damper, not a singular slip). Design."""
    contact_radius_m: float = _estimate(0.03)
    """Radius of the (circular) contact patch; the bore torque of a wheel turned in place is
    (2/3) mu F_z times it (uniform pressure, Coulomb friction). Estimate."""
    turn_slip_stiffness_n_m2: float = _estimate(2.0)
    """Scrub torque per unit turn slip (wheel yaw rate over the regularised speed, rad/m), below
    the bore torque: the torque resisting a steered wheel, large at standstill and fading as it
    rolls. Estimate (of the order C_alpha * contact_radius_m**2, the brush model's scale)."""
    cg_height_m: float = _estimate(0.4)
    """Height of the centre of mass above the ground, for the static load transfer from the
    acceleration (0 switches the load transfer off: every wheel then carries its static load).
    Estimate."""
    drive_mass_kg: float = _estimate(30.0)
    """Drive train inertia reflected to the rim, as an equivalent mass. Estimate."""
    drive_force_max_n: float = _estimate(518.0)
    """Drive motor stall force at the rim (the torque-speed line's top; also its braking cap), per
    wheel. Estimate, fitted to Table 1 (``scripts/calibrate.py``)."""
    drive_no_load_speed_m_s: float = _estimate(5.17)
    """Rim speed at which the drive motor's force falls to zero (above the 2 m/s the wheel movement
    routine commands at most). Estimate, fitted to Table 1."""
    rolling_damping_n_per_m_s: float = _estimate(10.0)
    """Viscous rolling resistance per wheel. Estimate."""
    wheel_speed_max_m_s: float = _estimate(2.0)
    """Largest commanded rim speed; the wheel movement routine desaturates to it. Estimate."""
    steer_inertia_kg_m2: float = _estimate(0.2)
    """Steering assembly inertia about the vertical axis. Estimate."""
    steer_damping_n_m_s: float = _estimate(1.0)
    """Steering viscous friction (between the assembly and the chassis). Estimate."""
    steer_torque_max_n_m: float = _estimate(60.0)
    """Steering motor stall torque (the torque-speed line's top; also its braking cap). Estimate."""
    steer_no_load_rate_rad_s: float = _estimate(12.1)
    """Steering rate at which the steering motor's torque falls to zero (693 deg/s; against its
    friction it steers at most at 12.1 / (1 + 12.1 * 1.0 / 60) = 10 rad/s, 580 deg/s; a design
    study found 90 deg/s made corners erratic). Estimate, fitted to Table 1."""
    gravity_m_s2: float = _sourced(9.81, "standard gravity (physics)")
    """Standard gravity."""

    def __post_init__(self) -> None:
        _check_positive(self, exclude=("wheel_positions_m", "rolling_damping_n_per_m_s", "friction_coefficient",
                                       "cg_height_m"))
        for name in ("rolling_damping_n_per_m_s", "friction_coefficient", "cg_height_m"):
            _check_non_negative(self, name)
        wheels = np.asarray(self.wheel_positions_m, dtype=float)
        if wheels.ndim != 2 or wheels.shape[1] != 2 or wheels.shape[0] < 3 or not np.all(np.isfinite(wheels)):
            raise ValueError(
                f"VehicleParams.wheel_positions_m must be at least three finite (x, y) pairs, got {self.wheel_positions_m!r}"
            )
        design = np.column_stack([np.ones(len(wheels)), wheels])
        if np.linalg.matrix_rank(design) < 3:
            raise ValueError("VehicleParams.wheel_positions_m must not all lie on one line (the chassis would tip)")
        if np.any(static_wheel_loads(self) <= 0.0):
            raise ValueError("VehicleParams.wheel_positions_m: the centre of mass (the origin) must lie inside the "
                             f"wheels' support polygon, got {self.wheel_positions_m!r}")
        if self.yaw_inertia_kg_m2 <= self.n_wheels * self.steer_inertia_kg_m2:
            raise ValueError(
                f"VehicleParams.yaw_inertia_kg_m2 ({self.yaw_inertia_kg_m2}) must exceed n_wheels x steer_inertia_kg_m2 "
                f"({self.n_wheels} x {self.steer_inertia_kg_m2}): it includes the steering assemblies")

    @property
    def n_wheels(self) -> int:
        return len(self.wheel_positions_m)

    def replace(self, **changes: Any) -> "VehicleParams":
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def _load_design(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """The wheel loads' linear-plane model: F_z,i = A_i c, A_i = (1, x_i, y_i), and (A^T A)^-1 A^T."""
    wheels = np.asarray(vehicle.wheel_positions_m, dtype=float)
    a = np.column_stack([np.ones(len(wheels)), wheels])
    return a, np.linalg.solve(a.T @ a, a.T)


def static_wheel_loads(vehicle: VehicleParams) -> np.ndarray:
    """Each wheel's static vertical load [N] (n_wheels,).

    Six wheels on a rigid chassis are statically indeterminate; with equal vertical compliance at
    every wheel the loads are linear in the contact position, F_z,i = c0 + cx x_i + cy y_i, with
    sum F_z,i = m g and no moment about the centre of mass (the minimum-norm solution).
    """
    a, _ = _load_design(vehicle)
    c = np.linalg.solve(a.T @ a, np.array([vehicle.mass_kg * vehicle.gravity_m_s2, 0.0, 0.0]))
    return a @ c


def load_transfer_coefficients(vehicle: VehicleParams) -> np.ndarray:
    """(n_wheels, 2): each wheel's load change [N] per m/s^2 of body-frame acceleration (a_x, a_y).

    Static (quasi-steady) load transfer on the same linear-plane model as :func:`static_wheel_loads`:
    the inertial force -m a at the height ``cg_height_m`` is balanced by the loads' moments,
    sum dF_z,i x_i = -m h a_x, sum dF_z,i y_i = -m h a_y, sum dF_z,i = 0 (accelerating forward
    loads the rear wheels).
    """
    a, _ = _load_design(vehicle)
    mh = vehicle.mass_kg * vehicle.cg_height_m
    normal = a.T @ a
    per_ax = a @ np.linalg.solve(normal, np.array([0.0, -mh, 0.0]))
    per_ay = a @ np.linalg.solve(normal, np.array([0.0, 0.0, -mh]))
    return np.column_stack([per_ax, per_ay])


@dataclass(frozen=True)
class WheelControlParams:
    """PID gains and sampling rate of the wheel-level loops (one steering and one drive loop per wheel)."""

    steer_kp_n_m_per_rad: float = _estimate(80.0)
    """Steering angle loop, proportional. Estimate (about 0.1 s closed-loop time constant)."""
    steer_ki_n_m_per_rad_s: float = _estimate(20.0)
    """Steering angle loop, integral. Estimate."""
    steer_kd_n_m_s_per_rad: float = _estimate(8.0)
    """Steering angle loop, derivative (on the measured rate). Estimate."""
    drive_kp_n_per_m_s: float = _estimate(2000.0)
    """Drive speed loop, proportional. Estimate."""
    drive_ki_n_per_m: float = _estimate(4000.0)
    """Drive speed loop, integral. Estimate."""
    drive_kd_n_s2_per_m: float = _design(0.0)
    """Drive speed loop, derivative (on the measured acceleration); zero by default. Design."""
    loop_rate_hz: float = _estimate(200.0)
    """Sampling rate of the wheel PID loops (the smart wheels' processors): each loop reads its
    encoder and sets its motor's torque command this often, held in between. Must give a whole
    number of loop periods per control period that divides ``SimConfig.substeps``. Estimate (the
    results hardly depend on it between 200 Hz and 1 kHz: tests/odv_env/test_vehicle.py)."""
    cosine_scaling: bool = _design(True)
    """Scale each wheel's speed command by cos(steering error), clipped at 0, so that a wheel that is
    still turning does not push the chassis sideways (a design study found this made learning
    monotone). Design."""
    zero_speed_m_s: float = _design(0.05)
    """Below this commanded wheel speed a wheel keeps its steering angle and drives at the command's
    component along it. Design: at rest the outer loop's command is mostly sensor noise, and
    steering after it (a 1 mm/s threshold) turned the wheels every which way at the start, whose
    scrub torques twisted the chassis by up to 3 degrees on some noise seeds."""

    def __post_init__(self) -> None:
        zero_allowed = ("drive_kd_n_s2_per_m", "steer_ki_n_m_per_rad_s", "steer_kd_n_m_s_per_rad", "drive_ki_n_per_m")
        _check_positive(self, exclude=("cosine_scaling",) + zero_allowed)
        for name in zero_allowed:
            _check_non_negative(self, name)
        _check_flags(self, "cosine_scaling")


@dataclass(frozen=True)
class OuterLoopParams:
    """The paper's outer loop (Fig. 4): PI on the inertial x, y, theta errors plus feedforward."""

    kp_per_s: tuple[float, float, float] = _estimate((2.11, 2.11, 4.65))
    """Proportional gains on (e_x, e_y, e_theta), in (m/s)/m and (rad/s)/rad. Estimate, fitted to
    Table 1 (``scripts/calibrate.py``; x and y share one gain): the paper's PI structure is sourced,
    its gains are not given."""
    ki_per_s2: tuple[float, float, float] = _estimate((2.31, 2.31, 0.60))
    """Integral gains, in (m/s)/(m s) and (rad/s)/(rad s). Estimate, fitted with kp."""
    computed_torque_ff: bool = _design(False)
    """Add the reference velocity (the inverse of the integrator the outer loop sees) at the summing
    point: the paper's non-ILC baseline (Fig. 6). The ILC runs without it, as in the paper."""
    anti_windup: bool = _design(True)
    """Stop integrating while the wheel movement routine desaturates the command (conditional
    integration). Not in the paper; without it a saturated corner winds the integrators up and the
    vehicle drifts for seconds after it. Design."""

    def __post_init__(self) -> None:
        for name in ("kp_per_s", "ki_per_s2"):
            values = getattr(self, name)
            numbers = tuple(_as_real(v) for v in values) if isinstance(values, (tuple, list)) else ()
            if len(numbers) != 3 or not all(v is not None and v >= 0 for v in numbers):
                raise ValueError(f"OuterLoopParams.{name} must be three finite values >= 0, got {values!r}")
            object.__setattr__(self, name, numbers)
        _check_flags(self, "computed_torque_ff", "anti_windup")


@dataclass(frozen=True)
class SensorParams:
    """Pose measurement (odometry/GPS) noise, drawn from the pass's seed (``odv_env.sensors``).

    ``model="white"``: white Gaussian noise of the standard deviations below, independent every
    control period. ``model="gauss-markov"``: that white noise plus a first-order Gauss-Markov
    (exponentially correlated) error of stationary standard deviation ``markov_position_m`` /
    ``markov_orientation_rad`` and correlation time ``markov_time_constant_s``: the slowly
    wandering error of odometry drift corrections or a GPS fix. The ``markov_*`` fields are used
    only by that model.
    """

    position_noise_m: float = _estimate(0.0252)
    """Standard deviation of the white x and y measurement noise (2.5 cm: a differential GPS fix
    rather than odometry). Estimate, fitted to Table 1 (``scripts/calibrate.py``)."""
    orientation_noise_rad: float = _estimate(math.radians(0.013))
    """Standard deviation of the white orientation measurement noise (0.013 deg). Estimate, fitted
    to Table 1."""
    model: str = _design("white")
    """``"white"`` or ``"gauss-markov"`` (white plus correlated). Design (per scenario)."""
    markov_position_m: float = _estimate(0.0252)
    """Stationary standard deviation of the correlated x and y error. Estimate (that of the white
    noise)."""
    markov_orientation_rad: float = _estimate(math.radians(0.013))
    """Stationary standard deviation of the correlated orientation error. Estimate (that of the
    white noise)."""
    markov_time_constant_s: float = _estimate(2.0)
    """Correlation time of the Gauss-Markov error (its autocorrelation is exp(-|lag| / this)).
    Estimate."""

    def __post_init__(self) -> None:
        if self.model not in NOISE_MODELS:
            raise ValueError(f"SensorParams.model must be one of {NOISE_MODELS}, got {self.model!r}")
        for name in ("position_noise_m", "orientation_noise_rad", "markov_position_m", "markov_orientation_rad"):
            _check_non_negative(self, name)
        _check_number(self, "markov_time_constant_s", open_low=True)


@dataclass(frozen=True)
class SimConfig:
    """Everything a pass needs besides the trajectory, the feedforward and the seed."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    wheels: WheelControlParams = field(default_factory=WheelControlParams)
    outer: OuterLoopParams = field(default_factory=OuterLoopParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    substeps: int = _design(4)
    """Physics sub-steps (semi-implicit Euler) per 0.01 s control period: 2.5 ms by default, within
    1 % of a 20 times finer integration in sigma (tests/odv_env/test_vehicle.py). A whole
    multiple of the wheel loop periods per control period (``WheelControlParams.loop_rate_hz``);
    the wheel loops' rate does not change with it. Design (numerics)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            expected = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            if isinstance(expected, type) and not isinstance(getattr(self, f.name), expected):
                raise TypeError(f"SimConfig.{f.name} must be an odv_env.{expected.__name__}, "
                                f"got {type(getattr(self, f.name)).__name__} {getattr(self, f.name)!r}")
        if isinstance(self.substeps, (bool, np.bool_)) or not (isinstance(self.substeps, (int, np.integer))
                                                               and 1 <= self.substeps <= 1000):
            raise ValueError(f"SimConfig.substeps must be an integer in [1, 1000], got {self.substeps!r}")
        object.__setattr__(self, "substeps", int(self.substeps))

    def replace(self, **changes: object) -> "SimConfig":
        return dataclasses.replace(self, **changes)


_GROUPS = (("vehicle", VehicleParams), ("wheels", WheelControlParams), ("outer", OuterLoopParams),
           ("sensor", SensorParams))


@dataclass(frozen=True)
class ParameterField:
    """One parameter of a :class:`SimConfig`: its dotted path, source marker and reference."""

    path: str
    """``"group.field"`` (e.g. ``"vehicle.mass_kg"``) or ``"substeps"``."""
    source: str
    ref: str | None
    numeric: bool
    """A number or a tuple of numbers (scalable); False for switches and names."""


def parameter_fields() -> list[ParameterField]:
    """Every parameter of a ``SimConfig``, in declaration order, with its source marker."""
    out = []
    defaults = SimConfig()
    for group, cls in _GROUPS:
        for f in dataclasses.fields(cls):
            value = getattr(getattr(defaults, group), f.name)
            out.append(ParameterField(f"{group}.{f.name}", f.metadata.get("source", ""), f.metadata.get("ref"),
                                      _is_numeric(value)))
    for f in dataclasses.fields(SimConfig):
        if f.name not in dict(_GROUPS):
            out.append(ParameterField(f.name, f.metadata.get("source", ""), f.metadata.get("ref"), False))
    return out


def estimated_fields() -> list[str]:
    """The dotted paths of every numeric field marked ``"estimate"`` (what the sensitivity varies)."""
    return [p.path for p in parameter_fields() if p.source == "estimate" and p.numeric]


def _is_numeric(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    if isinstance(value, tuple):
        return all(_is_numeric(v) for v in value)
    return False


def get_value(config: SimConfig, path: str) -> Any:
    """The value at a dotted path (``"vehicle.mass_kg"``); KeyError naming the path if unknown."""
    obj: Any = config
    for part in path.split("."):
        if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            raise KeyError(f"{path!r} is not a SimConfig parameter (see odv_env.params.parameter_fields())")
        obj = getattr(obj, part)
    return obj


def with_value(config: SimConfig, path: str, value: Any) -> SimConfig:
    """A copy of ``config`` with the field at ``path`` set to ``value`` (validated)."""
    get_value(config, path)
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(config, **{head: value})
    return dataclasses.replace(config, **{head: dataclasses.replace(getattr(config, head), **{rest: value})})


def scaled(config: SimConfig, path: str, factor: float) -> SimConfig:
    """A copy of ``config`` with the numeric field at ``path`` multiplied by ``factor`` (tuples element-wise)."""
    value = get_value(config, path)
    if not _is_numeric(value):
        raise TypeError(f"{path!r} is not numeric ({value!r}): it cannot be scaled")
    return with_value(config, path, _scale(value, factor))


def _scale(value: Any, factor: float) -> Any:
    if isinstance(value, tuple):
        return tuple(_scale(v, factor) for v in value)
    return type(value)(value * factor) if isinstance(value, float) else value * factor


def _check_positive(obj: object, exclude: tuple[str, ...] = ()) -> None:
    for f in dataclasses.fields(obj):
        if f.name not in exclude:
            _check_number(obj, f.name, open_low=True)


def _check_non_negative(obj: object, name: str) -> None:
    _check_number(obj, name, open_low=False)


def _check_number(obj: object, name: str, open_low: bool) -> None:
    """A finite real number > 0 (or >= 0), stored as Python's int or float (a NumPy scalar or a
    subclass is converted; a bool, a string or an extended-precision float is refused)."""
    value = getattr(obj, name)
    number = _as_real(value)
    if number is None or not (number > 0 if open_low else number >= 0):
        kind = "" if number is not None or _as_real(value, finite=False) is not None else " (a real number)"
        raise ValueError(f"{type(obj).__name__}.{name} must be finite and {'>' if open_low else '>='} 0{kind}, "
                         f"got {value!r}")
    object.__setattr__(obj, name, number)


def _as_real(value: Any, finite: bool = True) -> int | float | None:
    """`value` as Python's int or float when it is a real number of at most double precision (and
    finite), else None."""
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, np.floating) and np.finfo(value).bits > 64):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and (math.isfinite(value) or not finite):
        return float(value)
    return None


def _check_flags(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{type(obj).__name__}.{name} must be True or False, got {value!r}")
        object.__setattr__(obj, name, bool(value))
