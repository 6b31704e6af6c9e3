"""Evaluating tuners: episodes of `ODV-ZPathILC-v0`, their learning-curve metrics, the best constant.

Episode e of an evaluation on split S plays scenario e (for `paper`: the one scenario) with
`env.reset(seed=seed + e)`, so every tuner meets the same scenarios and the same sensor noise.
Metrics of one episode, on the per-axis σ relative to iteration 0, averaged over the three axes (so
a scenario's scale drops out), scored by `ilc.learning_curve_metrics` (the one definition):
  final_sigma        mean_axes σ_K / σ_0 after K iterations (1 = no better than feedback alone)
  auc                the mean of that ratio over iterations 1..K (the area under the learning curve)
  iterations_to_half the first iteration where it is <= 0.5 (NaN if never)
  diverged           the environment terminated the episode (its σ is then σ_max from there on)
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import math
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

import ilc
import odv_env  # noqa: F401  (registers the environment ids)

from odv_env.envs.zpath_ilc import UPDATES

from .io import read_json, write_json
from .parallel import check_stopped, map_ordered, progress
from .policy_io import check_trained_on
from .tuners import ScheduleTuner, Tuner, make_schedule_tuner

ENV_ID = "ODV-ZPathILC-v0"
ITERATIONS = 10
BEST_CONSTANT_GRID = {"gamma": (0.25, 0.4, 0.55, 0.7, 0.85, 1.0, 1.2), "t_l": (0.145, 0.295, 0.445, 0.745)}
"""Grid of the `best-constant` search: γ, and T_L in s (filtfilt N = 30, 60, 90, 150), advance 40."""


@dataclass
class Episode:
    """One tuner's run on one scenario: σ per iteration (x m, y m, θ deg) and the settings chosen."""

    tuner: str
    split: str
    scenario: int
    seed: int
    sigma: list[list[float]]
    settings: list[dict[str, Any]] = field(default_factory=list)
    diverged: bool = False
    reason: str = ""
    total_reward: float = 0.0

    def ratio_curve(self, iterations: int) -> np.ndarray:
        """mean_axes σ_i/σ_0 for i = 0..K, padded as `ilc.normalised_curve` pads a stopped run (a
        diverged episode ends on σ_max, so it stays there)."""
        s = np.asarray(self.sigma, dtype=float)
        return ilc.normalised_curve(np.mean(s / s[0], axis=1), iterations)

    def metrics(self, iterations: int) -> dict[str, float]:
        m = ilc.learning_curve_metrics(self.ratio_curve(iterations), iterations=iterations, diverged=self.diverged)
        return {"final_sigma": float(m.final_normalised), "auc": float(m.auc),
                "iterations_to_half": float(m.iterations_to_half), "diverged": float(self.diverged)}


def _sigma_row(info: dict[str, Any]) -> list[float]:
    return [float(v) for v in info["sigma"].values()]  # the env's axes in its order (x, y, theta_deg here)


EnvFactory = Callable[..., gym.Env]
"""Makes a trial-to-trial environment from keyword arguments (``iterations`` and a tuner's env kwargs)."""


def env_factory(spec: str) -> EnvFactory:
    """The trial-to-trial environment a spec names, as a factory of keyword arguments.

    ``spec`` is a registered Gymnasium id (``gymnasium.make(spec, **kwargs)``), ``module:callable``
    (imported; the current directory is searched too) or ``path/to/file.py:callable``. The callable
    takes the same keyword arguments as ``ODV-ZPathILC-v0`` (``odv_env.wrappers.TrialToTrial`` does)
    and returns the environment; it decides its own scenarios, ``reset(seed=...)`` its noise.
    What goes wrong in the user's code (its import, the call, what it returns) is a ValueError
    naming the spec.
    """
    if ":" not in spec:
        if spec not in gym.registry:
            raise ValueError(f"--env {spec!r}: not a registered Gymnasium id, nor MODULE:FACTORY or FILE.py:FACTORY")
        return _checked(spec, lambda **kwargs: gym.make(spec, **kwargs))
    module_name, _, attr = spec.rpartition(":")
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise FileNotFoundError(2, f"--env {spec!r}: no file {path}", str(path))
    elif os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = _import(module_name)
    except Exception as exc:  # a syntax error, or anything its top level raises
        raise ValueError(f"--env {spec!r}: cannot import {module_name!r} ({type(exc).__name__}: {exc})") from exc
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ValueError(f"--env {spec!r}: {module_name} has no callable {attr!r}")
    return _checked(spec, factory)


