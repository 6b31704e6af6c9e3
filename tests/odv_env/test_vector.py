"""The native vector environments (``gymnasium.make_vec(ID, num_envs=N)``): sub-environment i gives
exactly what a single environment with seed s + i gives, through autoresets, lost passes, paths of
different lengths and Gymnasium's info convention (compared against ``SyncVectorEnv`` over the
single environments, and against the single environments themselves)."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

import odv_env  # noqa: F401  (registers the ids)
from odv_env.envs.vector import ZPathILCVectorEnv, ZPathVectorEnv
from odv_env.envs.zpath import ZPathEnv
from odv_env.envs.zpath_ilc import ZPathILCEnv
from odv_env.parallel import FasterOf
from odv_env.params import SimConfig, VehicleParams

ZPATH, ILC = "ODV-ZPath-v0", "ODV-ZPathILC-v0"
SHORT = "translate(0.3,0,1);"  # 1 s: 101 periods
ILC_PATH = "translate(1,0,2);translate(1,1,2);"  # 401 samples: room for the filter
SHORTER = "translate(0,0.2,0.5);"  # 51 periods
LIGHT_DRIVE = SimConfig(vehicle=VehicleParams(drive_mass_kg=1e-3))  # goes NaN at period 49: a lost pass
HUGE_TURN = "translatewithspin(3,0,1,1e308);"  # -inf rewards: lost at once


def assert_same(a, b, path=""):
    """Equal to 1e-12, the same dtypes, the same keys (masks included)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (path, set(a) ^ set(b))
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
        return
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), path
        for j, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{j}]")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, (path, a.dtype, b.dtype, a.shape, b.shape)
    if a.dtype == object:
        assert (a == b).all(), path
    else:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=path)


def run_both(native: VectorEnv, reference: VectorEnv, steps: int, seed: int, scale: float = 0.3,
             infos: list | None = None) -> tuple[int, int]:
    """Step both with the same random actions; return how many sub-env episodes ended and how many
    passes were lost (``infos``: a list to collect the step infos in)."""
    rng = np.random.default_rng(seed)
    assert_same(native.reset(seed=seed), reference.reset(seed=seed))
    ended, lost = 0, 0
    for _ in range(steps):
        actions = (scale * rng.uniform(-1, 1, native.action_space.shape)).astype(np.float32)
        got, want = native.step(actions), reference.step(actions)
        assert_same(got, want)
        ended += int(np.sum(got[2] | got[3]))
        info = got[4]
        if infos is not None:
            infos.append(info)
        lost += sum(bool(r) for r, m in zip(info.get("reason", ()), info.get("_reason", ())) if m)
    return ended, lost


def test_make_vec_gives_the_native_vector_envs_with_next_step_autoreset():
    for env_id, cls in ((ZPATH, ZPathVectorEnv), (ILC, ZPathILCVectorEnv)):
        envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
        assert isinstance(envs, cls) and isinstance(envs, VectorEnv)
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert envs.num_envs == 2
        envs.close()
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(ZPATH, num_envs=0, vectorization_mode="vector_entry_point")
    for bad in (0, True, 1.5):  # num_threads: a count, or None for all of numba's
        with pytest.raises(ValueError, match=r"num_threads \(None: all of numba's\) must be an int >= 1"):
            gym.make_vec(ILC, num_envs=2, vectorization_mode="vector_entry_point", num_threads=bad)


@pytest.mark.parametrize("form", ["serial", "parallel", "fastest"])
def test_zpath_batched_equals_sync_through_autoresets_lost_passes_and_different_lengths(form):
    fns = [functools.partial(ZPathEnv, script=SHORT), functools.partial(ZPathEnv, script=SHORTER),
           functools.partial(ZPathEnv, config=LIGHT_DRIVE), functools.partial(ZPathEnv, script=HUGE_TURN),
           functools.partial(ZPathEnv, split="train")]
    native, reference = ZPathVectorEnv(fns), SyncVectorEnv(fns)
    candidates = native._step_rows.candidates
    assert len(candidates) == 2  # the rows' loop, compiled serial and parallel
    if form != "fastest":  # one form alone (else FasterOf's probes switch between them every few steps)
        native._step_rows = FasterOf(candidates[form == "parallel"])
    else:
        native._step_rows = FasterOf(*candidates, period=7, probes=2)
    ended, lost = run_both(native, reference, 260, seed=3)
    assert ended >= 8 and lost >= 6  # the short paths end twice or more, the light drive and huge turn are lost
    assert native.get_attr("_k") == reference.get_attr("_k")


