"""Training learned tuners with stable-baselines3: hyperparameters, callbacks, checkpoints, resume.

Hyperparameters live in rl-baselines3-zoo's YAML format (`baselines/hyperparams/<algo>.yml`, keyed
by env id: `n_envs`, `n_timesteps`, `policy`, `normalize`, `policy_kwargs` as a Python expression
string, everything else passed to the algorithm), so the zoo's own `train` can read the same files.

A run folder holds (every model file in the safe format of `baselines.policy_io`, none a pickle):
  config.json          the full configuration (seeds, hyperparameters, versions), written first
  checkpoints/<steps>/ a complete training state every `checkpoint_freq` steps (policy, optimiser
                       state, VecNormalize statistics, SAC's replay buffer); the two newest are kept
  best/                the policy with the best evaluation on `validation` (the checkpoint chosen
                       on validation, `baselines.selection`; never on `test`, which is sealed for
                       the whole run: `odv_env.splits.sealed`)
  policy.json, policy.pt, vecnormalize.json   the final policy
  eval.json            evaluation history; summary.json: steps, wall time, steps per second
  tb/                  TensorBoard logs

What may happen to a folder: a fresh run goes only into a missing or empty folder; a folder that
holds a run is continued with `resume=True` (from its newest readable checkpoint, with the
algorithm and hyperparameters of its config.json; contradicting settings are refused) or replaced
with `overwrite=True`; a folder that holds anything else is never written to. Every file is
written to a temporary name and moved into place, a checkpoint folder is renamed into place whole,
and temporary files left by an interrupted writer are removed at the next start, so an interrupted
run loses only the steps since its last checkpoint.

A resumed run continues from its checkpoint's weights, optimiser state, step counts, VecNormalize
statistics and (SAC) replay buffer. Its environments and random generators start again from a
seed drawn from (seed, checkpoint step) (`resume_seed`): it does not replay the episodes the run
began with, and resuming the same checkpoint twice gives the same run, but it is not bit-identical
to a run that was never interrupted (the generators' and environments' states between two
checkpoints are not saved).
"""

from __future__ import annotations

import os
import platform
import signal
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

from . import policy_io, training_state
from .io import atomic_folder, write_json
from .runs import (  # noqa: F401  (re-exported: the run-folder API was train's)
    CHANGEABLE_ON_RESUME, CHECKPOINTS, FLAGS, IDENTITY_KEYS, RunFolderError, _plain, check_same_run,
    checkpoint_folders, eval_history, latest_checkpoint, prepare_run_folder, read_run_config, save_checkpoint,
)
from .threads import pin_torch_threads, pinned_for_children
from .zoo import (HYPERPARAMS_DIR, ZOO_KEYS, _python_literal, algorithms, check_algo_kwargs,  # noqa: F401  (re-exported)
                  load_hyperparams, registered_id, split_hyperparams)

LEARNED_ACTION_RANGES = {"gamma_range": (0.0, 2.0 ** 0.5), "t_l_range": (0.1, 1.0)}
"""The learned tuners' action ranges: γ in [0, √2] (the paper's bound, eq. (18)) and T_L in
[0.1, 1] s (eq. (14) rules out T_L = 0); both hold the paper's settings. Why they are narrower than
the environment's defaults is in the CHANGELOG and the tuning guide."""
@dataclass
class TrainConfig:
    """Everything that decides a training run (written to config.json)."""

    algo: str
    env_id: str = "ODV-ZPathILC-v0"
    total_timesteps: int | None = None
    seed: int = 0
    n_envs: int | None = None
    out: str = "runs/ppo"
    hyperparams_file: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=lambda: {"split": "train", **LEARNED_ACTION_RANGES})
    eval_env_kwargs: dict[str, Any] = field(default_factory=lambda: {"split": "validation", **LEARNED_ACTION_RANGES})
    eval_freq: int = 2000
    n_eval_episodes: int = 10
    checkpoint_freq: int = 2000
    vec_env: str | None = None
    """None: the fastest for `env_id` (`DEFAULT_VEC_ENV`)."""
    hyperparams: dict[str, Any] = field(default_factory=dict)

    def resolve(self) -> "TrainConfig":
        """Fill in the YAML's hyperparameters and defaults (the CLI's values take precedence)."""
        if self.algo not in algorithms():
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {sorted(algorithms())}")
        if not self.hyperparams:
            self.hyperparams = load_hyperparams(self.algo, self.env_id, self.hyperparams_file)
        if self.total_timesteps is None:
            self.total_timesteps = int(float(self.hyperparams.get("n_timesteps", 10000)))
        if self.n_envs is None:
            self.n_envs = int(self.hyperparams.get("n_envs", 1))
        if self.total_timesteps < 1 or self.n_envs < 1:
            raise ValueError(f"total_timesteps and n_envs must be >= 1, got {self.total_timesteps}, {self.n_envs}")
        if self.vec_env is None:  # by the registered name: "odv_env:ODV-ZPathILC-v0" is that id too
            self.vec_env = DEFAULT_VEC_ENV.get(registered_id(self.env_id), "dummy")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        return self


