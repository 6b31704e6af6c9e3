"""Where a batched ``ODV-ZPathILC-v0`` step's time goes: milliseconds per step in each of its parts.

The step of ``gymnasium.make_vec("ODV-ZPathILC-v0", num_envs=N, vectorization_mode="vector_entry_point")``
with random actions; the parts are timed by wrapping the functions that do them (the kernel call,
its packing, the sensor noise, the spectral features, the N updates, the records, the settings),
so the parts add up to a little less than the step (the rest is the step's own Python: infos,
observations). The kernel runs on all of numba's threads, everything else on the calling thread:
what a second core cannot help with is the step less the kernel. The wrappers cost a few
microseconds a call; the figures are for finding the expensive part, not for comparing with
other scripts' rates.

Usage: python benchmarks/bench_step_parts.py [--num-envs 8] [--steps 300] [--json]
"""

from __future__ import annotations

from baselines.threads import pin_threads

pin_threads(numba=False)  # before numpy loads: BLAS threads would only contend with the envs

import argparse  # noqa: E402
import collections  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from typing import Any, Callable  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import odv_env  # noqa: E402,F401  (registers the ids)
from odv_env import kernel, simulator, trial  # noqa: E402
from odv_env.envs import vector, zpath_ilc  # noqa: E402

PARTS: list[tuple[Any, str, str]] = [
    (kernel, "run_passes", "kernel (all threads)"),
    (trial, "run_batch", "kernel + packing"),
    (simulator, "draw_noise", "sensor noise"),
    (vector, "_features", "spectral features"),
    (vector.ilc, "next_feedforwards", "N LSI² updates"),
    (zpath_ilc.ZPathILCEnv, "_step_settings", "settings from actions"),
    (zpath_ilc.ZPathILCEnv, "_step_finish", "records, observations, rewards"),
    (zpath_ilc.ZPathILCEnv, "_reset_prepare", "autoresets (before the pass)"),
    (zpath_ilc.ZPathILCEnv, "_reset_finish", "autoresets (after the pass)"),
]


def _timed(function: Callable[..., Any], key: str, totals: collections.Counter) -> Callable[..., Any]:
    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - start

    return wrapper


def measure(num_envs: int, steps: int) -> dict[str, float]:
    """ms per step of the whole step and of each part, over ``steps`` steps after 10 of warm-up."""
    totals: collections.Counter = collections.Counter()
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in PARTS]
    for (owner, name, key), (_, _, function) in zip(PARTS, originals):
        setattr(owner, name, _timed(function, key, totals))
    try:
        env = gym.make_vec("ODV-ZPathILC-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
        rng = np.random.default_rng(0)
        actions = rng.uniform(-0.5, 0.5, (16, num_envs) + env.single_action_space.shape).astype(np.float32)
        env.reset(seed=0)
        for k in range(10):
            env.step(actions[k % 16])
        totals.clear()
        start = time.perf_counter()
        for k in range(steps):
            env.step(actions[k % 16])
        elapsed = time.perf_counter() - start
        env.close()
    finally:
        for owner, name, function in originals:
            setattr(owner, name, function)
    return {"step": 1e3 * elapsed / steps, **{key: 1e3 * totals[key] / steps for _, _, key in PARTS}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = measure(args.num_envs, args.steps)
    if args.json:
        print(json.dumps({"num_envs": args.num_envs, "ms_per_step": result}))
        return
    print(f"ODV-ZPathILC-v0 batched, N = {args.num_envs}: ms per step (per sub-env step: / {args.num_envs})")
    for key, ms in result.items():
        print(f"  {key:32s} {ms:7.3f}")


if __name__ == "__main__":
    main()
