"""Cost of one ODV-ZPathILC-v0 step (one LSI² update + one pass) against one simulate_pass, in one run.

Reports the best of several repeats (after a warm-up that compiles the kernel), single-threaded
(BLAS and numba pinned to one thread, as on one quiet core):
  - one default Z-path pass with simulate_pass (the reference);
  - one trial step with the paper's filter at T_L = 0.1 s and at T_L = 1 s, per step, and their
    ratios to each other and to the pass; steps per second.
The ILC-core targets: step(T_L = 1 s) <= 1.1 x step(T_L = 0.1 s) <= 1.5 x pass.
Usage: python benchmarks/bench_trial_step.py [--repeats 7] [--steps 20] [--json]
"""

from __future__ import annotations

import argparse
import json

from baselines.threads import pin_threads

pin_threads()  # before numpy and numba load: one core, no thread fights

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import odv_env  # noqa: E402
from bench_simulator import best_of  # noqa: E402  (this folder is on sys.path when a script in it runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=20, help="trial steps per repeat")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    trajectory = odv_env.zpath()
    odv_env.simulate_pass(trajectory, seed=0)  # compile
    env = gym.make("ODV-ZPathILC-v0", iterations=args.steps)
    u = env.unwrapped

    def steps(t_l: float) -> None:
        env.reset(seed=0)
        action = u.settings_to_action(0.25, t_l)
        for _ in range(args.steps):
            env.step(action)

    steps(0.1)  # warm-up
    pass_s = best_of(lambda: odv_env.simulate_pass(trajectory, seed=0), args.repeats)
    # a repeat also runs reset's feedback-only pass: take it out with the measured pass time
    step_short = (best_of(lambda: steps(0.1), args.repeats) - pass_s) / args.steps
    step_long = (best_of(lambda: steps(1.0), args.repeats) - pass_s) / args.steps
    result = {
        "pass_ms": 1e3 * pass_s,
        "step_t_l_0.1_ms": 1e3 * step_short,
        "step_t_l_1.0_ms": 1e3 * step_long,
        "step_long_over_short": step_long / step_short,
        "step_short_over_pass": step_short / pass_s,
        "step_long_over_pass": step_long / pass_s,
        "steps_per_s_t_l_1.0": 1.0 / step_long,
    }
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:24s} {value:9.3f}")


if __name__ == "__main__":
    main()
