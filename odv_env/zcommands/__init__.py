"""Z-commands: the path protocol of the USU ODV (Chen & Moore, Sec. 4) and its trajectory generator.

A mission planner describes a path as a *script* of parameterised manoeuvres, e.g. the paper's
Z-path (`ZPATH_SCRIPT`)::

    translatewithspin(10,0,1,18);
    translatewithspin(0,10,1.414,54);
    translatewithspin(10,10,1,90);

`parse` turns a script into command objects (`commands`), `trajectory` samples them every control
period into a `Trajectory` of pose, velocity and acceleration (`trajectories`). Anything that is
not a valid script raises `ZCommandError` (a ``ValueError``) with the 1-based ``line`` and
``column``. The syntax, the commands' arguments and units, and the sampling rules are in the
documentation's Z-command guide (docs/zcommands.md).
"""

from .commands import (
    COMMANDS,
    ZPATH_SCRIPT,
    Command,
    CurveWithFixedOrientation,
    CurveWithSpin,
    Location,
    SpinInPlace,
    Translate,
    TranslateWithSpin,
    ZCommandError,
    format_script,
)
from .parser import parse
from .trajectories import MAX_STEPS, Trajectory, trajectory, zpath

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
