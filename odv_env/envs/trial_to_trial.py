"""The trial-to-trial logic shared by ``ODV-ZPathILC-v0`` and ``odv_env.wrappers.TrialToTrial``.

One place for what makes an environment "tune an ILC between trials": the action (the next LSI²
update's γ, T_L and, optionally, advance, each shared by the axes or one per axis) and its exact
map to ``ilc.Settings``; the observation (per-axis log σ, its change, log σ/σ₀, the dominant
frequency of u_fb, the high-frequency share of u_ff, the last settings, the iteration); the
reward (−mean_axes log σ_i/σ₀); the learning step (``ilc.Learner``, constrained or the paper's)
with its divergence rule; and the info dict. How a trial is run is the subclass's business: the
registered id runs whole passes in the kernel, the wrapper steps a per-pass environment.

A subclass calls :meth:`TrialToTrialCore._init_core` from its ``__init__``, then
:meth:`_core_reset` with the episode's trial function and :meth:`_core_step` with each action.
The layout of the spaces for ``n_axes`` axes (3 on the vehicle):

=================  ==========================================================================
observation        log σ (a), Δ log σ (a), log σ/σ₀ (a), dominant frequency of u_fb rad/s (a),
                   high-frequency share of u_ff (a), γ (a), T_L s (a), advance samples (a), i
action             [γ, T_L, advance] blocks in [-1, 1], each of width 1 (shared) or a (per axis);
                   advance only with ``learn_advance``
=================  ==========================================================================
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.fft
from gymnasium import spaces

import ilc

__all__ = ["TrialToTrialCore", "spectral_features", "GAMMA_RANGE", "T_L_RANGE_S", "ADVANCE_RANGE", "PAPER_ADVANCE", "ITERATIONS",
           "FILTER", "HIGH_FREQUENCY_HZ", "DIVERGENCE_FACTOR", "UPDATES"]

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
DIVERGENCE_FACTOR = 5.0
"""A pass whose σ on any axis exceeds this multiple of iteration 0's has diverged."""
UPDATES = ("constrained", "paper")
"""``update=`` choices: the constrained LSI² update (default, first), or the paper's unconstrained one."""
_SIGMA_FLOOR = 1e-9  # log σ's lower bound: only a noiseless, perfect pass gets there
_DFT_PAD = 2  # zero-padding of the u_fb DFT, the peak refined between bins: finer than 4x padding alone, at a third of its cost

TrialFunction = Callable[[np.ndarray], tuple[np.ndarray, ...]]
Projection = ilc.Bounds | Callable[[np.ndarray], np.ndarray] | None


