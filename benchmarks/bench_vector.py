"""Throughput of the native vector environments and of SB3 training on them, each against a
reference measured in the same run (the machine's load changes between runs, so only the ratios
compare across runs; the script prints the load average too).

  ILC     ``ODV-ZPathILC-v0``: one single env (``gymnasium.make``, one core) against
          ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` for N = 1, 2, 8, 32
          (the N updates vectorised, the N passes in one batched kernel call on all cores);
          goal N = 8 >= 1.8x on 2 cores; and the same with ``workers=2`` for N = 2, 8, 32 (two
          shards of N/2 sub-envs on one thread each, shard 0 in this process and the other in a
          worker process: the bookkeeping on both cores too); and
          N = 2 with the batch kernel's old form (each pass on views of the batch arrays, whose
          state rows share cache lines: false sharing), to show what its per-pass copies buy; and
          N = 2 as SB3's ``SubprocVecEnv`` (``--vec-env subproc``, what training compares with) and
          N = 2 batched on one numba thread (what the batched form costs a sub-env). Then single,
          batched N = 2 and subproc N = 2 again on the kwargs SAC and PPO train on
          (``TrainConfig``'s ``env_kwargs``: ``train`` paths of different lengths), the training rows' guide.
  ZPATH   ``ODV-ZPath-v0``: one single env against the batched env with N = 64 (every period of
          the 64 in one jitted call); goal >= 3x.
  TRACK   ``ODV-ZPathILCTrack-v0`` on the shipped learned tuners' training kwargs (variant
          ``shared``: random train paths, so the sub-envs' passes differ in length): one single
          env against the batched env with N = 4 (the shipped PPO's) and 16, and N = 4 as SB3's
          ``SubprocVecEnv``.
  TRAIN   SB3 SAC and PPO training steps/s on ``ODV-ZPathILC-v0`` with the shipped hyperparameters
          (2 envs), and PPO on ``ODV-ZPathILCTrack-v0`` as the shipped tuners train (variant
          ``shared``, 4 envs) (``TRAINING``), with ``--vec-env batched`` against ``subproc`` and ``dummy``; evaluation and
          checkpoints out of the way, so the figure is environment plus learning. ``--repeats``
          runs of each, in turns; medians of the rates and of the paired ratios. Two rates per
          run: the steady one (first step to the end of learning: what a long run sees) and the
          whole run's (the run's own summary, which also counts the first reset -- in a fresh
          ``subproc`` worker that loads the compiled kernel -- and closing the envs: in short
          runs a large share, which flatters the in-process kinds; SAC's steady window starts past
          its ``learning_starts`` warm-up of random actions). And the share of the steady time
          spent collecting rollouts: only that part speeds up with the env, so the script prints
          how much faster than subproc's batched would have to collect for training to reach the
          goal's 1.5 x (Amdahl's law, ``needed_speedup``, with batched's own learning time), next
          to the ratio the env sections measured for the batched env against subproc's at the
          run's N on the run's env kwargs (random actions there, so a guide).

  KERNEL  ``odv_env.simulate_batch`` (8 passes a call, with its packing and noise drawing) on 2
          numba threads against 1: how far the batched passes scale on this machine's two cores
          (on a VM whose vCPUs share a host, under 2x); measured first, in the same run.

Steps per second count sub-env transitions (``Meter``: not resets, nor autoreset steps). The
environments of one comparison are measured in turns: 3 x ``--repeats`` rounds, each giving every
one a window of ``--seconds``/3, after a warm-up round that compiles the numba code; reported are
each one's median rate and the median of its per-round ratios to the single env (the host's speed
drifts during a run; measured in turns, the drift hits both sides of a ratio alike).
Usage: python benchmarks/bench_vector.py [--seconds 3] [--repeats 2] [--train-steps 2048]
       [--skip-train | --train-only] [--json]
"""

from __future__ import annotations

from baselines.threads import pin_threads

pin_threads(numba=False)  # before numpy loads: BLAS threads would only contend with the envs

import argparse  # noqa: E402
import os  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import odv_env  # noqa: E402,F401  (registers the ids)
from baselines.io import dumps  # noqa: E402
from sb3_clock import clock, rates  # noqa: E402

