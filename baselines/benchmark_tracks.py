"""Benchmark v2: every tuner on every track, on fresh test scenarios (``docs/benchmark/protocol.md``).

``run_benchmark(config)`` plays, per track (``odv_env.tracks.TRACKS``), test scenarios 0..N-1
(stress: stress scenarios) with reset seed ``seed + scenario`` for: the untuned rules (pi-only,
paper), the rule families tuned per track (``baselines.tuning``'s cache), norm-optimal ILC, the
hindsight oracle constant (tuned on each test scenario itself) and the learned tuners (one policy
per variant and training seed, ``<policies>/ppo-<variant>/seed<k>/``). Jobs (a tuner on a track)
run in worker processes on every core, each deterministic in its inputs, so the numbers do not
depend on the number of workers. A failing job, Ctrl-C or a SIGTERM stops the other workers at
once (and a worker whose parent died ends with it). ``baselines.benchmark_report`` turns the
episodes into the statistics, tables, figures and episodes.csv.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from odv_env.tracks import TRACK_ENV_ID, TRACKS

from . import tuning
from .episodes import TrackEpisode, run_track, run_track_episode
from .io import read_json
from .parallel import cores, progress
from .policy_io import (POLICY_FORMAT, POLICY_JSON, POLICY_WEIGHTS, LoadedPolicy, PolicyFormatError, _read_document,
                        check_trained_on)
from .rules import FAMILIES, untuned
from .threads import pin_threads, pinned_for_children

POLICIES_DIR = Path(__file__).parent / "policies"
VARIANTS = ("ppo-shared", "ppo-per-axis", "ppo-shared-fine")
"""Learned variants (folders under policies/); the missing ones are left out. -fine: the second round."""


def tuner_name(variant: str) -> str:
    """A learned variant's name in the tables: ``rl-<variant>`` (learned tuners' names start with rl-)."""
    return f"rl-{variant}"

UNTUNED = ("pi-only", "paper")
TUNED = tuple(f for f in FAMILIES if f != "norm-optimal")
"""The families tuned at an equal budget: the candidates for "strongest rule"."""


@dataclass
class TrackBenchmarkConfig:
    """What the benchmark runs (defaults: the frozen protocol)."""

    scenarios: int = 16
    """Test (stress) scenarios per track: 0..N-1 (test: even interp, odd extrap)."""
    seed: int = 1000
    tracks: tuple[str, ...] = tuple(TRACKS)
    policies: Path = POLICIES_DIR
    variants: tuple[str, ...] = VARIANTS
    max_seeds: int | None = None
    oracle: bool = True
    oracle_evaluations: int = 12
    norm_optimal: bool = True
    tuned_rules: Path = tuning.CACHE
    reps: int = 2000
    """Bootstrap replications."""
    workers: int | None = None
    """Worker processes (None: every core)."""
    split: str | None = None
    """Play every track on this split instead of its test split (pipeline checks on ``validation``)."""
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("scenarios", "seed", "oracle_evaluations", "reps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "seed" else 1):
                raise ValueError(f"TrackBenchmarkConfig.{name} must be an int >= 1, got {value!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise ValueError(f"TrackBenchmarkConfig.workers must be None (every core) or an int >= 1, "
                             f"got {self.workers!r}")
        unknown = set(self.tracks) - set(TRACKS)
        if unknown:
            raise ValueError(f"unknown track(s) {sorted(unknown)}; the tracks are {list(TRACKS)}")
        repeated = sorted({t for t in self.tracks if list(self.tracks).count(t) > 1})
        if repeated:  # each copy would run every job again and count its episodes twice
            raise ValueError(f"track(s) {repeated} given more than once; name each track once")
        self.policies = Path(self.policies)

    @classmethod
    def quick(cls, **overrides: Any) -> "TrackBenchmarkConfig":
        """Every track small: 3 scenarios, 1 seed per variant, no oracle, no norm-optimal, 200 reps."""
        return cls(**{"scenarios": 3, "max_seeds": 1, "oracle": False, "norm_optimal": False, "reps": 200,
                      **overrides})


def check_policy_folder(folder: Path) -> None:
    """PolicyFormatError naming the file unless ``folder`` holds a readable policy.json (format and
    version) trained on the track env, beside its weights: cheap checks in this process, so a bad
    policy fails now rather than in a worker after the dearer jobs."""
    where = folder / POLICY_JSON
    trained_on = _read_document(where, POLICY_FORMAT).get("env_id", LoadedPolicy.env_id)  # load_policy's default
    check_trained_on(str(where), trained_on, TRACK_ENV_ID,
                     f", the track benchmark's env: evaluate it on its own (`odv-ilc evaluate {folder}`)")
    if not (folder / POLICY_WEIGHTS).is_file():
        raise PolicyFormatError(f"{where}: no {POLICY_WEIGHTS} beside it")


def policy_runs(config: TrackBenchmarkConfig) -> dict[str, list[Path]]:
    """Run folders per learned variant (``<policies>/<variant>/seed<k>/policy.json``), each checked
    by `check_policy_folder`; an error when there is none."""
    found = {}
    for variant in config.variants:
        for folder in sorted((config.policies / variant).glob("seed*")):
            if not (folder / "policy.json").is_file() and any((folder / n).exists() for n in ("model.zip",
                                                                                          "vecnormalize.pkl")):
                raise ValueError(f"{folder} holds a stable-baselines3 pickle run (model.zip, vecnormalize.pkl); the "
                                 "track benchmark reads safe policy folders only (loading a pickle runs its code): "
                                 f"`odv-ilc convert {folder} --trust-pickle` converts a run you trust")
        runs = sorted((p for p in (config.policies / variant).glob("seed*") if (p / "policy.json").is_file()),
                      key=lambda p: int(p.name[4:]) if p.name[4:].isdigit() else 0)
        if config.max_seeds is not None:
            runs = runs[:config.max_seeds]
        for folder in runs:
            check_policy_folder(folder)
        if runs:
            found[variant] = runs
    if not found:
        raise FileNotFoundError(2, f"no learned tuners in {config.policies} (expected <variant>/seed<k>/policy.json "
                                   f"for {', '.join(config.variants)}; `bash scripts/train_policies.sh` trains them)",
                                str(config.policies))
    return found


def training_summary(runs: dict[str, list[Path]]) -> list[dict[str, Any]]:
    """Per learned run: steps, training wall time and its chosen checkpoint's validation score."""
    out = []
    for variant, folders in runs.items():
        for folder in folders:
            summary = read_json(folder / "summary.json", "training summary") if (folder / "summary.json").exists() else {}
            history = read_json(folder / "eval.json", "evaluation history") if (folder / "eval.json").exists() else []
            best = min((h for h in history if isinstance(h, dict) and "validation_score" in h),
                       key=lambda h: h["validation_score"], default=None)
            out.append({"variant": variant, "run": folder.name, "steps": summary.get("num_timesteps"),
                        "wall_time_s": summary.get("wall_time_s"),
                        "chosen_checkpoint_steps": None if best is None else best["num_timesteps"],
                        "validation_score": None if best is None else best["validation_score"]})
    return out