def test_zpath_sub_env_i_equals_a_single_env_seeded_s_plus_i():
    n, seed, steps = 3, 11, 120
    envs = gym.make_vec(ZPATH, num_envs=n, vectorization_mode="vector_entry_point", script=SHORT)
    singles = [gym.make(ZPATH, script=SHORT) for _ in range(n)]
    obs, _ = envs.reset(seed=seed)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=seed + i)[0])
    rng = np.random.default_rng(0)
    pending = [False] * n
    for _ in range(steps):
        actions = rng.uniform(-0.5, 0.5, (n, 3)).astype(np.float32)
        obs, reward, terminated, truncated, info = envs.step(actions)
        for i, env in enumerate(singles):
            if pending[i]:  # next-step autoreset: this step reset sub-env i
                o, info_i = env.reset()
                r, term = 0.0, False
            else:
                o, r, term, _, info_i = env.step(actions[i])
            np.testing.assert_allclose(obs[i], o, rtol=0, atol=1e-12)
            assert abs(reward[i] - r) <= 1e-12 and terminated[i] == term and not truncated[i]
            np.testing.assert_allclose(info["error"][i], info_i["error"], rtol=0, atol=1e-12)
            pending[i] = term
    assert any(pending) or envs.get_attr("_k")[0] < 101


def test_zpath_batched_reset_options_masks_and_bad_actions():
    envs = gym.make_vec(ZPATH, num_envs=2, vectorization_mode="vector_entry_point", split="train")
    reference = gym.make_vec(ZPATH, num_envs=2, vectorization_mode="sync", split="train")
    for v in (envs, reference):
        v.reset(seed=0, options={"scenario": 1})
        v.step(np.zeros((2, 3), np.float32))
    mask = np.array([False, True])
    assert_same(envs.reset(options={"trial": 2, "reset_mask": mask}),
                reference.reset(options={"trial": 2, "reset_mask": mask}))
    a = np.full((2, 3), 0.1, np.float32)
    assert_same(envs.step(a), reference.step(a))
    with pytest.raises(ValueError, match="sub-environment 1 must be finite"):
        envs.step(np.array([[0, 0, 0], [0, np.nan, 0]], np.float32))
    with pytest.raises(ValueError, match="sub-environment 0 is outside"):
        envs.step(np.array([[2, 0, 0], [0, 0, 0]], np.float32))
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros(3, np.float32))


def test_zpath_batched_renders_every_sub_env():
    envs = gym.make_vec(ZPATH, num_envs=2, vectorization_mode="vector_entry_point", script=SHORT,
                        render_mode="rgb_array")
    envs.reset(seed=0)
    for _ in range(5):
        envs.step(np.zeros((2, 3), np.float32))
    frames = envs.render()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    envs.close()


@pytest.mark.parametrize("threads", [1, 2])
def test_ilc_batched_equals_sync_and_single_envs(threads):
    kwargs = {"split": "train", "iterations": 2}
    fns = [functools.partial(ZPathILCEnv, **kwargs) for _ in range(3)]
    native, reference = ZPathILCVectorEnv(fns, num_threads=threads), SyncVectorEnv(fns)
    assert native.num_threads == threads
    assert run_both(native, reference, 5, seed=7) == (6, 0)  # episodes of 2 steps, then the autoreset step
    native.close()


def test_ilc_sub_env_i_equals_a_single_env_seeded_s_plus_i():
    n, seed = 3, 21
    envs = gym.make_vec(ILC, num_envs=n, vectorization_mode="vector_entry_point", iterations=2, script=ILC_PATH)
    obs, infos = envs.reset(seed=seed)
    actions = np.tile(np.array([-0.5, -0.4], np.float32), (n, 1))
    step = envs.step(actions)
    for i in range(n):
        env = gym.make(ILC, iterations=2, script=ILC_PATH)
        o, info = env.reset(seed=seed + i)
        np.testing.assert_allclose(obs[i], o, rtol=0, atol=1e-12)
        assert infos["noise_seed"][i] == info["noise_seed"]
        o, r, term, trunc, info = env.step(actions[i])
        np.testing.assert_allclose(step[0][i], o, rtol=0, atol=1e-12)
        assert abs(step[1][i] - r) <= 1e-12 and step[2][i] == term and step[3][i] == trunc
        assert abs(step[4]["sigma"]["x"][i] - info["sigma"]["x"]) <= 1e-12
    envs.close()


