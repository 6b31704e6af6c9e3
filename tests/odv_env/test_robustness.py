"""Hostile and careless inputs to odv_env: both environments keep their spaces whatever the vehicle,
script and actions; complex actions are refused; the trajectory cache is bounded in bytes; bad
argument types and odd script texts get clear answers."""

from __future__ import annotations

import dataclasses

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, reject, settings
from hypothesis import strategies as st

import odv_env
from odv_env import scenarios, zcommands
from odv_env.params import OuterLoopParams, SensorParams, SimConfig, VehicleParams, WheelControlParams

ZPATH, ILC = "ODV-ZPath-v0", "ODV-ZPathILC-v0"
MAX_STEPS = 400
"""Longest script the space test plays (periods), to keep each example cheap."""
ILC_MIN_SAMPLES = 202
"""ODV-ZPathILC-v0 filters with boxcars of up to N = 201 samples (T_L = 1 s), which ilc needs the
pass to be at least as long as; shorter paths are not what this test is about."""

_VEHICLE = ("mass_kg", "yaw_inertia_kg_m2", "friction_coefficient", "longitudinal_stiffness_n",
            "cornering_stiffness_n_per_rad", "cg_height_m", "drive_mass_kg", "drive_force_max_n",
            "drive_no_load_speed_m_s", "rolling_damping_n_per_m_s", "wheel_speed_max_m_s", "steer_inertia_kg_m2",
            "steer_damping_n_m_s", "steer_torque_max_n_m", "steer_no_load_rate_rad_s")
_WHEELS = ("steer_kp_n_m_per_rad", "steer_kd_n_m_s_per_rad", "drive_kp_n_per_m_s", "drive_ki_n_per_m")


@st.composite
def configs(draw) -> SimConfig:
    """A vehicle with some parameters scaled by up to 1000 either way, loop gains likewise, any noise."""
    factor = st.floats(-3, 3).map(lambda e: 10.0 ** e)

    def scaled(params, names):
        chosen = draw(st.lists(st.sampled_from(names), max_size=4, unique=True))
        try:
            return params.replace(**{n: getattr(params, n) * draw(factor) for n in chosen}) if chosen else params
        except ValueError:  # a combination the parameters refuse (e.g. steering assemblies heavier than the chassis)
            reject()

    vehicle = scaled(VehicleParams(), _VEHICLE)
    wheels = WheelControlParams(**{n: getattr(WheelControlParams(), n) * draw(factor)
                                   for n in draw(st.lists(st.sampled_from(_WHEELS), max_size=2, unique=True))})
    kp = draw(st.floats(0.0, 2000.0))
    outer = OuterLoopParams(kp_per_s=(kp,) * 3, ki_per_s2=(draw(st.floats(0.0, 1e5)),) * 3,
                            computed_torque_ff=draw(st.booleans()), anti_windup=draw(st.booleans()))
    sensor = SensorParams(position_noise_m=draw(st.floats(0.0, 10.0)), orientation_noise_rad=draw(st.floats(0.0, 10.0)))
    # the wheel loops run at their own rate, a whole number of periods that divides the sub-steps
    loops = draw(st.integers(1, 4))
    wheels = dataclasses.replace(wheels, loop_rate_hz=100.0 * loops)
    return SimConfig(vehicle=vehicle, wheels=wheels, outer=outer, sensor=sensor,
                     substeps=loops * draw(st.integers(1, 3)))


big = st.floats(-1e308, 1e308, allow_nan=False, allow_infinity=False)
coordinate = st.one_of(st.floats(-5.0, 5.0), big)
speed = st.one_of(st.floats(0.05, 20.0), st.floats(1e-3, 1e308))


