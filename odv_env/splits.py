"""The generated splits' ranges, their entropy, the sealed-split guard and the shift events.

The table (benchmark protocol v2, ``docs/benchmark/protocol.md``): every ``test`` value lies in a
gap of train's bands or beyond train's envelope, with a buffer on every axis, so no test value can
be drawn in training or validation. ``validation`` is drawn from train's ranges with its own
entropy (in-distribution selection); ``test`` was drawn with entropy never used before v2 and has
two groups, by index parity:

* ``interp`` (even indices): every axis in a gap between two train bands (interpolation);
* ``extrap`` (odd indices): script length (command count, duration), vehicle factors and
  sensor-noise factor beyond train's envelope (extrapolation); the other axes as ``interp``.

``stress`` is beyond every training range at once (faster, faster reversals through shorter
commands, faster spins, heavier or lighter by more, noisier): its own generator, for the
``stress`` track.

==========================  ============================  ================  ==================  ==================
quantity                    train / validation            test interp       test extrap         stress
==========================  ============================  ================  ==================  ==================
commands per script         5, 6 or 9                     7                 11 or 12            7 or 8
script duration (drawn)     15 -- 22 or 33 -- 38 s        25 -- 30 s        42 -- 48 s          11.5 -- 14 s
shortest command            2 s                           2 s               2 s                 1.2 s
translation speed           0.5 -- 0.88 or 1.47 -- 1.6    1.0 -- 1.35       1.0 -- 1.35         1.66 -- 1.75 m/s
corner                      0 -- 80 or 160 -- 180 deg     95 -- 145         95 -- 145           160 -- 180 deg
arc radius                  0.9 -- 1.05 or 2.1 -- 4.0 m   1.25 -- 1.85      1.25 -- 1.85        0.7 -- 0.82 m
spin while travelling       0 -- 10 or 27 -- 32 deg/s     14 -- 23          14 -- 23            35 -- 40 deg/s
spin in place               15 -- 26 or 50 -- 60 deg/s    31 -- 44          31 -- 44            65 -- 72 deg/s
vehicle factors |log f|     [0, ln 1.15] or               [ln 1.22,         [ln 1.7, ln 1.85]   [ln 1.95, ln 2.1]
                            [ln 1.5, ln 1.6]              ln 1.42]
sensor-noise factor         0.5 -- 1.35 or 2.15 -- 2.5    1.5 -- 2.0        2.7 -- 3.0          3.3 -- 3.8
Gauss-Markov share          1/2                           1/2               1/2                 1/2
Gauss-Markov time const.    0.2 -- 0.7 or 6 -- 10 s       1.2 -- 4.5        1.2 -- 4.5          12 -- 15 s
Gauss-Markov / white ratio  0.5 -- 0.95 or 2.05 -- 2.5    1.15 -- 1.85      1.15 -- 1.85        2.8 -- 3.2
==========================  ============================  ================  ==================  ==================

Sealed splits: ``seal("test")`` (or the environment variable ``ODV_SEALED_SPLITS=test``, which
subprocesses inherit) makes every later ``make_scenario("test", ...)`` raise
:class:`SealedSplitError`. Training (``odv-ilc train``) and selection (rule tuning, checkpoint
choice) seal ``test`` before they start, so no code path of theirs can read it.

Shift events (the ``shift`` track): at a pass drawn in the middle half of the episode the vehicle
or the sensor changes, unobserved -- a payload (mass and yaw inertia up), a tyre friction drop, a
noise-level rise, or a change of noise model (white <-> Gauss-Markov). Train/validation draw the
magnitudes from one range, test and stress from a larger one beyond it (extrapolation).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

SPLITS = ("paper", "train", "validation", "test", "stress")
TEST_SIZE = 100
"""Scenarios in the fixed ``test`` list (even: interp group, odd: extrap group)."""
VALIDATION_SIZE = 200
"""Scenarios in the fixed ``validation`` list."""
STRESS_SIZE = 100
"""Scenarios in the fixed ``stress`` list."""
TRAIN_SIZE = 2**31
"""``train`` indices a Generator picks from (any int >= 0 is a valid train index)."""
SIZES = {"test": TEST_SIZE, "validation": VALIDATION_SIZE, "stress": STRESS_SIZE, "train": TRAIN_SIZE}

ENTROPY = {"train": 0x7A1_0D5, "validation": 0x5A1_1DA7E, "test": 0x2F6C_91B3_D04E, "stress": 0x57_8E55}
"""Fixed: changing one changes every scenario of its split. ``test``'s is v2's fresh entropy (the v1
test split's was 0x7E570D5), ``validation``'s and ``stress``'s are new too."""
SHIFT_ENTROPY = 0x5_41F7
SEALED_ENV = "ODV_SEALED_SPLITS"
"""Environment variable: comma-separated splits that may not be read in this process tree."""

Bands = tuple[tuple[float, float], ...]
"""A range made of disjoint bands (lo, hi); a value is drawn uniformly over their union."""


@dataclass(frozen=True)
class Ranges:
    """The sub-ranges of one split (group) of the generator (the module docstring's table)."""

    n_commands: tuple[int, ...]  # the allowed counts
    duration_s: Bands
    speed_m_s: Bands
    corner_deg: Bands
    radius_m: Bands
    travel_spin_deg_s: Bands
    spin_in_place_deg_s: Bands
    factor_log: Bands  # |log factor| range; factor = exp(+-u)
    noise_factor: Bands
    markov_share: float  # probability of the Gauss-Markov noise model (else white)
    markov_time_constant_s: Bands
    markov_ratio: Bands  # correlated over white standard deviation
    min_command_s: float = 2.0


_L = math.log
_TRAIN = Ranges(n_commands=(5, 6, 9), duration_s=((15.0, 22.0), (33.0, 38.0)), speed_m_s=((0.5, 0.88), (1.47, 1.6)),
                corner_deg=((0.0, 80.0), (160.0, 180.0)), radius_m=((0.9, 1.05), (2.1, 4.0)),
                travel_spin_deg_s=((0.0, 10.0), (27.0, 32.0)), spin_in_place_deg_s=((15.0, 26.0), (50.0, 60.0)),
                factor_log=((0.0, _L(1.15)), (_L(1.5), _L(1.6))), noise_factor=((0.5, 1.35), (2.15, 2.5)),
                markov_share=0.5, markov_time_constant_s=((0.2, 0.7), (6.0, 10.0)),
                markov_ratio=((0.5, 0.95), (2.05, 2.5)))
_INTERP = Ranges(n_commands=(7,), duration_s=((25.0, 30.0),), speed_m_s=((1.0, 1.35),), corner_deg=((95.0, 145.0),),
                 radius_m=((1.25, 1.85),), travel_spin_deg_s=((14.0, 23.0),), spin_in_place_deg_s=((31.0, 44.0),),
                 factor_log=((_L(1.22), _L(1.42)),), noise_factor=((1.5, 2.0),), markov_share=0.5,
                 markov_time_constant_s=((1.2, 4.5),), markov_ratio=((1.15, 1.85),))
_EXTRAP = Ranges(n_commands=(11, 12), duration_s=((42.0, 48.0),), speed_m_s=_INTERP.speed_m_s,
                 corner_deg=_INTERP.corner_deg, radius_m=_INTERP.radius_m, travel_spin_deg_s=_INTERP.travel_spin_deg_s,
                 spin_in_place_deg_s=_INTERP.spin_in_place_deg_s, factor_log=((_L(1.7), _L(1.85)),),
                 noise_factor=((2.7, 3.0),), markov_share=0.5, markov_time_constant_s=_INTERP.markov_time_constant_s,
                 markov_ratio=_INTERP.markov_ratio)
_STRESS = Ranges(n_commands=(7, 8), duration_s=((11.5, 14.0),), speed_m_s=((1.66, 1.75),),
                 corner_deg=((160.0, 180.0),), radius_m=((0.7, 0.82),), travel_spin_deg_s=((35.0, 40.0),),
                 spin_in_place_deg_s=((65.0, 72.0),), factor_log=((_L(1.95), _L(2.1)),), noise_factor=((3.3, 3.8),),
                 markov_share=0.5, markov_time_constant_s=((12.0, 15.0),), markov_ratio=((2.8, 3.2),),
                 min_command_s=1.2)
SPLIT_RANGES: dict[str, Ranges] = {"train": _TRAIN, "validation": _TRAIN, "test-interp": _INTERP,
                                   "test-extrap": _EXTRAP, "stress": _STRESS}
"""Ranges per split or test group (the module docstring's table)."""
INTERPOLATION_AXES = ("speed", "corner", "arc radius", "spin rates", "Gauss-Markov time constant and ratio")
EXTRAPOLATION_AXES = ("command count", "duration", "vehicle factors", "sensor-noise factor")
"""Test's extrap group goes beyond train on these; the interp group on none."""


def test_group(index: int) -> str:
    """The test group of test scenario ``index``: ``"interp"`` (even) or ``"extrap"`` (odd)."""
    return "interp" if index % 2 == 0 else "extrap"


test_group.__test__ = False  # not a pytest test, despite the name


def ranges_for(split: str, index: int) -> Ranges:
    return SPLIT_RANGES[f"test-{test_group(index)}"] if split == "test" else SPLIT_RANGES[split]


# --------------------------------------------------------------------------- sealed splits


class SealedSplitError(PermissionError):
    """A sealed split was read (training and selection must never read ``test``)."""


_sealed: set[str] = set()


def seal(*splits: str) -> None:
    """Forbid reading ``splits`` in this process and in every process it starts from now on."""
    for split in splits:
        if split not in SPLITS:
            raise ValueError(f"cannot seal {split!r}: the splits are {SPLITS}")
    _sealed.update(splits)
    os.environ[SEALED_ENV] = ",".join(sorted(sealed_splits()))


def unseal(*splits: str) -> None:
    """Undo :func:`seal` (tests only; training and selection never unseal)."""
    _sealed.difference_update(splits)
    left = sorted(sealed_splits() - set(splits))
    if left:
        os.environ[SEALED_ENV] = ",".join(left)
    else:
        os.environ.pop(SEALED_ENV, None)


class sealed:
    """Context manager: :func:`seal` the splits inside, restore the previous seals on exit."""

    def __init__(self, *splits: str) -> None:
        self.splits = splits

    def __enter__(self) -> "sealed":
        self._before = (set(_sealed), os.environ.get(SEALED_ENV))
        seal(*self.splits)
        return self

    def __exit__(self, *exc: object) -> None:
        before, variable = self._before
        _sealed.clear()
        _sealed.update(before)
        if variable is None:
            os.environ.pop(SEALED_ENV, None)
        else:
            os.environ[SEALED_ENV] = variable


def sealed_splits() -> set[str]:
    from_env = {s for s in os.environ.get(SEALED_ENV, "").split(",") if s}
    return _sealed | from_env


def check_not_sealed(split: str) -> None:
    if split in sealed_splits():
        raise SealedSplitError(f"the {split!r} split is sealed in this process (training and selection may not "
                               f"read it; {SEALED_ENV}={os.environ.get(SEALED_ENV, '')!r})")


# --------------------------------------------------------------------------- shift events


@dataclass(frozen=True)
class ShiftEvent:
    """A change of the vehicle or sensor before pass ``at_pass`` (1-based: passes ``at_pass``.. run on
    the changed vehicle). kind: ``payload`` (mass and yaw inertia x factor), ``friction`` (tyre
    friction x factor), ``noise`` (both white noise std x factor), ``noise-model`` (white ->
    Gauss-Markov with ratio ``factor`` and a 3 s time constant, or Gauss-Markov -> white)."""

    at_pass: int
    kind: str
    factor: float

    def as_dict(self) -> dict[str, float | int | str]:
        return {"at_pass": self.at_pass, "kind": self.kind, "factor": self.factor}


SHIFT_KINDS = ("payload", "friction", "noise", "noise-model")
SHIFT_MAGNITUDES = {
    "in": {"payload": (1.15, 1.3), "friction": (0.75, 0.87), "noise": (1.4, 1.8), "noise-model": (1.0, 1.5)},
    "out": {"payload": (1.4, 1.6), "friction": (0.55, 0.68), "noise": (2.0, 2.5), "noise-model": (1.8, 2.2)},
}
"""Factor ranges: "in" for train/validation, "out" (beyond, with a gap) for test and stress."""


def shift_event(rng: np.random.Generator, iterations: int, magnitudes: str) -> ShiftEvent:
    """A shift at a pass uniform in the middle half of a K-pass episode (at least pass 2)."""
    lo, hi = max(2, int(math.ceil(iterations / 4))), max(2, int(math.floor(3 * iterations / 4)))
    at = int(rng.integers(lo, hi + 1))
    kind = SHIFT_KINDS[int(rng.integers(len(SHIFT_KINDS)))]
    a, b = SHIFT_MAGNITUDES[magnitudes][kind]
    return ShiftEvent(at, kind, float(rng.uniform(a, b)))


def scenario_shift(split: str, index: int, iterations: int) -> ShiftEvent:
    """The fixed shift event of scenario ``index`` of ``split`` on a K-pass shift-track episode."""
    rng = np.random.default_rng([SHIFT_ENTROPY, ENTROPY.get(split, 0), index, iterations])
    return shift_event(rng, iterations, "in" if split in ("train", "validation") else "out")