def test_ilc_batched_runs_different_paths_failed_passes_and_divergence_as_the_single_envs():
    # one batch: two path lengths, a vehicle whose passes go NaN (iteration 0 fails), and a run that
    # diverges (any growth of σ counts); every sub-env still equals its single env through the autoresets
    fns = [functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=3),
           functools.partial(ZPathILCEnv, script=ILC_PATH + "translate(0,1,1);", iterations=3),
           functools.partial(ZPathILCEnv, script=ILC_PATH, config=LIGHT_DRIVE, iterations=3),
           functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=3, divergence_factor=1.01)]
    native, reference = ZPathILCVectorEnv(fns, num_threads=2), SyncVectorEnv(fns)
    rng = np.random.default_rng(4)
    assert_same(native.reset(seed=5), reference.reset(seed=5))
    ended = 0
    for _ in range(9):
        actions = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        got, want = native.step(actions), reference.step(actions)
        assert_same(got, want)
        ended += int(np.sum(got[2]))
    assert ended >= 2  # the failed and the diverging sub-envs terminated
    native.close()


def test_ilc_batched_refuses_a_bad_action_naming_the_sub_env_before_running_anything():
    envs = gym.make_vec(ILC, num_envs=2, vectorization_mode="vector_entry_point", iterations=2, script=ILC_PATH)
    envs.reset(seed=0)
    passes = [env._trial.pass_count for env in envs.envs]
    with pytest.raises(ValueError, match="sub-environment 1: action must be finite"):
        envs.step(np.array([[0.0, 0.0], [np.nan, 0.0]], np.float32))
    assert [env._trial.pass_count for env in envs.envs] == passes
    envs.close()


def test_simulate_batch_of_different_paths_is_each_pass_alone():
    trajectories = [odv_env.trajectory(ILC_PATH), odv_env.trajectory(SHORT), odv_env.trajectory(ILC_PATH)]
    configs = [SimConfig(), SimConfig(vehicle=VehicleParams(mass_kg=1000.0)), SimConfig()]
    rng = np.random.default_rng(0)
    u_ffs = [0.05 * rng.standard_normal((len(t.t), 3)) for t in trajectories]
    batch = odv_env.simulate_batch(trajectories, u_ffs, configs, [[1, 2], 3, [4, 0]])
    for result, tr, u, c, seed in zip(batch, trajectories, u_ffs, configs, [[1, 2], 3, [4, 0]]):
        alone = odv_env.simulate_pass(tr, u, c, seed)
        for name in ("error", "u_fb", "true_pose", "command", "wheel_speed", "saturation"):
            np.testing.assert_array_equal(getattr(result, name), getattr(alone, name), err_msg=name)


def test_a_trials_packed_inputs_are_reused_refreshed_when_replaced_and_not_pickled():
    import pickle

    trial = odv_env.Trial(odv_env.zpath(), seed=3)
    unpacked = len(pickle.dumps(trial))
    inputs = trial.inputs
    assert trial.inputs is inputs  # packed once
    clone = pickle.loads(pickle.dumps(trial))
    assert clone._inputs is None and len(pickle.dumps(trial)) == unpacked
    np.testing.assert_array_equal(clone.inputs.params, inputs.params)
    trial.config = LIGHT_DRIVE  # a replaced config is packed again
    assert trial.inputs is not inputs and trial.inputs.config is LIGHT_DRIVE
    u = np.zeros((trial.trajectory.n, 3))
    other = odv_env.Trial(odv_env.zpath(), LIGHT_DRIVE, seed=3)
    (got,) = odv_env.run_trials([trial], [u])
    for a, b in zip(got, other(u)):
        np.testing.assert_array_equal(a, b)


def test_batched_spectral_features_are_each_pass_alone_through_lengths_nan_and_overflow():
    from odv_env.envs.trial_to_trial import spectral_features
    from odv_env.envs.vector import _features

    rng = np.random.default_rng(1)
    lengths = [3001, 2, 3001, 5, 1500, 3001]
    u_fbs = [rng.standard_normal((m, 3)) * 10.0 ** rng.integers(-8, 3) for m in lengths]
    u_ffs = [rng.standard_normal((m, 3)) * 10.0 ** rng.integers(-8, 3) for m in lengths]
    u_fbs[0][1, 1], u_ffs[2][0, 0], u_ffs[3][:] = np.nan, 1e300, 0.0  # a NaN, a float32 overflow, u_ff = 0
    with np.errstate(over="raise"):  # the overflow to float32 is expected, and silenced where it happens
        batch = _features(u_ffs, u_fbs, 0.01, 2.0)
    for got, u_fb, u_ff in zip(batch, u_fbs, u_ffs):
        np.testing.assert_array_equal(got, np.concatenate(spectral_features(u_fb, u_ff, 0.01, 2.0)))
    rows = spectral_features(u_fbs[0].T.copy(), u_ffs[0].T.copy(), 0.01, 2.0, time_axis=1)
    for a, b in zip(rows, spectral_features(u_fbs[0], u_ffs[0], 0.01, 2.0)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="time_axis must be 0 or 1"):
        spectral_features(u_fbs[0], u_ffs[0], 0.01, 2.0, time_axis=2)


