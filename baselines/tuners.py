"""Tuners: whatever chooses the next LSI² settings (γ, T_L, advance) in the trial-to-trial environment.

Every tuner is driven the same way, through `ODV-ZPathILC-v0` episodes (see `baselines.evaluate`),
so that all of them meet the same scenarios, the same sensor noise and the same divergence rules:

* rule-based tuners wrap an `ilc` schedule (`ScheduleTuner`): before each step the schedule reads
  the environment's own `ilc.History` (`env.unwrapped.history`: the passes with the settings as
  applied) and its settings become an action with `settings_to_action`. They run on a *wide*
  variant of the environment (per-axis settings, learned advance, T_L up to `RULE_T_L_MAX_S`) so
  that any rule's settings can be expressed; the passes are the same as in the default variant,
  only the action is richer. The environment owns the update itself (filter, passes, end
  treatment, constraint): a tuner chooses γ, T_L and the advance;
* learned tuners (`PolicyTuner`) are stable-baselines3 policies, run on the environment variant they
  were trained on, with their VecNormalize statistics, loaded from the safe format of
  `baselines.policy_io` (no code in the files can run); stable-baselines3's own pickle-based files
  (model.zip, vecnormalize.pkl) only with `trust_pickle=True`.

Tuner specs (`make_tuner`): `paper`, `adaptive`, `design`, `plain-update` (alias `p-type`), `constant:GAMMA,T_L`,
`best-constant` (looked up or grid-searched on `train`, see `baselines.evaluate.best_constant`),
or the path of a trained policy (a run or policy folder; a stable-baselines3 .zip when trusted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import ilc

from odv_env.envs.zpath_ilc import FILTER, PAPER_ADVANCE

PASSES = 2
RULE_T_L_MAX_S = 5.0
"""Largest T_L a rule may choose (the design procedure's eq. (14) asks for seconds on the Z-path)."""
RULE_ENV_KWARGS: dict[str, Any] = {"per_axis": True, "learn_advance": True, "t_l_range": (0.0, RULE_T_L_MAX_S),
                                   "advance_range": (0, 100)}
"""The environment variant rule-based tuners run on (same passes, a richer action)."""


class Tuner(Protocol):
    name: str
    env_kwargs: dict[str, Any]

    def reset(self) -> None: ...

    def act(self, observation: np.ndarray, env: Any) -> np.ndarray: ...


@dataclass
class ScheduleTuner:
    """An `ilc` schedule as a tuner: it reads the environment's `ilc.History`, its settings become an action."""

    name: str
    schedule: ilc.Schedule
    env_kwargs: dict[str, Any] = field(default_factory=lambda: dict(RULE_ENV_KWARGS))

    def reset(self) -> None:
        pass  # the schedule is a function of the environment's history

    def act(self, observation: np.ndarray, env: Any) -> np.ndarray:
        base = env.unwrapped
        chosen = self.schedule.next_settings(base.history)
        passes = chosen.passes  # Settings resolves None to the filter's default
        if chosen.filter != base.filter or passes != base.passes:
            raise ValueError(f"{self.name}: the schedule asks for filter {chosen.filter!r} x{passes}, "
                             f"the environment runs {base.filter!r} x{base.passes}")
        return base.settings_to_action(chosen.gamma, np.clip(chosen.t_l, *base.t_l_range), chosen.advance)


@dataclass
class PolicyTuner:
    """A trained stable-baselines3 policy (with its VecNormalize statistics, if any)."""

    name: str
    model: Any
    """Anything with stable-baselines3's `predict(obs, deterministic=True)`: a policy or an algorithm."""
    normalizer: Any = None
    """The run's `VecNormalize` (its statistics, frozen), or None when it trained without one."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    env_id: str = "ODV-ZPathILC-v0"
    """The environment it was trained on: its actions mean settings only there."""

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, env: Any) -> np.ndarray:
        obs = np.asarray(observation, dtype=np.float32)
        if self.normalizer is not None:
            obs = self.normalizer.normalize_obs(obs).astype(np.float32)
        action, _ = self.model.predict(obs, deterministic=True)
        return np.clip(action, -1.0, 1.0)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None, trust_pickle: bool = False) -> "PolicyTuner":
        """Load a policy folder (policy.json, policy.pt, vecnormalize.json: a run folder, its best/ or
        one of its checkpoints) without running any code from it. A stable-baselines3 run (model.zip,
        vecnormalize.pkl) or .zip loads only with `trust_pickle` (pickle runs whatever is in it).

        Sets torch's intra-op threads to one for the whole process (``pin_torch_threads``), and
        leaves them so: with more, a policy's sums reduce in a thread-dependent order, and its
        actions would change in the last digits from run to run."""
        from . import policy_io, sb3_runs
        from .threads import pin_torch_threads

        # Policies run from several evaluation threads at once: one intra-op thread each (see threads).
        pin_torch_threads()
        path = Path(path)
        if path.is_file() and path.name == policy_io.POLICY_JSON:
            path = path.parent
        if path.is_dir() and policy_io.is_policy_folder(path):
            loaded = policy_io.load_policy(path)
        elif path.is_dir() and policy_io.is_sb3_folder(path) or path.is_file() and path.suffix == ".zip":
            loaded = sb3_runs.load_sb3_run(path, trust_pickle=trust_pickle)
        elif path.is_dir():
            raise FileNotFoundError(2, f"no trained policy in {path} (expected {policy_io.POLICY_JSON} and "
                                       f"{policy_io.POLICY_WEIGHTS}, as `odv-ilc train` writes them)", str(path))
        else:
            raise FileNotFoundError(2, f"no trained policy at {path}", str(path))
        return cls(name or f"rl-{loaded.algo}", loaded.policy, loaded.normalizer, dict(loaded.env_kwargs), loaded.env_id)


def paper_rule() -> ilc.Schedule:
    return ilc.PaperRule(advance=PAPER_ADVANCE, passes=PASSES)


def make_schedule_tuner(spec: str, best_constant: tuple[float, float] | None = None) -> ScheduleTuner:
    """The rule-based tuners by name (all realise LSI² as the paper did: filtfilt twice)."""
    common = {"filter": FILTER, "passes": PASSES}
    if spec == "paper":
        return ScheduleTuner("paper", paper_rule())
    if spec == "adaptive":
        return ScheduleTuner("adaptive", ilc.AdaptiveRule(advance=PAPER_ADVANCE, **common))
    if spec == "design":
        return ScheduleTuner("design", ilc.DesignRule(advance=PAPER_ADVANCE, **common))
    if spec in ("plain-update", "p-type"):  # "p-type": the old name (the row is eq. (3) through LSI² at T_L = 0)
        # The plain update (eq. 3): T_L = 0 and no advance, γ as in the paper's rule.
        return ScheduleTuner("plain-update", PlainUpdateRule())
    if spec.startswith("constant:"):
        gamma, t_l = _pair(spec)
        return ScheduleTuner(f"constant:{gamma:g},{t_l:g}", ilc.ConstantRule(gamma, t_l, PAPER_ADVANCE, **common))
    if spec == "best-constant":
        if best_constant is None:
            raise ValueError("best-constant needs the grid-search result (baselines.evaluate.best_constant)")
        gamma, t_l = best_constant
        return ScheduleTuner("best-constant", ilc.ConstantRule(gamma, t_l, PAPER_ADVANCE, **common))
    raise ValueError(f"unknown tuner {spec!r}: expected paper, adaptive, design, plain-update, constant:GAMMA,T_L, "
                     "best-constant or the path of a trained model")


@dataclass(frozen=True)
class PlainUpdateRule:
    """The plain update (eq. 3) on the paper's gains: γ 0.5 then 0.25, T_L = 0 (the LSI² filter is
    then the identity), with `advance` samples of phase advance (default none). The benchmark's
    `plain-update` row and the reproduction's long run."""

    advance: int = 0

    def next_settings(self, history: Any) -> ilc.Settings:
        gamma = 0.5 if len(history) == 1 else 0.25
        return ilc.Settings(gamma, 0.0, self.advance, FILTER, PASSES)


