"""Statistics of benchmark v2 (protocol section 5), on score matrices (seeds x scenarios).

A tuner's scores on one track form a matrix of shape (runs, scenarios): one run per training seed
(a rule has one). Every row of every table uses the same estimators, from ``rliable``:

* IQM and mean with stratified bootstrap 95 % intervals (``task_bootstrap=True``: scenarios are
  resampled, and seeds within each), ``REPS`` replications, seeded;
* probability of improvement of X over Y (``rliable.metrics.probability_of_improvement`` on
  1 - score: higher is better there), with a bootstrap interval over scenarios;

and, written here: the paired test (Wilcoxon signed-rank on per-scenario differences, Holm over
the tracks, a practical margin, and equivalence by the two one-sided tests: the 90 % interval of
the mean difference inside ±margin), CVaR(10 %) (the same tail share for every row, however many
episodes it has) and the worst case.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Sequence

import numpy as np

MARGIN = 0.01
"""A score difference within ±this (1 % of the feedback-only σ) is practically none: "equivalent"
when the data show it (the 90 % interval inside), "inconclusive" when they cannot tell."""
REPS = 2000
ALPHA = 0.05
BOOTSTRAP_SEED = 20_240


def _rng(offset: int = 0) -> np.random.RandomState:
    return np.random.RandomState(BOOTSTRAP_SEED + offset)


class seeded_global_numpy:
    """rliable 1.2.0's StratifiedBootstrap draws its indices from numpy's *global* generator (its
    ``random_state`` reaches only arch's base class), so a reproducible interval needs that seeded:
    this seeds it for the block and restores the caller's state afterwards."""

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def __enter__(self) -> None:
        self.state = np.random.get_state()
        np.random.seed(self.seed)

    def __exit__(self, *exc: object) -> None:
        np.random.set_state(self.state)


def iqm(matrix: np.ndarray) -> float:
    from rliable import metrics

    return float(metrics.aggregate_iqm(np.asarray(matrix, dtype=float)))


def interval_estimates(matrices: dict[str, np.ndarray], reps: int = REPS) -> dict[str, dict[str, Any]]:
    """{name: {"iqm": {"value", "ci95"}, "mean": {...}}} with rliable's stratified bootstrap."""
    from rliable import library as rly
    from rliable import metrics

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    out = {}
    for name, matrix in matrices.items():  # each row on its own seeded generator: independent of the others
        with warnings.catch_warnings(), seeded_global_numpy(BOOTSTRAP_SEED):
            warnings.simplefilter("ignore", FutureWarning)  # arch's random_state deprecation, inside rliable
            points, intervals = rly.get_interval_estimates({name: np.asarray(matrix, dtype=float)}, aggregate,
                                                           task_bootstrap=True, reps=reps, random_state=_rng())
        p, ci = points[name], intervals[name]
        out[name] = {key: {"value": float(p[j]), "ci95": [float(ci[0, j]), float(ci[1, j])]}
                     for j, key in enumerate(("iqm", "mean"))}
    return out


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = REPS) -> dict[str, Any]:
    """P(X's score < Y's) averaged over scenarios (lower score is better), with a 95 % interval.

    The point estimate is ``rliable.metrics.probability_of_improvement`` on 1 - score (per scenario
    the Mann-Whitney statistic over the runs, ties counting half, then the mean over scenarios).
    The interval is a percentile bootstrap over scenarios of the per-scenario statistics (rliable's
    own interval for this pair of matrices resamples only the runs within each scenario, which gives
    a point interval when a rule has one run)."""
    from rliable import metrics

    a, b = 1.0 - np.asarray(x, dtype=float), 1.0 - np.asarray(y, dtype=float)
    point = float(metrics.probability_of_improvement(a, b))
    per_task = np.array([np.mean((a[:, None, j] > b[None, :, j]) + 0.5 * (a[:, None, j] == b[None, :, j]))
                         for j in range(a.shape[1])])
    rng = np.random.default_rng(BOOTSTRAP_SEED + 1)
    means = per_task[rng.integers(0, per_task.size, (reps, per_task.size))].mean(axis=1)
    return {"value": point, "ci95": [float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))],
            "per_scenario_mean": float(per_task.mean())}


def cvar(values: Sequence[float], share: float = 0.1) -> float:
    """Mean of the worst ``share`` of the values (the largest scores) as a distribution's tail: the
    worst floor(share n) values in full and the next with the fraction left (so 16 episodes give
    1.6 of them, not 2: the same 10 % tail as 80), or the worst value when share n < 1."""
    v = np.sort(np.asarray(values, dtype=float))[::-1]
    if v.size == 0:
        return float("nan")
    k = share * v.size
    if k <= 1.0:
        return float(v[0])
    whole = int(math.floor(k))
    tail = v[:whole].sum() + (k - whole) * (v[whole] if whole < v.size else 0.0)
    return float(tail / k)


def paired(learned: np.ndarray, rule: np.ndarray, reps: int = REPS) -> dict[str, Any]:
    """Learned (mean over its runs, per scenario) minus rule, per scenario: mean difference with a
    bootstrap 95 % interval over scenarios, and the two-sided Wilcoxon signed-rank p-value."""
    from scipy.stats import wilcoxon

    diff = np.asarray(learned, dtype=float).mean(axis=0) - np.asarray(rule, dtype=float).mean(axis=0)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    means = diff[rng.integers(0, diff.size, (reps, diff.size))].mean(axis=1)
    if np.allclose(diff, 0.0):
        p = 1.0
    else:
        p = float(wilcoxon(diff, zero_method="wilcox", alternative="two-sided").pvalue)
    return {"mean_difference": float(diff.mean()),
            "ci95": [float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))],
            "ci90": [float(np.quantile(means, 0.05)), float(np.quantile(means, 0.95))],
            "p_value": p, "learned_better_share": float(np.mean(diff < 0)), "n": int(diff.size)}


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values (step-down, monotone, capped at 1)."""
    p = np.asarray(p_values, dtype=float)
    order = np.argsort(p)
    adjusted = np.empty_like(p)
    running = 0.0
    for rank, j in enumerate(order):
        running = max(running, min(1.0, (p.size - rank) * p[j]))
        adjusted[j] = running
    return adjusted.tolist()


def verdict(mean_difference: float, p_holm: float, ci90: Sequence[float], margin: float = MARGIN,
            alpha: float = ALPHA) -> str:
    """"learned better" / "learned worse": significant (Holm) and beyond the margin; "equivalent":
    the 90 % interval of the difference inside ±margin (two one-sided tests at 5 %); otherwise
    "inconclusive" -- no evidence of a difference is not evidence of none."""
    if p_holm < alpha and mean_difference < -margin:
        return "learned better"
    if p_holm < alpha and mean_difference > margin:
        return "learned worse"
    if -margin < ci90[0] and ci90[1] < margin:
        return "equivalent"
    return "inconclusive"
