"""Run folders of `odv-ilc train`: what a folder may hold, when it may be written, its checkpoints.

A fresh run goes only into a missing or empty folder; a folder that holds a run (its config.json)
is continued (`resume`) or replaced (`overwrite`); a folder that holds anything else is never
written to. A checkpoint folder `checkpoints/<steps>/` is renamed into place whole, and the two
newest are kept (`baselines.train` has the layout of a whole run folder).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from . import policy_io, training_state
from .io import atomic_folder, read_json, remove_stale_temp_files

__all__ = ["RunFolderError", "IDENTITY_KEYS", "CHANGEABLE_ON_RESUME", "CHECKPOINTS", "read_run_config",
           "prepare_run_folder", "check_same_run", "checkpoint_folders", "latest_checkpoint", "save_checkpoint", "eval_history"]

class RunFolderError(ValueError):
    """A run folder that cannot be used as asked (it would lose data, or contradicts the run)."""


IDENTITY_KEYS = ("algo", "env_id", "seed", "n_envs", "hyperparams", "env_kwargs", "eval_env_kwargs")
"""What makes a run the run it is: resuming with other values would train something else."""
FLAGS = {"algo": "--algo", "env_id": "--env", "seed": "--seed", "n_envs": "--n-envs", "hyperparams": "--hyperparams",
         "hyperparams_file": "--hyperparams", "env_kwargs": "env_kwargs", "eval_env_kwargs": "eval_env_kwargs"}
CHECKPOINTS = "checkpoints"


def _plain(value: Any) -> Any:
    """JSON-normalised (tuples as lists), to compare a config with the stored one."""
    return json.loads(json.dumps(value))


def read_run_config(out: str | os.PathLike) -> dict[str, Any] | None:
    """The config.json of the run in `out`, or None when `out` holds no run (no config.json, or
    one that is not a run's)."""
    path = Path(out) / "config.json"
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(stored, dict) or not {"algo", "env_id", "hyperparams"} <= set(stored):
        return None
    return stored


def _describe_run(out: Path, stored: dict[str, Any]) -> str:
    latest = latest_checkpoint(out)
    steps = f", {latest['num_timesteps']} steps checkpointed" if latest else ", no checkpoint yet"
    return f"a {stored['algo']} run (seed {stored.get('seed')}{steps})"


def _clean_leftovers(out: Path) -> None:
    removed = remove_stale_temp_files(out, recursive=True)
    if removed:
        print(f"train: removed {len(removed)} temporary file(s) left by an interrupted write in {out}",
              file=sys.stderr)


def prepare_run_folder(out: str | os.PathLike, resume: bool = False, overwrite: bool = False
                       ) -> dict[str, Any] | None:
    """Check what `out` holds against what was asked, before anything is written.

    Returns the stored config when `resume` continues the run there, None when the run starts
    afresh (in a missing or empty folder, or in a run folder that `overwrite` has just emptied).
    Raises RunFolderError where going on would lose data: a fresh run into a run folder (without
    `overwrite`), or any run into a folder that holds something else."""
    out = Path(out)
    if resume and overwrite:
        raise RunFolderError("--resume continues a run and --overwrite replaces it: choose one")
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"{out} is a file, not a run folder")
    _clean_leftovers(out)
    entries = sorted(out.iterdir()) if out.is_dir() else []
    if not entries:
        if resume:
            print(f"train: nothing to resume in {out}; starting afresh", file=sys.stderr)
        return None
    stored = read_run_config(out)
    if stored is None:
        names = ", ".join(p.name for p in entries[:5]) + (", ..." if len(entries) > 5 else "")
        raise RunFolderError(f"{out} is not empty and holds no training run ({names}); train into a new or empty "
                             f"folder (nothing in {out} was changed)")
    if resume:
        return stored
    if not overwrite:
        raise RunFolderError(f"{out} holds {_describe_run(out, stored)}: --resume continues it, --overwrite "
                             "replaces it")
    print(f"train: --overwrite: removing {_describe_run(out, stored)} from {out}", file=sys.stderr)
    for entry in entries:
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
    return None


def check_same_run(config: Any, stored: dict[str, Any], out: Path) -> None:
    """Refuse to resume `stored` with a config (a `baselines.train.TrainConfig`) that would train something else."""
    for key in IDENTITY_KEYS:
        if key in stored and _plain(getattr(config, key)) != _plain(stored[key]):
            shown = "different values" if key in ("hyperparams", "env_kwargs", "eval_env_kwargs") else \
                f"{getattr(config, key)!r}"
            raise RunFolderError(f"{out} holds a run with {key} = {stored[key]!r}; resuming it with {FLAGS[key]} "
                                 f"{shown} would train something else (resume reads the run's config.json: leave the "
                                 "option out, or --overwrite to start afresh)")


CHANGEABLE_ON_RESUME = ("total_timesteps", "vec_env", "eval_freq", "n_eval_episodes", "checkpoint_freq")
"""Settings a resumed run may change: how long and how it runs, not what it trains."""


# ---------------------------------------------------------------------------------------- checkpoints


def checkpoint_folders(out: str | os.PathLike) -> list[Path]:
    """The run's checkpoint folders, newest (most steps) first."""
    folder = Path(out) / CHECKPOINTS
    if not folder.is_dir():
        return []
    found = [p for p in folder.iterdir() if p.is_dir() and p.name.isdigit()]
    return sorted(found, key=lambda p: int(p.name), reverse=True)


def latest_checkpoint(out: str | os.PathLike) -> dict[str, Any] | None:
    """The newest checkpoint's training.json (with its `path`), or None when there is none."""
    for folder in checkpoint_folders(out):
        try:
            document = json.loads((folder / policy_io.TRAINING_JSON).read_text())
        except (OSError, ValueError):
            continue
        return {**document, "path": str(folder)}
    return None


def save_checkpoint(model: Any, folder: Path, env_id: str, env_kwargs: dict[str, Any], keep: int = 2
                    ) -> dict[str, Any]:
    """Write the training state at the current step as `folder/<steps>/`, whole or not at all; then
    keep it and the newest older one (steps beyond it belong to a run this one was resumed past)."""
    steps = int(model.num_timesteps)
    with atomic_folder(folder / str(steps)) as tmp:
        document = training_state.save_training_state(model, tmp, env_id, env_kwargs)
    older = [p for p in checkpoint_folders(folder.parent) if int(p.name) < steps][:keep - 1]
    for stale in checkpoint_folders(folder.parent):
        if int(stale.name) != steps and stale not in older:
            shutil.rmtree(stale, ignore_errors=True)
    return {**document, "path": str(folder / str(steps))}


def eval_history(out: str | os.PathLike, up_to_steps: int) -> list[dict[str, Any]]:
    """The run's evaluation history (eval.json) up to `up_to_steps`: a run resumed from an older
    checkpoint evaluates the steps after it again."""
    path = Path(out) / "eval.json"
    history = read_json(path, "evaluation history") if path.exists() else []
    return [h for h in history if isinstance(h, dict) and h.get("num_timesteps", 0) <= up_to_steps]
