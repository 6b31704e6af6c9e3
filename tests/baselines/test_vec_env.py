"""The SB3 adapter over the native vector envs (``--vec-env batched``): shapes, terminal
observations, TimeLimit.truncated, seeding, attribute access, equality with ``DummyVecEnv``, and a
training run with VecNormalize, EvalCallback, checkpoints and resume on it."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor  # noqa: E402

import odv_env  # noqa: E402,F401
from baselines import train  # noqa: E402
from baselines.vec_env import GymnasiumVecEnv, unbatch_infos  # noqa: E402

ZPATH, ILC = "ODV-ZPath-v0", "ODV-ZPathILC-v0"
SHORT = "translate(0.3,0,1);"  # 101 periods
ILC_PATH = "translate(1,0,2);translate(1,1,2);"


def _both(env_id, n, seed, kwargs):
    batched = train.make_vec_env(env_id, n, seed, kwargs, "batched")
    dummy = train.make_vec_env(env_id, n, seed, kwargs, "dummy")
    assert isinstance(batched, VecMonitor) and isinstance(batched.venv, GymnasiumVecEnv)
    assert isinstance(dummy.unwrapped if hasattr(dummy, "unwrapped") else dummy, DummyVecEnv)
    return batched, dummy


def _compare(batched: VecEnv, dummy: VecEnv, steps: int, scale: float) -> tuple[int, int]:
    np.testing.assert_array_equal(batched.reset(), dummy.reset())
    rng = np.random.default_rng(1)
    dones = truncations = 0
    for _ in range(steps):
        actions = (scale * rng.uniform(-1, 1, (batched.num_envs, *batched.action_space.shape))).astype(np.float32)
        o1, r1, d1, i1 = batched.step(actions)
        o2, r2, d2, i2 = dummy.step(actions)
        assert o1.shape == (batched.num_envs, *batched.observation_space.shape) and o1.dtype == np.float32
        assert r1.shape == d1.shape == (batched.num_envs,)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            truncations += a["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b)
            if "terminal_observation" in a:
                np.testing.assert_allclose(a["terminal_observation"], b["terminal_observation"], rtol=0, atol=1e-12)
                assert a["episode"]["r"] == pytest.approx(b["episode"]["r"], rel=1e-5, abs=1e-5) and a["episode"]["l"] == b["episode"]["l"]
        dones += int(d1.sum())
    return dones, truncations


def test_batched_zpath_equals_dummy_with_terminal_observations_and_seeding():
    batched, dummy = _both(ZPATH, 3, 4, {"script": SHORT})
    dones, truncations = _compare(batched, dummy, 230, 0.3)
    assert dones >= 6 and truncations == 0  # passes end terminated (at the end, or lost), never truncated
    batched.close()
    dummy.close()


def test_batched_ilc_equals_dummy_with_time_limit_truncation():
    batched, dummy = _both(ILC, 2, 9, {"script": ILC_PATH, "iterations": 2})
    dones, truncations = _compare(batched, dummy, 5, 1.0)
    assert dones == 4 and truncations == 4  # the iteration budget truncates
    batched.close()
    dummy.close()


def test_batched_track_env_equals_dummy_through_shifts_and_budgets():
    from odv_env.tracks import TRACK_ENV_ID

    kwargs = {"split": "train", "horizon": [2, 3], "shift_probability": 1.0, "centre": [0.53, 0.15],
              "gamma_range": [0.0, 1.4], "t_l_range": [0.1, 1.0]}
    batched, dummy = _both(TRACK_ENV_ID, 2, 5, kwargs)
    dones, truncations = _compare(batched, dummy, 7, 1.0)
    assert dones >= 4 and truncations >= 1  # the track's K ends episodes (truncated unless they diverge)
    # methods of the inner env, through the TrackEnv, as DummyVecEnv reaches them
    np.testing.assert_array_equal(batched.env_method("settings_to_action", 1.0, 0.3),
                                  dummy.env_method("settings_to_action", 1.0, 0.3))
    batched.set_attr("split", "test", indices=1)  # set where it lives, the inner env, as workers=2 sets it
    assert batched.venv.venv.envs[1].unwrapped.split == "test" and batched.get_attr("split") == ["train", "test"]
    from odv_env.tracks import TrackEnv  # its sub-envs are TrackEnv wrappers, as DummyVecEnv's are (inside Monitor)

    assert batched.env_is_wrapped(TrackEnv) == dummy.env_is_wrapped(TrackEnv) == [True, True]
    assert batched.env_is_wrapped(gym.ObservationWrapper, indices=[1]) == [False]
    batched.close()
    dummy.close()


def test_adapter_attributes_methods_seed_and_rendering():
    venv = GymnasiumVecEnv(gym.make_vec(ZPATH, num_envs=2, vectorization_mode="vector_entry_point", script=SHORT,
                                        render_mode="rgb_array"))
    assert venv.seed(3) == [3, 4]
    first = venv.reset()
    assert first.shape == (2, 19) and venv.reset_infos[1]["scenario"]
    venv.seed(3)
    np.testing.assert_array_equal(venv.reset(), first)  # the same seed, the same episode
    venv.step(np.zeros((2, 3), np.float32))
    assert venv.get_attr("_k") == [1, 1] and venv.get_attr("_k", indices=[1]) == [1]
    venv.set_attr("split", "test", indices=1)
    assert venv.get_attr("split") == ["paper", "test"]
    assert venv.env_method("feedforward_bounds", indices=0)[0].upper[0] > 0
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    images = venv.get_images()
    assert len(images) == 2 and images[0].dtype == np.uint8
    venv.close()
    with pytest.raises(TypeError, match="VectorEnv"):
        GymnasiumVecEnv(DummyVecEnv([lambda: gym.make(ZPATH)]))


def test_unbatch_infos_follows_the_masks_and_nests():
    infos = {"a": np.array([1.0, 2.0]), "_a": np.array([True, False]),
             "s": {"x": np.array([3.0, 4.0]), "_x": np.array([False, True])}, "_s": np.array([True, True])}
    # _s says sub-env 0 gave "s" too, with nothing in it (Gymnasium's _add_info of {}): kept, as DummyVecEnv shows it
    assert unbatch_infos(infos, 2) == [{"a": 1.0, "s": {}}, {"s": {"x": 4.0}}]


def test_subproc_workers_are_pinned_but_this_process_keeps_its_environment(monkeypatch):
    """Processes started in the block get one thread per pool, the user's own settings kept; this
    process's environment is as it was afterwards (a NUMBA_NUM_THREADS=1 left behind made numba
    refuse its next compile here), also after ``make_vec_env(..., "subproc")``."""
    import os
    import subprocess
    import sys

    from baselines.threads import pinned_for_children, thread_variables

    names = list(thread_variables())
    for name in names:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")  # the user's own setting stays, inside and after
    before = dict(os.environ)
    show = "import os, sys; print(' '.join(os.environ.get(n, '-') for n in sys.argv[1:]))"
    with pinned_for_children():
        child = subprocess.run([sys.executable, "-c", show, *names], capture_output=True, text=True, check=True)
    assert child.stdout.split() == ["3" if name == "OPENBLAS_NUM_THREADS" else "1" for name in names]
    assert dict(os.environ) == before
    with pytest.raises(KeyError), pinned_for_children():  # restored when the block raises too
        raise KeyError("x")
    assert dict(os.environ) == before
    venv = train.make_vec_env("Pendulum-v1", 2, 0, {}, "subproc")
    try:
        assert dict(os.environ) == before
        assert len(venv.reset()) == 2
    finally:
        venv.close()


def test_the_track_env_trains_batched_by_default_in_a_fresh_process(tmp_path):
    # nothing imports odv_env.tracks before make_vec_env looks the id up: `import odv_env` registers it
    import subprocess
    import sys

    code = ("from baselines import train; c = train.TrainConfig(algo='ppo', env_id='ODV-ZPathILCTrack-v0').resolve(); "
            "v = train.make_vec_env(c.env_id, 2, 0, {'iterations': 2, 'script': 'translate(1,0,2);'}, c.vec_env); "
            "print(c.vec_env, v.num_envs, v.reset().shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["batched", "2", "(2,", "27)"]


def test_batched_needs_a_native_vector_env():
    with pytest.raises(ValueError, match="vector_entry_point"):
        train.make_vec_env("Pendulum-v1", 2, 0, {}, "batched")
    with pytest.raises(ValueError, match="vec_env must be one of"):
        train.TrainConfig(algo="ppo", vec_env="threads").resolve()


def test_training_on_batched_envs_with_normalisation_evaluation_checkpoints_and_resume(tmp_path):
    hyperparams = train.load_hyperparams("ppo", ILC)
    hyperparams.update({"n_steps": 16, "batch_size": 32, "n_epochs": 1})
    assert hyperparams.get("normalize")  # the shipped PPO normalises: VecNormalize over the adapter

    def config(total):
        return train.TrainConfig(algo="ppo", total_timesteps=total, seed=0, n_envs=2, out=str(tmp_path),
                                 vec_env="batched", eval_freq=32, n_eval_episodes=1, checkpoint_freq=32,
                                 hyperparams=dict(hyperparams))

    summary = train.train(config(64), progress_bar=False)
    assert summary["num_timesteps"] == 64 and (tmp_path / "checkpoints" / "64" / "policy.pt").exists()
    assert len(json.loads((tmp_path / "eval.json").read_text())) == 2 and (tmp_path / "best" / "policy.pt").exists()
    summary = train.train(config(128), resume=True, progress_bar=False)
    assert summary["resumed_from"] == 64 and summary["num_timesteps"] == 128
