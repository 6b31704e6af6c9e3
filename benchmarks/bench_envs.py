"""Speed of the two environments against Gymnasium's CartPole-v1, measured in one run, on one core.

Reports steps per second, all through gymnasium.make (so with Gymnasium's default wrappers), resets
included as they come (each ODV-ZPathILC-v0 reset runs the feedback-only pass), best of repeats
after a warm-up that compiles (or loads) the numba code:
  - CartPole-v1 with random actions: the reference;
  - ODV-ZPath-v0 with random actions in [-0.2, 0.2]^3, and its ratio to CartPole (goal >= 0.3);
  - ODV-ZPathILC-v0 with the paper's settings (γ 0.5 then 0.25, filtfilt twice N = 60, advance
    40; goal >= 150 steps/s) and with uniformly random actions (T_L up to 1 s, i.e. boxcars up to
    N = 201, whose filtfilt in ilc costs more than the pass).
BLAS and numba are held to one thread (the "one core" of the goal).
Usage: python benchmarks/bench_envs.py [--seconds 2] [--repeats 3] [--json]
"""

from __future__ import annotations

from baselines.threads import pin_threads

pin_threads()  # before numpy and numba load: one core

import argparse  # noqa: E402
import os  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Callable  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import odv_env  # noqa: E402,F401  (registers the ids)


def steps_per_second(env: gym.Env, policy: Callable[[int], np.ndarray], seconds: float, repeats: int) -> float:
    """Best of `repeats` runs of about `seconds` each: steps / wall time, resets included."""
    best = 0.0
    for r in range(repeats):
        env.reset(seed=r)
        steps, i = 0, 0
        start = time.perf_counter()
        deadline = start + seconds
        while True:
            _, _, terminated, truncated, _ = env.step(policy(i))
            steps += 1
            i += 1
            if terminated or truncated:
                env.reset()
                i = 0
            if steps % 64 == 0 and time.perf_counter() >= deadline:
                break
        best = max(best, steps / (time.perf_counter() - start))
    return best


def random_policy(env: gym.Env, low: float = -1.0, high: float = 1.0, count: int = 8192, seed: int = 0):
    """Actions drawn beforehand, so that drawing them is not what gets timed."""
    shape = env.action_space.shape
    if shape == ():
        actions = np.random.default_rng(seed).integers(0, env.action_space.n, count).tolist()
    else:
        actions = np.random.default_rng(seed).uniform(low, high, (count,) + shape).astype(np.float32)
    return lambda i: actions[i % count]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    cartpole = gym.make("CartPole-v1")
    zpath = gym.make("ODV-ZPath-v0")
    ilc_env = gym.make("ODV-ZPathILC-v0")
    base = ilc_env.unwrapped
    paper = [base.settings_to_action(0.5, 0.295, 40), base.settings_to_action(0.25, 0.295, 40)]
    policies = {
        "cartpole": (cartpole, random_policy(cartpole)),
        "zpath": (zpath, random_policy(zpath, -0.2, 0.2)),
        "ilc_paper": (ilc_env, lambda i: paper[min(i, 1)]),
        "ilc_random": (ilc_env, random_policy(ilc_env)),
    }
    for env, policy in policies.values():  # warm-up: numba compile or cache load, first-call costs
        steps_per_second(env, policy, 0.2, 1)
    rates = {name: steps_per_second(env, policy, args.seconds, args.repeats) for name, (env, policy) in policies.items()}
    report = {
        "cpu_count": os.cpu_count(),
        "cartpole_steps_per_s": rates["cartpole"],
        "zpath_steps_per_s": rates["zpath"],
        "zpath_over_cartpole": rates["zpath"] / rates["cartpole"],
        "zpath_ilc_steps_per_s_paper_settings": rates["ilc_paper"],
        "zpath_ilc_steps_per_s_random_actions": rates["ilc_random"],
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"CartPole-v1:                       {rates['cartpole']:10.0f} steps/s (reference)")
        print(f"ODV-ZPath-v0:                      {rates['zpath']:10.0f} steps/s = "
              f"{report['zpath_over_cartpole']:.2f} x CartPole (goal >= 0.3)")
        print(f"ODV-ZPathILC-v0, paper settings:   {rates['ilc_paper']:10.1f} steps/s (goal >= 150)")
        print(f"ODV-ZPathILC-v0, random actions:   {rates['ilc_random']:10.1f} steps/s")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