ILC, ZPATH = "ODV-ZPathILC-v0", "ODV-ZPath-v0"
TRACK = "ODV-ZPathILCTrack-v0"
TRAINING = {"sac": ("sac", ILC, None), "ppo": ("ppo", ILC, None), "ppo_track": ("ppo", TRACK, "shared")}
"""The training runs measured: (algorithm, env id, benchmark v2 training variant or None for the
id's defaults), each with its shipped hyperparameters (baselines/hyperparams)."""


def track_kwargs(split: str = "train") -> dict:
    """The env kwargs of ``TRAINING["ppo_track"]``'s variant, on which the shipped learned tuners
    train (``odv-ilc train --variant shared``)."""
    from baselines.selection import variant_env_kwargs

    return variant_env_kwargs(TRAINING["ppo_track"][2], split)


def _actions(space: gym.Space, rng: np.random.Generator, scale: float, shape: tuple[int, ...]) -> np.ndarray:
    return (scale * rng.uniform(-1.0, 1.0, shape + space.shape)).astype(np.float32)


class Meter:
    """Steps/s of one environment (``n`` None: ``gymnasium.make``; else ``make_vec`` with N = n),
    random actions, resets as episodes end; every call measures one window of about ``seconds``.

    A step is a transition: the single env's resets are not counted, and neither is a vector env's
    step of a sub-env that autoresets on it (Gymnasium's next-step autoreset: that sub-env resets and
    ignores its action). Counting those as steps made the batched ``ODV-ZPathILC-v0`` read 11/10 of
    its rate against the single env (episodes of 10 updates, none diverging in these runs; before
    2026-12-15's fifth session)."""

    autoresets = True  # next-step autoreset (Gymnasium); SB3 vector envs reset within the step

    def __init__(self, env_id: str, n: int | None, scale: float, **kwargs) -> None:
        self.n = n
        rng = np.random.default_rng(0)
        if n is None:
            self.env = gym.make(env_id, **kwargs)
            self.pool = _actions(self.env.action_space, rng, scale, (256,))
        else:
            self.env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
            self.pool = _actions(self.env.single_action_space, rng, scale, (16, n))
        self.env.reset(seed=0)
        self.steps = 0
        self.resetting = np.zeros(n or 1, dtype=bool)  # the sub-envs whose next step is a reset

    def step(self) -> int:
        """One step of the env (the single env resets when its episode ends); its transitions."""
        env, k = self.env, self.steps
        self.steps += 1
        if self.n is None:
            _, _, terminated, truncated, _ = env.step(self.pool[k % 256])
            if terminated or truncated:
                env.reset()
            return 1
        if not self.autoresets:
            env.step(self.pool[k % 16])
            return self.n
        _, _, terminated, truncated, _ = env.step(self.pool[k % 16])
        transitions = self.n - int(self.resetting.sum())
        self.resetting = np.logical_or(terminated, truncated)
        return transitions

    def close(self) -> None:
        self.env.close()  # a worker env's processes

    def window(self, seconds: float) -> float:
        start, steps, transitions = time.perf_counter(), 0, 0
        while True:
            transitions += self.step()
            steps += 1
            if steps % 4 == 0 and time.perf_counter() - start >= seconds:
                break
        return transitions / (time.perf_counter() - start)


class OldKernelMeter(Meter):
    """A batched env's steps/s with the batch kernel's old form swapped in for its windows (every
    pass on views of the batch arrays, ``bench_simulator._run_passes_on_views``): what the kernel's
    per-pass copies buy, measured in the same rounds."""

    def window(self, seconds: float) -> float:
        from bench_simulator import _run_passes_on_views

        from odv_env import kernel

        current, kernel.run_passes = kernel.run_passes, _run_passes_on_views
        try:
            return super().window(seconds)
        finally:
            kernel.run_passes = current


