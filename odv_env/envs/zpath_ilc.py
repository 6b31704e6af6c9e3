"""``ODV-ZPathILC-v0``: trial to trial; the agent tunes the LSI² learning update between passes.

The environment is the paper's learning loop (Chen & Moore, Fig. 1 and Sec. 4) with the tuner left
open: its memory is an ``ilc.History`` (``env.unwrapped.history``: every pass's u_ff, u_fb, error,
saturation flags and settings); each step takes the settings of the next update -- the learning
gain γ, the local-integration half-width T_L and, if configured, the phase advance -- and hands
them to ``ilc.Learner.step`` (the one learning step; the filter lives only in ``ilc``), which
updates the feedforward and runs one whole pass of the vehicle with the fast kernel
(``odv_env.Trial``): one step = one LSI² update + one 3001-period pass on the Z-path.

The update
    ``update="constrained"`` (default): the constrained LSI² update. Nothing is learned from the
    samples where the last pass's command was infeasible (the wheel movement routine had to
    desaturate it: their u_fb is taken out of the filter's input); every new feedforward is
    projected onto the box the vehicle can realise (``odv_env.feedforward_bounds``: ±wheel speed
    limit in x and y, ± that over the farthest wheel's radius in θ); and the filter's ends pivot
    about fitted end values (``edge="fitted"``, see ``ilc.filters``). So neither an infeasible
    start or reversal nor the sensor noise at the path's end winds the memory up (the long-run table
    of docs/reproduction.md has the measurements that chose this combination).
    ``update="paper"``: the paper's unconstrained update with MATLAB's ``filtfilt`` ends
    (``edge="odd"``), as the reproduction runs it.

Action space
    ``Box(-1, 1, (d,), float32)``, laid out ``[γ, T_L, advance]``, each entry shared by the three
    axes (default) or one per axis x, y, theta (``per_axis=True``); the advance entries only with
    ``learn_advance=True`` (otherwise the advance is ``advance``, default 40 samples, the paper's).
    So d = 2 (default), 3, 6 or 9. An entry a in [-1, 1] maps affinely onto its range, u = (a+1)/2:

    =========  ========================================  =========================================
    setting    default range                             mapping
    =========  ========================================  =========================================
    γ          ``gamma_range`` = [0, 2]                  γ = lo + u (hi - lo)   (default γ = 1 + a)
    T_L        ``t_l_range`` = [0, 1] s                  snapped to the filter's grid: filtfilt:
                                                         boxcar N = 1 + 2 T_L/dt in [1, 201]
                                                         samples; eq4: M = T_L/dt in [0, 100]
    advance    ``advance_range`` = [0, 100] samples      nearest integer
    =========  ========================================  =========================================

    The ranges hold the paper's settings: γ 0.5 then 0.25 (a = -0.5, -0.75, exact in float32),
    ``filter="filtfilt"`` twice with N = 60, i.e. T_L = (N-1) dt/2 = 0.295 s (``ilc.LSI2``'s
    N = round(2 T_L/dt) + 1), and advance 40. ``settings_to_action(gamma, t_l, advance)`` and
    ``action_to_settings(action)`` convert exactly (``env.unwrapped``). T_L = 0 is the plain update
    (3) that the paper says will not work in practice; γ up to 2 lets a tuner find divergence.
    On a path too short for the filter, T_L is capped to the longest the path allows (the boxcar
    no longer than the path; ``info["settings"]`` shows what was applied).
    A NaN or infinite action, or one outside the space, raises ``ValueError`` naming the action.

Observation space
    ``Box(low, high, (25,), float32)``, only what an operator can measure, per axis (x, y, theta):

    =======  =========================================================  ==============================
    entries  meaning                                                    bounds
    =======  =========================================================  ==============================
    0:3      log σ of the last pass's measured error (σ in m, m, rad)   [log 1e-9, log σ_max]
    3:6      its change since the previous pass (0 at iteration 0)      +-(log σ_max - log 1e-9)
    6:9      log(σ / σ of iteration 0)                                   same
    9:12     dominant frequency of the last u_fb, rad/s: the DFT peak   [0, π/dt]
             (DC excluded; ``ilc.dominant_frequency``), the paper's
             design input for T_L (eq. (14)); 0 for a flat signal
    12:15    high-frequency share of u_ff: energy above                 [0, 1]
             ``high_frequency_hz`` (2 Hz) over all (0 when u_ff = 0),
             the precursor of the divergence that T_L is there to stop
    15:24    the settings of the last update: γ (3), T_L s (3),         [0, range's high]
             advance samples (3); zeros at iteration 0 (no update)
    24       iteration index i (0 .. iterations)                        [0, iterations]
    =======  =========================================================  ==============================

    σ_max = (``max_position_error_m``, same, π rad); every entry is clipped to its bounds (σ can
    not pass σ_max before the episode ends, see below), so no observation is ever NaN or infinite.

Reward
    ``-mean_axes log(σ_i / σ_0)`` after pass i: dimensionless, positive once the error is below the
    feedback-only pass's. The return over an episode is minus the area under the log learning
    curve (σ_i/σ_0 for i = 1 .. K): fast learning and a low final error both count, as in the
    benchmark's AUC metric.

Starting state
    ``reset`` picks the scenario (as in ``ODV-ZPath-v0``: ``split``/``scenario``/``script``/``config``
    in ``gymnasium.make`` kwargs or reset options), draws the noise seed from ``self.np_random``
    (``info["noise_seed"]``) and runs iteration 0, the feedback-only pass (u_ff = 0). Pass i of an
    episode uses the noise of ``odv_env.Trial(trajectory, config, seed=noise_seed)``'s pass i, so
    ``ilc.run(Trial(...), rule, K, shape=(n, 3))`` rebuilds the same sequence.

Episode end
    *Truncated* after ``iterations`` updates (K, default 10): learning could go on, K is only the
    budget of the experiment. *Terminated* on divergence (``ilc.Divergence``): a non-finite
    feedforward or pass, σ of any axis beyond ``divergence_factor`` (default 5) times its
    iteration-0 value, or a position error beyond ``max_position_error_m`` (5 m) anywhere in the
    pass. The size of the feedforward is not a divergence criterion: the constrained update keeps
    it feasible, and a large but steady feedforward is not a diverging one. The divergent step's
    reward is the worst the rest of the episode could have given,
    ``-(K - i + 1) mean_axes log(σ_max / σ_0)``, so that diverging never pays; its observation holds
    σ = σ_max.

info
    ``"iteration"``, ``"sigma"`` (Table 1's per-axis σ: x m, y m, theta_deg; capped at σ_max),
    ``"diverged"``, ``"reason"``, ``"noise_seed"``, ``"scenario"``; step infos add ``"settings"``
    (``ilc.Settings.as_dict()``).

Rendering
    ``"rgb_array"`` / ``"human"``: the path with iteration 0's and the last pass's tracks, and the
    learning curve (σ per axis against iteration).

The logic (spaces, action map, observation, reward, learning step, info) lives in
``odv_env.envs.trial_to_trial.TrialToTrialCore``, shared with ``odv_env.wrappers.TrialToTrial``: this
environment is that wrapper around ``ODV-ZPath-v0`` with the per-period protocol replaced by whole
passes in the kernel (the fast path; a test checks both give the same σ sequence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

import ilc

from ..params import SimConfig
from ..render import RENDER_MODES
from ..scenarios import Scenario
from ..simulator import PassResult
from ..trial import AXES, INFO_SCALE, MAX_POSITION_ERROR_M, Trial, feedforward_bounds
from .trial_to_trial import (ADVANCE_RANGE, DIVERGENCE_FACTOR, FILTER, GAMMA_RANGE, HIGH_FREQUENCY_HZ, ITERATIONS,
                             PAPER_ADVANCE, T_L_RANGE_S, UPDATES, TrialToTrialCore)
from .base import PathEnv

__all__ = ["ZPathILCEnv", "TrialEnvConfig", "GAMMA_RANGE", "T_L_RANGE_S", "ADVANCE_RANGE", "PAPER_ADVANCE", "ITERATIONS",
           "DIVERGENCE_FACTOR", "UPDATES", "FILTER", "MAX_POSITION_ERROR_M", "AXES", "INFO_SCALE"]



@dataclass(frozen=True)
class TrialEnvConfig:
    """The options of ``ODV-ZPathILC-v0`` beyond the scenario and the render mode, checked when made.

    ``gymnasium.make("ODV-ZPathILC-v0", iterations=5, ...)`` takes them as keyword arguments; the
    module docstring says what each one does. Units: t_l_range in seconds, advance and
    advance_range in samples, high_frequency_hz in Hz, max_position_error_m in metres.
    """

    iterations: int = ITERATIONS
    per_axis: bool = False
    learn_advance: bool = False
    advance: int = PAPER_ADVANCE
    filter: str = FILTER
    passes: int | None = None
    gamma_range: tuple[float, float] = GAMMA_RANGE
    t_l_range: tuple[float, float] = T_L_RANGE_S
    advance_range: tuple[int, int] = ADVANCE_RANGE
    high_frequency_hz: float = HIGH_FREQUENCY_HZ
    max_position_error_m: float = MAX_POSITION_ERROR_M
    divergence_factor: float = DIVERGENCE_FACTOR
    update: str = UPDATES[0]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_position_error_m) and self.max_position_error_m > 0):
            raise ValueError(f"max_position_error_m must be finite and > 0, got {self.max_position_error_m!r}")
        TrialToTrialCore()._init_core(**self.core_options())  # the core's own checks, once, here

    def core_options(self) -> dict[str, Any]:
        """The keyword arguments of ``TrialToTrialCore._init_core`` for the vehicle's three axes."""
        options = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "max_position_error_m"}
        limit = float(self.max_position_error_m)
        return dict(axes=AXES, info_scale=INFO_SCALE, sigma_max=(limit, limit, math.pi),
                    max_abs_error=(limit, limit, math.inf), dt=0.01, **options)


