"""The sweep file's schema: `SweepConfig` and `Evaluation`, their validation, and `load_config`.

A sweep is a YAML file (shipped examples in `baselines/sweeps/`) of kind ``matrix`` (tuners x
training seeds) or ``search`` (a hyperparameter search of one algo); `baselines.sweep` runs it on
Ray Tune. Loading and checking a file needs neither Ray nor torch (nor imports them).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from . import benchmark
from .evaluate import ENV_ID, ITERATIONS

__all__ = ["DOMAINS", "Evaluation", "INSTALL_HINT", "LOCAL_ONLY_KEYS", "RULE_TUNERS", "RayMissing", "SEARCH_METRIC",
           "SEARCH_MODE", "SPLITS", "SWEEPS_DIR", "SweepConfig", "SweepError", "load_config", "require_ray"]

SWEEPS_DIR = Path(__file__).parent / "sweeps"
INSTALL_HINT = ('Ray is an optional extra: pip install ".[ray]" (in the repository root), '
                'or pip install "ray[tune]" optuna')
RULE_TUNERS = ("pi-only", "pi-ff") + benchmark.RULES
"""The rule-based rows of the benchmark, in its order."""
SPLITS = ("test", "paper", "train", "validation")
DOMAINS = ("uniform", "loguniform", "choice", "randint", "lograndint")
SEARCH_METRIC, SEARCH_MODE = "auc", "min"
LOCAL_ONLY_KEYS = ("num_cpus", "resources", "max_failures")
"""Settings a resumed sweep may change (they describe the machines, not the experiment)."""


class SweepError(ValueError):
    """A sweep file or output folder that cannot be run as asked."""


class RayMissing(ImportError):
    """Ray (or Optuna, for a search) is not installed."""


def require_ray(search: bool = False) -> None:
    """Import Ray Tune (and Optuna for a search) or raise `RayMissing` saying how to install them."""
    try:
        import ray  # noqa: F401
        import ray.tune  # noqa: F401

        if search:
            import optuna  # noqa: F401
    except ImportError as exc:
        raise RayMissing(f"{INSTALL_HINT} ({exc})") from exc


# ------------------------------------------------------------------------------------------ the file


@dataclass
class Evaluation:
    """How trials are evaluated: finally as the benchmark does, periodically for Tune's reports."""

    splits: dict[str, int] = field(default_factory=lambda: {"test": 20, "paper": 5})
    """Episodes per split of the final evaluation (the benchmark's defaults: 20 test scenarios, 5 paper)."""
    iterations: int = ITERATIONS
    seed: int = 1000
    """Episode e uses reset(seed=seed + e), as in the benchmark (disjoint from training's seeds)."""
    every: int = 2000
    """Report to Tune every this many environment steps of training."""
    episodes: int = 5
    """Episodes of each periodic evaluation (scenarios 0..episodes-1 of `periodic_split`)."""
    periodic_split: str = "validation"
    """The split of the evaluations while a trial trains: never `test`, which training seals
    (benchmark protocol v2, ``odv_env.splits.sealed``)."""
    split: str = "test"
    """The split of the reported metric (the search's objective)."""


