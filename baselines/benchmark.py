"""The benchmark: rule-based against learned tuning of LSI²-ILC, on held-out scenarios.

Rows (tuners), each on the `test` split (scenarios 0..S-1) and on the `paper` split (the Z-path,
P episodes of fresh sensor noise), every tuner on the same scenarios and noise:

  pi-only        no learning (γ = 0): the feedback-only error, pass after pass
  pi-ff          PI with the computed-torque feedforward, no learning
  paper          the paper's fixed rule          adaptive   the paper's heuristics (end of Sec. 3)
  design         the design procedure (Sec. 3)   best-constant  best constant (γ, T_L) on `train`
  plain-update   the plain update (eq. 3)        rl-<algo>  learned tuners, one model per training seed

Metrics (see `baselines.evaluate`): final_sigma, auc, iterations_to_half (mean, 95 % CI) and
diverged_share. A rule's interval is over scenarios; a learned tuner's is over training seeds (the
mean over scenarios for each seed, then a t-interval over the seeds), so that it includes the
variation between trainings. `comparisons` adds paired differences (learned minus rule, per
scenario, averaged over seeds) with their intervals: the test of "does it beat the rule".
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import ilc
import odv_env

from . import plots
from .evaluate import (ENV_ID, ITERATIONS, EnvFactory, Episode, best_constant, env_factory, evaluate,
                       scenario_indices, summarise)
from .io import write_json, write_text
from .parallel import map_ordered, progress, ticker
from .tuners import PolicyTuner, make_schedule_tuner

POLICIES_DIR = Path(__file__).parent / "policies"
RULES = ("paper", "adaptive", "design", "best-constant", "plain-update")
METRICS = ("final_sigma", "auc", "iterations_to_half")


@dataclass
class BenchmarkConfig:
    test_scenarios: int = 20
    paper_episodes: int = 5
    seed: int = 1000
    """Noise seeds: episode e uses reset(seed=seed + e); disjoint from training's."""
    iterations: int = ITERATIONS
    policies: Path = POLICIES_DIR
    algos: tuple[str, ...] = ("ppo", "sac")
    max_seeds: int | None = None
    best_constant_episodes: int = 8
    best_constant_cache: Path | None = POLICIES_DIR / "best_constant.json"
    rules_only: bool = False
    """Benchmark the rule-based tuners alone; otherwise a learned tuner must be found in `policies`."""
    trust_pickle: bool = False
    """Also load stable-baselines3's pickle-based runs (model.zip): only for runs you trust."""
    env: str | None = None
    """Another trial-to-trial environment (`baselines.evaluate.env_factory` spec) instead of the
    vehicle's: one split, "custom", of `test_scenarios` episodes (reset seeds from `seed`), the best
    constant searched on the same environment with seeds from 0 (disjoint), no pi-ff row."""

    def __post_init__(self) -> None:
        for name in ("test_scenarios", "paper_episodes", "iterations", "best_constant_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"BenchmarkConfig.{name} must be an int >= 1, got {value!r}")
        if self.max_seeds is not None and (isinstance(self.max_seeds, bool) or not isinstance(self.max_seeds, int)
                                           or self.max_seeds < 1):
            raise ValueError(f"BenchmarkConfig.max_seeds must be an int >= 1 or None (all), got {self.max_seeds!r}; "
                             "for the rules alone set rules_only")
        self.policies = Path(self.policies)

    @classmethod
    def quick(cls, **overrides: Any) -> "BenchmarkConfig":
        return cls(**{"test_scenarios": 5, "paper_episodes": 2, "max_seeds": 2, **overrides})


def pi_ff_episode(split: str, scenario: int, seed: int, iterations: int) -> Episode:
    """PI with the computed-torque feedforward on the episode's scenario and noise: no learning,
    so every iteration repeats the pass (σ_0 is the feedback-only pass, as for the others)."""
    env = gym.make(ENV_ID, split=split, scenario=scenario if split != "paper" else None, iterations=iterations)
    try:
        _, info = env.reset(seed=seed)
        base = env.unwrapped
        scenario_config = base.scenario.config
        config = scenario_config.replace(outer=dataclasses.replace(scenario_config.outer, computed_torque_ff=True))
        sigma_ff = [odv_env.simulate_pass(base.trajectory, config=config, seed=[base.noise_seed, i]).sigma()
                    for i in range(1, iterations + 1)]
    finally:
        env.close()
    first = info["sigma"]
    rows = [[first["x"], first["y"], first["theta_deg"]]] + [[s["x"], s["y"], s["theta_deg"]] for s in sigma_ff]
    return Episode("pi-ff", split, scenario, seed, rows)


def pi_only_episodes(split: str, episodes: int, seed: int, iterations: int,
                     factory: EnvFactory | None = None, workers: int | None = None,
                     on_episode: Any = None) -> list[Episode]:
    tuner = make_schedule_tuner("constant:0,0")
    tuner.name = "pi-only"
    return evaluate(tuner, split, episodes, seed, iterations, factory, workers, on_episode)


def learned_models(config: BenchmarkConfig) -> dict[str, list[Path]]:
    """Run folders of the learned tuners: <policies>/<algo>/seed<k>/ with a policy (policy.json; with
    `trust_pickle` also stable-baselines3's model.zip). Raises FileNotFoundError when there is none
    and the benchmark is not `rules_only` (a benchmark without them has no learned rows and no
    comparisons: it must not pass for a complete one)."""
    from .policy_io import POLICY_JSON, SB3_MODEL

    if config.rules_only:
        return {}
    hint = "; for the rule-based tuners alone use --rules-only"
    if not config.policies.is_dir():
        raise FileNotFoundError(2, f"no policies folder {config.policies} (expected <algo>/seed<k>/ runs){hint}",
                                str(config.policies))
    found = {}
    for algo in config.algos:
        runs = sorted(p for p in (config.policies / algo).glob("seed*")
                      if (p / POLICY_JSON).is_file() or (p / SB3_MODEL).is_file())
        if config.max_seeds is not None:
            runs = runs[:config.max_seeds]
        if runs:
            found[f"rl-{algo}"] = runs
    if not found:
        raise FileNotFoundError(2, f"no trained policies in {config.policies} (expected "
                                   f"{'/'.join(config.algos)}/seed<k>/{POLICY_JSON}){hint}", str(config.policies))
    return found


def _seed_summary(per_seed: list[list[Episode]], iterations: int) -> dict[str, Any]:
    """A learned tuner's row: means over all episodes, intervals over the per-seed means."""
    pooled = summarise([e for eps in per_seed for e in eps], iterations)
    for key in METRICS:
        means = []
        for eps in per_seed:
            values = np.array([e.metrics(iterations)[key] for e in eps])
            values = values[np.isfinite(values)]
            if values.size:
                means.append(values.mean())
        if len(means) >= 2:
            mean, ci = ilc.mean_ci(means)
            pooled[key].update({"ci95": [float(ci[0]), float(ci[1])], "n_seeds": len(means), "ci_over": "seeds"})
    return pooled


def result_row(name: str, split: str, result: list[Episode] | list[list[Episode]], iterations: int
               ) -> dict[str, Any]:
    """One row of the table: a rule's episodes, or a learned tuner's (`rl-` name) episodes per seed.
    `baselines.sweep` builds its rows with this too, so the two tables compare row by row."""
    learned = name.startswith("rl-")
    summary = _seed_summary(result, iterations) if learned else summarise(result, iterations)
    episodes = sum(len(eps) for eps in result) if learned else len(result)
    return {"tuner": name, "split": split, **summary, "episodes": episodes, "seeds": len(result) if learned else None}


def paired(learned: list[list[Episode]], rule: list[Episode], iterations: int, key: str = "final_sigma"
           ) -> dict[str, Any]:
    """Learned minus rule, per scenario (learned averaged over seeds); negative = learned better."""
    rule_values = np.array([e.metrics(iterations)[key] for e in rule])
    learned_values = np.array([[e.metrics(iterations)[key] for e in eps] for eps in learned]).mean(axis=0)
    diff = learned_values - rule_values
    mean, ci = ilc.mean_ci(diff)
    return {"metric": key, "mean_difference": float(mean), "ci95": [float(ci[0]), float(ci[1])],
            "learned_better_share": float(np.mean(diff < 0)), "n": int(diff.size),
            "significant": bool(ci[1] < 0 or ci[0] > 0)}


def compare(split: str, results: dict[str, Any], iterations: int) -> list[dict[str, Any]]:
    """Paired comparisons of every learned tuner (`rl-` names, episodes per seed) with the paper's
    rule and the best constant, where `results` has them."""
    return [{"learned": name, "rule": rule, "split": split, **paired(results[name], results[rule], iterations, key)}
            for name in results if name.startswith("rl-")
            for rule in ("paper", "best-constant") if rule in results
            for key in ("final_sigma", "auc")]


def load_learned_tuners(config: BenchmarkConfig, log: Any = None) -> dict[str, list[PolicyTuner]]:
    """Every learned tuner of the benchmark, loaded (one per training seed); see `learned_models`."""
    say = log or (lambda message: None)
    models = learned_models(config)
    missing = [algo for algo in config.algos if f"rl-{algo}" not in models]
    if models and missing:
        say(f"benchmark: no {', '.join(missing)} policies in {config.policies}; those rows are left out")
    return {name: [PolicyTuner.load(run, name, trust_pickle=config.trust_pickle) for run in runs]
            for name, runs in models.items()}


def run_benchmark(config: BenchmarkConfig, log: Any = None, out: Path | None = None,
                  learned: dict[str, list[PolicyTuner]] | None = None, workers: int | None = None,
                  show_progress: bool = False) -> dict[str, Any]:
    """Evaluate every tuner on both splits; returns the JSON document (rows, comparisons, details).
    `learned`: the tuners of `load_learned_tuners(config)`, if loaded already. Each tuner's
    episodes run on `workers` threads (None: every core), with the numbers of a sequential run;
    `show_progress`: a bar on stderr, one step per episode."""
    say = log or (lambda message: None)
    it = config.iterations
    factory = env_factory(config.env) if config.env is not None else None
    splits = {"custom": config.test_scenarios} if factory else {"test": config.test_scenarios,
                                                                 "paper": config.paper_episodes}
    # Every learned tuner is loaded first: a bad policy folder fails now, not after the rules have run.
    policies = load_learned_tuners(config, say) if learned is None else learned
    models = {name: [str(run) for run in runs] for name, runs in learned_models(config).items()}
    searched_on = (f"custom ({config.env}), {config.best_constant_episodes} episodes" if factory is not None else
                   f"train, {config.best_constant_episodes} scenarios")
    say(f"benchmark: best constant by grid search on {searched_on}")
    best = best_constant(config.best_constant_episodes, seed=0, iterations=it, cache=config.best_constant_cache,
                         write_to=None if out is None else Path(out) / "best_constant.json", factory=factory,
                         workers=workers, show_progress=show_progress)
    best_pair = (best["best"]["gamma"], best["best"]["t_l"])
    rows, comparisons, curves, schedules = [], [], {}, {}
    tuners_per_split = 1 + (factory is None) + len(RULES) + sum(len(t) for t in policies.values())
    # `with`: the bar is closed however this ends, so that Ctrl-C's message starts a line of its own
    with progress(sum(splits.values()) * tuners_per_split, "benchmark: episodes", show_progress) as bar:
        tick = ticker(bar)
        for split, count in splits.items():
            say(f"benchmark: {split} split, {count} episodes per tuner")
            results: dict[str, Any] = {"pi-only": pi_only_episodes(split, count, config.seed, it, factory, workers,
                                                                   tick)}
            if factory is None:  # the computed-torque feedforward is the vehicle's
                results["pi-ff"] = map_ordered(lambda job: pi_ff_episode(split, job[1], config.seed + job[0], it),
                                               list(enumerate(scenario_indices(split, count))), workers, tick)
            for name in RULES:
                results[name] = evaluate(make_schedule_tuner(name, best_pair), split, count, config.seed, it, factory,
                                         workers, tick)
            for name, tuners in policies.items():
                results[name] = [evaluate(tuner, split, count, config.seed, it, factory, workers, tick)
                                 for tuner in tuners]
            for name, result in results.items():
                learned = name.startswith("rl-")
                episodes = [e for eps in result for e in eps] if learned else result
                rows.append(result_row(name, split, result, it))
                curves[(split, name)] = np.mean([e.ratio_curve(it) for e in episodes], axis=0)
                if episodes[0].settings:
                    schedules[(split, name)] = [(float(np.mean([np.mean(e.settings[i]["gamma"]) for e in episodes
                                                                 if i < len(e.settings)])),
                                                 float(np.mean([np.mean(e.settings[i]["t_l"]) for e in episodes
                                                                if i < len(e.settings)])))
                                                for i in range(it)]
            comparisons += compare(split, results, it)
    return {"rows": rows, "comparisons": comparisons, "best_constant": best["best"],
            "config": {"test_scenarios": config.test_scenarios, "paper_episodes": config.paper_episodes,
                       "seed": config.seed, "iterations": it,
                       "models": models},
            "_curves": curves, "_schedules": schedules}


def _finite(value: Any) -> bool:
    """A number that is not NaN or infinite (strict JSON writes those as null)."""
    return isinstance(value, (int, float)) and math.isfinite(value)


def _fmt(metric: dict[str, Any]) -> str:
    if not isinstance(metric, dict) or not _finite(metric.get("mean")):
        return "–"
    lo, hi = metric["ci95"]
    if _finite(lo) and _finite(hi):
        return f"{metric['mean']:.3f} [{lo:.3f}, {hi:.3f}]"
    return f"{metric['mean']:.3f}"


def markdown(document: dict[str, Any]) -> str:
    lines = ["| split | tuner | final σ_K/σ_0 [95 % CI] | AUC [95 % CI] | iterations to half [95 % CI] | diverged |",
             "|---|---|---:|---:|---:|---:|"]
    for r in document["rows"]:
        lines.append(f"| {r['split']} | {r['tuner']} | {_fmt(r['final_sigma'])} | {_fmt(r['auc'])} | "
                     f"{_fmt(r['iterations_to_half'])} | {r['diverged_share']:.0%} |")
    if document["comparisons"]:
        lines += ["", "| split | learned − rule | metric | mean difference [95 % CI] | learned better on | significant |",
                  "|---|---|---|---:|---:|---|"]
        for c in document["comparisons"]:
            lines.append(f"| {c['split']} | {c['learned']} − {c['rule']} | {c['metric']} | {c['mean_difference']:+.3f} "
                         f"[{c['ci95'][0]:+.3f}, {c['ci95'][1]:+.3f}] | {c['learned_better_share']:.0%} of {c['n']} | "
                         f"{'yes' if c['significant'] else 'no'} |")
    return "\n".join(lines) + "\n"


def csv_text(document: dict[str, Any]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["split", "tuner", "episodes", "seeds"] + [f"{m}_{p}" for m in METRICS for p in ("mean", "lo", "hi")]
                    + ["diverged_share"])
    for r in document["rows"]:
        values = []
        for m in METRICS:
            values += [r[m]["mean"], *r[m]["ci95"]]
        writer.writerow([r["split"], r["tuner"], r["episodes"], r["seeds"] or ""] + values + [r["diverged_share"]])
    return buffer.getvalue()


def write_outputs(document: dict[str, Any], out: Path) -> dict[str, Any]:
    """Write benchmark.json, .md, .csv and the figures; returns the JSON part of the document."""
    out = Path(out)
    curves, schedules = document.pop("_curves"), document.pop("_schedules")
    figures = []
    for split in dict.fromkeys(s for s, _ in curves):  # the splits the benchmark ran, in its order
        split_curves = {name: c for (s, name), c in curves.items() if s == split}
        figures.append(plots.ratio_curves(out / f"learning_curves_{split}.png", split_curves,
                                          f"Learning curves, {split} split (mean over episodes)"))
        split_schedules = {name: v for (s, name), v in schedules.items() if s == split and name != "pi-only"}
        figures.append(plots.schedules_plot(out / f"schedules_{split}.png", split_schedules,
                                            f"γ and T_L chosen per iteration (mean over episodes), {split} split"))
    document["figures"] = [str(f) for f in figures]
    write_json(out / "benchmark.json", document)
    write_text(out / "benchmark.md", markdown(document))
    write_text(out / "benchmark.csv", csv_text(document))
    return document
