"""Training states on disk: a checkpoint that `baselines.train` resumes from, loadable without pickle.

A training state is a policy folder (`baselines.policy_io`) plus ``training.json`` (step, update and
episode counters), ``training.pt`` (the optimisers' state_dicts and the algorithm's other tensors,
read ``weights_only``) and, for an off-policy algorithm, ``replay_buffer.npz`` (its filled part, read
with ``allow_pickle=False``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .io import atomic_path, write_json
from .policy_io import (NORMALIZER_FORMAT, NORMALIZER_JSON, POLICY_FORMAT, POLICY_JSON, POLICY_WEIGHTS, REPLAY_BUFFER,
                        TRAINING_FORMAT, TRAINING_JSON, TRAINING_WEIGHTS, VERSION, PolicyFormatError, _algo_name,
                        _load_weights, _read_document, save_policy)

__all__ = ["REPLAY_ARRAYS", "save_training_state", "read_training_state", "restore_training_state"]

REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
"""The replay buffer's arrays that are saved (those the buffer has)."""


def save_training_state(model: Any, folder: Path, env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Everything `restore_training_state` needs to continue training `model`, into `folder`."""
    import torch
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.save_util import recursive_getattr

    save_policy(model, folder, env_id, env_kwargs)
    state_dicts, variables = model._get_torch_save_params()
    params = model.get_parameters()
    extra = {"params": {k: v for k, v in params.items() if k != "policy" and k in state_dicts},
             "variables": {name: recursive_getattr(model, name).detach().clone() for name in variables
                           if recursive_getattr(model, name) is not None}}
    with atomic_path(folder / TRAINING_WEIGHTS) as tmp:
        torch.save(extra, tmp)
    document = {"format": TRAINING_FORMAT, "version": VERSION, "algo": _algo_name(model),
                "num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0)),
                "episode_num": int(getattr(model, "_episode_num", 0)), "replay_buffer": None}
    if isinstance(model, OffPolicyAlgorithm) and model.replay_buffer is not None:
        buffer = model.replay_buffer
        if isinstance(buffer.observations, dict):
            raise ValueError("replay buffers of dict observations are not supported")
        filled = buffer.buffer_size if buffer.full else buffer.pos
        arrays = {name: getattr(buffer, name)[:filled] for name in REPLAY_ARRAYS
                  if getattr(buffer, name, None) is not None}
        with atomic_path(folder / REPLAY_BUFFER) as tmp:
            with tmp.open("wb") as f:
                np.savez(f, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)
        document["replay_buffer"] = REPLAY_BUFFER
    write_json(folder / TRAINING_JSON, document)  # last: a training.json means the state is complete
    return document


def read_training_state(folder: Path) -> dict[str, Any]:
    """Read a training state from `folder` into memory (nothing is applied yet): raises
    PolicyFormatError naming the file when any part is missing or unreadable."""
    folder = Path(folder)
    document = _read_document(folder / TRAINING_JSON, TRAINING_FORMAT)
    for key in ("num_timesteps", "n_updates", "episode_num"):
        if isinstance(document.get(key), bool) or not isinstance(document.get(key), int) or document[key] < 0:
            raise PolicyFormatError(f"{folder / TRAINING_JSON}: {key} must be a whole number >= 0, "
                                    f"got {document.get(key)!r}")
    policy_document = _read_document(folder / POLICY_JSON, POLICY_FORMAT)
    state: dict[str, Any] = {"document": document, "policy_document": policy_document, "folder": folder,
                             "policy": _load_weights(folder / POLICY_WEIGHTS, "policy weights"),
                             "extra": _load_weights(folder / TRAINING_WEIGHTS, "training state"),
                             "normalizer": None, "replay": None}
    if (folder / NORMALIZER_JSON).exists():
        state["normalizer"] = _read_document(folder / NORMALIZER_JSON, NORMALIZER_FORMAT)
    if document.get("replay_buffer"):
        path = folder / REPLAY_BUFFER
        try:
            with np.load(path, allow_pickle=False) as data:
                state["replay"] = {name: data[name] for name in data.files}
        except Exception as exc:
            raise PolicyFormatError(f"{path}: not a readable replay buffer ({exc})") from None
    extra = state["extra"]
    if not (isinstance(extra, dict) and isinstance(extra.get("params"), dict)
            and isinstance(extra.get("variables"), dict)):
        raise PolicyFormatError(f"{folder / TRAINING_WEIGHTS}: not a training state")
    return state


def restore_training_state(model: Any, state: dict[str, Any]) -> None:
    """Put a state from `read_training_state` into a freshly built `model` of the same configuration;
    raises PolicyFormatError when it does not fit."""
    from stable_baselines3.common.save_util import recursive_getattr, recursive_setattr

    folder = state["folder"]
    document = state["document"]
    if document.get("algo") != _algo_name(model):
        raise PolicyFormatError(f"{folder}: a {document.get('algo')} state, the run trains {_algo_name(model)}")
    state_dicts, variables = model._get_torch_save_params()
    params = {"policy": state["policy"], **state["extra"]["params"]}
    if set(params) != set(state_dicts) or set(state["extra"]["variables"]) - set(variables):
        raise PolicyFormatError(f"{folder}: holds {sorted(params)}, the {document['algo']} model needs "
                                f"{sorted(state_dicts)}")
    try:
        model.set_parameters(params, exact_match=True, device=model.device)
        for name, tensor in state["extra"]["variables"].items():
            if recursive_getattr(model, name).shape != tensor.shape:
                raise ValueError(f"{name} has shape {tuple(tensor.shape)}")
            recursive_setattr(model, f"{name}.data", tensor.data)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise PolicyFormatError(f"{folder}: the saved state does not fit the model ({first})") from None
    if state["replay"] is not None:
        _restore_replay(model.replay_buffer, state["replay"], folder / REPLAY_BUFFER)
    model.num_timesteps = document["num_timesteps"]
    model._n_updates = document["n_updates"]
    model._episode_num = document["episode_num"]


def _restore_replay(buffer: Any, data: dict[str, np.ndarray], where: Path) -> None:
    missing = [name for name in ("pos", "full") if name not in data or data[name].shape != ()]
    if missing:
        raise PolicyFormatError(f"{where}: no scalar {' or '.join(missing)}: not a replay buffer this code wrote")
    pos, full = int(data["pos"]), bool(data["full"])
    filled = buffer.buffer_size if full else pos
    if not 0 <= pos <= buffer.buffer_size:
        raise PolicyFormatError(f"{where}: position {pos} outside the buffer's {buffer.buffer_size}")
    for name in REPLAY_ARRAYS:
        target = getattr(buffer, name, None)
        if target is None:
            continue
        if name not in data or data[name].shape != (filled, *target.shape[1:]):
            shape = None if name not in data else data[name].shape
            raise PolicyFormatError(f"{where}: {name} has shape {shape}, expected {(filled, *target.shape[1:])}")
        target[:filled] = data[name]
    buffer.pos, buffer.full = pos, full
