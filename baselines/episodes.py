"""Track episodes (benchmark protocol v2): one tuner, one scenario, one track, scored as the reward pays.

Episode e of a track on a split plays scenario e with ``reset(seed=seed + e)`` (the same for every
tuner: same scenario, same sensor noise, same shift event). Its scores, on ρ_i = mean_axes σ_i/σ_0
(``odv_env.tracks``; ρ = ``DIVERGED_RATIO`` = 5 from a divergent pass on):

  final   ρ_K, the final-σ score (lower is better; 1 = no better than feedback alone): the headline
  auc     the mean of ρ_1..ρ_K (the area under the learning curve)
  diverged  the episode ended on divergence

The learned tuners' reward is ρ_{i-1} - ρ_i, so their undiscounted return is 1 - final.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from odv_env.splits import ShiftEvent, scenario_shift
from odv_env.tracks import DIVERGED_RATIO, TRACK_KWARGS, TRACKS, Track, make_track_env

from .tuners import ScheduleTuner, Tuner


@dataclass
class TrackEpisode:
    """One tuner's run of one track episode: σ per pass (x m, y m, θ deg), ρ per pass, settings."""

    tuner: str
    track: str
    split: str
    scenario: int
    seed: int
    """The reset seed (sensor noise)."""
    iterations: int
    sigma: list[list[float]]
    rho: list[float]
    settings: list[dict[str, Any]] = field(default_factory=list)
    diverged: bool = False
    reason: str = ""
    shift: dict[str, Any] | None = None
    group: str = ""
    training_seed: int | None = None
    """The learned tuner's training seed (None for a rule)."""

    def curve(self) -> np.ndarray:
        """ρ_0..ρ_K, padded with ``DIVERGED_RATIO`` after a divergent pass."""
        rho = np.full(self.iterations + 1, DIVERGED_RATIO)
        rho[:len(self.rho)] = self.rho
        return rho

    @property
    def final(self) -> float:
        return float(self.curve()[-1])

    @property
    def auc(self) -> float:
        return float(np.mean(self.curve()[1:]))


def inner_env_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """A tuner's env kwargs without the split and the training-only wrapper settings."""
    return {k: v for k, v in kwargs.items() if k not in TRACK_KWARGS and k not in ("split", "scenario")}


def episode_shift(track: Track, split: str, scenario: int) -> ShiftEvent | None:
    return scenario_shift(split, scenario, track.iterations) if track.shift else None


def run_track_episode(tuner: Tuner, track: str | Track, split: str, scenario: int, seed: int,
                      training_seed: int | None = None) -> TrackEpisode:
    """Play one track episode with ``tuner`` choosing every update (its own env variant)."""
    track = TRACKS[track] if isinstance(track, str) else track
    if getattr(tuner, "runner", None) is not None:  # a tuner that drives the trials itself (norm-optimal ILC)
        return tuner.runner(track, split, scenario, seed)
    shift = episode_shift(track, split, scenario)
    env = make_track_env(iterations=track.iterations, shift=shift, split=split, centre=tuner.env_kwargs.get("centre"),
                         scenario=scenario if split != "paper" else None, **inner_env_kwargs(tuner.env_kwargs))
    try:
        observation, info = env.reset(seed=seed)
        tuner.reset()
        base = env.unwrapped
        episode = TrackEpisode(tuner.name, track.name, split, scenario, seed, track.iterations,
                               [_row(info)], [1.0], shift=None if shift is None else shift.as_dict(),
                               group=base.scenario.group, training_seed=training_seed)
        done = False
        while not done:
            action = tuner.act(observation, env)
            observation, _, terminated, truncated, info = env.step(action)
            episode.sigma.append(_row(info))
            episode.rho.append(float(info["rho"]))
            episode.settings.append(info["settings"])
            done = terminated or truncated
        episode.diverged, episode.reason = bool(info["diverged"]), info["reason"]
        return episode
    finally:
        env.close()


def _row(info: dict[str, Any]) -> list[float]:
    return [float(v) for v in info["sigma"].values()]


def run_track(tuner: Tuner, track: str | Track, split: str, scenarios: Sequence[int], seed: int,
              training_seed: int | None = None, workers: int | None = 1,
              on_episode: Callable[[], Any] | None = None) -> list[TrackEpisode]:
    """Episodes on ``scenarios`` (episode e: reset seed ``seed + scenario``). A rule's run on
    ``workers`` threads (numbers as a sequential run's); anything else one after another."""
    from .parallel import map_ordered

    if not isinstance(tuner, ScheduleTuner):
        workers = 1
    return map_ordered(lambda s: run_track_episode(tuner, track, split, s, seed + s, training_seed),
                       list(scenarios), workers, on_episode)


def scores(episodes: Sequence[TrackEpisode], key: str = "final") -> np.ndarray:
    return np.array([getattr(e, key) for e in episodes], dtype=float)


def episode_to_dict(e: TrackEpisode) -> dict[str, Any]:
    return asdict(e)
