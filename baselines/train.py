"""Training learned tuners with stable-baselines3: hyperparameters, callbacks, checkpoints, resume.

Hyperparameters live in rl-baselines3-zoo's YAML format (`baselines/hyperparams/<algo>.yml`, keyed
by env id: `n_envs`, `n_timesteps`, `policy`, `normalize`, `policy_kwargs` as a Python expression
string, everything else passed to the algorithm), so the zoo's own `train` can read the same files.

A run folder holds:
  config.json          the full configuration (seeds, hyperparameters, versions), written first
  checkpoints/         model_<steps>.zip, vecnormalize_<steps>.pkl, replay_buffer_<steps>.pkl
                       (off-policy) and latest.json naming the newest complete set
  best_model.zip       best mean evaluation reward on the `test` split (+ best_vecnormalize.pkl)
  model.zip            the final model, vecnormalize.pkl beside it
  eval.json            evaluation history; summary.json: steps, wall time, steps per second
  tb/                  TensorBoard logs
Every file is written to a temporary name and moved into place, and latest.json is written last,
so an interrupted run leaves the previous checkpoint intact; `resume=True` continues from it and
loses only the steps since.
"""

from __future__ import annotations

import ast
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
import yaml

from .io import atomic_path, write_json

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
LEARNED_ACTION_RANGES = {"gamma_range": (0.0, 2.0 ** 0.5), "t_l_range": (0.1, 1.0)}
"""The learned tuners' action ranges (the environment's defaults are γ in [0, 2], T_L in [0, 1] s).
γ <= √2 is the paper's own bound, eq. (18); it also centres the initial policy (action 0) on
γ = 0.71 instead of 1.0, which with [0, 2] stayed aggressive and diverged on test. T_L >= 0.1 s:
the plain update (T_L = 0) learns as fast as anything on short training passes, and PPO learned
T_L -> 0, which diverges or stalls at the sharp corners of `test` and `paper`; eq. (14) forbids
T_L = 0 too. Both ranges hold the paper's settings (README, "Learned tuning")."""
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "policy_kwargs", "env_wrapper", "frame_stack",
            "callback", "normalize_kwargs")


def algorithms() -> dict[str, type]:
    """The algorithms `train` knows: stable-baselines3's, plus sb3-contrib's when it is installed."""
    import stable_baselines3 as sb3

    algos: dict[str, type] = {"ppo": sb3.PPO, "sac": sb3.SAC, "a2c": sb3.A2C, "td3": sb3.TD3, "ddpg": sb3.DDPG}
    try:
        import sb3_contrib

        algos.update({"tqc": sb3_contrib.TQC, "trpo": sb3_contrib.TRPO, "ars": sb3_contrib.ARS})
    except ImportError:
        pass
    return algos


