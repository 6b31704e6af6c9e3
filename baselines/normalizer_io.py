"""VecNormalize statistics on disk as JSON: written from a running normalizer, read back frozen or live.

stable-baselines3 saves a `VecNormalize` with pickle; here its settings (norm_obs, norm_reward,
clip_obs, clip_reward, gamma, epsilon) and running statistics (obs_rms, ret_rms: mean, var, count)
are plain JSON, checked field by field when read (``vecnormalize.json`` of a policy folder,
`baselines.policy_io`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["NORMALIZER_FORMAT", "VERSION", "normalizer_state", "frozen_normalizer", "wrap_with_normalizer"]

NORMALIZER_FORMAT = "odv-ilc-vecnormalize"
VERSION = 1
"""The version of odv-ilc's file formats (policy, training state, statistics)."""


def normalizer_state(venv: Any) -> dict[str, Any]:
    """The statistics and settings of a `VecNormalize` as JSON (floats round-trip exactly)."""
    if isinstance(venv.obs_rms, dict):
        raise ValueError("VecNormalize over dict observations is not supported")

    def rms(r: Any) -> dict[str, Any]:
        return {"mean": np.asarray(r.mean, dtype=np.float64).tolist(),
                "var": np.asarray(r.var, dtype=np.float64).tolist(), "count": float(r.count)}

    return {"format": NORMALIZER_FORMAT, "version": VERSION, "norm_obs": bool(venv.norm_obs),
            "norm_reward": bool(venv.norm_reward), "clip_obs": float(venv.clip_obs),
            "clip_reward": float(venv.clip_reward), "gamma": float(venv.gamma), "epsilon": float(venv.epsilon),
            "obs_rms": rms(venv.obs_rms), "ret_rms": rms(venv.ret_rms)}


def _running_mean_std(data: Any, shape: tuple[int, ...], where: str) -> Any:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    rms = RunningMeanStd(shape=shape)
    mean, var = np.asarray(data["mean"], dtype=np.float64), np.asarray(data["var"], dtype=np.float64)
    count = float(data["count"])
    if mean.shape != shape or var.shape != shape:
        raise ValueError(f"{where}: statistics of shape {mean.shape}, the observations have {shape}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0) and np.isfinite(count)
            and count > 0):
        raise ValueError(f"{where}: statistics are not finite (or a variance is negative)")
    rms.mean, rms.var, rms.count = mean, var, count
    return rms


_NORMALIZER_SETTINGS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")


def _check_normalizer_state(state: Any, where: str) -> dict[str, Any]:
    if not isinstance(state, dict) or state.get("format") != NORMALIZER_FORMAT:
        raise ValueError(f"{where}: not a VecNormalize statistics file (format {NORMALIZER_FORMAT!r})")
    missing = [k for k in (*_NORMALIZER_SETTINGS, "obs_rms", "ret_rms") if k not in state]
    if missing:
        raise ValueError(f"{where}: missing {missing}")
    return state


def _settings(state: dict[str, Any], where: str) -> dict[str, Any]:
    settings = {}
    for key in _NORMALIZER_SETTINGS:
        value = state[key]
        if key.startswith("norm_"):
            if not isinstance(value, bool):
                raise ValueError(f"{where}: {key} must be true or false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ValueError(f"{where}: {key} must be a finite number, got {value!r}")
        settings[key] = value if key.startswith("norm_") else float(value)
    return settings


def frozen_normalizer(state: dict[str, Any], observation_space: Any, action_space: Any, where: str = "statistics"
                      ) -> Any:
    """A `VecNormalize` without an environment, its statistics frozen: what stable-baselines3's
    own unpickling gives (`__setstate__`, no `set_venv`), built from JSON. Only `normalize_obs`
    is meant to be called on it."""
    from stable_baselines3.common.vec_env import VecNormalize

    state = _check_normalizer_state(state, where)
    shape = tuple(observation_space.shape)
    normalizer = VecNormalize.__new__(VecNormalize)
    normalizer.__setstate__({
        "num_envs": 1, "observation_space": observation_space, "action_space": action_space, "render_mode": None,
        "metadata": {}, "reset_infos": [{}], "_seeds": [None], "_options": [{}], "norm_obs_keys": None,
        **_settings(state, where),
        "obs_rms": _running_mean_std(state["obs_rms"], shape, f"{where} obs_rms"),
        "ret_rms": _running_mean_std(state["ret_rms"], (), f"{where} ret_rms"),
        "training": False, "old_reward": np.array([])})
    return normalizer


def wrap_with_normalizer(venv: Any, state: dict[str, Any], where: str = "statistics") -> Any:
    """`VecNormalize(venv)` with the settings and running statistics of `state` (to train on)."""
    from stable_baselines3.common.vec_env import VecNormalize

    state = _check_normalizer_state(state, where)
    wrapper = VecNormalize(venv, training=True, **_settings(state, where))
    wrapper.obs_rms = _running_mean_std(state["obs_rms"], tuple(venv.observation_space.shape), f"{where} obs_rms")
    wrapper.ret_rms = _running_mean_std(state["ret_rms"], (), f"{where} ret_rms")
    return wrapper
