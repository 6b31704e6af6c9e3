"""Hyperparameters in rl-baselines3-zoo's YAML format (read, split into the policy, the algorithm's
arguments and VecNormalize's, and checked against the algorithm), and the algorithms `odv-ilc train` knows.

`baselines/hyperparams/<algo>.yml` is keyed by env id: `n_envs`, `n_timesteps`, `policy`,
`normalize`, `policy_kwargs` as a Python expression string, everything else passed to the
algorithm, so the zoo's own `train` can read the same files.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path
from typing import Any

import yaml

__all__ = ["HYPERPARAMS_DIR", "ZOO_KEYS", "algorithm_names", "algorithms", "check_algo_kwargs", "load_hyperparams",
           "registered_id", "split_hyperparams"]

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "policy_kwargs", "env_wrapper", "frame_stack",
            "callback", "normalize_kwargs")


_ALGORITHMS = {"stable_baselines3": ("PPO", "SAC", "A2C", "TD3", "DDPG"), "sb3_contrib": ("TQC", "TRPO", "ARS")}


def registered_id(env_id: str) -> str:
    """``env_id`` as Gymnasium's registry (and the zoo's YAML) names it: ``"module:ID"``, which
    ``gymnasium.make`` takes as "import module, then make ID", is ID."""
    return env_id.rpartition(":")[2]


def algorithm_names() -> list[str]:
    """The names `algorithms()` has, without importing torch (sb3-contrib's when it is installed)."""
    import importlib.util

    return [name.lower() for package, names in _ALGORITHMS.items() if importlib.util.find_spec(package)
            for name in names]


def algorithms() -> dict[str, type]:
    """The algorithms `train` knows: stable-baselines3's, plus sb3-contrib's when it is installed."""
    import importlib

    algos: dict[str, type] = {}
    for package, names in _ALGORITHMS.items():
        try:
            module = importlib.import_module(package)
        except ImportError:
            continue
        algos.update({name.lower(): getattr(module, name) for name in names})
    return algos


def load_hyperparams(algo: str, env_id: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The zoo-format entry for `env_id` in `<algo>.yml` (or the file given)."""
    file = Path(path) if path else HYPERPARAMS_DIR / f"{algo}.yml"
    if not file.is_file():
        raise FileNotFoundError(2, f"no hyperparameter file {file} (expected zoo-format YAML keyed by env id)",
                                str(file))
    try:
        entries = yaml.safe_load(file.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{file} is not valid YAML ({' '.join(str(exc).split())})") from None
    key = registered_id(env_id)
    if not isinstance(entries, dict) or not isinstance(entries.get(key), dict):
        known = sorted(entries) if isinstance(entries, dict) else []
        raise ValueError(f"{file} has no entry for {key!r}; it has {known}")
    return dict(entries[key])


def _python_literal(text: Any, what: str) -> Any:
    """The zoo writes dicts such as policy_kwargs as Python expressions; evaluate them safely."""
    if not isinstance(text, str):
        return text
    try:
        tree = ast.parse(text, mode="eval")
        if isinstance(tree.body, ast.Call) and getattr(tree.body.func, "id", None) == "dict" and not tree.body.args:
            return {kw.arg: ast.literal_eval(kw.value) for kw in tree.body.keywords}
        return ast.literal_eval(tree.body)
    except (SyntaxError, ValueError, TypeError) as exc:
        reason = "not Python" if isinstance(exc, SyntaxError) else "a name or call in it (no code is evaluated)"
        raise ValueError(f"{what} must be a literal or dict(...) of literals, got {text!r}: {reason}") from None


def split_hyperparams(hyperparams: dict[str, Any]) -> tuple[str, dict[str, Any], dict[str, Any] | None]:
    """Split a zoo entry into (policy, algorithm kwargs, VecNormalize kwargs or None)."""
    policy = hyperparams.get("policy", "MlpPolicy")
    normalize = _python_literal(hyperparams.get("normalize", False), "normalize")
    if normalize is True:
        normalize = {}
    kwargs = {k: v for k, v in hyperparams.items() if k not in ZOO_KEYS}
    if "policy_kwargs" in hyperparams:
        kwargs["policy_kwargs"] = _python_literal(hyperparams["policy_kwargs"], "policy_kwargs")
    for key in ("learning_rate", "buffer_size", "learning_starts", "batch_size", "n_steps"):
        if isinstance(kwargs.get(key), str):
            kwargs[key] = float(kwargs[key])
    for key in ("buffer_size", "learning_starts", "batch_size", "n_steps", "n_epochs", "train_freq", "gradient_steps"):
        if isinstance(kwargs.get(key), float):
            kwargs[key] = int(kwargs[key])
    return policy, kwargs, (normalize or None) if normalize is not False else None


def check_algo_kwargs(algo_cls: type, kwargs: dict[str, Any], source: str | os.PathLike | None = None) -> None:
    """ValueError naming the hyperparameters the algorithm does not take (and where they came from)."""
    import inspect

    known = set(inspect.signature(algo_cls.__init__).parameters) - {"self", "policy", "env"}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        where = f" (hyperparameters from {source})" if source else ""
        raise ValueError(f"{algo_cls.__name__} takes no hyperparameter {', '.join(unknown)}{where}: the zoo's keys "
                         f"are {', '.join(ZOO_KEYS)}, the rest go to {algo_cls.__name__}")
