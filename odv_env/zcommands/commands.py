"""Z-command types and their geometry: what each command is and the segment it draws.

Each command is a frozen dataclass whose fields are its script arguments, with units and sign
checks; `_segment` turns a command and the pose where it starts into a ramp or an arc (the
trajectory generator of Chen & Moore, Sec. 4). The script syntax and the sampling rules are in
the documentation's Z-command guide (docs/zcommands.md).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import ClassVar, Iterable, NamedTuple, Union

import numpy as np

__all__ = [
    "COMMANDS",
    "Command",
    "CurveWithFixedOrientation",
    "CurveWithSpin",
    "Location",
    "SpinInPlace",
    "Translate",
    "TranslateWithSpin",
    "ZCommandError",
    "ZPATH_SCRIPT",
    "format_script",
]

ZPATH_SCRIPT = (
    "translatewithspin(10,0,1,18);\n"
    "translatewithspin(0,10,1.414,54);\n"
    "translatewithspin(10,10,1,90);\n"
)
"""The paper's Z-path (Sec. 4, "Simulation Example"), verbatim."""


_NOWHERE = 1e-9  # m or rad: a segment shorter than this goes nowhere


# --------------------------------------------------------------------------- errors


class Location(NamedTuple):
    """Where a command starts in its script (1-based)."""

    line: int
    column: int


class ZCommandError(ValueError):
    """A script or command that cannot be run; ``line``/``column`` are 1-based or None."""

    def __init__(self, problem: str, line: int | None = None, column: int | None = None):
        super().__init__(problem, line, column)
        self.problem = problem
        self.line = line
        self.column = column

    @classmethod
    def at(cls, problem: str, location: Location | None) -> ZCommandError:
        if location is None:
            return cls(problem)
        return cls(problem, location.line, location.column)

    def __str__(self) -> str:
        if self.line is None:
            return self.problem
        return f"line {self.line}, column {self.column}: {self.problem}"


# --------------------------------------------------------------------------- commands


class _Pose(NamedTuple):
    x: float  # m
    y: float  # m
    theta: float  # rad


def _arg(unit: str, *, positive: bool = False, nonzero: bool = False):
    """A command argument: its unit and the sign it must have."""
    return field(metadata={"unit": unit, "positive": positive, "nonzero": nonzero})


def _format_number(value: float) -> str:
    """Shortest text that parses back to exactly ``value`` (integers without '.0')."""
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


