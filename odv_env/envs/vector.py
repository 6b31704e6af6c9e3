"""Native vector environments for both ids: ``gymnasium.make_vec(ID, num_envs=N)`` (and, through
``ZPathILCVectorEnv``, the track env's: ``odv_env.tracks.make_track_vector``).

Both are ``gymnasium.vector.SyncVectorEnv`` subclasses over N instances of the single
environment (the exact single-env code, so sub-environment i with seed s + i gives the numbers of
``gymnasium.make(ID)`` reset with that seed), with Gymnasium's next-step autoreset, per-sub-env
seeding, ``render``, ``call``/``get_attr``/``set_attr`` and the vector info convention
(``_add_info``) inherited; what they replace is *how the N steps run*:

``ZPathILCVectorEnv`` (``ODV-ZPathILC-v0``)
    A step is one LSI² update and one 3001-period pass per sub-environment. The step is the single
    environment's, cut at its pass: every sub-environment checks its action and gives its
    settings, then the N updates run as one vectorised ``ilc.next_feedforwards`` call (one numba
    loop over all N x 3 axes), the N passes -- and the feedback-only passes of the sub-environments
    that autoreset -- as one batched kernel call on ``num_threads`` of numba's threads
    (``odv_env.run_trials``, a prange over the passes), and the N observations' spectral features
    as one FFT call; each sub-environment then books its pass. The same functions as the single
    environment on the same numbers, so sub-environment i gives exactly what it gives alone.
    ``make_vec(..., workers=W)`` splits them into W such envs, W - 1 of them in worker processes
    (``odv_env.envs.sharded``), so that the bookkeeping runs on every core too.

``ZPathVectorEnv`` (``ODV-ZPath-v0``)
    A step is one 0.01 s control period, ~1 us of kernel work: stepping sub-environments one by
    one would cost a Python call each. Instead every sub-environment's pass lives in row i of
    shared, padded arrays (``PassStepper.use_arrays``; paths of different lengths are padded, each
    row keeps its own period k and length n), and one jitted call steps all N periods
    (``_period`` of ``odv_env.envs.zpath``, i.e. ``kernel.run_periods`` and ``_observe``, on each row's
    views) and gathers the step's info. The call runs its rows serial or in parallel, whichever has
    been faster lately (``odv_env.parallel.FasterOf``): a period is a couple of microseconds a row,
    and a numba prange over 64 rows is 1.6-1.9x the serial loop on a quiet 2-core machine but several
    times slower with one other busy process (waking the second thread waits for the scheduler).
    Autoreset resets the finished sub-environment (the single env's ``reset``: scenario, noise
    seed, stepper) and moves its new arrays into its row, growing the padding when a longer path
    comes. Lost passes end as in the single env (``info["reason"]``,
    the bound's cost for every period left).
"""

from __future__ import annotations

import functools
from copy import deepcopy
from typing import Any, Callable, Sequence

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import concatenate
from numba import prange

import ilc

from .. import kernel
from ..parallel import FasterOf, jit_variant
from ..simulator import KernelArrays
from ..trial import run_trials
from .trial_to_trial import spectral_features
from .vector_args import _action_rows, _check_count, _reset_mask, _seeds
from .zpath import _period

__all__ = ["ZPathILCVectorEnv", "ZPathVectorEnv", "ilc_vector_env", "make_zpath_ilc_vector", "make_zpath_vector"]