def _pair(spec: str) -> tuple[float, float]:
    try:
        gamma, t_l = (float(v) for v in spec.split(":", 1)[1].split(","))
    except ValueError:
        raise ValueError(f"constant tuner must be 'constant:GAMMA,T_L' (T_L in seconds), got {spec!r}") from None
    if not (math.isfinite(gamma) and math.isfinite(t_l) and gamma >= 0 and t_l >= 0):
        raise ValueError(f"constant tuner needs finite GAMMA >= 0 and T_L >= 0 s, got {spec!r}")
    return gamma, t_l


RULE_NAMES = ("paper", "adaptive", "design", "plain-update", "best-constant")


def make_tuner(spec: str, best_constant: tuple[float, float] | None = None, trust_pickle: bool = False) -> Tuner:
    """A tuner from its spec: a rule's name, `constant:GAMMA,T_L`, `best-constant`, or a policy's path
    (any other spec that exists, holds a path separator or ends in .zip or .json)."""
    path = Path(spec)
    is_rule = spec in RULE_NAMES or spec.startswith("constant:")
    if not is_rule and (path.exists() or "/" in spec or "\\" in spec or path.suffix in (".zip", ".json")):
        return PolicyTuner.load(path, trust_pickle=trust_pickle)
    return make_schedule_tuner(spec, best_constant)
