"""odv_env: a fast simulator of the USU T1 six-wheel omni-directional vehicle under cascade control.

The vehicle (parameters in `odv_env.params`, equations in the one kernel `odv_env.kernel`), the
Z-command path protocol (`odv_env.zcommands`), and drivers that run passes along a trajectory
(`odv_env.simulator`): `simulate_pass` (whole pass), `simulate_batch` (many passes on all cores)
and `PassStepper` (period by period, for the per-step environment); `Trial` runs successive passes
as the `trial(u_ff) -> (error, u_fb)` callable of `ilc.run` (`run_ilc_batch`: many learning runs
at once, their passes batched). The sensor-noise models are `odv_env.sensors`. Scenarios (`odv_env.scenarios`: the
paper's Z-path and the generated train and test splits) feed the two Gymnasium environments
(`odv_env.envs`), registered on import as `ODV-ZPath-v0` (one pass per episode) and
`ODV-ZPathILC-v0` (trial to trial), with benchmark v2's `ODV-ZPathILCTrack-v0` (`odv_env.tracks`).
"""

from .params import OuterLoopParams, SensorParams, SimConfig, VehicleParams, WheelControlParams
from .simulator import PassResult, PassStepper, simulate_batch, simulate_pass
from .trial import Trial, feedforward_bounds, run_ilc_batch, run_trials
from .zcommands import ZPATH_SCRIPT, ZCommandError, Trajectory, format_script, parse, trajectory, zpath
from .scenarios import SPLITS, Scenario, make_scenario, test_scenarios
from .envs import ENV_IDS  # registers the Gymnasium ids (entry points: the env modules load on make)

_LAZY = {"ZPathEnv": "odv_env.envs.zpath", "ZPathILCEnv": "odv_env.envs.zpath_ilc"}


def __getattr__(name: str):
    # The env classes load on first use: the ILC env pulls in ilc and scipy.signal (half a second),
    # which a user of the simulator alone should not pay for.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'odv_env' has no attribute {name!r}")


__all__ = [
    "ZPATH_SCRIPT", "ZCommandError", "Trajectory", "format_script", "parse", "trajectory", "zpath",
    "OuterLoopParams", "SensorParams", "SimConfig", "VehicleParams", "WheelControlParams",
    "PassResult", "PassStepper", "simulate_batch", "simulate_pass", "Trial", "feedforward_bounds", "run_ilc_batch", "run_trials",
    "SPLITS", "Scenario", "make_scenario", "test_scenarios", "ENV_IDS", "ZPathEnv", "ZPathILCEnv",
]
