"""Benchmark v2's statistics, tables, figures and per-episode data (protocol section 5 and 6).

``analyse(raw)`` turns ``baselines.benchmark_tracks.run_benchmark``'s episodes into rows (IQM and
mean with stratified bootstrap 95 % intervals, probability of improvement against the track's
strongest rule, divergence share, per seed for learned tuners, worst case, CVaR(10 %), per test
group), the paired comparisons (learned default − strongest rule, Wilcoxon, Holm over tracks,
margin) and the goals; ``write_outputs`` writes benchmark.json (strict), benchmark.md,
benchmark.csv, episodes.csv and the figures.
"""

from __future__ import annotations

import csv
import io
import warnings
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

import ilc

from . import stats
from .episodes import TrackEpisode
from .io import write_json, write_text
from .parallel import progress, ticker


def score_matrix(episodes: Sequence[TrackEpisode], key: str = "final",
                 scenarios: Sequence[int] | None = None) -> np.ndarray:
    """(runs, scenarios): one run per training seed (rules: one), columns in scenario order."""
    seeds = sorted({e.training_seed if e.training_seed is not None else -1 for e in episodes})
    columns = sorted({e.scenario for e in episodes}) if scenarios is None else list(scenarios)
    index = {s: j for j, s in enumerate(columns)}
    m = np.full((len(seeds), len(columns)), np.nan)
    for e in episodes:
        if e.scenario in index:
            m[seeds.index(e.training_seed if e.training_seed is not None else -1), index[e.scenario]] = getattr(e, key)
    return m


def _estimates(matrices: dict[str, np.ndarray], reps: int) -> dict[str, Any]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch's deprecation of random_state, inside rliable
        return stats.interval_estimates(matrices, reps)


def _iterations_to_half(episodes: list[Any]) -> dict[str, Any]:
    """The first iteration with ρ <= 0.5, over the episodes that get there (a Student-t interval:
    censored episodes have no value, so no bootstrap over seeds x scenarios), and the share that never do."""
    values = np.array([float(ilc.metrics.iterations_to_half(e.curve())) for e in episodes])
    mean, ci95 = ilc.metrics.mean_ci(values)
    return {"mean": mean, "ci95": list(ci95), "estimator": "t over the episodes that halve",
            "never_share": float(np.mean(~np.isfinite(values))) if values.size else None}


