"""Z-commands: the path protocol of the USU ODV and its trajectory generator.

A mission planner describes a path as a *script* of parameterised manoeuvres, the
Z-commands (Chen & Moore, Sec. 4). The trajectory generator turns a script into
time signals built from steps, ramps and arcs: within one command the speed is
constant, the position follows a straight ramp or a circular arc, and the body
orientation a linear ramp.

Script syntax
-------------
A script is a sequence of commands, each ``name(arg, arg, ...);``, for example
the paper's Z-path::

    translatewithspin(10,0,1,18);
    translatewithspin(0,10,1.414,54);
    translatewithspin(10,10,1,90);

- Names are case-insensitive; underscores and hyphens inside a name are ignored,
  so ``TranslateWithSpin``, ``translate_with_spin`` and ``translate-with-spin``
  are the same command.
- Arguments are decimal numbers (``10``, ``-2.5``, ``.5``, ``1e-3``), separated by
  commas. NaN and infinity are rejected.
- Every command ends with ``;``, the last one included (a truncated
  transmission is then an error, not a shorter path).
- Whitespace, line breaks and ``#`` comments (to the end of the line) may
  appear between any two tokens; a line may hold any number of commands and a
  command may span lines.
- An empty script (nothing but whitespace and comments) parses to an empty
  list; a trajectory needs at least one command.

Commands
--------
Positions are in metres, speeds in m/s, orientations in degrees, angular speeds
in deg/s. Orientations are *absolute* (the body's heading in the inertial
frame, counter-clockwise from +x), and a ramp goes the signed difference
``final - current`` without wrapping: from 0 to 350 the body turns +350 deg, to
-10 it turns -10 deg. Every command starts from the pose where the previous one
ended (the first one from the start pose).

``translate(final_x, final_y, velocity)``
    Straight line to (final_x, final_y) at ``velocity``; orientation held.
``translatewithspin(final_x, final_y, velocity, final_orientation)``
    Straight line to (final_x, final_y) at ``velocity``; the orientation ramps
    linearly to ``final_orientation`` over the move.
``curvewithspin(center_x, center_y, sweep, velocity, final_orientation)``
    Circular arc about (center_x, center_y), starting from the current position
    (which fixes the radius) and sweeping ``sweep`` degrees (positive =
    counter-clockwise, may exceed 360) at tangential speed ``velocity``; the
    orientation ramps linearly to ``final_orientation``.
``curvewithfixedorientation(center_x, center_y, sweep, velocity)``
    The same arc with the orientation held.
``spininplace(final_orientation, angular_velocity)``
    Turn in place to ``final_orientation`` at ``angular_velocity`` (> 0).

Errors
------
Anything that is not a valid script raises :class:`ZCommandError` (a
``ValueError``) with ``line`` and ``column`` (1-based; lines end at ``\\n``,
columns count characters) and ``problem``, e.g.
``line 3, column 1: unknown command 'foo' (expected one of translate, ...)``.
:func:`parse` rejects unknown commands, a wrong number of arguments, arguments
that are not numbers, NaN or infinity, a speed that is not > 0, a zero sweep,
and missing parentheses, commas or ``;``. :func:`trajectory` walks the commands
from the start pose and rejects a segment that goes nowhere (a translate to the
current point, an arc about the current point, a spin to the current
orientation; "nowhere" is under 1e-9 m or 1e-9 rad), naming the command's line
and column.

Trajectory
----------
:func:`trajectory` samples the script every ``dt`` seconds (the control
period); the :class:`Trajectory` holds the time ``t`` (n,), the reference
``pose`` (n, 3) as [x m, y m, theta rad] (radians, unlike the script's
degrees), its ``velocity`` (n, 3) [m/s, m/s, rad/s] and ``acceleration``
(n, 3) [m/s², m/s², rad/s²].

- Each command lasts a whole number of control periods,
  ``max(1, round(length / (velocity * dt)))``, so segments start and end
  exactly on samples. The effective speed differs from the commanded one by at
  most ``dt / (2 * duration)`` relative (a segment shorter than half a period
  still lasts one period and runs slower).
- Sample k is at ``t = k * dt``; n is the total number of steps plus one. The
  Z-path takes 3 x 1000 steps: 3001 samples over 30 s.
- ``velocity[k]`` is the velocity of the segment in progress over
  ``[t_k, t_k+1)`` (exact for ramps: ``pose[k+1] = pose[k] + dt * velocity[k]``;
  for arcs it is the tangent at ``t_k``). It steps at segment boundaries. The
  vehicle stops at the end of the script, so the last sample's velocity and
  acceleration are zero.
- ``acceleration`` is the exact derivative inside segments: zero on ramps,
  centripetal on arcs. The velocity steps at boundaries are not differentiated
  (no impulses).
- A trajectory is capped at ``max_steps`` steps (default 2 000 000, 5.5 h at
  0.01 s), a guard against a mistyped speed or coordinate.
"""

