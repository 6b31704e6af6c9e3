"""Figures of the reproduction, drawn with matplotlib (Agg) and saved atomically.

Each function takes plain arrays (or `PassResult`s) and returns the saved path; none runs a
simulation, so the numbers in a figure are the numbers in the JSON beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from odv_env import PassResult  # noqa: E402

from .io import save_figure  # noqa: E402

AXES = ("x [m]", "y [m]", "θ [deg]")


def _finish(fig: plt.Figure, path: Path) -> Path:
    """Lay out, save atomically, close."""
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def _error_columns(result: PassResult) -> np.ndarray:
    e = result.error.copy()
    e[:, 2] = np.degrees(e[:, 2])
    return e


def filter_responses(path: Path, omega: np.ndarray, responses: Mapping[str, np.ndarray], t_l: float) -> Path:
    """Fig. 2: H(ω, T_L) against H'(ω, T_L) (and whatever else is passed)."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for label, values in responses.items():
        ax.plot(omega, values, label=label)
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("magnitude")
    ax.set_title(f"Local integration responses, T_L = {t_l:g} s (paper Fig. 2)")
    ax.legend()
    return _finish(fig, path)


def path_plot(path: Path, passes: Mapping[str, PassResult]) -> Path:
    """Fig. 5: the Z-path (reference) and the path each pass actually took."""
    fig, ax = plt.subplots(figsize=(5, 5))
    first = next(iter(passes.values()))
    ax.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1.2, label="reference")
    for label, result in passes.items():
        ax.plot(result.true_pose[:, 0], result.true_pose[:, 1], lw=1.0, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Z-path (paper Fig. 5)")
    ax.legend(fontsize=8)
    return _finish(fig, path)


def error_plot(path: Path, result: PassResult, title: str) -> Path:
    """Figs. 6 and 7: tracking errors over the pass, one panel per axis."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    e = _error_columns(result)
    for j, ax in enumerate(axes):
        ax.plot(result.t, e[:, j], lw=0.8)
        ax.set_ylabel(f"e_{AXES[j]}")
        for corner in (10.0, 20.0):
            ax.axvline(corner, color="0.7", lw=0.6, ls=":")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    return _finish(fig, path)


def learning_curves(path: Path, curves: Mapping[str, np.ndarray], title: str,
                    paper: np.ndarray | None = None, log: bool = False,
                    extra: tuple[str, Mapping[str, np.ndarray]] | None = None) -> Path:
    """σ per axis against iteration for each named run (curves: (iterations+1, 3), θ in degrees);
    ``extra = (ylabel, {name: (iterations+1,) values})`` adds a fourth panel (e.g. max |u_ff|)."""
    fig, axes = plt.subplots(1, 4 if extra else 3, figsize=(14.5 if extra else 11, 3.4))
    if extra:
        label, values = extra
        for name, v in values.items():
            axes[3].plot(np.arange(len(v)), v, label=name)
        axes[3].set_xlabel("iteration")
        axes[3].set_ylabel(label)
        if log:
            axes[3].set_yscale("log")
        axes = axes[:3]
    for j, ax in enumerate(axes):
        for label, sigma in curves.items():
            ax.plot(np.arange(len(sigma)), sigma[:, j], marker="o" if len(sigma) < 12 else None, ms=3, label=label)
        if paper is not None:
            ax.plot(np.arange(len(paper)), paper[:, j], "k--", marker="s", ms=3, label="paper, Table 1")
        ax.set_xlabel("iteration")
        ax.set_ylabel(f"σ(e_{AXES[j]})")
        if log:
            ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return _finish(fig, path)


def schedules_plot(path: Path, schedules: Mapping[str, Sequence[tuple[float, float]]], title: str) -> Path:
    """γ and T_L chosen at each iteration by each tuner (schedules: name -> [(gamma, t_l), ...])."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for label, settings in schedules.items():
        values = np.asarray(settings, dtype=float)
        iterations = np.arange(1, len(values) + 1)
        axes[0].step(iterations, values[:, 0], where="post", label=label)
        axes[1].step(iterations, values[:, 1], where="post", label=label)
    axes[0].set_ylabel("γ")
    axes[1].set_ylabel("T_L [s]")
    for ax in axes:
        ax.set_xlabel("iteration")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return _finish(fig, path)


def ratio_curves(path: Path, curves: Mapping[str, np.ndarray], title: str) -> Path:
    """One panel: a dimensionless learning curve per tuner (e.g. mean over axes of σ_i/σ_0)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, curve in curves.items():
        ax.plot(np.arange(len(curve)), curve, marker="o", ms=3, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("mean over axes of σ_i / σ_0")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=2)
    return _finish(fig, path)
