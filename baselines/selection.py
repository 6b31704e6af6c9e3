"""Training variants of the learned tuner and their selection on `validation` (protocol v2).

Variants (env kwargs of ``ODV-ZPathILCTrack-v0``, see ``odv_env.tracks``): all train on `train`
scenarios with K drawn per episode from ``TRAIN_HORIZON`` and a shift event (train magnitudes) in
``SHIFT_PROBABILITY`` of the episodes, on the learned action ranges of ``baselines.train`` with the
action map centred on ``CENTRE``:

  shared     one γ and one T_L for the three axes (2 actions), the paper's advance
  per-axis   γ, T_L and the phase advance per axis (9 actions): "per-axis actions and the learned
             advance"

Selection: every ``eval_freq`` steps :class:`ValidationCallback` plays the current deterministic
policy on ``VALIDATION_EPISODES`` fixed `validation` episodes (scenario j, reset seed
``VALIDATION_SEED + j``, track short / long / shift in turn) and keeps the policy with the lowest
mean final-σ score as ``best/`` (the checkpoint the benchmark ships). No code here reads `test`:
``baselines.train`` seals it for the whole run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from odv_env.tracks import TRACK_ENV_ID

from .io import atomic_folder, write_json
from .runs import eval_history
from .zoo import registered_id

TRAIN_HORIZON = (5, 50)
"""K per training episode, uniform: one policy for every track's K (10, 20, 50)."""
SHIFT_PROBABILITY = 0.25
CENTRE = (0.53, 0.15)
"""Action 0 means γ = 0.53, T_L = 0.15 s (``odv_env.tracks.TrackEnv``'s centre): the short track's
tuned constant (``baselines/policies/tuned_rules.json``: searched on train, picked on validation),
rounded. A first round without it (action 0 = γ 0.71, T_L 0.55 s) reached validation scores of
0.31-0.34 after 30 000 steps against the constant's 0.22 on short validation (protocol, Deviations)."""
VARIANTS: dict[str, dict[str, Any]] = {
    "shared": {},
    "per-axis": {"per_axis": True, "learn_advance": True, "advance_range": [0, 100]},
}
VALIDATION_EPISODES = 9
VALIDATION_SEED = 50_000
VALIDATION_TRACKS = ("short", "long", "shift")


def variant_env_kwargs(variant: str, split: str = "train") -> dict[str, Any]:
    """The training (or validation) env kwargs of a variant."""
    from .train import LEARNED_ACTION_RANGES

    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; the variants are {sorted(VARIANTS)}")
    kwargs: dict[str, Any] = {"split": split, **{k: list(v) for k, v in LEARNED_ACTION_RANGES.items()},
                              **VARIANTS[variant], "centre": list(CENTRE)}
    if split == "train":
        kwargs.update(horizon=list(TRAIN_HORIZON), shift_probability=SHIFT_PROBABILITY)
    else:
        kwargs.update(iterations=10)
    return kwargs


def validation_score(model: Any, env_kwargs: dict[str, Any], episodes: int = VALIDATION_EPISODES) -> dict[str, Any]:
    """Mean final-σ score (and divergences) of `model`'s deterministic policy on the fixed
    validation episodes."""
    from .episodes import run_track_episode
    from .tuners import PolicyTuner

    tuner = PolicyTuner("candidate", model.policy, model.get_vec_normalize_env(), dict(env_kwargs))
    finals, diverged = [], 0
    for j in range(episodes):
        e = run_track_episode(tuner, VALIDATION_TRACKS[j % len(VALIDATION_TRACKS)], "validation", j, VALIDATION_SEED + j)
        finals.append(e.final)
        diverged += e.diverged
    return {"score": float(np.mean(finals)), "diverged": int(diverged), "episodes": episodes}


def validation_callback(out: Path, env_id: str, env_kwargs: dict[str, Any], eval_freq: int, episodes: int,
                        start_steps: int) -> Any:
    """A stable-baselines3 callback: validate every ``eval_freq`` steps, keep the best as ``best/``,
    log to eval.json (``num_timesteps``, ``validation_score``, ``best_score``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from . import policy_io

    class ValidationCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.history = eval_history(out, start_steps)
            self.best = min((h["validation_score"] for h in self.history if "validation_score" in h), default=np.inf)
            self.next_at = 0

        def _on_training_start(self) -> None:
            self.next_at = (self.model.num_timesteps // eval_freq + 1) * eval_freq

        def _on_step(self) -> bool:
            if self.model.num_timesteps < self.next_at:
                return True
            self.next_at += eval_freq
            result = validation_score(self.model, env_kwargs, episodes)
            if result["score"] < self.best:
                self.best = result["score"]
                with atomic_folder(out / "best") as tmp:
                    policy_io.save_policy(self.model, tmp, env_id, env_kwargs)
            self.history.append({"num_timesteps": int(self.model.num_timesteps), "validation_score": result["score"],
                                 "validation_diverged": result["diverged"], "best_score": float(self.best)})
            write_json(out / "eval.json", self.history)
            return True

    return ValidationCallback()


def uses_validation(env_id: str) -> bool:
    return registered_id(env_id) == TRACK_ENV_ID