from __future__ import annotations

import bisect
import math
import numbers
import re
from dataclasses import dataclass, field, fields
from typing import ClassVar, Iterable, NamedTuple, Union

import numpy as np

__all__ = [
    "COMMANDS",
    "Command",
    "CurveWithFixedOrientation",
    "CurveWithSpin",
    "Location",
    "MAX_STEPS",
    "SpinInPlace",
    "Trajectory",
    "Translate",
    "TranslateWithSpin",
    "ZCommandError",
    "ZPATH_SCRIPT",
    "format_script",
    "parse",
    "trajectory",
    "zpath",
]

ZPATH_SCRIPT = (
    "translatewithspin(10,0,1,18);\n"
    "translatewithspin(0,10,1.414,54);\n"
    "translatewithspin(10,10,1,90);\n"
)
"""The paper's Z-path (Sec. 4, "Simulation Example"), verbatim."""

MAX_STEPS = 2_000_000
"""Default cap on a trajectory's steps (5.5 h at 0.01 s), a guard against typos."""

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


# --------------------------------------------------------------------------- parsing

_BOM = "\ufeff"
_SPACE = re.compile(r"(?:\s+|#[^\n]*)*")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
_WORD = re.compile(r"[^\s,();#]+")
_NUMBER = re.compile(
    r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:e[+-]?\d+)?|nan|inf(?:inity)?)", re.ASCII | re.IGNORECASE
)