class ZPathILCVectorEnv(SyncVectorEnv):
    """N ``ZPathILCEnv`` sub-environments (or ``TrackEnv`` over one) whose passes run in one batched
    kernel call (module docstring)."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]], num_threads: int | None = None,
                 first_index: int = 0) -> None:
        """``first_index``: sub-environment 0's number in error messages (a shard of
        ``odv_env.envs.sharded.ShardedILCVectorEnv`` names its sub-environments as the whole does)."""
        super().__init__(env_fns, copy=True, autoreset_mode=AutoresetMode.NEXT_STEP)
        if num_threads is not None:
            num_threads = _check_count(num_threads, "num_threads (None: all of numba's)")
        for env in self.envs:  # the split methods of a TrackEnv call its inner env's directly: nothing between
            if not (hasattr(env, "_reset_prepare") and getattr(env, "env", env) is env.unwrapped):
                raise TypeError(f"ZPathILCVectorEnv needs bare ZPathILCEnv sub-environments (or TrackEnv directly "
                                f"over one), got {env!r}")
        # a sub-environment's split reset and step are its own (a TrackEnv adds to them); the trial,
        # the learning step and the ILC memory are its ZPathILCEnv's
        self._bases = [env.unwrapped for env in self.envs]
        self.num_threads = int(num_threads or numba.config.NUMBA_NUM_THREADS)  # at most numba's, when used
        self.first_index = int(first_index)

    def _run(self, runs: list[tuple[int, np.ndarray]]) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], list[np.ndarray]]:
        """The passes of ``runs`` ((sub-env, u_ff) pairs) in one kernel call, and their spectral features."""
        if not runs:
            return [], []
        threads = numba.get_num_threads()
        numba.set_num_threads(max(1, min(self.num_threads, len(runs), numba.config.NUMBA_NUM_THREADS)))
        try:
            outputs = run_trials([self._bases[i]._trial for i, _ in runs], [u for _, u in runs])
        finally:
            numba.set_num_threads(threads)
        return outputs, _features([u for _, u in runs], [out[1] for out in outputs], self._bases[0].dt,
                                  self._bases[0].high_frequency_hz)

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        infos: dict[str, Any] = {}
        for i, info in self._reset_rows(_seeds(seed, self.num_envs), options):
            infos = self._add_info(infos, info, i)
        return deepcopy(self._observations), infos

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        infos: dict[str, Any] = {}
        for i, info in enumerate(self._advance(self._check(actions))):
            infos = self._add_info(infos, info, i)
        return (deepcopy(self._observations), np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    # reset and step in parts: a sharded env checks every shard's actions before any shard runs

    def _reset_rows(self, seeds: list[int | None],
                    options: dict[str, Any] | None) -> list[tuple[int, dict[str, Any]]]:
        """Reset the sub-environments of ``options["reset_mask"]`` (default all) with ``seeds``;
        their (index, info) pairs."""
        options, mask = _reset_mask(options, self.num_envs)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        self._terminations[mask] = False
        self._truncations[mask] = False
        self._autoreset_envs[mask] = False
        indices = np.flatnonzero(mask).tolist()
        runs = [(i, self.envs[i]._reset_prepare(seeds[i], options)) for i in indices]
        outputs, features = self._run(runs)
        rows = []
        for (i, u_ff), out, feat in zip(runs, outputs, features):
            self._env_obs[i], info = self.envs[i]._reset_finish(u_ff, out, feat)
            rows.append((i, info))
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return rows

    def _check(self, actions: Any) -> dict[int, ilc.Settings]:
        """Every stepping sub-environment's settings from its action, all checked before anything runs."""
        actions = _action_rows(self.action_space, actions, self.num_envs)
        settings = {}
        for i in range(self.num_envs):
            if not self._autoreset_envs[i]:
                try:
                    settings[i] = self.envs[i]._step_settings(actions[i])
                except ValueError as exc:
                    raise ValueError(f"sub-environment {i + self.first_index}: {exc}") from None
        return settings

    def _advance(self, settings: dict[int, ilc.Settings]) -> list[dict[str, Any]]:
        """The step with the checked ``settings`` (the autoresetting sub-environments reset); every
        sub-environment's info."""
        autoreset = self._autoreset_envs.copy()
        envs, bases = self.envs, self._bases
        live = [i for i in settings if not bases[i].history.diverged]
        updates = ilc.next_feedforwards([bases[i]._learner for i in live], [bases[i].history for i in live],
                                        [settings[i] for i in live])
        u_ff: dict[int, np.ndarray | None] = {i: None for i in settings}
        for i, u in zip(live, updates):
            u_ff[i] = envs[i]._step_feedforward(settings[i], u)
        runs = [(i, u) for i, u in u_ff.items() if u is not None]
        runs += [(i, envs[i]._reset_prepare(None, None)) for i in range(self.num_envs) if autoreset[i]]
        outputs, features = self._run(runs)
        ran = {i: (u, out, feat) for (i, u), out, feat in zip(runs, outputs, features)}
        infos = []
        for i in range(self.num_envs):
            if autoreset[i]:
                u, out, feat = ran[i]
                obs, info = envs[i]._reset_finish(u, out, feat)
                reward, terminated, truncated = 0.0, False, False
            else:
                u, out, feat = ran.get(i, (None, None, None))
                obs, reward, terminated, truncated, info = envs[i]._step_finish(settings[i], u, out, feat)
            self._env_obs[i] = obs
            self._rewards[i], self._terminations[i], self._truncations[i] = reward, terminated, truncated
            infos.append(info)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return infos


