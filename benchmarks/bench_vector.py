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
          state rows share cache lines: false sharing), to show what its per-pass copies buy.
  ZPATH   ``ODV-ZPath-v0``: one single env against the batched env with N = 64 (every period of
          the 64 in one jitted call); goal >= 3x.
  TRAIN   SB3 SAC and PPO training steps/s on ``ODV-ZPathILC-v0`` with the shipped hyperparameters
          (2 envs) and ``--vec-env batched`` against ``subproc`` and ``dummy``; evaluation and
          checkpoints out of the way, so the figure is environment plus learning. ``--repeats``
          runs of each, in turns; medians of the rates and of the paired ratios.

  KERNEL  ``odv_env.simulate_batch`` (8 passes a call, with its packing and noise drawing) on 2
          numba threads against 1: how far the batched passes scale on this machine's two cores
          (on a VM whose vCPUs share a host, under 2x); measured first, in the same run.

Steps per second count sub-env steps, resets included as they come (next-step autoreset). The
environments of one comparison are measured in turns: 3 x ``--repeats`` rounds, each giving every
one a window of ``--seconds``/3, after a warm-up round that compiles the numba code; reported are
each one's median rate and the median of its per-round ratios to the single env (the host's speed
drifts during a run; measured in turns, the drift hits both sides of a ratio alike).
Usage: python benchmarks/bench_vector.py [--seconds 3] [--repeats 2] [--train-steps 1024]
       [--skip-train] [--json]
"""

from __future__ import annotations

from baselines.threads import pin_threads

pin_threads(numba=False)  # before numpy loads: BLAS threads would only contend with the envs

import argparse  # noqa: E402
import os  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import odv_env  # noqa: E402,F401  (registers the ids)

ILC, ZPATH = "ODV-ZPathILC-v0", "ODV-ZPath-v0"


def _actions(space: gym.Space, rng: np.random.Generator, scale: float, shape: tuple[int, ...]) -> np.ndarray:
    return (scale * rng.uniform(-1.0, 1.0, shape + space.shape)).astype(np.float32)


class Meter:
    """Steps/s of one environment (``n`` None: ``gymnasium.make``; else ``make_vec`` with N = n),
    random actions, resets as episodes end; every call measures one window of about ``seconds``."""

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

    def window(self, seconds: float) -> float:
        env, pool, start, steps = self.env, self.pool, time.perf_counter(), 0
        while True:
            if self.n is None:
                _, _, terminated, truncated, _ = env.step(pool[self.steps % 256])
                if terminated or truncated:
                    env.reset()
            else:
                env.step(pool[self.steps % 16])
            self.steps += 1
            steps += 1
            if steps % 4 == 0 and time.perf_counter() - start >= seconds:
                break
        return steps * (self.n or 1) / (time.perf_counter() - start)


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
    "single"."""
    rates: dict[str, list[float]] = {name: [] for name in meters}
    names = list(meters)
    for r in range(rounds + 1):
        for name in names if r % 2 else names[::-1]:  # ABBA: a steady drift within a round cancels over two
            rate = meters[name].window(seconds / 4 if r == 0 else seconds)
            if r:
                rates[name].append(rate)
    return {name: {"steps_per_s": float(np.median(v)),
                   "x_single": float(np.median(np.divide(v, rates["single"])))} for name, v in rates.items()}


def train_rate(algo: str, vec_env: str, steps: int) -> float:
    """SB3 training steps/s (the run's own summary) on the shipped hyperparameters."""
    from baselines import train

    with tempfile.TemporaryDirectory() as out:
        config = train.TrainConfig(algo=algo, total_timesteps=steps, seed=0, out=out, vec_env=vec_env,
                                   eval_freq=10**9, checkpoint_freq=10**9)
        return float(train.train(config, progress_bar=False)["steps_per_s"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--train-steps", type=int, default=1024)
    parser.add_argument("--skip-train", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    report: dict = {"load_average_start": os.getloadavg(), "cores": len(os.sched_getaffinity(0))}

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    rounds = max(1, args.repeats) * 3
    kernel = interleaved({"single": KernelMeter(1), "threads_2": KernelMeter(2)}, args.seconds / 3, rounds)
    report["kernel"] = kernel
    say(f"simulate_batch, 8 passes a call: 1 thread {kernel['single']['steps_per_s']:.0f} passes/s, 2 threads "
        f"{kernel['threads_2']['steps_per_s']:.0f} passes/s = {kernel['threads_2']['x_single']:.2f} x")
    meters = {"single": Meter(ILC, None, 1.0), **{f"batched_{n}": Meter(ILC, n, 1.0) for n in (1, 2, 8, 32)},
              **{f"workers2_{n}": Meter(ILC, n, 1.0, workers=2) for n in (2, 8, 32)},
              "oldkernel_2": OldKernelMeter(ILC, 2, 1.0)}
    ilc = interleaved(meters, args.seconds / 3, rounds)
    for meter in meters.values():
        meter.env.close()  # the workers' processes
    report["ilc"] = ilc
    say(f"ODV-ZPathILC-v0 single env: {ilc['single']['steps_per_s']:.1f} steps/s")
    for name, row in ilc.items():
        if name != "single":
            kind, n = name.split("_")
            label = {"batched": "batched", "workers2": "batched on 2 workers",
                     "oldkernel": "batched, the kernel's old form (views)"}[kind]
            say(f"ODV-ZPathILC-v0 {label} N={n}: {row['steps_per_s']:.1f} steps/s = {row['x_single']:.2f} x single")
    zpath = interleaved({"single": Meter(ZPATH, None, 0.2), "batched_64": Meter(ZPATH, 64, 0.2)}, args.seconds / 3,
                        rounds)
    report["zpath"] = zpath
    say(f"ODV-ZPath-v0 single env: {zpath['single']['steps_per_s']:.0f} steps/s; batched N=64: "
        f"{zpath['batched_64']['steps_per_s']:.0f} steps/s = {zpath['batched_64']['x_single']:.2f} x")
    if not args.skip_train:
        report["train"] = {}
        kinds = ("batched", "subproc", "dummy")
        for algo in ("sac", "ppo"):
            runs: dict[str, list[float]] = {kind: [] for kind in kinds}
            for r in range(max(1, args.repeats)):  # in turns, as above: the host's drift hits every kind alike
                for kind in kinds if r % 2 else kinds[::-1]:
                    runs[kind].append(train_rate(algo, kind, args.train_steps))
            rates = {kind: float(np.median(v)) for kind, v in runs.items()}
            ratios = {f"batched_x_{kind}": float(np.median(np.divide(runs["batched"], runs[kind])))
                      for kind in ("subproc", "dummy")}
            report["train"][algo] = {**rates, **ratios}
            say(f"{algo} training steps/s: batched {rates['batched']:.1f}, subproc {rates['subproc']:.1f} "
                f"({ratios['batched_x_subproc']:.2f} x), dummy {rates['dummy']:.1f} ({ratios['batched_x_dummy']:.2f} x)")
    report["load_average_end"] = os.getloadavg()
    say(f"load average (1, 5, 15 min): start {report['load_average_start']}, end {report['load_average_end']}")
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