VEC_ENVS = ("batched", "subproc", "dummy")
"""``--vec-env`` choices."""
DEFAULT_VEC_ENV = {"ODV-ZPath-v0": "batched", "ODV-ZPathILC-v0": "batched", "ODV-ZPathILCTrack-v0": "batched"}
"""The fastest ``--vec-env`` per id, measured on the 2-core machine (the Speed guide, docs/speed.md): the per-period
env gains ~5x from one jitted call for all sub-envs; the trial env's two passes run on both cores in one kernel
call (SAC and PPO with 2 envs, steady rate: median 1.18x and 1.22x subproc's steps/s; it also starts
faster, no worker processes to spawn); the track env's four (the shipped PPO), whose paths differ in length,
gain less (steady about 1.1x subproc's, 1.3x dummy's). Other ids step one after another ("dummy")."""


def _leave_interrupts_to_the_parent(env: Any) -> Any:
    """Run in each SubprocVecEnv worker as it makes its env: ignore SIGINT there.

    Ctrl-C in a terminal signals the whole process group. A worker that dies of it closes its pipe
    while the parent still talks to it (ConnectionResetError, BrokenPipeError), so the parent could
    neither close its envs cleanly nor exit with 130; the parent alone handles the interrupt and
    closes the workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return env


def make_vec_env(env_id: str, n_envs: int, seed: int, env_kwargs: dict[str, Any], vec_env: str = "dummy"):
    """Seeded vector env of one of `VEC_ENVS`.

    "batched": the id's native Gymnasium vector env (`gymnasium.make_vec`, vector entry point: all
    cores in one process) behind `baselines.vec_env.GymnasiumVecEnv` and `VecMonitor`; sub-env i
    sees what it sees in "dummy" (seed + i). "subproc": one process per env, started with 'spawn'
    (safe with numba's and torch's threads). "dummy": all envs in this process, one after another.
    ``env_kwargs``' `odv_env.envs.vector.VECTOR_KWARGS` (``workers``, ``num_threads``) shape the
    batched env only; the other kinds, one env per sub-env, leave them out.
    """
    import importlib

    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    import gymnasium as gym

    import odv_env
    from odv_env.envs.vector import VECTOR_KWARGS
    from odv_env.envs import TRACK_ENV_ID  # registered by `import odv_env`, for every kind below

    name = registered_id(env_id)
    if name != env_id:  # Gymnasium's "module:id": import the module, then look the id up
        importlib.import_module(env_id.rpartition(":")[0])
    vector_kwargs = {k: env_kwargs[k] for k in VECTOR_KWARGS if k in env_kwargs}  # for make_vec alone:
    env_kwargs = {k: v for k, v in env_kwargs.items() if k not in VECTOR_KWARGS}  # how it runs, not what
    if vec_env == "batched":
        spec = gym.spec(name)
        if spec.vector_entry_point is None:
            raise ValueError(f"--vec-env batched needs an id with a native vector env (vector_entry_point), "
                             f"{env_id!r} has none: use subproc or dummy")
        from .vec_env import GymnasiumVecEnv

        venv = GymnasiumVecEnv(gym.make_vec(name, num_envs=n_envs, vectorization_mode="vector_entry_point",
                                            **env_kwargs, **vector_kwargs))
        venv.seed(seed)
        venv.action_space.seed(seed)
        return VecMonitor(venv)

    if env_id in odv_env.ENV_IDS:
        env_id = f"odv_env:{env_id}"  # subprocesses import the package (and so register the ids) themselves
    elif env_id == TRACK_ENV_ID:
        env_id = f"odv_env.tracks:{env_id}"
    if vec_env == "subproc" and n_envs > 1:
        # One thread per worker for BLAS/OpenMP/numba: the envs are the parallelism; idle pool threads
        # that spin would steal the other core. The workers read these as they start (in the
        # constructor); this process keeps its own settings (numba refuses a thread count changed
        # under its running pool at its next compile).
        with pinned_for_children():
            return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs,
                                    vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "spawn"},
                                    wrapper_class=_leave_interrupts_to_the_parent)
    return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=DummyVecEnv)


# ------------------------------------------------------------------------------------- run folders


def resume_config(out: str | os.PathLike, **given: Any) -> "TrainConfig":
    """The config of the run in `out`, from its config.json, with the settings the user gave.

    `given` holds only what the user set (None: not given). The settings in
    CHANGEABLE_ON_RESUME replace the stored ones; any other that differs from the run's raises
    RunFolderError (`hyperparams_file` is compared by the hyperparameters it holds)."""
    out = Path(out)
    stored = read_run_config(out)
    if stored is None:
        raise RunFolderError(f"nothing to resume in {out}: no run's config.json there")
    names = {f.name for f in fields(TrainConfig)}
    config = TrainConfig(**{k: v for k, v in stored.items() if k in names})
    config.out = str(out)
    for key, value in given.items():
        if value is None or key == "out":
            continue
        if key in CHANGEABLE_ON_RESUME:
            setattr(config, key, value)
        elif key == "hyperparams_file":
            wanted = load_hyperparams(stored["algo"], stored["env_id"], value)
            if _plain(wanted) != _plain(stored["hyperparams"]):
                raise RunFolderError(f"{out} holds a run trained with other hyperparameters than {value}'s; resume "
                                     "reads them from the run's config.json: leave --hyperparams out")
        elif key not in names:
            raise TypeError(f"resume_config() got an unexpected setting {key!r}")
        elif _plain(value) != _plain(stored.get(key)):
            raise RunFolderError(f"{out} holds a run with {key} = {stored.get(key)!r}; {FLAGS.get(key, key)} {value!r} "
                                 "contradicts it (resume reads the run's config.json: leave the option out, or "
                                 "--overwrite to start afresh)")
    return config


def _close_quietly(venv: Any, interrupted: bool = False) -> None:
    """Close a vector env; workers that are already gone (killed, interrupted) are not an error.

    After an interrupt, subprocess workers are terminated instead of asked to close: the
    KeyboardInterrupt may have cut a message from a worker in half, and the close protocol would
    then wait for the rest of it forever."""
    base = venv
    while hasattr(base, "venv"):
        base = base.venv
    processes = getattr(base, "processes", None)
    if interrupted and processes:
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=30)
        for remote in getattr(base, "remotes", []):
            remote.close()
        base.closed = True
        return
    try:
        venv.close()
    except (EOFError, OSError) as exc:
        for process in processes or []:
            if process.is_alive():
                process.terminate()
        print(f"train: environment workers had already stopped ({type(exc).__name__})", file=sys.stderr)


def _callbacks(config: TrainConfig, out: Path, eval_env: Any, start_steps: int) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    env_kwargs = config.env_kwargs

    class Checkpoint(BaseCallback):
        """Atomic checkpoints every `checkpoint_freq` environment steps."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = 0

        def _on_training_start(self) -> None:
            self.next_at = (self.model.num_timesteps // config.checkpoint_freq + 1) * config.checkpoint_freq

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next_at:
                save_checkpoint(self.model, out / CHECKPOINTS, config.env_id, env_kwargs)
                self.next_at += config.checkpoint_freq
            return True

    class SaveBest(BaseCallback):
        """On a new best evaluation: save the policy and its statistics, as one folder."""

        def _on_step(self) -> bool:
            with atomic_folder(out / "best") as tmp:
                policy_io.save_policy(self.model, tmp, config.env_id, env_kwargs)
            return True

    class EvalLog(BaseCallback):
        """Append each evaluation to eval.json (atomically)."""

        def __init__(self) -> None:
            super().__init__()
            self.history = eval_history(out, start_steps)

        def _on_step(self) -> bool:
            parent = self.parent
            self.history.append({"num_timesteps": int(self.model.num_timesteps),
                                 "mean_reward": float(parent.last_mean_reward),
                                 "best_mean_reward": float(parent.best_mean_reward)})
            write_json(out / "eval.json", self.history)
            return True

    from .selection import uses_validation, validation_callback

    if uses_validation(config.env_id):  # protocol v2: the checkpoint is chosen on fixed validation episodes
        return [Checkpoint(), validation_callback(out, config.env_id, config.eval_env_kwargs, config.eval_freq,
                                                  config.n_eval_episodes, start_steps)]
    evaluation = EvalCallback(eval_env, callback_on_new_best=SaveBest(), callback_after_eval=EvalLog(),
                              n_eval_episodes=config.n_eval_episodes,
                              eval_freq=max(config.eval_freq // config.n_envs, 1), deterministic=True,
                              best_model_save_path=None, log_path=None, verbose=0)
    earlier = eval_history(out, start_steps)
    if earlier:  # a resumed run: best/ holds the best of the evaluations before, which a worse one must not replace
        evaluation.best_mean_reward = max(_reward(e.get("best_mean_reward")) for e in earlier)
    return [Checkpoint(), evaluation]


def _reward(value: Any) -> float:
    """A reward from eval.json: strict JSON writes -inf and NaN as null."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else -np.inf


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__,
            "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}


def resume_seed(seed: int, step: int) -> int:
    """The seed a run resumed at `step` continues with: fresh episodes, the same for the same checkpoint."""
    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0])


def _restore(out: Path, build: Any) -> tuple[Any, Path]:
    """The model of the newest readable checkpoint, and its folder; an unreadable newer one is
    reported and skipped. `build(normalizer_state)` makes a fresh model to restore into."""
    folders = checkpoint_folders(out)
    problems = []
    for folder in folders:
        try:
            state = training_state.read_training_state(folder)
            model = build(state["normalizer"], restoring=True, step=state["document"]["num_timesteps"])
            training_state.restore_training_state(model, state)
        except (policy_io.PolicyFormatError, ValueError) as exc:
            problems.append(f"{folder}: {exc}")
            print(f"train: checkpoint {folder} is unreadable ({exc}); trying the one before it", file=sys.stderr)
            continue
        if problems:
            print(f"train: resuming from the older checkpoint {folder} (step {model.num_timesteps}); "
                  f"{len(problems)} newer one(s) could not be read", file=sys.stderr)
        return model, folder
    raise RunFolderError(f"no readable checkpoint in {out / CHECKPOINTS} ({'; '.join(problems)}); --overwrite "
                         "starts the run afresh")


def train(config: TrainConfig, resume: bool = False, progress_bar: bool = True, callbacks: Sequence[Any] = (),
          overwrite: bool = False) -> dict[str, Any]:
    """Train (or resume) one run; returns the summary written to summary.json.

    `resume`: continue the run in `config.out` (see the module docstring; a missing or empty folder
    starts afresh); `overwrite`: replace the run there. `callbacks`: extra stable-baselines3
    callbacks, run after the checkpoint and evaluation ones (a Ray Tune trial reports its
    evaluations through one, see `baselines.sweep`).
    """

    from odv_env.splits import sealed

    config.resolve()
    with sealed("test"):  # no code path of a training run may read the test split
        return _train(config, resume, progress_bar, callbacks, overwrite)


def _train(config: TrainConfig, resume: bool, progress_bar: bool, callbacks: Sequence[Any], overwrite: bool
           ) -> dict[str, Any]:
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    pin_torch_threads()  # tiny networks: more threads only contend with the simulator's
    out = Path(config.out)
    stored = prepare_run_folder(out, resume=resume, overwrite=overwrite)
    if stored is not None:
        check_same_run(config, stored, out)
    restoring = stored is not None and bool(checkpoint_folders(out))
    if stored is not None and not restoring:
        print(f"train: {out} holds a run with no checkpoint yet; starting it afresh", file=sys.stderr)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot create the run folder {out}: {exc.strerror or exc}") from exc
    algo_cls = algorithms()[config.algo]
    policy, algo_kwargs, normalize = split_hyperparams(config.hyperparams)  # a bad entry: an error before config.json
    check_algo_kwargs(algo_cls, algo_kwargs, config.hyperparams_file)
    write_json(out / "config.json", {**asdict(config), "versions": _versions()})

    set_random_seed(config.seed)
    raw_venv = make_vec_env(config.env_id, config.n_envs, config.seed, config.env_kwargs, config.vec_env)
    eval_env, interrupted = None, False
    try:
        # wrapped as the training env is (EvalCallback syncs VecNormalize through the same wrappers);
        # a batched env of one gives the numbers of a dummy one
        eval_kind = "batched" if config.vec_env == "batched" else "dummy"
        eval_env = make_vec_env(config.env_id, 1, config.seed + 10_000, config.eval_env_kwargs, eval_kind)
        if normalize is not None:
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                    **{k: v for k, v in normalize.items() if k != "norm_reward"})

        def build(normalizer_state: dict[str, Any] | None, restoring: bool = False, step: int = 0) -> Any:
            venv = raw_venv
            if normalize is not None and restoring and normalizer_state is None:  # fresh statistics would be another run
                raise policy_io.PolicyFormatError(f"no {policy_io.NORMALIZER_JSON}, though the run normalises its "
                                                  "observations: an incomplete checkpoint")
            if normalize is not None:
                venv = (policy_io.wrap_with_normalizer(raw_venv, normalizer_state) if normalizer_state is not None
                        else VecNormalize(raw_venv, **normalize))
            # seed: torch, numpy, the action space and the envs (at their next reset); a resumed run
            # draws them from (seed, step), so it does not replay the episodes the run began with
            seed = config.seed if not restoring else resume_seed(config.seed, step)
            return algo_cls(policy, venv, seed=seed, tensorboard_log=str(out / "tb"), verbose=0, **algo_kwargs)

        if restoring:
            model, folder = _restore(out, build)
            print(f"train: resuming {out} from step {model.num_timesteps} ({folder.name})", file=sys.stderr)
        else:
            model = build(None)
        remaining = max(config.total_timesteps - model.num_timesteps, 0)
        start_steps, start = model.num_timesteps, time.perf_counter()
        try:
            if remaining > 0:
                model.learn(remaining, callback=_callbacks(config, out, eval_env, start_steps) + list(callbacks),
                            progress_bar=progress_bar, reset_num_timesteps=not restoring, tb_log_name=config.algo)
        except KeyboardInterrupt:
            interrupted = True
            save_checkpoint(model, out / CHECKPOINTS, config.env_id, config.env_kwargs)
            print(f"train: interrupted at step {model.num_timesteps}; checkpoint saved, --resume continues",
                  file=sys.stderr)
            raise
    except KeyboardInterrupt:
        interrupted = True  # while the envs or the model were being made
        raise
    finally:
        _close_quietly(raw_venv, interrupted)
        if eval_env is not None:
            _close_quietly(eval_env, interrupted)
    elapsed = time.perf_counter() - start
    policy_io.save_policy(model, out, config.env_id, config.env_kwargs)
    save_checkpoint(model, out / CHECKPOINTS, config.env_id, config.env_kwargs)
    steps = model.num_timesteps - start_steps
    summary = {"algo": config.algo, "env_id": config.env_id, "seed": config.seed, "num_timesteps": int(model.num_timesteps),
               "steps_this_run": int(steps), "wall_time_s": elapsed,
               "steps_per_s": steps / elapsed if elapsed > 0 else None, "resumed_from": start_steps if restoring else None,
               "model": str(out / policy_io.POLICY_JSON)}
    write_json(out / "summary.json", summary)
    return summary
