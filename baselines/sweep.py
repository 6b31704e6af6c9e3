"""Sweeps on Ray Tune: the runner of the benchmark matrix and hyperparameter searches, here or on a cluster.

A sweep is a YAML file (its schema: `baselines.sweep_schema`; shipped examples in `baselines/sweeps/`) of
one of two kinds:

  matrix   tuners x training seeds: one trial per rule-based tuner (evaluation only) and one per
           (algo, training seed) that trains with `baselines.train.train` and is then evaluated;
  search   a hyperparameter search of one algo with Ray Tune's Optuna searcher over ranges of the
           zoo-format hyperparameters (`baselines/hyperparams/<algo>.yml`), `num_samples` trials.

Every training trial reports to Tune as it trains: every `evaluation.every` steps a stable-baselines3
callback evaluates the live policy on `evaluation.episodes` episodes of `evaluation.periodic_split`
(`validation` by default; never `test`, which training seals) and calls
`ray.tune.report` with the benchmark's metrics (`auc`, `final_sigma`, `diverged_share`,
`timesteps_total`). At the end each trial is evaluated exactly as `odv-ilc benchmark` evaluates a
tuner (scenarios 0..S-1 of each split, reset seeds `evaluation.seed + e`, K iterations) and reports
once more with `final = 1`. The search minimises the last reported `auc` (the mean over iterations
1..K of σ_i/σ_0 on `evaluation.split`, lower is better): the benchmark's own headline metric.

Results land in the benchmark's format: rows {"tuner", "split", "final_sigma": {"mean", "ci95"},
"auc", "iterations_to_half", "diverged_share", ...} built by `baselines.benchmark.result_row` and
written with `benchmark.markdown` / `benchmark.csv_text`, so a sweep's table and a local benchmark's
compare row by row.

Layout of the output folder `out` (it must be on a filesystem every node mounts, on a cluster):
  tune/                 the Ray Tune experiment (its state is what `resume` restores)
  runs/<algo>/seed<k>/  a matrix trial's training run (the benchmark's policies layout, so
                        `odv-ilc benchmark --policies <out>/runs` re-evaluates the models locally)
  runs/search/<trial>/  a search trial's run;  runs/rules/<tuner>/  a rule's evaluation
  sweep_config.json     the sweep as started;  sweep.json, sweep.md, sweep.csv  the results

Each trial asks Ray for `resources` ({"cpu": 1} by default) and runs single-threaded: its vector
env is a DummyVecEnv (the YAML's `n_envs` copies stepped in the trial's own process) and BLAS,
OpenMP, numba and torch use one thread, because the trials are the parallelism: subprocess envs or
thread pools inside a 1-CPU trial would only oversubscribe the cores Ray has handed out.

Ray is an optional extra (`pip install ".[ray]"`); this module imports it only when a sweep runs,
so loading and checking a sweep file works without it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

from . import benchmark
from .evaluate import (Episode, best_constant, episodes_to_json, evaluate, scenario_indices,
                       summarise)
from .io import write_json, write_text
from .policy_io import policy_env_kwargs
from .sweep_schema import (DOMAINS, INSTALL_HINT, LOCAL_ONLY_KEYS, RULE_TUNERS, SEARCH_METRIC, SEARCH_MODE, SPLITS,
                           SWEEPS_DIR, Evaluation, RayMissing, SweepConfig, SweepError, load_config, require_ray)
from .threads import pin_threads, pin_torch_threads, thread_variables
from .tuners import make_schedule_tuner

__all__ = [  # the schema's names stay importable from here
    "DOMAINS", "Evaluation", "INSTALL_HINT", "LOCAL_ONLY_KEYS", "RULE_TUNERS", "RayMissing", "SEARCH_METRIC",
    "SEARCH_MODE", "SPLITS", "SWEEPS_DIR", "SweepConfig", "SweepError", "load_config", "require_ray",
    "collect", "markdown", "run_sweep", "run_trial", "write_outputs",
]

# ----------------------------------------------------------------------------------------- the trials


def _cells(config: SweepConfig) -> list[dict[str, Any]]:
    """The matrix's trials: one per rule, one per (algo, training seed)."""
    rules = [{"name": rule, "tuner": rule} for rule in RULE_TUNERS if rule in config.rules]
    learned = [{"name": f"rl-{algo}/seed{seed}", "tuner": f"rl-{algo}", "algo": algo, "seed": seed}
               for algo in config.algos for seed in config.seeds]
    return rules + learned