def _features(u_ffs: list[np.ndarray], u_fbs: list[np.ndarray], dt: float,
              high_frequency_hz: float) -> list[np.ndarray]:
    """``spectral_features`` of many passes (n_i, a), one call per pass length: each pass's
    [dominant frequency (a), share (a)], as it gives alone (a non-finite pass's are ignored later).
    The passes' signals go in as rows, each written once (concatenating the (n, a) columns side by
    side and transposing them cost as much as the transforms)."""
    out: list[np.ndarray] = [np.empty(0)] * len(u_ffs)
    groups: dict[int, list[int]] = {}
    for j, u_fb in enumerate(u_fbs):
        groups.setdefault(u_fb.shape[0], []).append(j)
    for n, members in groups.items():
        a = u_fbs[members[0]].shape[1]
        fb_rows, ff_rows = np.empty((a * len(members), n)), np.empty((a * len(members), n), dtype=np.float32)
        with np.errstate(over="ignore"):  # huge but finite u_ff: inf in float32, as spectral_features casts it
            for k, j in enumerate(members):
                fb_rows[k * a:(k + 1) * a] = u_fbs[j].T
                ff_rows[k * a:(k + 1) * a] = u_ffs[j].T
        omega, share = spectral_features(fb_rows, ff_rows, dt, high_frequency_hz, time_axis=1)
        for k, j in enumerate(members):
            out[j] = np.concatenate([omega[k * a:(k + 1) * a], share[k * a:(k + 1) * a]])
    return out


def _step_rows_source(active, actions, limits, k, n, nw, dt, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel,
               pi_integral, out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed,
               out_saturation, preview, window, weights, low, high, obs, err, rewards, u_fb, saturated, t):
    """Period k[i] of every active row i with action row i: ``_period`` on row i's views; k[i] += 1.

    Row i's views are cut to its own path length n[i] and wheel count nw[i], so the padding is
    never read and each row computes exactly what the single environment does (u = float64(a) *
    limit, as ``ZPathEnv.step``). The step's info (u_fb, saturated, t) is gathered here too: per
    step, the Python around this call is what costs. Returns -1, or the first active row whose
    action is outside [-1, 1]^3 (NaN included), in which case nothing was run. Compiled twice,
    serial and with the rows in parallel (``_step_rows``): the same numbers either way.
    """
    for i in range(active.shape[0]):
        if active[i]:
            for j in range(3):
                if not (-1.0 <= actions[i, j] <= 1.0):
                    return i
    for i in prange(active.shape[0]):
        if not active[i]:
            continue
        m = n[i]
        w = nw[i]
        kk = k[i]
        rewards[i] = _period(kk, np.float64(actions[i, 0]) * limits[0], np.float64(actions[i, 1]) * limits[1],
                             np.float64(actions[i, 2]) * limits[2], ref_pose[i, :m], ref_vel[i, :m], u_ff[i, :m],
                             noise[i, :m], p[i], wheel_pos[i, :w], body[i], wheel[i, :w], pi_integral[i],
                             out_true[i, :m], out_meas[i, :m], out_error[i, :m], out_u_fb[i, :m], out_command[i, :m],
                             out_angle[i, :m, :w], out_speed[i, :m, :w], out_saturation[i, :m], preview, window,
                             weights, low, high, obs[i], err[i])
        for j in range(3):
            u_fb[i, j] = out_u_fb[i, kk, j]
        saturated[i] = (out_saturation[i, kk] & kernel.SAT_WHEEL_SPEED) != 0
        t[i] = kk * dt[i]
        k[i] = kk + 1
    return -1


def _step_rows() -> FasterOf[int]:
    """`_step_rows_source` serial or with its rows in parallel, whichever has been faster lately
    (`FasterOf`): a period is a couple of microseconds per row, so threads pay only while the other
    core is free."""
    return FasterOf(_STEP_ROWS_SERIAL, _STEP_ROWS_PARALLEL)


_STEP_ROWS_SERIAL = jit_variant(_step_rows_source, "_step_rows_serial", cache=True, nogil=True)
_STEP_ROWS_PARALLEL = jit_variant(_step_rows_source, "_step_rows_parallel", cache=True, nogil=True, parallel=True)