@dataclass(frozen=True)
class _Command:
    """Base of the Z-commands: argument checks, script name, source location."""

    name: ClassVar[str]
    source: Location | None = field(default=None, compare=False, repr=False, kw_only=True)

    def __post_init__(self) -> None:
        for f in self.arguments():
            value = getattr(self, f.name)
            if not isinstance(value, numbers.Real):
                raise TypeError(f"{self.name}: {f.name} must be a real number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        problem = _first_problem(type(self), self.values)
        if problem is not None:
            raise ZCommandError.at(f"{self.name}: {problem[1]}", self.source)

    @classmethod
    def arguments(cls) -> tuple:
        """The dataclass fields that are script arguments, in script order."""
        return tuple(f for f in fields(cls) if f.name != "source")

    @property
    def values(self) -> tuple[float, ...]:
        """The arguments' values, in script order."""
        return tuple(getattr(self, f.name) for f in self.arguments())

    def _segment(self, pose: _Pose) -> _Segment:
        raise NotImplementedError


def _first_problem(cls: type[_Command], values: Iterable[float]) -> tuple[int, str] | None:
    """(index, problem) of the first argument value ``cls`` cannot take, or None."""
    for index, (f, value) in enumerate(zip(cls.arguments(), values)):
        if not math.isfinite(value):
            return index, f"{f.name} must be a finite number, got {value!r}"
        if f.metadata["positive"] and value <= 0:
            return index, f"{f.name} must be > 0 {f.metadata['unit']}, got {_format_number(value)}"
        if f.metadata["nonzero"] and value == 0:
            return index, f"{f.name} must not be zero (the arc would go nowhere)"
    return None


@dataclass(frozen=True)
class Translate(_Command):
    """``translate(final_x, final_y, velocity)``: straight line, orientation held.

    final_x, final_y: end point [m]; velocity: speed along the line [m/s], > 0.
    """

    name: ClassVar[str] = "translate"
    final_x: float = _arg("m")
    final_y: float = _arg("m")
    velocity: float = _arg("m/s", positive=True)

    def _segment(self, pose: _Pose) -> _Segment:
        return _line(pose, self.final_x, self.final_y, self.velocity, None)


@dataclass(frozen=True)
class TranslateWithSpin(_Command):
    """``translatewithspin(final_x, final_y, velocity, final_orientation)``.

    Straight line to the end point while the orientation ramps linearly to
    final_orientation. final_x, final_y [m]; velocity [m/s], > 0;
    final_orientation: absolute [deg], reached by the signed, unwrapped turn.
    """

    name: ClassVar[str] = "translatewithspin"
    final_x: float = _arg("m")
    final_y: float = _arg("m")
    velocity: float = _arg("m/s", positive=True)
    final_orientation: float = _arg("deg")

    def _segment(self, pose: _Pose) -> _Segment:
        return _line(pose, self.final_x, self.final_y, self.velocity, self.final_orientation)


@dataclass(frozen=True)
class CurveWithSpin(_Command):
    """``curvewithspin(center_x, center_y, sweep, velocity, final_orientation)``.

    Circular arc about the centre from the current position, while the
    orientation ramps linearly to final_orientation. center_x, center_y [m];
    sweep [deg], positive = counter-clockwise, not zero; velocity: tangential
    speed [m/s], > 0; final_orientation: absolute [deg].
    """

    name: ClassVar[str] = "curvewithspin"
    center_x: float = _arg("m")
    center_y: float = _arg("m")
    sweep: float = _arg("deg", nonzero=True)
    velocity: float = _arg("m/s", positive=True)
    final_orientation: float = _arg("deg")

    def _segment(self, pose: _Pose) -> _Segment:
        return _arc(pose, self.center_x, self.center_y, self.sweep, self.velocity,
                    self.final_orientation)


@dataclass(frozen=True)
class CurveWithFixedOrientation(_Command):
    """``curvewithfixedorientation(center_x, center_y, sweep, velocity)``.

    The arc of :class:`CurveWithSpin` with the orientation held. center_x,
    center_y [m]; sweep [deg], positive = counter-clockwise, not zero;
    velocity: tangential speed [m/s], > 0.
    """

    name: ClassVar[str] = "curvewithfixedorientation"
    center_x: float = _arg("m")
    center_y: float = _arg("m")
    sweep: float = _arg("deg", nonzero=True)
    velocity: float = _arg("m/s", positive=True)

    def _segment(self, pose: _Pose) -> _Segment:
        return _arc(pose, self.center_x, self.center_y, self.sweep, self.velocity, None)


@dataclass(frozen=True)
class SpinInPlace(_Command):
    """``spininplace(final_orientation, angular_velocity)``: turn in place.

    final_orientation: absolute [deg], reached by the signed, unwrapped turn;
    angular_velocity: turn rate [deg/s], > 0 (the sign of the turn comes from
    final_orientation - current).
    """

    name: ClassVar[str] = "spininplace"
    final_orientation: float = _arg("deg")
    angular_velocity: float = _arg("deg/s", positive=True)

    def _segment(self, pose: _Pose) -> _Segment:
        theta = math.radians(self.final_orientation)
        turn = _turn(pose, theta)
        if abs(turn) < _NOWHERE:
            raise ZCommandError(f"goes nowhere: already at orientation "
                                f"{_format_number(self.final_orientation)} deg")
        return _Ramp(pose, _Pose(pose.x, pose.y, theta), abs(turn),
                     math.radians(self.angular_velocity))


Command = Union[Translate, TranslateWithSpin, CurveWithSpin, CurveWithFixedOrientation, SpinInPlace]

COMMANDS: dict[str, type[_Command]] = {
    cls.name: cls
    for cls in (Translate, TranslateWithSpin, CurveWithSpin, SpinInPlace, CurveWithFixedOrientation)
}
"""Script name -> command class, in the paper's order."""


# --------------------------------------------------------------------------- segments


@dataclass(frozen=True)
class _Ramp:
    """Pose moving linearly from start to end: a translate or a spin."""

    start: _Pose
    end: _Pose
    extent: float  # length [m] or turn [rad]
    rate: float  # speed [m/s] or [rad/s]

    def sample(self, frac: np.ndarray, duration: float):
        start = np.asarray(self.start)
        delta = np.asarray(self.end) - start
        pose = start + frac[:, None] * delta
        velocity = np.broadcast_to(delta / duration, pose.shape)
        return pose, velocity, np.zeros_like(pose)


@dataclass(frozen=True)
class _Arc:
    """Circular arc about ``center`` with the orientation ramping."""

    start: _Pose
    end: _Pose
    center: tuple[float, float]
    sweep: float  # rad, signed
    extent: float  # arc length [m]
    rate: float  # tangential speed [m/s]

    def sample(self, frac: np.ndarray, duration: float):
        cx, cy = self.center
        rx0, ry0 = self.start.x - cx, self.start.y - cy
        angle = frac * self.sweep
        cos, sin = np.cos(angle), np.sin(angle)
        rx, ry = rx0 * cos - ry0 * sin, rx0 * sin + ry0 * cos
        turn = self.end.theta - self.start.theta
        omega = self.sweep / duration
        pose = np.column_stack([cx + rx, cy + ry, self.start.theta + frac * turn])
        velocity = np.column_stack([-omega * ry, omega * rx, np.full_like(frac, turn / duration)])
        centripetal = -omega * omega  # not omega**2: a float power raises on overflow
        acceleration = np.column_stack([centripetal * rx, centripetal * ry, np.zeros_like(frac)])
        return pose, velocity, acceleration


_Segment = Union[_Ramp, _Arc]


def _turn(pose: _Pose, theta: float) -> float:
    turn = theta - pose.theta
    if not math.isfinite(turn):
        raise ZCommandError("the turn to the final orientation overflows")
    return turn


def _final_theta(pose: _Pose, final_orientation: float | None) -> float:
    """The end orientation [rad]: held when final_orientation is None."""
    if final_orientation is None:
        return pose.theta
    theta = math.radians(final_orientation)
    _turn(pose, theta)
    return theta


def _line(pose: _Pose, final_x: float, final_y: float, velocity: float,
          final_orientation: float | None) -> _Ramp:
    length = math.hypot(final_x - pose.x, final_y - pose.y)
    if not math.isfinite(length):
        raise ZCommandError("the line's length overflows")
    if length < _NOWHERE:
        hint = "" if final_orientation is None else "; use spininplace to turn in place"
        raise ZCommandError(f"goes nowhere: ({_format_number(final_x)}, "
                            f"{_format_number(final_y)}) is the current position{hint}")
    end = _Pose(final_x, final_y, _final_theta(pose, final_orientation))
    return _Ramp(pose, end, length, velocity)


def _arc(pose: _Pose, center_x: float, center_y: float, sweep: float, velocity: float,
         final_orientation: float | None) -> _Arc:
    rx, ry = pose.x - center_x, pose.y - center_y
    radius = math.hypot(rx, ry)
    sweep_rad = math.radians(sweep)
    length = radius * abs(sweep_rad)
    if not math.isfinite(length):
        raise ZCommandError("the arc's length overflows")
    if radius < _NOWHERE:
        raise ZCommandError("zero radius: the centre is the current position")
    if length < _NOWHERE:
        raise ZCommandError("goes nowhere: the arc's length is zero")
    cos, sin = math.cos(sweep_rad), math.sin(sweep_rad)
    end = _Pose(center_x + rx * cos - ry * sin, center_y + rx * sin + ry * cos,
                _final_theta(pose, final_orientation))
    return _Arc(pose, end, (center_x, center_y), sweep_rad, length, velocity)




def format_script(commands: Iterable[Command]) -> str:
    """The script text of ``commands``, one per line; ``parse`` inverts it exactly."""
    return "".join(
        f"{c.name}({','.join(_format_number(v) for v in c.values)});\n" for c in commands
    )


