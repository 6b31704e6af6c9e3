"""The paper reproduction: calibration passes, Table 1 with the paper's settings, Figs. 2, 5, 6, 7,
learning curves, and the long run that tests the paper's claim about the plain update.

`reproduce()` computes everything and returns one JSON-ready dict; `write_outputs()` draws the
figures and writes the JSON and a Markdown summary (atomically). Orientation errors are reported in
degrees (Table 1 does not state its unit; degrees is the likely one, see the reproduction guide, docs/reproduction.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

import ilc
import odv_env
from odv_env import OuterLoopParams, SimConfig, Trial, feedforward_bounds

from . import plots
from .io import write_json, write_text
from .parallel import check_stopped, map_ordered, progress, ticker
from .tuners import PlainUpdateRule

TABLE_1 = np.array([
    [0.1852, 0.1057, 0.1436],
    [0.1086, 0.0573, 0.0810],
    [0.0878, 0.0508, 0.0629],
    [0.0768, 0.0378, 0.0535],
    [0.0679, 0.0323, 0.0471],
    [0.0596, 0.0314, 0.0438],
])
"""Chen & Moore, Table 1: 1σ of e_x [m], e_y [m], e_θ [unit unstated; read as degrees], iterations 0-5."""

AXIS_KEYS = ("x", "y", "theta_deg")


def _in_degrees(values: np.ndarray) -> np.ndarray:
    """Per-axis figures with the orientation column converted from radians to degrees."""
    out = np.array(values, dtype=float, copy=True)
    out[..., 2] = np.degrees(out[..., 2])
    return out


def _axes(values: np.ndarray) -> dict[str, float]:
    return {k: float(v) for k, v in zip(AXIS_KEYS, values)}


def long_run_laws(config: SimConfig | None = None) -> dict[str, tuple[ilc.Schedule, ilc.Learner]]:
    """The long run's rows: (schedule, learning step) by label, all on the paper's γ 0.5 then 0.25.

    The plain update (eq. 3, T_L = 0) without and with the 40-sample advance, LSI² with the paper's
    settings unconstrained (the paper's update) and constrained (``ODV-ZPathILC-v0``'s default: the
    vehicle's feedforward bounds, no learning from desaturated samples, fitted filter ends), and
    LSI² without the advance. Unconstrained rows stop only on non-finite signals.
    """
    config = config or SimConfig()
    paper = ilc.Learner()
    constrained = ilc.Learner(constraint=feedforward_bounds(config), mask_saturated=True)
    return {
        "plain update (eq. 3), no advance": (PlainUpdateRule(), paper),
        "plain update (eq. 3), advance 40": (PlainUpdateRule(advance=40), paper),
        "LSI², paper settings (unconstrained)": (ilc.PaperRule(), paper),
        "LSI², paper settings, constrained": (ilc.PaperRule(edge="fitted"), constrained),
        "LSI², no phase advance (unconstrained)": (ilc.PaperRule(advance=0), paper),
    }


def run_ilc(trajectory: odv_env.Trajectory, schedule: ilc.Schedule, iterations: int, seed: int,
            config: SimConfig | None = None, learner: ilc.Learner | None = None,
            on_pass: Callable[[], Any] | None = None) -> tuple[ilc.History, Trial]:
    """Run `iterations` ILC updates on the vehicle, pass i seeded by (seed, i); `on_pass` after each pass.

    A run that is a job of `map_ordered` stops between passes once the map has stopped
    (`baselines.parallel.check_stopped`)."""
    trial = Trial(trajectory, config or SimConfig(), seed=seed)

    def counted(u_ff: np.ndarray) -> tuple[np.ndarray, ...]:
        check_stopped()
        result = trial(u_ff)
        if on_pass is not None:
            on_pass()
        return result

    history = ilc.run(counted, schedule, iterations, shape=(trajectory.n, 3), dt=trajectory.dt, learner=learner)
    return history, trial


def reproduce(seed: int = 0, iterations: int = 5, long_iterations: int = 500, workers: int | None = None,
              show_progress: bool = False) -> dict[str, Any]:
    """Compute the reproduction (no files written); returns the JSON document and the passes to plot.

    The long runs (one per law, independent) run on `workers` threads (None: every core; see
    `baselines.parallel`), with the numbers of a sequential run; `show_progress`: a bar of passes."""
    laws = long_run_laws()
    trajectory = odv_env.zpath()
    # `with`: the bar is closed however this ends, so that Ctrl-C's message starts a line of its own
    with progress(iterations + 1 + len(laws) * (long_iterations + 1), "reproduce: passes", show_progress) as bar:
        tick = ticker(bar)
        pi_only = odv_env.simulate_pass(trajectory, config=SimConfig(), seed=[seed, 0])
        with_ff = odv_env.simulate_pass(trajectory, config=SimConfig(outer=OuterLoopParams(computed_torque_ff=True)),
                                        seed=[seed, 0])
        history, trial = run_ilc(trajectory, ilc.PaperRule(), iterations, seed, on_pass=tick)
        histories = map_ordered(lambda law: run_ilc(trajectory, law[0], long_iterations, seed, learner=law[1],
                                                    on_pass=tick)[0], list(laws.values()), workers)
    sigma = _in_degrees(history.sigma)
    rows = []
    for i, record in enumerate(history):
        row: dict[str, Any] = {
            "iteration": i,
            "sigma": _axes(sigma[i]),
            "rms": _axes(_in_degrees(record.rms)),
            "max_abs": _axes(_in_degrees(record.max_abs)),
            "settings": None if record.settings is None else record.settings.as_dict(),
        }
        if i < len(TABLE_1):
            row["paper_sigma"] = _axes(TABLE_1[i])
        rows.append(row)

    long_runs = {}
    long_sigma = {}
    long_u_ff = {}
    for label, h in zip(laws, histories):
        s = _in_degrees(h.sigma)
        u_max = np.array([float(np.max(np.abs(r.u_ff))) for r in h])
        long_sigma[label], long_u_ff[label] = s, u_max
        best = int(np.argmin(s[:, 0]))
        at = {i: _axes(s[i]) for i in (10, 50, 100) if i < len(s)}
        long_runs[label] = {
            "sigma_first": _axes(s[0]), "sigma_best": _axes(s[best]), "best_iteration_x": best,
            "sigma_at": at, "sigma_last": _axes(s[-1]), "diverged": bool(h.diverged),
            "max_abs_u_ff_at": {i: float(u_max[i]) for i in (10, 50, 100) if i < len(u_max)},
            "max_abs_u_ff_last": float(u_max[-1]),
            "sigma_by_iteration": {k: [float(v) for v in s[:, j]] for j, k in enumerate(AXIS_KEYS)},
            "max_abs_u_ff_by_iteration": [float(v) for v in u_max],
        }

    def corner_times(result: odv_env.PassResult) -> list[float]:
        return [float(result.t[np.argmax(np.abs(result.error[:, j]))]) for j in range(3)]

    document = {
        "iterations": rows,
        "ratio_5_to_0": _axes(sigma[-1] / sigma[0]),
        "paper_ratio_5_to_0": _axes(TABLE_1[-1] / TABLE_1[0]),
        "monotone": {k: bool(np.all(np.diff(sigma[:, j]) < 0)) for j, k in enumerate(AXIS_KEYS)},
        "calibration": {
            "pi_only_sigma": pi_only.sigma(),
            "pi_with_computed_torque_ff_sigma": with_ff.sigma(),
            "pi_with_computed_torque_ff_time_of_max_error_s": dict(zip(AXIS_KEYS, corner_times(with_ff))),
        },
        "long_run": {"iterations": long_iterations, "laws": long_runs},
        "seed": seed,
        "settings": {"rule": "paper: γ 0.5 after the first run then 0.25; filtfilt twice, N = 60; advance 40"},
    }
    passes = {"pi_only": pi_only, "pi_ff": with_ff, "ilc_last": trial.last}
    return {"document": document, "passes": passes, "long_sigma": long_sigma, "long_u_ff": long_u_ff, "sigma": sigma}


def markdown_table(document: dict[str, Any]) -> str:
    """Table 1 beside ours, as Markdown."""
    lines = ["| iter. | σ(e_x) ours [m] | paper | σ(e_y) ours [m] | paper | σ(e_θ) ours [deg] | paper |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for row in document["iterations"]:
        ours, paper = row["sigma"], row.get("paper_sigma")
        cells = [str(row["iteration"])]
        for k in AXIS_KEYS:
            cells += [f"{ours[k]:.4f}", f"{paper[k]:.4f}" if paper else "–"]
        lines.append("| " + " | ".join(cells) + " |")
    r, pr = document["ratio_5_to_0"], document["paper_ratio_5_to_0"]
    lines.append("| σ₅/σ₀ | " + " | ".join(f"{r[k]:.2f} | {pr[k]:.2f}" for k in AXIS_KEYS) + " |")
    return "\n".join(lines) + "\n"


def long_run_table(document: dict[str, Any]) -> str:
    """The long run: σ per axis at iterations 10, 50, 100 and the last, and max |u_ff| (m/s or rad/s)."""
    k = document["long_run"]["iterations"]
    marks = [i for i in (10, 50, 100) if i < k]
    head = ["law", "best σ_x (it.)"] + [f"σ x / y / θ° at {i}" for i in marks] + [f"σ x / y / θ° at {k}"]
    head += [f"max\\|u_ff\\| at {i}" for i in marks if i >= 100] + [f"max\\|u_ff\\| at {k}"]
    lines = ["| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
    for label, r in document["long_run"]["laws"].items():
        def trio(a: dict[str, float]) -> str:
            return f"{a['x']:.4f} / {a['y']:.4f} / {a['theta_deg']:.3f}"
        cells = [label, f"{r['sigma_best']['x']:.4f} ({r['best_iteration_x']})"]
        cells += [trio(r["sigma_at"][i]) for i in marks] + [trio(r["sigma_last"])]
        cells += [f"{r['max_abs_u_ff_at'][i]:.2f}" for i in marks if i >= 100] + [f"{r['max_abs_u_ff_last']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(result: dict[str, Any], out: Path) -> dict[str, Any]:
    """Draw the figures and write reproduce.json and reproduce.md under `out`; returns the document."""
    out = Path(out)
    document = result["document"]
    passes = result["passes"]
    omega = np.linspace(1e-3, 600.0, 1200)
    t_l = 0.01
    figures = [
        plots.filter_responses(out / "fig2_filter_responses.png", omega,
                               {"H(ω,T_L) = sin²(ωT_L)/(ωT_L)²": ilc.H(omega, t_l),
                                "H'(ω,T_L) = sin(ωT_L)/(ωT_L)": ilc.H_single(omega, t_l),
                                "H'(ω,2T_L)": ilc.H_single(omega, 2 * t_l)}, t_l),
        plots.path_plot(out / "fig5_zpath.png", {"PI only": passes["pi_only"],
                                                  "PI + computed-torque FF": passes["pi_ff"],
                                                  f"LSI²-ILC, iteration {len(document['iterations']) - 1}":
                                                      passes["ilc_last"]}),
        plots.error_plot(out / "fig6_pi_ff_errors.png", passes["pi_ff"],
                         "PI with the computed-torque feedforward (paper Fig. 6)"),
        plots.error_plot(out / "fig7_ilc_errors.png", passes["ilc_last"],
                         f"LSI²-ILC after {len(document['iterations']) - 1} iterations, advance 40 (paper Fig. 7)"),
        plots.error_plot(out / "pi_only_errors.png", passes["pi_only"], "PI only, no feedforward (iteration 0)"),
        plots.learning_curves(out / "learning_curves.png", {"this model": result["sigma"]},
                              "LSI²-ILC with the paper's settings on the Z-path", paper=TABLE_1),
        plots.learning_curves(out / "long_run.png", result["long_sigma"],
                              f"{document['long_run']['iterations']} iterations with sensor noise", log=True,
                              extra=("max |u_ff| [m/s, rad/s]", result["long_u_ff"])),
    ]
    document = dict(document, figures=[str(p) for p in figures])
    write_json(out / "reproduce.json", document)
    write_text(out / "reproduce.md", "## Table 1\n\n" + markdown_table(document)
               + "\n## Long run\n\n" + long_run_table(document))
    return document