# ------------------------------------------------------------------ ODV-ZPathILCTrack-v0

TRACK_KWARGS = {"split": "train", "horizon": (2, 4), "shift_probability": 1.0, "centre": (0.53, 0.15),
                "gamma_range": (0.0, 1.4), "t_l_range": (0.1, 1.0)}


@pytest.mark.parametrize("threads", [1, 2])
def test_track_batched_equals_single_track_envs_seeded_s_plus_i_through_shifts_and_autoresets(threads):
    from odv_env.tracks import TRACK_ENV_ID, make_track_env

    native = gym.make_vec(TRACK_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", num_threads=threads,
                          **TRACK_KWARGS)
    assert isinstance(native, ZPathILCVectorEnv) and native.single_observation_space.shape == (27,)
    reference = SyncVectorEnv([functools.partial(make_track_env, **TRACK_KWARGS) for _ in range(3)])
    infos: list = []
    ended, _ = run_both(native, reference, 12, seed=11, scale=1.0, infos=infos)
    shifted = [info["shift"]["at_pass"][i] for info in infos for i in np.flatnonzero(info.get("_shift", []))]
    assert ended >= 6 and shifted  # K in 2..4: several episodes, each with its shift event
    native.close()


def test_track_batched_refuses_a_bad_action_naming_the_sub_env_and_splits_into_shards():
    from odv_env.envs.sharded import ShardedILCVectorEnv
    from odv_env.tracks import TRACK_ENV_ID

    envs = gym.make_vec(TRACK_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **TRACK_KWARGS)
    envs.reset(seed=0)
    passes = [env.unwrapped._trial.pass_count for env in envs.envs]
    with pytest.raises(ValueError, match="sub-environment 1: action must be finite"):
        envs.step(np.array([[0.0, 0.0], [np.nan, 0.0]], np.float32))
    assert [env.unwrapped._trial.pass_count for env in envs.envs] == passes
    sharded = gym.make_vec(TRACK_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", workers=2,
                           **TRACK_KWARGS)
    try:
        from baselines.vec_env import GymnasiumVecEnv
        from odv_env.tracks import TrackEnv

        assert isinstance(sharded, ShardedILCVectorEnv) and sharded.sub_env_wrappers == (TrackEnv,)
        assert GymnasiumVecEnv(sharded).env_is_wrapped(TrackEnv) == [True, True]
        with pytest.raises(IndexError):
            GymnasiumVecEnv(sharded).env_is_wrapped(TrackEnv, indices=[5])
        infos: list = []
        ended, _ = run_both(sharded, envs, 8, seed=3, scale=1.0, infos=infos)  # K in 2..4, a shift at pass >= 2
        assert ended >= 3 and any(info.get("_shift", np.zeros(1)).any() for info in infos)
    finally:
        sharded.close()
        envs.close()


def test_a_wrapper_between_a_track_env_and_its_inner_env_is_refused():
    from gymnasium.wrappers import TransformObservation

    from odv_env.tracks import TrackEnv

    def wrapped():  # the batched env calls the inner env's split methods directly: a wrapper there would be skipped
        inner = ZPathILCEnv(iterations=4, script=ILC_PATH)
        return TrackEnv(TransformObservation(inner, lambda obs: obs * 0, inner.observation_space), iterations=2)

    with pytest.raises(TypeError, match="TrackEnv directly over one"):
        ZPathILCVectorEnv([wrapped])


@pytest.mark.parametrize("centre", [(0.53, 0.15), None])
@pytest.mark.parametrize("bad,message", [([7.0, -9.0], "outside the action space"), (0.5, "must have shape"),
                                         ([np.nan, 0.0], r"must be finite, got \[nan, 0.0\]")])
def test_a_track_env_checks_the_action_it_is_given_before_anything_changes(bad, message, centre):
    from odv_env.tracks import make_track_env

    env = make_track_env(**{**TRACK_KWARGS, "horizon": (3, 3), "centre": centre})
    env.reset(seed=0)
    base = env.unwrapped
    passes, config = base._trial.pass_count, base._trial.config
    for _ in range(3):  # up to the shift event's pass (2 or 3): its vehicle change waits for a valid action
        with pytest.raises(ValueError, match=message):
            env.step(bad)
        assert base._trial.pass_count == passes and base._trial.config is config
        if env.shift.at_pass == env._i + 1:
            break
        env.step(np.zeros(2, np.float32))
        passes, config = base._trial.pass_count, base._trial.config
    else:
        pytest.fail("the shift event's pass was not reached")