def default_variant(runs: dict[str, list[Path]]) -> dict[str, Any]:
    """The shipped default: the variant whose chosen checkpoints have the lower mean validation score."""
    scores = {}
    for variant, folders in runs.items():
        best = []
        for folder in folders:
            history = read_json(folder / "eval.json", "evaluation history") if (folder / "eval.json").exists() else []
            values = [h["validation_score"] for h in history if isinstance(h, dict) and "validation_score" in h]
            if values:
                best.append(min(values))
        scores[variant] = float(np.mean(best)) if best else float("inf")
    best = min(scores, key=scores.get)
    return {"variant": best, "tuner": tuner_name(best), "validation_scores": scores}


# ------------------------------------------------------------------------------------------- jobs


def _init_worker(parent: int | None = None) -> None:
    """A worker's start. Its thread counts come from the environment it inherited (`run_jobs`):
    the spawned worker imported numpy and numba before this runs; `pin_threads` covers what
    reads the variables later. Ctrl-C (the whole process group) is the parent's to handle: it
    stops the workers itself. And the worker ends with its parent (`parent`, its pid)."""
    pin_threads()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked since its start (`_interrupts_held`)
    if parent is not None and _end_with_parent() and os.getppid() != parent:
        os._exit(1)  # the parent died before the kernel was told


