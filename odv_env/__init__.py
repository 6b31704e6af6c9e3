"""odv_env: a fast simulator of the USU T1 six-wheel omni-directional vehicle under cascade control.

The vehicle (parameters in `odv_env.params`, equations in the one kernel `odv_env.kernel`), the
Z-command path protocol (`odv_env.zcommands`), and drivers that run passes along a trajectory
(`odv_env.simulator`): `simulate_pass` (whole pass), `simulate_batch` (many passes on all cores)
and `PassStepper` (period by period, for the per-step environment); `Trial` runs successive passes
as the `trial(u_ff) -> (error, u_fb)` callable of `ilc.run`.
"""

from .params import OuterLoopParams, SensorParams, SimConfig, VehicleParams, WheelControlParams
from .simulator import PassResult, PassStepper, simulate_batch, simulate_pass
from .trial import Trial
from .zcommands import ZPATH_SCRIPT, ZCommandError, Trajectory, format_script, parse, trajectory, zpath

__all__ = [
    "ZPATH_SCRIPT", "ZCommandError", "Trajectory", "format_script", "parse", "trajectory", "zpath",
    "OuterLoopParams", "SensorParams", "SimConfig", "VehicleParams", "WheelControlParams",
    "PassResult", "PassStepper", "simulate_batch", "simulate_pass", "Trial",
]
