"""Trained policies and training states on disk, in files that cannot run code when they are read.

stable-baselines3's own format is not safe to load from an untrusted source: `Algorithm.load`
unpickles the `:serialized:` fields of the zip's `data`, and `VecNormalize.load` is `pickle.load`,
so a crafted model folder runs whatever its author wrote. Here a policy is a folder of

  policy.json          what rebuilds the network: the algorithm, the policy's name in its
                       `policy_aliases` (`MlpPolicy`), the constructor's arguments (numbers,
                       lists, spaces as bounds, classes by name from torch.nn / torch.optim /
                       stable-baselines3 only), the environment id and kwargs it was trained on
  policy.pt            the policy's `state_dict`, read with `torch.load(weights_only=True)`:
                       tensors and plain containers only, anything else is refused
  vecnormalize.json    the `VecNormalize` statistics and settings (obs_rms and ret_rms mean,
                       var, count; clip_obs, clip_reward, gamma, epsilon, norm_obs,
                       norm_reward), when the policy was trained with one

and a training state (a checkpoint that `baselines.train` resumes from, written and read by
`baselines.training_state`) adds

  training.json        step count, update and episode counters
  training.pt          the optimisers' state_dicts and the algorithm's other tensors (SAC's
                       entropy coefficient), again `weights_only`
  replay_buffer.npz    an off-policy algorithm's replay buffer (its filled part), read with
                       `numpy.load(allow_pickle=False)`

stable-baselines3 zips and pickles from elsewhere load only through `baselines.sb3_runs`, when
trusted (the command line's `--trust-pickle`), which also converts them to this format.
"""

from __future__ import annotations

import contextlib
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from odv_env.envs.vector import VECTOR_KWARGS

from .io import atomic_path, dumps, read_json
from .normalizer_io import NORMALIZER_FORMAT, VERSION, frozen_normalizer, normalizer_state
from .normalizer_io import wrap_with_normalizer as wrap_with_normalizer  # re-exported: train resumes with it
from .zoo import registered_id

POLICY_FORMAT, TRAINING_FORMAT = "odv-ilc-policy", "odv-ilc-training-state"
POLICY_JSON, POLICY_WEIGHTS, NORMALIZER_JSON = "policy.json", "policy.pt", "vecnormalize.json"
TRAINING_JSON, TRAINING_WEIGHTS, REPLAY_BUFFER = "training.json", "training.pt", "replay_buffer.npz"
SB3_MODEL, SB3_NORMALIZER = "model.zip", "vecnormalize.pkl"
"""stable-baselines3's own files (pickle-based): loaded only when trusted."""
CLASS_MODULES = ("torch.nn.", "torch.optim.", "stable_baselines3.", "sb3_contrib.")
"""Where a class named in policy.json may come from (activation, optimiser, feature extractor)."""
NOT_ENV_KWARGS = ("split", "scenario", *VECTOR_KWARGS)
"""Environment kwargs that choose where a policy is evaluated, not what it was trained on, and how a
batched env ran its sub-envs (``make_vec``'s ``workers``, ``num_threads``: not kwargs of one env)."""


def check_trained_on(what: str, trained_on: str, env_id: str, hint: str) -> None:
    """PolicyFormatError unless the policy ``what`` names was trained on ``env_id`` ("module:ID" is
    ID): on another env its actions mean other settings. ``hint`` ends the message (where to go)."""
    if registered_id(str(trained_on)) != registered_id(env_id):
        raise PolicyFormatError(f"{what} was trained on {trained_on}, where its actions mean other settings than on "
                                f"{env_id}{hint}")


