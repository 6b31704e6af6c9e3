"""``ODV-ZPath-v0``: one pass of a Z-command path per episode, the agent adding the feedforward.

The USU T1 omni-directional vehicle follows a reference path under the paper's cascade control
(Chen & Moore, Fig. 3/4): an outer PI loop on the inertial x, y, theta errors commands a velocity,
the wheel movement routine and the wheel PID loops realise it. The agent acts where the ILC would:
it adds a feedforward velocity u_ff at the outer loop's summing point, every control period
(0.01 s). Each step runs one period of the same numba kernel as ``odv_env.simulate_pass``, so a
pass stepped through with some u_ff gives bit for bit the numbers of the whole-pass call.

Action space
    ``Box(-1, 1, (3,), float32)``: u_ff of this period = action * ``action_limits``, i.e. at most
    (2 m/s, 2 m/s, 2.35 rad/s) by default (inertial x-dot, y-dot, theta-dot): the default vehicle's
    feedforward bounds (``odv_env.feedforward_bounds``), so an action can command any feedforward
    the vehicle can realise -- the reference velocities of the path families (<= 1.6 m/s) with
    room for corrections. A NaN, infinite or out-of-range action raises ``ValueError`` naming it.

Observation space
    ``Box(low, high, (12 + 3 * len(preview_steps),), float32)``, physical units, in this order:

    =====================  ===========================================================  ============
    entries                meaning                                                      bounds
    =====================  ===========================================================  ============
    0:3                    tracking error of the last period, measured: reference -     +-20 m,
                           measured pose (x m, y m, theta rad wrapped)                  +-20 m, +-pi
    3:3+3P                 reference velocity preview: r_dot at the next period + p     +-10 each
                           for p in ``preview_steps`` (default 0, 20, 50: now, 0.2 s,
                           0.5 s ahead), held at the path's end (m/s, m/s, rad/s)
    3+3P:6+3P              vehicle velocity estimate: finite difference of the measured  +-10 each
                           pose over the last ``velocity_window`` periods (default 10,
                           0.1 s; the operator sees poses, not the true velocity)
    6+3P:9+3P              the outer PI integrators (integral of the error, m s, m s,    +-1000,
                           rad s)                                                       +-1000, +-100
    9+3P                   phase: periods done / periods in the pass                    [0, 1]
    =====================  ===========================================================  ============

    With the default P = 3 the observation has 19 entries. Every entry is clipped to its bounds,
    which lie far outside normal operation (a value at a bound means the vehicle is lost), so the
    bounds are guaranteed. The measurement of a period happens inside the period, so the error the
    agent sees is one period old; the PI loop reacts to the new one within the period.

Reward
    ``-sum_j (e_j / error_scale_j)**2`` with e the measured error of the period just run and
    ``error_scale`` = (0.1 m, 0.1 m, 1 deg) by default: -1 per step for a 0.1 m error on one axis.
    The measured error is what the operator and the ILC environment's sigma see.

Starting state
    ``reset`` picks the scenario (script and vehicle; see "Scenarios" below), draws the sensor
    noise seed from ``self.np_random`` (``info["noise_seed"]``; ``odv_env.simulate_pass(trajectory,
    u_ff, config, seed=that)`` replays the pass), and puts the vehicle at rest on the path's first
    pose with empty integrators. The first observation has zero error and velocity.

Episode end
    After the last control period of the path (3001 steps on the Z-path) the episode is
    *terminated*, not truncated: the phase is part of the observation, so the end of the path is
    a terminal state of the task's MDP (a finite-horizon tracking task with nothing after it, and
    nothing to bootstrap), not a time limit imposed from outside. Stepping after it raises.
    The episode is also *terminated* when the pass is lost: a non-finite state, error or reward
    (an unstable vehicle, an absurd script) or a position error at the observation's bound
    (20 m). That step's observation is finite and inside the space (as every observation is:
    non-finite entries are 0, the rest clipped), ``info["reason"]`` says why, and its reward is
    the worst the rest of the pass could have given, the bound's cost for every period left, so
    that losing the vehicle never pays.

Scenarios
    ``gymnasium.make("ODV-ZPath-v0", split="paper", scenario=None, script=None, config=None)``:
    split is ``"paper"`` (the Z-path, default), ``"train"`` or ``"test"`` (``odv_env.scenarios``);
    scenario an index into it or a ``Scenario`` (None: drawn from ``self.np_random`` every reset);
    script (Z-command text) and config (``SimConfig``) replace the scenario's. ``reset(options=...)``
    takes the same four keys for that episode only; an options ``split`` without ``scenario``
    draws from that split.

Trials (the per-pass protocol of ``odv_env.wrappers.TrialToTrial``)
    ``reset(options={"trial": 0, ...})`` starts a trial sequence (the scenario as usual) and
    ``reset(options={"trial": i})`` replays the same path and vehicle as its trial i: the sensor
    noise of pass i is ``default_rng([noise_seed, i])``, as ``odv_env.Trial`` (and so
    ``ODV-ZPathILC-v0``) draws it. ``trial_protocol()`` and ``feedforward_bounds()`` tell the wrapper
    the axes, units and limits; ``TrialToTrial(gymnasium.make("ODV-ZPath-v0"))`` then gives the σ
    sequence of ``ODV-ZPathILC-v0`` (``tests/odv_env/test_wrappers.py``).

info
    ``"error"``: the per-axis measured error of the period (float64 (3,)), ``"u_fb"``: the PI
    output of the period (float64 (3,), m/s, m/s, rad/s), ``"saturated"``: the wheel movement
    routine had to desaturate the period's command (bool), ``"t"``: its time [s]; reset's info
    also has ``"noise_seed"`` and ``"scenario"`` (its name); a step that loses the pass adds
    ``"reason"``.

Rendering
    ``render_mode="rgb_array"`` (matplotlib Agg, no screen) or ``"human"`` (a pyplot window, drawn
    every 1/render_fps s of simulated time): the path, the vehicle's track and its wheels.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from numba import njit

from .. import kernel
from ..params import SimConfig
from ..render import RENDER_MODES
from ..scenarios import Scenario
from ..simulator import KernelArrays, PassResult, PassStepper
from ..trial import AXES, INFO_SCALE, MAX_POSITION_ERROR_M, feedforward_bounds
from .base import PathEnv

__all__ = ["ZPathEnv", "ACTION_LIMITS", "ERROR_SCALE", "PREVIEW_STEPS", "VELOCITY_WINDOW"]

# Defaults, in one place.
ACTION_LIMITS = tuple(feedforward_bounds(SimConfig()).upper)
"""|u_ff| at action +-1: m/s, m/s, rad/s -- the default vehicle's feedforward bounds (2 m/s, 2 m/s,
2.35 rad/s: its wheel speed limit, and that over its wheels' radius), so an action can command any
feedforward the vehicle can realise, and the trial-to-trial wrapper can replay what the
constrained update learns."""
ERROR_SCALE = (0.1, 0.1, math.radians(1.0))
"""Reward scales: an error of this size on one axis costs 1 per step (m, m, rad)."""
PREVIEW_STEPS = (0, 20, 50)
"""Reference-velocity preview, in periods after the next one."""
VELOCITY_WINDOW = 10
"""Periods over which the measured pose is differenced for the velocity estimate."""
_ERROR_BOUND = (20.0, 20.0, math.pi)
_VELOCITY_BOUND = (10.0, 10.0, 10.0)
_INTEGRAL_BOUND = (1000.0, 1000.0, 100.0)
_COMPLEX = (complex, np.complexfloating)


@njit(cache=True)
def _observe(k_done, ref_vel, meas, error, pi_integral, dt, preview, window, low, high, obs):
    """Fill ``obs`` after period ``k_done`` (-1: before the first period); see the module docstring."""
    n = ref_vel.shape[0]
    nxt = k_done + 1
    for j in range(3):
        obs[j] = error[k_done, j] if k_done >= 0 else 0.0
    i = 3
    for p in preview:
        row = min(nxt + p, n - 1)
        for j in range(3):
            obs[i + j] = ref_vel[row, j]
        i += 3
    back = min(window, k_done)
    for j in range(3):
        obs[i + j] = (meas[k_done, j] - meas[k_done - back, j]) / (back * dt) if back > 0 else 0.0
        obs[i + 3 + j] = pi_integral[j]
    i += 6
    obs[i] = nxt / n
    for i in range(obs.shape[0]):
        obs[i] = min(max(obs[i], low[i]), high[i]) if obs[i] == obs[i] else 0.0  # NaN: a lost pass (see step)


@njit(cache=True)
def _period(k, u0, u1, u2, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
            out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation,
            preview, window, weights, low, high, obs, err):
    """Period k with feedforward (u0, u1, u2): one kernel call, the observation, the reward.

    One jitted call per step: numba's dispatch costs about 1.5 us per call, the kernel about 1 us
    per period, so doing the observation here instead of in numpy is what makes the step cheap.
    """
    u_ff[k, 0] = u0
    u_ff[k, 1] = u1
    u_ff[k, 2] = u2
    kernel.run_periods(k, k + 1, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
                   out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation)
    reward = 0.0
    for j in range(3):
        err[j] = out_error[k, j]
        reward -= weights[j] * err[j] * err[j]
    _observe(k, ref_vel, out_meas, out_error, pi_integral, p[kernel.P_DT], preview, window, low, high, obs)
    return reward


def _triple(value: Sequence[float], name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise ValueError(f"{name} must be three finite numbers > 0 (x, y, theta), got {value!r}")
    return arr


class ZPathEnv(PathEnv):
    """One pass of a path per episode; the action is the feedforward u_ff of each period."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 25}

    def __init__(self, split: str = "paper", scenario: int | Scenario | None = None, script: str | None = None,
                 config: SimConfig | None = None, render_mode: str | None = None,
                 action_limits: Sequence[float] = ACTION_LIMITS, error_scale: Sequence[float] = ERROR_SCALE,
                 preview_steps: Sequence[int] = PREVIEW_STEPS, velocity_window: int = VELOCITY_WINDOW) -> None:
        self._init_path(split, scenario, script, config, render_mode)
        self.action_limits = _triple(action_limits, "action_limits")
        self._weights = 1.0 / _triple(error_scale, "error_scale") ** 2
        # A position error at the observation's bound costs at least this much per period.
        self._lost_below = -float(min(self._weights[0], self._weights[1])) * _ERROR_BOUND[0] ** 2
        self._preview = np.asarray(preview_steps, dtype=np.int64)
        if self._preview.ndim != 1 or len(self._preview) == 0 or np.any(self._preview < 0):
            raise ValueError(f"preview_steps must be a non-empty sequence of ints >= 0, got {preview_steps!r}")
        if not (isinstance(velocity_window, (int, np.integer)) and velocity_window >= 1):
            raise ValueError(f"velocity_window must be an int >= 1 (periods), got {velocity_window!r}")
        self._window = int(velocity_window)

        high = np.concatenate([_ERROR_BOUND, np.tile(_VELOCITY_BOUND, len(self._preview)), _VELOCITY_BOUND,
                               _INTEGRAL_BOUND, [1.0]]).astype(np.float32)
        low = -high
        low[-1] = 0.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
        self._low, self._high = low, high  # float32, the dtype the jitted clip compares in
        self._obs_dim = high.shape[0]

        self._stepper: PassStepper | None = None
        self._arrays: KernelArrays | None = None
        self._k = 0
        self._n = 0
        self._dt = 0.0
        self._frame_every = 1

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = dict(options or {})
        trial = options.pop("trial", None)
        if trial is not None and not (isinstance(trial, (int, np.integer)) and trial >= 0):
            raise ValueError(f"reset option 'trial' must be an int >= 0, got {trial!r}")
        if trial is None or trial == 0:
            self._start_episode(options)
        elif self.scenario is None:
            raise ValueError(f"reset option trial={trial} repeats the last episode's path, but there is none: "
                             "start with trial=0")
        elif options:
            raise ValueError(f"reset option trial={trial} repeats the last episode's path; it takes no other "
                             f"options, got {sorted(options)}")
        # trial i of a trial sequence: pass i of odv_env.Trial's noise, as ODV-ZPathILC-v0 draws it
        noise_seed = self.noise_seed if trial is None else [self.noise_seed, int(trial)]
        self._stepper = PassStepper(self.trajectory, self.scenario.config, seed=noise_seed)
        self._arrays = self._stepper.kernel_arrays()
        self._k = 0
        self._n = self._stepper.n
        self._dt = float(self.trajectory.dt)
        self._frame_every = max(1, round(1.0 / (self.metadata["render_fps"] * self._dt)))
        obs = np.empty(self._obs_dim, dtype=np.float32)
        a = self._arrays
        _observe(-1, a.ref_vel, a.pose, a.error, a.pi_integral, self._dt, self._preview, self._window, self._low, self._high, obs)
        self._render_human()
        return obs, {"error": np.zeros(3), "t": 0.0, "noise_seed": self.noise_seed, "scenario": self.scenario.name}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        k = self._k
        if k >= self._n:
            raise RuntimeError("the pass is over (or reset() was never called): call reset() first")
        u0, u1, u2 = self._action_values(action)
        lim = self.action_limits
        obs = np.empty(self._obs_dim, dtype=np.float32)  # a new array every step: callers keep them
        err = np.empty(3)
        reward = _period(k, u0 * lim[0], u1 * lim[1], u2 * lim[2], *self._arrays, self._preview, self._window,
                         self._weights, self._low, self._high, obs, err)
        self._k = self._stepper.k = k + 1
        terminated = self._k >= self._n
        a = self._arrays
        info = {"error": err, "u_fb": a.u_fb[k].copy(), "saturated": bool(a.saturation[k] & kernel.SAT_WHEEL_SPEED),
                "t": k * self._dt}
        if not reward > self._lost_below:  # cheap: a lost pass costs at least this (NaN fails it too)
            reason = self._lost(reward, err)
            if reason:
                reward, terminated, info["reason"] = self._lost_reward(k), True, reason
                self._n = self._k  # nothing after a lost pass: the next step raises as at the path's end
        if self.render_mode == "human" and (k % self._frame_every == 0 or terminated):
            self.render()
        return obs, reward, terminated, False, info

    def _started(self) -> bool:
        return self._stepper is not None

    def _frame(self) -> np.ndarray | None:
        st, k = self._stepper, self._k
        track = self._arrays.true_pose[:k]  # the true pose (a drawing, not an observation)
        return self._renderer.frame(st.reference, track, st.body[:3], st.wheel_pos, st.wheel[:, kernel.W_ANGLE],
                                    title=f"{self.scenario.name}  t = {k * self._dt:5.2f} s")

    # ------------------------------------------------------------------ helpers

    def trial_protocol(self) -> dict[str, Any]:
        """What ``odv_env.wrappers.TrialToTrial`` needs to know of these passes (see there)."""
        return {"axes": AXES, "info_scale": INFO_SCALE, "dt": 0.01, "feedforward_scale": tuple(self.action_limits),
                "sigma_max": (MAX_POSITION_ERROR_M, MAX_POSITION_ERROR_M, math.pi),
                "max_abs_error": (MAX_POSITION_ERROR_M, MAX_POSITION_ERROR_M, math.inf)}

    def feedforward_bounds(self) -> Any:
        """The feedforward this episode's vehicle can realise (``odv_env.feedforward_bounds``)."""
        if self.scenario is None:
            raise RuntimeError("call reset() first: the bounds follow the episode's vehicle")
        return feedforward_bounds(self.scenario.config)

    def _lost(self, reward: float, err: np.ndarray) -> str:
        """Why the pass is lost after this period ("" while it is not)."""
        if not (math.isfinite(reward) and np.isfinite(err).all()):
            return "non-finite state, error or reward"
        if abs(err[0]) >= _ERROR_BOUND[0] or abs(err[1]) >= _ERROR_BOUND[1]:
            return f"position error beyond {_ERROR_BOUND[0]:g} m"
        return ""

    def _lost_reward(self, k: int) -> float:
        """The cost of an error at the observation's bounds, for this period and every one left."""
        worst = float(np.sum(self._weights * np.square(_ERROR_BOUND)))
        return -worst * (self._n - k)

    def _action_values(self, action: Any) -> tuple[float, float, float]:
        """The three action values as floats; ValueError for anything not in the action space."""
        try:
            # Complex numbers are refused: numpy orders them, and float() would drop the imaginary part.
            if isinstance(action, np.ndarray):
                if action.shape != (3,) or action.dtype.kind == "c":
                    raise ValueError
                a0, a1, a2 = action
            else:
                a0, a1, a2 = action
                if isinstance(a0, _COMPLEX) or isinstance(a1, _COMPLEX) or isinstance(a2, _COMPLEX):
                    raise ValueError
            if -1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0 and -1.0 <= a2 <= 1.0:  # False for NaN too
                return float(a0), float(a1), float(a2)
        except (TypeError, ValueError):
            raise ValueError(f"action must be three real numbers in [-1, 1] (the action space), got {action!r}"
                             ) from None
        values = np.asarray(action)
        if values.dtype.kind not in "biuf":
            raise ValueError(f"action must be three real numbers in [-1, 1] (the action space), got {action!r}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"action must be finite, got {action!r} (NaN or infinite entries)")
        raise ValueError(f"action {action!r} is outside the action space [-1, 1]^3")

    def action_to_u_ff(self, action: Sequence[float]) -> np.ndarray:
        """The feedforward (m/s, m/s, rad/s) the env applies for an action, exactly (float64)."""
        return np.array(self._action_values(action)) * self.action_limits

    def u_ff_to_action(self, u_ff: np.ndarray) -> np.ndarray:
        """Actions (float32, (..., 3)) for feedforward rows u_ff; |u_ff| must be within the limits."""
        a = (np.asarray(u_ff, dtype=np.float64) / self.action_limits).astype(np.float32)
        if not np.all(np.abs(a) <= 1.0):
            raise ValueError(f"u_ff exceeds the action limits {tuple(self.action_limits)}")
        return a

    def _latest_pass(self) -> PassResult | None:
        return None if self._stepper is None else self._stepper.result()

