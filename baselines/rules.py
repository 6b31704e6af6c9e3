"""The rule families of benchmark v2: parametric tuners whose constants are tuned per track.

Each family maps a parameter vector to a tuner; ``baselines.tuning`` searches it (differential
evolution on `train`, the final pick on `validation`). All LSI² families realise the update as the
paper did (filtfilt boxcar twice, advance 40 samples) on the rules' wide environment variant
(``baselines.tuners.RULE_ENV_KWARGS``); T_L in seconds, γ dimensionless.

  constant       (γ, T_L) every update
  per-axis       (γ_x, γ_y, γ_θ, T_L,x, T_L,y, T_L,θ) every update
  two-phase      (γ_1, T_L,1) for the first n updates, then (γ_2, T_L,2)
  geometric      γ_i = γ_0 ρ^(i-1) (update i = 1..K), T_L constant
  sa             γ_i = min(a / (i + b), 1.4), Saab's stochastic-approximation gain, T_L constant
  adaptive       the paper's heuristics (``ilc.AdaptiveRule``) with γ_0, γ up/down factors, T_L
                 scale and shrink tuned
  norm-optimal   norm-optimal ILC on an FIR model of G_c identified from passes 0 and 1
                 (``ilc.NormOptimal``, ``ilc.identify_impulse_response``); pass 1 is the paper's
                 first update; tuned: log10 of the weight

plus, untuned: ``paper`` (the paper's fixed rule) and ``pi-only`` (γ = 0: feedback alone).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

import ilc

from odv_env.envs.zpath_ilc import FILTER, PAPER_ADVANCE
from odv_env.tracks import Track, make_track_env

from .tuners import PASSES, RULE_ENV_KWARGS, ScheduleTuner

_COMMON = {"filter": FILTER, "passes": PASSES}


def _settings(gamma: Any, t_l: Any, n_axes: int = 3) -> ilc.Settings:
    return ilc.Settings(np.full(n_axes, float(gamma)), np.full(n_axes, float(t_l)), np.full(n_axes, PAPER_ADVANCE),
                        FILTER, PASSES)


@dataclass(frozen=True)
class PhaseRule:
    """(γ_1, T_L,1) for the first ``n`` updates, then (γ_2, T_L,2)."""

    gamma_1: float
    t_l_1: float
    n: int
    gamma_2: float
    t_l_2: float

    def next_settings(self, history: Sequence[Any]) -> ilc.Settings:
        i = len(history)  # the update about to be made, 1-based
        first = i <= self.n
        return _settings(self.gamma_1 if first else self.gamma_2, self.t_l_1 if first else self.t_l_2)


@dataclass(frozen=True)
class GeometricRule:
    """γ_i = γ_0 ρ^(i-1), constant T_L."""

    gamma_0: float
    rho: float
    t_l: float

    def next_settings(self, history: Sequence[Any]) -> ilc.Settings:
        return _settings(self.gamma_0 * self.rho ** (len(history) - 1), self.t_l)


@dataclass(frozen=True)
class StochasticApproximationRule:
    """γ_i = min(a / (i + b), 1.4) (a decreasing gain with Σγ = ∞, Σγ² < ∞; capped at the γ search
    bound), constant T_L."""

    a: float
    b: float
    t_l: float

    def next_settings(self, history: Sequence[Any]) -> ilc.Settings:
        return _settings(min(self.a / (len(history) + self.b), G[1]), self.t_l)


@dataclass(frozen=True)
class Family:
    """A rule family: parameter names, search bounds, which are integers, and the tuner builder."""

    name: str
    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    build: Callable[[Sequence[float]], Any]
    integer: tuple[bool, ...] = ()

    def make(self, x: Sequence[float], name: str | None = None) -> Any:
        return self.build([float(v) for v in x], name or self.name)

    def params(self, x: Sequence[float]) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, x)}


G, T = (0.02, 1.4), (0.05, 1.5)
"""Search bounds of every γ and T_L [s]: γ up to the paper's √2 bound; T_L from 0.05 s (the plain
update's neighbourhood) to 1.5 s."""


def _schedule(schedule: Any, name: str) -> ScheduleTuner:
    return ScheduleTuner(name, schedule, dict(RULE_ENV_KWARGS))