def analyse(raw: dict[str, Any], on_row: Callable[[], Any] | None = None) -> dict[str, Any]:
    """The results document (JSON-ready, with the episodes kept aside under ``_episodes``).

    `on_row` is called as each row (a tuner on a track) has its estimates: a progress bar. Each
    row's bootstrap is seeded on its own (``stats.interval_estimates``), so computing them row by
    row gives the numbers of one call per track."""
    reps = raw["config"]["reps"]
    default = raw["default_variant"]["tuner"]
    rows, comparisons, episodes = [], [], []
    by_track: dict[str, list[dict[str, Any]]] = {}
    for row in raw["rows"]:
        by_track.setdefault(row["track"], []).append(row)
    for track, track_rows in by_track.items():
        strongest = raw["strongest_rule"][track]
        ref = next(r for r in track_rows if r["tuner"] == strongest)
        ref_matrix = score_matrix(ref["episodes"])
        matrices = {r["tuner"]: score_matrix(r["episodes"]) for r in track_rows}
        groups = {g: sorted({e.scenario for e in ref["episodes"] if e.group == g})
                  for g in sorted({e.group for r in track_rows for e in r["episodes"] if e.group})}
        for r in track_rows:
            name, eps = r["tuner"], r["episodes"]
            estimates = _estimates({name: matrices[name]}, reps)[name]
            auc_estimates = _estimates({name: score_matrix(eps, "auc")}, reps)[name]
            group_estimates = {g: _estimates({name: score_matrix(eps, scenarios=cols)}, reps)[name]
                               for g, cols in groups.items()}
            finals = [e.final for e in eps]
            seeds = sorted({e.training_seed for e in eps if e.training_seed is not None})
            out = {"track": track, "tuner": name, "kind": r["kind"], "split": r["split"],
                   "default": name == default, "strongest_rule": name == strongest,
                   "iqm": estimates["iqm"], "mean": estimates["mean"],
                   # the v1 rows' fields, kept for readers of benchmark --json: the same mean estimate
                   "final_sigma": {"mean": estimates["mean"]["value"], "ci95": estimates["mean"]["ci95"],
                                   "estimator": "mean"},
                   "iterations_to_half": _iterations_to_half(eps),
                   "auc": auc_estimates["iqm"] | {"estimator": "iqm"},
                   "prob_improvement": (None if name == strongest else
                                        stats.probability_of_improvement(matrices[name], ref_matrix, reps)),
                   "prob_improvement_against": strongest,
                   "diverged_share": float(np.mean([e.diverged for e in eps])),
                   "worst": float(np.max(finals)), "cvar10": stats.cvar(finals),
                   "episodes": len(eps), "seeds": len(seeds) or None,
                   "groups": {g: {"iqm": ge["iqm"], "mean": ge["mean"]} for g, ge in group_estimates.items()}}
            if seeds:
                out["per_seed"] = [{"seed": s, "mean": float(np.mean([e.final for e in eps if e.training_seed == s])),
                                    "iqm": stats.iqm(np.array([[e.final for e in eps if e.training_seed == s]])),
                                    "diverged_share": float(np.mean([e.diverged for e in eps if e.training_seed == s]))}
                                   for s in seeds]
            for key in ("params", "validation_score", "on_bound", "tuned_on", "tuning"):
                if key in r:
                    out[key] = r[key]
            rows.append(out)
            episodes += eps
            if on_row is not None:
                on_row()
        for name in [r["tuner"] for r in track_rows if r["kind"] == "learned"]:
            comparisons.append({"track": track, "learned": name, "rule": strongest, "default": name == default,
                                **stats.paired(matrices[name], ref_matrix)})
    primary = [c for c in comparisons if c["default"]]
    for c, p in zip(primary, stats.holm([c["p_value"] for c in primary])):
        c["p_holm"] = p
        c["verdict"] = stats.verdict(c["mean_difference"], p, c["ci90"])
    others = [c for c in comparisons if not c["default"]]
    for c, p in zip(others, stats.holm([c["p_value"] for c in others])):
        c["p_holm"] = p
        c["verdict"] = stats.verdict(c["mean_difference"], p, c["ci90"])
    document = {"protocol": "docs/benchmark/protocol.md", "rows": rows, "comparisons": comparisons,
                "goals": goals(rows, primary, raw), "default_variant": raw["default_variant"],
                "strongest_rule": raw["strongest_rule"], "rules_stale": raw["rules_stale"],
                "training": raw.get("training", []),
                "margin": stats.MARGIN, "config": raw["config"], "_episodes": episodes}
    return document


def goals(rows: list[dict[str, Any]], primary: list[dict[str, Any]], raw: dict[str, Any]) -> dict[str, Any]:
    wins = [c["track"] for c in primary if c["verdict"] == "learned better"]
    stress = {}
    if "stress" in raw["config"]["tracks"]:
        default = raw["default_variant"]["tuner"]
        by = {r["tuner"]: r for r in raw["rows"] if r["track"] == "stress"}
        paper = {e.scenario for e in by["paper"]["episodes"] if e.diverged}
        learned = {e.scenario for e in by[default]["episodes"] if e.diverged}
        stress = {"paper_diverged_scenarios": sorted(paper), "learned_diverged_scenarios": sorted(learned),
                  "learned_only": sorted(learned - paper), "met": not (learned - paper)}
    return {"beats_strongest_rule_on": wins, "two_tracks_met": len(wins) >= 2, "stress": stress,
            "met": len(wins) >= 2 and bool(stress.get("met", False))}


# ------------------------------------------------------------------------------------------- outputs


def _ci(m: dict[str, Any] | None) -> str:
    if not m:
        return "–"
    return f"{m['value']:.3f} [{m['ci95'][0]:.3f}, {m['ci95'][1]:.3f}]"


