"""Throughput of the native vector environments and of SB3 training on them, each against a
reference measured in the same run (the machine's load changes between runs, so only the ratios
compare across runs; the script prints the load average too).

  ILC     ``ODV-ZPathILC-v0``: one single env (``gymnasium.make``, one core) against
          ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")`` for N = 1, 2, 8, 32
          (the N updates vectorised, the N passes in one batched kernel call on all cores);
          goal N = 8 >= 1.8x on 2 cores.
  ZPATH   ``ODV-ZPath-v0``: one single env against the batched env with N = 64 (every period of
          the 64 in one jitted call); goal >= 3x.
  TRAIN   SB3 SAC and PPO training steps/s on ``ODV-ZPathILC-v0`` with the shipped hyperparameters
          (2 envs) and ``--vec-env batched`` against ``subproc`` and ``dummy``; evaluation and
          checkpoints out of the way, so the figure is environment plus learning.

Steps per second count sub-env steps, resets included as they come (next-step autoreset), best
of ``--repeats`` runs of about ``--seconds`` each after a warm-up that compiles the numba code.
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


def single_rate(env_id: str, seconds: float, repeats: int, scale: float, **kwargs) -> float:
    """Steps/s of one ``gymnasium.make`` env, random actions, resets as episodes end."""
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(0)
    pool = _actions(env.action_space, rng, scale, (256,))
    best = 0.0
    for r in range(repeats + 1):  # the first run warms up
        env.reset(seed=r)
        steps, start = 0, time.perf_counter()
        while True:
            _, _, terminated, truncated, _ = env.step(pool[steps % 256])
            steps += 1
            if terminated or truncated:
                env.reset()
            if steps % 16 == 0 and time.perf_counter() - start >= seconds:
                break
        if r:
            best = max(best, steps / (time.perf_counter() - start))
    env.close()
    return best


def vector_rate(env_id: str, n: int, seconds: float, repeats: int, scale: float, **kwargs) -> float:
    """Sub-env steps/s of the native vector env with N = n (autoreset: resets included)."""
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    pool = _actions(envs.single_action_space, rng, scale, (16, n))
    best = 0.0
    for r in range(repeats + 1):
        envs.reset(seed=100 * r)
        steps, start = 0, time.perf_counter()
        while True:
            envs.step(pool[steps % 16])
            steps += 1
            if time.perf_counter() - start >= seconds:
                break
        if r:
            best = max(best, steps * n / (time.perf_counter() - start))
    envs.close()
    return best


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

    ilc_single = single_rate(ILC, args.seconds, args.repeats, 1.0)
    report["ilc"] = {"single": ilc_single}
    say(f"ODV-ZPathILC-v0 single env: {ilc_single:.1f} steps/s")
    for n in (1, 2, 8, 32):
        rate = vector_rate(ILC, n, args.seconds, args.repeats, 1.0)
        report["ilc"][f"batched_{n}"] = rate
        say(f"ODV-ZPathILC-v0 batched N={n}: {rate:.1f} steps/s = {rate / ilc_single:.2f} x single")
    zpath_single = single_rate(ZPATH, args.seconds, args.repeats, 0.2)
    zpath_64 = vector_rate(ZPATH, 64, args.seconds, args.repeats, 0.2)
    report["zpath"] = {"single": zpath_single, "batched_64": zpath_64}
    say(f"ODV-ZPath-v0 single env: {zpath_single:.0f} steps/s; batched N=64: {zpath_64:.0f} steps/s "
        f"= {zpath_64 / zpath_single:.2f} x")
    if not args.skip_train:
        report["train"] = {}
        for algo in ("sac", "ppo"):
            rates = {kind: train_rate(algo, kind, args.train_steps) for kind in ("batched", "subproc", "dummy")}
            report["train"][algo] = rates
            say(f"{algo} training steps/s: batched {rates['batched']:.1f}, subproc {rates['subproc']:.1f} "
                f"({rates['batched'] / rates['subproc']:.2f} x), dummy {rates['dummy']:.1f} "
                f"({rates['batched'] / rates['dummy']:.2f} x)")
    report["load_average_end"] = os.getloadavg()
    say(f"load average (1, 5, 15 min): start {report['load_average_start']}, end {report['load_average_end']}")
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