def _adaptive(x: Sequence[float], name: str) -> ScheduleTuner:
    gamma0, up, down, scale0, shrink = x
    rule = ilc.AdaptiveRule(gamma0=gamma0, gamma_up=up, gamma_down=down, t_l_scale0=scale0,
                            t_l_scale_min=min(1.0, scale0), t_l_shrink=shrink, advance=PAPER_ADVANCE, **_COMMON)
    return _schedule(rule, name)


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("constant", ("gamma", "t_l"), (G, T),
           lambda x, n: _schedule(ilc.ConstantRule(x[0], x[1], PAPER_ADVANCE, **_COMMON), n)),
    Family("per-axis", ("gamma_x", "gamma_y", "gamma_theta", "t_l_x", "t_l_y", "t_l_theta"), (G, G, G, T, T, T),
           lambda x, n: _schedule(ilc.ConstantRule(tuple(x[:3]), tuple(x[3:]), PAPER_ADVANCE, **_COMMON), n)),
    Family("two-phase", ("gamma_1", "t_l_1", "n", "gamma_2", "t_l_2"), (G, T, (1, 8), G, T),
           lambda x, n: _schedule(PhaseRule(x[0], x[1], int(round(x[2])), x[3], x[4]), n),
           (False, False, True, False, False)),
    Family("geometric", ("gamma_0", "rho", "t_l"), (G, (0.6, 1.0), T),
           lambda x, n: _schedule(GeometricRule(*x), n)),
    Family("sa", ("a", "b", "t_l"), ((0.1, 8.0), (0.0, 10.0), T),
           lambda x, n: _schedule(StochasticApproximationRule(*x), n)),
    Family("adaptive", ("gamma0", "gamma_up", "gamma_down", "t_l_scale0", "t_l_shrink"),
           ((0.05, 1.0), (1.0, 1.6), (0.2, 0.9), (1.0, 4.0), (0.4, 0.95)), _adaptive),
    Family("norm-optimal", ("log10_weight",), ((-4.0, 1.0),), lambda x, n: NormOptimalTuner(n, 10.0 ** x[0])),
)}
"""The tuned families, by name (``baselines.tuning`` searches each per track)."""


@dataclass
class NormOptimalTuner:
    """Norm-optimal ILC with an identified G_c, as a tuner that drives its own episodes: pass 1 is the
    paper's first update (γ 0.5, N 60, advance 40); an FIR model of G_c (2 s) is identified from
    passes 0 and 1 (1 s of taps); every later update is ``ilc.NormOptimal(model, weight)``, constrained and masked
    as the environment's LSI² update is. Same scenarios, noise, shift events and divergence rules."""

    name: str
    weight: float
    model_length_s: float = 1.0
    rtol: float = 1e-3
    """Conjugate-gradient tolerance of each update (1e-3: a pass costs ~0.1 s instead of seconds)."""
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, env: Any) -> np.ndarray:  # pragma: no cover - runner drives it
        raise NotImplementedError("NormOptimalTuner drives its episodes with runner()")

    def runner(self, track: Track, split: str, scenario: int, seed: int) -> Any:
        from .episodes import TrackEpisode, _row, episode_shift

        shift = episode_shift(track, split, scenario)
        env = make_track_env(iterations=track.iterations, shift=shift, split=split,
                             scenario=scenario if split != "paper" else None)
        try:
            _, info = env.reset(seed=seed)
            base = env.unwrapped
            episode = TrackEpisode(self.name, track.name, split, scenario, seed, track.iterations, [_row(info)], [1.0],
                                   shift=None if shift is None else shift.as_dict(), group=base.scenario.group)
            first = base.settings_to_action(0.5, (60 - 1) * base.dt / 2, PAPER_ADVANCE)
            done, i = False, 0
            while not done:
                if i == 1:
                    self._switch_to_norm_optimal(base)
                _, _, terminated, truncated, info = env.step(first)
                episode.sigma.append(_row(info))
                episode.rho.append(float(info["rho"]))
                settings = dict(info["settings"])
                if i >= 1:
                    settings.update(law="norm-optimal", weight=self.weight)
                episode.settings.append(settings)
                done, i = terminated or truncated, i + 1
            episode.diverged, episode.reason = bool(info["diverged"]), info["reason"]
            return episode
        finally:
            env.close()

    def _switch_to_norm_optimal(self, base: Any) -> None:
        learner = getattr(base, "_learner", None)
        if not isinstance(learner, ilc.Learner):
            raise RuntimeError("norm-optimal needs ODV-ZPathILC-v0's learning step (env.unwrapped._learner)")
        h = base.history
        model = ilc.identify_impulse_response(h[0].u_ff, h[0].u_fb, h[1].u_ff, h[1].u_fb, h.dt,
                                              length=self.model_length_s)
        law = ilc.NormOptimal(model, weight=self.weight, rtol=self.rtol)
        base._learner = dataclasses.replace(learner, law=lambda settings: law)


def untuned(name: str) -> Any:
    """The untuned rules: ``paper`` and ``pi-only``."""
    from .tuners import make_schedule_tuner

    if name == "pi-only":
        tuner = make_schedule_tuner("constant:0,0")
        tuner.name = "pi-only"
        return tuner
    return make_schedule_tuner(name)


def describe(family: str, x: Sequence[float]) -> str:
    f = FAMILIES[family]
    return ", ".join(f"{n}={v:.3g}" for n, v in zip(f.names, x)) if f.names else ""

