"""``ODV-ZPathILC-v0`` in shards (``make_vec(..., workers=W)``, ``ShardedILCVectorEnv``): the same
vector environment as the in-process one -- every sub-environment, every info and mask, the
autoresets, the reset masks, the errors -- with its sub-environments in W shards, shard 0 in this
process and the others in W - 1 worker processes."""

from __future__ import annotations

import functools
import threading

import gymnasium as gym
import numpy as np
import pytest
from test_vector import ILC, ILC_PATH, LIGHT_DRIVE, assert_same, run_both

from baselines.vec_env import GymnasiumVecEnv
from odv_env.envs.sharded import ShardedILCVectorEnv
from odv_env.envs.vector import ZPathILCVectorEnv
from odv_env.envs.zpath_ilc import ZPathILCEnv


def mixed_fns():
    """Two path lengths, a vehicle whose passes go NaN, a run that diverges: shards of uneven size."""
    return [functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=3),
            functools.partial(ZPathILCEnv, script=ILC_PATH + "translate(0,1,1);", iterations=3),
            functools.partial(ZPathILCEnv, script=ILC_PATH, config=LIGHT_DRIVE, iterations=3),
            functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=3, divergence_factor=1.01),
            functools.partial(ZPathILCEnv, split="train", iterations=3)]


@pytest.fixture
def pair():
    fns = mixed_fns()
    sharded, local = ShardedILCVectorEnv(fns, workers=2), ZPathILCVectorEnv(fns, num_threads=1)
    yield sharded, local
    sharded.close()
    local.close()


def test_make_vec_with_workers_gives_the_sharded_env_and_checks_workers():
    envs = gym.make_vec(ILC, num_envs=3, vectorization_mode="vector_entry_point", workers=3, iterations=2,
                        script=ILC_PATH)
    try:
        assert isinstance(envs.unwrapped, ShardedILCVectorEnv) and envs.workers == 3
        assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
        assert envs.single_action_space == gym.make(ILC).action_space
        assert envs.observation_space.shape == (3, 25)
    finally:
        envs.close()
    for bad in (0, 4, True, 1.5):
        with pytest.raises(ValueError, match=r"workers must be an int in \[1, num_envs = 3\]"):
            ShardedILCVectorEnv(mixed_fns()[:3], workers=bad)


def test_sharded_equals_in_process_through_autoresets_failed_passes_and_divergence(pair):
    sharded, local = pair
    ended, _ = run_both(sharded, local, 9, seed=5, scale=1.0)
    assert ended >= 4  # the failed and the diverging sub-envs terminated, the others truncated
    assert_same(sharded.get_attr("iteration"), local.get_attr("iteration"))


def test_sharded_reset_seeds_and_masks_as_in_process(pair):
    sharded, local = pair
    assert_same(sharded.reset(seed=[3, 8, 4, 5, 6]), local.reset(seed=[3, 8, 4, 5, 6]))
    # unseeded: each sub-env goes on with its own stream; a mask in one shard, then in both
    for mask in ([False, False, False, True, False], [True, False, False, False, True]):
        mask = np.array(mask)
        assert_same(sharded.reset(options={"reset_mask": mask}), local.reset(options={"reset_mask": mask}))
        actions = np.full((5, 2), -0.5, np.float32)
        assert_same(sharded.step(actions), local.step(actions))
    with pytest.raises(ValueError, match="reset_mask"):
        sharded.reset(options={"reset_mask": np.zeros(5, bool)})


def test_a_bad_action_names_its_global_index_and_no_shard_runs(pair):
    sharded, local = pair
    for env in pair:  # the checks are made in the main process, so they must say what a shard says
        with pytest.raises(RuntimeError, match=r"reset\(\) was never called"):
            env.step(np.zeros((5, 2), np.float32))
    assert_same(sharded.reset(seed=1), local.reset(seed=1))
    passes = sharded.call("__getattribute__", "_trial")
    bad = np.zeros((5, 2), np.float32)
    bad[4, 1] = np.nan  # in the second shard; the first shard's actions are fine
    with pytest.raises(ValueError, match="sub-environment 4: action must be finite"):
        sharded.step(bad)
    with pytest.raises(ValueError, match="sub-environment 4: action must be finite"):
        local.step(bad)
    assert [t.pass_count for t in sharded.call("__getattribute__", "_trial")] == [t.pass_count for t in passes]
    for env in pair:
        with pytest.raises(ValueError, match="one row per sub-environment"):
            env.step(np.zeros((4, 2), np.float32))
        with pytest.raises(ValueError, match=r"sub-environment 0: action must have shape \(2,\)"):
            env.step(np.zeros((5, 3), np.float32))
    actions = np.full((5, 2), 0.25, np.float32)
    assert_same(sharded.step(actions), local.step(actions))  # both carry on as if nothing had been asked


