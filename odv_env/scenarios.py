"""Scenarios: a Z-command script plus a vehicle, deterministic from a split and an index.

A :class:`Scenario` is what one environment episode (or one ILC run) is played on: the script text,
the :class:`~odv_env.params.SimConfig` (vehicle, wheel loops, outer loop, sensor noise) and a record
of how it was drawn. :func:`make_scenario` builds one from a named split and an index (or a
``numpy.random.Generator``, which picks the index); every number comes from
``numpy.random.default_rng([split entropy, index])``, so scenario i of a split is the same for
everyone (on the same numpy, whose ``Generator`` streams are stable across releases in practice).

Splits
------
``paper``
    The paper's Z-path (``odv_env.ZPATH_SCRIPT``) on the default vehicle with the default noise.
    One scenario (index 0).
``train``
    An unbounded family: index 0, 1, 2, ... (a ``Generator`` picks an index in [0, 2**31)).
``validation``
    A fixed list of ``VALIDATION_SIZE`` scenarios from train's ranges with their own entropy: every
    choice (training length, hyperparameters, action ranges, checkpoint, rule constants) is made on
    ``train`` and ``validation`` only.
``test``
    A fixed list of :data:`TEST_SIZE` scenarios drawn with fresh entropy, held out from ``train`` on
    every axis with a buffer gap; even indices are the ``interp`` group (every axis between train's
    bands), odd ones the ``extrap`` group (script length, vehicle and noise factors beyond
    train's). Sealed (``odv_env.splits.seal``) in training and selection.
``stress``
    A fixed list of ``STRESS_SIZE`` scenarios beyond every training range at once.

The ranges are the table of :mod:`odv_env.splits` (benchmark protocol v2). A value is drawn
uniformly over the union of its bands. Every script uses all five Z-commands (translate,
translatewithspin, curvewithspin, curvewithfixedorientation, spininplace) in a random order, plus
more drawn from the four moving ones; each command lasts at least 2 s (stress: 1.2 s). The
vehicle factors multiply these defaults, each drawn log-uniformly on a random side, independently:
``VehicleParams.mass_kg``, ``yaw_inertia_kg_m2``, ``friction_coefficient``, the tyre stiffness
(``tyre_stiffness``: one factor on both ``longitudinal_stiffness_n`` and
``cornering_stiffness_n_per_rad``), ``drive_mass_kg`` (drive-motor lag), ``steer_inertia_kg_m2``
(steering-motor lag), and ``WheelControlParams.drive_kp_n_per_m_s``, ``steer_kp_n_m_per_rad``
(wheel-loop gains). The noise factor multiplies both white ``SensorParams`` standard deviations.
The noise model (``odv_env.sensors``) is drawn in every generated split: white, or white plus a
Gauss-Markov error whose standard deviations are the ratio times the white ones (the scenario's
``factors`` then record ``markov_time_constant_s`` and ``markov_ratio``); the paper split keeps
the default white noise. The outer PI loop is the operator's and stays at its default.

Every generated script is valid (``trajectory()`` accepts it; tests check it over many indices)
and the vehicle stays finite on it (the test split is checked in full). Script numbers are rounded
(mm, 0.001 m/s, 0.01 deg) so the text is short; the geometry is tracked from the rounded values.

Sampled trajectories are cached by script text (scenarios are replayed many times), up to
:data:`TRAJECTORY_CACHE_BYTES` in all (:data:`trajectory_cache`): a long custom script samples to
about 150 MB, so a cache bounded by count would hold gigabytes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .params import SensorParams, SimConfig
from .zcommands import (
    CurveWithFixedOrientation,
    CurveWithSpin,
    SpinInPlace,
    Trajectory,
    Translate,
    TranslateWithSpin,
    ZPATH_SCRIPT,
    format_script,
    trajectory,
)

from .splits import (SIZES, SPLIT_RANGES, SPLITS, STRESS_SIZE, TEST_SIZE, TRAIN_SIZE, VALIDATION_SIZE, Bands,
                     Ranges, ShiftEvent, check_not_sealed, ranges_for, test_group)
from .splits import ENTROPY as _ENTROPY

__all__ = ["DT", "OPTION_KEYS", "SPLITS", "SPLIT_RANGES", "STRESS_SIZE", "TEST_SIZE", "TRAIN_SIZE", "VALIDATION_SIZE",
           "Scenario", "apply_shift", "episode_scenario", "make_scenario", "select_scenario", "test_scenarios"]

DT = 0.01
"""Control period of every scenario's trajectory [s] (the paper's step)."""

def _draw(rng: np.random.Generator, bands: Bands) -> float:
    """Uniform over the union of the bands, with one draw (for one band: exactly rng.uniform(lo, hi))."""
    u = rng.uniform(0.0, sum(hi - lo for lo, hi in bands))
    for lo, hi in bands:
        if u <= hi - lo:
            return lo + u
        u -= hi - lo
    return bands[-1][1]


_VEHICLE_FACTORS = ("mass_kg", "yaw_inertia_kg_m2", "friction_coefficient", "tyre_stiffness",
                    "drive_mass_kg", "steer_inertia_kg_m2")
_TYRE_STIFFNESSES = ("longitudinal_stiffness_n", "cornering_stiffness_n_per_rad")  # "tyre_stiffness" scales both
_WHEEL_FACTORS = ("drive_kp_n_per_m_s", "steer_kp_n_m_per_rad")


@dataclass(frozen=True)
class Scenario:
    """One script on one vehicle.

    name: ``"paper"``, ``"train-<index>"``, ``"test-<index>"`` or ``"custom"``; split and index
    say where it came from (None for a custom one); script: Z-command text; config: the vehicle;
    factors: the multipliers drawn for it, as (field, factor) pairs (empty for paper and custom).
    """

    name: str
    split: str | None
    index: int | None
    script: str
    config: SimConfig
    factors: tuple[tuple[str, float], ...] = ()
    group: str = ""
    """The test group (``"interp"`` or ``"extrap"``); empty for the other splits."""

    def trajectory(self, dt: float = DT) -> Trajectory:
        """The sampled reference (cached: scenarios are replayed many times)."""
        return _trajectory(self.script, dt)

    @classmethod
    def custom(cls, script: str, config: SimConfig | None = None) -> "Scenario":
        """A scenario from any valid script and vehicle (checked now, not at the first pass)."""
        if not isinstance(script, str):
            raise TypeError(f"script must be Z-command text (str), got {type(script).__name__}")
        config = SimConfig() if config is None else config
        if not isinstance(config, SimConfig):
            raise TypeError(f"config must be an odv_env.SimConfig, got {type(config).__name__}")
        _trajectory(script, DT)  # raises ZCommandError on a bad script
        return cls("custom", None, None, script, config)


TRAJECTORY_CACHE_BYTES = 256 * 2**20
"""The most bytes the trajectory cache holds (arrays and script texts); the least recently used
trajectories go first. 256 MiB: every generated scenario's (well under 1 MB each), or one
2 M-step custom script (about 150 MB)."""


class TrajectoryCache:
    """Sampled trajectories by (script, dt), bounded in bytes, least recently used dropped first.

    ``max_bytes`` None reads :data:`TRAJECTORY_CACHE_BYTES` at each insertion, so setting that
    constant configures the shared cache. A trajectory larger than the bound is returned but not
    kept. Thread-safe: environments may be stepped from threads. Trajectories are read-only, so
    sharing one is safe."""

    def __init__(self, max_bytes: int | None = None) -> None:
        self.max_bytes = max_bytes
        self._items: OrderedDict[tuple[str, float], tuple[Trajectory, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @property
    def limit(self) -> int:
        return TRAJECTORY_CACHE_BYTES if self.max_bytes is None else self.max_bytes

    @property
    def nbytes(self) -> int:
        """Bytes held now."""
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, key: tuple[str, float]) -> bool:
        return key in self._items

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    def get(self, script: str, dt: float) -> Trajectory:
        key = (script, float(dt))
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit[0]
        value = trajectory(script, dt)  # outside the lock: a long script takes a while to sample
        size = sys.getsizeof(script) + sum(a.nbytes for a in (value.t, value.pose, value.velocity,
                                                                value.acceleration, value.segment_starts))
        with self._lock:
            if key in self._items:  # another thread sampled it meanwhile
                return self._items[key][0]
            if size <= self.limit:
                self._items[key] = (value, size)
                self._bytes += size
                while self._bytes > self.limit:
                    _, (_, dropped) = self._items.popitem(last=False)
                    self._bytes -= dropped
        return value


trajectory_cache = TrajectoryCache()
"""The cache every scenario's ``trajectory()`` goes through."""


