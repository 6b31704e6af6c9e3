"""Calibrate the free estimates of the vehicle model to the paper's Table 1, as a whole.

What is fitted (each in log space, within the plausible range given below; every other parameter
stays at its default in ``odv_env/params.py``): the free estimates of ``FREE``. What it is fitted
to: all 18 figures of Table 1 (σ of e_x, e_y, e_θ at iterations 0-5 of the paper's LSI² rule on the
Z-path), i.e. iteration 0 and the learning ratios of every axis. The residuals are

    r[i, axis] = w_i log( mean over seeds of σ_i,axis (model) / σ_i,axis (Table 1) ),

one per figure (a relative error; log so that the small late figures weigh as much as the large
early ones), with w_0 = √5 and w_i = 1 for i = 1..5, so that iteration 0 (the feedback-only pass)
weighs as much as the five learning iterations together; σ is averaged over the noise seeds
``--seeds`` (pass i of seed s seeded (s, i), as ``odv-ilc reproduce`` does, which runs seed 0),
and the fit minimises the sum of squares of the residuals:

1. a coarse search: ``--samples`` points of a scrambled Sobol sequence (seed 0, so the same points
   every time) over the box of the ranges in log space, all runs batched on all cores
   (``odv_env.run_ilc_batch``);
2. from the best of those points, ``scipy.optimize.least_squares`` (trust-region reflective, bounds =
   the ranges) with a forward-difference Jacobian whose columns are computed in one batch
   (relative step ``--step``: the figures are not smooth in the parameters at finer steps, since
   saturations switch on and off).

Output (``--out``, default ``docs/calibration``): ``calibration.json`` (the fitted values, their
ranges, the coarse search's best, the residuals per figure, the model's σ against Table 1 at the start and at
the end, and the goal check of the README) and ``calibration.md``. The defaults in ``params.py``
are the fitted values, rounded; rerunning this script reproduces them (same seeds, same numbers).

Usage: python scripts/calibrate.py [--seeds 0 1 2] [--samples 256] [--step 0.04] [--max-nfev 30]
       [--out docs/calibration] [--no-progress]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

import ilc
import odv_env
from odv_env import SimConfig
from odv_env.params import get_value, with_value

from baselines.reproduce import AXIS_KEYS as AXES, TABLE_1  # noqa: E402  (Table 1 has one home)
ITERATION_0_WEIGHT = 5 ** 0.5
"""Weight of iteration 0's three residuals: the feedback-only pass weighs as much as the five
learning iterations together (15 residuals), so that neither the calibration of the loop nor the
learning dominates the fit."""


@dataclass(frozen=True)
class Free:
    """One free estimate: how to read it from and set it on a config, its plausible range, and why."""

    name: str
    low: float
    high: float
    read: Callable[[SimConfig], float]
    apply: Callable[[SimConfig, float], SimConfig]
    why: str

    def value(self, config: SimConfig) -> float:
        return float(self.read(config))


def _outer(config: SimConfig, field: str, axes: tuple[int, ...], value: float) -> SimConfig:
    values = list(getattr(config.outer, field))
    for j in axes:
        values[j] = value
    return config.replace(outer=dataclasses.replace(config.outer, **{field: tuple(values)}))


def _gain(field: str, axes: tuple[int, ...], low: float, high: float, why: str) -> Free:
    label = "x,y" if axes == (0, 1) else "theta"
    return Free(f"outer.{field}[{label}]", low, high, lambda c: getattr(c.outer, field)[axes[0]],
                lambda c, v: _outer(c, field, axes, v), why)


def _field(path: str, low: float, high: float, why: str) -> Free:
    return Free(path, low, high, lambda c: get_value(c, path), lambda c, v: with_value(c, path, v), why)


FREE = (
    _gain("kp_per_s", (0, 1), 1.0, 8.0,
          "PI gains are not given; 1-8 s^-1 keeps the loop well below the wheels' ~10 Hz bandwidth"),
    _gain("kp_per_s", (2,), 1.0, 8.0, "as above, for θ"),
    _gain("ki_per_s2", (0, 1), 0.25, 16.0, "from a lazy integrator to the PI zero at the crossover"),
    _gain("ki_per_s2", (2,), 0.25, 16.0, "as above, for θ"),
    _field("vehicle.drive_force_max_n", 250.0, 1000.0,
           "stall force at the rim of a drive sized for this vehicle: 0.25-1 of the wheel's friction limit"),
    _field("vehicle.drive_no_load_speed_m_s", 2.5, 8.0,
           "above the 2 m/s command limit, below a motor wound for four times the speed"),
    _field("vehicle.steer_no_load_rate_rad_s", math.pi, 4.0 * math.pi,
           "180-720 deg/s: a design study found 90 deg/s made the corners erratic"),
    _field("sensor.position_noise_m", 0.002, 0.04, "odometry (mm) to a differential GPS fix (cm)"),
    _field("sensor.orientation_noise_rad", math.radians(0.005), math.radians(0.2), "0.005-0.2 deg: gyro/compass grade"),
)
"""The free estimates, in the order of the fitted vector."""


def configure(values: np.ndarray, base: SimConfig | None = None) -> SimConfig:
    config = base or SimConfig()
    for free, value in zip(FREE, values):
        config = free.apply(config, float(value))
    return config


class Model:
    """σ of the paper's learning run (iterations 0-5, mean over seeds) for many parameter vectors at once."""

    def __init__(self, seeds: list[int], iterations: int = 5, progress: bool = True) -> None:
        self.seeds, self.iterations = seeds, iterations
        self.trajectory = odv_env.zpath()
        self.evaluations = 0
        self.progress = progress

    def sigma(self, points: np.ndarray) -> np.ndarray:
        """(p, 6, 3) σ in m, m, degrees for p parameter vectors (the values, not logs)."""
        configs = [configure(x) for x in points for _ in self.seeds]
        seeds = [s for _ in points for s in self.seeds]
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(configs) * (self.iterations + 1), unit="pass", file=sys.stderr, leave=False)
        try:
            histories = odv_env.run_ilc_batch(self.trajectory, configs, ilc.PaperRule(), self.iterations,
                                              seeds=seeds, learner=ilc.Learner(),
                                              on_batch=bar.update if bar is not None else None)
        finally:
            if bar is not None:
                bar.close()
        self.evaluations += len(points)
        sigma = np.array([h.sigma if len(h) == self.iterations + 1 else np.full((self.iterations + 1, 3), np.inf)
                          for h in histories])
        sigma[..., 2] = np.degrees(sigma[..., 2])
        return sigma.reshape(len(points), len(self.seeds), self.iterations + 1, 3).mean(axis=1)

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """(p, 18) weighted log residuals against Table 1 (what the fit minimises)."""
        return weighted_residuals(self.sigma(points))


