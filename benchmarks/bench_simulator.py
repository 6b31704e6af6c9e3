"""Speed of the vehicle simulator against Gymnasium's CartPole-v1, measured in one run.

Reports (best of several repeats, after a warm-up that compiles the kernel):
  - 3001 steps of CartPole-v1 through gymnasium.make (the reference);
  - one default Z-path pass (3001 control periods) with simulate_pass, and its ratio to the reference;
  - batched passes per second with simulate_batch on one thread and on all threads, and their ratio;
  - the same for the batch kernel alone (``odv_env.kernel.run_passes`` on arrays packed once, the
    state reset between calls): how the passes themselves scale, without simulate_batch's packing
    and noise drawing in Python; and the kernel's old form (each pass on views of the batch arrays)
    beside it, which shows what copying each pass's rows bought.
Usage: python benchmarks/bench_simulator.py [--repeats 7] [--batch 32] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numba
import numpy as np

import odv_env
from odv_env.kernel import run_periods


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def cartpole_3001_steps() -> None:
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, 3001)
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    env.close()


@numba.njit(parallel=True, nogil=True, error_model="numpy")
def _run_passes_on_views(n, ref_pose, ref_vel, u_ff, noise, p, wheel_pos, body, wheel, pi_integral,
                         out_true, out_meas, out_error, out_u_fb, out_command, out_angle, out_speed, out_saturation):
    """``kernel.run_passes`` as it was before it copied each pass's rows: every pass on views of the
    batch arrays, whose neighbouring state rows share cache lines (kept to measure the difference)."""
    for b in numba.prange(u_ff.shape[0]):
        m = n[b]
        run_periods(0, m, ref_pose[b, :m], ref_vel[b, :m], u_ff[b, :m], noise[b, :m], p[b], wheel_pos[b], body[b],
                    wheel[b], pi_integral[b], out_true[b, :m], out_meas[b, :m], out_error[b, :m], out_u_fb[b, :m],
                    out_command[b, :m], out_angle[b, :m], out_speed[b, :m], out_saturation[b, :m])


def kernel_only(trajectory, batch: int, threads: int, repeats: int, forms: dict) -> dict[str, tuple[float, float]]:
    """Best time of each of ``forms`` (name -> a ``kernel.run_passes`` form) on one thread and on
    ``threads``, all measured in turns on the arrays ``simulate_batch`` packs (captured once; the
    state arrays fresh for every call)."""
    from odv_env import kernel

    captured: list[np.ndarray] = []
    run_passes = kernel.run_passes
    kernel.run_passes = lambda *arrays: (captured.extend(np.array(a) for a in arrays), run_passes(*arrays))
    try:
        odv_env.simulate_batch(trajectory, batch_size=batch)
    finally:
        kernel.run_passes = run_passes

    def once(run) -> float:
        arrays = [a.copy() for a in captured]
        start = time.perf_counter()
        run(*arrays)
        return time.perf_counter() - start

    for run in forms.values():
        once(run)  # compile
    times: dict[tuple[str, int], list[float]] = {(name, t): [] for name in forms for t in (1, threads)}
    names = list(forms)
    for r in range(repeats):
        for name in names if r % 2 else names[::-1]:
            for t in (1, threads) if r % 2 else (threads, 1):
                numba.set_num_threads(t)
                times[name, t].append(once(forms[name]))
    numba.set_num_threads(threads)
    return {name: (min(times[name, 1]), min(times[name, threads])) for name in forms}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    trajectory = odv_env.zpath()
    odv_env.simulate_pass(trajectory)  # compile (or load the cache)
    odv_env.simulate_batch(trajectory, batch_size=2)
    cartpole_3001_steps()

    cartpole = best_of(cartpole_3001_steps, args.repeats)
    one_pass = best_of(lambda: odv_env.simulate_pass(trajectory), args.repeats)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    batch_1 = best_of(lambda: odv_env.simulate_batch(trajectory, batch_size=args.batch), max(2, args.repeats // 2))
    numba.set_num_threads(threads)
    batch_n = best_of(lambda: odv_env.simulate_batch(trajectory, batch_size=args.batch), max(2, args.repeats // 2))
    from odv_env import kernel

    forms = kernel_only(trajectory, args.batch, threads, max(2, args.repeats // 2),
                        {"copies": kernel.run_passes, "views": _run_passes_on_views})
    (kernel_1, kernel_n), (views_1, views_n) = forms["copies"], forms["views"]
    report = {
        "cpu_count": os.cpu_count(),
        "numba_threads": threads,
        "cartpole_3001_steps_s": cartpole,
        "zpath_pass_s": one_pass,
        "pass_over_cartpole": one_pass / cartpole,
        "batch_size": args.batch,
        "batch_passes_per_s_1_thread": args.batch / batch_1,
        f"batch_passes_per_s_{threads}_threads": args.batch / batch_n,
        "batch_speedup": batch_1 / batch_n,
        "kernel_passes_per_s_1_thread": args.batch / kernel_1,
        f"kernel_passes_per_s_{threads}_threads": args.batch / kernel_n,
        "kernel_speedup": kernel_1 / kernel_n,
        "kernel_on_views_speedup": views_1 / views_n,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"CartPole-v1, 3001 steps:        {1e3 * cartpole:8.2f} ms (reference)")
        print(f"Z-path pass (3001 periods):     {1e3 * one_pass:8.2f} ms = {one_pass / cartpole:.3f} x reference (goal <= 0.15)")
        print(f"batched passes, 1 thread:       {args.batch / batch_1:8.1f} passes/s")
        print(f"batched passes, {threads} threads:      {args.batch / batch_n:8.1f} passes/s = {batch_1 / batch_n:.2f} x (goal >= 1.8)")
        print(f"batch kernel alone, 1 thread:   {args.batch / kernel_1:8.1f} passes/s")
        print(f"batch kernel alone, {threads} threads:  {args.batch / kernel_n:8.1f} passes/s = {kernel_1 / kernel_n:.2f} x")
        print(f"  the same on views (the old form): {args.batch / views_n:8.1f} passes/s = {views_1 / views_n:.2f} x")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