def _run_folder(out: Path, cell: dict[str, Any]) -> Path:
    if "algo" not in cell:
        return out / "runs" / "rules" / cell["name"]
    if "trial" in cell:
        return out / "runs" / "search" / cell["trial"]
    return out / "runs" / cell["algo"] / f"seed{cell['seed']}"


def _metrics(episodes: Sequence[Episode], iterations: int) -> dict[str, float]:
    """The scalars reported to Tune: the benchmark's metrics, means over the episodes."""
    summary = summarise(episodes, iterations)
    return {"auc": summary["auc"]["mean"], "final_sigma": summary["final_sigma"]["mean"],
            "iterations_to_half": summary["iterations_to_half"]["mean"], "diverged_share": summary["diverged_share"]}


def _rule_episodes(name: str, split: str, count: int, ev: Evaluation,
                   best_pair: tuple[float, float] | None) -> list[Episode]:
    """A rule's episodes, exactly as `run_benchmark` plays them."""
    if name == "pi-only":
        return benchmark.pi_only_episodes(split, count, ev.seed, ev.iterations, workers=1)
    if name == "pi-ff":
        return [benchmark.pi_ff_episode(split, index, ev.seed + e, ev.iterations)
                for e, index in enumerate(scenario_indices(split, count))]
    return evaluate(make_schedule_tuner(name, best_pair), split, count, ev.seed, ev.iterations, workers=1)


def _live_tuner(model: Any, name: str, env_kwargs: dict[str, Any]) -> Any:
    """The policy being trained as a tuner (its current VecNormalize statistics, frozen while it plays)."""
    from . import policy_io
    from .tuners import PolicyTuner

    venv = model.get_vec_normalize_env()
    if venv is None or not venv.norm_obs:
        return PolicyTuner(name, model, env_kwargs=env_kwargs)
    # A copy of the statistics as the saved policy will hold them, so that the live evaluation and
    # the final one (of the saved policy) normalise alike.
    normalizer = policy_io.frozen_normalizer(policy_io.normalizer_state(venv), model.observation_space,
                                             model.action_space)
    return PolicyTuner(name, model, normalizer, env_kwargs)


def _report_callback(every: int, evaluate_model: Callable[[Any], dict[str, float]],
                     report: Callable[[dict[str, Any]], None]) -> Any:
    """A stable-baselines3 callback that evaluates the model every `every` steps and reports it."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TuneReport(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = every

        def _on_training_start(self) -> None:
            # A resumed run continues the schedule from its step count.
            self.next_at = (self.model.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next_at:
                report({**evaluate_model(self.model), "timesteps_total": int(self.model.num_timesteps), "final": 0})
                self.next_at += every
            return True

    return TuneReport()


def _train_cell(cell: dict[str, Any], config: SweepConfig, folder: Path, report: Callable[[dict[str, Any]], None]
                ) -> dict[str, Any]:
    """Train one trial's model into `folder`, reporting periodic evaluations; returns train's summary."""
    from .train import TrainConfig, load_hyperparams, train

    if config.kind == "matrix":
        overrides = config.hyperparams.get(cell["algo"], {})
    else:
        overrides = {**config.hyperparams, **cell["hyperparams"]}
    train_config = TrainConfig(algo=cell["algo"], env_id=config.env_id, total_timesteps=config.total_timesteps,
                               seed=cell["seed"], n_envs=config.n_envs, out=str(folder), vec_env="dummy",
                               hyperparams={**load_hyperparams(cell["algo"], config.env_id), **overrides},
                               checkpoint_freq=config.checkpoint_freq, n_eval_episodes=1).resolve()
    # train's own EvalCallback (sb3 rewards on random test scenarios) would repeat the work of the
    # Tune report, which evaluates with the benchmark's metric: push it past the end of training.
    train_config.eval_freq = train_config.total_timesteps * train_config.n_envs + 1
    env_kwargs = policy_env_kwargs(train_config.env_kwargs)
    ev = config.evaluation

    def evaluate_model(model: Any) -> dict[str, float]:
        tuner = _live_tuner(model, cell["tuner"], env_kwargs)
        return _metrics(evaluate(tuner, ev.periodic_split, ev.episodes, ev.seed, ev.iterations, workers=1),
                        ev.iterations)

    # A trial that Tune restarts (after an interruption, or on another node after its own was lost)
    # continues from its run's newest readable checkpoint instead of training from scratch; an
    # empty folder, or a run without a checkpoint yet, starts afresh.
    return train(train_config, resume=True, progress_bar=False,
                 callbacks=[_report_callback(ev.every, evaluate_model, report)])


def run_trial(trial_config: dict[str, Any]) -> None:
    """Ray Tune's trainable: one cell of the matrix, or one sample of the search."""
    pin_threads()  # the trial is the unit of parallelism: one thread for every pool inside it
    pin_torch_threads()
    from ray import tune

    from .tuners import PolicyTuner

    config = SweepConfig.from_dict(trial_config["sweep"])
    out = Path(trial_config["out"])
    ev = config.evaluation
    if config.kind == "matrix":
        cell = dict(trial_config["cell"])
    else:
        trial = tune.get_context().get_trial_id()
        cell = {"name": f"rl-{config.algo}-{_short_id(trial)}", "tuner": f"rl-{config.algo}", "algo": config.algo,
                "seed": config.seed, "trial": trial, "hyperparams": dict(trial_config["space"])}
    folder = _run_folder(out, cell)
    folder.mkdir(parents=True, exist_ok=True)
    steps = 0
    if "algo" in cell:
        steps = _train_cell(cell, config, folder, tune.report)["num_timesteps"]
        tuner = PolicyTuner.load(folder, cell["tuner"])
        episodes = {split: evaluate(tuner, split, count, ev.seed, ev.iterations, workers=1)
                    for split, count in ev.splits.items()}
    else:
        best_pair = tuple(trial_config["best_constant"]) if trial_config.get("best_constant") else None
        episodes = {split: _rule_episodes(cell["tuner"], split, count, ev, best_pair)
                    for split, count in ev.splits.items()}
    write_json(folder / "episodes.json",
               {"cell": cell, "episodes": {split: episodes_to_json(e) for split, e in episodes.items()}})
    tune.report({**_metrics(episodes[ev.split], ev.iterations), "timesteps_total": int(steps), "final": 1,
                 "name": cell["name"], "run": str(folder)})


