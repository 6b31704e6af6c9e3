"""One ILC trial on the vehicle: the `trial(u_ff) -> (error, u_fb, saturated)` callable `ilc` drives,
and the feedforward bounds the vehicle's parameters imply.

Pass i of a `Trial` draws its sensor noise from `numpy.random.default_rng([seed, i])`, so a trial
sequence is reproducible from one integer and independent of whoever else draws random numbers.
The reproduction, the trial-to-trial environment and the benchmark all run passes through this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from typing import TYPE_CHECKING

import numpy as np

from .kernel import SAT_WHEEL_SPEED
from .params import SimConfig
from .simulator import PassResult, TrajectoryLike, simulate_pass

if TYPE_CHECKING:
    import ilc


AXES = ("x", "y", "theta_deg")
"""The ILC's axes as its environments report them (info["sigma"] keys): x, y in m, theta in degrees."""
INFO_SCALE = (1.0, 1.0, 180.0 / math.pi)
"""From σ's units (m, m, rad) to the reported ones (Table 1's: m, m, degrees)."""
MAX_POSITION_ERROR_M = 5.0
"""A pass whose x or y error exceeds this has diverged (the trial-to-trial environments' rule)."""


@dataclass
class Trial:
    """Run successive passes of `trajectory` on the vehicle `config`, the noise seeded by (seed, pass).

    A call returns the measured error, the PI output u_fb and a per-sample flag of where the pass
    met the actuator limits in `saturation_flags` (`odv_env.kernel.SAT_*` bits; default: where the
    wheel movement routine had to desaturate the command, i.e. where the command itself was
    infeasible). Drive-force saturation is not in the default: it happens at every sharp corner
    while learning there still pays (σ_x on the Z-path halves more slowly by far when it masks).
    """

    trajectory: TrajectoryLike
    config: SimConfig = field(default_factory=SimConfig)
    seed: int = 0
    passes: int = 0
    """How many passes have run."""
    last: PassResult | None = None
    """The latest pass, for plots and diagnostics."""
    saturation_flags: int = SAT_WHEEL_SPEED
    """Which `odv_env.kernel.SAT_*` limits count as saturated in the returned flag."""

    def __call__(self, u_ff: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        self.last = simulate_pass(self.trajectory, u_ff, self.config, seed=[self.seed, self.passes])
        self.passes += 1
        return self.last.error, self.last.u_fb, (self.last.saturation & self.saturation_flags) != 0

    @property
    def n_samples(self) -> int:
        return len(self.trajectory.t)


def feedforward_bounds(config: SimConfig) -> "ilc.Bounds":
    """The feedforward the vehicle can realise, per inertial axis (x m/s, y m/s, theta rad/s).

    No wheel turns faster than `wheel_speed_max_m_s`, so no translation faster than that is feasible,
    and no rotation faster than that speed over the farthest wheel's radius: a feedforward beyond
    these would only be desaturated away (the wind-up the constrained update prevents). The bounds
    follow each scenario's vehicle.
    """
    import ilc  # here, not at the top: `import odv_env` for the simulator alone stays light (no scipy.signal)

    v = config.vehicle
    speed = v.wheel_speed_max_m_s
    radius = float(np.max(np.hypot(*np.asarray(v.wheel_positions_m, dtype=float).T)))
    rate = speed / radius
    return ilc.Bounds((-speed, -speed, -rate), (speed, speed, rate))
