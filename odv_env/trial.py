"""One ILC trial on the vehicle: the `trial(u_ff) -> (error, u_fb)` callable that `ilc.run` drives.

Pass i of a `Trial` draws its sensor noise from `numpy.random.default_rng([seed, i])`, so a trial
sequence is reproducible from one integer and independent of whoever else draws random numbers.
The reproduction, the trial-to-trial environment and the benchmark all run passes through this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import SimConfig
from .simulator import PassResult, TrajectoryLike, simulate_pass


@dataclass
class Trial:
    """Run successive passes of `trajectory` on the vehicle `config`, the noise seeded by (seed, pass)."""

    trajectory: TrajectoryLike
    config: SimConfig = field(default_factory=SimConfig)
    seed: int = 0
    passes: int = 0
    """How many passes have run."""
    last: PassResult | None = None
    """The latest pass, for plots and diagnostics."""

    def __call__(self, u_ff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.last = simulate_pass(self.trajectory, u_ff, self.config, seed=[self.seed, self.passes])
        self.passes += 1
        return self.last.error, self.last.u_fb

    @property
    def n_samples(self) -> int:
        return len(self.trajectory.t)