def test_call_get_attr_set_attr_and_render_reach_every_sub_env():
    fns = [functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=2, render_mode="rgb_array")] * 3
    sharded, local = ShardedILCVectorEnv(fns, workers=2), ZPathILCVectorEnv(fns)
    try:
        assert_same(sharded.reset(seed=2), local.reset(seed=2))
        frames = sharded.render()
        assert len(frames) == 3 and all(np.array_equal(a, b) for a, b in zip(frames, local.render()))
        assert sharded.get_attr("noise_seed") == local.get_attr("noise_seed")
        assert sharded.call("settings_to_action", 0.5, 0.295)[2].tolist() == [-0.5, pytest.approx(-0.41)]
        sharded.set_attr("marker", [1, 2, 3])
        assert sharded.get_attr("marker") == (1, 2, 3)
        sharded.set_attr("marker", 7)
        assert sharded.get_attr("marker") == (7, 7, 7)
        with pytest.raises(ValueError, match="length equal to the number of environments"):
            sharded.set_attr("marker", [1, 2])
        with pytest.raises(AttributeError):
            sharded.get_attr("no_such_attribute")
        assert sharded.get_attr("marker") == (7, 7, 7)  # an error leaves the protocol in step
    finally:
        sharded.close()
        local.close()
    sharded.close()  # twice is fine
    with pytest.raises(RuntimeError, match="closed"):
        sharded.step(np.zeros((3, 2), np.float32))


def test_a_dead_worker_is_named():
    sharded = ShardedILCVectorEnv(mixed_fns()[:2], workers=2)
    try:
        sharded.reset(seed=0)
        sharded._processes[0].kill()  # shard 1's worker (shard 0 runs here)
        with pytest.raises(RuntimeError, match=r"failed in sub-environments 1\.\.1 \(sub-environments 0\.\.0 stepped\)"
                                               r".*worker of sub-environments 1\.\.1 died"):
            sharded.step(np.zeros((2, 2), np.float32))
        with pytest.raises(RuntimeError, match="cannot go on after a 'step'"):  # the other shard ran: not usable
            sharded.step(np.zeros((2, 2), np.float32))
    finally:
        sharded.close()


def test_sb3_adapter_trains_on_the_sharded_env():
    venv = GymnasiumVecEnv(ShardedILCVectorEnv(mixed_fns()[:2], workers=2))
    try:
        venv.seed(3)
        obs = venv.reset()
        assert obs.shape == (2, 25)
        for _ in range(3):
            obs, rewards, dones, infos = venv.step(np.zeros((2, 2), np.float32))
        assert dones.all() and all("terminal_observation" in info for info in infos)
        assert venv.get_attr("iteration") == [0, 0]
    finally:
        venv.close()


def test_an_interrupted_step_leaves_an_env_that_says_so_and_closes():
    sharded = ShardedILCVectorEnv(mixed_fns()[:2], workers=2)
    try:
        sharded.reset(seed=0)
        pipe = sharded._pipes[0]  # shard 1's

        class Interrupted:  # Ctrl-C while the main process waits for shard 1's answer
            def __getattr__(self, name):
                return getattr(pipe, name)

            def recv(self):
                raise KeyboardInterrupt

        sharded._pipes[0] = Interrupted()
        with pytest.raises(KeyboardInterrupt):
            sharded.step(np.zeros((2, 2), np.float32))
        sharded._pipes[0] = pipe
        with pytest.raises(RuntimeError, match="cannot go on after a 'step' that failed or was interrupted.*make a new one"):
            sharded.step(np.zeros((2, 2), np.float32))
    finally:
        sharded.close()
    assert not any(p.is_alive() for p in sharded._processes)


