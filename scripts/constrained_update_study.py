"""Which constrained update: the measurements behind ODV-ZPathILC-v0's default (README, "The long run").

500 iterations of the paper's rule (γ 0.5 then 0.25, filtfilt twice, N = 60, advance 40) on the
Z-path, seed 0, for each way of constraining the update; prints σ per axis at iterations 50 and 500,
their ratio (20-pass means, iterations 41-60 and 481-500: one pass's σ moves ±3 % with the noise)
and max |u_ff| at 100 and 500, as a Markdown table. With --fast-paths it runs instead the fast
path with 160° reversals of tests/odv_env/test_constrained_learning.py on vehicles 1.5-1.7 times
heavier at 1.0-1.4 m/s, 50 iterations of a constant γ = 0.7, T_L = 0.145 s, for the constrained and
the paper's update: iterations run, σ_K/σ_0 per axis, max |u_ff|.
Usage: python scripts/constrained_update_study.py [--iterations 500] [--seed 0] [--fast-paths]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

import ilc
import odv_env
from odv_env import SimConfig, Trial, feedforward_bounds, kernel


@dataclass(frozen=True, eq=False)
class MaskedIncrement:
    """The alternative not taken: mask the *increment* after the filter (u_ff' = u_ff where masked)."""

    law: ilc.LSI2
    saturated: np.ndarray

    def update(self, u_ff: np.ndarray, u_fb: np.ndarray, dt: float = 0.01) -> np.ndarray:
        return np.where(self.saturated[:, None], u_ff, self.law.update(u_ff, u_fb, dt=dt))


def fast_reversal_script(speed: float = 1.2, leg_m: float = 4.0, reversal_deg: float = 160.0,
                         spin_deg: float = 30.0, legs: int = 4) -> str:
    """Straight legs at `speed` joined by `reversal_deg` turns of the direction of travel, spinning
    back and forth by `spin_deg` (the start at speed from rest and every reversal are infeasible)."""
    commands, x, y, heading, theta = [], 0.0, 0.0, 0.0, 0.0
    for i in range(legs):
        x += leg_m * math.cos(math.radians(heading))
        y += leg_m * math.sin(math.radians(heading))
        theta += spin_deg if i % 2 == 0 else -spin_deg
        commands.append(f"translatewithspin({x:.3f},{y:.3f},{speed},{theta:g});")
        heading += reversal_deg if i % 2 == 0 else -reversal_deg
    return " ".join(commands)


def fast_paths(seed: int, iterations: int = 50) -> None:
    import gymnasium as gym

    print("| mass factor | speed [m/s] | update | iterations run | σ_K/σ_0 x / y / θ | max\\|u_ff\\| |")
    print("|---:|---:|---|---:|---:|---:|")
    base = odv_env.VehicleParams()
    for mass in (1.5, 1.6, 1.7):
        config = SimConfig(vehicle=base.replace(mass_kg=mass * base.mass_kg,
                                                yaw_inertia_kg_m2=mass * base.yaw_inertia_kg_m2))
        for speed in (1.0, 1.2, 1.4):
            for update in ("constrained", "paper"):
                env = gym.make("ODV-ZPathILC-v0", script=fast_reversal_script(speed), config=config,
                               iterations=iterations, update=update)
                env.reset(seed=seed)
                u = env.unwrapped
                action = u.settings_to_action(0.7, 0.145)
                for i in range(iterations):
                    terminated = env.step(action)[2]
                    if terminated:
                        break
                s = u.history.sigma
                print(f"| {mass} | {speed} | {update} | {i + 1}{' (terminated)' if terminated else ''} | "
                      f"{' / '.join(f'{v:.2f}' for v in s[-1] / s[0])} | {np.abs(u.history[-1].u_ff).max():.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fast-paths", action="store_true")
    args = parser.parse_args()
    if args.fast_paths:
        fast_paths(args.seed)
        return
    k = args.iterations
    trajectory, config = odv_env.zpath(), SimConfig()
    bounds = feedforward_bounds(config)
    wheel, drive = kernel.SAT_WHEEL_SPEED, kernel.SAT_DRIVE_FORCE

    def run(edge: str, learner: ilc.Learner, flags: int = wheel, masked_increment: bool = False) -> ilc.History:
        trial = Trial(trajectory, config, seed=args.seed, saturation_flags=flags)
        rule = ilc.PaperRule(edge=edge)
        if not masked_increment:
            return ilc.run(trial, rule, k, shape=(trajectory.n, 3), learner=learner)
        history = ilc.Learner().start(trial, np.zeros((trajectory.n, 3)))
        for _ in range(k):
            saturated = history[-1].saturated
            step = ilc.Learner(law=lambda s: MaskedIncrement(s.law(), saturated), constraint=bounds)
            step.step(history, trial, rule.next_settings(history))
        return history

    rows = {
        "paper (unconstrained, odd ends)": run("odd", ilc.Learner()),
        "fitted ends only": run("fitted", ilc.Learner()),
        "projection onto the feedforward bounds": run("fitted", ilc.Learner(constraint=bounds)),
        "projection + mask on the increment (desaturated samples)": run(
            "fitted", ilc.Learner(), masked_increment=True),
        "projection + mask on the input, desaturated or drive-saturated samples": run(
            "fitted", ilc.Learner(constraint=bounds, mask_saturated=True), flags=wheel | drive),
        "projection + mask on the input, desaturated samples (default)": run(
            "fitted", ilc.Learner(constraint=bounds, mask_saturated=True)),
    }
    print(f"| update (Z-path, paper's rule, seed {args.seed}) | σ x / y / θ° at 50 | σ x / y / θ° at {k} "
          f"| σ {k} / σ 50 (20-pass means) | max\\|u_ff\\| at 100 / {k} |")
    print("|---|---:|---:|---:|---:|")
    for label, h in rows.items():
        s = h.sigma.copy()
        s[:, 2] = np.degrees(s[:, 2])
        ratio = s[k - 19:].mean(axis=0) / s[41:61].mean(axis=0)
        u_max = [float(np.max(np.abs(h[i].u_ff))) for i in (100, k)]

        def trio(v: np.ndarray, digits: int = 4) -> str:
            return " / ".join(f"{x:.{digits}f}" for x in v[:2]) + f" / {v[2]:.3f}"

        print(f"| {label} | {trio(s[50])} | {trio(s[k])} | {' / '.join(f'{x:.2f}' for x in ratio)} "
              f"| {u_max[0]:.2f} / {u_max[1]:.2f} |")


if __name__ == "__main__":
    main()
