"""Tuning the rule families per track (protocol v2): differential evolution on `train`, the pick on `validation`.

For each track and family (``baselines.rules.FAMILIES``): ``scipy.optimize.differential_evolution``
minimises the mean final-σ score over ``TRAIN_SCENARIOS`` fixed `train` episodes (common random
numbers: every candidate meets the same scenarios and noise) with a fixed evaluation budget
(``TRACK_BUDGET`` train episodes per family and track: 360 on short, 180 on long and shift, about
the learned tuner's training budget or more); the ``FINALISTS`` best distinct candidates are then scored on
``VALIDATION_SCENARIOS`` `validation` episodes and the best there is the family's tuned rule.
`stress` has no training scenarios of its own (it lies beyond every training range by design), so
its rules are short's (same K). ``norm-optimal`` is ~30x dearer per episode: a 1-D search of
``NORM_OPTIMAL_BUDGET`` episodes on short, its weight used on every track (a reference, not a
contender at an equal budget).

The result is cached in ``baselines/policies/tuned_rules.json``, keyed by
``baselines.evaluate.code_fingerprint()`` (the simulator's and the ILC's sources) and the search
settings. A stale cache is not silently re-tuned by the benchmark (that takes tens of minutes): the
benchmark warns, uses the cached constants and marks its rows ``rules_stale``;
``odv-ilc tune-rules`` regenerates it. The search runs with `test` sealed.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from odv_env.splits import sealed
from odv_env.tracks import TRACKS

from .episodes import run_track
from .io import check_writable, read_json, write_json
from .parallel import progress
from .rules import FAMILIES

CACHE = Path(__file__).parent / "policies" / "tuned_rules.json"
TUNED_TRACKS = ("short", "long", "shift")
TRAIN_SCENARIOS = 6
TRAIN_SEED = 20_000
BUDGET_EPISODES = 360
TRACK_BUDGET = {"short": 360, "long": 180, "shift": 180}
"""Train episodes per family and track: the dear tracks get half (in steps the rules still get more
than the learned tuner: 3 600 + 9 000 + 3 600 per family against 12 000 training steps)."""
VALIDATION_SCENARIOS = 12
VALIDATION_SEED = 60_000
FINALISTS = 3
NORM_OPTIMAL_BUDGET = 24
DE_SEED = 12


def search_key() -> dict[str, Any]:
    from .evaluate import code_fingerprint

    return {"code": code_fingerprint(), "budget": BUDGET_EPISODES, "train_scenarios": TRAIN_SCENARIOS,
            "validation_scenarios": VALIDATION_SCENARIOS, "finalists": FINALISTS, "tracks": list(TUNED_TRACKS),
            "track_budget": TRACK_BUDGET,
            "families": {name: [list(b) for b in f.bounds] for name, f in FAMILIES.items()}}


def _score(family: str, x: np.ndarray, track: str, split: str, n: int, seed: int) -> float:
    tuner = FAMILIES[family].make(x)
    episodes = run_track(tuner, track, split, range(n), seed)
    return float(np.mean([e.final for e in episodes]))


def tune_family(family: str, track: str, budget: int = BUDGET_EPISODES, train_scenarios: int = TRAIN_SCENARIOS,
                validation_scenarios: int = VALIDATION_SCENARIOS, log: Callable[[str], Any] | None = None
                ) -> dict[str, Any]:
    """Differential evolution of one family on one track (train), the pick on validation."""
    from scipy.optimize import differential_evolution

    f = FAMILIES[family]
    dim = len(f.bounds)
    evaluations = max(budget // train_scenarios, 2 * dim + 2)
    popsize = max(2, math.ceil(10 / dim))  # population = popsize * dim
    maxiter = max(evaluations // (popsize * dim) - 1, 1)
    seen: list[tuple[float, tuple[float, ...]]] = []

    def objective(x: np.ndarray) -> float:
        value = _score(family, x, track, "train", train_scenarios, TRAIN_SEED)
        seen.append((value, tuple(float(v) for v in x)))
        return value

    start = time.perf_counter()
    integrality = list(f.integer) if f.integer else None
    differential_evolution(objective, f.bounds, maxiter=maxiter, popsize=popsize, seed=DE_SEED, polish=False,
                           init="sobol" if (popsize * dim) & (popsize * dim - 1) == 0 else "latinhypercube",
                           tol=0.0, integrality=integrality, updating="immediate")
    finalists: list[tuple[float, tuple[float, ...]]] = []
    for value, x in sorted(seen):
        if all(np.linalg.norm(np.subtract(x, y)) > 1e-6 for _, y in finalists):
            finalists.append((value, x))
        if len(finalists) == FINALISTS:
            break
    picked: list[dict[str, Any]] = []
    for train_value, x in finalists:
        valid = _score(family, np.array(x), track, "validation", validation_scenarios, VALIDATION_SEED)
        picked.append({"x": list(x), "train_score": train_value, "validation_score": valid})
    best = min(picked, key=lambda p: float(p["validation_score"]))
    edges = on_bound(family, best["x"])
    result = {"family": family, "track": track, "params": f.params(best["x"]), "x": best["x"],
              "train_score": best["train_score"], "validation_score": best["validation_score"],
              "finalists": picked, "train_episodes": len(seen) * train_scenarios,
              "validation_episodes": len(picked) * validation_scenarios, "on_bound": edges,
              "wall_time_s": time.perf_counter() - start}
    if log:
        log(f"tune-rules: {track}/{family}: {result['params']} validation {best['validation_score']:.4f} "
            f"({result['train_episodes']} train episodes, {result['wall_time_s']:.0f} s)"
            + (f"; on the search bound: {edges}" if edges else ""))
    return result


def tune_norm_optimal(log: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """log10 weight on a 1-D grid over ``NORM_OPTIMAL_BUDGET`` train episodes of short, pick on validation."""
    start = time.perf_counter()
    lo, hi = FAMILIES["norm-optimal"].bounds[0]
    grid = np.linspace(lo, hi, 6)
    n = max(NORM_OPTIMAL_BUDGET // len(grid), 1)
    scores = [(_score("norm-optimal", np.array([g]), "short", "train", n, TRAIN_SEED), float(g)) for g in grid]
    finalists = sorted(scores)[:2]
    picked: list[dict[str, Any]] = [
        {"x": [g], "train_score": v,
         "validation_score": _score("norm-optimal", np.array([g]), "short", "validation", 4, VALIDATION_SEED)}
        for v, g in finalists]
    best = min(picked, key=lambda p: float(p["validation_score"]))
    result = {"family": "norm-optimal", "track": "short", "params": FAMILIES["norm-optimal"].params(best["x"]),
              "x": best["x"], "train_score": best["train_score"], "validation_score": best["validation_score"],
              "finalists": picked, "train_episodes": len(grid) * n, "validation_episodes": 8,
              "on_bound": on_bound("norm-optimal", best["x"]), "grid": [{"x": [g], "train_score": v} for v, g in scores],
              "wall_time_s": time.perf_counter() - start}
    if log:
        log(f"tune-rules: norm-optimal: {result['params']} validation {best['validation_score']:.4f}")
    return result


def tune_rules(tracks: tuple[str, ...] = TUNED_TRACKS, families: tuple[str, ...] | None = None,
               out: Path | None = CACHE, log: Callable[[str], Any] | None = None,
               show_progress: bool = False, overwrite: bool = False) -> dict[str, Any]:
    """Tune every family on every track (test sealed throughout); write the cache after each
    family. Without ``overwrite`` the searches of a cache with the same key are kept (a resumed
    run); with it, all run again (the old file is replaced, not deleted first). ``show_progress``:
    a bar of the (track, family) searches on stderr."""
    families = tuple(FAMILIES) if families is None else tuple(families)
    unknown = [t for t in tracks if t not in TUNED_TRACKS] + [f for f in families if f not in FAMILIES]
    if unknown:
        raise ValueError(f"tune-rules: unknown track or family {unknown} (tracks {list(TUNED_TRACKS)}, "
                         f"families {list(FAMILIES)})")
    if out is not None:  # a folder or an unwritable place is an error before any work
        if Path(out).is_dir():
            raise IsADirectoryError(21, f"--out {out} is a folder: give the JSON file to write", str(out))
        check_writable(Path(out).parent)
    previous = read_json(out, "tuned rules") if out is not None and Path(out).exists() and not overwrite else {}
    if not isinstance(previous, dict):
        raise ValueError(f"{out}: not a tuned-rules cache (a JSON object with key and results)")
    results = dict(previous.get("results", {})) if previous.get("key") == search_key() else {}
    todo = [(track, family) for track in tracks for family in families
            if f"{track}/{family}" not in results and (family != "norm-optimal" or track == "short")]
    with progress(len(todo), "tune-rules: searches", show_progress) as bar, sealed("test"):
        say = (lambda line: bar.write(line, file=sys.stderr)) if log is not None and show_progress else log
        for track, family in todo:
            results[f"{track}/{family}"] = (
                tune_norm_optimal(say) if family == "norm-optimal"
                else tune_family(family, track, budget=TRACK_BUDGET.get(track, BUDGET_EPISODES), log=say))
            if out is not None:  # after each family: an interrupted run keeps what it tuned
                write_json(out, {"key": search_key(), "results": results})
            bar.update(1)
    return {"key": search_key(), "results": results}


def on_bound(family: str, x: list[float], share: float = 0.02) -> list[str]:
    """The parameters of a tuned ``x`` within ``share`` of their search range from a bound."""
    f = FAMILIES[family]
    return [f.names[j] for j, (lo, hi) in enumerate(f.bounds)
            if abs(x[j] - lo) <= share * (hi - lo) or abs(x[j] - hi) <= share * (hi - lo)]


def load_tuned(path: Path = CACHE, log: Callable[[str], Any] | None = None) -> tuple[dict[str, Any], bool]:
    """The cached tuned rules and whether they are stale (another code fingerprint or search)."""
    if not Path(path).exists():
        raise FileNotFoundError(2, f"no tuned rules at {path}: run `odv-ilc tune-rules` first", str(path))
    document = read_json(path, "tuned rules")
    stale = document.get("key") != search_key()
    if stale and log:
        log(f"benchmark: WARNING: {path} was tuned on other code or search settings; using its constants anyway "
            "(rows marked rules_stale). `odv-ilc tune-rules --overwrite` re-tunes (about 10 minutes).")
    return document["results"], stale


def tuned_for(results: dict[str, Any], track: str, family: str) -> dict[str, Any]:
    """The tuned entry of `family` for `track` (stress: short's; norm-optimal: its one entry)."""
    source = "short" if track not in TUNED_TRACKS else track
    key = next((k for k in (f"{source}/{family}", f"short/{family}") if k in results), None)
    if key is None:
        raise KeyError(f"the tuned-rule cache has no entry for {source}/{family} (it has {sorted(results)}); "
                       f"`odv-ilc tune-rules` tunes the missing ones")
    return results[key]


TRACK_NAMES = tuple(TRACKS)