def _import(module_name: str) -> Any:
    """A module by name, or from a file (``.py``)."""
    if not module_name.endswith(".py"):
        return importlib.import_module(module_name)
    path = Path(module_name)
    module_spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


def _checked(spec: str, make: Callable[..., Any]) -> EnvFactory:
    """`make`, where raising or returning no environment is a ValueError naming `spec`."""
    def factory(**kwargs: Any) -> gym.Env:
        try:
            env = make(**kwargs)
        except Exception as exc:
            raise ValueError(f"--env {spec!r}: making the environment raised {type(exc).__name__}: {exc}") from exc
        if not all(callable(getattr(env, name, None)) for name in ("reset", "step", "close")):
            raise ValueError(f"--env {spec!r}: the factory returned {type(env).__name__}, not an environment "
                             "(with reset, step and close)")
        return env

    return factory


def _make_env(split: str, scenario: int, iterations: int, kwargs: dict[str, Any],
              factory: EnvFactory | None) -> gym.Env:
    if factory is not None:  # another plant: it draws its own scenarios
        return factory(iterations=iterations, **kwargs)
    return gym.make(ENV_ID, split=split, scenario=scenario if split != "paper" else None, iterations=iterations,
                    **kwargs)


def check_trained_here(tuner: Tuner, factory: EnvFactory | None) -> None:
    """ValueError for a learned tuner trained on another environment than the one its episodes
    would run on (``ENV_ID``; another plant, ``factory``, is the caller's to vouch for)."""
    if factory is None:
        check_trained_on(tuner.name, getattr(tuner, "env_id", ENV_ID), ENV_ID,
                         ": evaluate it on its tracks (`odv-ilc benchmark --policies FOLDER`)")


def run_episode(tuner: Tuner, split: str, scenario: int, seed: int, iterations: int = ITERATIONS,
                env_kwargs: dict[str, Any] | None = None, factory: EnvFactory | None = None) -> Episode:
    """Play one episode of the trial-to-trial environment with `tuner` choosing every update
    (`ODV-ZPathILC-v0` on scenario `scenario` of `split`, or the environment `factory` makes)."""
    check_trained_here(tuner, factory)
    kwargs = {**tuner.env_kwargs, **(env_kwargs or {})}
    env = _make_env(split, scenario, iterations, kwargs, factory)
    try:
        observation, info = env.reset(seed=seed)
        tuner.reset()
        episode = Episode(tuner.name, split, scenario, seed, [_sigma_row(info)])
        done = False
        while not done:
            check_stopped()  # a job of a map that has stopped (a failure elsewhere, Ctrl-C) ends here
            action = tuner.act(observation, env)
            observation, reward, terminated, truncated, info = env.step(action)
            episode.sigma.append(_sigma_row(info))
            episode.settings.append(info["settings"])
            episode.total_reward += float(reward)
            done = terminated or truncated
        episode.diverged, episode.reason = bool(info["diverged"]), info["reason"]
        return episode
    finally:
        env.close()


def scenario_indices(split: str, episodes: int) -> list[int]:
    return [0] * episodes if split == "paper" else list(range(episodes))


def evaluate(tuner: Tuner, split: str, episodes: int, seed: int = 0, iterations: int = ITERATIONS,
             factory: EnvFactory | None = None, workers: int | None = None,
             on_episode: Callable[[], Any] | None = None) -> list[Episode]:
    """`episodes` episodes: scenario e of the split (the paper split repeats its one scenario with
    fresh noise), noise from reset(seed=seed + e). With `factory`, episode e is that environment's
    reset(seed=seed + e) (`split` is then only a label).

    The episodes of a rule run on `workers` threads (None: every core; `baselines.parallel`): each
    has its own environment and seed, and a rule keeps no state (it reads the env's history), so
    they are those of a sequential run. A learned tuner's run one after another: a policy called
    from several threads at once gave actions that differed in the last float32 digit from run to
    run (torch's kernels), which the closed loop amplifies to the third digit of the table.
    `on_episode` is called as each one finishes (a progress bar)."""
    if not isinstance(tuner, ScheduleTuner):
        workers = 1
    jobs = list(enumerate(scenario_indices(split, episodes)))
    return map_ordered(lambda job: run_episode(tuner, split, job[1], seed + job[0], iterations, factory=factory),
                       jobs, workers, on_episode)