class SubprocMeter(Meter):
    """Steps/s of the ``--vec-env subproc`` env training uses (SB3's ``SubprocVecEnv``, one spawned
    worker per sub-env, ``baselines.train.make_vec_env``) with N = n: the env side of the training
    comparison: how much of the machine's cores two processes already use."""

    def __init__(self, env_id: str, n: int, scale: float, **kwargs) -> None:
        from baselines.train import make_vec_env

        self.n = n
        self.env = make_vec_env(env_id, n, 0, kwargs, "subproc")
        self.pool = _actions(self.env.action_space, np.random.default_rng(0), scale, (16, n))
        self.env.reset()  # SB3 vector envs reset finished sub-envs themselves: Meter's window just steps
        self.steps = 0

    autoresets = False


class KernelMeter:
    """Passes/s of ``odv_env.simulate_batch`` (8 Z-path passes a call) on ``threads`` numba threads:
    the batched passes' scaling from one core to two on this machine, measured in the same run."""

    def __init__(self, threads: int) -> None:
        import numba

        self.numba, self.threads = numba, threads
        self.trajectory = odv_env.zpath()

    def window(self, seconds: float) -> float:
        previous = self.numba.get_num_threads()
        self.numba.set_num_threads(self.threads)
        try:
            start, passes = time.perf_counter(), 0
            while passes == 0 or time.perf_counter() - start < seconds:
                odv_env.simulate_batch(self.trajectory, batch_size=8)
                passes += 8
            return passes / (time.perf_counter() - start)
        finally:
            self.numba.set_num_threads(previous)

    def close(self) -> None:
        pass


def interleaved(meters: dict[str, Meter], seconds: float, rounds: int) -> dict[str, dict[str, float]]:
    """Every meter measured in each of ``rounds`` rounds (after one warm-up round), in turn and in
    reversed order every other round, so a change in the machine's speed during the run hits them
    all alike; per meter the median rate and the median of its per-round ratios to the meter named
    "single". The meters are closed at the end."""
    per_round: dict[str, list[float]] = {name: [] for name in meters}
    names = list(meters)
    for r in range(rounds + 1):
        for name in names if r % 2 else names[::-1]:  # ABBA: a steady drift within a round cancels over two
            rate = meters[name].window(seconds / 4 if r == 0 else seconds)
            if r:
                per_round[name].append(rate)
    for meter in meters.values():
        meter.close()
    return {name: {"steps_per_s": float(np.median(v)),
                   "x_single": float(np.median(np.divide(v, per_round["single"])))} for name, v in per_round.items()}


GOAL_X_SUBPROC = 1.5
"""Issue 11's goal for SAC and PPO training: ``--vec-env batched`` at this many times subproc's steps/s."""


def needed_speedup(reference_s: float, collecting_s: float, rest_s: float, target: float) -> float:
    """Amdahl's law backwards, in seconds a step: how much faster than the reference run's
    ``collecting_s`` (of its ``reference_s``) a run must collect for it to run ``target`` times as
    fast, when the rest of its step (learning) takes ``rest_s`` (its own, measured: it need not be
    the reference's). inf where ``rest_s`` alone is more than ``reference_s / target``."""
    budget = reference_s / target - rest_s
    return collecting_s / budget if budget > 0 else math.inf