def policy_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The environment options a policy carries: ``env_kwargs`` without `NOT_ENV_KWARGS`."""
    return {k: v for k, v in env_kwargs.items() if k not in NOT_ENV_KWARGS}


class PolicyFormatError(ValueError):
    """A policy or checkpoint file that is missing, malformed, or not what it claims to be."""


class UntrustedPickleError(PolicyFormatError):
    """A pickle-based stable-baselines3 model that was not explicitly trusted."""


def untrusted_message(path: Path) -> str:
    return (f"{path} is a stable-baselines3 model ({SB3_MODEL} / {SB3_NORMALIZER}), stored with pickle, "
            "which runs any code its author put in it when it is loaded; load it only if you trust where it "
            "came from: pass --trust-pickle (Python: trust_pickle=True), or convert it once with "
            "`odv-ilc convert --trust-pickle`")


@dataclass
class LoadedPolicy:
    """A policy ready to act: the network (`predict(obs, deterministic=True)`), its frozen
    VecNormalize (or None), and what it was trained on."""

    algo: str
    policy: Any
    normalizer: Any = None
    env_id: str = "ODV-ZPathILC-v0"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None


# ------------------------------------------------------------------------------- values as JSON


def _encode(value: Any, where: str) -> Any:
    """A constructor argument as JSON; tagged dicts ({"__tuple__": ...}) keep what JSON lacks."""
    from gymnasium import spaces

    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if np.isfinite(value) else {"__float__": repr(value)}
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return _encode(value.item(), where)
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, f"{where}[{i}]") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        if not all(isinstance(k, str) and not k.startswith("__") for k in value):
            raise ValueError(f"{where}: only dicts with plain string keys can be stored, got keys {list(value)}")
        return {k: _encode(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, spaces.Box):
        return {"__box__": {"low": _encode_array(value.low), "high": _encode_array(value.high),
                            "shape": list(value.shape), "dtype": str(value.dtype)}}
    if isinstance(value, type):
        name = f"{value.__module__}:{value.__qualname__}"
        if not value.__module__.startswith(CLASS_MODULES) or _resolve_class(name, where) is not value:
            raise ValueError(f"{where}: class {name} is not from {CLASS_MODULES}, so it cannot be stored safely")
        return {"__class__": name}
    raise ValueError(f"{where}: cannot store a {type(value).__name__} in {POLICY_JSON}")


def _encode_array(array: np.ndarray) -> list:
    return [v if np.isfinite(v) else repr(v) for v in np.asarray(array, dtype=np.float64).ravel().tolist()]


def _decode(value: Any, where: str) -> Any:
    from gymnasium import spaces

    if isinstance(value, list):
        return [_decode(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if not isinstance(value, dict):
        return value
    if len(value) == 1 and next(iter(value)).startswith("__"):
        (tag, body), = value.items()
        if tag == "__float__" and body in ("inf", "-inf", "nan"):
            return float(body)
        if tag == "__tuple__" and isinstance(body, list):
            return tuple(_decode(v, f"{where}[{i}]") for i, v in enumerate(body))
        if tag == "__class__" and isinstance(body, str):
            return _resolve_class(body, where)
        if tag == "__box__" and isinstance(body, dict):
            dtype = np.dtype(body["dtype"])
            shape = tuple(int(s) for s in body["shape"])
            low = np.array([float(v) for v in body["low"]], dtype=dtype).reshape(shape)
            high = np.array([float(v) for v in body["high"]], dtype=dtype).reshape(shape)
            return spaces.Box(low, high, shape, dtype)
        raise ValueError(f"{where}: unknown entry {tag!r}")
    return {k: _decode(v, f"{where}.{k}") for k, v in value.items()}


def _resolve_class(name: str, where: str) -> type:
    """A class by `module:qualname`: a torch module (activation, feature extractor) or optimiser
    defined in that very module of `CLASS_MODULES` (importing a library module runs only that
    library's own code). Nothing else: a qualname that walks through the module's attributes to
    another module (``torch.nn.functional:np.f2py.subprocess.Popen``) names a class the policy's
    constructor would call with arguments from the file."""
    import torch

    module_name, _, qualname = name.partition(":")
    if not module_name.startswith(CLASS_MODULES) or not qualname:
        raise ValueError(f"{where}: class {name!r} is not from {CLASS_MODULES}")
    try:
        obj: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        raise ValueError(f"{where}: no class {name!r}") from None
    if not (isinstance(obj, type) and issubclass(obj, (torch.nn.Module, torch.optim.Optimizer))
            and obj.__module__ == module_name and obj.__qualname__ == qualname):
        raise ValueError(f"{where}: {name!r} is not a torch module or optimiser class defined in {module_name}")
    return obj


# ------------------------------------------------------------------------------------------ policy


def _algo_name(model_or_class: Any) -> str:
    from .train import algorithms

    cls = model_or_class if isinstance(model_or_class, type) else type(model_or_class)
    for name, algo_cls in algorithms().items():
        if cls is algo_cls:
            return name
    raise ValueError(f"{cls.__name__} is not one of the algorithms `train` knows ({sorted(algorithms())})")


def _policy_alias(algo: str, policy: Any) -> str:
    from .train import algorithms

    aliases = [name for name, cls in algorithms()[algo].policy_aliases.items() if cls is type(policy)]
    if not aliases:
        raise ValueError(f"{type(policy).__name__} is none of {algo}'s named policies "
                         f"({sorted(algorithms()[algo].policy_aliases)})")
    return aliases[0]


def write_policy(folder: Path, algo: str, policy: Any, normalizer: Any, env_id: str, env_kwargs: dict[str, Any]
                 ) -> None:
    """Write policy.json, policy.pt and (with a normaliser) vecnormalize.json into `folder`.

    All three are written to temporary files first; then policy.json goes, the others move into
    place and policy.json comes back last, so an interrupted save never leaves a policy.json beside
    weights or statistics of another save."""
    import torch

    parameters = {k: v for k, v in policy._get_constructor_parameters().items() if k != "lr_schedule"}
    document = {"format": POLICY_FORMAT, "version": VERSION, "algo": algo, "policy": _policy_alias(algo, policy),
                "parameters": _encode(parameters, "policy parameters"), "env_id": env_id,
                "env_kwargs": policy_env_kwargs(env_kwargs)}
    with contextlib.ExitStack() as stack:
        # Entered in this order, the files move into place in the reverse: weights, statistics, policy.json.
        document_tmp = stack.enter_context(atomic_path(folder / POLICY_JSON))
        stats_tmp = stack.enter_context(atomic_path(folder / NORMALIZER_JSON)) if normalizer is not None else None
        weights_tmp = stack.enter_context(atomic_path(folder / POLICY_WEIGHTS))
        torch.save(policy.state_dict(), weights_tmp)
        document_tmp.write_text(dumps(document, indent=2) + "\n")
        if stats_tmp is not None:
            stats_tmp.write_text(dumps(normalizer_state(normalizer), indent=2) + "\n")
        (folder / POLICY_JSON).unlink(missing_ok=True)
        if stats_tmp is None:
            (folder / NORMALIZER_JSON).unlink(missing_ok=True)


def save_policy(model: Any, folder: str | Path, env_id: str, env_kwargs: dict[str, Any]) -> Path:
    """Save a stable-baselines3 model's policy (and its VecNormalize statistics) in the safe format."""
    folder = Path(folder)
    write_policy(folder, _algo_name(model), model.policy, model.get_vec_normalize_env(), env_id, env_kwargs)
    return folder


def _load_weights(path: Path, what: str) -> Any:
    """`torch.load(weights_only=True)`: tensors and plain containers, never arbitrary objects."""
    import pickle

    import torch

    if not path.is_file():
        raise PolicyFormatError(f"{what}: no file {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyFormatError(f"{path}: refused, it holds more than tensors ({first})") from None
    except Exception as exc:  # truncated or not a torch file at all: torch raises many kinds
        first = str(exc).strip().splitlines()[0].split(". ")[0] if str(exc).strip() else type(exc).__name__
        raise PolicyFormatError(f"{path}: not a readable weights file ({first})") from None


def _read_document(path: Path, fmt: str) -> dict[str, Any]:
    try:
        document = read_json(path, what=f"{fmt} file")
    except FileNotFoundError as exc:
        raise PolicyFormatError(str(exc.strerror)) from None
    except ValueError as exc:
        raise PolicyFormatError(str(exc)) from None
    if not isinstance(document, dict) or document.get("format") != fmt:
        raise PolicyFormatError(f"{path} is not an {fmt} file (no \"format\": {fmt!r})")
    version = document.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= VERSION:
        raise PolicyFormatError(f"{path}: format version {document.get('version')!r}; this version reads "
                                f"up to {VERSION}")
    return document


def is_policy_folder(folder: Path) -> bool:
    return (Path(folder) / POLICY_JSON).is_file()


def is_sb3_folder(folder: Path) -> bool:
    return (Path(folder) / SB3_MODEL).is_file()


def build_policy(document: dict[str, Any], where: str) -> Any:
    """An untrained policy network as policy.json describes it."""
    from .train import algorithms

    algo = document.get("algo")
    algos = algorithms()
    if algo not in algos:
        raise PolicyFormatError(f"{where}: unknown algorithm {algo!r} (known: {sorted(algos)})")
    alias = document.get("policy")
    if alias not in algos[algo].policy_aliases:
        raise PolicyFormatError(f"{where}: {algo} has no policy {alias!r} ({sorted(algos[algo].policy_aliases)})")
    from gymnasium import spaces

    try:
        parameters = _decode(document.get("parameters", {}), "parameters")
        if not isinstance(parameters, dict):
            raise ValueError(f"parameters must be an object, got {type(parameters).__name__}")
        for key in ("observation_space", "action_space"):
            if not isinstance(parameters.get(key), spaces.Box):
                raise ValueError(f"parameters.{key} must be a Box, got {parameters.get(key)!r:.80}")
        policy_cls = algos[algo].policy_aliases[alias]
        policy = policy_cls(**parameters, lr_schedule=policy_cls._dummy_schedule)
    except (TypeError, ValueError, KeyError, RuntimeError, MemoryError, AssertionError, AttributeError) as exc:
        # RuntimeError: torch's (a layer too big); AssertionError/AttributeError: SB3's checks of a
        # feature extractor that does not fit the space (NatureCNN on a vector)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyFormatError(f"{where}: cannot rebuild the {algo} policy ({first})") from None
    return policy


def load_policy(folder: str | Path) -> LoadedPolicy:
    """Load a policy folder written by `save_policy` (no code in it can run)."""
    folder = Path(folder)
    document = _read_document(folder / POLICY_JSON, POLICY_FORMAT)
    where = str(folder / POLICY_JSON)
    policy = build_policy(document, where)
    state = _load_weights(folder / POLICY_WEIGHTS, "policy weights")
    try:
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise PolicyFormatError(f"{folder / POLICY_WEIGHTS} does not fit {where} ({first})") from None
    policy.set_training_mode(False)
    normalizer = None
    if (folder / NORMALIZER_JSON).exists():
        stats = _read_document(folder / NORMALIZER_JSON, NORMALIZER_FORMAT)
        try:
            normalizer = frozen_normalizer(stats, policy.observation_space, policy.action_space,
                                           str(folder / NORMALIZER_JSON))
        except (TypeError, ValueError, KeyError) as exc:
            raise PolicyFormatError(f"{folder / NORMALIZER_JSON}: {exc}") from None
    env_kwargs = document.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise PolicyFormatError(f"{where}: env_kwargs must be a dict")
    return LoadedPolicy(document["algo"], policy, normalizer, document.get("env_id", "ODV-ZPathILC-v0"),
                        env_kwargs, folder)