def weighted_residuals(sigma: np.ndarray) -> np.ndarray:
    """(..., 18): log(σ / Table 1) per figure, iteration 0's weighted by ITERATION_0_WEIGHT."""
    r = np.log(np.asarray(sigma) / TABLE_1)
    r[..., 0, :] *= ITERATION_0_WEIGHT
    return r.reshape(r.shape[:-2] + (-1,))


def weighted_cost(sigma: np.ndarray) -> float:
    """The fit's objective: the sum of squared weighted log residuals."""
    return float(np.sum(weighted_residuals(sigma) ** 2))


def _to_values(z: np.ndarray) -> np.ndarray:
    return np.exp(z)


def fit(model: Model, samples: int, step: float, max_nfev: int, log: Callable[[str], None]) -> dict:
    low = np.log([f.low for f in FREE])
    high = np.log([f.high for f in FREE])
    default = np.array([f.value(SimConfig()) for f in FREE])
    start_sigma = model.sigma(default[None])[0]

    # 1. coarse search: a scrambled Sobol sample of the log box (fixed seed: the same points every run)
    from scipy.stats import qmc

    unit = qmc.Sobol(d=len(FREE), scramble=True, seed=0).random(samples)
    points = low + unit * (high - low)
    log(f"calibrate: coarse search over {len(points)} points x {len(model.seeds)} seeds")
    costs = []
    chunk = 64
    for i in range(0, len(points), chunk):
        r = model.residuals(_to_values(points[i:i + chunk]))
        costs.extend(np.sum(np.where(np.isfinite(r), r, 1e3) ** 2, axis=1))
    best = int(np.argmin(costs))
    z0 = points[best]
    log(f"calibrate: best coarse point cost {costs[best]:.4f}: " + ", ".join(
        f"{f.name}={v:.4g}" for f, v in zip(FREE, _to_values(z0))))

    # 2. least squares from there, Jacobian columns in one batch
    cache: dict[bytes, np.ndarray] = {}

    def fun(z: np.ndarray) -> np.ndarray:
        key = np.asarray(z).tobytes()
        if key not in cache:
            cache[key] = model.residuals(_to_values(z[None]))[0]
        return cache[key]

    def jac(z: np.ndarray) -> np.ndarray:
        h = step * np.where(z + step <= high, 1.0, -1.0)
        shifted = z[None, :] + np.diag(h)
        r = model.residuals(_to_values(np.vstack([z[None], shifted])))
        cache[np.asarray(z).tobytes()] = r[0]
        return ((r[1:] - r[0]) / h[:, None]).T

    z_start = np.clip(z0, low + 1e-9, high - 1e-9)
    result = least_squares(fun, z_start, jac=jac, bounds=(low, high), method="trf", max_nfev=max_nfev, x_scale=1.0)
    z = result.x
    values = _to_values(z)
    sigma = model.sigma(values[None])[0]
    residual = np.log(sigma / TABLE_1)
    return {"values": values, "sigma": sigma, "residual": residual, "start_sigma": start_sigma,
            "grid_best": _to_values(z0), "grid_best_cost": float(costs[best]), "grid_points": len(points),
            "cost": weighted_cost(sigma), "start_cost": weighted_cost(start_sigma),
            "nfev": int(result.nfev), "status": int(result.status), "message": str(result.message),
            "at_bound": [bool(abs(zi - lo) < 1e-3 or abs(zi - hi) < 1e-3) for zi, lo, hi in zip(z, low, high)]}


