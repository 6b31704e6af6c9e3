"""The plumbing both path environments share: options, the scenario of an episode, render, pass_result.

`PathEnv` is the base of ``ODV-ZPath-v0`` (`odv_env.envs.zpath`) and ``ODV-ZPathILC-v0``
(`odv_env.envs.zpath_ilc`). It checks the split and the render mode, keeps the scenario options
(split, scenario, script, config), draws an episode's scenario and sensor-noise seed in `reset`
(`_start_episode`), and implements `render`, `close` and `pass_result` on two template methods a
subclass provides: `_frame` (draw the current state) and `_latest_pass` (the pass so far, or None
before the first reset). The observation, action, reward and step logic are each subclass's own.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..params import SimConfig
from ..render import RENDER_MODES, PassRenderer
from ..scenarios import Scenario, check_split, episode_scenario
from ..simulator import PassResult
from ..zcommands import Trajectory

__all__ = ["PathEnv", "check_render_mode"]


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is None or one of `RENDER_MODES`; else a ValueError naming them."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
    return render_mode


class PathEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base of the environments that drive the vehicle along a scenario's path (see the module docstring)."""

    def _init_path(self, split: str, scenario: int | Scenario | None, script: str | None, config: SimConfig | None,
                   render_mode: str | None, *, learning_curve: bool = False) -> None:
        """Check and keep the scenario options and the render mode (call from ``__init__``)."""
        self.split = check_split(split)
        self._scenario, self._script, self._config = scenario, script, config
        self.render_mode = check_render_mode(render_mode)
        self.scenario: Scenario | None = None
        self.trajectory: Trajectory | None = None
        self.noise_seed: int | None = None
        self._renderer = (PassRenderer(render_mode, learning_curve=learning_curve) if render_mode is not None
                          else None)

    def _start_episode(self, options: dict[str, Any] | None, *args: float) -> None:
        """Pick the episode's scenario (``reset``'s options may override it), sample its path (``*args``:
        the trajectory's ``dt``, else the scenario's default) and draw the sensor-noise seed."""
        self.scenario = episode_scenario(self.split, self._scenario, self._script, self._config, options,
                                         self.np_random)
        self.trajectory = self.scenario.trajectory(*args)
        self.noise_seed = int(self.np_random.integers(2**63 - 1))

    def _render_human(self) -> None:
        """Draw the frame of a step or reset in ``"human"`` mode (the window's update)."""
        if self.render_mode == "human":
            self.render()

    # ------------------------------------------------------------------ template methods

    def _started(self) -> bool:
        """Whether ``reset`` has run (there is something to draw)."""
        raise NotImplementedError

    def _frame(self) -> np.ndarray | None:
        """The current frame from ``self._renderer`` (called after the checks of `render`)."""
        raise NotImplementedError

    def _latest_pass(self) -> PassResult | None:
        """The pass so far, or None before the first ``reset``."""
        raise NotImplementedError

    # ------------------------------------------------------------------ gymnasium API

    def render(self) -> np.ndarray | None:
        if self._renderer is None:
            gym.logger.warn("render() called without a render_mode; "
                            "make the env with render_mode='rgb_array' or 'human'")
            return None
        if not self._started():
            raise RuntimeError("call reset() before render()")
        return self._frame()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    def pass_result(self) -> PassResult:
        """The latest pass (every signal of every period run so far), as ``simulate_pass`` returns it."""
        result = self._latest_pass()
        if result is None:
            raise RuntimeError("call reset() first")
        return result