def _short(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "..."


class _Scanner:
    """A position in a script, with line/column bookkeeping."""

    def __init__(self, text: str):
        self.text = text
        self.pos = 0
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def skip(self) -> None:
        """Skip whitespace and comments."""
        self.pos = _SPACE.match(self.text, self.pos).end()

    def at_end(self) -> bool:
        return self.pos >= len(self.text)

    def take(self, pattern: re.Pattern) -> str:
        match = pattern.match(self.text, self.pos)
        if match is None:
            return ""
        self.pos = match.end()
        return match.group()

    def take_char(self, char: str) -> bool:
        if self.text.startswith(char, self.pos):
            self.pos += 1
            return True
        return False

    def found(self) -> str:
        return "end of script" if self.at_end() else repr(self.text[self.pos])

    def location(self, pos: int | None = None) -> Location:
        pos = self.pos if pos is None else pos
        line = bisect.bisect_right(self._line_starts, pos)
        return Location(line, pos - self._line_starts[line - 1] + 1)

    def error(self, problem: str, pos: int | None = None) -> ZCommandError:
        return ZCommandError.at(problem, self.location(pos))


def _normalize(name: str) -> str:
    return name.lower().replace("_", "").replace("-", "")


def parse(text: str) -> list[Command]:
    """Parse a Z-command script into commands; raise ZCommandError if it is not one.

    Each command keeps its position in ``source`` (ignored by ==). Whether the
    segments go somewhere depends on the start pose and is checked by
    :func:`trajectory`.
    """
    if not isinstance(text, str):
        raise TypeError(f"a script is a str, got {type(text).__name__}"
                        + (" (decode it first, e.g. data.decode('utf-8'))" if isinstance(text, (bytes, bytearray))
                           else ""))
    if text.startswith(_BOM):
        text = text[1:]  # a byte-order mark that an editor put first: not part of the script (nor a column)
    scanner = _Scanner(text)
    commands = []
    scanner.skip()
    while not scanner.at_end():
        commands.append(_parse_command(scanner))
        scanner.skip()
    return commands


def _name_like(word: str) -> bool:
    """Letters, digits, '_' and '-' in any script: what a user means as one name."""
    return all(c.isalnum() or c in "_-" for c in word)


def _parse_command(s: _Scanner) -> Command:
    start = s.pos
    name = s.take(_NAME)
    word = _WORD.match(s.text, start)
    if word is not None and word.group() != name and word.group()[0].isalpha() and _name_like(word.group()):
        # A name with letters the grammar does not take ('tränslate'): quote all of it, not 'tr'.
        raise s.error(f"unknown command {_short(word.group())!r} (expected one of {', '.join(COMMANDS)})", start)
    if not name:
        raise s.error(f"expected a command name, found {s.found()}")
    cls = COMMANDS.get(_normalize(name))
    if cls is None:
        raise s.error(f"unknown command {_short(name)!r} (expected one of {', '.join(COMMANDS)})",
                      start)
    s.skip()
    if not s.take_char("("):
        raise s.error(f"expected '(' after {_short(name)!r}, found {s.found()}")
    arguments = _parse_arguments(s, cls.name)
    close = s.pos
    s.skip()
    if not s.take_char(";"):
        raise s.error(f"missing ';' after {cls.name}(...)", close)
    return _build(cls, arguments, s, start)


def _parse_arguments(s: _Scanner, name: str) -> list[tuple[float, int]]:
    """Parse ``arg, ...)`` after the '(' into (value, position) pairs."""
    s.skip()
    if s.take_char(")"):
        return []
    arguments: list[tuple[float, int]] = []
    while True:
        pos = s.pos
        k = len(arguments) + 1
        word = s.take(_WORD)
        if not word:
            raise s.error(f"expected argument {k} of {name}, found {s.found()}")
        if not _NUMBER.fullmatch(word):
            raise s.error(f"argument {k} of {name}: {_short(word)!r} is not a number", pos)
        arguments.append((float(word), pos))
        s.skip()
        if s.take_char(")"):
            return arguments
        if not s.take_char(","):
            raise s.error(f"expected ',' or ')' after argument {k} of {name}, found {s.found()}")
        s.skip()


def _build(cls: type[_Command], arguments: list[tuple[float, int]], s: _Scanner,
           start: int) -> Command:
    """Check the arity and values of parsed arguments and make the command."""
    expected = cls.arguments()
    if len(arguments) != len(expected):
        names = ", ".join(f.name for f in expected)
        raise s.error(f"{cls.name} takes {len(expected)} arguments ({names}), "
                      f"got {len(arguments)}", start)
    values = [value for value, _ in arguments]
    problem = _first_problem(cls, values)
    if problem is not None:
        raise s.error(f"{cls.name}: {problem[1]}", arguments[problem[0]][1])
    return cls(*values, source=s.location(start))


def format_script(commands: Iterable[Command]) -> str:
    """The script text of ``commands``, one per line; ``parse`` inverts it exactly."""
    return "".join(
        f"{c.name}({','.join(_format_number(v) for v in c.values)});\n" for c in commands
    )


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled reference: arrays are read-only, rows are samples ``t = k * dt``.

    t: (n,) [s]; pose: (n, 3) [x m, y m, theta rad]; velocity: (n, 3)
    [m/s, m/s, rad/s], zero at the last sample; acceleration: (n, 3)
    [m/s², m/s², rad/s²], zero on ramps, centripetal on arcs, zero at the last
    sample; segment_starts: (len(commands),) sample index where each command
    starts; commands: the commands; dt: sample period [s].
    """

    t: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    segment_starts: np.ndarray
    commands: tuple[Command, ...]
    dt: float

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return (self.n - 1) * self.dt


def trajectory(commands: Iterable[Command] | str, dt: float = 0.01,
               start: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
               max_steps: int = MAX_STEPS) -> Trajectory:
    """Sample a script (text or commands) every ``dt`` s from ``start`` = (x m, y m, theta rad).

    Raises ZCommandError for an empty script, a segment that goes nowhere from
    the pose where it starts, or more than ``max_steps`` steps in all; ValueError
    for a bad ``dt`` or ``start``.
    """
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt!r}")
    pose = _Pose(*(float(v) for v in start))
    if not all(math.isfinite(v) for v in pose):
        raise ValueError(f"start must be three finite numbers (x m, y m, theta rad), got {start!r}")
    if isinstance(commands, str):
        commands = parse(commands)
    elif isinstance(commands, (bytes, bytearray)):
        raise TypeError(f"a script is text (str), got {type(commands).__name__}: decode it first, "
                        "e.g. data.decode('utf-8')")
    try:
        commands = tuple(commands)
    except TypeError:
        raise TypeError(f"commands must be a script (str) or an iterable of Z-commands, got "
                        f"{type(commands).__name__}") from None
    for index, command in enumerate(commands):
        if not isinstance(command, _Command):
            raise TypeError(f"command {index + 1} is of type {type(command).__name__!r}, not a Z-command "
                            f"(one of {', '.join(cls.__name__ for cls in COMMANDS.values())})")
    if not commands:
        raise ZCommandError("no commands: a trajectory needs at least one")
    segments = _plan(commands, pose)
    steps = _steps(segments, commands, dt, max_steps)
    return _sample(segments, steps, commands, dt)


def _located(command: _Command, index: int, problem: str) -> ZCommandError:
    return ZCommandError.at(f"{command.name} (command {index + 1}): {problem}", command.source)


def _plan(commands: tuple[Command, ...], pose: _Pose) -> list[_Segment]:
    """Walk the commands from ``pose``: each one's segment starts where the last ended."""
    segments = []
    for index, command in enumerate(commands):
        try:
            segment = command._segment(pose)
        except ZCommandError as error:
            raise _located(command, index, error.problem) from None
        segments.append(segment)
        pose = segment.end
    return segments


def _steps(segments: list[_Segment], commands: tuple[Command, ...], dt: float,
           max_steps: int) -> list[int]:
    """Each segment's whole number of control periods, max(1, round(duration / dt))."""
    steps, total = [], 0
    for index, (segment, command) in enumerate(zip(segments, commands)):
        ratio = segment.extent / segment.rate / dt if segment.rate > 0 else math.inf
        count = max(1, round(ratio)) if ratio <= max_steps else max_steps + 1
        total += count
        if total > max_steps:
            raise _located(command, index, f"the trajectory would exceed max_steps = {max_steps}")
        steps.append(count)
    return steps


def _sample(segments: list[_Segment], steps: list[int], commands: tuple[Command, ...],
            dt: float) -> Trajectory:
    n = sum(steps) + 1
    pose, velocity, acceleration = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    starts = np.concatenate([[0], np.cumsum(steps)[:-1]]).astype(np.intp)
    with np.errstate(over="ignore", invalid="ignore"):
        for segment, first, count in zip(segments, starts, steps):
            rows = slice(first, first + count)
            frac = np.arange(count) / count
            pose[rows], velocity[rows], acceleration[rows] = segment.sample(frac, count * dt)
    pose[-1] = segments[-1].end
    _check_finite(commands, starts, pose, velocity, acceleration)
    arrays = [np.arange(n) * dt, pose, velocity, acceleration, starts]
    for array in arrays:
        array.setflags(write=False)
    return Trajectory(*arrays, commands=commands, dt=dt)


def _check_finite(commands: tuple[Command, ...], starts: np.ndarray, *arrays: np.ndarray) -> None:
    bad = ~np.all([np.isfinite(a).all(axis=1) for a in arrays], axis=0)
    if bad.any():
        index = int(np.searchsorted(starts, np.argmax(bad), side="right")) - 1
        raise _located(commands[index], index, "the trajectory overflows floating point")


def zpath(dt: float = 0.01) -> Trajectory:
    """The paper's Z-path sampled every ``dt`` s from (0, 0, 0): 30 s, 3001 samples at 0.01 s."""
    return trajectory(ZPATH_SCRIPT, dt)
