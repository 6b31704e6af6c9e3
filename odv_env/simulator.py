"""Running passes of the vehicle along a trajectory: whole pass, batch of passes, or step by step.

All three drive the one kernel in `odv_env.kernel`; they differ only in how many control periods
each kernel call covers. A pass starts at rest on the trajectory's first pose with the wheels
pointing forward and the PI integrators empty. Sensor noise is drawn from `numpy.random.default_rng(seed)`
before the pass (`odv_env.sensors`, by the config's noise model), so the same seed gives the same
numbers whatever the interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol, Sequence

import numpy as np

from . import kernel
from .params import SimConfig
from .sensors import draw_noise


class TrajectoryLike(Protocol):
    """What a pass needs of a reference: sample times, pose (m, m, rad) and velocity, each (n, 3)."""

    t: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class PassResult:
    """Signals of one pass, row k at t[k]. Orientation in radians; `error` is what an operator sees.

    error = reference - measured pose (orientation wrapped; the true pose is `true_pose`);
    u_fb = the PI output (the signal the ILC learns from); command = u_fb + u_ff (+ reference
    velocity with the computed-torque feedforward), inertial (m/s, m/s, rad/s);
    wheel_angle (rad) and wheel_speed (m/s at the rim): (n, n_wheels); saturation (n,) uint8: the
    actuator limits each period met (`odv_env.kernel.SAT_*` bit flags, 0 where none did).
    """

    t: np.ndarray
    reference: np.ndarray
    pose: np.ndarray
    true_pose: np.ndarray
    error: np.ndarray
    u_fb: np.ndarray
    u_ff: np.ndarray
    command: np.ndarray
    wheel_angle: np.ndarray
    wheel_speed: np.ndarray
    saturation: np.ndarray

    @property
    def saturated(self) -> np.ndarray:
        """(n,) bool: period k met an actuator limit (wheel speed, drive motor or friction ellipse)."""
        return self.saturation != 0

    def sigma(self) -> dict[str, float]:
        """Table 1's figure: the standard deviation of each error over the pass (theta in degrees)."""
        s = self.error.std(axis=0)
        return {"x": float(s[0]), "y": float(s[1]), "theta_deg": float(np.degrees(s[2]))}


