"""The `odv-ilc` command line: reproduce the paper's LSI² results on the omni-directional vehicle,
tune the rule-based ILC schedules, train, evaluate and benchmark learned tuners of γ and T_L.

Also `python -m baselines`; both start in `baselines.entry`, which pins BLAS/OpenMP to one thread
before this module loads numpy.

Subcommands print a human summary, or with `--json` one JSON document on stdout (strict JSON:
NaN and infinities are null); progress and logs go to stderr. Files are written atomically under
`--out`. A user error (a bad path or file, a bad value, an output folder that cannot be written)
prints one line naming what and where and exits with status 2 (`--debug` shows the traceback
instead); Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import warnings
from pathlib import Path
from typing import Any, Callable, Sequence

from .cli_types import count_arg, model_count_arg, seed_arg
from .io import check_writable, dumps, remove_stale_temp_files
from .parallel import progress, ticker
from .zoo import algorithm_names

Handler = Callable[[argparse.Namespace], int]
USER_ERRORS = (OSError, ValueError)
"""What a user's input can cause: missing, unreadable or unwritable files (OSError) and bad values or
file contents (ValueError: the project's own errors, JSON, Z-commands, policy files)."""
TRUST_PICKLE_HELP = ("also load stable-baselines3's pickle-based files (model.zip, vecnormalize.pkl): loading "
                     "them runs any code they hold, so only for files you trust")


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _emit(args: argparse.Namespace, document: dict, summary: str) -> None:
    if args.json:
        print(dumps(document))
    else:
        print(summary)


def _show_progress(args: argparse.Namespace) -> bool:
    """A progress bar on stderr unless --no-progress, or --json (a machine reads the output)."""
    return not (getattr(args, "no_progress", False) or getattr(args, "json", False))


def _prepare_out(out: str | Path) -> Path:
    """The output folder, checked to be writable now (not after hours of work), with the temporary
    files of an interrupted earlier write removed."""
    folder = check_writable(out)
    remove_stale_temp_files(folder)
    return folder


def _warn_trust(args: argparse.Namespace) -> None:
    if getattr(args, "trust_pickle", False):
        _log(f"odv-ilc {args.command}: warning: --trust-pickle: pickle-based model files will be loaded, and any "
             "code in them runs; use it only for files you trust")


def cmd_reproduce(args: argparse.Namespace) -> int:
    from . import reproduce

    out = _prepare_out(args.out)
    _log(f"reproduce: Z-path, paper settings, {args.iterations} iterations; long run {args.long_iterations} "
         f"iterations (seed {args.seed})")
    result = reproduce.reproduce(seed=args.seed, iterations=args.iterations, long_iterations=args.long_iterations,
                                 show_progress=_show_progress(args))
    document = reproduce.write_outputs(result, out)
    _log(f"reproduce: wrote {args.out}/reproduce.json, reproduce.md and {len(document['figures'])} figures")
    _emit(args, document, reproduce.markdown_table(document) + "\n" + reproduce.long_run_table(document))
    return 0


TRAIN_SETTINGS = {"algo": "algo", "env": "env_id", "total_timesteps": "total_timesteps", "seed": "seed",
                  "n_envs": "n_envs", "hyperparams": "hyperparams_file", "eval_freq": "eval_freq",
                  "eval_episodes": "n_eval_episodes", "checkpoint_freq": "checkpoint_freq", "vec_env": "vec_env"}
"""train's options and the TrainConfig fields they set (left out: the default, or the run's own)."""


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from . import sensitivity

    out = _prepare_out(args.out)  # an unwritable --out is an error before any work
    rows = sensitivity.variants()
    _log(f"sensitivity: {len(rows)} variants (every estimate x0.8 and x1.25, the noise models), "
         f"{args.iterations} iterations of the paper's rule on the Z-path (seed {args.seed})")
    bar = None
    if not (args.no_progress or args.json):
        from tqdm import tqdm

        bar = tqdm(total=len(rows) * (args.iterations + 1), unit="pass", file=sys.stderr, desc="sensitivity")
    try:
        document = sensitivity.run_sensitivity(seed=args.seed, iterations=args.iterations,
                                               progress=bar.update if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    document = sensitivity.write_outputs(document, out)
    _log(f"sensitivity: wrote {args.out}/sensitivity.json, sensitivity.md and {len(document['figures'])} figures")
    _emit(args, document, sensitivity.markdown(document))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from .train import TrainConfig, read_run_config, resume_config, train

    given = {field: getattr(args, option) for option, field in TRAIN_SETTINGS.items()}
    if args.variant is not None:  # protocol v2: the track env, its training variant, validation selection
        from odv_env.tracks import TRACK_ENV_ID

        from .selection import variant_env_kwargs

        if given["env_id"] not in (None, TRACK_ENV_ID):
            raise ValueError(f"--variant trains on {TRACK_ENV_ID}; it takes no other --env")
        given.update(env_id=TRACK_ENV_ID, env_kwargs=variant_env_kwargs(args.variant),
                     eval_env_kwargs=variant_env_kwargs(args.variant, "validation"))
    if args.resume and read_run_config(args.out) is not None:
        config = resume_config(args.out, **given)  # the run's own algo and hyperparameters
    else:
        config = TrainConfig(out=args.out, **{k: v for k, v in given.items() if v is not None and k != "algo"},
                             algo=args.algo or "ppo")
    _log(f"train: {config.algo} on {config.env_id}, seed {config.seed} -> {args.out}"
         + (" (resume)" if args.resume else " (overwrite)" if args.overwrite else ""))
    try:
        with contextlib.redirect_stdout(sys.stderr):  # the progress bar and sb3's logs; stdout is the result's
            summary = train(config, resume=args.resume, overwrite=args.overwrite, progress_bar=_show_progress(args))
    except KeyboardInterrupt:
        return 130
    _emit(args, summary, f"trained {summary['num_timesteps']} steps in {summary['wall_time_s']:.1f} s "
                         f"({summary['steps_per_s'] or 0:.0f} steps/s); policy {summary['model']}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluate, tuners

    _warn_trust(args)
    factory = evaluate.env_factory(args.env) if args.env else None  # a bad --env: an error before any work
    best = None
    if args.tuner == "best-constant":
        best_result = evaluate.best_constant(cache=args.best_constant_cache, show_progress=_show_progress(args))
        best = (best_result["best"]["gamma"], best_result["best"]["t_l"])
    tuner = tuners.make_tuner(args.tuner, best, trust_pickle=args.trust_pickle)
    evaluate.check_trained_here(tuner, factory)
    split = args.split if factory is None else "custom"
    _log(f"evaluate: {tuner.name} on {split}{f' ({args.env})' if args.env else ''}, {args.episodes} episodes, "
         f"seed {args.seed}")
    with progress(args.episodes, f"evaluate {tuner.name}: episodes", _show_progress(args)) as bar:
        episodes = evaluate.evaluate(tuner, split, args.episodes, args.seed, args.iterations, factory,
                                     on_episode=ticker(bar))
    summary = evaluate.summarise(episodes, args.iterations)
    document = {"tuner": tuner.name, "split": split, **({"env": args.env} if args.env else {}), **summary,
                "episodes": evaluate.episodes_to_json(episodes)}
    lines = [f"{tuner.name} on {args.env or args.split} ({args.episodes} episodes, {args.iterations} iterations):"]
    for key in ("final_sigma", "auc", "iterations_to_half"):
        m = summary[key]
        lines.append(f"  {key:20s} {m['mean']:.4f}  95% CI [{m['ci95'][0]:.4f}, {m['ci95'][1]:.4f}]")
    lines.append(f"  diverged_share       {summary['diverged_share']:.2f}")
    _emit(args, document, "\n".join(lines))
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    if args.env is None and not args.rules_only:
        return _benchmark_tracks(args)
    from . import benchmark  # the single-split benchmark (v1): another plant (--env) or the rules alone

    _warn_trust(args)
    if args.rules_only and (args.policies is not None or args.max_seeds is not None):
        raise ValueError("--rules-only benchmarks the rule-based tuners alone: it takes no --policies or --max-seeds")
    make = benchmark.BenchmarkConfig.quick if args.quick else benchmark.BenchmarkConfig
    overrides = {k: v for k, v in {"test_scenarios": args.scenarios, "paper_episodes": args.paper_episodes,
                                   "seed": args.seed, "policies": args.policies and Path(args.policies),
                                   "max_seeds": args.max_seeds}.items() if v is not None}
    config = make(**overrides, rules_only=args.rules_only, trust_pickle=args.trust_pickle, env=args.env)
    learned = benchmark.load_learned_tuners(config, log=_log)  # bad or missing policies: an error now
    out = _prepare_out(args.out)
    raw = benchmark.run_benchmark(config, log=_log, out=out, learned=learned, workers=args.workers,
                                  show_progress=_show_progress(args))
    document = benchmark.write_outputs(raw, out)
    _log(f"benchmark: wrote {args.out}/benchmark.json, .md, .csv and {len(document['figures'])} figures")
    _emit(args, document, benchmark.markdown(document))
    return 0


def _benchmark_tracks(args: argparse.Namespace) -> int:
    """Benchmark v2 (docs/benchmark/protocol.md): every track, tuned rules, learned tuners, rliable statistics."""
    from . import benchmark_report, benchmark_tracks

    if args.paper_episodes is not None or args.trust_pickle:
        raise ValueError("--paper-episodes and --trust-pickle belong to the single-split benchmark (--env or "
                         "--rules-only); the track benchmark reads safe policy folders only")
    make = benchmark_tracks.TrackBenchmarkConfig.quick if args.quick else benchmark_tracks.TrackBenchmarkConfig
    overrides = {k: v for k, v in {"scenarios": args.scenarios, "seed": args.seed,
                                   "policies": args.policies and Path(args.policies), "max_seeds": args.max_seeds,
                                   "workers": args.workers,
                                   "tracks": args.tracks and tuple(args.tracks.split(","))}.items() if v is not None}
    overrides.update({"oracle": False} if args.no_oracle else {})
    config = make(**overrides)
    benchmark_tracks.policy_runs(config)  # missing policies: an error before anything is written
    document = benchmark_report.run_and_write(config, _prepare_out(args.out), _log, _show_progress(args))
    _log(f"benchmark: wrote {args.out}/benchmark.json, .md, .csv, episodes.csv and {len(document['figures'])} figures")
    _emit(args, document, benchmark_report.markdown(document))
    return 0


def cmd_tune_rules(args: argparse.Namespace) -> int:
    from . import tuning

    out = Path(args.out)
    tracks = tuple(args.tracks.split(",")) if args.tracks else tuning.TUNED_TRACKS
    families = tuple(args.families.split(",")) if args.families else None
    document = tuning.tune_rules(tracks, families, out=out, log=_log, show_progress=_show_progress(args),
                                 overwrite=args.overwrite)  # the old cache stays until the first family is tuned
    _emit(args, document, f"tuned {len(document['results'])} rule(s) -> {out}")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from . import sb3_runs

    _warn_trust(args)
    run = Path(args.run)
    out = Path(args.out) if args.out else run if run.is_dir() else run.parent  # a model .zip: its folder
    report = sb3_runs.convert_sb3_run(args.run, out, trust_pickle=args.trust_pickle, log=_log, algo=args.algo)
    _emit(args, report, f"converted {args.run} -> {out} ({report['algo']}; identical actions on "
                        f"{report['observations_checked']} observations)")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from . import sweep

    try:
        sweep.require_ray()
        config = sweep.load_config(args.config)
        sweep.require_ray(search=config.kind == "search")
        if args.num_cpus is not None:
            config.num_cpus = args.num_cpus
            config.validate()
    except (sweep.RayMissing, sweep.SweepError) as exc:
        _log(f"sweep: {exc}")
        return 2
    out = Path(args.out or Path("results/sweep") / config.name)
    _prepare_out(out)
    where = f"the Ray cluster at {args.address}" if args.address else "a local Ray"
    _log(f"sweep: {config.kind} {config.name!r} on {where} -> {out}" + (" (resume)" if args.resume else ""))
    try:
        # Ray Tune prints its progress on stdout: keep stdout for the result alone.
        with contextlib.redirect_stdout(sys.stderr):
            document = sweep.run_sweep(config, out, address=args.address, resume=args.resume, log=_log,
                                       show_progress=_show_progress(args))
    except sweep.SweepError as exc:
        _log(f"sweep: {exc}")
        return 2
    _log(f"sweep: wrote {out}/sweep.json, sweep.md and sweep.csv")
    _emit(args, document, sweep.markdown(document))
    if document["errors"]:
        _log(f"sweep: {len(document['errors'])} trial(s) failed; --resume retries them")
        return 1
    if document["unfinished"]:
        _log(f"sweep: interrupted with {len(document['unfinished'])} trial(s) unfinished; continue with "
             f"odv-ilc sweep {args.config} --out {out} --resume")
        return 130
    return 0


ENV_HELP = ("another trial-to-trial environment instead of the vehicle's: a registered Gymnasium id, "
            "MODULE:FACTORY or FILE.py:FACTORY (e.g. docs/examples/linear_plant.py:make); the factory takes "
            "ODV-ZPathILC-v0's keyword arguments (odv_env.wrappers.TrialToTrial does)")


def _first_paragraph(text: str) -> str:
    """The first paragraph of ``text`` (up to its first blank line) as one line."""
    return " ".join(text.strip().split("\n\n", 1)[0].split())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="odv-ilc", description=_first_paragraph(__doc__))
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, **kwargs: Any) -> argparse.ArgumentParser:  # `odv-ilc NAME --help` opens with its help
        return sub.add_parser(name, parents=[common], description=kwargs.get("help"), **kwargs)

    p = add("reproduce", help="the paper's Table 1 and figures on the default vehicle")
    p.add_argument("--seed", type=seed_arg, default=0, help="sensor-noise seed (pass i uses (seed, i))")
    p.add_argument("--iterations", type=count_arg, default=5, help="ILC iterations after the first run")
    p.add_argument("--long-iterations", type=count_arg, default=500, help="iterations of the long run")
    p.add_argument("--out", default="results/reproduce", help="folder for the JSON, Markdown and figures")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_reproduce)

    p = add("sensitivity", help="every estimated parameter x0.8 and x1.25: sigma_0 and sigma_5/sigma_0")
    p.add_argument("--seed", type=seed_arg, default=0, help="sensor-noise seed (pass i uses (seed, i))")
    p.add_argument("--iterations", type=count_arg, default=5, help="ILC iterations after the first run")
    p.add_argument("--out", default="results/sensitivity", help="folder for the JSON, Markdown and tornado figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (also off with --json)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(handler=cmd_sensitivity)

    p = add("train", help="train a learned tuner with stable-baselines3")
    p.add_argument("--algo", default=None, help="ppo (default), sac, a2c, td3, ddpg (and sb3-contrib's if installed)")
    p.add_argument("--env", default=None, help="Gymnasium id (default ODV-ZPathILC-v0)")
    p.add_argument("--total-timesteps", type=count_arg, default=None, help="default: the YAML's n_timesteps")
    p.add_argument("--seed", type=seed_arg, default=None, help="default 0")
    p.add_argument("--n-envs", type=count_arg, default=None, help="default: the YAML's n_envs")
    p.add_argument("--out", default="runs/ppo", help="run folder (a new or empty one, unless --resume/--overwrite)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true",
                      help="continue the run in --out from its newest checkpoint, with its config.json's algo and "
                           "hyperparameters (an empty or missing --out starts afresh)")
    mode.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument("--variant", default=None, choices=("shared", "per-axis"), help="benchmark v2: train on "
                   "ODV-ZPathILCTrack-v0 with this action variant, checkpoint chosen on validation (baselines.selection)")
    p.add_argument("--hyperparams", default=None, help="zoo-format YAML (default baselines/hyperparams/<algo>.yml)")
    p.add_argument("--eval-freq", type=count_arg, default=None, help="evaluate on `validation` every N steps (default 2000)")
    p.add_argument("--eval-episodes", type=count_arg, default=None, help="episodes per evaluation (default 10)")
    p.add_argument("--checkpoint-freq", type=count_arg, default=None, help="checkpoint every N steps (default 2000)")
    p.add_argument("--vec-env", choices=("batched", "subproc", "dummy"), default=None,
                   help="batched: the native vector env on all cores (the default for the three ids that have "
                        "one, ODV-ZPath-v0, ODV-ZPathILC-v0 and ODV-ZPathILCTrack-v0: fastest there, see the Speed "
                        "guide, docs/speed.md); subproc: a process per env; dummy: one after another (the default "
                        "for the other ids)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_train)

    p = add("evaluate", help="evaluate one tuner on a split")
    p.add_argument("--tuner", required=True,
                   help="paper, adaptive, design, plain-update, constant:GAMMA,T_L, best-constant, or a policy folder")
    p.add_argument("--split", default="test", choices=("paper", "train", "test"))
    p.add_argument("--env", default=None, help=ENV_HELP + "; --split is then not used")
    p.add_argument("--episodes", type=count_arg, default=20)
    p.add_argument("--seed", type=seed_arg, default=1000, help="episode e uses reset(seed=seed + e)")
    p.add_argument("--iterations", type=count_arg, default=10, help="K, updates per episode")
    p.add_argument("--best-constant-cache", default=None, help="JSON of a previous grid search")
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_evaluate)

    p = add("tune-rules", help="benchmark v2: tune every rule family per track (train search, validation pick)")
    p.add_argument("--out", default=str(Path(__file__).parent / "policies" / "tuned_rules.json"))
    p.add_argument("--tracks", default=None, help="comma-separated (default short,long,shift)")
    p.add_argument("--families", default=None, help="comma-separated (default all)")
    p.add_argument("--overwrite", action="store_true", help="re-tune everything (otherwise resume the cache)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_tune_rules)

    p = add("benchmark", help="benchmark v2: every track, tuned rules against learned tuners (rliable statistics)")
    p.add_argument("--quick", action="store_true",
                   help="every track small: 3 scenarios, 1 seed per variant, no oracle or norm-optimal (v1 with "
                        "--env/--rules-only: 5 test scenarios, 2 paper episodes)")
    p.add_argument("--env", default=None, help=ENV_HELP + "; runs the single-split benchmark (v1): its one split, "
                                                          "custom, has --scenarios episodes")
    p.add_argument("--scenarios", type=count_arg, default=None, help="scenarios per track (default 16; v1: 20)")
    p.add_argument("--tracks", default=None, help="comma-separated tracks (default short,long,shift,stress)")
    p.add_argument("--workers", type=count_arg, default=None, help="worker processes (default: every core)")
    p.add_argument("--no-oracle", action="store_true", help="leave out the hindsight oracle constant")
    p.add_argument("--paper-episodes", type=count_arg, default=None, help="paper-split episodes (default 5)")
    p.add_argument("--max-seeds", type=model_count_arg, default=None, help="models per algo (default all)")
    p.add_argument("--seed", type=seed_arg, default=None, help="noise seed base (default 1000)")
    p.add_argument("--policies", default=None, help="folder of <variant>/seed<k>/ runs (default: the shipped ones)")
    p.add_argument("--rules-only", action="store_true",
                   help="the single-split benchmark (v1) of the rule-based tuners alone")
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--out", default="results/benchmark")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_benchmark)

    p = add("convert", help="convert a stable-baselines3 run (model.zip, vecnormalize.pkl) to the safe format")
    p.add_argument("run", help="run folder with model.zip, vecnormalize.pkl and config.json (or a model .zip)")
    p.add_argument("--out", default=None,
                   help="folder for policy.json, policy.pt, vecnormalize.json (default: the run folder, or the "
                        "model .zip's folder)")
    p.add_argument("--trust-pickle", action="store_true",
                   help="required: converting reads the pickles, which runs any code they hold")
    p.add_argument("--algo", default=None, choices=algorithm_names(),
                   help="the model's algorithm: needed when no config.json lies beside the model (a plain "
                        "stable-baselines3 model.zip, then taken as trained on ODV-ZPathILC-v0 with its default "
                        "kwargs); checked against config.json's when there is one")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_convert)

    p = add("sweep", help="the benchmark matrix or a hyperparameter search as Ray Tune trials")
    p.add_argument("config", help="sweep YAML, or a shipped one by name: matrix, ppo_search, tiny")
    p.add_argument("--out", default=None, help="results and Tune experiment (default results/sweep/<name>)")
    p.add_argument("--address", default=None, help="join this Ray cluster ('auto', or the head's host:port); "
                                                   "default: start a local Ray")
    p.add_argument("--num-cpus", type=count_arg, default=None, help="CPUs of the local Ray (default all)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr (--json implies it)")
    p.set_defaults(handler=cmd_sweep)
    return parser


def describe_error(exc: BaseException) -> str:
    """One line naming what went wrong and where (the file, for an OSError)."""
    if isinstance(exc, OSError):
        text = exc.strerror or str(exc)
        if exc.filename and str(exc.filename) not in text:
            text = f"{text}: {exc.filename}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    with warnings.catch_warnings():
        # Warnings (a trusted pickle being loaded, ...) as one line each, like the errors.
        warnings.showwarning = lambda message, category, *rest, **kw: _log(f"odv-ilc {args.command}: warning: "
                                                                           f"{message}")
        try:
            return handler(args)
        except KeyboardInterrupt:
            _log(f"odv-ilc {args.command}: interrupted")
            return 130
        except USER_ERRORS as exc:
            if args.debug:
                raise
            _log(f"odv-ilc {args.command}: error: {describe_error(exc)}")
            return 2


if __name__ == "__main__":
    raise SystemExit(main())
