"""``ODV-ZPath-v0``'s native vector environment (``gymnasium.make_vec("ODV-ZPath-v0", num_envs=N)``).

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
comes (a sub-env's ``pass_result()`` is therefore a copy: its row is reused for the next pass).
Lost passes end as in the single env (``info["reason"]``, the bound's cost for every period left).

Like ``odv_env.envs.vector.ZPathILCVectorEnv`` it is a ``gymnasium.vector.SyncVectorEnv`` over N
single environments (sub-environment i with seed s + i gives the numbers of ``gymnasium.make``
reset with that seed), with next-step autoreset, ``render``, ``call``/``get_attr``/``set_attr``
and the vector info convention inherited.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from numba import prange

from .. import kernel
from ..parallel import FasterOf, jit_variant
from ..simulator import KernelArrays
from .vector_args import _check_started, _reset_mask
from .zpath import _period

__all__ = ["ZPathVectorEnv"]


def _step_rows_source(active, actions, limits, k, n, nw, dt, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel,
               pi_integral, out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed,
               out_saturation, preview, window, weights, low, high, obs, err, rewards, u_fb, saturated, t):
    """Period k[i] of every active row i with action row i: ``_period`` on row i's views; k[i] += 1.

    Row i's views are cut to its own path length n[i] and wheel count nw[i], so the padding is
    never read and each row computes exactly what the single environment does (u = float64(a) *
    limit, as ``ZPathEnv.step``). The step's info (u_fb, saturated, t) is gathered here too: per
    step, the Python around this call is what costs. Returns -1, or the first active row whose
    action is outside [-1, 1]^3 (NaN included), or N + i for an active row i with no period left,
    in which case nothing was run. Compiled twice,
    serial and with the rows in parallel (``_step_rows``): the same numbers either way.
    """
    for i in range(active.shape[0]):
        if active[i]:
            if k[i] >= n[i]:  # no period left (a row the caller forgot to reset): nothing may run
                return active.shape[0] + i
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


_SHARED = ("_preview", "_window", "_weights", "_low", "_high", "action_limits")
"""The sub-environments' constants that `ZPathVectorEnv`'s one jitted call takes once for every row."""


class ZPathVectorEnv(SyncVectorEnv):
    """N ``ZPathEnv`` sub-environments whose periods run in one jitted call (see the module docstring)."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]]) -> None:
        super().__init__(env_fns, copy=True, autoreset_mode=AutoresetMode.NEXT_STEP)
        first = self.envs[0]
        for env in self.envs[1:]:  # one set of jitted constants for every row
            for name in _SHARED:
                if not np.array_equal(getattr(env, name), getattr(first, name)):
                    raise ValueError(f"ZPathVectorEnv: every sub-environment must have the same {name.lstrip('_')}")
        n = self.num_envs
        self._started = np.zeros(n, dtype=bool)  # the row holds a pass (its sub-env was reset once)
        self._k = np.zeros(n, dtype=np.int64)  # the next period of each row
        self._n = np.zeros(n, dtype=np.int64)  # the periods of each row's pass (cut short when it is lost)
        self._nw = np.zeros(n, dtype=np.int64)
        self._dt = np.zeros(n)
        self._store: KernelArrays | None = None
        self._capacity = (0, 0)  # (periods, wheels) the store holds per row
        self._step_rows = _step_rows()

    # ------------------------------------------------------------------ rows of the shared arrays

    def _allocate(self, periods: int, wheels: int, like: KernelArrays, keep: Sequence[int]) -> None:
        """A store of (periods, wheels) per row, dtypes and state shapes as `like` (a sub-env's
        arrays); the passes of the rows `keep` move over (a longer path came)."""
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
        for i in keep:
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

    def _adopt(self, rows: Sequence[int]) -> None:
        """The sub-environments of `rows` were just reset: their passes move into their rows, the
        store first grown to hold the longest of them (the other rows' passes move over)."""
        if not rows:
            return
        steppers = [self.envs[i]._stepper for i in rows]
        periods, wheels = max(st.n for st in steppers), max(st.wheel_pos.shape[0] for st in steppers)
        for i, st in zip(rows, steppers):
            env = self.envs[i]
            self._k[i], self._n[i], self._nw[i], self._dt[i] = env._k, env._n, st.wheel_pos.shape[0], env._dt
        if self._store is None or periods > self._capacity[0] or wheels > self._capacity[1]:
            keep = [i for i in np.flatnonzero(self._started).tolist() if i not in rows]
            self._allocate(max(periods, self._capacity[0]), max(wheels, self._capacity[1]),
                           self.envs[rows[0]]._arrays, keep)
        for i in rows:
            self._move(i)
            self._started[i] = True

    def _sync(self) -> None:
        """Tell the sub-environments where their passes are (for render, call, get_attr)."""
        for i in np.flatnonzero(self._started).tolist():
            env = self.envs[i]
            env._k = env._stepper.k = int(self._k[i])
            env._n = int(self._n[i])

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        _, mask = _reset_mask(options, self.num_envs)
        rows = list(range(self.num_envs)) if mask is None else np.flatnonzero(mask).tolist()
        _check_started(mask, self._started)
        self._sync()  # a sub-env reset with trial=i reads its last scenario, not its position
        self._env_obs = list(self._observations)  # SyncVectorEnv keeps the rows a reset mask leaves alone
        before = [env._stepper for env in self.envs]
        flags = (self._terminations.copy(), self._truncations.copy(), self._autoreset_envs.copy())
        try:
            obs, infos = super().reset(seed=seed, options=None if options is None else dict(options))
        finally:  # a sub-env's reset failed: the ones before it are reset (as SyncVectorEnv leaves them), the rest as they were
            reset = [i for i in rows if self.envs[i]._stepper is not before[i]]
            self._adopt(reset)
            kept = np.ones(self.num_envs, dtype=bool)
            kept[reset] = False
            for mine, old in zip((self._terminations, self._truncations, self._autoreset_envs), flags):
                mine[kept] = old[kept]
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
        limits = np.asarray(first.action_limits, dtype=np.float64)  # read each step: set_attr may change it
        bad = self._step_rows(active, a, limits, self._k, self._n, self._nw, self._dt, *self._store, first._preview,
                         first._window, first._weights, first._low, first._high, obs, err, rewards, u_fb, saturated, t)
        if bad >= n_envs:
            raise RuntimeError(f"sub-environment {bad - n_envs} has no pass to step: reset() it first")
        if bad >= 0:
            what = "must be finite" if not np.all(np.isfinite(a[bad])) else "is outside the action space [-1, 1]^3"
            raise ValueError(f"action of sub-environment {bad} {what}, got {a[bad]!r}")
        terminations = self._k >= self._n
        if any_reset:
            terminations &= active
        infos: dict[str, Any] = {}
        if not autoreset.all():
            infos = {"error": err, "_error": active.copy(), "u_fb": u_fb, "_u_fb": active.copy(),
                     "saturated": saturated, "_saturated": active.copy(), "t": t, "_t": active.copy()}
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
            rows = np.flatnonzero(autoreset).tolist()
            resets = [self.envs[i].reset() for i in rows]
            self._adopt(rows)  # as reset does: the store grown once for the longest new path
            for i, (ob, info) in zip(rows, resets):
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

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """`SyncVectorEnv.set_attr`; a constant every row's step shares (`action_limits`, say) must
        get one value for all sub-environments."""
        if name in _SHARED and isinstance(values, (list, tuple)) and any(
                not np.array_equal(v, values[0]) for v in values[1:]):
            raise ValueError(f"ZPathVectorEnv: {name} is one for every sub-environment (one jitted step runs them "
                             f"all): give one value, got {values!r}")
        super().set_attr(name, values)