@st.composite
def scripts(draw, min_samples: int = 2) -> str:
    """One to three commands of any kind, with numbers from sensible to absurd; short enough to play."""
    commands = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["translate", "translatewithspin", "curvewithspin", "spininplace"]))
        if kind == "translate":
            args = [draw(coordinate), draw(coordinate), draw(speed)]
        elif kind == "translatewithspin":
            args = [draw(coordinate), draw(coordinate), draw(speed), draw(big)]
        elif kind == "curvewithspin":
            args = [draw(coordinate), draw(coordinate), draw(st.floats(-720, 720).filter(lambda v: v != 0)),
                    draw(speed), draw(big)]
        else:
            args = [draw(big), draw(speed)]
        commands.append(f"{kind}({','.join(repr(float(a)) for a in args)});")
    script = "".join(commands)
    try:
        trajectory = zcommands.trajectory(script, max_steps=MAX_STEPS)
    except zcommands.ZCommandError:
        assume(False)
    assume(trajectory.n >= min_samples)
    return script


def _check_spaces(env: gym.Env, seed: int, steps: int) -> dict:
    """Play random actions until the episode ends; every observation and reward must be valid."""
    rng = np.random.default_rng(seed)
    observation, _ = env.reset(seed=seed)
    assert env.observation_space.contains(observation), observation
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        observation, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(observation)) and env.observation_space.contains(observation), observation
        assert isinstance(reward, float) and math.isfinite(reward), reward
        if terminated or truncated:
            return info
    return info


# The two cases the issue found: a vehicle whose drive lag is almost nothing goes NaN at step 49,
# and an orientation of 1e308 degrees gives -inf rewards.
LIGHT_DRIVE = SimConfig(vehicle=VehicleParams(drive_mass_kg=1e-3))
HUGE_TURN = "translatewithspin(3,0,1,1e308);"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scripts(), configs(), st.integers(0, 2**31 - 1))
@example(odv_env.ZPATH_SCRIPT, LIGHT_DRIVE, 0)
@example(HUGE_TURN, SimConfig(), 0)
def test_zpath_keeps_its_spaces_and_ends_a_lost_pass(script, config, seed):
    env = gym.make(ZPATH, script=script, config=config)
    info = _check_spaces(env, seed, 4000)
    if "reason" in info or env.unwrapped._k < env.unwrapped.trajectory.n:  # lost: it ended early, and says why
        assert info.get("reason"), info
        with pytest.raises(RuntimeError, match="reset"):
            env.step(np.zeros(3, np.float32))


def test_the_issues_lost_passes_terminate_with_a_reason_and_the_worst_reward():
    for kwargs in ({"config": LIGHT_DRIVE}, {"script": HUGE_TURN}):
        env = gym.make(ZPATH, **kwargs)
        env.reset(seed=0)
        terminated, rewards = False, []
        while not terminated:
            _, reward, terminated, _, info = env.step(np.zeros(3, np.float32))
            rewards.append(reward)
        assert len(rewards) < env.unwrapped.trajectory.n and "non-finite" in info["reason"]
        # Losing the vehicle costs more than any period of tracking did, for every period left.
        left = env.unwrapped.trajectory.n - len(rewards) + 1
        assert rewards[-1] < left * min(rewards[:-1] or [0.0]) and rewards[-1] <= -1e4 * left


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scripts(ILC_MIN_SAMPLES), configs(), st.integers(0, 2**31 - 1), st.booleans())
@example(odv_env.ZPATH_SCRIPT, LIGHT_DRIVE, 0, False)
@example(HUGE_TURN, SimConfig(), 0, True)
def test_zpath_ilc_keeps_its_spaces_and_ends_a_diverged_episode(script, config, seed, wide):
    kwargs = {"per_axis": True, "learn_advance": True, "gamma_range": (0.0, 50.0)} if wide else {}
    env = gym.make(ILC, script=script, config=config, iterations=3, **kwargs)
    info = _check_spaces(env, seed, 3)
    if info["diverged"]:
        assert info["reason"]


@pytest.mark.parametrize("env_id, size", [(ZPATH, 3), (ILC, 2)])
@pytest.mark.parametrize("make", [
    lambda n: [0.1 + 0.5j] + [0.0] * (n - 1),                 # Python complex numbers
    lambda n: np.array([0.1 + 0.5j] + [0.0] * (n - 1)),       # a complex array
    lambda n: np.zeros(n, dtype=np.complex64),                # complex with zero imaginary parts
    lambda n: [np.complex64(0.1)] + [0.0] * (n - 1),          # a numpy complex scalar in a list
])
def test_complex_actions_are_refused(env_id, size, make):
    env = gym.make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="real"):
        env.unwrapped.step(make(size))