def _short_id(trial_id: str) -> str:
    """`a1b2c_00003` -> `00003`: unique within the experiment, short enough for a table."""
    return trial_id.rsplit("_", 1)[-1]


def _trial_dirname_of(cell: dict[str, Any]) -> str:
    return cell["name"].replace("/", "_")


def _trial_dirname(trial: Any) -> str:
    cell = trial.config.get("cell")
    return _trial_dirname_of(cell) if cell else trial.trial_id


# ----------------------------------------------------------------------------------------- the driver


def _init_ray(address: str | None, num_cpus: int | None) -> None:
    import ray

    # Set in every worker before it starts, so that numpy/numba/torch pools come up single-threaded.
    runtime_env = {"env_vars": thread_variables()}
    if address:
        ray.init(address=address, runtime_env=runtime_env)
    else:
        # "local": always a fresh embedded instance, never a cluster that happens to run here.
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
                 runtime_env=runtime_env)


def _domain(spec: dict[str, list[Any]]) -> Any:
    from ray import tune

    (kind, args), = spec.items()
    if kind == "choice":
        return tune.choice(list(args))
    low, high = (float(a) for a in args)  # YAML reads 1e-5 (no dot) as a string
    if kind in ("randint", "lograndint"):
        return getattr(tune, kind)(int(low), int(high))
    return getattr(tune, kind)(low, high)


def _new_tuner(config: SweepConfig, out: Path, trainable: Any, callbacks: Sequence[Any], log: Callable[[str], None],
               show_progress: bool = True) -> Any:
    from ray import tune

    base = {"sweep": config.to_dict(), "out": str(out)}
    run_config = tune.RunConfig(storage_path=str(out), name="tune", callbacks=list(callbacks),
                                verbose=1 if show_progress else 0,  # Tune's status table is the sweep's progress
                                failure_config=tune.FailureConfig(max_failures=config.max_failures))
    if config.kind == "matrix":
        best = None
        if "best-constant" in config.rules:
            defaults = benchmark.BenchmarkConfig()
            log(f"sweep: best constant by grid search on train ({defaults.best_constant_episodes} scenarios)")
            result = best_constant(defaults.best_constant_episodes, seed=0, iterations=config.evaluation.iterations,
                                   cache=defaults.best_constant_cache, write_to=out / "best_constant.json")
            best = [result["best"]["gamma"], result["best"]["t_l"]]
        param_space = {**base, "best_constant": best, "cell": tune.grid_search(_cells(config))}
        tune_config = tune.TuneConfig(max_concurrent_trials=config.max_concurrent_trials,
                                      trial_name_creator=_trial_dirname, trial_dirname_creator=_trial_dirname)
    else:
        from ray.tune.search.optuna import OptunaSearch

        param_space = {**base, "space": {k: _domain(v) for k, v in config.space.items()}}
        searcher = OptunaSearch(metric=SEARCH_METRIC, mode=SEARCH_MODE, seed=config.search_seed)
        tune_config = tune.TuneConfig(search_alg=searcher, num_samples=config.num_samples,
                                      max_concurrent_trials=config.max_concurrent_trials,
                                      trial_name_creator=_trial_dirname, trial_dirname_creator=_trial_dirname)
    return tune.Tuner(trainable, param_space=param_space, tune_config=tune_config, run_config=run_config)