def _check_inputs(trajectory: TrajectoryLike, u_ff: np.ndarray | None, leading: tuple[int, ...] = ()) -> np.ndarray:
    ref = np.asarray(trajectory.pose, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < 2:
        raise ValueError(f"trajectory.pose must have shape (n >= 2, 3), got {ref.shape}")
    shape = leading + ref.shape
    if u_ff is None:
        return np.zeros(shape)
    u = np.asarray(u_ff, dtype=np.float64)
    if u.shape != shape:
        raise ValueError(f"u_ff must have shape {shape} (samples of the trajectory x (x, y, theta)), got {u.shape}")
    if not np.all(np.isfinite(u)):
        bad = np.argwhere(~np.isfinite(u))[0]
        raise ValueError(f"u_ff must be finite; first non-finite value at index {tuple(int(i) for i in bad)}")
    return np.ascontiguousarray(u)


def _noise(config: SimConfig, n: int, dt: float, seed: int | Sequence[int] | None,
           out: np.ndarray | None = None) -> np.ndarray:
    """The pass's sensor noise (n, 3), drawn from default_rng(seed) by the config's noise model."""
    return draw_noise(config.sensor, n, dt, seed, out)


def _dt(trajectory: TrajectoryLike) -> float:
    t = np.asarray(trajectory.t, dtype=np.float64)
    steps = np.diff(t)
    dt = float(steps[0])
    if not (dt > 0 and np.allclose(steps, dt, rtol=1e-9, atol=1e-12)):
        raise ValueError("trajectory.t must be evenly spaced and increasing")
    return dt


def _initial_state(start_pose: np.ndarray, n_wheels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """At rest on the start pose, wheels forward, integrators empty: (body, wheel, pi_integral)."""
    body = np.zeros(kernel.N_BODY_STATE)
    body[:3] = start_pose
    return body, kernel.initial_wheel_state(n_wheels, float(start_pose[2])), np.zeros(3)


class KernelArrays(NamedTuple):
    """The arrays `kernel.run_periods` takes after (k0, k1), in its order: inputs, state, outputs.

    A NamedTuple, so it is still a tuple: `kernel.run_periods(k0, k1, *arrays)` keeps the flat
    arguments numba needs at the jitted boundary, while Python code reads fields by name.
    Rows are periods (n), columns axes (3) or wheels (n_wheels).
    """

    ref_pose: np.ndarray
    ref_vel: np.ndarray
    u_ff: np.ndarray
    noise: np.ndarray
    params: np.ndarray
    wheel_pos: np.ndarray
    body: np.ndarray
    wheel: np.ndarray
    pi_integral: np.ndarray
    true_pose: np.ndarray
    pose: np.ndarray
    error: np.ndarray
    u_fb: np.ndarray
    command: np.ndarray
    wheel_angle: np.ndarray
    wheel_speed: np.ndarray
    saturation: np.ndarray


class PassStepper:
    """Step through one pass period by period, over the same kernel as `simulate_pass`.

    `step(u_ff_k)` runs control period k with feedforward u_ff_k (3,) and returns the row of the
    pass that period produced; `result()` gives the `PassResult` so far. The per-step environment
    uses this; `simulate_pass` is the same thing in a single kernel call.
    """

    def __init__(self, trajectory: TrajectoryLike, config: SimConfig | None = None, seed: int | Sequence[int] | None = 0) -> None:
        self._start(pass_inputs(trajectory, config), seed)

    @classmethod
    def of(cls, inputs: PassInputs, seed: int | Sequence[int] | None = 0) -> PassStepper:
        """A stepper over a trajectory and config packed already (`pass_inputs`; a `Trial` keeps them)."""
        stepper = cls.__new__(cls)
        stepper._start(inputs, seed)
        return stepper

    def _start(self, inputs: PassInputs, seed: int | Sequence[int] | None) -> None:
        self.config, self.trajectory = inputs.config, inputs.trajectory
        self.reference, self.reference_velocity = inputs.reference, inputs.reference_velocity
        self.params, self.wheel_pos = inputs.params, inputs.wheel_pos
        n = inputs.n
        self.noise = inputs.noise(seed)
        nw = self.wheel_pos.shape[0]
        self.body, self.wheel, self.pi_integral = _initial_state(self.reference[0], nw)
        self.u_ff = np.zeros((n, 3))
        # Outputs are written row by row as the periods run, and only rows < k are ever read.
        self._out = {name: np.empty((n, 3)) for name in ("true_pose", "pose", "error", "u_fb", "command")}
        self._out["wheel_angle"] = np.empty((n, nw))
        self._out["wheel_speed"] = np.empty((n, nw))
        self._out["saturation"] = np.empty(n, dtype=np.uint8)
        self.k = 0
        self._borrowed = False  # running on another owner's arrays (use_arrays)

    @property
    def n(self) -> int:
        return self.reference.shape[0]

    @property
    def done(self) -> bool:
        return self.k >= self.n

    def run(self, u_ff: np.ndarray, k_end: int | None = None) -> None:
        """Run periods k .. k_end-1 with u_ff rows k .. k_end-1 taken from the full (n, 3) array."""
        k_end = self.n if k_end is None else k_end
        if not self.k <= k_end <= self.n:
            raise ValueError(f"k_end must be in [{self.k}, {self.n}], got {k_end}")
        self.u_ff[self.k:k_end] = u_ff[self.k:k_end]
        kernel.run_periods(self.k, k_end, *self.kernel_arrays())
        self.k = k_end

    def kernel_arrays(self) -> KernelArrays:
        """The arrays `kernel.run_periods` takes after (k0, k1), in its order (`KernelArrays`).

        For a caller that runs the kernel itself from its own jitted code (the per-step
        environment, where Python-level dispatch per period is what costs): it writes u_ff[k],
        calls `kernel.run_periods(k, k + 1, *arrays)` and then sets `self.k = k + 1`.
        """
        o = self._out
        return KernelArrays(self.reference, self.reference_velocity, self.u_ff, self.noise, self.params,
                            self.wheel_pos, self.body, self.wheel, self.pi_integral, o["true_pose"], o["pose"],
                            o["error"], o["u_fb"], o["command"], o["wheel_angle"], o["wheel_speed"],
                            o["saturation"])

    def use_arrays(self, arrays: KernelArrays) -> None:
        """Copy this pass's arrays into `arrays` (same shapes) and run on those from now on.

        For the batched per-period environment: it keeps every sub-environment's pass in rows of
        shared padded arrays, so that one jitted call steps them all; `arrays` are views of those.
        From then on `result()` returns copies: the owner reuses the rows for its next pass.
        """
        mine = self.kernel_arrays()
        for name, src, dst in zip(KernelArrays._fields, mine, arrays):
            if dst.shape != src.shape or dst.dtype != src.dtype:
                raise ValueError(f"use_arrays: {name} must be {src.dtype} {src.shape}, got {dst.dtype} {dst.shape}")
            dst[...] = src
        (self.reference, self.reference_velocity, self.u_ff, self.noise, self.params, self.wheel_pos, self.body,
         self.wheel, self.pi_integral) = arrays[:9]
        for name, arr in zip(("true_pose", "pose", "error", "u_fb", "command", "wheel_angle", "wheel_speed",
                              "saturation"), arrays[9:]):
            self._out[name] = arr
        self._borrowed = True

    def step(self, u_ff_k: Sequence[float] | np.ndarray) -> dict[str, np.ndarray]:
        """Run one control period with feedforward u_ff_k; return that period's signals."""
        if self.done:
            raise RuntimeError("the pass is over: make a new PassStepper")
        u = np.asarray(u_ff_k, dtype=np.float64)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"u_ff_k must be three finite numbers, got {u_ff_k!r}")
        self.u_ff[self.k] = u
        k = self.k
        self.run(self.u_ff, k + 1)
        return {name: arr[k] for name, arr in self._out.items()}

    def result(self) -> PassResult:
        """The pass so far: views of this stepper's arrays, or copies when it runs on borrowed ones
        (`use_arrays`), which their owner overwrites with a later pass."""
        k = self.k
        o = self._out
        cut = (lambda a: a[:k].copy()) if self._borrowed else (lambda a: a[:k])
        return PassResult(t=np.asarray(self.trajectory.t)[:k], reference=cut(self.reference),
                          pose=cut(o["pose"]), true_pose=cut(o["true_pose"]), error=cut(o["error"]),
                          u_fb=cut(o["u_fb"]), u_ff=cut(self.u_ff), command=cut(o["command"]),
                          wheel_angle=cut(o["wheel_angle"]), wheel_speed=cut(o["wheel_speed"]),
                          saturation=cut(o["saturation"]))


def simulate_pass(trajectory: TrajectoryLike, u_ff: np.ndarray | None = None, config: SimConfig | None = None,
                  seed: int | Sequence[int] | None = 0) -> PassResult:
    """Run one whole pass along `trajectory` with feedforward `u_ff` (n, 3) (None: zero).

    `config` holds the vehicle, its wheel loops, the outer PI loop (and whether the computed-torque
    feedforward is on) and the sensor noise; `seed` seeds the noise.
    """
    return run_pass(pass_inputs(trajectory, config), u_ff, seed)


def run_pass(inputs: PassInputs, u_ff: np.ndarray | None = None, seed: int | Sequence[int] | None = 0) -> PassResult:
    """`simulate_pass` along a trajectory and config packed already (`pass_inputs`): what a `Trial`
    runs each pass, without checking and packing them again."""
    u = _check_inputs(inputs.trajectory, u_ff)
    stepper = PassStepper.of(inputs, seed)
    stepper.run(u)
    return stepper.result()


@dataclass(frozen=True, eq=False)
class PassInputs:
    """A pass's trajectory and vehicle, checked and packed for the kernel once (`pass_inputs`):
    every pass of a `odv_env.Trial` shares them, so a batched step does not redo the checks. A
    snapshot: arrays changed in place afterwards are not seen (the package's trajectories and
    configs are read-only)."""

    trajectory: TrajectoryLike
    config: SimConfig
    reference: np.ndarray
    reference_velocity: np.ndarray
    dt: float
    params: np.ndarray
    wheel_pos: np.ndarray

    @property
    def n(self) -> int:
        return self.reference.shape[0]

    def noise(self, seed: int | Sequence[int] | None, out: np.ndarray | None = None) -> np.ndarray:
        """The sensor noise (n, 3) of a pass seeded `seed` (`odv_env.sensors.draw_noise`)."""
        return _noise(self.config, self.n, self.dt, seed, out)


def pass_inputs(trajectory: TrajectoryLike, config: SimConfig | None = None) -> PassInputs:
    """`trajectory` and `config` (None: the default vehicle) checked and packed (`PassInputs`)."""
    config = config or SimConfig()
    _check_inputs(trajectory, None)
    dt = _dt(trajectory)
    params, wheel_pos = kernel.pack_params(config, dt)
    return PassInputs(trajectory, config, np.ascontiguousarray(trajectory.pose, dtype=np.float64),
                      np.ascontiguousarray(trajectory.velocity, dtype=np.float64), dt, params, wheel_pos)


def simulate_batch(trajectory: TrajectoryLike | Sequence[TrajectoryLike],
                   u_ff: np.ndarray | Sequence[np.ndarray] | None = None,
                   configs: SimConfig | Sequence[SimConfig] | None = None,
                   seeds: Sequence[int | Sequence[int]] | None = None,
                   batch_size: int | None = None) -> list[PassResult]:
    """Run many passes at once, in parallel on all cores (numba prange): pass i is exactly
    ``simulate_pass(trajectory_i, u_ff[i], configs[i], seeds[i])``.

    trajectory: one for all passes, or one per pass (paths of different lengths are fine);
    u_ff: (b, n, 3), one (n_i, 3) array per pass, or None (zeros); configs: one for all, or one per
    pass (same wheel count); seeds: one per pass (default 0 .. b-1). b is taken from whichever of
    these is given.
    """
    several = not hasattr(trajectory, "pose")
    sizes = {len(x) for x in (u_ff, seeds) if x is not None}
    if several:
        sizes.add(len(trajectory))
    if configs is not None and not isinstance(configs, SimConfig):
        sizes.add(len(configs))
    if batch_size is not None:
        sizes.add(batch_size)
    if len(sizes) != 1:
        raise ValueError(f"batch size is ambiguous or missing: trajectory, u_ff, configs, seeds and batch_size give "
                         f"{sorted(sizes)}")
    (b,) = sizes
    trajectories = list(trajectory) if several else [trajectory] * b
    if configs is None or isinstance(configs, SimConfig):
        configs = [configs or SimConfig()] * b
    seeds = list(range(b)) if seeds is None else list(seeds)
    inputs = [pass_inputs(tr, c) for tr, c in zip(trajectories, configs)]
    return run_batch(inputs, [None] * b if u_ff is None else list(u_ff),
                     [inp.noise(seed) for inp, seed in zip(inputs, seeds)])


def run_batch(inputs: Sequence[PassInputs], u_ffs: Sequence[np.ndarray | None],
              noises: Sequence[np.ndarray]) -> list[PassResult]:
    """Pass i along `inputs[i]` with feedforward `u_ffs[i]` (None: zero) and sensor noise `noises[i]`,
    all in one kernel call on numba's threads (a prange over the passes): `simulate_batch` once its
    inputs are packed and its noise drawn (`odv_env.run_trials` keeps the inputs from pass to pass)."""
    b = len(inputs)
    if not (len(u_ffs) == len(noises) == b):
        raise ValueError(f"one feedforward and one noise per pass: {len(u_ffs)} and {len(noises)} for {b} passes")
    lengths = np.array([inp.n for inp in inputs], dtype=np.int64)
    periods = int(lengths.max()) if b else 0
    if len({inp.wheel_pos.shape for inp in inputs}) > 1:
        raise ValueError("all configs in a batch must have the same number of wheels")
    # the kernel reads and writes each pass's rows only up to its length (the padding of shorter paths
    # is never read), so none of the arrays is zeroed: at N = 8 that was ~2 MB of page faults a call
    u, reference, reference_velocity, noise = (np.empty((b, periods, 3)) for _ in range(4))
    for i, inp in enumerate(inputs):
        m = lengths[i]
        u[i, :m] = _check_inputs(inp.trajectory, u_ffs[i])
        reference[i, :m] = inp.reference
        reference_velocity[i, :m] = inp.reference_velocity
        if noises[i].shape != (m, 3):
            raise ValueError(f"noise {i} must have shape {(int(m), 3)}, got {noises[i].shape}")
        noise[i, :m] = noises[i]
    params = np.stack([inp.params for inp in inputs])
    wheel_pos = np.stack([inp.wheel_pos for inp in inputs])
    starts = [_initial_state(reference[i, 0], wheel_pos.shape[1]) for i in range(b)]
    body, wheel, pi_integral = (np.ascontiguousarray(np.stack([s[j] for s in starts])) for j in range(3))
    outs = {name: np.empty((b, periods, 3)) for name in ("true_pose", "pose", "error", "u_fb", "command")}
    outs.update({name: np.empty((b, periods, wheel_pos.shape[1])) for name in ("wheel_angle", "wheel_speed")})
    outs["saturation"] = np.empty((b, periods), dtype=np.uint8)
    kernel.run_passes(lengths, reference, reference_velocity, u, noise, params, wheel_pos, body, wheel, pi_integral,
                      outs["true_pose"], outs["pose"], outs["error"], outs["u_fb"], outs["command"],
                      outs["wheel_angle"], outs["wheel_speed"], outs["saturation"])
    return [PassResult(t=np.asarray(inp.trajectory.t), reference=reference[i, :m], pose=outs["pose"][i, :m],
                       true_pose=outs["true_pose"][i, :m], error=outs["error"][i, :m], u_fb=outs["u_fb"][i, :m],
                       u_ff=u[i, :m], command=outs["command"][i, :m], wheel_angle=outs["wheel_angle"][i, :m],
                       wheel_speed=outs["wheel_speed"][i, :m], saturation=outs["saturation"][i, :m])
            for i, (inp, m) in enumerate(zip(inputs, lengths))]
