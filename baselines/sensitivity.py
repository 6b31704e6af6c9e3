"""Sensitivity of the reproduction to every estimate: one parameter at a time, down and up.

Every numeric field of ``odv_env.SimConfig`` marked ``"estimate"`` (``odv_env.params.estimated_fields``)
is multiplied by 0.8 and by 1.25 in turn, the others at their defaults, and the paper's learning
run is repeated on the Z-path exactly as the reproduction runs it: ``ilc.run`` with
``ilc.PaperRule()`` and the unconstrained default ``ilc.Learner()``, five iterations, pass i seeded
(seed, i). Each row reports σ₀ (the feedback-only pass) and σ₅/σ₀ per axis (x m, y m, θ degrees).

Exceptions, each row saying what it did:

* ``wheels.loop_rate_hz`` must give a whole number of wheel-loop periods that divides the
  sub-steps, which 0.8 and 1.25 times 200 Hz do not; it is varied by 0.5 and 2 instead.
* The noise models: a row ``sensor.model`` = ``"gauss-markov"`` (factor 1) switches the default
  white noise to white plus Gauss-Markov with the default ``markov_*`` values; the ``markov_*``
  estimates, which the white model does not use, are varied on top of that model (their rows
  carry ``"model": "gauss-markov"``, and the table and figures compare them with the
  ``sensor.model`` row).

All runs go at once through ``odv_env.run_ilc_batch``: the passes of one iteration of every
variant in one ``simulate_batch`` call on all cores, the learning updates per variant in numpy.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Callable

import numpy as np

import ilc
import odv_env
from odv_env import SimConfig
from odv_env.params import estimated_fields, get_value, scaled, with_value

from .io import write_json, write_text

FACTORS = (0.8, 1.25)
AXIS_KEYS = ("x", "y", "theta_deg")
DISCRETE_FACTORS = {"wheels.loop_rate_hz": (0.5, 2.0)}
"""Fields whose 0.8 / 1.25 variants are not valid configurations, and the factors used instead."""
MARKOV_FIELDS = ("sensor.markov_position_m", "sensor.markov_orientation_rad", "sensor.markov_time_constant_s")
"""Estimates only the Gauss-Markov noise model uses: varied with that model switched on."""
PAPER_RATIO = {"x": 0.0596 / 0.1852, "y": 0.0314 / 0.1057, "theta_deg": 0.0438 / 0.1436}


def variants(base: SimConfig | None = None) -> list[dict[str, Any]]:
    """The rows to run: baseline, every estimate at each factor, the noise-model switch."""
    base = base or SimConfig()
    markov = with_value(base, "sensor.model", "gauss-markov")
    rows: list[dict[str, Any]] = [{"parameter": "baseline", "factor": 1.0, "config": base}]
    for path in estimated_fields():
        if path in MARKOV_FIELDS:
            continue
        for f in DISCRETE_FACTORS.get(path, FACTORS):
            rows.append({"parameter": path, "factor": f, "value": _plain(get_value(scaled(base, path, f), path)),
                         "config": scaled(base, path, f)})
    rows.append({"parameter": "sensor.model", "factor": 1.0, "value": "gauss-markov", "config": markov})
    for path in MARKOV_FIELDS:
        for f in FACTORS:
            rows.append({"parameter": path, "factor": f, "model": "gauss-markov",
                         "value": _plain(get_value(scaled(markov, path, f), path)), "config": scaled(markov, path, f)})
    return rows


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return float(value)


def run_sensitivity(seed: int = 0, iterations: int = 5, base: SimConfig | None = None,
                    progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run every variant (batched on all cores); the JSON document ``{"rows": [...], ...}``."""
    rows = variants(base)
    trajectory = odv_env.zpath()
    histories = odv_env.run_ilc_batch(trajectory, [r["config"] for r in rows], ilc.PaperRule(), iterations,
                                      seeds=seed, learner=ilc.Learner(), on_batch=progress)
    out = []
    for row, history in zip(rows, histories):
        sigma = np.array(history.sigma, dtype=float)
        sigma[:, 2] = np.degrees(sigma[:, 2])
        entry = {k: v for k, v in row.items() if k != "config"}
        entry["sigma0"] = dict(zip(AXIS_KEYS, map(float, sigma[0])))
        entry["ratio5"] = dict(zip(AXIS_KEYS, map(float, sigma[-1] / sigma[0])))
        entry["diverged"] = bool(history.diverged)
        out.append(entry)
    return {"rows": out, "seed": seed, "iterations": iterations, "factors": list(FACTORS),
            "rule": "ilc.PaperRule() (γ 0.5 then 0.25, filtfilt twice N = 60, advance 40), ilc.Learner() unconstrained",
            "paper_ratio5": PAPER_RATIO}


def reference_row(document: dict[str, Any], row: dict[str, Any]) -> dict[str, Any]:
    """What a row is compared with: the baseline, or for the ``markov_*`` rows (varied under the
    Gauss-Markov model) the row that switches that model on, so that their effect is their own."""
    name = "sensor.model" if row.get("model") == "gauss-markov" else "baseline"
    return next(r for r in document["rows"] if r["parameter"] == name)