def _check_resumable(config: SweepConfig, out: Path) -> None:
    stored_file = out / "sweep_config.json"
    if not stored_file.exists():
        return
    stored = json.loads(stored_file.read_text())
    now = json.loads(json.dumps(config.to_dict()))  # tuples as lists, as stored
    changed = sorted(k for k in set(stored) | set(now) if k not in LOCAL_ONLY_KEYS and stored.get(k) != now.get(k))
    if changed:
        raise SweepError(f"{out} holds a sweep started with other settings ({', '.join(changed)}); resume it with "
                         f"the same file, or choose another --out")


def run_sweep(config: SweepConfig, out: str | os.PathLike, address: str | None = None, resume: bool = False,
              log: Callable[[str], None] | None = None, callbacks: Sequence[Any] = (),
              show_progress: bool = True) -> dict[str, Any]:
    """Run (or with `resume` continue) a sweep; returns the document also written to `out`.

    Without `address` it starts an embedded local Ray (`config.num_cpus` CPUs, default all) unless
    Ray is initialised already (then it uses that one); with `address` it joins that cluster.
    `callbacks` are Ray Tune callbacks (`ray.tune.Callback`) for the new experiment.
    """
    say = log or (lambda message: None)
    require_ray(search=config.kind == "search")
    config.check_hyperparams()  # a misspelled name fails here, not in every trial
    import ray
    from ray import tune

    out = Path(out).resolve()  # Tune wants an absolute storage path, and trials run elsewhere
    experiment = out / "tune"
    restoring = resume and tune.Tuner.can_restore(str(experiment))
    if restoring:
        _check_resumable(config, out)
    elif tune.Tuner.can_restore(str(experiment)) or (out / "runs").exists():
        raise SweepError(f"{out} holds a sweep already: pass --resume to continue it, or choose another --out")
    elif resume:
        say(f"sweep: nothing to resume in {out}; starting afresh")
    started = not ray.is_initialized()
    if started:
        _init_ray(address, config.num_cpus)
    try:
        trainable = tune.with_resources(run_trial, dict(config.resources))
        if restoring:
            say(f"sweep: resuming {experiment} (finished trials are kept, the others run)")
            tuner = tune.Tuner.restore(str(experiment), trainable, resume_errored=True)
        else:
            write_json(out / "sweep_config.json", config.to_dict())
            say(f"sweep: {config.kind} {config.name!r} -> {out}")
            tuner = _new_tuner(config, out, trainable, callbacks, say, show_progress)
        grid = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    document = collect(config, out, grid)
    write_outputs(document, out)
    return document


# ---------------------------------------------------------------------------------------- the results


def _load_episodes(folder: Path) -> dict[str, list[Episode]]:
    data = json.loads((folder / "episodes.json").read_text())
    return {split: [Episode(**e) for e in episodes] for split, episodes in data["episodes"].items()}


def _trial_name(config: SweepConfig, result: Any) -> str:
    """A trial's cell name (`rl-ppo/seed0`, `paper`) or search name (`rl-ppo-<trial id>`), also for a
    trial that never started (Tune then knows only its folder)."""
    folder = Path(result.path).name
    if config.kind == "matrix":
        return {_trial_dirname_of(cell): cell["name"] for cell in _cells(config)}.get(folder, folder)
    return f"rl-{config.algo}-{_short_id(folder)}"