def test_shards_with_different_spaces_are_refused_as_sync_vector_env_refuses_them():
    fns = [functools.partial(ZPathILCEnv, script=ILC_PATH), functools.partial(ZPathILCEnv, script=ILC_PATH,
                                                                               per_axis=True)]
    with pytest.raises(RuntimeError, match="sub-environment 1's action space"):
        ShardedILCVectorEnv(fns, workers=2)
    for bad in ({"workers": True}, {"workers": 0}, {"workers": 2, "num_threads": 0}):
        with pytest.raises(ValueError, match="workers must be|num_threads must be"):
            gym.make_vec(ILC, num_envs=2, vectorization_mode="vector_entry_point", script=ILC_PATH, **bad)


def test_what_does_not_pickle_and_a_failed_reset_leave_the_env_usable(pair):
    sharded, local = pair
    with pytest.raises(Exception):  # a lambda does not pickle: nothing was sent
        sharded.set_attr("marker", [1, 2, 3, 4, lambda: 5])
    sharded.set_attr("marker", [1, 2, 3, 4, 5])
    sharded.set_attr("make_lock", threading.Lock)  # the class pickles; calling it in a worker gives a lock
    with pytest.raises(Exception, match="pickle"):  # the answer does not pickle: an error, not a dead worker
        sharded.call("make_lock")
    assert sharded.get_attr("marker") == (1, 2, 3, 4, 5)
    with pytest.raises(Exception):
        sharded.reset(seed=[0, 1, 2, 3, -1])  # the second shard refuses its seed
    with pytest.raises(ValueError, match="reset_mask"):
        sharded.reset(options={"reset_mask": None})
    assert_same(sharded.reset(seed=3), local.reset(seed=3))
    actions = np.full((5, 2), -0.5, np.float32)
    assert_same(sharded.step(actions), local.step(actions))


def test_sb3_adapter_reaches_the_workers_sub_envs():
    venv = GymnasiumVecEnv(ShardedILCVectorEnv(mixed_fns()[:2], workers=2))
    try:
        venv.reset()
        venv.set_attr("marker", 4)
        assert venv.get_attr("marker") == [4, 4]
        assert venv.env_method("settings_to_action", 0.5, 0.295)[1].tolist() == [-0.5, pytest.approx(-0.41)]
        assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
        assert [a.tolist() for a in venv.env_method("settings_to_action", 0.5, 0.295, indices=[1])] == [
            [-0.5, pytest.approx(-0.41)]]
    finally:
        venv.close()


def test_shard_0_runs_in_this_process_and_gets_copies_as_the_workers_do():
    fns = mixed_fns()[:3]
    for workers in (1, 2, 3):
        sharded, local = ShardedILCVectorEnv(fns, workers=workers), ZPathILCVectorEnv(fns, num_threads=1)
        try:
            assert len(sharded._processes) == workers - 1  # shard 0 is this process's
            assert sharded._local.num_envs == sharded._shards[0][1]
            run_both(sharded, local, 4, seed=2, scale=1.0)
            sharded.set_attr("marker", [[0], [1], [2]])
            sharded.get_attr("marker")[0].append(9)  # a copy, in every shard
            assert sharded.get_attr("marker") == ([0], [1], [2])
        finally:
            sharded.close()
            local.close()


def test_fork_is_refused_a_failing_env_function_is_named_and_one_shard_fails_as_the_in_process_env():
    with pytest.raises(ValueError, match="context='fork' is not safe here"):
        ShardedILCVectorEnv(mixed_fns()[:2], workers=2, context="fork")
    bad = functools.partial(ZPathILCEnv, script=ILC_PATH, iterations=0)
    with pytest.raises(ValueError, match="iterations must be an int >= 1"):  # the worker's own error
        ShardedILCVectorEnv([mixed_fns()[0], bad], workers=2)
    alone = ShardedILCVectorEnv(mixed_fns()[:2], workers=1)
    try:
        alone.reset(seed=0)
        with pytest.raises(ValueError, match="sub-environment 1: action must be finite"):
            alone.step(np.array([[0, 0], [np.nan, 0]], np.float32))
        alone._local.envs[1]._step_settings = None  # a failure mid-step: raised as it is, nothing else ran
        with pytest.raises(TypeError):
            alone.step(np.zeros((2, 2), np.float32))
        assert not alone._broken
    finally:
        alone.close()