def train_rate(run: str, vec_env: str, steps: int) -> tuple[float, float, float]:
    """SB3 training steps/s of ``TRAINING[run]`` on the shipped hyperparameters: the whole run's
    (the run's own summary: learning, the first reset and closing the envs), the steady one (first
    step to the end of learning, past SAC's warm-up: what a long run sees), and the share of the
    steady time spent collecting rollouts."""
    from baselines import train
    from baselines.selection import variant_env_kwargs

    algo, env_id, variant = TRAINING[run]
    envs = {} if variant is None else {"env_kwargs": variant_env_kwargs(variant),
                                       "eval_env_kwargs": variant_env_kwargs(variant, "validation")}
    callback = clock()
    with tempfile.TemporaryDirectory() as out:
        config = train.TrainConfig(algo=algo, env_id=env_id, total_timesteps=steps, seed=0, out=out, vec_env=vec_env,
                                   eval_freq=10**9, checkpoint_freq=10**9, **envs)
        whole = float(train.train(config, progress_bar=False, callbacks=[callback])["steps_per_s"])
    return (whole, *rates(callback, f"{run}/{vec_env} in {steps} steps"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--train-steps", type=int, default=2048)
    only = parser.add_mutually_exclusive_group()
    only.add_argument("--skip-train", action="store_true", help="only the environments' rates")
    only.add_argument("--train-only", action="store_true", help="only the SB3 training rates")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    report: dict = {"load_average_start": os.getloadavg(), "cores": len(os.sched_getaffinity(0))}

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    rounds = max(1, args.repeats) * 3
    if not args.train_only:
        kernel = interleaved({"single": KernelMeter(1), "threads_2": KernelMeter(2)}, args.seconds / 3, rounds)
        report["kernel"] = kernel
        say(f"simulate_batch, 8 passes a call: 1 thread {kernel['single']['steps_per_s']:.0f} passes/s, 2 threads "
            f"{kernel['threads_2']['steps_per_s']:.0f} passes/s = {kernel['threads_2']['x_single']:.2f} x")
        meters = {"single": Meter(ILC, None, 1.0), **{f"batched_{n}": Meter(ILC, n, 1.0) for n in (1, 2, 8, 32)},
                  **{f"workers2_{n}": Meter(ILC, n, 1.0, workers=2) for n in (2, 8, 32)},
                  "oldkernel_2": OldKernelMeter(ILC, 2, 1.0), "subproc_2": SubprocMeter(ILC, 2, 1.0),
                  "onethread_2": Meter(ILC, 2, 1.0, num_threads=1)}
        ilc = interleaved(meters, args.seconds / 3, rounds)
        report["ilc"] = ilc
        say(f"ODV-ZPathILC-v0 single env: {ilc['single']['steps_per_s']:.1f} steps/s")
        for name, row in ilc.items():
            if name != "single":
                kind, n = name.split("_")
                label = {"batched": "batched", "workers2": "batched on 2 workers",
                         "oldkernel": "batched, the kernel's old form (views)",
                         "subproc": "SB3 SubprocVecEnv (train's --vec-env subproc)",
                         "onethread": "batched on one thread"}[kind]
                say(f"ODV-ZPathILC-v0 {label} N={n}: {row['steps_per_s']:.1f} steps/s = {row['x_single']:.2f} x single")
        report["env_x_subproc"] = ilc["batched_2"]["x_single"] / ilc["subproc_2"]["x_single"]
        say(f"so at N = 2 the batched env runs {report['env_x_subproc']:.2f} x subproc's env, and "
            f"{ilc['batched_2']['x_single'] / ilc['onethread_2']['x_single']:.2f} x itself on one thread")
        from baselines.train import TrainConfig

        kw = TrainConfig(algo=TRAINING["sac"][0]).env_kwargs  # what SAC and PPO train on: train paths of different lengths
        meters = {"single": Meter(ILC, None, 1.0, **kw), "batched_2": Meter(ILC, 2, 1.0, **kw),
                  "subproc_2": SubprocMeter(ILC, 2, 1.0, **kw)}
        ilc_train = interleaved(meters, args.seconds / 3, rounds)
        report["ilc_train"] = ilc_train
        say(f"ODV-ZPathILC-v0 on the training kwargs ({kw}) single env: {ilc_train['single']['steps_per_s']:.1f} "
            f"steps/s; batched N=2: {ilc_train['batched_2']['x_single']:.2f} x, SB3 SubprocVecEnv N=2: "
            f"{ilc_train['subproc_2']['x_single']:.2f} x")
        kw = track_kwargs()
        meters = {"single": Meter(TRACK, None, 1.0, **kw), **{f"batched_{n}": Meter(TRACK, n, 1.0, **kw) for n in (4, 16)},
                  "subproc_4": SubprocMeter(TRACK, 4, 1.0, **kw)}
        track = interleaved(meters, args.seconds / 3, rounds)
        report["track"] = track
        say(f"{TRACK} (training variant 'shared': random train paths of different lengths) single env: "
            f"{track['single']['steps_per_s']:.1f} steps/s; "
            + ", ".join(f"{'SB3 SubprocVecEnv' if name.startswith('subproc') else 'batched'} N={name.split('_')[1]}: "
                        f"{row['x_single']:.2f} x" for name, row in track.items() if name != "single"))
        zpath = interleaved({"single": Meter(ZPATH, None, 0.2), "batched_64": Meter(ZPATH, 64, 0.2)}, args.seconds / 3,
                            rounds)
        report["zpath"] = zpath
        say(f"ODV-ZPath-v0 single env: {zpath['single']['steps_per_s']:.0f} steps/s; batched N=64: "
            f"{zpath['batched_64']['steps_per_s']:.0f} steps/s = {zpath['batched_64']['x_single']:.2f} x")
    if not args.skip_train:
        report["train"] = {}
        kinds = ("batched", "subproc", "dummy")
        for run in TRAINING:  # a run's name: sac, ppo (ODV-ZPathILC-v0), ppo_track (the shipped tuners' training)
            runs: dict[str, dict[str, list[float]]] = {part: {kind: [] for kind in kinds}
                                                       for part in ("whole", "steady", "collecting")}
            for r in range(max(1, args.repeats)):  # in turns, as above: the host's drift hits every kind alike
                for kind in kinds if r % 2 else kinds[::-1]:
                    for part, value in zip(("whole", "steady", "collecting"), train_rate(run, kind, args.train_steps)):
                        runs[part][kind].append(value)
            report["train"][run] = {"collecting_share": {kind: float(np.median(v)) for kind, v in runs["collecting"].items()}}
            for part, label in (("steady", "steady (first step past any warm-up to the end of learning)"),
                                ("whole", "whole run (with the first reset and closing the envs)")):
                medians = {kind: float(np.median(v)) for kind, v in runs[part].items()}
                ratios = {f"batched_x_{kind}": float(np.median(np.divide(runs[part]["batched"], runs[part][kind])))
                          for kind in ("subproc", "dummy")}
                report["train"][run][part] = {**medians, **ratios}
                say(f"{run} training steps/s, {label}: batched {medians['batched']:.1f}, subproc {medians['subproc']:.1f} "
                    f"({ratios['batched_x_subproc']:.2f} x), dummy {medians['dummy']:.1f} "
                    f"({ratios['batched_x_dummy']:.2f} x)")
            share = report["train"][run]["collecting_share"]
            line = (f"{run} share of the steady time collecting rollouts (policy and env steps; the rest is learning): "
                    + ", ".join(f"{kind} {share[kind]:.0%}" for kind in kinds))
            steady = report["train"][run]["steady"]  # seconds a step: subproc's, and batched's learning
            needed = needed_speedup(1.0 / steady["subproc"], share["subproc"] / steady["subproc"],
                                    (1.0 - share["batched"]) / steady["batched"], GOAL_X_SUBPROC)
            report["train"][run]["env_needed_x_subproc"] = needed
            learning = ((1.0 - share["batched"]) / steady["batched"]) / ((1.0 - share["subproc"]) / steady["subproc"])
            report["train"][run]["learning_batched_x_subproc"] = learning
            line += f"; learning takes batched {learning:.2f} x subproc's time a step"
            line += (f"; so {GOAL_X_SUBPROC} x subproc's training rate needs collecting "
                     + (f"{needed:.2f} x as fast as subproc's" if math.isfinite(needed) else "to take no time at all")
                     + " (batched's learning time as measured)")
            section, batched, subproc = ("track", "batched_4", "subproc_4") if run == "ppo_track" else (
                "ilc_train", "batched_2", "subproc_2")  # the env of this run, on its kwargs, at its shipped N
            if section in report:
                env_x = report[section][batched]["x_single"] / report[section][subproc]["x_single"]
                line += f" (measured above: {env_x:.2f} x)"
            say(line)
    report["load_average_end"] = os.getloadavg()
    say(f"load average (1, 5, 15 min): start {report['load_average_start']}, end {report['load_average_end']}")
    if args.json:
        print(dumps(report, indent=2))  # strict JSON: an unreachable need (inf) is null
    return 0


if __name__ == "__main__":
    sys.exit(main())