class TrialToTrialCore:
    """The trial-to-trial environment's logic over any ``trial(u_ff) -> (error, u_fb[, saturated])``."""

    def _init_core(self, *, axes: Sequence[str], info_scale: Sequence[float], sigma_max: Sequence[float],
                   max_abs_error: Sequence[float], dt: float, iterations: int, per_axis: bool, learn_advance: bool,
                   advance: int, filter: str, passes: int | None, gamma_range: tuple[float, float],
                   t_l_range: tuple[float, float], advance_range: tuple[int, int], high_frequency_hz: float,
                   divergence_factor: float, update: str) -> None:
        """Validate the options and build the spaces (see the module docstring for the layout)."""
        if not (isinstance(iterations, (int, np.integer)) and iterations >= 1):
            raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
        if filter not in ilc.laws.FILTERS:
            raise ValueError(f"filter must be one of {ilc.laws.FILTERS}, got {filter!r}")
        if update not in UPDATES:
            raise ValueError(f"update must be one of {UPDATES}, got {update!r}")
        self.axes = tuple(axes)
        n_axes = len(self.axes)
        self._info_scale = _positive(info_scale, n_axes, "info_scale")
        self._sigma_max = _positive(sigma_max, n_axes, "sigma_max")
        self._max_abs_error = _positive(max_abs_error, n_axes, "max_abs_error", allow_inf=True)
        self.update = update
        self.edge = "fitted" if update == "constrained" else "odd"
        self.iterations = int(iterations)
        self.per_axis, self.learn_advance = bool(per_axis), bool(learn_advance)
        self.filter = filter
        self.passes = ilc.laws.default_passes(filter) if passes is None else passes
        ilc.Settings(1.0, 0.0, 0, filter, self.passes)  # validates passes now rather than at the first step
        self.dt = float(dt)
        self.gamma_range = _range(gamma_range, "gamma_range")
        self.t_l_range = _range(t_l_range, "t_l_range")
        self.advance_range = _range(advance_range, "advance_range", integer=True)
        self.advance = _range((advance, advance), "advance", integer=True)[0]
        # T_L lives on the filter's grid: half samples for filtfilt's boxcar (N = 1 + 2 T_L/dt), whole
        # samples for eq. (4)'s M; the action picks a grid point, so a setting maps back exactly.
        self._t_l_step = self.dt / 2.0 if filter == "filtfilt" else self.dt
        self._q_lo = math.ceil(self.t_l_range[0] / self._t_l_step - 1e-9)
        self._q_count = math.floor(self.t_l_range[1] / self._t_l_step + 1e-9) - self._q_lo
        for name, value, low in (("high_frequency_hz", high_frequency_hz, 0.0),
                                 ("divergence_factor", divergence_factor, 1.0)):
            if not (math.isfinite(value) and value > low):
                raise ValueError(f"{name} must be finite and > {low:g}, got {value!r}")
        self.high_frequency_hz = float(high_frequency_hz)
        self.divergence_factor = float(divergence_factor)
        self._log_sigma_max = np.log(self._sigma_max)
        self._log_floor = math.log(_SIGMA_FLOOR)

        a = n_axes
        width = a if self.per_axis else 1
        self._blocks = ("gamma", "t_l") + (("advance",) if self.learn_advance else ())
        self.action_space = spaces.Box(-1.0, 1.0, (width * len(self._blocks),), dtype=np.float32)
        span = self._log_sigma_max - self._log_floor
        settings_high = np.concatenate([np.full(a, self.gamma_range[1]), np.full(a, self.t_l_range[1]),
                                        np.full(a, max(self.advance_range[1], self.advance))])
        low = np.concatenate([np.full(a, self._log_floor), -span, -span, np.zeros(a), np.zeros(a), np.zeros(3 * a),
                              [0.0]])
        high = np.concatenate([self._log_sigma_max, span, span, np.full(a, math.pi / self.dt), np.ones(a),
                               settings_high, [self.iterations]])
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

        self.iteration = 0
        self.sigmas: list[np.ndarray] = []  # per pass, in the error's units (capped at σ_max)
        self.history: ilc.History | None = None
        """The ILC memory: every pass of the episode (``ilc.IterationRecord``s, settings as applied)."""
        self._learner: ilc.Learner | None = None
        self._trial: TrialFunction | None = None
        self._n = 0
        self._features = np.zeros(2 * a)  # dominant frequency (a), high-frequency share (a): last finite values
        self._settings_obs = np.zeros(3 * a)
        self._episode_info: dict[str, Any] = {}
        self._done = True

    @property
    def n_axes(self) -> int:
        return len(self.axes)

    # ------------------------------------------------------------------ the learning step

    def _make_learner(self, constraint: Projection, *, paper_constraint: Projection = None) -> ilc.Learner:
        """The learning step: the update (constrained by ``constraint``, or the paper's, limited only
        by ``paper_constraint``) and the divergence rule."""
        divergence = ilc.Divergence(sigma_factor=self.divergence_factor,
                                    max_abs_error=tuple(self._max_abs_error.tolist()))
        if self.update == "paper":
            return ilc.Learner(constraint=paper_constraint, divergence=divergence)
        return ilc.Learner(constraint=constraint, mask_saturated=True, divergence=divergence)

    # A reset and a step each run one trial between a "begin" (what to run) and an "end" (what it
    # gave): the single environments call the trial in between, a batched environment runs the
    # trials of all its sub-environments in one kernel call (``odv_env.run_trials``), with the
    # updates (``ilc.next_feedforwards``) and the spectral features (``spectral_features``) of all of
    # them computed together -- the same functions, so the same numbers.

    def _core_reset(self, trial: TrialFunction, n: int, learner: ilc.Learner,
                    episode_info: dict[str, Any]) -> tuple[np.ndarray, dict]:
        """Start an episode: iteration 0 (the feedback-only trial, u_ff = 0) with ``learner``."""
        u_ff = self._reset_begin(trial, n, learner, episode_info)
        return self._reset_end(u_ff, trial(u_ff.copy()))

    def _reset_begin(self, trial: TrialFunction, n: int, learner: ilc.Learner,
                     episode_info: dict[str, Any]) -> np.ndarray:
        """A new episode's state; returns iteration 0's feedforward (zeros) for its trial."""
        self._trial, self._n, self._learner = trial, int(n), learner
        self._episode_info = dict(episode_info)
        self.history = ilc.History(dt=self.dt)
        self.iteration = 0
        self._settings_obs = np.zeros(3 * self.n_axes)
        return np.zeros((self._n, self.n_axes))

    def _reset_end(self, u_ff: np.ndarray, outputs: Sequence[np.ndarray],
                   features: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """Iteration 0's trial ran with ``u_ff`` and gave ``outputs``; the reset's observation and info."""
        record = self._learner.record(self.history, u_ff, None, outputs)
        diverged, reason = self.history.diverged, self.history.reason
        sigma = self._sigma(record.sigma, diverged)
        self.sigmas = [sigma]
        self._set_features(record, features)
        self._done = False  # even a failed iteration 0 gets a step: its update then ends the episode cleanly
        return self._observation(sigma, sigma), self._info(sigma, diverged, reason)

    def _core_step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One update with the settings ``action`` stands for, and one trial."""
        settings = self._step_settings(action)
        u_ff = self._step_feedforward(settings)
        return self._step_end(settings, u_ff, None if u_ff is None else self._trial(u_ff.copy()))

    def _step_settings(self, action: Any) -> ilc.Settings:
        """The settings of this step's update (the action checked, T_L fitted to the path)."""
        if self._done:
            raise RuntimeError("the episode is over (or reset() was never called): call reset() first")
        return self._fit_to_path(self.action_to_settings(action))

    def _step_feedforward(self, settings: ilc.Settings, u_ff: np.ndarray | None = None) -> np.ndarray | None:
        """The feedforward to try (``u_ff`` when the caller computed it with ``ilc.next_feedforwards``),
        or None when no trial is to run: a failed iteration 0, or an update that is not finite."""
        if self.history.diverged:  # a failed iteration 0 still gets this step, which ends the episode
            return None
        u_ff = self._learner.next_feedforward(self.history, settings) if u_ff is None else u_ff
        return u_ff if self._learner.accept(self.history, u_ff) else None

    def _step_end(self, settings: ilc.Settings, u_ff: np.ndarray | None, outputs: Sequence[np.ndarray] | None,
                  features: np.ndarray | None = None) -> tuple[np.ndarray, float, bool, bool, dict]:
        """The step's trial ran with ``u_ff`` and gave ``outputs`` (None: none ran); its transition."""
        record = None if outputs is None else self._learner.record(self.history, u_ff, settings, outputs)
        i = self.iteration + 1
        diverged, reason = self.history.diverged, self.history.reason
        self.iteration = i
        self._settings_obs = np.concatenate([settings.gamma, settings.t_l, settings.advance]).astype(float)
        previous = self.sigmas[-1]
        if diverged:
            sigma = np.exp(self._log_sigma_max)
            reward = -(self.iterations - i + 1) * float(np.mean(self._log_sigma_max - np.log(self.sigmas[0])))
        else:
            self._set_features(record, features)
            sigma = self._sigma(record.sigma, False)
            reward = -float(np.mean(np.log(sigma) - np.log(self.sigmas[0])))
        self.sigmas.append(sigma)
        terminated = diverged
        truncated = not diverged and i >= self.iterations
        self._done = terminated or truncated
        info = self._info(sigma, diverged, reason)
        info["settings"] = settings.as_dict()
        return self._observation(sigma, previous), reward, terminated, truncated, info

    # ------------------------------------------------------------------ actions <-> settings

    def action_to_settings(self, action: Any) -> ilc.Settings:
        """The LSI² settings an action stands for (per axis), after checking it is in the space."""
        a = self._check_action(action)
        n_axes = self.n_axes
        width = n_axes if self.per_axis else 1
        blocks = {name: np.broadcast_to(a[b * width:(b + 1) * width], n_axes) for b, name in enumerate(self._blocks)}
        u = {name: (values.astype(np.float64) + 1.0) / 2.0 for name, values in blocks.items()}
        lo, hi = self.gamma_range
        gamma = lo + u["gamma"] * (hi - lo)
        q = self._q_lo + np.rint(u["t_l"] * self._q_count)
        if self.filter == "filtfilt":  # q = N - 1 samples of the boxcar: T_L = (N - 1) dt / 2 (ilc.boxcar_t_l)
            t_l = q * self.dt / 2.0
        else:  # q = M
            t_l = q * self.dt
        if self.learn_advance:
            lo, hi = self.advance_range
            advance = (lo + np.rint(u["advance"] * (hi - lo))).astype(int)
        else:
            advance = np.full(n_axes, self.advance)
        return ilc.Settings(gamma, t_l, advance, self.filter, self.passes, self.edge)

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
        if arr.shape not in ((1,), (self.n_axes,)) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be one finite number or one per axis ({self.n_axes}), got {value!r}")
        if not self.per_axis:
            if not np.all(arr == arr[0]):
                raise ValueError(f"{name} is shared by the axes (per_axis=False), got different values {value!r}")
            return arr[:1]
        return np.broadcast_to(arr, self.n_axes).copy()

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
        axes = [f"{b}_{ax}" for b in self._blocks for ax in self.axes] if self.per_axis else list(self._blocks)
        return ", ".join(axes)

    def _fit_to_path(self, settings: ilc.Settings) -> ilc.Settings:
        """Cap T_L so that the filter fits in the trial (boxcar N <= n, eq. (4)'s 2M+1 <= n)."""
        n = self._n
        longest = ilc.boxcar_t_l(n, self.dt) if self.filter == "filtfilt" else ((n - 1) // 2) * self.dt
        if np.all(settings.t_l <= longest):
            return settings
        return settings.replace(t_l=np.minimum(settings.t_l, longest))

    # ------------------------------------------------------------------ measurements

    def _sigma(self, sigma: np.ndarray, diverged: bool) -> np.ndarray:
        """A pass's per-axis σ as observed: in [floor, σ_max] (σ_max when diverged)."""
        if diverged:
            return np.exp(self._log_sigma_max)
        return np.clip(sigma, _SIGMA_FLOOR, np.exp(self._log_sigma_max))

    def _set_features(self, record: ilc.IterationRecord | None, features: np.ndarray | None) -> None:
        """The observation's spectral entries [dominant frequency (a), high-frequency share (a)] from
        ``record`` (``features``: those precomputed by :func:`spectral_features`); a pass with
        non-finite signals keeps the last values."""
        if record is None or not (np.all(np.isfinite(record.u_fb)) and np.all(np.isfinite(record.u_ff))):
            return
        if features is None:
            features = np.concatenate(spectral_features(record.u_fb, record.u_ff, self.dt, self.high_frequency_hz))
        self._features[:] = features

    def _observation(self, sigma: np.ndarray, previous: np.ndarray) -> np.ndarray:
        log_s = np.log(sigma)
        obs = np.concatenate([log_s, log_s - np.log(previous), log_s - np.log(self.sigmas[0]), self._features,
                              self._settings_obs, [self.iteration]])
        return np.clip(obs, self.observation_space.low, self.observation_space.high).astype(np.float32)

    def _info(self, sigma: np.ndarray, diverged: bool, reason: str) -> dict[str, Any]:
        scaled = sigma * self._info_scale
        return {"iteration": self.iteration, "sigma": {k: float(v) for k, v in zip(self.axes, scaled)},
                "diverged": diverged, "reason": reason, **self._episode_info}


def spectral_features(u_fb: np.ndarray, u_ff: np.ndarray, dt: float, high_frequency_hz: float,
                      time_axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The observation's spectral entries of any number of signals at once: for (n, m) columns of
    u_fb and of u_ff (a pass's axes, or several passes' side by side), the dominant frequency of
    each u_fb column [rad/s] and the high-frequency share of each u_ff column, both (m,).
    ``time_axis=1``: u_fb and u_ff are (m, n), one signal per row (what a batch builds without
    transposing copies; the same numbers).

    The dominant frequency is ``ilc.dominant_frequency`` (DC excluded; 0 for a flat signal, and for
    a pass shorter than 3 samples); the share is u_ff's energy above ``high_frequency_hz`` over all
    (0 when u_ff = 0). Every column is computed on its own (a non-finite one spoils only itself), so
    a batch gives each pass what it gives alone.
    """
    if isinstance(time_axis, bool) or time_axis not in (0, 1):
        raise ValueError(f"time_axis must be 0 or 1, got {time_axis!r}")
    n, m = u_fb.shape[time_axis], u_fb.shape[1 - time_axis]
    omega = np.zeros(m)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # huge but finite: clipped later
        if n >= 3:
            peak = ilc.dominant_frequency(u_fb, dt, pad_factor=_DFT_PAD, refine=True, single=True, axis=time_axis)
            omega = np.where(np.isfinite(peak), peak, 0.0)
        nfft = scipy.fft.next_fast_len(n, real=True)  # zero-padding: the share barely moves, the FFT is 10x faster
        # rows (cheap sums), in single precision: half the cost, and the share is an observation (float32)
        rows = np.asarray(u_ff.T if time_axis == 0 else u_ff, order="C", dtype=np.float32)
        spectrum = scipy.fft.rfft(rows, n=nfft, axis=1)
        power = spectrum.real**2 + spectrum.imag**2
        total = power.sum(axis=1)
        share = np.where(total > 0, power[:, _above(nfft, dt, high_frequency_hz)].sum(axis=1) / total, 0.0)
    return omega, np.where(np.isfinite(share), share, 0.0)


@functools.lru_cache(maxsize=16)
def _above(nfft: int, dt: float, hz: float) -> np.ndarray:
    """The rfft bins of an nfft-point transform above ``hz`` (read-only; one per trial length)."""
    mask = scipy.fft.rfftfreq(nfft, dt) > hz
    mask.setflags(write=False)
    return mask


def _positive(value: Any, n_axes: int, name: str, allow_inf: bool = False) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n_axes,)) if np.ndim(value) <= 1 else None
    if arr is None or arr.shape != (n_axes,) or np.any(np.isnan(arr)) or np.any(arr <= 0) or (
            not allow_inf and not np.all(np.isfinite(arr))):
        kind = "> 0" if allow_inf else "finite and > 0"
        raise ValueError(f"{name} must be {kind}, one value or one per axis ({n_axes}), got {value!r}")
    return arr.astype(float).copy()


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
