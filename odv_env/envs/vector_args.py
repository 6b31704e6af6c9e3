"""The arguments of the native vector environments' ``reset`` and ``step``, checked as
``gymnasium.vector.SyncVectorEnv`` checks them: one home for the in-process envs
(``odv_env.envs.vector``) and the one over worker processes (``odv_env.envs.sharded``)."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium.vector.utils import iterate

__all__: list[str] = []  # private to odv_env.envs


def _check_count(value: Any, name: str, most: tuple[str, int] | None = None) -> int:
    """``value`` as an int >= 1 (a bool is not one), and at most ``most = (its name, bound)``."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= 1
    if most is None:
        if not ok:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    elif not (ok and value <= most[1]):
        raise ValueError(f"{name} must be an int in [1, {most[0]} = {most[1]}], got {value!r}")
    return int(value)


def _seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """SyncVectorEnv's rule: None for all, seed + i for an int, or one per sub-environment."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} but got length={len(seeds)}.")
    return seeds


def _reset_mask(options: dict[str, Any] | None, n: int) -> tuple[dict[str, Any] | None, np.ndarray | None]:
    """The reset options without ``"reset_mask"`` (a copy) and that mask, checked (None: reset all)."""
    options = dict(options) if options is not None else None
    if options is None or "reset_mask" not in options:
        return options, None
    mask = options.pop("reset_mask")
    if not (isinstance(mask, np.ndarray) and mask.shape == (n,) and mask.dtype == np.bool_ and mask.any()):
        raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a True entry, got {mask!r}")
    return options, mask


def _check_started(mask: np.ndarray | None, started: np.ndarray) -> None:
    """A masked reset may leave out only sub-environments that were reset before (their rows would
    have nothing to step): ValueError before anything is reset."""
    if mask is not None and not np.all(mask | started):
        never = np.flatnonzero(~(mask | started)).tolist()
        raise ValueError(f"options['reset_mask'] leaves out sub-environments {never}, which were never reset: "
                         "call reset() without a mask first")


def _action_rows(space: Any, actions: Any, n: int) -> list[Any]:
    """One action per sub-environment from a batch of them (the batched ``space``)."""
    rows = list(iterate(space, actions))
    if len(rows) != n:
        raise ValueError(f"actions must have one row per sub-environment ({n}), got {len(rows)}")
    return rows


REACH_VERBS = ("get_attr", "set_attr", "env_method")
"""What ``reach_sub_envs`` does: stable-baselines3's ``VecEnv`` methods of those names."""


def reach_sub_envs(envs: Sequence[Any], indices: Sequence[int], verb: str, name: str, args: Sequence[Any] = (),
                   kwargs: dict[str, Any] | None = None) -> list[Any]:
    """SB3's ``get_attr`` (the attribute itself, a method uncalled), ``set_attr`` (``args`` = (value,))
    or ``env_method`` on ``envs[i]`` for each i of ``indices`` in turn, as ``DummyVecEnv`` does them,
    through the wrappers (``get_wrapper_attr``/``set_wrapper_attr``: an attribute is set where it
    lives, a ``TrackEnv``'s inner env, say); one value per index (none for ``set_attr``)."""
    if verb == "get_attr":
        return [envs[i].get_wrapper_attr(name) for i in indices]
    if verb == "set_attr":
        (value,) = args
        for i in indices:
            envs[i].set_wrapper_attr(name, value)
        return []
    if verb == "env_method":
        return [envs[i].get_wrapper_attr(name)(*args, **(kwargs or {})) for i in indices]
    raise ValueError(f"verb must be one of {REACH_VERBS}, got {verb!r}")