class ZPathVectorEnv(SyncVectorEnv):
    """N ``ZPathEnv`` sub-environments whose periods run in one jitted call (see the module docstring)."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]]) -> None:
        super().__init__(env_fns, copy=True, autoreset_mode=AutoresetMode.NEXT_STEP)
        first = self.envs[0]
        for env in self.envs[1:]:  # one set of jitted constants for every row
            for name in ("_preview", "_window", "_weights", "_low", "_high", "action_limits"):
                if not np.array_equal(getattr(env, name), getattr(first, name)):
                    raise ValueError(f"ZPathVectorEnv: every sub-environment must have the same {name.lstrip('_')}")
        self._limits = first.action_limits
        n = self.num_envs
        self._k = np.zeros(n, dtype=np.int64)  # the next period of each row
        self._n = np.zeros(n, dtype=np.int64)  # the periods of each row's pass (cut short when it is lost)
        self._nw = np.zeros(n, dtype=np.int64)
        self._dt = np.zeros(n)
        self._store: KernelArrays | None = None
        self._capacity = (0, 0)  # (periods, wheels) the store holds per row
        self._step_rows = _step_rows()

    # ------------------------------------------------------------------ rows of the shared arrays

    def _allocate(self, periods: int, wheels: int, like: KernelArrays) -> None:
        """A store of (periods, wheels) per row, dtypes and state shapes as `like` (a sub-env's
        arrays); the rows in use move over (a longer path came)."""
        n = self.num_envs
        shapes = {"ref_pose": (periods, 3), "ref_vel": (periods, 3), "u_ff": (periods, 3), "noise": (periods, 3),
                  "params": like.params.shape, "wheel_pos": (wheels, like.wheel_pos.shape[1]),
                  "body": like.body.shape, "wheel": (wheels, like.wheel.shape[1]), "pi_integral": (3,),
                  "true_pose": (periods, 3), "pose": (periods, 3), "error": (periods, 3), "u_fb": (periods, 3),
                  "command": (periods, 3), "wheel_angle": (periods, wheels), "wheel_speed": (periods, wheels),
                  "saturation": (periods,)}
        store = KernelArrays(**{name: np.zeros((n, *shape), dtype=getattr(like, name).dtype)
                                for name, shape in shapes.items()})
        self._store, self._capacity = store, (periods, wheels)
        for i, env in enumerate(self.envs):
            if env._stepper is not None and self._n[i] > 0:
                self._move(i)

    def _row(self, i: int, periods: int, wheels: int) -> KernelArrays:
        s = self._store
        cut = {"wheel_pos": np.s_[i, :wheels], "wheel": np.s_[i, :wheels], "wheel_angle": np.s_[i, :periods, :wheels],
               "wheel_speed": np.s_[i, :periods, :wheels], "params": np.s_[i], "body": np.s_[i],
               "pi_integral": np.s_[i]}
        return KernelArrays(*(arr[cut.get(name, np.s_[i, :periods])] for name, arr in zip(KernelArrays._fields, s)))

    def _move(self, i: int) -> None:
        env = self.envs[i]
        stepper = env._stepper
        stepper.use_arrays(self._row(i, stepper.n, stepper.wheel_pos.shape[0]))
        env._arrays = stepper.kernel_arrays()

    def _adopt(self, i: int) -> None:
        """Sub-environment i was just reset: its pass moves into row i."""
        env = self.envs[i]
        periods, wheels = env._stepper.n, env._stepper.wheel_pos.shape[0]
        self._k[i], self._n[i], self._nw[i], self._dt[i] = env._k, env._n, wheels, env._dt
        if self._store is None or periods > self._capacity[0] or wheels > self._capacity[1]:
            self._allocate(max(periods, self._capacity[0]), max(wheels, self._capacity[1]),
                           env._arrays)  # moves row i too
        else:
            self._move(i)

    def _sync(self) -> None:
        """Tell the sub-environments where their passes are (for render, call, get_attr)."""
        for i, env in enumerate(self.envs):
            if env._stepper is not None and self._n[i] > 0:
                env._k = env._stepper.k = int(self._k[i])
                env._n = int(self._n[i])

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        mask = None if options is None else options.get("reset_mask")
        self._sync()  # a sub-env reset with trial=i reads its last scenario, not its position
        self._env_obs = list(self._observations)  # SyncVectorEnv keeps the rows a reset mask leaves alone
        obs, infos = super().reset(seed=seed, options=None if options is None else dict(options))
        for i in (range(self.num_envs) if mask is None else np.flatnonzero(mask)):
            self._adopt(int(i))
        return obs, infos

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._store is None:
            raise RuntimeError("call reset() before step()")
        n_envs = self.num_envs
        autoreset = self._autoreset_envs
        any_reset = bool(autoreset.any())
        active = ~autoreset
        a = np.asarray(actions)
        if a.shape != (n_envs, 3) or a.dtype.kind not in "biuf":
            raise ValueError(f"actions must be real numbers of shape ({n_envs}, 3) (one action per "
                             f"sub-environment in [-1, 1]^3), got {a.dtype} {a.shape}")
        if a.dtype != np.float32 and a.dtype != np.float64:
            a = a.astype(np.float64)
        obs = np.zeros((n_envs, self._observations.shape[1]), dtype=np.float32)
        err, rewards, u_fb = np.zeros((n_envs, 3)), np.zeros(n_envs), np.zeros((n_envs, 3))
        saturated, t = np.zeros(n_envs, dtype=bool), np.zeros(n_envs)
        k_old = self._k.copy()
        first = self.envs[0]
        bad = self._step_rows(active, a, self._limits, self._k, self._n, self._nw, self._dt, *self._store, first._preview,
                         first._window, first._weights, first._low, first._high, obs, err, rewards, u_fb, saturated, t)
        if bad >= 0:
            what = "must be finite" if not np.all(np.isfinite(a[bad])) else "is outside the action space [-1, 1]^3"
            raise ValueError(f"action of sub-environment {bad} {what}, got {a[bad]!r}")
        terminations = self._k >= self._n
        if any_reset:
            terminations &= active
        infos: dict[str, Any] = {}
        if not autoreset.all():
            infos = {"error": err, "_error": active.copy(), "u_fb": u_fb, "_u_fb": active.copy(),
                     "saturated": saturated, "_saturated": active.copy(), "t": t, "_t": active}
            if not (rewards[active] > first._lost_below).all():  # NaN fails it too, as in ZPathEnv
                for i in np.flatnonzero(active & ~(rewards > first._lost_below)):
                    env = self.envs[i]
                    reason = env._lost(float(rewards[i]), err[i])
                    if reason:
                        env._n = int(self._n[i])
                        rewards[i] = env._lost_reward(int(k_old[i]))
                        terminations[i] = True
                        self._n[i] = self._k[i]  # nothing after a lost pass
                        infos = self._add_info(infos, {"reason": reason}, int(i))
        if any_reset:
            for i in np.flatnonzero(autoreset):
                i = int(i)
                ob, info = self.envs[i].reset()
                self._adopt(i)
                obs[i] = ob
                infos = self._add_info(infos, info, i)
        if self.render_mode == "human":
            self._sync()
            for i in np.flatnonzero(active):
                env = self.envs[i]
                if k_old[i] % env._frame_every == 0 or terminations[i]:
                    env.render()
        self._observations = obs
        self._rewards = rewards
        self._terminations = terminations
        self._truncations = np.zeros(n_envs, dtype=bool)
        self._autoreset_envs = terminations
        return obs.copy(), rewards.copy(), terminations.copy(), self._truncations.copy(), infos

    def render(self) -> tuple[Any, ...]:
        self._sync()
        return super().render()

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        self._sync()
        return super().call(name, *args, **kwargs)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        self._sync()
        return super().get_attr(name)


def ilc_vector_env(env_fn: Callable[[], Any], num_envs: int = 1, num_threads: int | None = None,
                   workers: int = 1) -> VectorEnv:
    """``num_envs`` sub-environments made by ``env_fn`` (a bare ``ZPathILCEnv``, or a ``TrackEnv``
    over one), their passes batched.

    ``workers=1`` (default): one process, the passes in one kernel call on ``num_threads`` of
    numba's threads (``ZPathILCVectorEnv``); ``workers=W > 1``: W shards of one thread each
    (``num_threads`` per shard, default 1), the first in this process and the others in W - 1
    worker processes, so the bookkeeping runs on every core too
    (``odv_env.envs.sharded.ShardedILCVectorEnv``)."""
    fns = [env_fn] * _check_count(num_envs, "num_envs")
    if _check_count(workers, "workers") == 1:
        return ZPathILCVectorEnv(fns, num_threads)
    from .sharded import ShardedILCVectorEnv  # imports this module

    return ShardedILCVectorEnv(fns, workers=workers, num_threads=1 if num_threads is None else num_threads)


def make_zpath_ilc_vector(num_envs: int = 1, num_threads: int | None = None, workers: int = 1,
                          **kwargs: Any) -> VectorEnv:
    """The ``vector_entry_point`` of ``ODV-ZPathILC-v0``: kwargs as ``gymnasium.make`` takes them;
    ``num_threads`` and ``workers`` as :func:`ilc_vector_env` takes them."""
    from .zpath_ilc import ZPathILCEnv

    return ilc_vector_env(functools.partial(ZPathILCEnv, **kwargs), num_envs, num_threads, workers)


def make_zpath_vector(num_envs: int = 1, **kwargs: Any) -> ZPathVectorEnv:
    """The ``vector_entry_point`` of ``ODV-ZPath-v0``: kwargs as ``gymnasium.make`` takes them."""
    from .zpath import ZPathEnv

    return ZPathVectorEnv([functools.partial(ZPathEnv, **kwargs)] * _check_count(num_envs, "num_envs"))
