"""SB3 training steps/s of this tree's ``--vec-env batched`` against another source tree's
``--vec-env subproc``, in the same run.

Issue 11's training goal reads "≥ 1.5× today's steps/s with subproc on the same machine". Its
"today" can be read as this tree's subproc (``bench_vector.py`` measures that) or as the code the
goal was written against: commit 646a29e, before the ILC core's O(n) filter (a cheaper trial step)
and the vehicle model v2 (a dearer pass). This script measures the second reading: SAC and PPO on
``ODV-ZPathILC-v0`` with the shipped hyperparameters (2 envs; the same in both trees) and
``TrainConfig``'s env kwargs (the same too), each run a fresh process with its tree first on the
path, the three kinds in turns (ABBA); reported are the same steady rate as ``bench_vector.py``'s
(first step past SAC's warm-up to the end of learning), the medians of the runs and of the paired
ratios. A warm-up round of short runs first compiles each tree's numba cache (in the workers too).

The reference tree is a git worktree beside this one, using this virtualenv:

    git worktree add --detach /tmp/filing 646a29e
    python benchmarks/bench_train_trees.py --reference /tmp/filing [--repeats 2] [--train-steps 2048] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
THIS_TREE = HERE.parent
ALGOS = ("sac", "ppo")
KINDS = {"reference_subproc": "subproc", "subproc": "subproc", "batched": "batched"}
"""Each measured kind and its ``--vec-env``; the first runs in the reference tree, the others here."""
ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""BLAS/OpenMP pinned to one thread in every run (numba's pool left alone), as ``bench_vector.py``."""


def child(tree: str, algo: str, vec_env: str, steps: int) -> dict[str, float]:
    """One training run of ``tree``'s ``baselines.train`` (this process's path starts with it):
    its whole-run and steady rates and its share of collecting."""
    from sb3_clock import clock, rates

    from baselines import train

    if not Path(train.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise RuntimeError(f"imported {train.__file__}, not the tree {tree}")
    callback = clock()
    with tempfile.TemporaryDirectory() as out:
        config = train.TrainConfig(algo=algo, total_timesteps=steps, seed=0, out=out, vec_env=vec_env,
                                   eval_freq=10**9, checkpoint_freq=10**9)
        whole = float(train.train(config, progress_bar=False, callbacks=[callback])["steps_per_s"])
    steady, collecting = rates(callback, f"{tree} {algo}/{vec_env} in {steps} steps")
    return {"whole": whole, "steady": steady, "collecting": collecting}


def run(tree: Path, algo: str, vec_env: str, steps: int) -> dict[str, float]:
    """``child`` in a fresh process with ``tree`` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree), **{name: "1" for name in ONE_THREAD}}
    done = subprocess.run([sys.executable, __file__, "--child", str(tree), algo, vec_env, str(steps)],
                          env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{tree} {algo}/{vec_env} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def median(values: list[float]) -> float:
    ordered = sorted(values)
    middle = len(ordered) // 2
    return ordered[middle] if len(ordered) % 2 else (ordered[middle - 1] + ordered[middle]) / 2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])  # argparse reflows it
    parser.add_argument("--reference", type=Path, required=True, help="the reference source tree (a git worktree)")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each kind (>= 1)")
    parser.add_argument("--train-steps", type=int, default=2048, help="steps a run (> 2 x SAC's learning_starts)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.train_steps < 1024:
        parser.error(f"--repeats must be >= 1 and --train-steps >= 1024, got {args.repeats} and {args.train_steps}")
    if not (args.reference / "baselines" / "train.py").is_file():
        parser.error(f"--reference {args.reference}: no baselines/train.py there (make it with git worktree add)")
    trees = {kind: args.reference if kind.startswith("reference") else THIS_TREE for kind in KINDS}
    report: dict = {"reference": str(args.reference), "load_average_start": os.getloadavg(), "train": {}}

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    for tree in (args.reference, THIS_TREE):  # compile each tree's numba cache, subprocess workers included
        for vec_env in ("subproc", "batched") if tree == THIS_TREE else ("subproc",):
            run(tree, "ppo", vec_env, 512)
    for algo in ALGOS:
        runs: dict[str, list[dict[str, float]]] = {kind: [] for kind in KINDS}
        for r in range(args.repeats):  # in turns: the host's drift hits every kind alike
            for kind in list(KINDS) if r % 2 == 0 else list(KINDS)[::-1]:
                runs[kind].append(run(trees[kind], algo, KINDS[kind], args.train_steps))
        steady = {kind: [one["steady"] for one in values] for kind, values in runs.items()}
        row = {kind: median(values) for kind, values in steady.items()}
        for kind in ("reference_subproc", "subproc"):
            row[f"batched_x_{kind}"] = median([b / k for b, k in zip(steady["batched"], steady[kind])])
        row["runs"] = runs
        report["train"][algo] = row
        say(f"{algo} training steps/s, steady: batched {row['batched']:.1f}; against the reference tree's subproc "
            f"{row['reference_subproc']:.1f}: {row['batched_x_reference_subproc']:.2f} x; against this tree's "
            f"subproc {row['subproc']:.1f}: {row['batched_x_subproc']:.2f} x")
    report["load_average_end"] = os.getloadavg()
    say(f"load average (1, 5, 15 min): start {report['load_average_start']}, end {report['load_average_end']}")
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        print(json.dumps(child(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))))
    else:
        sys.exit(main())