def load_hyperparams(algo: str, env_id: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The zoo-format entry for `env_id` in `<algo>.yml` (or the file given)."""
    file = Path(path) if path else HYPERPARAMS_DIR / f"{algo}.yml"
    if not file.exists():
        raise FileNotFoundError(f"no hyperparameter file {file} (expected zoo-format YAML keyed by env id)")
    entries = yaml.safe_load(file.read_text()) or {}
    key = env_id.split(":")[-1]
    if key not in entries:
        raise KeyError(f"{file} has no entry for {key!r}; it has {sorted(entries)}")
    return dict(entries[key])


def _python_literal(text: Any, what: str) -> Any:
    """The zoo writes dicts such as policy_kwargs as Python expressions; evaluate them safely."""
    if not isinstance(text, str):
        return text
    tree = ast.parse(text, mode="eval")
    if isinstance(tree.body, ast.Call) and getattr(tree.body.func, "id", None) == "dict" and not tree.body.args:
        return {kw.arg: ast.literal_eval(kw.value) for kw in tree.body.keywords}
    try:
        return ast.literal_eval(tree.body)
    except ValueError as exc:
        raise ValueError(f"{what} must be a literal or dict(...) of literals, got {text!r}") from exc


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
    eval_env_kwargs: dict[str, Any] = field(default_factory=lambda: {"split": "test", **LEARNED_ACTION_RANGES})
    eval_freq: int = 2000
    n_eval_episodes: int = 10
    checkpoint_freq: int = 2000
    vec_env: str = "subproc"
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
        if self.vec_env not in ("dummy", "subproc"):
            raise ValueError(f"vec_env must be 'dummy' or 'subproc', got {self.vec_env!r}")
        return self


def _algo_kwargs(hyperparams: dict[str, Any]) -> tuple[str, dict[str, Any], dict[str, Any] | None]:
    """Split a zoo entry into (policy, algorithm kwargs, VecNormalize kwargs or None)."""
    policy = hyperparams.get("policy", "MlpPolicy")
    normalize = _python_literal(hyperparams.get("normalize", False), "normalize")
    if normalize is True:
        normalize = {}
    kwargs = {k: v for k, v in hyperparams.items() if k not in ZOO_KEYS}
    if "policy_kwargs" in hyperparams:
        kwargs["policy_kwargs"] = _python_literal(hyperparams["policy_kwargs"], "policy_kwargs")
    for key in ("learning_rate", "buffer_size", "learning_starts", "batch_size", "n_steps"):
        if isinstance(kwargs.get(key), str):
            kwargs[key] = float(kwargs[key])
    for key in ("buffer_size", "learning_starts", "batch_size", "n_steps", "n_epochs", "train_freq", "gradient_steps"):
        if isinstance(kwargs.get(key), float):
            kwargs[key] = int(kwargs[key])
    return policy, kwargs, (normalize or None) if normalize is not False else None


def make_vec_env(env_id: str, n_envs: int, seed: int, env_kwargs: dict[str, Any], vec_env: str = "dummy"):
    """Seeded vector env; subprocesses start with 'spawn' (safe with numba's and torch's threads)."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import odv_env

    # One thread per worker for BLAS/OpenMP: the envs are the parallelism; idle pool threads that
    # spin would steal the other core. Spawned workers read these when they start.
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(variable, "1")
    if env_id in odv_env.ENV_IDS:
        env_id = f"odv_env:{env_id}"  # subprocesses import the package (and so register the ids) themselves
    if vec_env == "subproc" and n_envs > 1:
        return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=SubprocVecEnv,
                                vec_env_kwargs={"start_method": "spawn"})
    return sb3_make_vec_env(env_id, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, vec_env_cls=DummyVecEnv)


# ---------------------------------------------------------------------------------------------- saving