def goal(sigma: np.ndarray) -> dict:
    """The README's goal: iteration 0 within 15 % (x, y) and 25 % (θ); σ₅/σ₀ within 0.1 of the paper's."""
    rel0 = sigma[0] / TABLE_1[0] - 1.0
    ratio = sigma[5] / sigma[0]
    paper_ratio = TABLE_1[5] / TABLE_1[0]
    ok0 = [abs(rel0[0]) <= 0.15, abs(rel0[1]) <= 0.15, abs(rel0[2]) <= 0.25]
    ok_ratio = list(np.abs(ratio - paper_ratio) <= 0.1)
    return {"iteration0_relative": dict(zip(AXES, map(float, rel0))), "iteration0_ok": dict(zip(AXES, map(bool, ok0))),
            "ratio5": dict(zip(AXES, map(float, ratio))), "paper_ratio5": dict(zip(AXES, map(float, paper_ratio))),
            "ratio5_ok": dict(zip(AXES, map(bool, ok_ratio))), "met": bool(all(ok0) and all(ok_ratio))}


def markdown(doc: dict) -> str:
    lines = ["## Calibration", "",
             f"Fitted to all 18 figures of Table 1 (log residuals, seeds {doc['seeds']} averaged); "
             f"cost (sum of squared weighted log residuals) {doc['start_cost']:.3f} at the defaults of "
             f"odv_env/params.py when this ran, "
             f"{doc['grid_best_cost']:.3f} at the best of {doc['grid_points']} coarse (Sobol) points, "
             f"{doc['cost']:.3f} fitted.", "",
             "| free estimate | range | fitted | why this range |", "|---|---|---:|---|"]
    for p in doc["parameters"]:
        bound = " (at its bound)" if p["at_bound"] else ""
        lines.append(f"| `{p['name']}` | {p['low']:.4g} – {p['high']:.4g} | {p['fitted']:.4g}{bound} | {p['why']} |")
    lines += ["", "| iter. | σ x model / paper [m] | σ y model / paper [m] | σ θ model / paper [deg] | residuals x / y / θ |",
              "|---:|---:|---:|---:|---:|"]
    for i, (m, p, r) in enumerate(zip(doc["sigma"], TABLE_1, doc["residual"])):
        lines.append(f"| {i} | {m[0]:.4f} / {p[0]:.4f} | {m[1]:.4f} / {p[1]:.4f} | {m[2]:.4f} / {p[2]:.4f} | "
                     f"{r[0]:+.3f} / {r[1]:+.3f} / {r[2]:+.3f} |")
    g = doc["goal"]
    lines += ["", "Goal (iteration 0 within 15 % in x, y and 25 % in θ; σ₅/σ₀ within 0.1 of the paper's): "
              + ("met." if g["met"] else "not met: " + ", ".join(
                  [f"iteration 0 {k} {100 * g['iteration0_relative'][k]:+.0f} %" for k in AXES if not g["iteration0_ok"][k]]
                  + [f"σ₅/σ₀ {k} {g['ratio5'][k]:.2f} against {g['paper_ratio5'][k]:.2f}" for k in AXES
                     if not g["ratio5_ok"][k]]))]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--samples", type=int, default=256, help="points of the coarse Sobol search")
    parser.add_argument("--step", type=float, default=0.04, help="finite-difference step in log space")
    parser.add_argument("--max-nfev", type=int, default=30, help="least-squares evaluations at most")
    parser.add_argument("--out", default="docs/calibration")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    def log(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    model = Model(args.seeds, progress=not args.no_progress)
    result = fit(model, args.samples, args.step, args.max_nfev, log)
    doc = {
        "seeds": args.seeds, "samples": args.samples, "step": args.step,
        "parameters": [{"name": f.name, "low": f.low, "high": f.high, "fitted": float(v), "grid_best": float(g),
                        "default_before": f.value(SimConfig()), "at_bound": b, "why": f.why}
                       for f, v, g, b in zip(FREE, result["values"], result["grid_best"], result["at_bound"])],
        "sigma": result["sigma"].tolist(), "residual": result["residual"].tolist(),
        "start_sigma": result["start_sigma"].tolist(), "table_1": TABLE_1.tolist(),
        "cost": result["cost"], "start_cost": result["start_cost"], "grid_best_cost": result["grid_best_cost"],
        "grid_points": result["grid_points"], "least_squares": {"nfev": result["nfev"], "status": result["status"],
                                                               "message": result["message"]},
        "evaluations": model.evaluations, "goal": goal(result["sigma"]),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "calibration.md").write_text(markdown(doc))
    print(markdown(doc))
    return doc


if __name__ == "__main__":
    main(sys.argv[1:])
