"""The trajectory sampler: a script's segments sampled every control period into a `Trajectory`.

Each command lasts a whole number of control periods, ``max(1, round(length / (velocity * dt)))``;
the sampling rules (what ``velocity[k]`` and ``acceleration[k]`` mean at segment boundaries) are in
the documentation's Z-command guide (docs/zcommands.md). The module is not called ``trajectory`` so
that it does not shadow the `trajectory` function in the package namespace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from .commands import COMMANDS, ZPATH_SCRIPT, Command, ZCommandError, _Command, _Pose, _Segment
from .parser import parse

__all__ = ["MAX_STEPS", "Trajectory", "trajectory", "zpath"]

MAX_STEPS = 2_000_000
"""Default cap on a trajectory's steps (5.5 h at 0.01 s), a guard against typos."""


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
    t = np.arange(n) * dt
    for array in (t, pose, velocity, acceleration, starts):
        array.setflags(write=False)
    return Trajectory(t, pose, velocity, acceleration, starts, commands=commands, dt=dt)


def _check_finite(commands: tuple[Command, ...], starts: np.ndarray, *arrays: np.ndarray) -> None:
    bad = ~np.all([np.isfinite(a).all(axis=1) for a in arrays], axis=0)
    if bad.any():
        index = int(np.searchsorted(starts, np.argmax(bad), side="right")) - 1
        raise _located(commands[index], index, "the trajectory overflows floating point")


def zpath(dt: float = 0.01) -> Trajectory:
    """The paper's Z-path sampled every ``dt`` s from (0, 0, 0): 30 s, 3001 samples at 0.01 s."""
    return trajectory(ZPATH_SCRIPT, dt)