def _save_model(model: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        model.save(tmp)
        # sb3 appends ".zip" when the name lacks it; the temporary name ends in .zip already.


def _save_pickle(save: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        save(str(tmp))


def save_checkpoint(model: Any, folder: Path, keep: int = 2) -> dict[str, Any]:
    """Write model, normalisation statistics and replay buffer for the current step; then latest.json."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    entry: dict[str, Any] = {"num_timesteps": steps, "model": f"model_{steps}.zip"}
    _save_model(model, folder / entry["model"])
    venv = model.get_vec_normalize_env()
    if venv is not None:
        entry["vecnormalize"] = f"vecnormalize_{steps}.pkl"
        _save_pickle(venv.save, folder / entry["vecnormalize"])
    if isinstance(model, OffPolicyAlgorithm):
        entry["replay_buffer"] = f"replay_buffer_{steps}.pkl"
        _save_pickle(model.save_replay_buffer, folder / entry["replay_buffer"])
    write_json(folder / "latest.json", entry)
    # Drop older sets beyond `keep` (latest.json already names the new one).
    sets = sorted({int(p.stem.split("_")[-1]) for p in folder.glob("model_*.zip")})
    for old in sets[:-keep]:
        for pattern in (f"model_{old}.zip", f"vecnormalize_{old}.pkl", f"replay_buffer_{old}.pkl"):
            (folder / pattern).unlink(missing_ok=True)
    return entry


def latest_checkpoint(out: str | os.PathLike) -> dict[str, Any] | None:
    path = Path(out) / "checkpoints" / "latest.json"
    return json.loads(path.read_text()) if path.exists() else None


def _callbacks(config: TrainConfig, out: Path, eval_env: Any) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class Checkpoint(BaseCallback):
        """Atomic checkpoints every `checkpoint_freq` environment steps."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = 0

        def _on_training_start(self) -> None:
            self.next_at = (self.model.num_timesteps // config.checkpoint_freq + 1) * config.checkpoint_freq

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next_at:
                save_checkpoint(self.model, out / "checkpoints")
                self.next_at += config.checkpoint_freq
            return True

    class SaveBest(BaseCallback):
        """On a new best evaluation: save the model and its statistics, atomically."""

        def _on_step(self) -> bool:
            _save_model(self.model, out / "best_model.zip")
            venv = self.model.get_vec_normalize_env()
            if venv is not None:
                _save_pickle(venv.save, out / "best_vecnormalize.pkl")
            return True

    class EvalLog(BaseCallback):
        """Append each evaluation to eval.json (atomically)."""

        def __init__(self) -> None:
            super().__init__()
            path = out / "eval.json"
            self.history = json.loads(path.read_text()) if path.exists() else []

        def _on_step(self) -> bool:
            parent = self.parent
            self.history.append({"num_timesteps": int(self.model.num_timesteps),
                                 "mean_reward": float(parent.last_mean_reward),
                                 "best_mean_reward": float(parent.best_mean_reward)})
            write_json(out / "eval.json", self.history)
            return True

    evaluation = EvalCallback(eval_env, callback_on_new_best=SaveBest(), callback_after_eval=EvalLog(),
                              n_eval_episodes=config.n_eval_episodes,
                              eval_freq=max(config.eval_freq // config.n_envs, 1), deterministic=True,
                              best_model_save_path=None, log_path=None, verbose=0)
    return [Checkpoint(), evaluation]


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__,
            "stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}


def train(config: TrainConfig, resume: bool = False, progress_bar: bool = True,
          callbacks: Sequence[Any] = ()) -> dict[str, Any]:
    """Train (or resume) one run; returns the summary written to summary.json.

    `callbacks`: extra stable-baselines3 callbacks, run after the checkpoint and evaluation ones
    (a Ray Tune trial reports its evaluations through one, see `baselines.sweep`).
    """
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    import torch

    config.resolve()
    torch.set_num_threads(1)  # tiny networks: more threads only contend with the simulator's
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    algo_cls = algorithms()[config.algo]
    policy, algo_kwargs, normalize = _algo_kwargs(config.hyperparams)
    checkpoint = latest_checkpoint(out) if resume else None
    if resume and checkpoint is None:
        print(f"train: nothing to resume in {out}; starting afresh", file=sys.stderr)
    if checkpoint is None:
        write_json(out / "config.json", {**asdict(config), "versions": _versions()})

    set_random_seed(config.seed)
    venv = make_vec_env(config.env_id, config.n_envs, config.seed, config.env_kwargs, config.vec_env)
    eval_env = make_vec_env(config.env_id, 1, config.seed + 10_000, config.eval_env_kwargs, "dummy")
    if normalize is not None:
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                                **{k: v for k, v in normalize.items() if k != "norm_reward"})
    if checkpoint is not None:
        folder = out / "checkpoints"
        if "vecnormalize" in checkpoint:
            venv = VecNormalize.load(str(folder / checkpoint["vecnormalize"]), venv)
        model = algo_cls.load(folder / checkpoint["model"], env=venv, tensorboard_log=str(out / "tb"))
        if "replay_buffer" in checkpoint:
            model.load_replay_buffer(folder / checkpoint["replay_buffer"])
        print(f"train: resuming {out} from step {model.num_timesteps}", file=sys.stderr)
    else:
        if normalize is not None:
            venv = VecNormalize(venv, **normalize)
        model = algo_cls(policy, venv, seed=config.seed, tensorboard_log=str(out / "tb"), verbose=0, **algo_kwargs)

    remaining = max(config.total_timesteps - model.num_timesteps, 0)
    start_steps, start = model.num_timesteps, time.perf_counter()
    try:
        if remaining > 0:
            model.learn(remaining, callback=_callbacks(config, out, eval_env) + list(callbacks),
                        progress_bar=progress_bar,
                        reset_num_timesteps=checkpoint is None, tb_log_name=config.algo)
    except KeyboardInterrupt:
        save_checkpoint(model, out / "checkpoints")
        print(f"train: interrupted at step {model.num_timesteps}; checkpoint saved, --resume continues",
              file=sys.stderr)
        raise
    finally:
        venv.close()
        eval_env.close()
    elapsed = time.perf_counter() - start
    _save_model(model, out / "model.zip")
    if model.get_vec_normalize_env() is not None:
        _save_pickle(model.get_vec_normalize_env().save, out / "vecnormalize.pkl")
    save_checkpoint(model, out / "checkpoints")
    steps = model.num_timesteps - start_steps
    summary = {"algo": config.algo, "env_id": config.env_id, "seed": config.seed, "num_timesteps": int(model.num_timesteps),
               "steps_this_run": int(steps), "wall_time_s": elapsed,
               "steps_per_s": steps / elapsed if elapsed > 0 else None, "resumed_from": start_steps if checkpoint else None,
               "model": str(out / "model.zip")}
    write_json(out / "summary.json", summary)
    return summary