@dataclass
class SweepConfig:
    """A sweep file. `matrix` uses algos, seeds, rules; `search` uses algo, seed, space, num_samples."""

    kind: str
    name: str
    env_id: str = ENV_ID
    algos: list[str] = field(default_factory=lambda: ["ppo", "sac"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    rules: list[str] = field(default_factory=lambda: list(RULE_TUNERS))
    algo: str = "ppo"
    seed: int = 0
    space: dict[str, dict[str, list[Any]]] = field(default_factory=dict)
    num_samples: int = 8
    search_seed: int = 0
    hyperparams: dict[str, Any] = field(default_factory=dict)
    """Overrides of the zoo YAML: per algo ({ppo: {n_steps: 64}}) in a matrix, flat in a search."""
    total_timesteps: int | None = None
    """Training steps per trial (default: the zoo YAML's n_timesteps)."""
    n_envs: int | None = None
    """Envs per trial, stepped in-process (default: the zoo YAML's n_envs, so PPO's rollouts match `train`)."""
    checkpoint_freq: int = 2000
    evaluation: Evaluation = field(default_factory=Evaluation)
    resources: dict[str, float] = field(default_factory=lambda: {"cpu": 1})
    num_cpus: int | None = None
    """CPUs of the local Ray instance (default: all of this machine's); ignored with an address."""
    max_concurrent_trials: int | None = None
    max_failures: int = 2
    """Times Tune reruns a trial that failed (a lost node, a killed worker) before it counts as an
    error; a rerun training trial continues from its run's newest checkpoint."""

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str | None = None) -> "SweepConfig":
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SweepError(f"unknown sweep keys {unknown}; known: {sorted(known)}")
        if "name" not in data and name:
            data["name"] = name
        evaluation = data.pop("evaluation", None) or {}
        if not isinstance(evaluation, (dict, Evaluation)):
            raise SweepError(f"evaluation must be a mapping of {[f.name for f in fields(Evaluation)]}, got {evaluation!r}")
        if isinstance(evaluation, dict):
            unknown = sorted(set(evaluation) - {f.name for f in fields(Evaluation)})
            if unknown:
                raise SweepError(f"unknown evaluation keys {unknown}")
            evaluation = Evaluation(**evaluation)
        if "kind" not in data or "name" not in data:
            raise SweepError("a sweep needs a `kind` (matrix or search) and a `name`")
        for key, kinds, what in (("algos", list, "a list of algorithm names"), ("seeds", list, "a list of seeds"),
                                 ("rules", list, "a list of rule tuners"), ("space", dict, "a mapping of ranges"),
                                 ("hyperparams", dict, "a mapping of overrides"), ("resources", dict, "a mapping"),
                                 ("name", str, "a string"), ("kind", str, "a string"), ("algo", str, "a string")):
            if key in data and not isinstance(data[key], kinds):
                raise SweepError(f"{key} must be {what}, got {data[key]!r}")
        return cls(**data, evaluation=evaluation).validate()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def validate(self) -> "SweepConfig":
        if self.kind not in ("matrix", "search"):
            raise SweepError(f"kind must be 'matrix' or 'search', got {self.kind!r}")
        ev = self.evaluation
        if not ev.splits or set(ev.splits) - set(SPLITS):
            raise SweepError(f"evaluation.splits must name some of {SPLITS}, got {ev.splits}")
        if ev.periodic_split not in SPLITS or ev.periodic_split == "test":
            raise SweepError(f"evaluation.periodic_split must be one of {SPLITS} other than test (training seals it), "
                             f"got {ev.periodic_split!r}")
        if ev.split not in ev.splits:
            raise SweepError(f"evaluation.split {ev.split!r} must be one of evaluation.splits {sorted(ev.splits)}")
        for what, value in (("evaluation.iterations", ev.iterations), ("evaluation.every", ev.every),
                            ("evaluation.episodes", ev.episodes), ("checkpoint_freq", self.checkpoint_freq),
                            ("num_samples", self.num_samples),
                            *((f"evaluation.splits.{s}", n) for s, n in ev.splits.items())):
            _whole(what, value, 1)
        for what, value in (("total_timesteps", self.total_timesteps), ("n_envs", self.n_envs),
                            ("num_cpus", self.num_cpus), ("max_concurrent_trials", self.max_concurrent_trials)):
            if value is not None:
                _whole(what, value, 1, " or absent")
        for what, value in (("max_failures", self.max_failures), ("seed", self.seed), ("search_seed", self.search_seed),
                            ("evaluation.seed", ev.seed), *((f"seeds[{i}]", v) for i, v in enumerate(self.seeds))):
            _whole(what, value, 0)
        if not (isinstance(self.resources, dict) and self.resources) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0
                for v in self.resources.values()):
            raise SweepError(f"resources must map resource names to finite amounts >= 0, got {self.resources}")
        from .zoo import algorithm_names

        known = sorted(algorithm_names())
        for what, algo in (("algo", self.algo), *((f"algos[{i}]", a) for i, a in enumerate(self.algos))):
            if algo not in known:
                raise SweepError(f"{what} must be one of {known}, got {algo!r}")
        if self.env_id != ENV_ID:
            raise SweepError(f"env_id must be {ENV_ID} (a sweep's trials are evaluated on it, by "
                             f"baselines.evaluate; the track env's tuners by `odv-ilc benchmark`), got {self.env_id!r}")
        if self.kind == "matrix":
            unknown = sorted(set(self.rules) - set(RULE_TUNERS))
            if unknown:
                raise SweepError(f"unknown rules {unknown}; choose from {list(RULE_TUNERS)}")
            if not self.rules and not (self.algos and self.seeds):
                raise SweepError("a matrix needs rules, or algos and seeds")
            if len(set(self.seeds)) != len(self.seeds):
                raise SweepError(f"seeds must be distinct ints, got {self.seeds}")
            extra = sorted(set(self.hyperparams) - set(self.algos))
            if extra:
                raise SweepError(f"a matrix's hyperparams are keyed by algo; {extra} is not in algos {self.algos}")
        else:
            if not self.space:
                raise SweepError("a search needs a `space` of hyperparameter ranges")
            for key, domain in self.space.items():
                _check_domain(key, domain)
        return self


    def check_hyperparams(self) -> "SweepConfig":
        """SweepError naming a hyperparameter an algorithm of the sweep does not take (from the zoo
        YAML, the overrides or the search's `space`): `run_sweep` calls this before Ray starts, so a
        misspelled name fails there, not in every trial. Imports stable-baselines3 (`validate` does not)."""
        from .zoo import ZOO_KEYS, algorithms, check_algo_kwargs, load_hyperparams, split_hyperparams

        trained = (self.algos if self.seeds else []) if self.kind == "matrix" else [self.algo]
        for algo in trained:
            overrides = self.hyperparams.get(algo, {}) if self.kind == "matrix" else self.hyperparams
            searched = {key: None for key in self.space if key not in ZOO_KEYS} if self.kind == "search" else {}
            try:
                _, kwargs, _ = split_hyperparams({**load_hyperparams(algo, self.env_id), **overrides})
                check_algo_kwargs(algorithms()[algo], {**kwargs, **searched},
                                  f"sweep {self.name!r}: the zoo YAML, `hyperparams`{' and `space`' * bool(searched)}")
            except (OSError, ValueError) as exc:
                raise SweepError(str(exc)) from None
        return self


