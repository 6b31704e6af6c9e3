"""stable-baselines3 on a Gymnasium ``VectorEnv``: the adapter ``GymnasiumVecEnv``.

SB3 takes its own ``VecEnv``, not Gymnasium's ``VectorEnv``; the two differ in three ways this
adapter bridges, so that the native vector environments of ``odv_env.envs.vector`` (all cores, one
kernel call) train SB3 models:

* autoreset: Gymnasium's next-step mode returns the final observation and resets on the next
  step; SB3 wants the reset observation at once and the final one in
  ``infos[i]["terminal_observation"]``. The adapter resets the finished sub-environments right
  after the step (``reset(options={"reset_mask": done})``, no seed: each continues its own random
  stream, as ``DummyVecEnv``'s ``env.reset()`` does), so the vector env never autoresets itself;
* infos: a dict of batched arrays with ``_key`` masks (Gymnasium) against a list of per-env dicts
  (SB3), with ``"TimeLimit.truncated"`` set as ``DummyVecEnv`` sets it;
* seeding: SB3's ``seed(s)`` stores s + i for the next reset; Gymnasium's ``reset(seed=[...])``
  takes them, so sub-env i sees what it sees in a ``DummyVecEnv`` made by ``make_vec_env(seed=s)``.

``get_attr``, ``set_attr`` and ``env_method`` reach the named sub-environments (``indices``) as
``DummyVecEnv`` does (``get_attr`` of a method returns it, uncalled), through their wrappers
(``get_wrapper_attr``/``set_wrapper_attr``, Gymnasium's semantics: an attribute is set where it
lives, a ``TrackEnv``'s inner env, say, where SB3's ``DummyVecEnv`` sets it on its outer
``Monitor``): themselves where the vector env holds them (``envs``), through its ``reach`` over
worker processes (``make_vec(..., workers=W)``: copies, and no methods by ``get_attr``), and for
any other vector env through its ``get_attr``/``call``/``set_attr`` (all sub-envs at once; its
``get_attr`` calls methods, Gymnasium's semantics). Wrap it in
``VecMonitor`` for episode statistics (SB3's ``make_vec_env`` puts a ``Monitor`` on each env; a
vector env has none).
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from odv_env.envs.vector import reach_sub_envs

__all__ = ["GymnasiumVecEnv", "unbatch_infos"]


def unbatch_infos(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's batched info dict (values with ``_key`` masks, nested dicts alike) as n dicts."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get("_" + key)
        if isinstance(value, dict):
            for i, sub in enumerate(unbatch_infos(value, n)):
                if mask[i] if mask is not None else sub:  # an empty dict the mask says a sub-env gave stays
                    out[i][key] = sub
            continue
        for i in range(n):
            if mask is None or mask[i]:
                item = value[i]
                out[i][key] = item.item() if isinstance(item, np.generic) else item
    return out


class GymnasiumVecEnv(VecEnv):
    """A Gymnasium ``VectorEnv`` (next-step autoreset, ``reset_mask`` support) as an SB3 ``VecEnv``."""

    def __init__(self, venv: VectorEnv) -> None:
        if not isinstance(venv, VectorEnv):
            raise TypeError(f"GymnasiumVecEnv takes a gymnasium.vector.VectorEnv, got {type(venv).__name__}")
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"GymnasiumVecEnv needs a vector env with next-step autoreset, got {mode!r}")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.render_mode = venv.render_mode
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        options = self._options[0] if self._options and self._options[0] else None
        if any(o != (options or {}) for o in self._options):
            raise ValueError("GymnasiumVecEnv: a vector env takes one set of reset options for all sub-envs")
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, infos = self.venv.reset(seed=seeds, options=options)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        actions, self._actions = self._actions, None
        if isinstance(self.action_space, gym.spaces.Discrete):
            actions = actions.reshape(self.num_envs)
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        dones = terminated | truncated
        out = unbatch_infos(infos, self.num_envs)
        for i in range(self.num_envs):
            out[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if dones.any():
            for i in np.flatnonzero(dones):
                out[i]["terminal_observation"] = obs[i]
            reset_obs, reset_infos = self.venv.reset(options={"reset_mask": dones.copy()})
            obs = np.array(obs, copy=True)
            obs[dones] = reset_obs[dones]
            for i, info in enumerate(unbatch_infos(reset_infos, self.num_envs)):
                if dones[i]:
                    self.reset_infos[i] = info
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return list(self.venv.render())

    def _pick(self, values: Sequence[Any], indices: VecEnvIndices) -> list[Any]:
        return [values[i] for i in self._get_indices(indices)]

    def _reach(self, verb: str, name: str, indices: VecEnvIndices, args: Sequence[Any] = (),
               kwargs: dict[str, Any] | None = None) -> list[Any] | None:
        """``reach_sub_envs`` on the sub-envs ``indices`` where the vector env holds them or reaches
        them by index (``reach``); None for a vector env that does neither."""
        envs, picked = self._sub_envs(), list(self._get_indices(indices))
        if envs is not None:
            if hasattr(self.venv, "_sync"):  # the per-period env keeps its sub-envs' positions itself
                self.venv._sync()
            return reach_sub_envs(envs, picked, verb, name, args, kwargs)
        reach = getattr(self.venv.unwrapped, "reach", None)
        return None if reach is None else reach(picked, verb, name, args, kwargs)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        values = self._reach("get_attr", attr_name, indices)
        return self._pick(self.venv.get_attr(attr_name), indices) if values is None else values

    def _sub_envs(self) -> list[Any] | None:
        """The sub-env objects (a SyncVectorEnv's ``envs``, as the in-process vector envs have), or
        None for a vector env whose sub-envs live elsewhere (``workers=W``: in shards, most of them in worker processes)."""
        return getattr(self.venv.unwrapped, "envs", None)

    def _all(self, indices: VecEnvIndices, what: str) -> None:
        if list(self._get_indices(indices)) != list(range(self.num_envs)):
            raise NotImplementedError(f"{type(self.venv.unwrapped).__name__} neither holds its sub-envs (.envs) nor "
                                      f"reaches them by index (.reach): {what} reaches all of them at once "
                                      "(indices=None), not some")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if self._reach("set_attr", attr_name, indices, (value,)) is None:  # SyncVectorEnv's sets all; SB3 may name some
            self._all(indices, "set_attr")
            self.venv.set_attr(attr_name, [value] * self.num_envs)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        values = self._reach("env_method", method_name, indices, method_args, method_kwargs)
        if values is None:
            self._all(indices, "env_method")
            values = list(self.venv.call(method_name, *method_args, **method_kwargs))
        return values

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        envs = self._sub_envs()
        if envs is None:
            wrappers = getattr(self.venv.unwrapped, "sub_env_wrappers", None)
            if wrappers is None:
                raise NotImplementedError(f"{type(self.venv.unwrapped).__name__} does not expose its sub-envs "
                                          "(no .envs): env_is_wrapped cannot look at them")
            count = len(self._pick(range(self.num_envs), indices))  # an index out of range raises, as below
            return [any(issubclass(w, wrapper_class) for w in wrappers)] * count
        return [is_wrapped(envs[i], wrapper_class) for i in self._get_indices(indices)]  # as DummyVecEnv does
