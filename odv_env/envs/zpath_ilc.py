"""``ODV-ZPathILC-v0``: trial to trial; the agent tunes the LSI² learning update between passes.

The environment is the paper's learning loop (Chen & Moore, Fig. 1 and Sec. 4) with the tuner left
open: it keeps the ILC memory (the feedforward u_ff and the last pass's feedback u_fb); each step
takes the settings of the next update -- the learning gain γ, the local-integration half-width T_L
and, if configured, the phase advance -- applies ``ilc.LSI2`` (the filter lives only in ``ilc``) and
runs one whole pass of the vehicle with the fast kernel (``odv_env.Trial``): one step = one LSI²
update + one 3001-period pass on the Z-path.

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
    budget of the experiment. *Terminated* on divergence: a non-finite feedforward or pass, a
    feedforward beyond ``max_u_ff`` (10 m/s or rad/s; the wheels top out at 2 m/s), or a position
    error beyond ``max_position_error_m`` (5 m). The divergent step's reward is the worst the rest
    of the episode could have given, ``-(K - i + 1) mean_axes log(σ_max / σ_0)``, so that diverging
    never pays; its observation holds σ = σ_max.

info
    ``"iteration"``, ``"sigma"`` (Table 1's per-axis σ: x m, y m, theta_deg; capped at σ_max),
    ``"diverged"``, ``"reason"``, ``"noise_seed"``, ``"scenario"``; step infos add ``"settings"``
    (``ilc.Settings.as_dict()``).

Rendering
    ``"rgb_array"`` / ``"human"``: the path with iteration 0's and the last pass's tracks, and the
    learning curve (σ per axis against iteration).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import scipy.fft
from gymnasium import spaces

import ilc

from ..params import SimConfig
from ..render import RENDER_MODES, PassRenderer
from ..scenarios import SPLITS, Scenario, episode_scenario
from ..simulator import PassResult
from ..trial import Trial

__all__ = ["ZPathILCEnv", "GAMMA_RANGE", "T_L_RANGE_S", "ADVANCE_RANGE", "PAPER_ADVANCE", "ITERATIONS"]

# Defaults, in one place.
ITERATIONS = 10
"""K: learning updates (steps) per episode."""
GAMMA_RANGE = (0.0, 2.0)
"""γ at action -1 and +1 (the paper: 0.5, 0.25; eq. (18): γ <= √2)."""
T_L_RANGE_S = (0.0, 1.0)
"""T_L [s] at action -1 and +1 (the paper's N = 40..80 is T_L = 0.195..0.395 s)."""
ADVANCE_RANGE = (0, 100)
"""Phase advance [samples] at action -1 and +1, when it is learned."""
PAPER_ADVANCE = 40
"""The fixed phase advance [samples] when it is not learned (Sec. 4)."""
FILTER = "filtfilt"
"""The paper's realisation of LSI² (``ilc.LSI2(filter="filtfilt")``; passes default 2)."""
HIGH_FREQUENCY_HZ = 2.0
"""Above this, u_ff's energy counts as high-frequency (a 0.295 s boxcar's first zero is 1.7 Hz)."""
MAX_POSITION_ERROR_M = 5.0
"""A pass whose x or y error exceeds this has diverged."""
MAX_U_FF = 10.0
"""A feedforward beyond this (m/s or rad/s) has diverged."""
_SIGMA_FLOOR = 1e-9  # log σ's lower bound (m or rad): only a noiseless, perfect pass gets there
_DFT_PAD = 4  # zero-padding of the u_fb DFT: as fine a peak as ilc's default 8 here, at half the cost
_AXES = ("x", "y", "theta")


class ZPathILCEnv(gym.Env[np.ndarray, np.ndarray]):
    """Trial-to-trial ILC tuning: the action sets the next LSI² update, a step runs one whole pass."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 4}

    def __init__(self, split: str = "paper", scenario: int | Scenario | None = None, script: str | None = None,
                 config: SimConfig | None = None, render_mode: str | None = None, iterations: int = ITERATIONS,
                 per_axis: bool = False, learn_advance: bool = False, advance: int = PAPER_ADVANCE,
                 filter: str = FILTER, passes: int | None = None,
                 gamma_range: tuple[float, float] = GAMMA_RANGE, t_l_range: tuple[float, float] = T_L_RANGE_S,
                 advance_range: tuple[int, int] = ADVANCE_RANGE, high_frequency_hz: float = HIGH_FREQUENCY_HZ,
                 max_position_error_m: float = MAX_POSITION_ERROR_M, max_u_ff: float = MAX_U_FF) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        if not (isinstance(iterations, (int, np.integer)) and iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
        if filter not in ilc.laws.FILTERS:
            raise ValueError(f"filter must be one of {ilc.laws.FILTERS}, got {filter!r}")
        self.split, self._scenario, self._script, self._config = split, scenario, script, config
        self.render_mode = render_mode
        self.iterations = int(iterations)
        self.per_axis, self.learn_advance = bool(per_axis), bool(learn_advance)
        self.filter = filter
        self.passes = ilc.laws.default_passes(filter) if passes is None else passes
        ilc.Settings(1.0, 0.0, 0, filter, self.passes)  # validates passes now rather than at the first step
        self.dt = 0.01
        self.gamma_range = _range(gamma_range, "gamma_range")
        self.t_l_range = _range(t_l_range, "t_l_range")
        self.advance_range = _range(advance_range, "advance_range", integer=True)
        self.advance = _range((advance, advance), "advance", integer=True)[0]
        # T_L lives on the filter's grid: half samples for filtfilt's boxcar (N = 1 + 2 T_L/dt), whole
        # samples for eq. (4)'s M; the action picks a grid point, so a setting maps back exactly.
        self._t_l_step = self.dt / 2.0 if filter == "filtfilt" else self.dt
        self._q_lo = math.ceil(self.t_l_range[0] / self._t_l_step - 1e-9)
        self._q_count = math.floor(self.t_l_range[1] / self._t_l_step + 1e-9) - self._q_lo
        for name, value in (("high_frequency_hz", high_frequency_hz), ("max_position_error_m", max_position_error_m),
                            ("max_u_ff", max_u_ff)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        self.high_frequency_hz = float(high_frequency_hz)
        self.max_position_error_m = float(max_position_error_m)
        self.max_u_ff = float(max_u_ff)
        self._log_sigma_max = np.log([self.max_position_error_m, self.max_position_error_m, math.pi])
        self._log_floor = math.log(_SIGMA_FLOOR)

        width = 3 if self.per_axis else 1
        self._blocks = ("gamma", "t_l") + (("advance",) if self.learn_advance else ())
        self.action_space = spaces.Box(-1.0, 1.0, (width * len(self._blocks),), dtype=np.float32)
        span = self._log_sigma_max - self._log_floor
        settings_high = np.concatenate([np.full(3, self.gamma_range[1]), np.full(3, self.t_l_range[1]),
                                        np.full(3, max(self.advance_range[1], self.advance))])
        low = np.concatenate([np.full(3, self._log_floor), -span, -span, np.zeros(3), np.zeros(3), np.zeros(9), [0.0]])
        high = np.concatenate([self._log_sigma_max, span, span, np.full(3, math.pi / self.dt), np.ones(3),
                               settings_high, [self.iterations]])
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

        self.scenario: Scenario | None = None
        self.trajectory = None
        self.noise_seed: int | None = None
        self.iteration = 0
        self.sigmas: list[np.ndarray] = []  # per pass, m, m, rad (capped at σ_max)
        self._trial: Trial | None = None
        self._u_ff = self._u_fb = None
        self._features = np.zeros(6)  # dominant frequency (3), high-frequency share (3): last finite values
        self._settings_obs = np.zeros(9)
        self._first: PassResult | None = None
        self._done = True
        self._renderer = PassRenderer(render_mode, learning_curve=True) if render_mode is not None else None

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.scenario = episode_scenario(self.split, self._scenario, self._script, self._config, options,
                                         self.np_random)
        self.trajectory = self.scenario.trajectory(self.dt)
        self.noise_seed = int(self.np_random.integers(2**63 - 1))
        self._trial = Trial(self.trajectory, self.scenario.config, seed=self.noise_seed)
        self._u_ff = np.zeros((self.trajectory.n, 3))
        error, self._u_fb = self._trial(self._u_ff)  # iteration 0: feedback only
        self._first = self._trial.last
        self.iteration = 0
        self._settings_obs = np.zeros(9)
        diverged, reason = self._diverged_pass(error, self._u_fb)
        sigma = self._sigma(error, diverged)
        self.sigmas = [sigma]
        self._update_features(self._u_fb, self._u_ff)
        self._done = False  # even a failed iteration 0 gets a step: its update then ends the episode cleanly
        obs = self._observation(sigma, sigma)
        if self.render_mode == "human":
            self.render()
        return obs, self._info(sigma, diverged, reason)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._done:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
        settings = self.action_to_settings(action)
        u_ff = np.asarray(settings.law().update(self._u_ff, self._u_fb, dt=self.dt), dtype=float)
        i = self.iteration + 1
        diverged, reason = self._diverged_feedforward(u_ff)
        if not diverged:
            error, u_fb = self._trial(u_ff)  # the pass copies u_ff: the memory stays ours
            diverged, reason = self._diverged_pass(error, u_fb)
        self.iteration = i
        self._settings_obs = np.concatenate([settings.gamma, settings.t_l, settings.advance]).astype(float)
        previous = self.sigmas[-1]
        if diverged:
            sigma = np.exp(self._log_sigma_max)
            reward = -(self.iterations - i + 1) * float(np.mean(self._log_sigma_max - np.log(self.sigmas[0])))
        else:
            self._u_ff, self._u_fb = u_ff, u_fb
            self._update_features(u_fb, u_ff)
            sigma = self._sigma(error, False)
            reward = -float(np.mean(np.log(sigma) - np.log(self.sigmas[0])))
        self.sigmas.append(sigma)
        terminated = diverged
        truncated = not diverged and i >= self.iterations
        self._done = terminated or truncated
        obs = self._observation(sigma, previous)
        info = self._info(sigma, diverged, reason)
        info["settings"] = settings.as_dict()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self._renderer is None:
            gym.logger.warn("render() called without a render_mode; "
                            "make the env with render_mode='rgb_array' or 'human'")
            return None
        if self._trial is None:
            raise RuntimeError("call reset() before render()")
        last = self._trial.last
        sigma = np.array(self.sigmas)
        sigma[:, 2] = np.degrees(sigma[:, 2])
        return self._renderer.frame(self.trajectory.pose, last.true_pose, first_track=self._first.true_pose,
                                    sigma=sigma, title=f"{self.scenario.name}  iteration {self.iteration}")

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    # ------------------------------------------------------------------ actions <-> settings

    def action_to_settings(self, action: Any) -> ilc.Settings:
        """The LSI² settings an action stands for (per axis), after checking it is in the space."""
        a = self._check_action(action)
        width = 3 if self.per_axis else 1
        blocks = {name: np.broadcast_to(a[b * width:(b + 1) * width], 3) for b, name in enumerate(self._blocks)}
        u = {name: (values.astype(np.float64) + 1.0) / 2.0 for name, values in blocks.items()}
        lo, hi = self.gamma_range
        gamma = lo + u["gamma"] * (hi - lo)
        q = self._q_lo + np.rint(u["t_l"] * self._q_count)
        t_l = q * self.dt / 2.0 if self.filter == "filtfilt" else q * self.dt  # as ilc.PaperRule writes N
        if self.learn_advance:
            lo, hi = self.advance_range
            advance = (lo + np.rint(u["advance"] * (hi - lo))).astype(int)
        else:
            advance = np.full(3, self.advance)
        return ilc.Settings(gamma, t_l, advance, self.filter, self.passes)

    def settings_to_action(self, gamma: float | Sequence[float], t_l: float | Sequence[float],
                           advance: int | Sequence[int] | None = None) -> np.ndarray:
        """The action (float32) that gives these settings: γ, T_L [s] and advance [samples], each a
        scalar or one per axis (per-axis values need ``per_axis=True`` unless they are equal).

        T_L is snapped to the filter's grid (filtfilt: N = 1 + 2 T_L/dt, so the paper's N = 60 is
        T_L = 0.295 s); ``advance`` may be left out (or equal the fixed one) when it is not learned.
        ValueError when a setting is outside its range.
        """
        blocks = {"gamma": self._per_axis_setting(gamma, "gamma"), "t_l": self._per_axis_setting(t_l, "t_l")}
        lo, hi = self.gamma_range
        a = {"gamma": _to_unit(blocks["gamma"], lo, hi, "gamma")}
        q = np.rint(blocks["t_l"] / self._t_l_step) - self._q_lo
        if np.any(q < 0) or np.any(q > self._q_count):
            raise ValueError(f"t_l {t_l!r} s is outside t_l_range {self.t_l_range}")
        a["t_l"] = 2.0 * q / self._q_count - 1.0 if self._q_count else np.zeros_like(q)
        if self.learn_advance:
            if advance is None:
                raise ValueError("advance is part of the action (learn_advance=True): give it")
            lo, hi = self.advance_range
            a["advance"] = _to_unit(self._per_axis_setting(advance, "advance"), lo, hi, "advance")
        elif advance is not None and not np.all(np.asarray(advance) == self.advance):
            raise ValueError(f"advance is fixed at {self.advance} samples (learn_advance=False), got {advance!r}")
        return np.concatenate([a[name] for name in self._blocks]).astype(np.float32)

    def _per_axis_setting(self, value: Any, name: str) -> np.ndarray:
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
        if arr.shape not in ((1,), (3,)) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be one finite number or one per axis (3), got {value!r}")
        if not self.per_axis:
            if not np.all(arr == arr[0]):
                raise ValueError(f"{name} is shared by the axes (per_axis=False), got different values {value!r}")
            return arr[:1]
        return np.broadcast_to(arr, 3).copy()

    def _check_action(self, action: Any) -> np.ndarray:
        shape = self.action_space.shape
        if np.iscomplexobj(action):  # np.asarray(..., float64) would drop the imaginary part silently
            raise ValueError(f"action must be {shape[0]} real numbers in [-1, 1], got {action!r}")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be {shape[0]} numbers in [-1, 1], got {action!r}") from None
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape} ({self._layout()}), got shape {a.shape}: {action!r}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {action!r} (NaN or infinite entries)")
        if np.any(np.abs(a) > 1.0):
            raise ValueError(f"action {action!r} is outside the action space [-1, 1]^{shape[0]}")
        return a

    def _layout(self) -> str:
        axes = [f"{b}_{ax}" for b in self._blocks for ax in _AXES] if self.per_axis else list(self._blocks)
        return ", ".join(axes)

    # ------------------------------------------------------------------ measurements

    def _diverged_feedforward(self, u_ff: np.ndarray) -> tuple[bool, str]:
        largest = np.max(np.abs(u_ff))  # NaN if any entry is NaN
        if not np.isfinite(largest):
            return True, "non-finite feedforward"
        if largest > self.max_u_ff:
            return True, f"feedforward beyond {self.max_u_ff:g}"
        return False, ""

    def _diverged_pass(self, error: np.ndarray, u_fb: np.ndarray) -> tuple[bool, str]:
        if not (np.all(np.isfinite(error)) and np.all(np.isfinite(u_fb))):
            return True, "non-finite error or feedback"
        if np.max(np.abs(error[:, :2])) > self.max_position_error_m:
            return True, f"position error beyond {self.max_position_error_m:g} m"
        return False, ""

    def _sigma(self, error: np.ndarray, diverged: bool) -> np.ndarray:
        """Per-axis σ (m, m, rad), in [floor, σ_max] (σ_max when diverged)."""
        if diverged:
            return np.exp(self._log_sigma_max)
        return np.clip(ilc.sigma(error), _SIGMA_FLOOR, np.exp(self._log_sigma_max))

    def _update_features(self, u_fb: np.ndarray, u_ff: np.ndarray) -> None:
        if not (np.all(np.isfinite(u_fb)) and np.all(np.isfinite(u_ff))):
            return  # keep the last finite values
        omega = ilc.dominant_frequency(u_fb, self.dt, pad_factor=_DFT_PAD)
        self._features[:3] = np.where(np.isfinite(omega), omega, 0.0)
        n = u_ff.shape[0]
        nfft = scipy.fft.next_fast_len(n, real=True)  # zero-padding: the share barely moves, the FFT is 10x faster
        power = np.abs(scipy.fft.rfft(u_ff, n=nfft, axis=0)) ** 2
        high = scipy.fft.rfftfreq(nfft, self.dt) > self.high_frequency_hz
        total = power.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            self._features[3:] = np.where(total > 0, power[high].sum(axis=0) / total, 0.0)

    def _observation(self, sigma: np.ndarray, previous: np.ndarray) -> np.ndarray:
        log_s = np.log(sigma)
        obs = np.concatenate([log_s, log_s - np.log(previous), log_s - np.log(self.sigmas[0]), self._features,
                              self._settings_obs, [self.iteration]])
        return np.clip(obs, self.observation_space.low, self.observation_space.high).astype(np.float32)

    def _info(self, sigma: np.ndarray, diverged: bool, reason: str) -> dict[str, Any]:
        return {"iteration": self.iteration,
                "sigma": {"x": float(sigma[0]), "y": float(sigma[1]), "theta_deg": float(np.degrees(sigma[2]))},
                "diverged": diverged, "reason": reason, "noise_seed": self.noise_seed, "scenario": self.scenario.name}

    def pass_result(self) -> PassResult:
        """The latest pass (all its signals)."""
        if self._trial is None or self._trial.last is None:
            raise RuntimeError("call reset() first")
        return self._trial.last


def _range(value: Sequence[float], name: str, integer: bool = False) -> tuple:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
        raise ValueError(f"{name} must satisfy 0 <= low <= high (finite), got {value!r}")
    if integer:
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"{name} must be whole samples, got {value!r}")
        return int(lo), int(hi)
    return lo, hi


def _to_unit(values: np.ndarray, lo: float, hi: float, name: str) -> np.ndarray:
    if np.any(values < lo) or np.any(values > hi):
        raise ValueError(f"{name} {values.tolist()} is outside its range [{lo:g}, {hi:g}]")
    return 2.0 * (values - lo) / (hi - lo) - 1.0 if hi > lo else np.zeros_like(values)