def _end_with_parent() -> bool:
    """Have the kernel send this process SIGTERM when its parent dies (Linux's prctl
    PR_SET_PDEATHSIG), even by SIGKILL; False where that is not available (then the parent's
    cleanup is all there is)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0) == 0  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no libc, or one without prctl
        return False


def make_job_tuner(spec: tuple) -> tuple[Any, int | None]:
    """(tuner, training seed) from a picklable spec."""
    kind = spec[0]
    if kind == "untuned":
        return untuned(spec[1]), None
    if kind == "family":
        return FAMILIES[spec[1]].make(spec[2], spec[1]), None
    if kind == "policy":
        from .tuners import PolicyTuner

        return PolicyTuner.load(spec[1], spec[2]), int(spec[3])
    raise ValueError(f"unknown job kind {kind!r}")


def run_job(job: dict[str, Any]) -> list[TrackEpisode]:
    """One tuner on one track (or the oracle on one scenario): its episodes."""
    if job["spec"][0] == "oracle":
        return [oracle_episode(job["track"], job["split"], job["scenarios"][0], job["seed"], job["spec"][1],
                               job["spec"][2])]
    tuner, training_seed = make_job_tuner(job["spec"])
    return run_track(tuner, job["track"], job["split"], job["scenarios"], job["seed"], training_seed, workers=1)


def oracle_episode(track: str, split: str, scenario: int, seed: int, x0: Sequence[float], evaluations: int
                   ) -> TrackEpisode:
    """The hindsight oracle: a constant (γ, T_L) tuned on this test scenario itself (Nelder-Mead from
    the track's tuned constant, at most ``evaluations`` episodes, the start included)."""
    from scipy.optimize import minimize

    family = FAMILIES["constant"]
    best: list[Any] = [None]

    def score(x: np.ndarray) -> float:
        x = np.clip(x, [b[0] for b in family.bounds], [b[1] for b in family.bounds])
        e = run_track_episode(family.make(x, "oracle"), track, split, scenario, seed + scenario)
        e.settings = [{**s, "oracle_x": [float(v) for v in x]} for s in e.settings]
        if best[0] is None or e.final < best[0].final:
            best[0] = e
        return e.final

    minimize(score, np.asarray(x0, dtype=float), method="Nelder-Mead", bounds=family.bounds,
             options={"maxfev": max(evaluations, 1), "xatol": 1e-3, "fatol": 1e-5})
    return best[0]


def jobs_for(config: TrackBenchmarkConfig, tuned: dict[str, Any], runs: dict[str, list[Path]]) -> list[dict]:
    jobs = []
    for track_name in config.tracks:
        track = TRACKS[track_name]
        split, scenarios = config.split or track.test_split, list(range(config.scenarios))
        common = {"track": track_name, "split": split, "scenarios": scenarios, "seed": config.seed}
        for name in UNTUNED:
            jobs.append({**common, "name": name, "kind": "rule", "spec": ("untuned", name)})
        for family in TUNED:
            jobs.append({**common, "name": family, "kind": "rule",
                         "spec": ("family", family, tuning.tuned_for(tuned, track_name, family)["x"])})
        if config.norm_optimal:
            jobs.append({**common, "name": "norm-optimal", "kind": "reference",
                         "spec": ("family", "norm-optimal", tuning.tuned_for(tuned, "short", "norm-optimal")["x"])})
        if config.oracle:
            x0 = tuning.tuned_for(tuned, track_name, "constant")["x"]
            jobs += [{**common, "scenarios": [s], "name": "oracle", "kind": "oracle",
                      "spec": ("oracle", x0, config.oracle_evaluations)} for s in scenarios]
        for variant, folders in runs.items():
            for folder in folders:
                seed = int(folder.name[4:]) if folder.name[4:].isdigit() else 0
                jobs.append({**common, "name": tuner_name(variant), "kind": "learned",
                             "spec": ("policy", str(folder), tuner_name(variant), seed)})
    return jobs


def _cost(job: dict[str, Any]) -> float:
    """Rough relative cost, to start the dearest jobs first."""
    k = TRACKS[job["track"]].iterations
    weight = {"reference": 30.0, "oracle": 16.0}.get(job["kind"], 1.0)
    return k * len(job["scenarios"]) * weight


class Terminated(KeyboardInterrupt):
    """SIGTERM while the workers run: handled as Ctrl-C is (workers stopped; the CLI exits with 130)."""


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """Within the block, SIGTERM raises `Terminated` in the main thread, so the workers are stopped
    (by default the main process would die at once and leave them running); the previous handler
    after. Signals reach the main thread only: elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(signum: int, frame: Any) -> None:
        raise Terminated(f"terminated by signal {signum}")

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Within the block, SIGINT waits (blocked in this thread) until the block ends. The processes
    started in it begin with SIGINT blocked: a Ctrl-C while a worker imports, before
    `_init_worker` ignores it, would otherwise print a traceback from each worker."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel the jobs not started and end the running ones, so that an error or an interrupt
    surfaces now (leaving the pool as `with` does would wait for every job)."""
    from multiprocessing.connection import wait

    processes = list((pool._processes or {}).values())  # no public handle on the workers before 3.14
    for process in processes:
        process.terminate()
    # Wait on the sentinels, not join: the pool's own thread reaps the workers as they die, and a
    # second reaper would see them as alive (ECHILD) and kill a pid that is no longer ours.
    ended = set(wait([process.sentinel for process in processes], timeout=5))
    for process in processes:
        if process.sentinel not in ended:
            process.kill()
    pool.shutdown(wait=True, cancel_futures=True)  # the pool's thread has reaped them when this returns


def run_jobs(jobs: list[dict[str, Any]], workers: int | None, show_progress: bool) -> list[list[TrackEpisode]]:
    """Every job's episodes, in job order, on ``workers`` processes (spawned, one thread each)."""
    import multiprocessing

    workers = min(cores() if workers is None else workers, len(jobs))
    order = sorted(range(len(jobs)), key=lambda j: -_cost(jobs[j]))
    results: list[Any] = [None] * len(jobs)
    with progress(len(jobs), "benchmark: jobs (tuner x track)", show_progress) as bar:
        if workers <= 1:
            for j in order:
                results[j] = run_job(jobs[j])
                bar.update(1)
            return results
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker, initargs=(os.getpid(),))
        try:
            with _sigterm_interrupts():
                # Spawned workers import numpy (BLAS) and numba before any initializer runs: the
                # variables must be in the environment they start with. They start in submit.
                with pinned_for_children(), _interrupts_held():
                    futures = {pool.submit(run_job, jobs[j]): j for j in order}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.update(1)
        except BaseException:
            _stop(pool)
            raise
        pool.shutdown()
    return results