def ranked(document: dict[str, Any]) -> list[dict[str, Any]]:
    """One entry per varied parameter, ranked by its largest effect on any axis.

    The effect of a variant is the larger of |Δσ₀|/σ₀ and |Δ(σ₅/σ₀)| / (the paper's σ₅/σ₀), both
    against its reference (`reference_row`): how far it moves each of the calibration's targets,
    relative to the target.
    """
    by_param: dict[str, list[dict[str, Any]]] = {}
    for r in document["rows"]:
        if r["parameter"] != "baseline":
            by_param.setdefault(r["parameter"], []).append(r)
    entries = []
    for name, rows in by_param.items():
        axis_effect = {}
        for k in AXIS_KEYS:
            axis_effect[k] = max(max(abs(r["sigma0"][k] / reference_row(document, r)["sigma0"][k] - 1.0),
                                     abs(r["ratio5"][k] - reference_row(document, r)["ratio5"][k]) / PAPER_RATIO[k])
                                 for r in rows)
        entries.append({"parameter": name, "rows": sorted(rows, key=lambda r: r["factor"]), "effect": axis_effect,
                        "score": max(axis_effect.values())})
    return sorted(entries, key=lambda e: -e["score"])


def markdown(document: dict[str, Any]) -> str:
    """The ranked table: σ₀ change (%) and σ₅/σ₀ per axis at each factor, against the baseline."""
    base = next(r for r in document["rows"] if r["parameter"] == "baseline")
    s0, r5 = base["sigma0"], base["ratio5"]
    lines = [f"Baseline (defaults): σ₀ = {s0['x']:.4f} m, {s0['y']:.4f} m, {s0['theta_deg']:.4f}°; "
             f"σ₅/σ₀ = {r5['x']:.3f}, {r5['y']:.3f}, {r5['theta_deg']:.3f} (paper "
             f"{PAPER_RATIO['x']:.3f}, {PAPER_RATIO['y']:.3f}, {PAPER_RATIO['theta_deg']:.3f}). Δσ₀ is against "
             "the baseline, or, for the `markov_*` rows (varied under the Gauss-Markov model), against the "
             "`sensor.model` row; ranked by the largest effect on any axis (|Δσ₀|/σ₀ or |Δ(σ₅/σ₀)| over the "
             "paper's σ₅/σ₀).", "",
             "| rank | parameter | factors | Δσ₀ x [%] | Δσ₀ y [%] | Δσ₀ θ [%] | σ₅/σ₀ x | σ₅/σ₀ y | σ₅/σ₀ θ |",
             "|---:|---|---|---:|---:|---:|---:|---:|---:|"]
    for i, e in enumerate(ranked(document), 1):
        rows = e["rows"]
        factors = " / ".join(f"{r['factor']:g}" for r in rows)
        if rows[0].get("model"):
            factors += " (Gauss-Markov)"
        if e["parameter"] == "sensor.model":
            factors = "gauss-markov"
        cells = [str(i), f"`{e['parameter']}`", factors]
        for k in AXIS_KEYS:
            cells.append(" / ".join(f"{100.0 * (r['sigma0'][k] / reference_row(document, r)['sigma0'][k] - 1.0):+.1f}"
                                    for r in rows))
        for k in AXIS_KEYS:
            cells.append(" / ".join(f"{r['ratio5'][k]:.3f}" for r in rows))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tornado(path: Path, document: dict[str, Any], axis: str) -> Path:
    """One axis's tornado figure: Δσ₀ [%] and Δ(σ₅/σ₀) per parameter, ranked by their effect on it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io import save_figure

    base = next(r for r in document["rows"] if r["parameter"] == "baseline")
    ref = functools.partial(reference_row, document)
    entries = sorted(ranked(document), key=lambda e: e["effect"][axis])
    labels = [e["parameter"] for e in entries]
    fig, panels = plt.subplots(1, 2, figsize=(11, 0.28 * len(entries) + 1.6), sharey=True)
    unit = {"x": "x", "y": "y", "theta_deg": "θ"}[axis]
    for panel, (title, value) in zip(panels, (
            (f"σ₀ of {unit}: change [%]", lambda r: 100.0 * (r["sigma0"][axis] / ref(r)["sigma0"][axis] - 1.0)),
            (f"σ₅/σ₀ of {unit}: change (baseline {base['ratio5'][axis]:.3f}, paper {PAPER_RATIO[axis]:.3f})",
             lambda r: r["ratio5"][axis] - ref(r)["ratio5"][axis]))):
        for j, e in enumerate(entries):
            for r in e["rows"]:
                low = r["factor"] < 1.0
                panel.barh(j + (-0.18 if low else 0.18), value(r), color="tab:blue" if low else "tab:red", height=0.36,
                           label=("down (×0.8 / ×0.5)" if low else "up (×1.25 / ×2; model switch)") if j == 0 else None)
        panel.axvline(0.0, color="k", lw=0.8)
        panel.set_title(title, fontsize=9)
        panel.grid(axis="x", alpha=0.3)
    panels[0].set_yticks(range(len(labels)), labels, fontsize=7)
    panels[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Sensitivity of the Z-path reproduction, axis {unit} (one parameter at a time, paper's rule)",
                 fontsize=10)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def write_outputs(document: dict[str, Any], out: Path) -> dict[str, Any]:
    """sensitivity.json, sensitivity.md and one tornado figure per axis under ``out``."""
    out = Path(out)
    figures = [str(tornado(out / f"tornado_{k.split('_')[0]}.png", document, k)) for k in AXIS_KEYS]
    document = dict(document, figures=figures)
    write_json(out / "sensitivity.json", document)
    write_text(out / "sensitivity.md", "## Sensitivity (one parameter at a time)\n\n" + markdown(document))
    return document