# ------------------------------------------------------------------------------------ the cache


def _script(i: int) -> str:
    return f"translatewithspin(1,0,0.5,{i + 1});"  # the same length, another text


def test_the_trajectory_cache_is_bounded_in_bytes(monkeypatch):
    cache = scenarios.trajectory_cache
    assert scenarios.TRAJECTORY_CACHE_BYTES == 256 * 2**20
    one = zcommands.trajectory(_script(0))
    size = sum(a.nbytes for a in (one.t, one.pose, one.velocity, one.acceleration, one.segment_starts))
    monkeypatch.setattr(scenarios, "TRAJECTORY_CACHE_BYTES", int(3.5 * size) + 500)
    cache.clear()
    kept = [scenarios.Scenario.custom(_script(i)).trajectory() for i in range(3)]
    assert len(cache) == 3 and cache.nbytes <= scenarios.TRAJECTORY_CACHE_BYTES
    assert scenarios.Scenario.custom(_script(0)).trajectory() is kept[0]  # a hit, now the most recent
    longer = [scenarios.Scenario.custom(_script(i)).trajectory() for i in range(10, 14)]
    assert cache.nbytes <= scenarios.TRAJECTORY_CACHE_BYTES and len(cache) <= 3
    assert scenarios.Scenario.custom(_script(13)).trajectory() is longer[-1]
    assert scenarios.Scenario.custom(_script(1)).trajectory() is not kept[1]  # dropped, sampled again
    # One trajectory above the bound is returned, not kept.
    monkeypatch.setattr(scenarios, "TRAJECTORY_CACHE_BYTES", size // 2)
    cache.clear()
    assert scenarios.Scenario.custom(_script(20)).trajectory().n == zcommands.trajectory(_script(20)).n
    assert len(cache) == 0 and cache.nbytes == 0
    cache.clear()


# ------------------------------------------------------------------------------- argument types


def test_bytes_are_not_a_script():
    for data in (b"translate(1,0,1);", bytearray(b"translate(1,0,1);")):
        with pytest.raises(TypeError, match="decode"):
            zcommands.trajectory(data)
        with pytest.raises(TypeError, match="decode"):
            zcommands.parse(data)
    with pytest.raises(TypeError, match="not a Z-command"):
        zcommands.trajectory([1, 2, 3])
    with pytest.raises(TypeError, match="iterable of Z-commands"):
        zcommands.trajectory(5)


@pytest.mark.parametrize("field, value", [("vehicle", "x"), ("wheels", VehicleParams()), ("outer", None),
                                          ("sensor", 0.005)])
def test_simconfig_parts_of_the_wrong_type_are_a_type_error(field, value):
    with pytest.raises(TypeError, match=f"SimConfig.{field} must be an odv_env"):
        SimConfig(**{field: value})


@pytest.mark.parametrize("text, quoted", [("tränslate(1,0,1);", "'tränslate'"), ("translatë(1,0,1);", "'translatë'"),
                                          ("spininplace(90,10);\n  çurve(0,1,90,1);", "'çurve'")])
def test_a_non_ascii_command_name_is_quoted_whole(text, quoted):
    with pytest.raises(zcommands.ZCommandError, match=f"unknown command {quoted}"):
        zcommands.parse(text)


def test_a_utf8_byte_order_mark_before_the_script_is_accepted():
    text = "\ufefftranslate(1,0,1);\nbogus(1);"
    with pytest.raises(zcommands.ZCommandError) as error:
        zcommands.parse(text)
    assert (error.value.line, error.value.column) == (2, 1)  # positions as an editor shows them
    assert zcommands.parse("\ufeff" + odv_env.ZPATH_SCRIPT) == zcommands.parse(odv_env.ZPATH_SCRIPT)
    assert zcommands.trajectory(("\ufeff" + odv_env.ZPATH_SCRIPT).encode("utf-8").decode("utf-8")).n == 3001