class ZPathILCEnv(TrialToTrialCore, PathEnv):
    """Trial-to-trial ILC tuning: the action sets the next LSI² update, a step runs one whole pass."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 4}

    def __init__(self, split: str = "paper", scenario: int | Scenario | None = None, script: str | None = None,
                 config: SimConfig | None = None, render_mode: str | None = None,
                 env_config: TrialEnvConfig | None = None, **options: Any) -> None:
        """``options`` are `TrialEnvConfig`'s fields (they override ``env_config``'s)."""
        self.env_config = replace(env_config or TrialEnvConfig(), **options)
        self.max_position_error_m = float(self.env_config.max_position_error_m)
        self._init_core(**self.env_config.core_options())
        self._init_path(split, scenario, script, config, render_mode, learning_curve=True)
        self._first: PassResult | None = None

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        u_ff = self._reset_prepare(seed, options)
        return self._reset_finish(u_ff, self._trial(u_ff.copy()))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        settings = self._step_settings(action)
        u_ff = self._step_feedforward(settings)
        return self._step_finish(settings, u_ff, None if u_ff is None else self._trial(u_ff.copy()))

    # The halves of reset and step around their pass, for ``ZPathILCVectorEnv``, which runs the
    # passes of all its sub-environments in one kernel call in between.

    def _reset_prepare(self, seed: int | None, options: dict[str, Any] | None) -> np.ndarray:
        """Seed, pick the scenario and the noise seed; iteration 0's feedforward (zeros)."""
        super().reset(seed=seed)
        self._start_episode(options, self.dt)
        trial = Trial(self.trajectory, self.scenario.config, seed=self.noise_seed)
        return self._reset_begin(trial, self.trajectory.n, self.learner(self.scenario.config),
                                 {"noise_seed": self.noise_seed, "scenario": self.scenario.name})

    def _reset_finish(self, u_ff: np.ndarray, outputs: tuple[np.ndarray, ...],
                      features: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self._reset_end(u_ff, outputs, features)
        self._first = self._trial.last
        self._render_human()
        return obs, info

    def _step_finish(self, settings: ilc.Settings, u_ff: np.ndarray | None, outputs: tuple[np.ndarray, ...] | None,
                     features: np.ndarray | None = None) -> tuple[np.ndarray, float, bool, bool, dict]:
        result = self._step_end(settings, u_ff, outputs, features)
        self._render_human()
        return result

    def learner(self, config: SimConfig) -> ilc.Learner:
        """The learning step this environment takes on a vehicle ``config``: its update and divergence rule."""
        return self._make_learner(feedforward_bounds(config))

    def _started(self) -> bool:
        return self._trial is not None

    def _frame(self) -> np.ndarray | None:
        last = self._trial.last
        sigma = np.array(self.sigmas) * np.asarray(INFO_SCALE)
        return self._renderer.frame(self.trajectory.pose, last.true_pose, first_track=self._first.true_pose,
                                    sigma=sigma, title=f"{self.scenario.name}  iteration {self.iteration}")

    def _latest_pass(self) -> PassResult | None:
        return None if self._trial is None else self._trial.last
