"""The `odv-ilc` command line (also `python -m baselines`).

Subcommands print a human summary, or with `--json` one JSON document on stdout; progress and
logs go to stderr. Files are written atomically under `--out`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Callable, Sequence

Handler = Callable[[argparse.Namespace], int]


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _emit(args: argparse.Namespace, document: dict, summary: str) -> None:
    if args.json:
        print(json.dumps(document))
    else:
        print(summary)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from . import reproduce

    _log(f"reproduce: Z-path, paper settings, {args.iterations} iterations; long run {args.long_iterations} "
         f"iterations (seed {args.seed})")
    result = reproduce.reproduce(seed=args.seed, iterations=args.iterations, long_iterations=args.long_iterations)
    document = reproduce.write_outputs(result, Path(args.out))
    _log(f"reproduce: wrote {args.out}/reproduce.json, reproduce.md and {len(document['figures'])} figures")
    _emit(args, document, reproduce.markdown_table(document) + "\n" + reproduce.long_run_table(document))
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from . import sensitivity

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
    document = sensitivity.write_outputs(document, Path(args.out))
    _log(f"sensitivity: wrote {args.out}/sensitivity.json, sensitivity.md and {len(document['figures'])} figures")
    _emit(args, document, sensitivity.markdown(document))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    import os

    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(variable, "1")  # before numpy loads: the envs are the parallelism
    from .train import TrainConfig, train

    config = TrainConfig(algo=args.algo, env_id=args.env, total_timesteps=args.total_timesteps, seed=args.seed,
                         n_envs=args.n_envs, out=args.out, hyperparams_file=args.hyperparams,
                         eval_freq=args.eval_freq, n_eval_episodes=args.eval_episodes,
                         checkpoint_freq=args.checkpoint_freq, vec_env=args.vec_env)
    _log(f"train: {args.algo} on {args.env}, seed {args.seed} -> {args.out}" + (" (resume)" if args.resume else ""))
    try:
        with contextlib.redirect_stdout(sys.stderr):  # the progress bar and sb3's logs; stdout is the result's
            summary = train(config, resume=args.resume, progress_bar=not args.no_progress)
    except KeyboardInterrupt:
        return 130
    _emit(args, summary, f"trained {summary['num_timesteps']} steps in {summary['wall_time_s']:.1f} s "
                         f"({summary['steps_per_s'] or 0:.0f} steps/s); model {summary['model']}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluate, tuners

    best = None
    if args.tuner == "best-constant":
        best_result = evaluate.best_constant(cache=args.best_constant_cache)
        best = (best_result["best"]["gamma"], best_result["best"]["t_l"])
    tuner = tuners.make_tuner(args.tuner, best)
    _log(f"evaluate: {tuner.name} on {args.split}, {args.episodes} episodes, seed {args.seed}")
    episodes = evaluate.evaluate(tuner, args.split, args.episodes, args.seed, args.iterations)
    summary = evaluate.summarise(episodes, args.iterations)
    document = {"tuner": tuner.name, "split": args.split, **summary,
                "episodes": evaluate.episodes_to_json(episodes)}
    lines = [f"{tuner.name} on {args.split} ({args.episodes} episodes, {args.iterations} iterations):"]
    for key in ("final_sigma", "auc", "iterations_to_half"):
        m = summary[key]
        lines.append(f"  {key:20s} {m['mean']:.4f}  95% CI [{m['ci95'][0]:.4f}, {m['ci95'][1]:.4f}]")
    lines.append(f"  diverged_share       {summary['diverged_share']:.2f}")
    _emit(args, document, "\n".join(lines))
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from . import benchmark

    make = benchmark.BenchmarkConfig.quick if args.quick else benchmark.BenchmarkConfig
    overrides = {k: v for k, v in {"test_scenarios": args.scenarios, "paper_episodes": args.paper_episodes,
                                   "seed": args.seed, "policies": args.policies and Path(args.policies),
                                   "max_seeds": args.max_seeds}.items() if v is not None}
    config = make(**overrides)
    document = benchmark.write_outputs(benchmark.run_benchmark(config, log=_log, out=Path(args.out)), Path(args.out))
    _log(f"benchmark: wrote {args.out}/benchmark.json, .md, .csv and {len(document['figures'])} figures")
    _emit(args, document, benchmark.markdown(document))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import contextlib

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
    where = f"the Ray cluster at {args.address}" if args.address else "a local Ray"
    _log(f"sweep: {config.kind} {config.name!r} on {where} -> {out}" + (" (resume)" if args.resume else ""))
    try:
        # Ray Tune prints its progress on stdout: keep stdout for the result alone.
        with contextlib.redirect_stdout(sys.stderr):
            document = sweep.run_sweep(config, out, address=args.address, resume=args.resume, log=_log)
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


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="odv-ilc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("reproduce", help="the paper's Table 1 and figures on the default vehicle")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (pass i uses (seed, i))")
    p.add_argument("--iterations", type=_positive_int, default=5, help="ILC iterations after the first run")
    p.add_argument("--long-iterations", type=_positive_int, default=500, help="iterations of the long run")
    p.add_argument("--out", default="results/reproduce", help="folder for the JSON, Markdown and figures")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(handler=cmd_reproduce)

    p = sub.add_parser("sensitivity", help="every estimated parameter x0.8 and x1.25: sigma_0 and sigma_5/sigma_0")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (pass i uses (seed, i))")
    p.add_argument("--iterations", type=_positive_int, default=5, help="ILC iterations after the first run")
    p.add_argument("--out", default="results/sensitivity", help="folder for the JSON, Markdown and tornado figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (also off with --json)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document")
    p.set_defaults(handler=cmd_sensitivity)

    p = sub.add_parser("train", help="train a learned tuner with stable-baselines3")
    p.add_argument("--algo", default="ppo", help="ppo, sac, a2c, td3, ddpg (and sb3-contrib's if installed)")
    p.add_argument("--env", default="ODV-ZPathILC-v0", help="Gymnasium id")
    p.add_argument("--total-timesteps", type=_positive_int, default=None, help="default: the YAML's n_timesteps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=_positive_int, default=None, help="default: the YAML's n_envs")
    p.add_argument("--out", default="runs/ppo", help="run folder")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    p.add_argument("--hyperparams", default=None, help="zoo-format YAML (default baselines/hyperparams/<algo>.yml)")
    p.add_argument("--eval-freq", type=_positive_int, default=2000, help="evaluate on `test` every N steps")
    p.add_argument("--eval-episodes", type=_positive_int, default=10)
    p.add_argument("--checkpoint-freq", type=_positive_int, default=2000, help="checkpoint every N steps")
    p.add_argument("--vec-env", choices=("subproc", "dummy"), default="subproc")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_train)

    p = sub.add_parser("evaluate", help="evaluate one tuner on a split")
    p.add_argument("--tuner", required=True,
                   help="paper, adaptive, design, p-type, constant:GAMMA,T_L, best-constant, or a model path")
    p.add_argument("--split", default="test", choices=("paper", "train", "test"))
    p.add_argument("--episodes", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=1000, help="episode e uses reset(seed=seed + e)")
    p.add_argument("--iterations", type=_positive_int, default=10, help="K, updates per episode")
    p.add_argument("--best-constant-cache", default=None, help="JSON of a previous grid search")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_evaluate)

    p = sub.add_parser("benchmark", help="rule-based against learned tuning, with 95 %% intervals")
    p.add_argument("--quick", action="store_true", help="5 test scenarios, 2 paper episodes, 2 seeds per algo")
    p.add_argument("--scenarios", type=_positive_int, default=None, help="test scenarios (default 20)")
    p.add_argument("--paper-episodes", type=_positive_int, default=None, help="paper-split episodes (default 5)")
    p.add_argument("--max-seeds", type=_positive_int, default=None, help="models per algo (default all)")
    p.add_argument("--seed", type=int, default=None, help="noise seed base (default 1000)")
    p.add_argument("--policies", default=None, help="folder of <algo>/seed<k>/ runs (default: the shipped ones)")
    p.add_argument("--out", default="results/benchmark")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_benchmark)

    p = sub.add_parser("sweep", help="the benchmark matrix or a hyperparameter search as Ray Tune trials")
    p.add_argument("config", help="sweep YAML, or a shipped one by name: matrix, ppo_search, tiny")
    p.add_argument("--out", default=None, help="results and Tune experiment (default results/sweep/<name>)")
    p.add_argument("--address", default=None, help="join this Ray cluster ('auto', or the head's host:port); "
                                                   "default: start a local Ray")
    p.add_argument("--num-cpus", type=_positive_int, default=None, help="CPUs of the local Ray (default all)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=cmd_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    return handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