def collect(config: SweepConfig, out: Path, grid: Any) -> dict[str, Any]:
    """The sweep's document from Tune's results: the rows of finished trials, and which did not finish."""
    trials, finished, errors, unfinished = [], {}, [], []
    for result in grid:
        name, metrics = _trial_name(config, result), result.metrics or {}
        if result.error is not None:
            status = "error"
            errors.append({"trial": name, "error": str(result.error).strip().splitlines()[-1][:500]})
        elif metrics.get("final") == 1:
            status = "finished"
            finished[name] = {"episodes": _load_episodes(Path(metrics["run"])),
                              "params": (result.config or {}).get("space")}
        else:
            status = "unfinished"
            unfinished.append(name)
        trials.append({"trial": name, "status": status, "run": metrics.get("run"),
                       "metrics": {k: metrics[k] for k in ("auc", "final_sigma", "diverged_share", "timesteps_total")
                                   if k in metrics},
                       **({"params": (result.config or {}).get("space")} if config.kind == "search" else {})})
    rows, comparisons = _rows(config, finished)
    document = {"kind": config.kind, "name": config.name, "rows": rows, "comparisons": comparisons,
                "complete": not errors and not unfinished, "unfinished": unfinished, "errors": errors,
                "trials": sorted(trials, key=lambda t: str(t["trial"])), "config": config.to_dict(),
                "experiment": str(out / "tune")}
    if config.kind == "search":
        done = [t for t in trials if t["status"] == "finished" and math.isfinite(t["metrics"].get("auc", math.nan))]
        if done:
            best = min(done, key=lambda t: t["metrics"]["auc"])
            document["best"] = {"trial": best["trial"], "params": best["params"], SEARCH_METRIC: best["metrics"]["auc"],
                                "metric": f"{SEARCH_METRIC} on {config.evaluation.split} ({SEARCH_MODE})"}
    return document


def _rows(config: SweepConfig, finished: dict[str, dict[str, Any]]) -> tuple[list[dict], list[dict]]:
    """Benchmark rows, per split in the benchmark's order: rules, then each learned tuner over its seeds."""
    it, rows, comparisons = config.evaluation.iterations, [], []
    for split in config.evaluation.splits:
        results: dict[str, Any] = {}
        for rule in RULE_TUNERS:
            if rule in finished:
                results[rule] = finished[rule]["episodes"][split]
        if config.kind == "matrix":
            for algo in config.algos:
                seeds = [finished[f"rl-{algo}/seed{s}"]["episodes"][split] for s in config.seeds
                         if f"rl-{algo}/seed{s}" in finished]
                if seeds:
                    results[f"rl-{algo}"] = seeds
        else:
            # One row per sampled configuration, best first by the search's metric.
            def score(name: str) -> float:
                value = summarise(finished[name]["episodes"][config.evaluation.split], it)["auc"]["mean"]
                return value if math.isfinite(value) else math.inf

            for name in sorted(finished, key=score):
                results[name] = [finished[name]["episodes"][split]]
        for name, result in results.items():
            row = benchmark.result_row(name, split, result, it)
            if config.kind == "search":
                row["params"] = finished[name]["params"]
            rows.append(row)
        comparisons += benchmark.compare(split, results, it)
    return rows, comparisons


def markdown(document: dict[str, Any]) -> str:
    """The benchmark's tables, then (for a search) each trial's hyperparameters."""
    text = benchmark.markdown(document)
    if not document["complete"]:
        text = (f"Incomplete sweep: {len(document['unfinished'])} unfinished, {len(document['errors'])} failed "
                f"trial(s); rows are over the finished ones.\n\n") + text
    if document["kind"] == "search":
        keys = sorted({k for t in document["trials"] for k in (t.get("params") or {})})
        lines = ["", "| trial | status | " + " | ".join(keys) + f" | {SEARCH_METRIC} |",
                 "|---|---|" + "---:|" * (len(keys) + 1)]
        for t in document["trials"]:
            params = t.get("params") or {}
            auc = t["metrics"].get("auc")
            lines.append(f"| {t['trial']} | {t['status']} | " + " | ".join(_fmt_param(params.get(k)) for k in keys)
                         + f" | {'–' if auc is None else f'{auc:.3f}'} |")
        text += "\n".join(lines) + "\n"
    return text


def _fmt_param(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "–" if value is None else str(value)


def write_outputs(document: dict[str, Any], out: Path) -> None:
    write_json(out / "sweep.json", document)
    write_text(out / "sweep.md", markdown(document))
    write_text(out / "sweep.csv", benchmark.csv_text(document))

