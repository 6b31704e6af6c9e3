"""Native vector environments for both ids: ``gymnasium.make_vec(ID, num_envs=N)`` (and, through
``ZPathILCVectorEnv``, the track env's: ``odv_env.tracks.make_track_vector``).

Both are ``gymnasium.vector.SyncVectorEnv`` subclasses over N instances of the single
environment (the exact single-env code, so sub-environment i with seed s + i gives the numbers of
``gymnasium.make(ID)`` reset with that seed), with Gymnasium's next-step autoreset, per-sub-env
seeding, ``render``, ``call``/``get_attr``/``set_attr`` and the vector info convention
(``_add_info``) inherited; what they replace is *how the N steps run*:

``ZPathILCVectorEnv`` (``ODV-ZPathILC-v0``, here)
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

``ZPathVectorEnv`` (``ODV-ZPath-v0``, in ``odv_env.envs.zpath_vector``)
    One jitted call steps the control period of every sub-environment, their passes in rows of
    shared arrays (that module's docstring).
"""

from __future__ import annotations

import functools
from copy import deepcopy
from typing import Any, Callable, Sequence

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import concatenate

import ilc

from ..trial import run_trials
from .trial_to_trial import spectral_features
from .vector_args import _action_rows, _check_count, _check_started, _reset_mask, _seeds, reach_sub_envs
from .zpath_vector import ZPathVectorEnv  # re-exported: make_zpath_vector's env

__all__ = ["ZPathILCVectorEnv", "ZPathVectorEnv", "ilc_vector_env", "make_zpath_ilc_vector", "make_zpath_vector",
           "reach_sub_envs", "VECTOR_KWARGS"]


VECTOR_KWARGS = ("num_threads", "workers")
"""The kwargs ``make_vec`` of ``ODV-ZPathILC-v0`` (and of the track env) takes besides the single
env's: how the batched env runs its sub-environments, not what they are."""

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
        self._started = np.zeros(self.num_envs, dtype=bool)  # reset at least once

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
        _check_started(mask, self._started)
        indices = list(range(self.num_envs)) if mask is None else np.flatnonzero(mask).tolist()
        runs, error = [], None
        for i in indices:
            try:
                runs.append((i, self.envs[i]._reset_prepare(seeds[i], options)))
            except Exception as exc:  # noqa: BLE001 -- raised below, once the rows before it are reset
                error = exc  # as SyncVectorEnv leaves them: those before reset, this one and the rest as they were
                break
        outputs, features = self._run(runs)
        rows = []
        for (i, u_ff), out, feat in zip(runs, outputs, features):
            self._env_obs[i], info = self.envs[i]._reset_finish(u_ff, out, feat)
            self._terminations[i] = self._truncations[i] = self._autoreset_envs[i] = False
            self._started[i] = True
            rows.append((i, info))
        if runs and all(obs is not None for obs in self._env_obs):  # a failed first reset leaves some unset
            self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        if error is not None:
            raise error
        return rows

    def _flags(self) -> tuple[np.ndarray, np.ndarray]:
        """Which sub-environments were reset once, and which reset on the next step (copies)."""
        return self._started.copy(), self._autoreset_envs.copy()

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