def _trajectory(script: str, dt: float) -> Trajectory:
    return trajectory_cache.get(script, dt)


def check_split(split: str) -> str:
    """``split`` if it is one of `SPLITS`; else a ValueError naming them."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return split


def make_scenario(split: str, which: int | np.random.Generator | None = None) -> Scenario:
    """Scenario ``which`` of ``split`` (``"paper"``, ``"train"``, ``"validation"``, ``"test"``, ``"stress"``).

    ``which`` is an index (train: any int >= 0; test: 0 .. TEST_SIZE-1; paper: 0 or None) or a
    ``numpy.random.Generator`` that draws the index (one ``integers`` call), so that a scenario drawn
    at random is still "scenario i" and can be rebuilt from its name.
    """
    check_split(split)
    if split == "paper":
        if which is not None and not isinstance(which, np.random.Generator) and which != 0:
            raise ValueError(f"the paper split has one scenario (index 0), got {which!r}")
        return _paper()
    check_not_sealed(split)
    size = SIZES[split]
    if isinstance(which, np.random.Generator):
        which = int(which.integers(size))
    if which is None or isinstance(which, bool) or not isinstance(which, (int, np.integer)):
        raise ValueError(f"a {split} scenario needs an index (int) or a numpy Generator, got {which!r}")
    which = int(which)
    if which < 0 or which >= size:
        high = "inf" if split == "train" else f"{size - 1}"
        raise ValueError(f"{split} scenario index must be in [0, {high}], got {which}")
    return _generated(split, which)


def test_scenarios(count: int = TEST_SIZE) -> list[Scenario]:
    """The first ``count`` scenarios of the fixed test list (e.g. a benchmark's "first 20")."""
    if not 0 <= count <= TEST_SIZE:
        raise ValueError(f"count must be in [0, {TEST_SIZE}], got {count}")
    return [make_scenario("test", i) for i in range(count)]


test_scenarios.__test__ = False  # not a pytest test, despite the name


OPTION_KEYS = ("split", "scenario", "script", "config")
"""The reset options the environments take (each optional)."""


def episode_scenario(split: str, scenario: int | Scenario | None, script: str | None, config: SimConfig | None,
                     options: dict | None, rng: np.random.Generator) -> Scenario:
    """An environment's next scenario: its constructor's choice with the reset ``options`` on top.

    Each of the four keys of ``options`` replaces the constructor's value for this episode only;
    a ``split`` without a ``scenario`` draws a scenario of that split with ``rng``.
    """
    options = {} if options is None else dict(options)
    unknown = set(options) - set(OPTION_KEYS)
    if unknown:
        raise ValueError(f"unknown reset option(s) {sorted(unknown)}; the options are {OPTION_KEYS}")
    split = check_split(options.get("split", split))
    scenario = options.get("scenario", None if "split" in options else scenario)
    return select_scenario(split, scenario, rng, script=options.get("script", script),
                           config=options.get("config", config))


def select_scenario(split: str, scenario: int | Scenario | None, rng: np.random.Generator,
                    script: str | None = None, config: SimConfig | None = None) -> Scenario:
    """What an environment plays on: the given Scenario, or scenario ``scenario`` of ``split``
    (None: drawn with ``rng``), then with ``script`` and/or ``config`` put in its place if given."""
    if isinstance(scenario, Scenario):
        base = scenario
    else:
        base = make_scenario(split, rng if scenario is None and split != "paper" else scenario)
    if script is None and config is None:
        return base
    custom = Scenario.custom(base.script if script is None else script, base.config if config is None else config)
    return dataclasses.replace(custom, name=f"{base.name}+custom")


@functools.lru_cache(maxsize=1)
def _paper() -> Scenario:
    return Scenario("paper", "paper", 0, ZPATH_SCRIPT, SimConfig())


@functools.lru_cache(maxsize=4 * TEST_SIZE)
def _generated(split: str, index: int) -> Scenario:
    rng = np.random.default_rng([_ENTROPY[split], index])
    ranges = ranges_for(split, index)
    script = _script(rng, ranges)
    config, factors = _vehicle(rng, ranges)
    return Scenario(f"{split}-{index}", split, index, script, config, factors,
                    test_group(index) if split == "test" else "")


# --------------------------------------------------------------------------- scripts


def _script(rng: np.random.Generator, r: Ranges) -> str:
    """A random script: all five commands in random order plus extra moving ones, timed to the split."""
    moving = ("translate", "translatewithspin", "curvewithspin", "curvewithfixedorientation")
    n = int(r.n_commands[int(rng.integers(len(r.n_commands)))]) if len(r.n_commands) > 1 else int(r.n_commands[0])
    kinds = list(moving) + ["spininplace"] + list(rng.choice(moving, size=n - 5))
    kinds = [kinds[i] for i in rng.permutation(n)]
    total = _draw(rng, r.duration_s)
    durations = r.min_command_s + (total - r.min_command_s * n) * rng.dirichlet(np.full(n, 2.0))

    x = y = 0.0
    heading = 0.0  # direction of travel [rad]
    theta = 0.0  # body orientation [deg], unwrapped as in the script
    commands = []
    for kind, d in zip(kinds, durations):
        if kind == "spininplace":
            rate = _draw(rng, r.spin_in_place_deg_s)
            theta = _deg(theta + _sign(rng) * rate * d)
            commands.append(SpinInPlace(theta, _deg(rate)))
            continue
        v = _speed(_draw(rng, r.speed_m_s))
        heading += _sign(rng) * math.radians(_draw(rng, r.corner_deg))
        spin = _sign(rng) * _draw(rng, r.travel_spin_deg_s) * d
        if kind in ("translate", "translatewithspin"):
            length = v * d
            x, y = _m(x + length * math.cos(heading)), _m(y + length * math.sin(heading))
            if kind == "translate":
                commands.append(Translate(x, y, v))
            else:
                theta = _deg(theta + spin)
                commands.append(TranslateWithSpin(x, y, v, theta))
            continue
        radius = _draw(rng, r.radius_m)
        turn = _sign(rng)  # +1 counter-clockwise (centre on the left of travel), -1 clockwise
        cx = _m(x - turn * radius * math.sin(heading))
        cy = _m(y + turn * radius * math.cos(heading))
        rx, ry = x - cx, y - cy
        sweep = _deg(turn * math.degrees(v * d / math.hypot(rx, ry)))
        c, s = math.cos(math.radians(sweep)), math.sin(math.radians(sweep))
        x, y = cx + rx * c - ry * s, cy + rx * s + ry * c  # exact end, from the rounded numbers
        heading = math.atan2(y - cy, x - cx) + turn * 0.5 * math.pi
        if kind == "curvewithspin":
            theta = _deg(theta + spin)
            commands.append(CurveWithSpin(cx, cy, sweep, v, theta))
        else:
            commands.append(CurveWithFixedOrientation(cx, cy, sweep, v))
    return format_script(commands)


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _m(value: float) -> float:
    return round(value, 3)


def _speed(value: float) -> float:
    return round(value, 3)


def _deg(value: float) -> float:
    return round(value, 2)


# --------------------------------------------------------------------------- vehicles


def _factor(rng: np.random.Generator, r: Ranges) -> float:
    return float(math.exp(_sign(rng) * _draw(rng, r.factor_log)))


def _vehicle(rng: np.random.Generator, r: Ranges) -> tuple[SimConfig, tuple[tuple[str, float], ...]]:
    base = SimConfig()
    factors: list[tuple[str, float]] = []
    vehicle_changes = {}
    for name in _VEHICLE_FACTORS:
        f = _factor(rng, r)
        factors.append((name, f))
        for field_name in (_TYRE_STIFFNESSES if name == "tyre_stiffness" else (name,)):
            vehicle_changes[field_name] = getattr(base.vehicle, field_name) * f
    wheel_changes = {}
    for name in _WHEEL_FACTORS:
        f = _factor(rng, r)
        factors.append((name, f))
        wheel_changes[name] = getattr(base.wheels, name) * f
    noise = float(_draw(rng, r.noise_factor))
    factors.append(("sensor_noise", noise))
    sensor = _sensor(rng, r, base.sensor, noise, factors)
    config = base.replace(vehicle=base.vehicle.replace(**vehicle_changes),
                          wheels=dataclasses.replace(base.wheels, **wheel_changes), sensor=sensor)
    return config, tuple(factors)


def _sensor(rng: np.random.Generator, r: Ranges, base: SensorParams, noise: float,
            factors: list[tuple[str, float]]) -> SensorParams:
    """The scenario's noise model: white, or white plus Gauss-Markov (drawn after everything else, so
    adding the model kept every earlier draw of a scenario)."""
    white = dict(position_noise_m=base.position_noise_m * noise, orientation_noise_rad=base.orientation_noise_rad * noise)
    markov = rng.random() < r.markov_share
    tau = float(_draw(rng, r.markov_time_constant_s))
    ratio = float(_draw(rng, r.markov_ratio))
    if not markov:
        return SensorParams(**white)
    factors += [("markov_time_constant_s", tau), ("markov_ratio", ratio)]
    return SensorParams(**white, model="gauss-markov", markov_position_m=white["position_noise_m"] * ratio,
                        markov_orientation_rad=white["orientation_noise_rad"] * ratio, markov_time_constant_s=tau)


def apply_shift(config: SimConfig, event: ShiftEvent) -> SimConfig:
    """The vehicle and sensor after a shift event (``odv_env.splits.ShiftEvent``)."""
    v, f = config.vehicle, event.factor
    if event.kind == "payload":
        return config.replace(vehicle=v.replace(mass_kg=v.mass_kg * f, yaw_inertia_kg_m2=v.yaw_inertia_kg_m2 * f))
    if event.kind == "friction":
        return config.replace(vehicle=v.replace(friction_coefficient=v.friction_coefficient * f))
    s = config.sensor
    if event.kind == "noise":
        return config.replace(sensor=dataclasses.replace(
            s, position_noise_m=s.position_noise_m * f, orientation_noise_rad=s.orientation_noise_rad * f,
            markov_position_m=s.markov_position_m * f, markov_orientation_rad=s.markov_orientation_rad * f))
    if event.kind == "noise-model":
        if s.model == "gauss-markov":
            return config.replace(sensor=SensorParams(position_noise_m=s.position_noise_m,
                                                      orientation_noise_rad=s.orientation_noise_rad))
        return config.replace(sensor=SensorParams(
            position_noise_m=s.position_noise_m, orientation_noise_rad=s.orientation_noise_rad, model="gauss-markov",
            markov_position_m=s.position_noise_m * f, markov_orientation_rad=s.orientation_noise_rad * f,
            markov_time_constant_s=3.0))
    raise ValueError(f"unknown shift kind {event.kind!r}")
