"""Runs in stable-baselines3's own, pickle-based format (model.zip, vecnormalize.pkl): loaded only
when trusted (the command line's `--trust-pickle`), with a warning, and converted once to the safe
format of `baselines.policy_io`, checked to act exactly as the original."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .io import read_json
from .policy_io import (NORMALIZER_JSON, POLICY_JSON, POLICY_WEIGHTS, SB3_MODEL, SB3_NORMALIZER, LoadedPolicy,
                        PolicyFormatError, UntrustedPickleError, load_policy, policy_env_kwargs, untrusted_message,
                        write_policy)

__all__ = ["load_sb3_run", "act", "probe_observations", "convert_sb3_run"]


def load_sb3_run(path: str | Path, trust_pickle: bool = False, algo: str | None = None) -> LoadedPolicy:
    """A run folder of stable-baselines3 files (model.zip, vecnormalize.pkl, config.json), or a
    model .zip. Pickle-based: refused unless `trust_pickle`, and then loaded with a warning.

    The algorithm is the run's config.json's ``algo``; `algo` (the command line's ``--algo``) names it
    for a model without a config.json (a plain stable-baselines3 model.zip), and must agree with the
    config.json's where there is one. Without a config.json the policy counts as trained on
    ``ODV-ZPathILC-v0`` with that env's default kwargs."""
    import pickle

    from .train import algorithms

    path = Path(path)
    folder, model_file = (path, path / SB3_MODEL) if path.is_dir() else (path.parent, path)
    if not model_file.is_file():
        raise FileNotFoundError(2, f"no trained model at {model_file}", str(model_file))
    if not trust_pickle:
        raise UntrustedPickleError(untrusted_message(model_file))
    warnings.warn(f"loading {model_file} with pickle (--trust-pickle): any code in it runs now", stacklevel=2)
    config_file = folder / "config.json"
    config = read_json(config_file, "run config") if config_file.exists() else {}
    named = config.get("algo")
    algos = algorithms()
    if algo is not None:
        if algo not in algos:
            raise PolicyFormatError(f"unknown algorithm {algo!r} (--algo; known: {sorted(algos)})")
        if named is not None and named != algo:
            raise PolicyFormatError(f"{config_file} names the algorithm {named!r}, but --algo says {algo!r}")
    elif not config_file.exists():
        raise PolicyFormatError(f"no {config_file.name} beside {model_file} to name its algorithm: convert it "
                                f"once with `odv-ilc convert {model_file} --algo ALGO --trust-pickle` (ALGO one of "
                                f"{sorted(algos)}; Python: algo=...) and use the converted folder")
    elif named not in algos:
        raise PolicyFormatError(f"{config_file} does not name a known algorithm ({sorted(algos)}); got {named!r}"
                                + ("; name it with `odv-ilc convert --algo`" if named is None else ""))
    else:
        algo = named
    try:
        model = algos[algo].load(model_file, device="cpu")
    except Exception as exc:
        raise PolicyFormatError(f"{model_file}: not a readable {algo} model ({exc})") from None
    stats_file = folder / ("best_vecnormalize.pkl" if model_file.name == "best_model.zip" else SB3_NORMALIZER)
    normalizer = None
    if stats_file.exists():
        try:
            with stats_file.open("rb") as f:
                normalizer = pickle.load(f)  # VecNormalize.load without an env to wrap
        except Exception as exc:
            raise PolicyFormatError(f"{stats_file}: not a readable VecNormalize pickle ({exc})") from None
        normalizer.training = False
    env_kwargs = policy_env_kwargs(config.get("env_kwargs", {}))
    model.policy.set_training_mode(False)
    return LoadedPolicy(algo, model.policy, normalizer, config.get("env_id", "ODV-ZPathILC-v0"), env_kwargs, folder)


def act(loaded: LoadedPolicy, observations: np.ndarray) -> np.ndarray:
    """Deterministic actions for a batch of raw observations, as `PolicyTuner` computes them."""
    obs = np.asarray(observations, dtype=np.float32)
    if loaded.normalizer is not None:
        obs = loaded.normalizer.normalize_obs(obs).astype(np.float32)
    action, _ = loaded.policy.predict(obs, deterministic=True)
    return np.asarray(action)


def probe_observations(loaded: LoadedPolicy, count: int = 64, seed: int = 0) -> np.ndarray:
    """Observations to compare two copies of a policy on: the first observation of the paper split
    and of train scenarios, then samples from the whole observation space."""
    import gymnasium as gym

    import odv_env  # noqa: F401  (registers the ids, the track env's too)

    rows = []
    for split, scenario in (("paper", None), ("train", 0), ("train", 1)):
        env = gym.make(loaded.env_id, split=split, scenario=scenario, **loaded.env_kwargs)
        try:
            rows.append(env.reset(seed=seed)[0])
        finally:
            env.close()
    space = loaded.policy.observation_space
    space.seed(seed)
    rows += [space.sample() for _ in range(max(count - len(rows), 0))]
    return np.asarray(rows, dtype=np.float32)


def convert_sb3_run(source: str | Path, target: str | Path, trust_pickle: bool = False,
                    log: Callable[[str], None] | None = None, algo: str | None = None) -> dict[str, Any]:
    """Convert a stable-baselines3 run folder (or model .zip) to the safe format in `target` (may be
    `source`); the converted policy must give exactly the original's actions on
    `probe_observations`, else nothing is written. `algo`: as in `load_sb3_run`. Returns what was
    checked."""
    say = log or (lambda message: None)
    original = load_sb3_run(source, trust_pickle=trust_pickle, algo=algo)
    target = Path(target)
    target.mkdir(parents=True, exist_ok=True)
    staging = target / f".convert-{original.algo}"
    staging.mkdir(exist_ok=True)
    try:
        write_policy(staging, original.algo, original.policy, original.normalizer, original.env_id,
                     original.env_kwargs)
        converted = load_policy(staging)
        observations = probe_observations(original)
        before, after = act(original, observations), act(converted, observations)
        if not np.array_equal(before, after):
            raise PolicyFormatError(f"converting {source}: the converted policy's actions differ from the "
                                    f"original's (largest difference {np.max(np.abs(before - after)):g}); "
                                    "nothing written")
        for name in (POLICY_WEIGHTS, NORMALIZER_JSON, POLICY_JSON):  # policy.json last, as write_policy does
            if (staging / name).exists():
                (staging / name).replace(target / name)
    finally:
        for leftover in staging.iterdir():
            leftover.unlink()
        staging.rmdir()
    say(f"convert: {source} -> {target}: identical actions on {len(observations)} observations")
    return {"source": str(source), "target": str(target), "algo": original.algo,
            "observations_checked": int(len(observations)), "identical_actions": True}