def run_benchmark(config: TrackBenchmarkConfig, log: Callable[[str], Any] | None = None,
                  show_progress: bool = False) -> dict[str, Any]:
    """Run every job; returns the raw document (episodes per row and the selection metadata) that
    ``baselines.benchmark_report.analyse`` turns into the results."""
    say = log or (lambda message: None)
    runs = policy_runs(config)
    tuned, stale = tuning.load_tuned(config.tuned_rules, say)
    default = default_variant(runs)
    say(f"benchmark: learned default {default['variant']} (validation {default['validation_scores']}); "
        f"{sum(len(v) for v in runs.values())} policies, {len(config.tracks)} tracks x {config.scenarios} scenarios")
    jobs = jobs_for(config, tuned, runs)
    results = run_jobs(jobs, config.workers, show_progress)
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for job, episodes in zip(jobs, results):
        key = (job["track"], job["name"])
        row = rows.setdefault(key, {"track": job["track"], "tuner": job["name"], "kind": job["kind"],
                                    "split": job["split"], "episodes": []})
        row["episodes"] += episodes
        if job["kind"] in ("rule", "reference") and job["spec"][0] == "family":
            entry = tuning.tuned_for(tuned, job["track"], job["spec"][1])
            row.update(params=entry["params"], validation_score=entry["validation_score"],
                       tuning={k: entry.get(k) for k in ("train_episodes", "validation_episodes", "wall_time_s")},
                       on_bound=tuning.on_bound(job["spec"][1], entry["x"]), tuned_on=entry["track"])
    strongest = {}
    for track in config.tracks:
        candidates = {f: tuning.tuned_for(tuned, track, f)["validation_score"] for f in TUNED}
        strongest[track] = min(candidates, key=candidates.get)
    return {"rows": list(rows.values()), "default_variant": default, "strongest_rule": strongest,
            "training": training_summary(runs),
            "rules_stale": stale, "config": {"scenarios": config.scenarios, "seed": config.seed,
                                             "tracks": list(config.tracks), "max_seeds": config.max_seeds,
                                             "oracle": config.oracle, "split_override": config.split, "oracle_evaluations": config.oracle_evaluations,
                                             "norm_optimal": config.norm_optimal, "reps": config.reps,
                                             "policies": {v: [_shown(p) for p in r] for v, r in runs.items()}}}


def _shown(path: Path) -> str:
    """A policy folder as the document shows it: relative to the repository when inside it."""
    root = POLICIES_DIR.parent.parent
    try:
        return str(Path(path).resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path)
