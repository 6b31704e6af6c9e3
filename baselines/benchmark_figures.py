"""Benchmark v2's figures: performance profiles, probability of improvement, learning curves, and
the learned default's schedules per training seed. Drawn from the episodes the tables use."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import stats  # noqa: E402
from .episodes import TrackEpisode  # noqa: E402
from .io import save_figure  # noqa: E402

TAUS = np.linspace(-0.2, 1.0, 61)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    out = save_figure(fig, path, dpi=100)
    plt.close(fig)
    return out


def _by(episodes: Sequence[TrackEpisode]) -> dict[str, dict[str, list[TrackEpisode]]]:
    out: dict[str, dict[str, list[TrackEpisode]]] = {}
    for e in episodes:
        out.setdefault(e.track, {}).setdefault(e.tuner, []).append(e)
    return out


def draw(document: dict[str, Any], episodes: Sequence[TrackEpisode], out: Path) -> list[Path]:
    from .benchmark_report import score_matrix

    grouped = _by(episodes)
    tracks = list(grouped)
    default = document["default_variant"]["tuner"]
    reps = min(int(document["config"]["reps"]), 1000)
    paths = []

    # performance profiles: share of episodes with improvement 1 - ρ_K above τ
    from rliable import library as rly

    fig, axes = plt.subplots(1, len(tracks), figsize=(4.2 * len(tracks), 3.6), squeeze=False)
    for ax, track in zip(axes[0], tracks):
        matrices = {name: 1.0 - score_matrix(eps) for name, eps in grouped[track].items()}
        with warnings.catch_warnings(), stats.seeded_global_numpy(stats.BOOTSTRAP_SEED):
            warnings.simplefilter("ignore", FutureWarning)
            # task_bootstrap: scenarios resampled too, as for every interval of the tables (a rule's
            # one run would otherwise get a band of zero width)
            profiles, cis = rly.create_performance_profile(matrices, TAUS, reps=reps, task_bootstrap=True)
        for name, profile in profiles.items():
            style = "-" if name != default else "k-"
            line, = ax.plot(TAUS, profile, style, lw=2.2 if name == default else 1.0, label=name)
            ax.fill_between(TAUS, cis[name][0], cis[name][1], alpha=0.15, color=line.get_color())
        ax.set_title(f"{track}")
        ax.set_xlabel("τ (improvement 1 − ρ_K)")
        ax.set_ylabel("fraction of episodes > τ")
    axes[0][-1].legend(fontsize=6, loc="lower left")
    paths.append(_save(fig, out / "performance_profiles.png"))

    # probability of improvement: the learned default against each rule
    fig, axes = plt.subplots(1, len(tracks), figsize=(4.2 * len(tracks), 3.6), squeeze=False)
    for ax, track in zip(axes[0], tracks):
        if default not in grouped[track]:
            continue
        learned = score_matrix(grouped[track][default])
        names = [n for n in grouped[track] if n != default and not n.startswith("ppo")]
        values = [stats.probability_of_improvement(learned, score_matrix(grouped[track][n]), reps) for n in names]
        y = np.arange(len(names))
        ax.barh(y, [v["value"] for v in values], color="tab:blue", alpha=0.6)
        ax.errorbar([v["value"] for v in values], y,
                    xerr=np.abs(np.array([[v["value"] - v["ci95"][0], v["ci95"][1] - v["value"]] for v in values]).T),
                    fmt="none", ecolor="k", capsize=2)
        ax.axvline(0.5, color="0.4", lw=0.8, ls="--")
        ax.set_yticks(y, names, fontsize=7)
        ax.set_xlim(0, 1)
        ax.set_title(f"{track}: P({default} better than rule)", fontsize=8)
    paths.append(_save(fig, out / "probability_of_improvement.png"))

    # learning curves: mean ρ_i per tuner
    fig, axes = plt.subplots(1, len(tracks), figsize=(4.2 * len(tracks), 3.6), squeeze=False)
    for ax, track in zip(axes[0], tracks):
        for name, eps in grouped[track].items():
            curve = np.mean([e.curve() for e in eps], axis=0)
            ax.plot(np.arange(curve.size), curve, "k-" if name == default else "-", lw=2.2 if name == default else 1.0,
                    label=name)
        ax.set_ylim(0, 1.3)
        ax.set_title(track)
        ax.set_xlabel("iteration i")
        ax.set_ylabel("mean ρ_i")
    axes[0][-1].legend(fontsize=6)
    paths.append(_save(fig, out / "learning_curves.png"))

    # what the learned default chose, per training seed (mean over scenarios and axes), on each track
    fig, axes = plt.subplots(2, len(tracks), figsize=(4.2 * len(tracks), 5.6), squeeze=False)
    for j, track in enumerate(tracks):
        eps = grouped[track].get(default, [])
        for seed in sorted({e.training_seed for e in eps if e.training_seed is not None}):
            mine = [e for e in eps if e.training_seed == seed]
            k = max(len(e.settings) for e in mine)
            for row, key in enumerate(("gamma", "t_l")):
                values = [np.mean([np.mean(e.settings[i][key]) for e in mine if i < len(e.settings)]) for i in range(k)]
                axes[row][j].plot(np.arange(1, k + 1), values, lw=1.0, label=f"seed {seed}")
        axes[0][j].set_title(f"{track}: {default}")
        axes[0][j].set_ylabel("γ")
        axes[1][j].set_ylabel("T_L [s]")
        axes[1][j].set_xlabel("update i")
    axes[0][-1].legend(fontsize=6)
    paths.append(_save(fig, out / "schedules_per_seed.png"))
    return paths
