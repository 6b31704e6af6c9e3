"""An SB3 callback that clocks a training run, for the training benchmarks (``bench_vector.py``,
``bench_train_trees.py``). It imports nothing of this project, so that a benchmark can load it
beside another source tree's ``baselines``."""

from __future__ import annotations

import time
from typing import Any


def clock() -> Any:
    """An SB3 callback that clocks a run: the time and step count at the first step (past
    ``learning_starts``, SAC's warm-up of random actions without learning) and at the end of
    learning, so that a run's steady rate leaves out what only its start and end cost (the warm-up,
    the first reset, which loads the compiled kernel in every fresh subprocess worker, and closing
    the envs); and, in between, the time spent collecting rollouts (policy and environment steps;
    the rest is learning), SB3 calling ``_on_rollout_start``/``_on_rollout_end`` around every
    collection. (SB3 is imported here, not at the top: it loads torch, which the env figures do
    without.)"""
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        first: tuple[float, int] | None = None
        last: tuple[float, int] | None = None
        collecting = 0.0
        _since: float | None = None

        def _on_rollout_start(self) -> None:
            self._since = time.perf_counter()

        def _on_step(self) -> bool:  # past SAC's warm-up of random actions (no learning yet)
            if self.first is None and self.num_timesteps > getattr(self.model, "learning_starts", 0):
                self.first = (time.perf_counter(), self.num_timesteps)
                self._since = self.first[0]  # the collection time counts from here too
            return True

        def _on_rollout_end(self) -> None:
            if self.first is not None and self._since is not None:
                self.collecting += time.perf_counter() - self._since
            self._since = None

        def _on_training_end(self) -> None:
            self.last = (time.perf_counter(), self.num_timesteps)

    return Clock()


def rates(callback: Any, what: str) -> tuple[float, float]:
    """The steady rate (steps/s from the first step past the warm-up to the end of learning) and
    the share of that time spent collecting rollouts, of a finished run clocked by ``callback``."""
    if callback.first is None or callback.last is None:
        raise RuntimeError(f"{what}: no step past learning_starts: raise --train-steps")
    (t0, n0), (t1, n1) = callback.first, callback.last
    return (n1 - n0) / (t1 - t0), callback.collecting / (t1 - t0)