def summarise(episodes: Sequence[Episode], iterations: int = ITERATIONS) -> dict[str, Any]:
    """Mean and 95 % t-interval of each metric over the episodes (NaNs left out of iterations_to_half)."""
    table = {key: np.array([e.metrics(iterations)[key] for e in episodes]) for key in
             ("final_sigma", "auc", "iterations_to_half", "diverged")}
    out: dict[str, Any] = {}
    for key, values in table.items():
        if key == "diverged":
            out["diverged_share"] = float(np.mean(values))
            continue
        finite = values[np.isfinite(values)]
        mean, ci = ilc.mean_ci(finite) if finite.size else (math.nan, (math.nan, math.nan))
        out[key] = {"mean": float(mean), "ci95": [float(ci[0]), float(ci[1])], "n": int(finite.size)}
        if key == "iterations_to_half":
            out[key]["never_share"] = float(np.mean(~np.isfinite(values)))
    return out


def code_fingerprint() -> str:
    """A hash of the `odv_env` and `ilc` sources: what every simulated episode depends on."""
    import hashlib

    digest = hashlib.sha256()
    for package in (odv_env, ilc):
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def best_constant(episodes: int = 8, seed: int = 0, iterations: int = ITERATIONS,
                  grid: dict[str, Sequence[float]] | None = None, cache: str | Path | None = None,
                  write_to: str | Path | None = None, factory: EnvFactory | None = None,
                  workers: int | None = None, on_episode: Callable[[], Any] | None = None,
                  show_progress: bool = False) -> dict[str, Any]:
    """Grid search of a constant (γ, T_L) on the `train` split, scored by the mean AUC.

    Uses train scenarios 0..episodes-1 (never `test`). With `cache`, a previous result for the same
    grid, episodes, seed and K is read from there instead of recomputed (the repository ships one,
    `baselines/policies/best_constant.json`); the result is written to `write_to` if given.
    `on_episode` is called as each episode finishes; `show_progress`: a bar of them on stderr.
    """
    grid = grid or BEST_CONSTANT_GRID
    # the update the environment learns with, and the code of the model and the ILC, are part of the
    # key: a search on another update, vehicle model or learning law is stale
    key = {"grid": {k: list(v) for k, v in grid.items()}, "episodes": episodes, "seed": seed, "iterations": iterations,
           "update": UPDATES[0], "code": code_fingerprint()}
    if factory is not None:
        cache = None  # the shipped cache is the vehicle's; another plant is searched afresh
    if cache is not None and Path(cache).exists():
        cached = read_json(cache, "best-constant cache")
        if isinstance(cached, dict) and cached.get("key") == key:
            if write_to is not None:
                write_json(write_to, cached)
            return cached
    scores = []
    pairs = list(itertools.product(grid["gamma"], grid["t_l"]))
    with progress(len(pairs) * episodes, "best constant: episodes", show_progress) as bar:
        def done() -> None:
            bar.update(1)
            if on_episode is not None:
                on_episode()

        for gamma, t_l in pairs:
            tuner = make_schedule_tuner(f"constant:{gamma},{t_l}")
            summary = summarise(evaluate(tuner, "train", episodes, seed, iterations, factory, workers, done),
                                iterations)
            scores.append({"gamma": gamma, "t_l": t_l, "auc": summary["auc"]["mean"],
                           "final_sigma": summary["final_sigma"]["mean"], "diverged_share": summary["diverged_share"]})
    # Divergence disqualifies; among the rest the lowest AUC wins.
    best = min(scores, key=lambda s: (s["diverged_share"] > 0, s["auc"]))
    result = {"key": key, "best": {"gamma": best["gamma"], "t_l": best["t_l"]}, "scores": scores}
    if write_to is not None:
        write_json(write_to, result)
    return result


def episodes_to_json(episodes: Sequence[Episode]) -> list[dict[str, Any]]:
    return [asdict(e) for e in episodes]