def _check_domain(key: str, domain: Any) -> None:
    if not (isinstance(domain, dict) and len(domain) == 1 and next(iter(domain)) in DOMAINS):
        raise SweepError(f"space.{key} must be one of {{{', '.join(f'{d}: [...]' for d in DOMAINS)}}}, got {domain!r}")
    (kind, args), = domain.items()
    if not isinstance(args, list) or not args or (kind != "choice" and len(args) != 2):
        raise SweepError(f"space.{key}.{kind} takes a list ({'of options' if kind == 'choice' else '[low, high]'}), "
                         f"got {args!r}")
    if kind == "choice":
        return
    integer = kind in ("randint", "lograndint")
    if not integer:  # YAML reads 1e-5 (no dot) as a string; the sweep reads it as a number too
        args = [_number(v) if isinstance(v, str) else v for v in args]
    ok = all(not isinstance(v, bool) and isinstance(v, int if integer else (int, float)) and math.isfinite(v)
             for v in args)
    if not (ok and args[0] < args[1] and (not kind.startswith("log") or args[0] > 0)):
        what = "ints" if integer else "finite numbers"
        raise SweepError(f"space.{key}.{kind} takes [low, high], {what} with low < high"
                         f"{' and low > 0' if kind.startswith('log') else ''}, got {args!r}")


def _number(text: str) -> float | str:
    try:
        return float(text)
    except ValueError:
        return text


def _whole(what: str, value: Any, low: int, alternative: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SweepError(f"{what} must be an int >= {low}{alternative}, got {value!r}")


def load_config(path_or_name: str | os.PathLike) -> SweepConfig:
    """A sweep file by path, or a shipped one by name (`matrix`, `ppo_search`, ...)."""
    path = Path(path_or_name)
    if not path.exists() and (SWEEPS_DIR / f"{path_or_name}.yml").exists():
        path = SWEEPS_DIR / f"{path_or_name}.yml"
    if not path.exists():
        shipped = sorted(p.stem for p in SWEEPS_DIR.glob("*.yml"))
        raise SweepError(f"no sweep file {path_or_name} (shipped: {shipped})")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not a readable YAML sweep file ({' '.join(str(exc).split())})") from None
    if data is not None and not isinstance(data, dict):
        raise SweepError(f"{path}: a sweep file is a mapping of keys (kind, name, ...), got a {type(data).__name__}")
    try:
        return SweepConfig.from_dict(data, name=path.stem)
    except SweepError as exc:
        raise SweepError(f"{path}: {exc}") from None