def markdown(document: dict[str, Any]) -> str:
    lines = [f"Protocol: `{document['protocol']}`. Score: final ρ_K = mean_axes σ_K/σ_0 (lower is better; diverged = 5). "
             f"Intervals: stratified bootstrap 95 % (rliable, {document['config']['reps']} reps, scenarios and seeds). "
             f"P(improvement): P(row's score < the track's strongest rule's), scenario-averaged. "
             f"Learned default: **{document['default_variant']['tuner']}** (chosen on validation).",
             "" if not document["rules_stale"] else "\n**The tuned rules are stale** (tuned on other code): "
             "`odv-ilc tune-rules --overwrite` re-tunes.\n", ""]
    head = ("| track | tuner | kind | IQM [95 % CI] | mean [95 % CI] | P(improvement) | diverged | worst | CVaR10 | "
            "IQM interp | IQM extrap |")
    lines += [head, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in document["rows"]:
        name = r["tuner"] + (" (default)" if r["default"] else "") + (" (strongest rule)" if r["strongest_rule"] else "")
        groups = r.get("groups", {})
        lines.append(f"| {r['track']} | {name} | {r['kind']} | {_ci(r['iqm'])} | {_ci(r['mean'])} | "
                     f"{_ci(r['prob_improvement'])} | {r['diverged_share']:.0%} | {r['worst']:.3f} | {r['cvar10']:.3f} | "
                     f"{_ci(groups.get('interp', {}).get('iqm'))} | {_ci(groups.get('extrap', {}).get('iqm'))} |")
    lines += ["", "| track | learned − strongest rule | mean difference [95 % CI] | learned better on | p | p (Holm) | "
                  "verdict (margin 0.01) |", "|---|---|---:|---:|---:|---:|---|"]
    for c in document["comparisons"]:
        lines.append(f"| {c['track']} | {c['learned']}{' (default)' if c['default'] else ''} − {c['rule']} | "
                     f"{c['mean_difference']:+.4f} [{c['ci95'][0]:+.4f}, {c['ci95'][1]:+.4f}] | "
                     f"{c['learned_better_share']:.0%} of {c['n']} | {c['p_value']:.3g} | {c['p_holm']:.3g} | "
                     f"{c['verdict']} |")
    learned = [r for r in document["rows"] if r.get("per_seed")]
    if learned:
        lines += ["", "| track | learned tuner | seed | mean score | diverged |", "|---|---|---:|---:|---:|"]
        for r in learned:
            for s in r["per_seed"]:
                lines.append(f"| {r['track']} | {r['tuner']} | {s['seed']} | {s['mean']:.3f} | {s['diverged_share']:.0%} |")
    tuned = [r for r in document["rows"] if r.get("params")]
    if tuned:
        lines += ["", "| track | rule | tuned on | constants | validation score | on a search bound | train + validation "
                      "episodes | wall time |", "|---|---|---|---|---:|---|---:|---:|"]
        for r in tuned:
            constants = ", ".join(f"{k} = {v:.3g}" for k, v in r["params"].items())
            t = r.get("tuning") or {}
            lines.append(f"| {r['track']} | {r['tuner']} | {r['tuned_on']} | {constants} | {r['validation_score']:.4f} | "
                         f"{', '.join(r['on_bound']) or '–'} | {t.get('train_episodes')} + {t.get('validation_episodes')} | "
                         f"{t.get('wall_time_s') or 0:.0f} s |")
    if document.get("training"):
        lines += ["", "| learned variant | run | steps | training wall time | chosen checkpoint (steps) | its validation score |",
                  "|---|---|---:|---:|---:|---:|"]
        for t in document["training"]:
            lines.append(f"| {t['variant']} | {t['run']} | {t['steps']} | {t['wall_time_s'] or 0:.0f} s | "
                         f"{t['chosen_checkpoint_steps']} | {t['validation_score'] or float('nan'):.4f} |")
    g = document["goals"]
    lines += ["", f"Goals: learned default beats the strongest rule (margin, Holm) on {g['beats_strongest_rule_on'] or 'no track'}"
                  f" ({'met' if g['two_tracks_met'] else 'not met'}: ≥ 2 needed); stress: "
                  f"{'met' if g['stress'].get('met') else 'not met'} (learned diverges on {g['stress'].get('learned_diverged_scenarios')}, "
                  f"paper on {g['stress'].get('paper_diverged_scenarios')})."]
    return "\n".join(lines) + "\n"


def headline(document: dict[str, Any]) -> str:
    """Per track: the learned default, the strongest rule, the paper's rule and the oracle, with the
    paired verdict (docs/benchmark/headline.md; the README's table)."""
    default = document["default_variant"]["tuner"]
    verdicts = {c["track"]: c for c in document["comparisons"] if c["default"]}
    lines = ["| track | tuner | IQM [95 % CI] | mean [95 % CI] | P(better than strongest rule) | diverged | CVaR10 |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for track in dict.fromkeys(r["track"] for r in document["rows"]):
        rows = {r["tuner"]: r for r in document["rows"] if r["track"] == track}
        order = [default, document["strongest_rule"][track], "paper", "oracle"]
        for name in [n for n in order if n in rows]:
            r = rows[name]
            label = name + (" (learned default)" if name == default else " (strongest rule)"
                            if r["strongest_rule"] else "")
            lines.append(f"| {track} | {label} | {_ci(r['iqm'])} | {_ci(r['mean'])} | {_ci(r['prob_improvement'])} | "
                         f"{r['diverged_share']:.0%} | {r['cvar10']:.3f} |")
        c = verdicts.get(track)
        if c:
            lines.append(f"| {track} | **learned − strongest: {c['mean_difference']:+.4f} "
                         f"[{c['ci95'][0]:+.4f}, {c['ci95'][1]:+.4f}], Holm p = {c['p_holm']:.3g}: {c['verdict']}** "
                         "| | | | | |")
    return "\n".join(lines) + "\n"


def csv_text(document: dict[str, Any]) -> str:
    buffer = io.StringIO()
    w = csv.writer(buffer)
    w.writerow(["track", "tuner", "kind", "split", "iqm", "iqm_lo", "iqm_hi", "mean", "mean_lo", "mean_hi",
                "prob_improvement", "diverged_share", "worst", "cvar10", "episodes", "seeds"])
    for r in document["rows"]:
        p = r["prob_improvement"]["value"] if r["prob_improvement"] else ""
        w.writerow([r["track"], r["tuner"], r["kind"], r["split"], r["iqm"]["value"], *r["iqm"]["ci95"],
                    r["mean"]["value"], *r["mean"]["ci95"], p, r["diverged_share"], r["worst"], r["cvar10"],
                    r["episodes"], r["seeds"] or ""])
    return buffer.getvalue()


def episodes_csv(episodes: Sequence[TrackEpisode]) -> str:
    """One row per tuner, seed, track, scenario and iteration: σ per axis, ρ and the settings."""
    buffer = io.StringIO()
    w = csv.writer(buffer)
    w.writerow(["tuner", "training_seed", "track", "split", "scenario", "group", "reset_seed", "iteration",
                "sigma_x_m", "sigma_y_m", "sigma_theta_deg", "rho", "gamma", "t_l_s", "advance", "diverged",
                "shift_at_pass", "shift_kind", "shift_factor"])
    for e in episodes:
        shift = e.shift or {}
        for i, (sigma, rho) in enumerate(zip(e.sigma, e.rho)):
            s = e.settings[i - 1] if i >= 1 and i - 1 < len(e.settings) else {}
            w.writerow([e.tuner, "" if e.training_seed is None else e.training_seed, e.track, e.split, e.scenario,
                        e.group, e.seed, i, *(f"{v:.6g}" for v in sigma), f"{rho:.6g}",
                        _setting(s.get("gamma")), _setting(s.get("t_l")), _setting(s.get("advance")),
                        int(e.diverged and i == len(e.sigma) - 1), shift.get("at_pass", ""), shift.get("kind", ""),
                        f"{shift['factor']:.4g}" if shift else ""])
    return buffer.getvalue()


def _setting(value: Any) -> str:
    if value is None:
        return ""
    values = np.atleast_1d(np.asarray(value, dtype=float))
    return ";".join(f"{v:.4g}" for v in values)


def write_outputs(document: dict[str, Any], out: Path) -> dict[str, Any]:
    from . import benchmark_figures

    out = Path(out)
    episodes = document.pop("_episodes")
    document["figures"] = [str(p) for p in benchmark_figures.draw(document, episodes, out)]
    write_text(out / "episodes.csv", episodes_csv(episodes))
    write_json(out / "benchmark.json", document)
    write_text(out / "benchmark.md", markdown(document))
    write_text(out / "benchmark.csv", csv_text(document))
    write_text(out / "headline.md", headline(document))
    return document


def run_and_write(config: Any, out: Path, log: Any = None, show_progress: bool = False) -> dict[str, Any]:
    """Run the track benchmark (``baselines.benchmark_tracks.TrackBenchmarkConfig``), analyse, write.

    `show_progress`: after the jobs' bar, one of the analysis (a step per row, then the figures and files)."""
    from .benchmark_tracks import run_benchmark

    raw = run_benchmark(config, log=log, show_progress=show_progress)
    # `with`: the bar is closed however this ends, so that Ctrl-C's message starts a line of its own
    with progress(len(raw["rows"]) + 1, "benchmark: analysis", show_progress) as bar:
        document = analyse(raw, on_row=ticker(bar))
        bar.set_description("benchmark: figures and files")
        return write_outputs(document, Path(out))
